# The paper's NMPC inside the explicit gap decision of docs/model.md §9 (agents/mpc/decision.py,
# docs/mpc-design.md "Decision layer"): the gap chosen by reachability with hysteresis, locked at
# the commitment point, every applied action through the fail-safe verifier
# (merge_env/safety/), targets from the shared Kalman tracker. `--policy mpc:safe`.
# Experimental: not the default until it meets issue 20's bar (measured in docs/mpc-design.md:
# paper-2 yields, random still collides). Every other field is paper.yaml's default.
decision: true
tracker: true
