# PPO on merge_env/RightTurn-v2, scenario `random`, on the batched env (issue 37): ppo.yaml with
# 256 worlds in one compiled call, the rollout of 512 x 8 = 4096 steps as 16 x 256, minibatches
# of 4096 (docs/rl-training.md, docs/benchmarks.md).
# Every key is validated (merge_eval.training.config.TrainConfig); unknown keys are errors.
algo: ppo
seed: 0
n_envs: 256
n_timesteps: 20000000     # an upper bound: the real run is cut by --max-minutes
policy: MlpPolicy
vec_env: batched          # merge_env.vector: all 256 envs in one compiled call (docs/benchmarks.md)
torch_threads: 2            # training phases alternate with the env's: both use the two cores
check_nan: true
initial_action: [0.294, 0.0]   # untrained mean: zero force on v1 ([-11000, 6000] N), straight
checkpoint_freq: 100000   # [env steps]
keep_checkpoints: 2
log_interval_s: 30
env:
  id: merge_env/RightTurn-v2   # merge_env.registration.ENV_IDS; v0 and v1 agents: models/
  scenario: random
  env_config:              # EnvConfig overrides; RL reward weights (docs/reward.md)
    reward:
      progress: 0.5
      speed: 0.1
      lateral: 0.2
      comfort: 0.05
      safety: 0.2
      effort: 0.0
      time: 0.01
      collision: 40.0          # (30 for the first v1 agents; raised with the non-yielding mix)
      offroad: 15.0            # (5 in the first v1 runs: a third of the episodes left the road, docs/reward.md)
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
  norm_reward: true
  clip_obs: 10.0
eval:
  freq: 250000
  episodes: 30
  seed_start: 100000
  nonreactive: true       # the same seeds with nobody yielding; best/ by the mean score of both
# no traffic_mix: its streams wrap single envs per episode (use ppo.yaml for them)
hyperparameters:
  learning_rate: 3.0e-4
  lr_schedule: constant
  n_steps: 16
  batch_size: 4096
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -1.0
curriculum:               # training only (docs/reward.md); evaluation uses the benchmark env
  traffic_count_start: 1      # targets in the random stream, annealed to the scenario's 8
  anneal_steps: 2000000
  update_every: 20000
