# The paper's symmetric safe region in the controller (d_bl = t_r max(v_j, v_e) + |v_e^2/2a_e -
# v_j^2/2a_j| on both sides of the target, as the metric's eta) with the barrier this region was
# tuned with before the directional default (P = 5, c = 0.5, d = 0.1). It keeps eta > 1 in both
# paper scenarios and therefore lets both paper-2 targets pass (docs/mpc-design.md, "Finding").
#
# Move-blocking NMPC of Huang & Panagou (ACC 2017), Sec. III — the parameters of MPCPolicy.
# Loaded by merge_agents.mpc.load_mpc_config (unknown keys and out-of-range values raise ValueError
# naming the field). docs/mpc-design.md explains the cost choices; docs/mpc-solver.md the solver.

# --- Horizon and move blocking (paper Sec. IV: T = 0.005 s, 1.6 s, M = 8, K = 16) ---------
dt: 0.005            # [s] Euler step T of eq (9), the env's own dynamics functions
n_steps: 320         # N: 320 x 0.005 s = 1.6 s horizon
n_blocks: 8          # M: r = N / M = 40 steps (0.2 s) per block; U in R^16
n_samples: 16        # K: cost sampled every N / K = 20 steps (0.1 s), at t = 0.1 ... 1.6 s
control_period: 0.1  # [s] re-solved at 10 Hz; the first 0.1 s of the plan is applied

# --- Cost weights (not given in the paper; tuned on paper-1, paper-2, paper-1-empty) -------
# Per sample: 0.3 m of offset costs 4.5, 1 m/s of speed error 1, so line following dominates
# speed, and both are small next to the barrier near eta = 1.
w_force: 1.0e-3      # w1 on (F_lf / 1 kN)^2 per block: 8 kN costs 0.064, a mild tie-breaker
w_steer: 1.0         # w2 on the steering term per block [rad^2]
steer_cost: change   # "change": (delta_i - delta_{i-1})^2, the text's "change in steering
                     # angle" (block 0 against the steer applied last period). The printed
                     # delta_i^2 ("absolute") fights the steady steer a curve needs.
w_dist: 50.0         # w3 on D^2 [m^2], D the distance to the region's centre-line section
w_curv: 100.0        # w4 on (k_v - k_c)^2 [1/m^2]
w_speed: 1.0         # w5 on (|v| - v_cap)^2 [m^2/s^2]
w_col: 1.0           # w6 on sum_n w_n h(eta); the barrier's height is set by barrier_p
w_comfort: 100.0     # on max(0, |omega| |v| - alpha)^2: the soft a_c <= alpha that (17) derives
                     # v_cap from (our addition: v_cap alone misses corner cutting and a plan
                     # that accelerates while still yawing out of the turn)
approach_decel: 3.0  # [m/s^2] v_cap on road zeta = min(v_limit, sqrt(v_cap(C1)^2 + 2 a |s|)):
                     # the turn's entry cap seen ahead at a comfortable deceleration (our
                     # addition; 0 restores the printed cliff from 15 to 4 m/s at C1, which makes
                     # the ego speed up and then brake at 12.6 m/s^2 just before the turn)
curvature_speed_eps: 0.5  # [m/s] k_v = omega / sqrt(v^2 + eps^2): (16) is singular at rest

# --- Barrier (22): h = P / ((eta - c)^5 + d (eta - c) + c^5 + d c) ---------------------------
# Infinite at eta = 0, decreasing for d > 0 (h' < 0 since 5 (eta - c)^4 + d > 0), ~P / eta^5
# far away. With c = 0.5, d = 0.1: h(1) = 6.2 P, h(1.5) = 0.85 P, h(2) = 0.13 P, h(0.3) = 16 P.
barrier_p: 5.0
barrier_c: 0.5
barrier_d: 0.1
col_weight_floor: 0.5   # w_n of (23): 1 over samples 1-8, then linearly down to 0.5 at 16

# --- Safe region (Fig. 4) and target prediction (19)-(21) ------------------------------------
reaction_time: 0.7          # [s] t_r (Sec. IV)
ego_max_decel: 12.6         # [m/s^2] a_e,max = 2 |F_min| / m = 2 * 14000 / 2220 (env default)
target_max_decel: 12.6      # [m/s^2] a_j,max, the same class of car (env default)
lateral_braking_space: 0.5  # [m] d_bc (Sec. IV)
braking_space: symmetric    # the paper's d_bl on both sides of the target
target_half_length: 2.5     # [m] d_sl (Sec. IV)
target_half_width: 1.0      # [m] d_sc
ego_half_length: 2.5        # [m] the ego as a disc of radius d_sl (merge_env/safety.py)
sigma_x2: 3.0               # [m^2/s^2] sigma_x^2 (Sec. IV)
sigma_y2: 0.707             # [m^2/s^2] sigma_y^2
covariance_dt: 0.1          # [s] T in P_{k+1} = P_k + R Q R^T T^2 per 0.1 s sample: the
                            # simulator redraws W every 0.1 s, so this is the true spread
                            # (3 sigma = 2.1 m longitudinally at 1.6 s)

# --- Solver (docs/mpc-solver.md) -------------------------------------------------------------
solver: newton           # projected Gauss-Newton, box QP per iteration, exact derivatives;
                         # "bfgs" (projected BFGS), "scipy-lbfgsb", "scipy-slsqp" to compare
newton:
  max_iterations: 30     # cap (median 8-9 used on the benchmark problems, p95 18)
  gtol: 1.0e-4           # converged: ||z - P(z - dJ/dz)||_inf <= gtol (box KKT residual, z in
                         # [-1, 1]^16; 1e-4 of z is 1.1 N and 1e-4 rad)
  max_failed_steps: 8    # stop after 8 rejected full steps in a row (z on a kink of J)
bfgs:                    # settings of "bfgs" and the scipy solvers
  max_iterations: 40
  ftol: 1.0e-7           # stop when an iteration cuts J by less than this fraction
  gtol: 1.0e-6           # or when the projected gradient's largest entry is below this
time_budget: null        # [s] as in paper.yaml: no wall-clock limit, reproducible closed loop

# --- Failure handling ------------------------------------------------------------------------
max_failures: 3          # consecutive failed solves before braking
brake_force: -7000.0     # [N] F_lf of the braking action (~6.3 m/s^2), steering held
