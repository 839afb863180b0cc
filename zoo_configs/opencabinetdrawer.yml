# GASIL-OpenCabinetDrawer-v0 (SAPIEN, a Panda arm, 42 train / 10 held-out procedurally
# generated cabinets) on mesh-sampled point clouds, sized for a CPU. With the cameras of
# the benchmark instead: env_kwargs.source: camera (about 20x slower here). On a GPU
# machine, raise n_points to 1200 and the widths to 192 (the paper's sizes).
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    source: mesh
    n_points: 256
  n_envs: 4
  vec_env: dummy              # subproc runs each SAPIEN scene in its own process
  n_timesteps: 100000
  method: I
  policy: PointCloudPolicy
  demos:
    episodes_per_instance: 5
  hyperparams:
    learning_starts: 2000
    batch_size: 128
    disc_batch_size: 128
    gradient_steps: 2
    buffer_size: 100000
    prefill_replay_with_demos: true
    disc_train_freq: 8
    disc_reward_form: logit     # episodes end at success: -log D would pay for putting it off
    policy_kwargs:
      net_arch: [128, 128]
      features_extractor_kwargs:
        width: 32
        pointnet_hidden: [32]
        state_hidden: [32]
        n_heads: 2
    disc_kwargs:
      width: 32
      pointnet_hidden: [32]
      mlp_hidden: [64]
      n_heads: 2
  eval:
    episodes_per_instance: 1
