# zoo_configs/opencabinetdrawer_balanced.yml with both changes of docs/pointcloud_sampling.md's "The copycat":
# no joint velocities in the state (robot_velocities: false), so that a policy cannot copy the expert's last
# motion and has to read the scene, and the points measured from the TCP (point_origin: tcp), where the
# handle's offset from the hand is in the points themselves.
# Everything else as opencabinetdrawer_balanced.yml (and, beyond it, opencabinetdrawer.yml, which says why).
GASIL-OpenCabinetDrawer-v0:
  env_kwargs:
    robot: panda_fixed          # the fixed Panda first, as the area-draw rows
    source: mesh
    n_points: 256
    sampling: balanced          # 171 of the 256 points on the drawer and its handle, each at least 11
    robot_velocities: false     # state: qpos (9) + TCP pose (7), no qvel
    point_origin: tcp           # each point minus the TCP's position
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
      # One encoder for actor and critics, trained by the critic (docs/shared_encoder.md): SAC updates about
      # 2x cheaper; the critic takes the action after pooling (BC keeps its own extractor). With a BC term
      # (--set bc_coef=300) set it to false or add bc_encoder_coef=300: the two were level here (docs: Point sampling).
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
    n_updates: 10000          # half the area-draw row's 20k (the time it fits in here); set 20000 to compare like for like
  eval:
    episodes_per_instance: 2
