# The collision barrier (22) and the weights it competes with, by random search:
# `merge-env sweep configs/sweeps/mpc-barrier.yaml` (docs/scaling.md). 24 draws from the lists
# below (seeded by sample_seed), each on the same 50 random seeds; every other field is the
# paper's configuration (configs/mpc/paper.yaml).
policy: mpc:paper
scenario: random
episodes: 50
seed: 0
search: random
samples: 24
sample_seed: 0
grid:
  barrier_p: [100.0, 1000.0, 10000.0]   # P: the barrier's height
  barrier_c: [0.3, 0.5, 0.7]            # c: where in eta the barrier rises
  barrier_d: [0.01, 0.1, 1.0]           # d: its shape near c
  w_col: [0.5, 1.0, 2.0]                # w6 on the barrier
  w_dist: [10.0, 50.0]                  # w3 on the distance to the centre line
  solver: [newton, bfgs]
