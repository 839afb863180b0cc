# ManiSkill's own StackCube-v1 learned by GAILSAC from the demos of ManiSkill's motion planner, sized for a CPU,
# as zoo_configs/pushcube.yml (the recipe: docs/maniskill_tasks.md; the benchmark of the three tasks:
# python -m benchmarks.studies.maniskill_own).
# The env must match the replayed file: obs_mode state, control mode pd_ee_delta_pos (4-D).
# The planner's episodes succeed after 85-122 steps, past the task's own limit of 50: the env gets 150.
# ManiSkill's replay kept 49 of 50; one of them runs on past its end flags before it succeeds, and is skipped,
# named, as it loads (demos.on_bad_episode).
StackCube-v1:
  env_kwargs:
    obs_mode: state
    control_mode: pd_ee_delta_pos
    max_episode_steps: 150
    reward_mode: sparse         # GAILSAC learns from D's reward; the env's only says success (logged as ep_rew_mean)
  n_envs: 4
  n_timesteps: 50000
  # Method I: GAIL + SAC. One task is one instance (0), so CLIB (IV, V) has a single slot here.
  method: I
  policy: MlpPolicy
  # GAILSAC's defaults (batch 1024, 4 SAC updates per env step) are sized for 8 envs on a GPU:
  # here 1 update per 2 env steps at batch 256, as zoo_configs/fastdrawer.yml does.
  hyperparams:
    learning_starts: 1000
    batch_size: 256
    disc_batch_size: 256
    gradient_steps: 2
    buffer_size: 200000
    prefill_replay_with_demos: true
    disc_train_freq: 8          # a D phase every 8 iterations (32 env steps)
    disc_reward_form: logit     # episodes end at success: -log D would pay for putting it off
    policy_kwargs:
      net_arch: [256, 256]
    # D pools 4 MLP branches, so that Methods II and V (the progressive head) run here too
    disc_kwargs:
      flat_tokens: 4
      width: 64
      flat_hidden: [128]
      mlp_hidden: [128]
      n_heads: 2
  demos:
    on_bad_episode: skip
  eval:
    # "train" and "heldout" are the same single task, told apart by the episodes' seeds
    episodes_per_instance: 10
