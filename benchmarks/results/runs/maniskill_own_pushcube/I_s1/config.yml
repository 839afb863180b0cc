PushCube-v1:
  env_kwargs:
    obs_mode: state
    control_mode: pd_ee_delta_pos
    max_episode_steps: 100
    reward_mode: sparse
  eval_env_kwargs: {}
  n_envs: 4
  vec_env: dummy
  n_timesteps: 50000
  method: I
  policy: MlpPolicy
  algo: gailsac
  hyperparams:
    learning_starts: 1000
    batch_size: 256
    disc_batch_size: 256
    gradient_steps: 2
    buffer_size: 200000
    prefill_replay_with_demos: true
    disc_train_freq: 8
    disc_reward_form: logit
    policy_kwargs:
      net_arch:
      - 256
      - 256
    disc_kwargs:
      flat_tokens: 4
      width: 64
      flat_hidden:
      - 128
      mlp_hidden:
      - 128
      n_heads: 2
  demos: {}
  eval:
    episodes_per_instance: 50
    min_episodes: 10
  sacfd: {}
  bc: {}
  log_interval: 20
