# The sensing-limit study (docs/sensing-limit.md): the robustness suite's `nonreactive` stream
# (the paper's behaviour: nobody yields) with the ego's sensing radius varied, on v2's world.
# v2's own radius (150 m) is the reference condition; 35 m is the paper's (and v1's).
# Everything else is configs/robustness/default.yaml's `nonreactive`.
env: merge_env/RightTurn-v2
scenario: random
episodes: 100
seed: 500000              # held-out seeds (no policy was tuned on them)
conditions:
  - name: nonreactive-35m
    description: "nonreactive, the paper's 35 m sensing radius"
    scenario_overrides:
      traffic: {behaviour: paper}
    env_config: {sensing_radius: 35.0}
  - name: nonreactive-70m
    description: "nonreactive, 70 m sensing radius"
    scenario_overrides:
      traffic: {behaviour: paper}
    env_config: {sensing_radius: 70.0}
  - name: nonreactive-110m
    description: "nonreactive, 110 m sensing radius (beyond what clear needs from the stop line)"
    scenario_overrides:
      traffic: {behaviour: paper}
    env_config: {sensing_radius: 110.0}
  - name: nonreactive-150m
    description: "nonreactive, v2's 150 m sensing radius (the reference)"
    scenario_overrides:
      traffic: {behaviour: paper}
