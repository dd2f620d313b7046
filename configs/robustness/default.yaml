# Robustness conditions of `merge-env robustness` (docs/robustness.md). Every policy runs the
# same seeds (seed .. seed + episodes - 1) under every condition; a condition changes the base
# scenario (`scenario`, `scenario_overrides`) and/or the env config (`env_config`), nothing else.
# Validated by merge_eval.studies.robustness.load_conditions: unknown keys are errors naming the field.
env: merge_env/RightTurn-v2
scenario: random          # the base scenario (training's)
episodes: 100
seed: 0                   # the benchmark's random seeds (0..199 in the README table)
conditions:
  - name: nominal
    description: "random on v2 (the default world)"
  - name: wet
    description: "wet road, mu = 0.5"
    scenario: random-wet
  - name: sensor-noise
    description: "target position noise 0.5 m, velocity noise 0.5 m/s, 5 % dropouts"
    env_config:
      sensors: {position_noise: 0.5, velocity_noise: 0.5, dropout: 0.05}
  - name: dense
    description: "denser traffic: gaps U(8, 35) m instead of U(12, 70) m"
    scenario_overrides:
      random_traffic: {gap: [8.0, 35.0]}
  - name: aggressive-idm
    description: "IDM targets with headway 0.6 s (1.2 s), a_max 2.5 m/s^2 (1.5)"
    scenario_overrides:
      traffic: {idm: {headway: 0.6, a_max: 2.5}}
  - name: unseen-gaps
    description: "gaps U(18, 30) m, all near the acceptance boundary (training: U(12, 70) m)"
    scenario_overrides:
      random_traffic: {gap: [18.0, 30.0]}
  - name: nonreactive
    description: "the paper's targets: constant mean speed, nobody yields (behaviour paper, not idm)"
    scenario_overrides:
      traffic: {behaviour: paper}
