# The authors' settings (their public code's configs/_base_/gail and the paper's Table I) on the
# SAPIEN drawers, at the paper's network sizes: meant for a GPU machine
# (sb3-gasil train --config zoo_configs/paper.yml). Where SB3 cannot say what the authors did:
#   - one learning rate for actor and critic (3e-4); their critic uses 5e-4;
#   - the progressive schedule counts D updates (2000 at alpha = 0, then +1/3000 per update), as theirs.
# 4 SAC updates per 64 env steps: 8 envs x train_freq 8, gradient_steps 4. One D phase (5 updates)
# at the first iteration after >= 8 episodes have finished.
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot: panda_fixed          # pinned: the robot of the CPU configs and results it is read against
    source: mesh
    n_points: 1200
    sampling: area              # pinned: the point draw of the CPU configs and results it is read against
  n_envs: 8
  vec_env: subproc
  n_timesteps: 3000000
  method: V
  policy: PointCloudPolicy
  demos:
    episodes_per_instance: 50
  hyperparams:
    learning_starts: 4000
    batch_size: 1024
    disc_batch_size: 1024
    train_freq: 8
    gradient_steps: 4
    n_disc_updates: 5
    disc_train_freq: [8, episode]
    gamma: 0.95
    tau: 0.005
    buffer_size: 600000
    prefill_replay_with_demos: true
    slot_capacity: auto
    expert_buffer_size: auto
    disc_learning_rate: 5.0e-4
    disc_weight_decay: 5.0e-6
    disc_reward_form: neg_log_d
    progressive_schedule:
      unit: disc_updates
      stable_steps: 2000
      growth_steps: 3000
    policy_kwargs:
      # The paper's critic: its own extractor, with the action on every point (docs/shared_encoder.md).
      encoder_layout: separate
      optimizer_kwargs:
        weight_decay: 5.0e-6
  eval:
    episodes_per_instance: 10
