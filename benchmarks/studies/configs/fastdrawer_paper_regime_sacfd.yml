# The SACfD row of the paper-regime tables (docs: Results, "The paper's regime"): zoo_configs/fastdrawer_paper_regime.yml
# with `algo: sacfd`, as `python -m benchmarks.studies.paper_regime --methods SACfD` runs it: SAC on the env's sparse
# success reward with `sacfd.demo_ratio` of every batch from the demos, LayerNorm critics and the entropy coefficient
# from 0.01 (its `sacfd` block), at the regime's cadence, env, demos,
# networks and evaluation. The same from the base file:
#   sb3-gasil train --config zoo_configs/fastdrawer_paper_regime.yml --set algo=sacfd method=I
#   sb3-gasil train --config zoo_configs/fastdrawer_paper_regime_sacfd.yml
base: ../../../zoo_configs/fastdrawer_paper_regime.yml
GASIL-FastDrawer-v0:
  algo: sacfd
  method: I                   # the GAIL settings are the regime's; the baseline ignores the discriminator's
  hyperparams:
    progressive_schedule: null   # method I's: no schedule
