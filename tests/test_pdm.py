"""The ``pdm`` planner: its configuration, the proposal set, the stop line's virtual leader,
a scene where only yielding is safe, the predict contract, and the shared helpers it added
(dynamics.integrate_actuated_into, scoring.comfortable_rows, driving_direction_compliance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_agents.pdm import PDMPolicy, load_pdm_config
from merge_agents.pdm.proposals import (
    build_proposals,
    committed,
    gap_modes,
    rest_point,
    sensed_targets,
    target_table,
)
from merge_agents.pdm.simulate import (
    MODE_FREE,
    MODE_YIELD,
    REST_SPEED,
    TG_CLEAR,
    idm_accel,
    leader,
    route_coordinate,
)
from merge_agents.registry import make_policy, policy_label
from merge_env import geometry as geo
from merge_env import scoring as sc
from merge_env.config import EnvConfig
from merge_env.dynamics import (
    EULER,
    RK4,
    integrate_actuated,
    integrate_actuated_into,
    v1_vehicle,
)
from merge_env.observation import build_observation, observation_bounds
from merge_env.road_map import RoadMap
from merge_env.traffic import N_TARGET_COLS, T_HEADING, T_VMEAN, T_X, T_Y

V1 = v1_vehicle()


@pytest.fixture(scope="module")
def policy() -> PDMPolicy:
    return PDMPolicy(RoadMap(), vehicle=V1)


def _obs(ego: list[float], targets: list[tuple[float, float]]) -> np.ndarray:
    """An observation built by the env's own builder; targets (x, speed) on road gamma, all
    sensed (a radius of 500 m)."""
    ego = np.asarray(ego, dtype=np.float64)
    tg = np.zeros((len(targets), N_TARGET_COLS))
    for j, (x, v) in enumerate(targets):
        tg[j, T_X], tg[j, T_Y], tg[j, T_HEADING], tg[j, T_VMEAN] = x, geo.GAMMA_Y, 0.0, v
    low, high = observation_bounds(6)
    return build_observation(ego, tg, 6, 500.0, EnvConfig().s_goal, low, high,
                             geo.route_features(ego[3], ego[4]), np.zeros(0))


def _approach(s: float, v: float) -> list[float]:
    return [v, 0.0, 0.0, 0.0, s, 0.5 * math.pi]


# --------------------------------------------------------------------------- configuration


def test_default_config_carries_pdm_closed_public_values() -> None:
    cfg = load_pdm_config()
    assert cfg.idm.speed_fractions == (0.2, 0.4, 0.6, 0.8, 1.0)
    assert (cfg.idm.min_gap, cfg.idm.headway, cfg.idm.accel_max, cfg.idm.decel_comfort,
            cfg.idm.exponent) == (1.0, 1.5, 1.5, 3.0, 10.0)
    assert (cfg.horizon, cfg.control_period, cfg.n_control) == (4.0, 0.1, 40)
    assert (cfg.scorer.w_progress, cfg.scorer.w_ttc, cfg.scorer.w_comfort) == (5.0, 5.0, 2.0)
    assert cfg.lateral_offsets == (0.0, -0.3, 0.3) and cfg.forecast == "cv"
    assert load_pdm_config("default") == cfg


@pytest.mark.parametrize("data, pattern", [
    ({"horizn": 4.0}, r"pdm.horizn: unknown key"),
    ({"idm": {"headway_time": 1.5}}, r"pdm.idm.headway_time: unknown key"),
    ({"lateral_offsets": [0.0, -1.0, 1.0]},
     r"pdm.lateral_offsets must be a finite number in \[-0.5, 0.5\]"),
    ({"lateral_offsets": [0.3, 0.3]}, r"pdm.lateral_offsets must be a list without duplicates"),
    ({"idm": {"speed_fractions": []}}, r"pdm.idm.speed_fractions must be a list of 1 to 10"),
    ({"idm": {"speed_fractions": [0.0, 1.0]}},
     r"pdm.idm.speed_fractions must be a finite number in \(0.0, 1.5\]"),
    ({"idm": {"brake_max": 2.0}}, r"pdm.idm.brake_max must be a finite number in \[3.0, 15.0\]"),
    ({"substep": 0.03}, r"pdm.substep must be a divisor of control_period"),
    ({"horizon": 4.05}, r"pdm.horizon must be a multiple of control_period"),
    ({"integrator": "rk2"}, r"pdm.integrator must be one of \['euler', 'rk4'\]"),
    ({"forecast": "oracle"}, r"pdm.forecast must be one of \['cv', 'kalman'\]"),
    ({"gaps": {"max_gaps": 9}}, r"pdm.gaps.max_gaps must be an integer in \[0, 8\]"),
    ({"gaps": {"abort_extra": 0.1}},
     r"pdm.gaps.abort_extra must be a finite number in \[0.3, 3.0\]"),
    ({"scorer": {"w_progress": 0.0, "w_ttc": 0.0, "w_comfort": 0.0}},
     r"pdm.scorer.w_progress must be weights with a positive sum"),
    ({"escape": {"enabled": "yes"}}, r"pdm.escape.enabled: must be true or false"),
    ({"horizon": "4 s"}, r"pdm.horizon: must be a number"),
])
def test_bad_config_names_the_field_and_range(data: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        load_pdm_config(data)


def test_missing_config_file_is_an_error() -> None:
    with pytest.raises(ValueError, match="pdm config not found"):
        load_pdm_config("/nonexistent/pdm.yaml")


def test_the_kalman_forecast_bridges_a_dropout_that_the_sensed_one_loses() -> None:
    """forecast: kalman plans on the shared filter's tracks: on a noise-free observation they
    are the sensed targets; when a target drops out for a step, its track is predicted on at
    its velocity, while the constant-velocity forecast of the sensed targets loses it."""
    from merge_agents.pdm.policy import make_forecast
    from merge_env.perception import TrackerConfig

    kalman, sensed = make_forecast("kalman", TrackerConfig(dt=0.1)), make_forecast("cv")
    ego = _approach(-8.0, 4.0)
    seen = _obs(ego, [(-30.0, 12.0), (-55.0, 14.0)])
    first = kalman.targets(seen)
    np.testing.assert_allclose(np.sort(first[:, 0]), np.sort(sensed.targets(seen)[:, 0]),
                               atol=1e-5)
    dropped = _obs(ego, [(-55.0 + 1.4, 14.0)])  # 0.1 s later, the first target unseen
    assert sensed.targets(dropped).shape[0] == 1
    bridged = kalman.targets(dropped)
    assert bridged.shape[0] == 2
    near = bridged[np.argmax(bridged[:, 0])]
    assert near[0] == pytest.approx(-30.0 + 1.2, abs=1e-3)  # predicted 0.1 s at 12 m/s
    assert near[2] == pytest.approx(12.0, abs=1e-3)
    with pytest.raises(ValueError, match="pdm.forecast must be one of"):
        make_forecast("oracle")


def test_pdm_with_the_kalman_forecast_still_waits_for_a_target_it_lost_for_a_step() -> None:
    """A 15 m/s target 30 m upstream, the ego rolling up to the line: both forecasts merge
    behind it. One step later it drops out: on the sensed targets the road looks free and the
    plan goes ahead of it; on the filter's tracks the plan still merges behind it."""
    ego = _approach(-2.0, 2.0)
    modes = {}
    for forecast in ("cv", "kalman"):
        pol = PDMPolicy(RoadMap(), {"forecast": forecast}, vehicle=V1)
        slot = pol.new_slot()
        _, _, seen = pol.plan(_obs(ego, [(-30.0, 15.0)]), slot)
        _, _, lost = pol.plan(_obs(ego, []), slot)
        modes[forecast] = (seen.mode, lost.mode)
    assert modes["cv"] == (0, MODE_FREE)
    assert modes["kalman"] == (0, 0)


# --------------------------------------------------------------------------- proposals


def test_proposal_set_is_gap_choice_by_speed_fraction_by_offset() -> None:
    cfg = load_pdm_config()
    # Two targets before the crossing (conflicting), one past it (a leader, not a gap).
    rows = sensed_targets(_obs(_approach(-10.0, 8.0), [(-30.0, 15.0), (-12.0, 12.0),
                                                       (20.0, 14.0)]))
    table, n_conflict = target_table(rows, cfg)
    assert n_conflict == 2
    np.testing.assert_allclose(table[:2, 0], [-12.0, -30.0])  # first to arrive first
    np.testing.assert_allclose(table[0, TG_CLEAR], (2.0 - (-12.0 - 2.5)) / 12.0)
    assert table[2, TG_CLEAR] == 0.0  # already clear
    modes = gap_modes(table, n_conflict, -10.0, cfg)
    assert modes == [MODE_YIELD, 0, 1, MODE_FREE]
    props = build_proposals(modes, 15.0, cfg)
    assert len(props) == 4 * 5 * 3
    combos = {(int(m), round(float(f), 6), round(float(o), 6))
              for m, f, o in zip(props.modes, props.fractions, props.offsets, strict=True)}
    assert len(combos) == 60
    assert set(np.round(props.v0s, 9)) == {3.0, 6.0, 9.0, 12.0, 15.0}
    assert set(props.offsets) == {0.0, -0.3, 0.3}
    assert np.all(props.modes[:15] == MODE_YIELD)
    # A merge-behind proposal shares its yield twin's speed and offset.
    behind = np.flatnonzero(props.modes >= 0)
    tw = props.twins[behind]
    assert np.all(props.modes[tw] == MODE_YIELD)
    np.testing.assert_array_equal(props.fractions[tw], props.fractions[behind])
    np.testing.assert_array_equal(props.offsets[tw], props.offsets[behind])
    assert np.all(props.twins[props.modes < 0] == -1)


def test_committed_ego_and_late_gaps_leave_fewer_choices() -> None:
    cfg = load_pdm_config()
    rows = sensed_targets(_obs(_approach(-10.0, 8.0), [(-12.0, 12.0), (-90.0, 15.0)]))
    table, n_conflict = target_table(rows, cfg)
    # The second target clears only after the 4 s horizon: behind it = yield within it.
    assert gap_modes(table, n_conflict, -10.0, cfg) == [MODE_YIELD, 0, MODE_FREE]
    # Past the stop line by more than stop_overrun, the line is behind: go is the only choice.
    assert gap_modes(table, n_conflict, cfg.gaps.stop_s + cfg.gaps.stop_overrun + 0.1,
                     cfg) == [MODE_FREE]


# --------------------------------------------------------------------------- virtual leader


def test_stop_line_is_a_standing_virtual_leader(policy: PDMPolicy) -> None:
    cfg, sp = policy.config, policy._sp
    table = np.zeros((1, 6))
    table[0, :5] = [-20.0, geo.GAMMA_Y, 10.0, 0.0, 0.0]
    table[0, TG_CLEAR] = (cfg.gaps.clear_x - (-20.0 - 2.5)) / 10.0  # 2.45 s
    s0 = cfg.idm.min_gap
    # Yield: the line at every time; its gap puts the IDM's rest point at stop_s.
    for t in (0.0, 1.0, 3.9):
        gap, v, slack = leader(t, -7.0, MODE_YIELD, table, sp)
        assert gap == pytest.approx(cfg.gaps.stop_s + 7.0 + s0) and v == 0.0
        assert slack == cfg.gaps.stop_overrun
    # Merge behind the target: the line until it clears, then the target itself.
    gap, v, _ = leader(2.0, -7.0, 0, table, sp)
    assert gap == pytest.approx(7.0 + s0) and v == 0.0
    gap, v, slack = leader(3.0, -7.0, 0, table, sp)
    x = -20.0 + 10.0 * 3.0
    assert gap == pytest.approx(geo.ARC_LENGTH + x - geo.C2[0] + 7.0 - 2.5 - 2.5) and v == 10.0
    assert slack == 0.0
    # Go: no line; the target is no leader before it has cleared the crossing.
    assert leader(2.0, -7.0, MODE_FREE, table, sp) == (math.inf, 0.0, 0.0)
    # The line stands for the whole yield proposal: a simulated ego that creeps past the
    # overrun zone meets a negative gap (it brakes) instead of a free road. (Whether the ego
    # is committed, and so has no yield at all, is decided once per plan: gap_modes.)
    s = cfg.gaps.stop_s + cfg.gaps.stop_overrun + 0.5
    gap, v, slack = leader(1.0, s, MODE_YIELD, table, sp)
    assert gap == pytest.approx(cfg.gaps.stop_s - s + s0) and gap < s0 and v == 0.0
    # IDM at rest at the line is in equilibrium; approaching it, it brakes.
    i = cfg.idm
    args = (i.min_gap, i.headway, i.accel_max, i.decel_comfort, i.exponent, i.brake_max)
    assert idm_accel(0.0, 15.0, s0, 0.0, *args) == pytest.approx(0.0)
    assert idm_accel(8.0, 15.0, 10.0, 0.0, *args) < -i.decel_comfort


def test_yield_proposals_stop_at_the_line_in_the_vehicle_model(policy: PDMPolicy) -> None:
    obs = _obs(_approach(-14.0, 9.0), [(-25.0, 15.0), (-35.0, 15.0)])
    slot = policy.new_slot()
    _, _, plan = policy.plan(obs, slot)
    sc_ = plan.scores
    yields = np.flatnonzero(plan.modes == MODE_YIELD)
    assert yields.size == 15
    # Re-simulate to read the yield trajectories: they stop with the centre at the line.
    from merge_agents.pdm.proposals import build_proposals as bp

    props = bp([MODE_YIELD], 15.0, policy.config)
    table, _ = target_table(sensed_targets(obs), policy.config)
    from merge_agents.pdm.simulate import simulate_proposals

    states, _, route_s, _, _, _ = simulate_proposals(
        np.asarray(obs[:6], dtype=float), np.zeros(2), policy._p, props.offsets, props.v0s,
        props.modes, props.twins, props.siblings, table, policy._preview, policy._sp, 0.0)
    # Never past the overrun zone; by the end of the 4 s (nearly) at rest.
    g = policy.config.gaps
    assert np.all(route_s.max(axis=1) <= g.stop_s + g.stop_overrun + 0.1)
    assert np.all(route_s[:, -1] >= g.stop_s - 1.5)
    assert np.all(states[:, -1, 0] < 1.2)
    assert np.all(sc_.no_collision[yields] == 1.0)


@pytest.mark.parametrize("scene", ["approach", "at the line", "in the turn", "on gamma"])
def test_shared_steps_give_the_numbers_of_simulating_every_proposal(
        policy: PDMPolicy, scene: str) -> None:
    """Copying the steps of the twin (until its target clears) and of the sibling (while
    the speed cap binds both desired speeds) is exact: the arrays equal those of simulating
    every proposal on its own, bit for bit. In the approach scenes the cap binds, so sibling
    steps coincide (the copying path is the one taken there)."""
    from merge_agents.pdm.simulate import simulate_proposals

    ego = {"approach": _approach(-14.0, 9.0), "at the line": _approach(-1.0, 3.0),
           "in the turn": [5.0, 0.0, 0.4, 3.2, 2.6, 0.9], "on gamma": [9.0, 0.0, 0.0, 12.0,
                                                                     7.0, 0.0]}[scene]
    obs = _obs(ego, [(-12.0, 12.0), (-40.0, 14.0)])
    cfg = policy.config
    table, n_conflict = target_table(sensed_targets(obs), cfg)
    s_ego = float(geo.route_features(ego[3], ego[4])[4])
    props = build_proposals(gap_modes(table, n_conflict, s_ego, cfg, math.hypot(*ego[:2])),
                            15.0, cfg)
    assert np.any(props.siblings >= 0)
    none = np.full(len(props), -1, dtype=np.int64)
    args = (np.asarray(ego, dtype=float), np.array([200.0, 0.05]), policy._p, props.offsets,
            props.v0s, props.modes)
    tail = (table, policy._preview, policy._sp, -0.5)
    alone = simulate_proposals(*args, none, none, *tail)
    shared = simulate_proposals(*args, props.twins, props.siblings, *tail)
    for result in (shared, simulate_proposals(*args, props.twins, none, *tail),
                   simulate_proposals(*args, none, props.siblings, *tail)):
        for a, b in zip(result, alone, strict=True):
            np.testing.assert_array_equal(a, b)
    if scene in ("approach", "at the line"):  # capped by the line speed: fractions coincide
        states = shared[0]
        sb = props.siblings[props.siblings >= 0]
        assert np.any(np.all(states[props.siblings >= 0, 1] == states[sb, 1], axis=1))


# --------------------------------------------------------------------------- decisions


def test_only_the_yield_is_safe_in_a_dense_stream(policy: PDMPolicy) -> None:
    # A stream of 15 m/s targets 14 m apart (9 m, 0.6 s bumper gaps) crossing now, the ego
    # rolling up to the line at 2 m/s, 2 m before it: going now meets the first, merging
    # behind any of the first three meets the next within the 4 s horizon.
    stream = [(-3.0 - 14.0 * k, 15.0) for k in range(6)]
    obs = _obs(_approach(-2.0, 2.0), stream)
    action, _ = policy.predict(obs, episode_start=np.array([True]))
    plan = policy.last_plan
    s = plan.scores
    assert plan.mode == MODE_YIELD and plan.score > 0.0 and not plan.escape
    others = plan.modes != MODE_YIELD
    assert set(plan.modes[others]) == {0, 1, 2, MODE_FREE}
    # Every other proposal collides or comes within nuPlan's TTC bound of a target.
    assert np.all((s.no_collision[others] == 0.0) | (s.ttc[others] == 0.0))
    yields = ~others
    assert np.all(s.no_collision[yields] == 1.0) and np.all(s.ttc[yields] == 1.0)
    force = policy._action_map.to_physical(action)[0]
    assert force < 0.0  # braking for the line


def test_empty_road_goes(policy: PDMPolicy) -> None:
    obs = _obs(_approach(-12.0, 8.0), [])
    policy.predict(obs, episode_start=np.array([True]))
    plan = policy.last_plan
    assert plan.mode == MODE_FREE and plan.score > 0.8
    assert plan.states[-1, 4] > plan.states[0, 4] + 12.0  # it plans to drive on


def test_an_ego_stopped_at_the_end_of_the_overrun_zone_may_still_wait() -> None:
    cfg = load_pdm_config()
    g = cfg.gaps
    rows = sensed_targets(_obs(_approach(-10.0, 8.0), [(-12.0, 12.0)]))
    table, n_conflict = target_table(rows, cfg)
    end = g.stop_s + g.stop_overrun
    s = end + 0.5 * g.hold_extra
    # Stopped (or nearly) just past the zone: the yield is still a choice, resting where it is.
    assert not committed(s, 0.5 * g.hold_speed, cfg)
    assert gap_modes(table, n_conflict, s, cfg, 0.5 * g.hold_speed)[0] == MODE_YIELD
    assert rest_point(s, cfg) == pytest.approx(s)
    # Stopped a little beyond the rest point's limit (a late yield): it still waits, resting
    # at the limit.
    s2 = end + 0.5 * (g.hold_extra + g.hold_limit)
    assert not committed(s2, 0.0, cfg)
    assert rest_point(s2, cfg) == pytest.approx(end + g.hold_extra)
    # Still braking into that stop (a late yield), slowly: it keeps its yield.
    assert not committed(s2, 0.5 * g.hold_speed, cfg, accel=-1.0)
    # Driving off from there (the last command accelerates): it has decided, only go. Else
    # every go it gives up stops it further on, until its front stands at road gamma's lane
    # edge (random seeds 708, 500251, 500448, 600303, 600359, 600471).
    assert committed(s2, 0.5 * g.hold_speed, cfg, accel=0.25)
    assert gap_modes(table, n_conflict, s2, cfg, 0.5 * g.hold_speed, 0.25) == [MODE_FREE]
    assert not committed(s2, 0.0, cfg, accel=0.25)  # a command that has not moved it yet
    assert not committed(s, 0.5 * g.hold_speed, cfg, accel=0.25)  # within the rest zone
    # Driving off just past the zone, where a stop still ends abort_extra short: it may still
    # give the go up (seeds 700134, 700200: a target it was creeping behind came closer).
    v = 0.85
    s3 = end + g.abort_extra - v * v / (2.0 * cfg.idm.decel_comfort) - 0.01
    assert s3 > end + g.hold_extra
    assert not committed(s3, v, cfg, accel=0.25)
    assert committed(s3 + 0.02, v, cfg, accel=0.25)
    # Moving faster there, or beyond hold_limit at any speed: committed, only go.
    assert committed(s, 2.0 * g.hold_speed, cfg)
    assert gap_modes(table, n_conflict, end + g.hold_limit + 0.1, cfg, 0.0) == [MODE_FREE]
    # Before the line the rest point is the line.
    assert rest_point(-5.0, cfg) == g.stop_s


def test_a_stopped_ego_in_the_zone_waits_for_a_crossing_target(policy: PDMPolicy) -> None:
    # The ego creeping at the end of the overrun zone (its front 1 m short of road gamma's
    # lane), a 12.5 m/s target 10 m before the crossing and an 11.3 m/s one 33 m back (seed
    # 10 of `random`, t = 4.2 s, where the episode escaped from rest at 5 m/s^2): the yield
    # proposals stay behind their line (test_stop_line_is_a_standing_virtual_leader) and are
    # safe, so the ego waits.
    g = policy.config.gaps
    x, y, h = geo.point_at_s(g.stop_s + g.stop_overrun - 0.1)
    obs = _obs([0.3, 0.0, 0.0, x, y, h], [(-10.0, 12.5), (-33.0, 11.3)])
    slot = policy.new_slot()
    slot.a_prev = -0.5  # it was braking gently to its stop
    cmd, _, plan = policy.plan(obs, slot)
    assert not plan.escape and plan.mode != MODE_FREE and plan.score > 0.0
    yields = plan.modes == MODE_YIELD
    assert np.all(plan.scores.score[yields] > 0.0) and np.all(plan.scores.no_collision[yields])
    assert cmd[0] <= 0.0  # holding (it waits for the first target, or both)


def test_commands_are_jerk_limited_and_the_line_speed_holds(policy: PDMPolicy) -> None:
    cfg = policy.config
    # From coasting, the first command moves at most jerk_max * dt (no target: no emergency).
    obs = _obs(_approach(-18.0, 10.5), [])
    slot = policy.new_slot()
    cmd, _, plan = policy.plan(obs, slot)
    a0 = 2.0 * cmd[0] / policy.vehicle.mass
    assert abs(a0) <= cfg.idm.jerk_max * cfg.control_period + 1e-9
    # Closed loop on the policy's own vehicle model (the env's car): the approach above the
    # preview still crosses the stop line at about line_speed, and within the band every
    # command step is jerk-limited.
    from merge_env.dynamics import integrate_actuated

    x = np.asarray(obs[:6], dtype=float)
    applied = np.zeros(2)
    accels, s_line_speed, moving = [0.0], None, []
    for _ in range(40):
        o = _obs(list(x), [])
        cmd, applied_next, _ = policy.plan(o, slot)
        a = 2.0 * cmd[0] / policy.vehicle.mass
        slot.applied, slot.a_prev = applied_next.copy(), a
        accels.append(a)
        moving.append(x[0] >= REST_SPEED)  # at rest the brake command is not the car's
        x, applied = integrate_actuated(x, applied, cmd, policy._p, 0.005, 20, 1)
        s = geo.route_features(x[3], x[4])[4]
        if s_line_speed is None and s >= cfg.gaps.stop_s:
            s_line_speed = math.hypot(x[0], x[1])
    assert s_line_speed is not None and s_line_speed <= cfg.gaps.line_speed + 0.3
    steps = np.diff(accels)
    inside = (np.array(accels[1:]) >= -cfg.idm.jerk_band_decel) & np.array(moving)
    assert np.all(np.abs(steps[inside]) <= cfg.idm.jerk_max * cfg.control_period + 1e-6)


def test_a_car_at_rest_starts_from_zero_acceleration_after_braking_hard(
        policy: PDMPolicy) -> None:
    """At rest the brake's command is not the car's acceleration: after a hard stop the jerk
    limit starts from 0 (the car's), not from the -6.6 m/s^2 it braked with. Before, the
    ego stood for 2.6 s (-6.6 at 2.5 m/s^3) while its go plan needed it to drive, and waited
    on with its nose at road gamma's lane (random seeds 682, 915, 994, 500427)."""
    cfg = policy.config
    obs = _obs([0.0, 0.0, 0.0, 0.0, cfg.gaps.stop_s + 0.5, 0.5 * math.pi], [])  # empty road
    after_hard_stop, calm = policy.new_slot(), policy.new_slot()
    after_hard_stop.a_prev, after_hard_stop.applied = -6.6, np.array([-7000.0, 0.0])
    calm.applied = np.array([-7000.0, 0.0])
    cmd_hard, _, plan = policy.plan(obs, after_hard_stop)
    cmd_calm, _, _ = policy.plan(obs, calm)
    assert plan.mode == MODE_FREE
    np.testing.assert_array_equal(cmd_hard, cmd_calm)
    a0 = 2.0 * cmd_hard[0] / policy.vehicle.mass
    assert 0.0 < a0 <= cfg.idm.jerk_max * cfg.control_period + 1e-9  # drives off, jerk-limited
    # A car still rolling brakes on from its command (the limit holds above REST_SPEED).
    rolling = policy.new_slot()
    rolling.a_prev = -6.6
    cmd_rolling, _, _ = policy.plan(_obs([2.0, 0.0, 0.0, 0.0, cfg.gaps.stop_s + 0.5,
                                          0.5 * math.pi], []), rolling)
    assert 2.0 * cmd_rolling[0] / policy.vehicle.mass <= -6.6 + cfg.idm.jerk_max * 0.1 + 1e-9


def test_the_comfortable_escape_is_tried_before_the_hard_one(policy: PDMPolicy) -> None:
    e = policy.config.escape
    x, y, h = geo.point_at_s(3.0)  # committed, in the turn
    # A 15 m/s target 40 m back: going at the committed IDM does not clear it within the
    # horizon, the comfortable escape does.
    obs = _obs([3.5, 0.0, 0.0, x, y, h], [(-40.0, 15.0)])
    _, _, plan = policy.plan(obs, policy.new_slot())
    assert plan.escape and plan.escape_accel == e.comfort_accel and plan.score > 0.0
    # 35 m back at 2.5 m/s, nothing scores: the hard escape, which stays clear longest.
    obs = _obs([2.5, 0.0, 0.0, x, y, h], [(-35.0, 15.0)])
    _, _, plan = policy.plan(obs, policy.new_slot())
    assert plan.escape and plan.escape_accel == e.accel_max


def test_predict_contract_batches_and_registry(policy: PDMPolicy) -> None:
    obs = np.stack([_obs(_approach(-12.0, 8.0), []),
                    _obs(_approach(-9.0, 6.0), [(-8.0, 15.0), (-18.0, 15.0)])])
    actions, state = policy.predict(obs, episode_start=np.array([True, True]))
    assert actions.shape == (2, 2) and state is None
    assert np.all(np.abs(actions) <= 1.0) and np.all(np.isfinite(actions))
    single, _ = policy.predict(obs[0])
    assert single.shape == (2,)
    built = make_policy("pdm", RoadMap(), vehicle=V1)
    assert isinstance(built, PDMPolicy) and built.vehicle == V1
    assert policy_label("pdm:default") == "pdm:default"


# --------------------------------------------------------------------------- shared helpers


@pytest.mark.parametrize("method", [EULER, RK4])
def test_in_place_integration_equals_integrate_actuated(method: int) -> None:
    rng = np.random.default_rng(3)
    p = V1.as_array()
    work = np.empty((5, 6))
    for _ in range(10):
        x = np.array([rng.uniform(0, 15), rng.normal(0, 0.3), rng.normal(0, 0.2), 0.0, -10.0,
                      1.57])
        a = np.array([rng.uniform(-11000, 6000), rng.uniform(-0.6, 0.6)])
        c = np.array([rng.uniform(-11000, 6000), rng.uniform(-0.6, 0.6)])
        xr, ar = integrate_actuated(x, a, c, p, 0.005, 20, method)
        xi, ai = x.copy(), a.copy()
        integrate_actuated_into(xi, ai, c, p, 0.005, 20, method, work)
        np.testing.assert_array_equal(xi, xr)
        np.testing.assert_array_equal(ai, ar)


def test_comfortable_rows_equals_comfort_terms_per_row() -> None:
    rng = np.random.default_rng(0)
    n = 41
    rows = []
    for scale in (0.2, 0.8, 1.5, 3.0):
        a_lon = np.cumsum(rng.normal(0, scale * 0.3, n))
        a_lat = rng.normal(0, scale, n)
        # A heading that winds past +-pi (the filters unwrap it), wrapped as the state is.
        heading = np.cumsum(rng.normal(0.3 * scale, 0.05 * scale, n)) * 0.1 + 3.0
        rows.append((a_lon, a_lat, np.angle(np.exp(1j * heading))))
    a_lon, a_lat, hd = (np.stack(r) for r in zip(*rows, strict=True))
    got = sc.comfortable_rows(a_lon, a_lat, hd, 0.1)  # comfort_terms' series, from reset
    for i in range(len(rows)):
        ego = np.zeros((n, 6))
        ego[:, 5] = hd[i]
        traj = sc.Trajectory(time=np.arange(n) * 0.1, ego=ego, targets=np.zeros((n, 0, 7)),
                             route_s=np.zeros(n), speed=np.zeros(n), region=np.ones(n),
                             accel_lon=a_lon[i], accel_lat=a_lat[i], yaw_accel=np.zeros(n),
                             tyre_utilisation=np.zeros((n, 2)), collision=False, offroad=False)
        assert got[i] == sc.is_comfortable(sc.comfort_terms(traj, 0.1)[0])
    assert got.any() and not got.all()


def test_driving_direction_compliance_thresholds() -> None:
    forward = np.linspace(0.0, 20.0, 41)
    assert sc.driving_direction_compliance(forward) == 1.0
    back3 = np.concatenate([forward[:20], forward[19] - np.linspace(0.0, 3.0, 21)[1:]])
    assert sc.driving_direction_compliance(back3) == 0.5
    back8 = np.concatenate([forward[:20], forward[19] - np.linspace(0.0, 8.0, 21)[1:]])
    assert sc.driving_direction_compliance(back8) == 0.0


def test_route_coordinate_in_the_turn_matches_route_features() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        s_true = rng.uniform(0.2, geo.ARC_LENGTH - 0.2)
        px, py, h = geo.point_at_s(s_true)
        d = rng.uniform(-1.0, 1.0)
        x, y = px - d * math.sin(h), py + d * math.cos(h)
        if geo.region_of(x, y) != geo.REGION_TURN:
            continue
        feat = geo.route_features(x, y)
        s, head, region = route_coordinate(x, y, s_true + rng.uniform(-0.8, 0.8))
        assert region == feat[5]
        assert abs(s - feat[4]) < 5e-3 and abs(head - feat[2]) < 2e-3


# --------------------------------------------------------------------------- benchmark


def test_benchmark_times_every_step_and_reports_outcomes() -> None:
    from merge_eval.bench.pdm import run_pdm_benchmark

    out = run_pdm_benchmark(random_episodes=0, with_mpc=False)
    pdm = out["pdm"]
    assert set(pdm["outcomes"]) == {"paper-1:0", "paper-2:0"}
    # paper-1 yields to both targets and arrives; no collision in either.
    assert pdm["outcomes"]["paper-1:0"]["success"]
    assert not any(o["collision"] for o in pdm["outcomes"].values())
    steps = sum(round(o["time_s"] / 0.1) for o in pdm["outcomes"].values())
    assert pdm["steps"] == steps
    for clock in ("wall", "cpu"):
        f = pdm[clock]
        assert 0.0 < f["median_ms"] <= f["p95_ms"] <= f["p99_ms"] <= f["max_ms"]
    assert "mpc" not in out and out["env_id"] == "merge_env/RightTurn-v2"
