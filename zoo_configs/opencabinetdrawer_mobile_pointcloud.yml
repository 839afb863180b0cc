# The mobile Fetch drawer (zoo_configs/opencabinetdrawer_mobile.yml's task: robot: mobile, the base starts
# 0.8-1.5 m from the handle and drives in, 12-D actions) from point clouds, with the observation that made
# point-cloud BC work on the fixed Panda (benchmarks/studies/configs/opencabinetdrawer_tcp_no_velocities.yml; docs:
# Point sampling, "The copycat"): 256 part-balanced mesh points measured from the TCP, and a state without
# joint velocities (Fetch's 15 joint positions, base x, y, yaw first, and the TCP pose). Networks, cadence and
# budget as the fixed-Panda point-cloud configs; the expert needs 73 of the 100 steps (the Panda's 56, plus
# the drive), so 10 demos per instance are about 31k transitions.
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot: mobile
    source: mesh
    n_points: 256
    sampling: balanced          # 171 of the 256 points on the drawer and its handle, each at least 11
    robot_velocities: false     # state: qpos (15) + TCP pose (7), no qvel
    point_origin: tcp           # each point minus the TCP's position
    reward_mode: sparse         # ManiSkill's default is normalized_dense; GAILSAC ignores it, SACfD needs sparse
  n_envs: 8
  vec_env: dummy
  n_timesteps: 200000
  method: V                   # the full method; --method (or the study) picks another
  policy: PointCloudPolicy
  demos:
    episodes_per_instance: 10
  hyperparams:
    learning_starts: 4000
    batch_size: 256
    disc_batch_size: 256
    train_freq: 8
    gradient_steps: 4
    n_disc_updates: 5
    disc_train_freq: [8, episode]
    gamma: 0.95
    tau: 0.005
    buffer_size: 200000
    prefill_replay_with_demos: true
    slot_capacity: auto
    expert_buffer_size: auto
    disc_learning_rate: 5.0e-4
    disc_weight_decay: 5.0e-6
    disc_reward_form: logit     # episodes end at success: -log D would pay for putting it off
    progressive_schedule:
      unit: env_steps
      stable_steps: 42000
      growth_steps: 64000
    policy_kwargs:
      net_arch: [128, 128]
      encoder_layout: shared-online-next   # docs/shared_encoder.md; BC keeps its own extractor; with a BC term: separate, or bc_term.encoder_coef > 0
      # shared-online-next: the target Q on the online encoder's features of s' (DrQ-v2's target), s'
      # encoded once per update; rows committed before 2026-12-21 rerun with --set policy_kwargs.encoder_layout=shared
      optimizer_kwargs:
        weight_decay: 5.0e-6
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
  sacfd:
    demo_ratio: 0.5
  bc:
    n_updates: 10000          # as the fixed-Panda point-cloud rows
  eval:
    episodes_per_instance: 2
