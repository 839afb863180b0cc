# GASIL-OpenCabinetDrawer-v0 (SAPIEN, a Panda arm, 42 train / 10 held-out procedurally
# generated cabinets) on mesh-sampled point clouds, sized for a CPU, at the authors' training
# *ratios* (configs/_base_/gail of their public code):
#   - 1 SAC update per 16 env steps: 8 envs x train_freq 8 = 64 env steps, gradient_steps 4;
#   - 5 discriminator updates per phase, one phase per >= 8 finished episodes;
#   - warm-up 4000 env steps, gamma 0.95, tau 0.005, Adam weight decay 5e-6, D lr 5e-4;
#   - replay prefilled with every demo, expert buffers sized from the demos ("auto").
# What changes, and why: 256 points, width-32 nets and batch 256 instead of 1200 points, width 192
# and batch 1024 (CPU time), 10 demos per instance instead of ~235, and a budget of 2e5 env steps
# instead of 3e6; the progressive schedule (method V) is counted in env steps so that it keeps
# its official place in the budget (21% at alpha = 0, full at 53%). With the cameras of the
# benchmark instead: env_kwargs.source: camera (about 20x slower here). On a GPU machine, use
# zoo_configs/paper.yml (the paper's sizes).
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot: panda_fixed          # pinned: the results quoted for this config were made with the fixed Panda
    source: mesh
    n_points: 256
    sampling: area              # pinned: the results quoted for this config were made with the area draw
    reward_mode: sparse         # ManiSkill's default is normalized_dense; GAILSAC ignores it, SACfD needs sparse
  n_envs: 8
  vec_env: dummy              # subproc runs each SAPIEN scene in its own process
  n_timesteps: 200000         # about 1.5 h here (39 env steps/s while training, one torch thread)
  method: V                   # the full method; --method (or the study) picks another, and the schedule only applies to II and V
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
      # One encoder for actor and critics, trained by the critic (docs/shared_encoder.md; measured in
      # docs/results/shared_encoder.md). The rows committed before it became the default were made with
      # separate extractors: rerun them with --set policy_kwargs.encoder_layout=separate. A BC term
      # (bc_term.coef > 0) on points wants separate extractors or bc_term.encoder_coef > 0 (docs: GAIL augmented with BC).
      encoder_layout: shared-online-next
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
    n_updates: 20000
  eval:
    episodes_per_instance: 2
