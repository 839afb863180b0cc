# GASIL-FastDrawer-v0 on point clouds with the K+2 PointNet + Transformer networks,
# sized for a CPU ("quick" profile: 128 points, width 32). On a GPU, raise
# n_points to 1200 and width to 192 (the paper's sizes).
GASIL-FastDrawer-v0:
  env_kwargs:
    obs_mode: pointcloud
    n_points: 128
  n_envs: 4
  n_timesteps: 40000
  # Method I did best on this category at 40k steps (docs/results/benchmarks.md); --method V for all techniques.
  method: V                   # the full method; --method (or the study) picks another, and the schedule only applies to II and V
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
    disc_train_freq: 8          # B_G gathers 8 iterations (32 env steps) per discriminator phase
    disc_reward_form: logit     # episodes end at success: -log D would pay for putting it off
    progressive_schedule:
      stable_steps: 2000
      growth_steps: 3000
    policy_kwargs:
      net_arch: [128, 128]
      # One encoder for actor and critics, trained by the critic (docs/shared_encoder.md; measured in
      # docs/results/shared_encoder.md). The rows committed before it became the default were made with
      # separate extractors: rerun them with --set policy_kwargs.encoder_layout=separate. A BC term
      # (bc_term.coef > 0) on points wants separate extractors or bc_term.encoder_coef > 0 (docs: GAIL augmented with BC).
      encoder_layout: shared-online-next
      # shared-online-next: the target Q on the online encoder's features of s' (DrQ-v2's target), s'
      # encoded once per update; rows committed before 2026-12-21 rerun with --set policy_kwargs.encoder_layout=shared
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
    episodes_per_instance: 2
