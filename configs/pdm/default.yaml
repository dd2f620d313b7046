# PDM-Closed-style proposal planner (Dauner et al., CoRL 2023, "Parting with Misconceptions
# about Learning-based Vehicle Motion Planning") on the right-turn merge: the parameters of
# merge_agents.pdm.PDMPolicy (`--policy pdm`). Loaded by merge_agents.pdm.load_pdm_config
# (unknown keys and out-of-range values raise ValueError naming the field). docs/pdm.md
# explains the adaptation. "PDM:" cites PDM-Closed's public configuration in
# autonomousvision/tuplan_garage: pdm_closed_planner.yaml (config), batch_idm_policy.py (IDM),
# pdm_scorer.py (scorer). Everything else is this intersection's choice.

horizon: 4.0          # [s] PDM: proposal_sampling num_poses 40 x interval_length 0.1 s
control_period: 0.1   # [s] PDM: interval_length 0.1 (the tracker's command is held 0.1 s)
# The proposals are simulated with the env's own car (merge_env.dynamics: v1's Fiala tyres and
# actuator rate limits), not PDM's kinematic bicycle. Euler at 0.01 s (two of the env's 0.005 s
# substeps per step) for 15-75 proposals x 40 steps near the 2 ms budget (measured: a 2.07 ms
# CPU median, docs/pdm.md); rk4 at 0.005 s
# is the env's plant exactly (docs/pdm.md: positions differ by at most 0.18 m over 4 s).
substep: 0.01         # [s]
integrator: euler     # euler | rk4
# PDM: lateral_offsets [-1.0, 1.0] plus the centre line. Here the lane is 3 m wide and the car
# 2 m: at +-1 m its side is 0.5 m past the lane edge. +-0.3 m keeps 0.2 m between the car and
# the lane edge for the tracker's error and the footprint's sweep in the turn (docs/pdm.md).
lateral_offsets: [0.0, -0.3, 0.3]   # [m], left of travel positive
forecast: cv          # cv: constant velocity (PDM) on the sensed targets; kalman: on the shared filter's tracks

idm:
  speed_fractions: [0.2, 0.4, 0.6, 0.8, 1.0]  # PDM: speed_limit_fraction, of the speed limit
  min_gap: 1.0        # [m] PDM: min_gap_to_lead_agent
  headway: 1.5        # [s] PDM: headway_time
  accel_max: 1.5      # [m/s^2] PDM: accel_max
  decel_comfort: 3.0  # [m/s^2] PDM: decel_max (IDM's b, and PDM's clip of the acceleration)
  # Ours: once committed (past the stop line's overrun zone) the only way out of the conflict
  # zone is forward; PDM's 1.5 m/s^2 lengthens the exposure. Below nuPlan's a_lon < 2.40.
  commit_accel: 2.0   # [m/s^2]
  exponent: 10.0      # PDM: acceleration_exponent = 10 (batch_idm_policy.py, hard-coded)
  # Ours: PDM clips the IDM at -decel_max; here the free-road term still brakes at most
  # decel_comfort, but a leader (the stop line, a target) may ask for up to brake_max, below
  # v1's friction limit (mu g = 9.8 m/s^2): a stop line is a hard constraint at this crossing.
  brake_max: 7.0      # [m/s^2]
  # Ours: the commanded acceleration changes by at most jerk_max per second while it stays in
  # [-jerk_band_decel, accel_max] (PDM's LQR tracker penalises jerk instead); harder braking
  # (an emergency) passes at once. nuPlan's comfort bounds: |lon jerk| < 4.13 m/s^3 through a
  # 1.4 s Savitzky-Golay window whose edge fit reads a 4 m/s^3 ramp from rest into a 3 m/s^2
  # plateau as 5.5 m/s^3, a 2.5 m/s^3 one as 3.7 (docs/pdm.md, "Jerk"); a_lon > -4.05.
  jerk_max: 2.5       # [m/s^3]
  jerk_band_decel: 3.8  # [m/s^2]
  # Ours: the IDM's desired speed is min(fraction x limit, v_cap previewed at this deceleration),
  # v_cap of eq (17) (the turn's comfortable speed, the "speed limit" of the turn's lane).
  curve_preview_decel: 2.0  # [m/s^2] (the rule baseline's preview_decel)

gaps:                 # ours: the gap choice (docs/pdm.md, "Proposals")
  stop_s: 0.0         # [m] the ego's centre stops at C1: its front 3 m short of road gamma's lane
  stop_overrun: 2.0   # [m] past stop_s + this the stop line is behind: committed (rule: commit_s)
  clear_x: 2.0        # [m] a target has cleared the crossing when its rear is past x = 2 m (rule)
  # An ego that stopped (at most hold_speed) in or past the overrun zone may still wait where
  # it is: a yield's rest point is at most hold_extra past the zone (s = 2.3 m, its front 0.6 m
  # short of road gamma's lane edge), and at rest the ego is committed only beyond hold_limit
  # past it (s = 5 m: its front in the lane). With hold_limit = hold_extra, an ego that a late
  # yield stopped, or that crept, just past the rest point was committed and drove into the
  # target (the 5 traced of 12 collisions in random seeds 0-999, docs/pdm.md).
  hold_speed: 1.0     # [m/s]
  hold_extra: 0.3     # [m]
  hold_limit: 3.0     # [m]
  # Driving off past the zone, the ego is committed once a stop at b would end more than
  # abort_extra past it (s = 2.6 m: its front 0.3 m short of road gamma's lane edge). Before,
  # every go it started there and gave up stopped it a little further on, until it stood with
  # its front at the lane edge and a target grazed it (docs/pdm.md, fourth pass).
  abort_extra: 0.6    # [m]
  max_gaps: 3         # merge-behind proposals for the first 3 conflicting targets
  # The approach: a 35 m sensing radius shows a 15 m/s target 2.3 s before it reaches the
  # crossing, so until it commits the ego crosses the line at most line_speed (previewed at
  # line_decel): a target appearing then is yielded to without braking beyond nuPlan's
  # -4.05 m/s^2 (docs/pdm.md, "Approach").
  line_speed: 3.0     # [m/s] (stopping from it within stop_overrun takes 2.25 m/s^2)
  line_decel: 2.0     # [m/s^2]

tracker:              # ours: pure pursuit of the offset line (the rule baseline's tracker)
  lookahead_min: 3.0  # [m]
  lookahead_gain: 0.4 # [s]
  lookahead_max: 10.0 # [m]

scorer:
  w_progress: 5.0     # PDM: WEIGHTED_METRICS_WEIGHTS[PROGRESS]
  w_ttc: 5.0          # PDM: WEIGHTED_METRICS_WEIGHTS[TTC]
  w_comfort: 2.0      # PDM: WEIGHTED_METRICS_WEIGHTS[COMFORTABLE]
  progress_min: 0.1   # [m] PDM: PROGRESS_DISTANCE_THRESHOLD
  target_half_length: 2.5  # [m] the targets' size (the env's TrafficConfig)
  target_half_width: 1.0   # [m]
  target_margin: 0.5  # [m] ours: added to a target's half length and half width in the
                      # collision and TTC checks: the targets' velocity noise (sigma_y^2 =
                      # 0.707 m^2/s^2) moves them ~0.5 m off the lane centre
  shoulder: 0.5       # [m] paved beyond the lane edge: the env's offroad_margin, as its score

escape:               # ours: PDM-Closed's emergency brake turned round (docs/pdm.md)
  enabled: true       # tried only when no proposal scores above 0
  comfort_accel: 2.2  # [m/s^2] IDM a of the comfortable escape, tried first (nuPlan: a_lon < 2.40)
  accel_max: 5.0      # [m/s^2] IDM a of the escape (v1's full drive: 5.4 m/s^2)
  lateral_accel: 4.5  # [m/s^2] its turn cap sqrt(this / |k|) (nuPlan's comfort bound: 4.89)
