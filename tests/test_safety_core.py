"""The safety core (merge_env.safety, docs/safety-core.md) on constructed scenes: the rollouts
against the car executing the same controllers, the stop line, a biased friction estimate, the
occupancy's classes, the phantom, check_action, the fail-safe choice and its errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env.config import TrafficConfig, load_env_config
from merge_env.dynamics import P_MU, integrate_actuated
from merge_env.safety import occupancy as occ
from merge_env.safety.capability import route_state, stop_line_start
from merge_env.safety.choice import choose_failsafe
from merge_env.safety.route import (
    LANE_LOW_EDGE,
    front_edge_y,
    stop_line_s,
    target_in_gamma_lane,
)
from merge_env.safety.verifier import FailSafeConfig, FailSafeVerifier, TargetSet

V2 = load_env_config(None, 2)
IDM = TrafficConfig(behaviour="idm")


@pytest.fixture(scope="module")
def ver() -> FailSafeVerifier:
    return FailSafeVerifier.from_env_config(V2, TrafficConfig(), phantom=False)


def _execute(ver: FailSafeVerifier, kind: str, ego: np.ndarray, applied: np.ndarray,
             targets: TargetSet, mu_true: float, mu_hat: float, duration: float
             ) -> np.ndarray:
    """The fail-safe controller executed step by step on the env's car (its integrator and
    substep, friction ``mu_true``): the states every control step."""
    vp = ver.vehicle.as_array()
    vp[P_MU] = mu_true
    x, u = ego.copy(), applied.copy()
    out, t = [x.copy()], 0.0
    n = V2.substeps_per_step
    while t < duration - 1e-9:
        a = (ver.stop_action(x, mu_hat) if kind == "stop"
             else ver.clear_action(x, targets, mu_hat, t0=t))
        x, u = integrate_actuated(x, u, ver.action_map.to_physical(a), vp, V2.substep, n, 1)
        out.append(x.copy())
        t += V2.dt
    return np.array(out)


def test_the_constructor_reads_the_env() -> None:
    cfg = dataclasses.replace(V2, sensing_radius=80.0, dt=0.05, integrator="euler")
    v = FailSafeVerifier.from_env_config(cfg, IDM)
    assert v.sensing_radius == 80.0 and v.phantom and v.dt == 0.05
    assert v.params["control_dt"] == 0.05 and v.behaviour == "idm"
    assert v.params["b_max"] == pytest.approx(min(IDM.max_decel, cfg.vehicle.mu * 9.81))
    assert not FailSafeVerifier.from_env_config(cfg, IDM, phantom=False).phantom


@pytest.mark.parametrize("kind", ["stop", "clear"])
def test_the_rollout_is_what_the_car_does_executing_the_controller(ver, kind) -> None:
    """The verifier's trace and the controller run on the env's car (finer substep, the road
    at (1 - margin) mu_hat as the rollout assumes) agree to a few centimetres."""
    ego, applied = route_state(-12.0, 9.0), np.zeros(2)
    mu_road = (1.0 - ver.config.mu_margin) * 1.0
    rows = ver.trace(ego, applied, TargetSet.empty())[kind]
    run = _execute(ver, kind, ego, applied, TargetSet.empty(), mu_road, 1.0, rows[-1, 0])
    step = int(round(V2.dt / ver.config.check_dt))
    sampled = rows[::step, 4:6]
    n = min(len(sampled), len(run))
    assert np.max(np.hypot(*(sampled[:n] - run[:n, 3:5]).T)) < 0.05


@pytest.mark.parametrize("speed", [4.0, 8.0, 12.0])
def test_stop_is_verified_only_where_the_car_stops_short_of_the_lane(ver, speed) -> None:
    line = float(stop_line_s(V2.vehicle.half_length, V2.vehicle.half_width))
    for before, expect in ((speed * speed / 7.0 + 1.0, True), (0.5, False)):
        ego = route_state(line - before, speed)
        v = ver.verify(ego, None, TargetSet.empty())
        assert v.stop_safe is expect
        assert ver.can_stop(ego, None) is expect
        if expect:
            assert v.stop_front_y <= LANE_LOW_EDGE
        else:  # it runs into the lane, or (fast into the turn) wide off the road
            assert v.stop_reason in ("stop line", "off road")


@pytest.mark.parametrize("mu_true", [0.9, 0.85])
def test_a_stop_verified_at_mu_hat_stops_before_the_line_on_a_worse_road(ver, mu_true) -> None:
    """The one margin: the road may be 10 % worse than mu_hat (0.85: beyond it, the
    controller's headroom still absorbs it)."""
    line = float(stop_line_s(V2.vehicle.half_length, V2.vehicle.half_width))
    ego = route_state(line - 9.0, 10.0)
    assert ver.verify(ego, None, TargetSet.empty()).stop_safe
    run = _execute(ver, "stop", ego, np.zeros(2), TargetSet.empty(), mu_true, 1.0, 4.0)
    assert max(front_edge_y(r[4], r[5], V2.vehicle.half_length, V2.vehicle.half_width)
               for r in run) <= LANE_LOW_EDGE
    assert math.hypot(*run[-1, :2]) < 0.1


def test_a_follower_too_close_is_an_overlap_and_a_far_one_is_not(ver) -> None:
    ego, applied = stop_line_start(ver, 0.0)
    near = TargetSet.from_arrays([[float(ego[3]) - 25.0, geo.GAMMA_Y, 15.0, 0.0]])
    far = TargetSet.from_arrays([[float(ego[3]) - 60.0, geo.GAMMA_Y, 15.0, 0.0]])
    v_near, v_far = ver.verify(ego, applied, near), ver.verify(ego, applied, far)
    assert not v_near.clear_safe and v_near.clear_reason == "overlap"
    assert v_near.clear_target == 0
    assert v_far.clear_safe and v_far.clear_reason == "ok"


def test_an_idm_leader_that_may_brake_holds_clear_back_and_a_free_one_does_not() -> None:
    """IDM class: a leader closing on a slow target of its own brakes (its rear edge follows
    the IDM behind that target); a free leader keeps its speed, so clear may follow it."""
    ver = FailSafeVerifier.from_env_config(V2, IDM, phantom=False)
    ego, applied = stop_line_start(ver, 0.0)
    x = float(ego[3])
    leader = [x + 8.0, geo.GAMMA_Y, 12.0, 0.0]
    its_leader = [x + 22.0, geo.GAMMA_Y, 2.0, 0.0]
    free = ver.verify(ego, applied, TargetSet.from_arrays([leader]))
    chained = ver.verify(ego, applied, TargetSet.from_arrays([leader, its_leader]))
    assert free.clear_safe
    assert not chained.clear_safe
    m = np.array([leader, its_leader])
    assert list(occ.free_targets(m, np.zeros(2), 100.0, math.inf)) == [False, True]
    assert list(occ.free_targets(m, np.zeros(2), 100.0, x + 100.0)) == [False, False]


def test_the_idm_front_edge_speeds_up_to_the_limit_and_the_rear_brakes_at_b_max() -> None:
    means = np.array([[0.0, geo.GAMMA_Y, 10.0, 0.0], [40.0, geo.GAMMA_Y, 12.0, 0.0]])
    covs, heads = np.zeros((2, 4, 4)), np.zeros(2)
    i = IDM.idm
    idm = np.array([i.a_max, i.b_comf, i.headway, i.s0, i.delta])
    rear, front, v_rear, v_front = occ.band_tables(
        means, covs, heads, occ.CLASS_IDM, 4.5, idm, 5.0, 3.0, 15.0, 9.81, 100.0, math.inf,
        occ.NOISE_STEP, 100)
    assert v_front[1, -1] == v_rear[1, -1] == 12.0  # free: keeps its speed
    assert front[1, -1] == pytest.approx(12.0 * 10.0)
    # behind it: up towards the limit as the widening gap allows, braking as the closing
    # one forces (the IDM bounded by its leader's edges), never the simple bound's b_max stop
    assert 12.0 < v_front[0, -1] <= 15.0 and 0.0 < v_rear[0, -1] < 10.0
    no_leader = occ.band_tables(means[:1], covs[:1], heads[:1], occ.CLASS_IDM, 4.5, idm, 5.0,
                                3.0, 15.0, 9.81, 100.0, 50.0, occ.NOISE_STEP, 100)
    assert no_leader[2][0, -1] == 0.0  # its lane ahead unseen: the simple bound


def test_the_phantom_sits_at_the_sensing_radius_and_blocks_a_blind_merge() -> None:
    """On by default: at the paper's 35 m nothing upstream is verified from the stop line; at
    v2's 150 m an empty road is."""
    near = FailSafeVerifier.from_env_config(dataclasses.replace(V2, sensing_radius=35.0), IDM)
    far = FailSafeVerifier.from_env_config(V2, IDM)
    ego, applied = stop_line_start(far, 0.0)
    tg = far.with_phantom(ego, TargetSet.empty())
    assert len(tg) == 1
    assert math.hypot(tg.means[0, 0] - ego[3], tg.means[0, 1] - ego[4]) == pytest.approx(150.0)
    assert tg.means[0, 2] == V2.speed_limit
    assert not near.verify(ego, applied, TargetSet.empty()).clear_safe
    assert far.verify(ego, applied, TargetSet.empty()).clear_safe


def test_check_action_rejects_a_step_that_loses_every_way_out(ver) -> None:
    line = float(stop_line_s(V2.vehicle.half_length, V2.vehicle.half_width))
    ego = route_state(line - 4.0, 6.0)
    follower = TargetSet.from_arrays([[float(ego[3]) - 20.0, geo.GAMMA_Y, 14.0, 0.0]])
    assert ver.check_action(ego, None, np.array([-1.0, 0.0]), follower).safe
    chk = ver.check_action(ego, None, np.array([1.0, 0.0]), follower, need="both")
    assert not chk.safe and not chk.verdict.clear_safe
    assert chk.state[3:5].tolist() != ego[3:5].tolist()


def test_the_choice_of_fail_safe(ver) -> None:
    # 1 m short of the geometric stop line: a standing car there is clear of a target's lane
    # band (its lateral noise at k sigma reaches 0.4 m past the lane's edge).
    ego, applied = stop_line_start(ver, 0.0, 1.0)
    x = float(ego[3])
    empty, close = TargetSet.empty(), TargetSet.from_arrays([[x - 20.0, geo.GAMMA_Y, 14, 0]])
    both = choose_failsafe(ver, ego, applied, empty, 1.0, committed=False)
    assert both.mode == "stop" and both.verified and not both.committed
    go = choose_failsafe(ver, ego, applied, empty, 1.0, committed=False, prefer="clear")
    assert go.mode == "clear" and go.committed
    held = choose_failsafe(ver, ego, applied, close, 1.0, committed=True)
    assert held.mode == "stop" and held.verified and not held.committed  # uncommits
    # In the lane, slow, a fast follower close behind: nothing verified, no way to stop short.
    inside = route_state(geo.ARC_LENGTH - 2.0, 3.0)
    tail = TargetSet.from_arrays([[float(inside[3]) - 12.0, geo.GAMMA_Y, 15.0, 0.0]])
    last = choose_failsafe(ver, inside, None, tail, 1.0, committed=True)
    assert not last.verified and last.mode == "clear"
    np.testing.assert_allclose(last.action, last.verdict.clear_action)


def test_target_in_gamma_lane_is_one_rule() -> None:
    assert target_in_gamma_lane(geo.GAMMA_Y + 2.4, 0.1)
    assert not target_in_gamma_lane(geo.GAMMA_Y + 2.6, 0.0)
    assert not target_in_gamma_lane(geo.GAMMA_Y, 0.6)


def test_bad_inputs_name_the_field(ver) -> None:
    ego = route_state(-5.0, 5.0)
    with pytest.raises(ValueError, match="ego"):
        ver.verify(np.zeros(5), None, TargetSet.empty())
    with pytest.raises(ValueError, match="mu_hat"):
        ver.verify(ego, None, TargetSet.empty(), mu_hat=-1.0)
    with pytest.raises(ValueError, match="need"):
        ver.verify(ego, None, TargetSet.empty(), need="all")
    with pytest.raises(ValueError, match="action"):
        ver.check_action(ego, None, np.array([np.nan, 0.0]), TargetSet.empty())
    with pytest.raises(ValueError, match="means"):
        TargetSet(np.zeros((2, 3)), np.zeros((2, 4, 4)), np.zeros(2))
    with pytest.raises(ValueError, match="mu_margin"):
        FailSafeConfig(mu_margin=1.5)
    with pytest.raises(ValueError, match="prefer"):
        choose_failsafe(ver, ego, None, TargetSet.empty(), 1.0, False, prefer="wait")
