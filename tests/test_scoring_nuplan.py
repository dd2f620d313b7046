"""Each score term against a value computed by hand from nuPlan's definitions
(nuplan-devkit, nuplan/planning/metrics/), on short constructed trajectories: the speed term
with an early success, the smoothed a_lon bound, the yaw rate from an unwrapped heading, and
at-fault versus not-at-fault contacts (docs/metrics.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env import scoring as sc
from merge_env import surrogate_safety as ss
from merge_env.traffic import N_TARGET_COLS, T_HEADING, T_VMEAN, T_X, T_Y

DT = 0.1
EGO_L, EGO_W, REAR_AXLE = 2.5, 1.0, 1.738  # the paper car's half sizes, CoG to rear axle [m]


def _traj(ego: np.ndarray, targets: np.ndarray | None = None, *,
          speed: np.ndarray | None = None, a_lon: np.ndarray | None = None,
          collision: bool = False, success: bool = False) -> sc.Trajectory:
    n = ego.shape[0]
    if targets is None:
        targets = np.zeros((n, 0, N_TARGET_COLS))
    feats = [geo.route_features(e[3], e[4]) for e in ego]
    zeros = np.zeros(n)
    return sc.Trajectory(
        time=np.arange(n) * DT, ego=ego, targets=targets,
        route_s=np.array([f[4] for f in feats]),
        speed=np.hypot(ego[:, 0], ego[:, 1]) if speed is None else speed,
        region=np.array([f[5] for f in feats], dtype=np.int64),
        accel_lon=zeros if a_lon is None else a_lon, accel_lat=zeros, yaw_accel=zeros,
        tyre_utilisation=np.zeros((n, 2)), collision=collision, offroad=False,
        success=success)


def _gamma_ego(x: np.ndarray, v: float) -> np.ndarray:
    ego = np.zeros((x.size, 6))
    ego[:, 0], ego[:, 3], ego[:, 4] = v, x, geo.GAMMA_Y
    return ego


# --------------------------------------------------------------------------- speed


def test_speed_compliance_of_an_early_success_counts_over_the_time_limit():
    # 4 s to the goal (41 samples), 2 m/s over the 15 m/s limit for the first 20 samples.
    # nuPlan: 1 - sum(overspeed) dt / (2.23 m/s * scenario duration); the scenario lasts the
    # time limit (25 s); the credited rest is driven at the limit, so it adds no overspeed:
    # 1 - 20 * 2 * 0.1 / (2.23 * 25) = 1 - 4 / 55.75.
    n = 41
    speed = np.where(np.arange(n) < 20, 17.0, 15.0)
    ego = _gamma_ego(np.linspace(10.0, 70.0, n), 15.0)
    p = sc.ScoringParams(time_limit=25.0)
    expected = 1.0 - 4.0 / 55.75
    _, _, compliance = sc.speed_terms(np.arange(n) * DT, speed, 15.0, DT, p.time_limit)
    assert compliance == pytest.approx(expected, rel=1e-12)
    rec = sc.episode_metrics(_traj(ego, speed=speed, success=True), p)
    assert rec["score_terms"]["speed_limit_compliance"] == pytest.approx(expected, rel=1e-12)
    # Over the episode's own 4 s it would be 1 - 4 / 8.92: the bug this replaces.
    _, _, own = sc.speed_terms(np.arange(n) * DT, speed, 15.0, DT)
    assert own == pytest.approx(1.0 - 4.0 / 8.92, rel=1e-12)
    # The progress term credits the same success with the rest of the 25 s at the limit.
    assert rec["progress_m"] == pytest.approx(
        _traj(ego).route_s[-1] - _traj(ego).route_s[0] + 15.0 * (25.0 - 4.0))


def test_progress_ratio_floors_both_sides_at_2_m():
    # ego_progress_along_expert_route: min(1, max(ego, 2) / max(expert, 2)); 0 below -2 m.
    assert sc.progress_ratio(122.0, 244.0) == 0.5
    assert sc.progress_ratio(0.5, 100.0) == 0.02  # floored at 2 m: 2 / 100
    assert sc.progress_ratio(-1.0, 100.0) == 0.02 and sc.progress_ratio(-2.5, 100.0) == 0.0
    assert sc.progress_ratio(1.0, 1.0) == 1.0  # a reference under 2 m: both floored
    assert sc.progress_ratio(300.0, 244.0) == 1.0


# --------------------------------------------------------------------------- comfort


def test_smoothed_lon_accel_bound_on_a_one_sample_spike():
    # a_lon = 1 m/s^2 with one sample at 3 m/s^2 (raw: above the 2.40 bound). nuPlan smooths
    # with savgol_filter(window 8, quadratic): inside the series each output is the
    # least-squares quadratic over 8 samples evaluated at the window's centre, sample offsets
    # x = +-0.5, +-1.5, +-2.5, +-3.5, weights (S4 - S2 x^2) / (S0 S4 - S2^2) with S0 = 8,
    # S2 = 42, S4 = 388.5: (388.5 - 42 x^2) / 1344 = 0.28125, 0.21875, 0.09375, -0.09375.
    # The spike (2 m/s^2 above the rest, far from both edges) peaks at 1 + 2 * 0.28125 and
    # dips to 1 - 2 * 0.09375.
    n = 41  # 41 samples from reset, the spike at the 17th
    a = np.ones(n)
    a[16] = 3.0
    ego = _gamma_ego(20.0 + 10.0 * np.arange(n) * DT, 10.0)
    terms, raw = sc.comfort_terms(_traj(ego, a_lon=a), DT)
    assert raw["raw_max_lon_accel"] == 3.0 > sc.COMFORT_BOUNDS["max_lon_accel"]
    w_half = (388.5 - 42.0 * 0.25) / 1344.0
    w_far = (388.5 - 42.0 * 3.5 ** 2) / 1344.0
    assert w_half == 0.28125 and w_far == -0.09375
    assert terms["max_lon_accel"] == pytest.approx(1.0 + 2.0 * w_half, abs=1e-8)
    assert terms["min_lon_accel"] == pytest.approx(1.0 + 2.0 * w_far, abs=1e-8)
    assert terms["max_lon_accel"] < sc.COMFORT_BOUNDS["max_lon_accel"]
    # A sustained 3 m/s^2 (15 samples, longer than the window) still fails; the quadratic fit
    # overshoots where one sample of the window is off the plateau: 3 - 2 * (-0.09375).
    held = np.ones(n)
    held[10:25] = 3.0
    terms, _ = sc.comfort_terms(_traj(ego, a_lon=held), DT)
    assert terms["max_lon_accel"] == pytest.approx(3.0 - 2.0 * w_far, abs=1e-8)
    assert not sc.is_comfortable(terms)


def test_jerk_is_the_derivative_of_the_smoothed_acceleration():
    # nuPlan's extract_ego_jerk differentiates extract_ego_acceleration's output: window 8
    # smoothing first, then the window-15 quadratic first derivative, both scipy's savgol_filter
    # in mode 'interp'. Reproduced here with scipy itself, in that order.
    from scipy.signal import savgol_filter

    n = 61
    t = np.arange(n) * DT
    a = 1.5 * np.sin(1.3 * t) + 0.5 * t ** 2 / 3.0
    ego = _gamma_ego(20.0 + 5.0 * t, 5.0)
    terms, raw = sc.comfort_terms(_traj(ego, a_lon=a), DT)
    smoothed = np.round(savgol_filter(a, 8, 2), 8)
    jerk = savgol_filter(smoothed, 15, 2, deriv=1, delta=DT)
    assert terms["max_abs_lon_jerk"] == pytest.approx(np.max(np.abs(jerk)), abs=1e-7)
    assert terms["max_abs_jerk"] == pytest.approx(np.max(np.abs(jerk)), abs=1e-7)  # a_lat = 0
    assert raw["raw_max_abs_lon_jerk"] == pytest.approx(
        np.max(np.abs(savgol_filter(a, 15, 2, deriv=1, delta=DT))), abs=1e-9)
    # On a ramp the smoothing's even window shifts the interior by half a sample (a(t + 0.05))
    # but not the four edge samples; the derivative sees the step: a 5 m/s^3 ramp reads 5.63.
    ramp, ramp_raw = sc.comfort_terms(_traj(ego[:41], a_lon=1.0 + 5.0 * t[:41]), DT)
    assert ramp_raw["raw_max_abs_lon_jerk"] == pytest.approx(5.0)
    assert ramp["max_abs_lon_jerk"] == pytest.approx(5.632, abs=1e-3)


def test_yaw_rate_and_yaw_accel_from_an_unwrapped_heading_across_pi():
    # theta(t) = 3.0 + 0.4 t + 0.25 t^2 crosses +pi at t = 0.33 s and is stored wrapped into
    # (-pi, pi]. Unwrapped, the window-5 quadratic first derivative and cubic second derivative
    # are exact on a quadratic: yaw rate 0.4 + 0.5 t (largest 1.4 rad/s at t = 2 s), yaw accel
    # 0.5 rad/s^2 everywhere.
    n = 21
    t = np.arange(n) * DT
    theta = 3.0 + 0.4 * t + 0.25 * t ** 2
    wrapped = (theta + math.pi) % (2.0 * math.pi) - math.pi
    assert np.any(np.diff(wrapped) < -6.0)  # the stored heading jumps by -2 pi
    np.testing.assert_allclose(sc.phase_unwrap(wrapped), theta, atol=1e-12)
    ego = _gamma_ego(20.0 + 5.0 * t, 5.0)
    ego[:, 5] = wrapped
    ego[:, 2] = 0.4 + 0.5 * t  # the state's omega: the raw yaw rate
    terms, raw = sc.comfort_terms(_traj(ego), DT)
    assert terms["max_abs_yaw_rate"] == pytest.approx(1.4, abs=1e-8)
    assert terms["max_abs_yaw_accel"] == pytest.approx(0.5, abs=1e-8)
    assert raw["raw_max_abs_yaw_rate"] == pytest.approx(1.4)
    assert not sc.is_comfortable(terms)  # 1.4 > 0.95 rad/s
    # Differencing the wrapped heading instead would report about 2 pi / 0.1 s.
    assert np.max(np.abs(np.diff(wrapped))) / DT > 60.0


# --------------------------------------------------------------------------- collisions


def _target(x: float, y: float, v: float, heading: float = 0.0) -> np.ndarray:
    t = np.zeros((1, N_TARGET_COLS))
    t[0, [T_X, T_Y, T_HEADING, T_VMEAN]] = x, y, heading, v
    return t


def _contact(ego_row: np.ndarray, target: np.ndarray) -> list[tuple[int, int, bool]]:
    return ss.classify_contacts(ego_row, target, EGO_L, EGO_W, REAR_AXLE, 2.5, 1.0)


def _on_arc(t: float, v: float) -> np.ndarray:
    px, py = geo.arc_point(t)
    return np.array([v, 0.0, 0.0, px, py, geo.arc_heading(t)])


CASES = {
    # The ego on road gamma at 10 m/s runs its front bumper into a slower target 4.5 m ahead.
    "front hit": (np.array([10.0, 0.0, 0.0, 20.0, 7.0, 0.0]), _target(24.5, 7.0, 5.0),
                  ss.ACTIVE_FRONT, True),
    # Merging at 6 m/s near C2 (arc parameter 1.4), a 15 m/s target runs into its back: the
    # target's centre is beyond 150 deg of the heading, seen from the rear axle.
    "rear-ended while merging": (_on_arc(1.4, 6.0), _target(_on_arc(1.4, 0)[3] - 4.6, 7.0,
                                                             15.0), ss.ACTIVE_REAR, False),
    # Stopped (0 m/s <= 0.05) on road gamma, hit from behind.
    "hit while stopped": (np.array([0.0, 0.0, 0.0, 20.0, 7.0, 0.0]), _target(16.0, 7.0, 15.0),
                          ss.STOPPED_EGO, False),
    # A target 1.9 m to the left and 2 m back touches the ego's side; all four corners in road
    # gamma's lane.
    "lateral in lane": (np.array([10.0, 0.0, 0.0, 20.0, 7.0, 0.0]), _target(18.0, 8.9, 12.0),
                        ss.ACTIVE_LATERAL, False),
    # The same side contact with the ego 0.8 m left of the centre line: its left corners
    # (y = 8.8) are beyond the lane edge (8.5).
    "lateral while straddling": (np.array([10.0, 0.0, 0.0, 20.0, 7.8, 0.0]),
                                 _target(18.0, 9.7, 12.0), ss.ACTIVE_LATERAL, True),
    # The ego drives into a stopped target (mean speed 0), whatever the contact point.
    "stopped target": (np.array([10.0, 0.0, 0.0, 20.0, 7.0, 0.0]), _target(18.0, 8.9, 0.0),
                       ss.STOPPED_TRACK, True),
}


@pytest.mark.parametrize("name", list(CASES))
def test_collision_class_and_fault(name):
    ego_row, target, kind, fault = CASES[name]
    assert _contact(ego_row, target) == [(0, kind, fault)]
    # Scored on a two-sample record ending at the contact, target far away before it.
    far = target.copy()
    far[0, T_X] -= 200.0
    ego = np.stack([ego_row, ego_row])
    traj = _traj(ego, np.stack([far, target]), collision=True)
    strict = sc.episode_metrics(traj, sc.ScoringParams())
    lenient = sc.episode_metrics(traj, sc.ScoringParams(collision_scoring="at_fault"))
    assert strict["score_terms"]["no_collision"] == 0.0 and strict["score"] == 0.0
    assert lenient["score_terms"]["no_collision"] == (0.0 if fault else 1.0)
    for rec in (strict, lenient):  # the record carries the class in either mode
        assert rec["collision_types"] == [ss.COLLISION_TYPE_NAMES[kind]]
        assert rec["at_fault_collision"] is fault


def test_lanes_of_the_route_and_the_straddle_test():
    corners = ss.ego_corners(np.array([10.0, 0.0, 0.0, 20.0, 7.0, 0.0]), EGO_L, EGO_W)
    np.testing.assert_allclose(corners, [[22.5, 8.0], [17.5, 8.0], [17.5, 6.0], [22.5, 6.0]])
    assert ss.lanes_at(0.0, -10.0) == ss.LANE_ZETA
    assert ss.lanes_at(0.0, 2.0) == ss.LANE_TURN  # past C1 only the turn's connector
    assert ss.lanes_at(8.0, 7.0) == ss.LANE_TURN | ss.LANE_GAMMA
    assert ss.lanes_at(-1.8, 2.0) == 0  # the intersection beside the turn: in no lane
    # Turning in: rear corners on the arc, front corners already in road gamma's lane (the
    # lane the turn leads into): connected, not straddling.
    assert ss.in_common_or_connected_lanes(ss.ego_corners(_on_arc(1.2, 6.0), EGO_L, EGO_W))
    # Cutting the corner: the inner corners leave every lane.
    cut = _on_arc(0.7, 6.0)
    cut[3] += 1.0
    cut[4] -= 1.0
    assert not ss.in_common_or_connected_lanes(ss.ego_corners(cut, EGO_L, EGO_W))


def test_a_lateral_hit_in_the_turn_that_is_not_at_fault_leaves_the_ttc_check():
    # In the turn (nuPlan's intersection) a target beside the ego counts for TTC; in contact
    # it has TTC 0. nuPlan drops a collided track from the TTC check at the collision, so with
    # at_fault scoring a contact that is not the ego's fault does not fail ttc_within_bound.
    ego_row = _on_arc(1.2, 6.0)
    target = _target(ego_row[3] - 1.0, ego_row[4] + 1.9, 12.0)
    assert _contact(ego_row, target) == [(0, ss.ACTIVE_LATERAL, False)]
    far = target.copy()
    far[0, T_X] -= 200.0
    traj = _traj(np.stack([ego_row, ego_row]), np.stack([far, target]), collision=True)
    lenient = sc.episode_metrics(traj, sc.ScoringParams(collision_scoring="at_fault"))
    strict_terms, _ = sc.score_terms(traj, sc.ScoringParams(), False, 1.0)
    assert lenient["score_terms"]["ttc_within_bound"] == 1.0
    assert strict_terms["ttc_within_bound"] == 0.0


def test_collision_scoring_is_validated():
    with pytest.raises(ValueError, match="collision_scoring"):
        sc.ScoringParams(collision_scoring="some")
    from merge_env.config import load_env_config

    with pytest.raises(ValueError, match="env_config.collision_scoring"):
        load_env_config({"collision_scoring": "never"}, 1)
    cfg = load_env_config({"collision_scoring": "at_fault"}, 1)
    from merge_env.config import load_scenario

    p = sc.ScoringParams.from_env_config(cfg, load_scenario("paper-1"))
    assert p.collision_scoring == "at_fault" and p.ego_rear_axle == cfg.vehicle.b
    assert sc.ScoringParams.from_env_config(load_env_config(None, 1), load_scenario(
        "paper-1")).collision_scoring == "any"
