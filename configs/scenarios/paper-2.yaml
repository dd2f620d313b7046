# Huang & Panagou (ACC 2017), Sec. IV, scenario 2 (Figs 8-9): as scenario 1 but the second
# target starts 78 m from the centre; the ego yields to the first and merges ahead of the second.
name: paper-2
description: "Paper scenario 2: targets at 43 m and 78 m; the ego merges between them."
ego: {x: 0.3, y: -15.5, v_l: 9.3, v_c: 0.01}
targets:
  - {x: -43.0, speed: 15.0}
  - {x: -78.0, speed: 15.0}
traffic:
  behaviour: paper
  sigma_x2: 3.0
  sigma_y2: 0.707
time_limit: 20.0
