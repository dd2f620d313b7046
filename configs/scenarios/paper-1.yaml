# Huang & Panagou (ACC 2017), Sec. IV, scenario 1 (Figs 6-7).
# Ego 22.5 m from the intersection centre (0, 7): y = -15.5, 0.3 m off the centre line.
# Targets 43 m and 56 m from the centre on road gamma: no safe gap between them (13 m),
# so the ego is expected to let both pass, then accelerate towards 15 m/s.
name: paper-1
description: "Paper scenario 1: targets at 43 m and 56 m; the ego yields to both."
ego: {x: 0.3, y: -15.5, v_l: 9.3, v_c: 0.01}
targets:
  - {x: -43.0, speed: 15.0}
  - {x: -56.0, speed: 15.0}
traffic:
  behaviour: paper
  sigma_x2: 3.0
  sigma_y2: 0.707
time_limit: 20.0
