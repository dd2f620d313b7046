# SAC on merge_env/RightTurn-v2, scenario `random` (rl-zoo style; docs/rl-training.md).
algo: sac
seed: 0
n_envs: 8
n_timesteps: 5000000      # an upper bound: the real run is cut by --max-minutes
policy: MlpPolicy
vec_env: dummy
torch_threads: 1
check_nan: true
initial_action: [0.294, 0.0]   # untrained mean: zero force on v1 ([-11000, 6000] N), straight
checkpoint_freq: 50000
keep_checkpoints: 2
log_interval_s: 30
env:
  id: merge_env/RightTurn-v2   # merge_env.registration.ENV_IDS; v0 and v1 agents: models/
  scenario: random
  env_config:
    reward:
      progress: 0.5
      speed: 0.1
      lateral: 0.2
      comfort: 0.05
      safety: 0.2
      effort: 0.0
      time: 0.01
      collision: 40.0          # (30 for the first v1 agents; raised with the non-yielding mix)
      offroad: 15.0            # (5 in the first v1 runs: leaving the road earned more progress than it cost, docs/reward.md)
      success: 20.0
      # rule terms: what the score checks (docs/reward.md, "Rule terms")
      overspeed: 1.0          # per step per 2.23 m/s above the limit
      overspeed_tolerance: 0.0
      accel_bounds: 0.5       # per step per m/s^2 outside nuPlan's comfort box
      accel_margin: 0.3       # [m/s^2] the box shrunk by this
      tyre: 0.5               # per step, 0 at utilisation 0.9, 0.5 at 1 (sliding)
      tyre_threshold: 0.9
      jerk: 0.05              # per step per 4.13 m/s^3 above nuPlan's |jerk_lon|
      speed_preview_decel: 3.0  # [m/s^2] speed term: the turn's entry cap seen ahead (reward.md)
normalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
eval:
  freq: 50000
  episodes: 30
  seed_start: 100000
  nonreactive: true       # the same seeds with nobody yielding; best/ by the mean score of both
traffic_mix:              # each training episode's stream (as configs/rl/ppo.yaml; docs/rl-training.md)
  idm: 0.4
  nonreactive: 0.3
  paper_pattern: 0.2
  wet: 0.1
  sensor_noise: 0.25
demonstrations:           # the replay buffer's first 200 k transitions are the rule baseline's
  policy: rule            # (issue 21: "a replay buffer seeded with MPC or rule episodes")
  steps: 200000
hyperparameters:
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 8            # vec steps between updates; 8 x 8 transitions, then 8 gradient steps:
  gradient_steps: 8        # the same ratio as 1/1, and gSDE's noise is redrawn every 0.8 s
  net_arch: [128, 128]
  activation_fn: relu
  ent_coef: auto_0.1       # learned; initial 0.1 (the default 1.0 swamps rewards of ~0.5 per step)
  target_entropy: auto
  use_sde: true            # gSDE: exploration noise held for a rollout (0.8 s) instead of white;
                           # v1's steering is rate-limited (0.6 rad/s), which filters white noise
                           # out, and white-noise SAC never found the turn (docs/rl-training.md)
curriculum:               # training only (docs/reward.md); evaluation uses the benchmark env
  traffic_count_start: 1      # targets in the random stream, annealed to the scenario's 8
  anneal_steps: 450000
  update_every: 10000
