# Randomised benchmark traffic (SPEC section 6). Everything is drawn from the seed given to
# reset(): the ego's start, then a stream of `count` targets, the first at x ~ U(first_x) and
# each next one a gap ~ U(gap) further upstream, each with its own nominal speed ~ U(speed).
# Targets follow the IDM behind the car ahead (the ego too, once it is in their lane), so a
# merge with a reasonable gap is not punished by a driver who never brakes; an aggressive
# cut-in still collides (IDM braking is capped at max_decel).
name: nonreactive
description: "random with the paper's targets: constant mean speed, nobody yields."
ego:
  x: 0.0
  y: -15.5
  v_l: 9.3
  v_c: 0.0
  randomize:
    x: [-0.3, 0.3]      # [m] offset from the road-zeta centre line
    y: [-25.0, -10.0]   # [m] start position on road zeta (C1 is at y = 0)
    v_l: [6.0, 12.0]    # [m/s] initial speed
random_traffic:
  count: 8
  first_x: [-70.0, -15.0]
  gap: [12.0, 70.0]
  speed: [10.0, 15.0]
traffic:
  behaviour: paper
  sigma_x2: 3.0
  sigma_y2: 0.707
time_limit: 25.0
