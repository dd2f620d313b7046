# The default MPC (`--policy mpc`, also `mpc:safe`): the paper's NMPC (configs/mpc/paper.yaml:
# the same cost, barrier, 1.6 s horizon and target prediction) inside the explicit gap decision
# of docs/model.md §9 (agents/mpc/decision.py), with targets from the shared Kalman tracker
# (merge_env/perception.py) and every applied action through the safety core's verifier
# (merge_env/safety/): the gap chosen by reachability with hysteresis and locked at the
# commitment point; a first action the verifier rejects is replaced by the core's fail-safe.
# docs/mpc-design.md "The default MPC" has the design and the measurements. Every other field is
# paper.yaml's; `mpc:paper` is the paper's plain NMPC, for reproduction.
decision: true
tracker: true
# Comfort where physics allows it (docs/mpc-design.md "The default MPC"): the jerk term as a
# near-hard bound with a margin under nuPlan's 4.13 m/s^3 (its filters add to a ramp's jerk),
# the comfort box on a_lon always on with margins inside nuPlan's (-4.05, 2.40), and the
# yielding stop planned at 3 m/s^2, 1.5 m short of the stop line (the barrier lets eta dip below
# 1, and a car that stands past the line has no verified stop left; 3 m stops paper-1's ego
# short of a comfortable stop, docs/mpc-design.md).
w_lon_jerk: 10000.0
lon_jerk_max: 2.5
w_lon_accel: 100.0
lon_accel_min: -3.5
lon_accel_max: 2.0
hold_decel: 3.0
stop_line_margin: 1.5
