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
