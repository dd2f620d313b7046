# Paper scenario 1 without targets: the reference run of Figs 7a/9a (line following and the
# v_cap speed profile alone).
name: paper-1-empty
description: "Paper scenario 1 with no targets (the red curve of Fig. 7a)."
ego: {x: 0.3, y: -15.5, v_l: 9.3, v_c: 0.01}
targets: []
time_limit: 20.0
