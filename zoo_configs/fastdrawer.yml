# The embedded default of `make train`: GASIL-FastDrawer-v0 with procedurally
# generated instances (42 train / 10 held-out) and scripted-expert demos recorded
# on the spot. State observations keep it within CPU minutes; see
# fastdrawer_pointcloud.yml for the point-cloud network.
#
# Cadence: this profile keeps the dense cadence (1 SAC update per 2 env steps, a D phase every
# 8 iterations) and not the authors' ratios (1 per 16, a phase per >= 8 episodes), because at
# this budget the authors' ratios do not learn the task: Method I, 40k env steps, 3 seeds,
# held-out det 0.92 +/- 0.06 dense against 0.00 +/- 0.00 official (stoch 0.96 against 0.10);
# dense reached 0.5 held-out at 20k steps (320 s of training) in every seed
# (python -m benchmarks.cadence --profile state; benchmarks/results/cadence_state.md).
# Given 200k steps the authors' ratios get there: 0.5 held-out at 127k steps, after 146 s of
# training (fewer seconds than dense's 320, at 6x the env steps); 0.59 +/- 0.18 at the end
# (cadence_state_official_200k.md; a separate run, so its seconds compare only roughly).
# zoo_configs/fastdrawer_paper_regime.yml is the authors' cadence.
GASIL-FastDrawer-v0:
  env_kwargs:
    obs_mode: state
  n_envs: 4
  n_timesteps: 40000
  # Method I did best on this category at 40k steps (docs/results/benchmarks.md); --method V for all techniques.
  method: I
  policy: MlpPolicy
  demos:
    episodes_per_instance: 5
  hyperparams:
    learning_starts: 2000
    batch_size: 256
    disc_batch_size: 256
    gradient_steps: 2
    buffer_size: 200000
    prefill_replay_with_demos: true
    disc_train_freq: 8          # B_G gathers 8 iterations (32 env steps) per discriminator phase
    disc_reward_form: logit     # episodes end at success: -log D would pay for putting it off
    policy_kwargs:
      net_arch: [256, 256]
    # On state observations the discriminator pools 4 MLP branches, so that the
    # progressive head (Methods II, V) has tokens to attend over.
    disc_kwargs:
      flat_tokens: 4
      width: 64
      flat_hidden: [128]
      mlp_hidden: [128]
      n_heads: 2
  eval:
    episodes_per_instance: 3
