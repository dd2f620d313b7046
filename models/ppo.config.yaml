# Resolved training config of ppo.zip (from runs/ppo-v2c/best, step 2750000).
# init_from below is the v1c agent, shipped since as models/ppo-v1c.zip (configs/rl/ppo-finetune.yaml).
algo: ppo
n_timesteps: 5820000
seed: 0
n_envs: 8
policy: MlpPolicy
vec_env: dummy
torch_threads: 1
device: cpu
check_nan: true
checkpoint_freq: 100000
keep_checkpoints: 2
log_interval_s: 30.0
max_minutes: 68.0
initial_action:
- 0.294
- 0.0
env:
  id: merge_env/RightTurn-v1
  scenario: random
  env_config:
    dt: 0.1
    substep: 0.005
    integrator: rk4
    n_target_slots: 6
    sensing_radius: 35.0
    speed_limit: 15.0
    comfort_accel: 3.0
    x_goal: 45.0
    offroad_margin: 0.5
    reaction_time: 0.7
    lateral_braking_space: 0.5
    prediction_samples: 16
    ttc_horizon: 10.0
    vehicle:
      a: 1.105
      b: 1.738
      inertia: 1549.0
      mass: 2220.0
      c_f: 26018.6
      c_r: 34704.6
      half_length: 2.5
      half_width: 1.0
      force_min: -11000.0
      force_max: 6000.0
      steer_max: 0.6
      v_slip: 1.0
      v_brake: 0.1
      tyre_model: fiala
      mu: 1.0
      brake_balance: 0.65
      cg_height: 0.0
      steer_rate: 0.6
      force_rate: 55500.0
    reward:
      progress: 0.5
      speed: 0.1
      lateral: 0.2
      comfort: 0.05
      safety: 0.2
      effort: 0.0
      time: 0.01
      collision: 40.0
      offroad: 40.0
      success: 20.0
      overspeed: 1.0
      overspeed_tolerance: 0.0
      accel_bounds: 0.5
      accel_margin: 0.3
      tyre: 0.5
      tyre_threshold: 0.9
      jerk: 0.05
      speed_preview_decel: 3.0
    sensors:
      position_noise: 0.0
      velocity_noise: 0.0
      dropout: 0.0
      mu_noise: 0.0
      mu_bias: 0.0
    mu_range: null
    collision_scoring: any
normalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
  clip_reward: 10.0
eval:
  freq: 250000
  episodes: 30
  seed_start: 100000
  scenario: null
  nonreactive: true
curriculum:
  offroad_margin_start: null
  traffic_count_start: null
  anneal_steps: 0
  update_every: 10000
shield:
  enabled: false
  penalty: 1.0
  track: false
traffic_mix:
  idm: 0.4
  nonreactive: 0.3
  paper_pattern: 0.2
  wet: 0.1
  wet_mu: 0.5
  sensor_noise: 0.25
  position_noise: 0.5
  velocity_noise: 0.5
  dropout: 0.05
  pattern:
    first_x:
    - -55.0
    - -30.0
    gap:
    - 12.0
    - 80.0
    speed:
    - 12.0
    - 15.5
demonstrations:
  policy: rule
  steps: 0
init_from: models/ppo.zip
hyperparameters:
  learning_rate: 0.0001
  lr_schedule: constant
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  net_arch:
  - 128
  - 128
  activation_fn: tanh
  log_std_init: -1.0
  ortho_init: true
commands:
- argv:
  - train.py
  - train
  - --config
  - ppo-finetune
  - --run-dir
  - runs/ppo-v2c
  - --max-minutes
  - '68'
  cwd: /work/main
  started_utc: '2026-12-17T15:07:39Z'
  git_commit: b7a24e02b564b4f9234161e746cf3890ee70aae1
  resumed_from_step: null
  python: 3.11.7
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  gymnasium: 1.4.0
  host_cpus: 2
- argv:
  - train.py
  - train
  - --resume
  - runs/ppo-v2c
  - --n-timesteps
  - '5820000'
  - --quiet
  cwd: /work/main
  started_utc: '2026-12-17T15:55:31Z'
  git_commit: b58658b53628f6390f15f014350f53e257fcbc01
  resumed_from_step: 5700000
  python: 3.11.7
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  gymnasium: 1.4.0
  host_cpus: 2
