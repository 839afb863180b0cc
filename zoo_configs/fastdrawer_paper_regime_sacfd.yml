# The SACfD row of the paper-regime tables (benchmarks/results/paper_regime_noise05.md; docs: Results,
# "The paper's regime"): zoo_configs/fastdrawer_paper_regime.yml with `algo: sacfd`, as
# `python -m benchmarks.paper_regime --methods SACfD` runs it (sb3_gasil.experiments.ablation.variant: method I's settings,
# then the algorithm). SAC on the env's sparse success reward with `sacfd.demo_ratio` of every batch from the
# demos, LayerNorm critics, the entropy coefficient from 0.01; the authors' cadence and 100k env steps.
#   sb3-gasil train --config zoo_configs/fastdrawer_paper_regime_sacfd.yml
GASIL-FastDrawer-v0:
  algo: sacfd
  env_kwargs:
    obs_mode: state
    expert_style: per_instance
    # Half of each strategy's own action noise: the go/no-go setting. At the full noise Method I
    # ended at 0.21 +/- 0.19 held-out (det, 5 seeds) and at 0.17 with 100 demos per instance;
    # at half it ends at 0.38 +/- 0.17 (stoch 0.35), inside the 0.3-0.6 band
    # (benchmarks/results/paper_regime_{main,demos100,noise05}.md).
    expert_noise_scale: 0.5
  n_envs: 8
  n_timesteps: 100000
  method: I                   # the GAIL settings below are the regime's; the baseline ignores the discriminator's
  policy: MlpPolicy
  demos:
    episodes_per_instance: 50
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
    disc_reward_form: logit     # the study runs neg_log_d (the paper's) too
    bc_coef: 300                # the regime's GAIL learner; not a setting of this baseline
    policy_kwargs:
      net_arch: [256, 256]
      optimizer_kwargs:
        weight_decay: 5.0e-6
    # One token per group of the privileged state (robot; gripper-to-handle; drawer and handle),
    # plus one for the action: only the head can combine them, as with point-cloud parts.
    disc_kwargs:
      flat_token_groups: [[0, 7], [7, 10], [10, 20]]
      width: 64
      flat_hidden: [128]
      mlp_hidden: [128]
      n_heads: 2
  # The baselines' rows (benchmarks.paper_regime --methods BC SACfD) share the env, demos, SAC settings
  # and evaluation; the discriminator's settings do not apply to them.
  sacfd:
    demo_ratio: 0.5             # RLPD's symmetric sampling; LayerNorm critics are SACfD's default
  bc:
    n_updates: 20000
  eval:
    episodes_per_instance: 10
