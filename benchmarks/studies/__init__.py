"""The studies: experiments that answer one question each and keep their runs under ``benchmarks/results/``.

Each resumes where it stopped (a finished run's ``result.json`` is skipped) and writes its tables and plots from
the committed runs. ``paper_regime`` trains one method per process on a config and is what the others build on:
``four_tasks`` (the paper's four tasks on their robots), ``bc_term_study`` (the BC term's weight and form),
``reevaluate`` (a larger held-out evaluation of finished runs), and the probes of a trained policy
(``expert_gap``, ``policy_sensitivity``, ``policy_spread``, ``handle_probe``). Run one with
``python -m benchmarks.studies.<name> --help``.
"""
