# SAC on merge_env/RightTurn-v0, scenario `random` (rl-zoo style; docs/rl-training.md).
algo: sac
seed: 0
n_envs: 8
n_timesteps: 5000000      # an upper bound: the real run is cut by --max-minutes
policy: MlpPolicy
vec_env: dummy
torch_threads: 1
check_nan: true
initial_action: [0.273, 0.0]   # untrained mean: zero tyre force, straight wheels
checkpoint_freq: 50000
keep_checkpoints: 2
log_interval_s: 30
env:
  id: merge_env/RightTurn-v0   # one of merge_env.registration.ENV_IDS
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
      collision: 30.0
      offroad: 5.0
      success: 20.0
normalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
eval:
  freq: 50000
  episodes: 30
  seed_start: 100000
hyperparameters:
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  net_arch: [128, 128]
  activation_fn: relu
  ent_coef: auto_0.1       # learned; initial 0.1 (the default 1.0 swamps rewards of ~0.5 per step)
  target_entropy: auto
curriculum:               # training only (docs/reward.md); evaluation uses the benchmark env
  traffic_count_start: 1      # targets in the random stream, annealed to the scenario's 8
  anneal_steps: 450000
  update_every: 10000
