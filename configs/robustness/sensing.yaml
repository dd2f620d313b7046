# The sensing-limit study (docs/sensing-limit.md): the robustness suite's `nonreactive` stream
# (the paper's behaviour: nobody yields) with the ego's sensing radius raised from the paper's
# 35 m. Everything else is configs/robustness/default.yaml's `nonreactive`.
env: merge_env/RightTurn-v1
scenario: random
episodes: 100
seed: 500000              # held-out seeds (no policy was tuned on them)
conditions:
  - name: nonreactive-35m
    description: "nonreactive, the paper's 35 m sensing radius"
    scenario_overrides:
      traffic: {behaviour: paper}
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
