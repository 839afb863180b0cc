"""The learners: :class:`~sb3_gasil.algorithms.gail_sac.GAILSAC` and :class:`~sb3_gasil.algorithms.gail_tqc.GAILTQC`
(the method on SAC and on sb3-contrib's TQC), and the baselines :class:`~sb3_gasil.algorithms.sacfd.SACfD` (demos
and the sparse reward, RLPD-style) and :class:`~sb3_gasil.algorithms.bc.BC`."""
