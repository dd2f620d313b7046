# Resolved training config of sac.zip (from runs/sac-v1d/best, step 100000).
algo: sac
n_timesteps: 5000000
seed: 0
n_envs: 8
policy: MlpPolicy
vec_env: dummy
torch_threads: 1
device: cpu
check_nan: true
checkpoint_freq: 50000
keep_checkpoints: 2
log_interval_s: 30.0
max_minutes: 52.0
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
      collision: 30.0
      offroad: 15.0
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
    mu_range: null
normalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
  clip_reward: 10.0
eval:
  freq: 50000
  episodes: 30
  seed_start: 100000
  scenario: null
curriculum:
  offroad_margin_start: null
  traffic_count_start: 1
  anneal_steps: 450000
  update_every: 10000
hyperparameters:
  learning_rate: 0.0003
  lr_schedule: constant
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 8
  gradient_steps: 8
  net_arch:
  - 128
  - 128
  activation_fn: relu
  ent_coef: auto_0.1
  target_entropy: auto
  use_sde: true
  action_noise_std: 0.1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
commands:
- argv:
  - train.py
  - train
  - --config
  - sac
  - --run-dir
  - runs/sac-v1d
  - --max-minutes
  - '52'
  - --quiet
  cwd: /work/main
  started_utc: '2026-12-14T20:24:48Z'
  git_commit: 931847dee391bf2a61d6f0b14c0abcedcd6acc78
  resumed_from_step: null
  python: 3.11.7
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  gymnasium: 1.4.0
  host_cpus: 2
