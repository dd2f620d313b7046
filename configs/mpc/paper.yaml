# Move-blocking NMPC of Huang & Panagou (ACC 2017), Sec. III — the parameters of MPCPolicy.
# Loaded by merge_agents.mpc.load_mpc_config (unknown keys and out-of-range values raise ValueError
# naming the field). docs/mpc-design.md explains the cost choices; docs/mpc-solver.md the solver.

# --- Horizon and move blocking (paper Sec. IV: T = 0.005 s, 1.6 s, M = 8, K = 16) ---------
dt: 0.005            # [s] Euler step T of eq (9), the env's own dynamics functions
n_steps: 320         # N: 320 x 0.005 s = 1.6 s horizon
n_blocks: 8          # M: r = N / M = 40 steps (0.2 s) per block; U in R^16
n_samples: 16        # K: cost sampled every N / K = 20 steps (0.1 s), at t = 0.1 ... 1.6 s
control_period: 0.1  # [s] re-solved at 10 Hz; the first 0.1 s of the plan is applied

# --- Cost weights (not given in the paper; tuned on paper-1, paper-2, paper-1-empty, the gap
# sweep of merge_eval.studies.paper_check and 100 random seeds) ------------------------------------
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
w_overspeed: 100.0   # on max(0, |v| - v_limit)^2: the speed limit as a soft bound (our addition;
                     # without it a target merging close behind pushes the ego to 16-17 m/s on
                     # road gamma, since (18) prices 1 m/s over the limit like 1 m/s under it)
w_lon_jerk: 10.0     # on max(0, |a_i - a_{i-1}| - j T_i)^2 per block, a_i = 2 F_i / m [m/s^2]: soft
                     # longitudinal jerk bound for RightTurn-v1's comfort score (our addition;
                     # nuPlan's |jerk| < 4.13 m/s^3; T_0 = control period from the last command)
lon_jerk_max: 4.0    # [m/s^3] j
w_lon_accel: 0.0     # on a_i outside [lon_accel_min, lon_accel_max] (nuPlan: -4.05, 2.40). Off: at
                     # 100 with [-3.8, 2.2] paper-2 on v1 collides with the second target (merging
                     # between needs ~5 m/s^2 for 1 s, docs/mpc-design.md "RightTurn-v1")
lon_accel_min: -3.8  # [m/s^2]
lon_accel_max: 2.2   # [m/s^2]
w_steer_rate: 1.0e+5 # on max(0, |delta_i - delta_{i-1}| - r T_i)^2 [rad^2], r the vehicle's steering
                     # rate limit (v1: 0.6 rad/s; none on v0): keeps the plan within what the
                     # actuator can follow, since the prediction has no actuator lag
approach_decel: 3.0  # [m/s^2] v_cap on road zeta = min(v_limit, sqrt(v_cap(C1)^2 + 2 a |s|)):
                     # the turn's entry cap seen ahead at a comfortable deceleration (our
                     # addition; 0 restores the printed cliff from 15 to 4 m/s at C1, which makes
                     # the ego speed up and then brake at 12.6 m/s^2 just before the turn)
friction_share: 0.5  # with v1's friction estimate mu_hat: alpha and approach_decel are at most
                     # this share of mu_hat g (the rest of the friction circle stays for
                     # braking: sqrt(1 - 0.5^2) = 87 %); mu_hat = 1 leaves alpha = 3 m/s^2
exit_cap_blend: 0.0  # [m] > 0: v_cap's jump at C2 (turn's exit cap 5.9 m/s -> the limit) as a
                     # smoothstep over this many metres of road gamma (our option). Off: the
                     # printed jump. Measured (docs/mpc-solver.md "Continuity"): 0.5 m lowers
                     # paper-2's min TTC on v0 from 0.87 to 0.78 s (below the score's bound),
                     # 1-2 m let the ego, stopped near C2, never restart in paper-1 (entering road
                     # gamma slowly costs (v - v_cap)^2 against a cap already near 15 m/s), and
                     # a comfortable-acceleration ramp like approach_decel's delays the merge
curvature_blend: 0.0 # [m] > 0: the tracked k_c ramps in over L around C1 and out over L around
                     # C2 (a smoothstep; our option). Off: the printed step. Measured
                     # (docs/mpc-solver.md "Continuity"): with 2 m the converged fraction is the
                     # same (0.988) once near-optimal steps are accepted, and on v1 random seeds
                     # 23 and 91 collide (0.5-3 m: 1-2 of the two)
curvature_speed_eps: 0.5  # [m/s] k_v = omega / sqrt(v^2 + eps^2): (16) is singular at rest

# --- Barrier (22): h = P / ((eta - c)^5 + d (eta - c) + c^5 + d c) ---------------------------
# Infinite at eta = 0, decreasing for d > 0 (h' < 0 since 5 (eta - c)^4 + d > 0), ~P / eta^5
# far away. With c = 0.3, d = 0.05, P = 1: h(2) = 0.07, h(1.5) = 0.39, h(1) = 4.5,
# h(0.5) = 36, h(0.2) = 81, h(0.1) = 141: negligible outside the region, a wall 30x higher at
# eta = 0.1 than at its edge. Tuned with the directional region so that one parameter set yields
# to both paper-1 targets and merges between the paper-2 ones (docs/mpc-design.md, "Decision").
barrier_p: 1.0
barrier_c: 0.3
barrier_d: 0.05
col_weight_floor: 0.5   # w_n of (23): 1 over samples 1-8, then linearly down to 0.5 at 16

# --- Safe region (Fig. 4) and target prediction (19)-(21) ------------------------------------
reaction_time: 0.7          # [s] t_r (Sec. IV)
ego_max_decel: null         # [m/s^2] a_e,max: null = the env vehicle's own, 2 |F_min| / m
                            # (v0: 2 * 14000 / 2220 = 12.6), at most mu g with saturating tyres
                            # (v1: 9.81); a fixed 12.6 on v1 lets the ego stop too late in the
                            # turn (random seeds 23, 91 collide)
target_max_decel: 12.6      # [m/s^2] a_j,max, the same class of car (env default)
lateral_braking_space: 0.5  # [m] d_bc (Sec. IV)
braking_space: directional  # d_bl of whoever must brake (SPEC section 5): behind a target the
                            # ego's t_r v_e + max(0, v_e^2/2a_e - v_j^2/2a_j), ahead of it the
                            # target's t_r v_j + max(0, v_j^2/2a_j - v_e^2/2a_e) (docs/mpc-design.md).
                            # "symmetric" is the paper's printed d_bl on both sides (the metric's
                            # region; configs/mpc/paper-symmetric.yaml)
braking_switch_width: 1.0   # [m] w of the smooth switch sigma(dl / w) between the two sides, dl
                            # the ego's longitudinal offset in the target's frame
braking_corner_width: 1.0   # [m] the max(0, v_f^2/2a_f - v_l^2/2a_l) of the directional d_bl
                            # rounded by a parabola over 1 m (at most 0.125 m larger, never
                            # smaller): its corner is where the ego matches a target's speed, and
                            # a kink there stalls the solver (docs/mpc-solver.md "Continuity")
target_half_length: 3.5     # [m] d_sl (Sec. IV: 2.5, the car's half-length) plus a 1 m
                            # longitudinal margin: with 2.5 the ego tucks in 0.8 m behind the
                            # second paper-1 target while turned (the decision was tuned with
                            # the margin; docs/mpc-design.md, "RightTurn-v1")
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
  max_iterations: 40     # cap (median 8-9 used on the benchmark problems, p95 20)
  gtol: 1.0e-4           # converged: ||z - P(z - dJ/dz)||_inf <= gtol (box KKT residual, z in
                         # [-1, 1]^16; 1e-4 of z is 1.1 N and 1e-4 rad)
  max_failed_steps: 10   # stop after 10 rejected full steps in a row (z on a kink of J)
bfgs:                    # settings of "bfgs" and the scipy solvers
  max_iterations: 40
  ftol: 1.0e-7           # stop when an iteration cuts J by less than this fraction
  gtol: 1.0e-6           # or when the projected gradient's largest entry is below this
time_budget: null        # [s] a solve slower than this is discarded (e.g. 0.08 for real time
                         # at 10 Hz). null: no wall-clock limit, so evaluations are identical
                         # on a loaded or an idle machine; the 40-iteration cap bounds the work
                         # (measured max solve 40 ms, see docs/mpc-solver.md).

# --- Prediction model ---------------------------------------------------------------------------
prediction_tyre: plant   # the env's own vehicle (linear tyres on v0, Fiala on v1), or "linear" /
                         # "fiala" on the env's vehicle (agents/mpc/model.py has the Jacobians
                         # of both; docs/mpc-design.md "RightTurn-v1")

# --- Failure handling ------------------------------------------------------------------------
max_failures: 3          # consecutive failed solves before braking
brake_force: -7000.0     # [N] F_lf of the braking action (~6.3 m/s^2), steering held

# --- Decision layer (docs/model.md §9; agents/mpc/decision.py, docs/mpc-design.md) ---------
decision: false             # true: explicit gap choice, commitment, and every action through the
                            # fail-safe verifier (merge_env/safety/): `mpc:safe`
                            # (configs/mpc/safe.yaml). Off by default until it meets its safety
                            # bar: measured, it yields in paper-2 and collides on random
                            # (docs/mpc-design.md "Decision layer")
stop_line_obstacle: true    # while yielding to a target that has not passed: the stop line as a
                            # virtual obstacle in the barrier (a standing car beyond it)
hold_decel: 3.5             # [m/s^2] a_e of the braking space while holding: the region keeps
                            # the ego a comfortable stop (nuPlan: -4.05) from the obstacle
tracker: false              # true: targets from the shared Kalman tracker (perception.py),
                            # whose covariance widens the safe region and the occupancy
decision_k_sigma: 1.0       # gap ranking: target at mean + 1 sigma (the verifier's is calibrated)
decision_min_follower_gap: 0.0    # [m] bumper gap to the gap's follower in the ranking
decision_keep_margin: 1.0   # [m] hysteresis: keep the chosen gap while slack >= -1 m
decision_switch_margin: 2.0 # [m] move to an earlier gap only with slack >= 2 m
decision_delayed_entry_speed: 3.0  # [m/s] entry speed behind a leader that delays the ego
comfort_w_lon_accel: 100.0  # w_lon_accel while the chosen gap is reachable within nuPlan's
                            # comfortable a_lon (2.4 / -4.05 m/s^2): comfort where physics allows
