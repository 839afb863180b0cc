# GASIL-OpenCabinetDrawer-v0 on its default robot, ManiSkill's mobile Fetch (robot: mobile; the base
# starts 0.8-1.5 m from the handle and must drive in; 12-D actions), Method I (GAIL + SAC) on
# ManiSkill's flat privileged state (51-D: Fetch's 15 joint positions, base x, y, yaw first, and 15
# velocities; TCP pose; the target drawer's pose; handle position, TCP-to-handle, open fraction).
# Sized for a CPU as zoo_configs/opencabinetdrawer_state.yml is for the fixed Panda, at the
# authors' cadence: 8 envs x train_freq 8 = 64 env steps per iteration, 4 SAC updates, one D
# phase (5 updates) per >= 8 finished episodes. The expert needs 73 of the 100 steps on average
# (the fixed Panda's 56, plus the drive), so 10 demos per instance are about 31k transitions.
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot: mobile
    obs_mode: state
    reward_mode: sparse         # ManiSkill's default is normalized_dense; GAILSAC ignores it, SACfD needs sparse
  n_envs: 8
  vec_env: dummy
  n_timesteps: 100000
  method: I                   # --method picks another (II-V take the token groups below)
  policy: MlpPolicy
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
    buffer_size: 300000
    prefill_replay_with_demos: true
    slot_capacity: auto
    expert_buffer_size: auto
    disc_learning_rate: 5.0e-4
    disc_weight_decay: 5.0e-6
    disc_reward_form: logit     # episodes end at success: -log D would pay for putting it off
    policy_kwargs:
      net_arch: [256, 256]
      optimizer_kwargs:
        weight_decay: 5.0e-6
    # Tokens (for the progressive D of II and V): robot (qpos, qvel, TCP pose); the target drawer's
    # pose; handle and TCP-to-handle; open fraction; and the action.
    disc_kwargs:
      flat_token_groups: [[0, 37], [37, 44], [44, 50], [50, 51]]
      width: 64
      flat_hidden: [128]
      mlp_hidden: [128]
      n_heads: 2
  sacfd:
    demo_ratio: 0.5
  bc:
    n_updates: 20000
  eval:
    episodes_per_instance: 2
