# MPC horizon and move blocking: `merge-env sweep configs/sweeps/mpc-horizon.yaml` (docs/scaling.md).
# Every point is the paper's configuration (configs/mpc/paper.yaml) with these fields replaced,
# evaluated on the same 50 seeds of the random scenario.
policy: mpc:paper
scenario: random
episodes: 50
seed: 0
search: grid
grid:
  n_steps: [160, 240, 320, 480]   # N: horizon 0.8, 1.2, 1.6 (paper), 2.4 s at T = 0.005 s
  n_blocks: [4, 8, 16]            # M: input blocks (2M decision variables); must divide N
fixed:
  # K = 16 (the paper's) divides every N above, so it stays: the cost keeps 16 samples at every
  # horizon, spaced N/16 steps (0.05-0.15 s). Holding the spacing at 0.1 s instead (K = N/20)
  # would change two things at once (horizon and number of cost terms).
  n_samples: 16
