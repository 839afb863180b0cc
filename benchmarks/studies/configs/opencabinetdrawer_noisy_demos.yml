# zoo_configs/opencabinetdrawer_balanced.yml with demos recorded under execution noise (docs/demos.md,
# "Demos that show the way back"): the expert's arm commands are stepped with Gaussian noise of std 0.2,
# its gripper's clean, and each demo keeps the expert's own action as its label, so the demos hold the
# states a drifting policy reaches and the expert's way back from them.
base: opencabinetdrawer_balanced.yml
GASIL-OpenCabinetDrawer-v0:
  demos:
    execution_noise: [0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.0]   # 6 arm dims noisy, the gripper clean
