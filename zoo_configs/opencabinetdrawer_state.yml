# GASIL-OpenCabinetDrawer-v0 (SAPIEN, a Panda arm, 42 train / 10 held-out procedural cabinets) on
# ManiSkill's flat privileged state (39-D: robot qpos, qvel and TCP pose; the target drawer's pose;
# handle position, TCP-to-handle, open fraction): the CPU-sized check that the task can be learned,
# without the point-cloud network. The authors' cadence: 8 envs x train_freq 8 = 64 env steps per
# iteration, 4 SAC updates, one D phase (5 updates) per >= 8 finished episodes.
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot: panda_fixed          # pinned: its results and the 39-D token groups below are the fixed Panda's
    obs_mode: state
    reward_mode: sparse         # ManiSkill's default is normalized_dense; GAILSAC ignores it, SACfD needs sparse
  n_envs: 8
  vec_env: dummy
  n_timesteps: 100000
  method: V                   # the full method; --method (or the study) picks another, and the schedule only applies to II and V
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
    disc_reward_form: logit
    # The behaviour-cloning term of the paper-regime learner (docs/bc_regularizer.md; measured here in
    # docs/results/paper_regime.md). --set bc_term.coef=0 reruns the committed rows made without it.
    bc_term:
      coef: 300
    progressive_schedule:
      unit: env_steps
      stable_steps: 21000
      growth_steps: 32000
    policy_kwargs:
      net_arch: [256, 256]
      optimizer_kwargs:
        weight_decay: 5.0e-6
    # Tokens: robot (qpos, qvel, TCP pose); the target drawer's pose; handle and TCP-to-handle;
    # open fraction; and the action.
    disc_kwargs:
      flat_token_groups: [[0, 25], [25, 32], [32, 38], [38, 39]]
      width: 64
      flat_hidden: [128]
      mlp_hidden: [128]
      n_heads: 2
  eval:
    episodes_per_instance: 2
