"""Running the learners: zoo configs (:mod:`~sb3_gasil.experiments.zoo`), one run with its files
(:mod:`~sb3_gasil.experiments.run`), checkpoints, ablations, Optuna tuning, evaluation, plots, the run's callbacks
and the ``sb3-gasil`` command line (:mod:`~sb3_gasil.experiments.cli`)."""
