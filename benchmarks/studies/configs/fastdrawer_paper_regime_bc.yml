# The BC row of the paper-regime tables (docs: Results, "The paper's regime"): zoo_configs/fastdrawer_paper_regime.yml
# with `algo: bc`, as `python -m benchmarks.studies.paper_regime --methods BC` runs it (sb3_gasil.experiments.ablation.variant:
# method I's settings, then the algorithm). BC fits the SAC actor to the demos for `bc.n_updates` gradient updates
# and never steps the env; the env, demos, networks and evaluation are the GAIL rows'. The same from the base file:
#   sb3-gasil train --config zoo_configs/fastdrawer_paper_regime.yml --set algo=bc method=I
#   sb3-gasil train --config zoo_configs/fastdrawer_paper_regime_bc.yml
base: ../../../zoo_configs/fastdrawer_paper_regime.yml
GASIL-FastDrawer-v0:
  algo: bc
  method: I                   # the GAIL settings are the regime's; the baseline ignores the discriminator's
  hyperparams:
    progressive_schedule: null   # method I's: no schedule
