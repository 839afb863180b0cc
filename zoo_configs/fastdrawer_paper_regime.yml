# The paper's regime, sized for a CPU: the hard FastDrawer category (per-instance experts whose
# strategy the observation does not reveal), state observations, and the authors' training
# *ratios* (configs/_base_/gail of their public code):
#   - 1 SAC update per 16 env steps: 8 envs, train_freq 8 (64 env steps), gradient_steps 4;
#   - 5 discriminator updates per phase, one phase per >= 8 finished episodes;
#   - warm-up 4000 env steps, gamma 0.95, tau 0.005, Adam weight decay 5e-6, D lr 5e-4;
#   - replay buffer prefilled with every demo; expert buffers full of demos ("auto" sizes:
#     a slot holds 3x its instance's demo transitions, the single FIFO 1.5x all of them).
# What changes, and why: batch 256 instead of 1024 (CPU time; the update-to-data ratio is what
# decides the regime), 100k env steps instead of 3e6, and the progressive schedule counted in
# env steps so that it keeps its official place in the budget (about 2000 of 9400 D updates at
# alpha = 0, full at about 5000: 21% and 53% of the run). SB3 gives actor and critic one learning
# rate (3e-4); the authors' critic uses 5e-4.
# python -m benchmarks.studies.paper_regime runs Methods I-V on it (make bench-paper: with the BC term below;
# make bench-paper-noterm: the paper's method, without it).
GASIL-FastDrawer-v0:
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
  method: V                   # the full method; --method (or the study) picks another, and the schedule only applies to II and V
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
    # A behaviour-cloning term in the actor's loss (MSE to the demos' actions, weight 300, fixed): the
    # learner that holds its peak in this regime (docs/bc_regularizer.md; measured in docs/results/bc_term.md).
    # --set bc_term.coef=0 gives the paper's method, as the committed study without the term (runs/noise05) ran it.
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
    # One token per group of the privileged state (robot; gripper-to-handle; drawer and handle),
    # plus one for the action: only the head can combine them, as with point-cloud parts.
    disc_kwargs:
      flat_token_groups: [[0, 7], [7, 10], [10, 20]]
      width: 64
      flat_hidden: [128]
      mlp_hidden: [128]
      n_heads: 2
  # The baselines' rows (benchmarks.studies.paper_regime --methods BC SACfD) share the env, demos, SAC settings
  # and evaluation; the discriminator's settings do not apply to them.
  sacfd:
    demo_ratio: 0.5             # RLPD's symmetric sampling; LayerNorm critics are SACfD's default
  bc:
    n_updates: 20000
  eval:
    episodes_per_instance: 10
