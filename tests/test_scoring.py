"""Closed-loop score, comfort and surrogate safety measures on hand-built trajectories with
known answers, and on real episodes (collision, off-road, idle, the MPC on paper-1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env import metrics as met
from merge_env import safety
from merge_env import scoring as sc
from merge_env import surrogate_safety as ss
from merge_env.dynamics import (
    VR_A_LAT,
    VR_A_LON,
    VR_UTIL_F,
    VR_UTIL_R,
    VR_YAW_ACC,
    VehicleParams,
    derivatives,
    vehicle_report,
)
from merge_env.traffic import N_TARGET_COLS, T_HEADING, T_VMEAN, T_X, T_Y

DT = 0.1
P = sc.ScoringParams()
L = 2.5  # half lengths of the ego and the targets [m]


def _traj(ego: np.ndarray, targets: np.ndarray | None = None, *, speed: np.ndarray | None = None,
          a_lon: np.ndarray | None = None, a_lat: np.ndarray | None = None,
          collision: bool = False) -> sc.Trajectory:
    n = ego.shape[0]
    if targets is None:
        targets = np.zeros((n, 0, N_TARGET_COLS))
    region = np.array([geo.route_features(e[3], e[4])[5] for e in ego], dtype=np.int64)
    route_s = np.array([geo.route_features(e[3], e[4])[4] for e in ego])
    zeros = np.zeros(n)
    return sc.Trajectory(
        time=np.arange(n) * DT, ego=ego, targets=targets, route_s=route_s,
        speed=np.hypot(ego[:, 0], ego[:, 1]) if speed is None else speed, region=region,
        accel_lon=zeros if a_lon is None else a_lon, accel_lat=zeros if a_lat is None else a_lat,
        yaw_accel=zeros, tyre_utilisation=np.zeros((n, 2)), collision=collision,
        offroad=False)


def _lane_ego(x: np.ndarray, v: float | np.ndarray, y: float = geo.GAMMA_Y) -> np.ndarray:
    """Ego eastbound on road gamma at positions x with speed v."""
    ego = np.zeros((x.size, 6))
    ego[:, 0], ego[:, 3], ego[:, 4] = v, x, y
    return ego


def _lane_targets(xs: list[np.ndarray], vs: list[float]) -> np.ndarray:
    out = np.zeros((xs[0].size, len(xs), N_TARGET_COLS))
    for j, (x, v) in enumerate(zip(xs, vs, strict=True)):
        out[:, j, T_X], out[:, j, T_Y], out[:, j, T_HEADING], out[:, j, T_VMEAN] = (
            x, geo.GAMMA_Y, 0.0, v)
    return out


# --------------------------------------------------------------------------- TTC, DRAC


def test_ttc_and_drac_of_a_closing_pair():
    # Follower at 15 m/s, 20 m bumper gap behind a leader at 10 m/s: 20 / 5 = 4 s; 25 / 40.
    assert ss.pair_ttc(20.0, 15.0, 10.0) == pytest.approx(4.0)
    assert ss.drac(20.0, 15.0, 10.0) == pytest.approx(0.625)
    assert ss.pair_ttc(20.0, 10.0, 15.0) == math.inf and ss.drac(20.0, 10.0, 15.0) == 0.0
    # The same pair as a trajectory: a target 25 m (centre to centre) behind the ego.
    t = np.arange(5) * DT
    ego = _lane_ego(10.0 * t, 10.0)
    targets = _lane_targets([-25.0 + 15.0 * t], [15.0])
    ttc = ss.ttc_series(ego, targets, L, 1.0, L, 1.0, 10.0, False, np.full(5, 3))
    np.testing.assert_allclose(ttc, 4.0 - t, rtol=1e-12)  # the gap shrinks at 5 m/s
    nb = ss.lane_neighbours(ego, targets, L, 1.0, L)
    np.testing.assert_allclose(nb[:, 4], 20.0 - 5.0 * t)
    assert ss.max_drac(nb) == pytest.approx(25.0 / (2.0 * (20.0 - 5.0 * t[-1])))
    # nuPlan's TTC term ignores a target behind the ego but not one ahead.
    assert np.all(np.isinf(ss.ttc_series(ego, targets, L, 1.0, L, 1.0, 3.0, True,
                                         np.full(5, 3))))
    ahead = _lane_targets([30.0 + 5.0 * t], [5.0])  # 25 m bumper gap, closing at 5 m/s
    ttc_ahead = ss.ttc_series(ego, ahead, L, 1.0, L, 1.0, 10.0, True, np.full(5, 3))
    np.testing.assert_allclose(ttc_ahead, 5.0 - t, rtol=1e-12)


def test_drac_above_the_conflict_threshold():
    # 5 m/s closing at a 3 m gap: 25 / 6 = 4.17 m/s^2 > Archer's 3.35.
    assert ss.drac(3.0, 15.0, 10.0) == pytest.approx(25.0 / 6.0)
    assert ss.drac(3.0, 15.0, 10.0) > ss.DRAC_CONFLICT_MPS2


def test_ttc_series_is_the_env_ttc(make_env, lane_keeping_action):
    env = make_env("paper-1")
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    egos, tgts, ttcs = [], [], []
    for _ in range(60):
        obs, _, term, trunc, info = env.step(lane_keeping_action(obs, np.zeros(2), 8.0))
        egos.append(base.ego_state)
        tgts.append(base.target_states)
        ttcs.append(info["ttc"])
        if term or trunc:
            break
    c = base.config
    got = ss.ttc_series(np.array(egos), np.array(tgts), c.vehicle.half_length,
                        c.vehicle.half_width, 2.5, 1.0, c.ttc_horizon, False,
                        np.full(len(egos), 1))
    np.testing.assert_array_equal(got, np.array(ttcs))
    assert np.isfinite(got).any()


# --------------------------------------------------------------------------- PET


def _merge(t_merge: float, x_m: float, v: float, n: int) -> np.ndarray:
    """An ego that waits off the lane, appears in it at t_merge at x_m and drives on at v."""
    t = np.arange(n) * DT
    ego = _lane_ego(np.where(t < t_merge - 1e-9, x_m, x_m + v * (t - t_merge)), v)
    ego[t < t_merge - 1e-9, 4] = 2.0  # 5 m south of the lane centre: not in the lane
    return ego


def test_pet_of_a_constant_speed_pass_ahead_of_the_ego():
    # Conflict area [7.5, 12.5] around x_m = 10. A target at 15 m/s from x = -10.5 clears it
    # (rear past 12.5, centre at 15) at t = 25.5 / 15 = 1.7 s; the ego enters at 2.0 s.
    n = 40
    t = np.arange(n) * DT
    ego = _merge(2.0, 10.0, 10.0, n)
    targets = _lane_targets([-10.5 + 15.0 * t], [15.0])
    assert ss.post_encroachment_time(t, ego, targets, L, L) == pytest.approx(0.3, abs=1e-9)


def test_pet_of_a_follower_after_the_ego_clears():
    # The ego (10 m/s from x = 10 at 2.0 s) clears [7.5, 12.5] when its centre reaches 15, at
    # 2.5 s; a follower at 15 m/s from x = -35 reaches 7.5 with its front (centre 5) at 8/3 s.
    n = 50
    t = np.arange(n) * DT
    ego = _merge(2.0, 10.0, 10.0, n)
    targets = _lane_targets([-35.0 + 15.0 * t], [15.0])
    assert ss.post_encroachment_time(t, ego, targets, L, L) == pytest.approx(40 / 15 - 2.5)
    # Both cases at once: the smaller PET is reported; no merge, no PET.
    both = _lane_targets([-10.5 + 15.0 * t, -35.0 + 15.0 * t], [15.0, 15.0])
    assert ss.post_encroachment_time(t, ego, both, L, L) == pytest.approx(40 / 15 - 2.5)
    ego_off = ego.copy()
    ego_off[:, 4] = 2.0
    assert ss.post_encroachment_time(t, ego_off, both, L, L) is None


# --------------------------------------------------------------------------- RSS


def test_rss_distance_and_a_follower_inside_it():
    rho = 0.7
    # Rear at 15, front at 10: 15 rho + 3.5 rho^2 / 2 + (15 + 3.5 rho)^2 / 8 - 100 / 16.
    expected = 15 * rho + 0.5 * 3.5 * rho ** 2 + (15 + 3.5 * rho) ** 2 / 8.0 - 100.0 / 16.0
    assert ss.rss_min_distance(15.0, 10.0, rho) == pytest.approx(expected)  # 43.17 m
    assert ss.rss_min_distance(0.0, 30.0, rho) == 0.0  # clipped
    n = 30
    t = np.arange(n) * DT
    ego = _lane_ego(20.0 + 10.0 * t, 10.0)
    close = _lane_targets([-5.0 + 10.0 * t], [15.0])  # 20 m gap < 43 m: every sample
    nb = ss.lane_neighbours(ego, close, L, 1.0, L)
    assert ss.rss_violation_time(nb, DT, rho) == pytest.approx(n * DT)
    far = _lane_targets([-45.0 + 10.0 * t], [15.0])  # 60 m gap
    assert ss.rss_violation_time(ss.lane_neighbours(ego, far, L, 1.0, L), DT, rho) == 0.0
    # The ego as the rear car: a slow leader 10 m ahead of an ego at 10 m/s.
    lead = _lane_targets([35.0 + 5.0 * t], [5.0])
    assert ss.rss_violation_time(ss.lane_neighbours(ego, lead, L, 1.0, L), DT, rho) > 0.0


# --------------------------------------------------------------------------- speed, comfort


def test_speeding_run():
    n = 101  # 10 s
    t = np.arange(n) * DT
    speeding, over, compliance = sc.speed_terms(t, np.full(n, 18.0), 15.0, DT)
    assert speeding == pytest.approx(n * DT) and over == pytest.approx(3.0)
    assert compliance == 0.0  # mean overspeed 3 m/s > 2.23 m/s
    speeding, over, compliance = sc.speed_terms(t, np.full(n, 16.0), 15.0, DT)
    assert speeding == 0.0 and over == pytest.approx(1.0)  # within the 2.23 m/s tolerance
    assert compliance == pytest.approx(1.0 - 1.0 * n * DT / (2.23 * 10.0))
    assert sc.speed_terms(t, np.full(n, 14.0), 15.0, DT) == (0.0, 0.0, 1.0)


def test_jerky_run_is_uncomfortable_and_a_smooth_one_is_not():
    n = 40
    t = np.arange(n) * DT
    ego = _lane_ego(20.0 + 5.0 * t, 5.0)
    # Acceleration ramps by 5 m/s^3. On the raw series (comfort_raw) the window-15 quadratic
    # derivative is exact; nuPlan's window-8 smoothing first shifts the interior half a sample
    # (scipy's even window), which the jerk filter sees as a step near the ends, so the
    # filtered jerk is above the ramp's (values by hand in tests/test_scoring_nuplan.py).
    jerky, jerky_raw = sc.comfort_terms(_traj(ego, a_lon=1.0 + 5.0 * t), DT)
    smooth_a = 0.3 * t - 0.5
    smooth, smooth_raw = sc.comfort_terms(_traj(ego, a_lon=smooth_a), DT)
    assert smooth_raw["raw_max_abs_lon_jerk"] == pytest.approx(0.3)
    assert 0.3 < smooth["max_abs_lon_jerk"] < 0.35
    # The edges of the smoothing are exact on a ramp: the minimum is the first sample's.
    assert smooth["min_lon_accel"] == pytest.approx(smooth_a.min())
    assert sc.is_comfortable(smooth)
    assert jerky_raw["raw_max_abs_lon_jerk"] == pytest.approx(5.0)
    assert jerky_raw["raw_max_abs_jerk"] == pytest.approx(5.0)
    assert jerky["max_abs_lon_jerk"] > 5.0 and jerky["max_abs_jerk"] > 5.0
    assert not sc.is_comfortable(jerky)
    assert not sc.is_comfortable(dict(smooth, max_abs_lon_jerk=jerky["max_abs_lon_jerk"]))
    # Eight samples from reset: one window, a single exact quadratic fit.
    ramp, _ = sc.comfort_terms(_traj(ego[:8], a_lon=1.0 + 5.0 * t[:8]), DT)
    assert ramp["max_abs_lon_jerk"] == pytest.approx(5.0)
    assert ramp["max_abs_jerk"] == pytest.approx(5.0)  # |a| = a_lon here
    lat, _ = sc.comfort_terms(_traj(ego[:8], a_lat=1.0 + 2.0 * t[:8]), DT)
    assert lat["max_abs_jerk"] == pytest.approx(2.0) and lat["max_abs_lon_jerk"] == 0.0
    # Each bound on its own.
    for key, bad in (("max_abs_lat_accel", 5.0), ("max_lon_accel", 2.5),
                     ("min_lon_accel", -4.1), ("max_abs_yaw_rate", 1.0)):
        terms = dict(smooth, **{key: bad})
        assert not sc.is_comfortable(terms), key


def test_savitzky_golay_coefficients_are_scipys():
    # The same solve as scipy's (with scipy 1.17 bit for bit, measured); other scipy versions
    # have used another singular-value cutoff, which can move the last bits.
    from scipy.signal import savgol_coeffs

    for window in range(1, 32):
        for poly in range(min(window, 5)):
            for deriv in range(4):
                for delta in (DT, 0.05, 1.0):
                    expected = savgol_coeffs(window, poly, deriv=deriv, delta=delta)
                    got = sc._savgol_coeffs(window, poly, deriv, delta)
                    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 / delta
                                               ** deriv, err_msg=f"{window, poly, deriv}")


@pytest.mark.parametrize("n", [3, 4, 9, 15, 16, 31, 200])
def test_cached_savitzky_golay_matches_scipy(n):
    from scipy.signal import savgol_filter

    y = np.random.default_rng(n).standard_normal(n)
    # nuPlan's four filters: window min(w, n), even windows included (scipy accepts them).
    for window, poly, deriv in ((8, 2, 0), (15, 2, 1), (5, 2, 1), (5, 3, 2)):
        if min(window, n) <= poly:
            continue
        expected = savgol_filter(y, min(window, n), poly, deriv=deriv, delta=DT)
        np.testing.assert_allclose(sc.savgol(y, window, poly, deriv, DT), expected, atol=1e-9)


# --------------------------------------------------------------------------- progress, area


def test_reference_progress_on_a_straight_at_the_limit():
    p = sc.ScoringParams(s_goal=-10.0)  # goal on road zeta: a straight drive
    assert sc.reference_progress(-100.0, 15.0, 2.0, p) == pytest.approx(30.0, rel=1e-6)
    # From 5 m/s it accelerates at 2.40 m/s^2: 5 t + 1.2 t^2 over 2 s = 14.8 m.
    assert sc.reference_progress(-100.0, 5.0, 2.0, p) == pytest.approx(14.8, rel=1e-3)
    # Past the goal it drives on at the limit.
    assert sc.reference_progress(-100.0, 15.0, 100.0, p) == pytest.approx(1500.0, rel=1e-6)


def test_drivable_area_depth_of_footprint_corners():
    centred = np.array([[10.0, 0.0, 0.0, 0.0, -20.0, 0.5 * math.pi]])
    assert sc.max_outside_depth(centred, 2.5, 1.0, 0.5) == 0.0
    shifted = centred.copy()
    shifted[0, 3] = 1.5  # corners at x = 2.5, lane edge plus shoulder at 2.0
    assert sc.max_outside_depth(shifted, 2.5, 1.0, 0.5) == pytest.approx(0.5)
    assert sc.max_outside_depth(shifted, 2.5, 1.0, 0.0) == pytest.approx(1.0)
    on_arc = np.array([[5.0, 0.0, 0.0, *geo.arc_point(0.8), geo.arc_heading(0.8)]])
    assert sc.max_outside_depth(on_arc, 2.5, 1.0, 0.5) < 0.3


def test_score_combines_multipliers_and_nuplan_weights():
    terms = dict.fromkeys(sc.SCORE_TERMS, 1.0)
    assert sc.combine(terms) == 1.0
    assert sc.combine(terms | {"comfortable": 0.0}) == pytest.approx(14.0 / 16.0)
    assert sc.combine(terms | {"progress": 0.5}) == pytest.approx(13.5 / 16.0)
    for m in sc.MULTIPLIERS:
        assert sc.combine(terms | {m: 0.0}) == 0.0


# --------------------------------------------------------------------------- env metrics


def test_vehicle_metrics_from_state_and_forces():
    """The env's accel/utilisation info (dynamics.vehicle_report) on v0's paper car."""
    vp = VehicleParams()
    p = vp.as_array()
    ego = np.array([10.0, 0.0, 0.0, 0.0, -20.0, 0.5 * math.pi])
    u = np.array([4000.0, 0.0])
    rep = vehicle_report(ego, u, p)
    assert rep[VR_A_LON] == pytest.approx(2 * 4000.0 / vp.mass)
    assert rep[VR_A_LAT] == 0.0 and rep[VR_YAW_ACC] == 0.0
    fz_f = vp.mass * 9.81 * vp.b / (2 * vp.wheelbase)
    assert rep[VR_UTIL_F] == pytest.approx(4000.0 / fz_f, rel=1e-3) and rep[VR_UTIL_R] == 0.0
    # Cornering: a_lat = v_c' + v_l omega, the body-frame acceleration of eq (7).
    ego = np.array([10.0, 0.3, 0.4, 0.0, 0.0, 1.0])
    u = np.array([-2000.0, 0.1])
    d = derivatives(ego, u, p)
    rep = vehicle_report(ego, u, p)
    assert rep[VR_A_LON] == pytest.approx(d[0] - 0.3 * 0.4)
    assert rep[VR_A_LAT] == pytest.approx(d[1] + 10.0 * 0.4)
    assert rep[VR_YAW_ACC] == pytest.approx(d[2])


def test_collision_probability_of_a_careful_pass_is_tiny_and_one_on_overlap():
    # The ego has merged at 12 m/s with a target 6.5 m (centre to centre) behind at 15 m/s:
    # at constant velocity they would touch within 1.6 s, so the old 1.6 s-ahead version said
    # ~1; within the current step they cannot.
    ego = np.array([12.0, 0.0, 0.0, 20.0, 7.0, 0.0])
    mp = np.zeros(met.N_METRIC_PARAMS)
    mp[[met.M_EGO_L, met.M_EGO_W, met.M_T_L, met.M_T_W]] = 2.5, 1.0, 2.5, 1.0
    mp[[met.M_SX2, met.M_SY2, met.M_DT, met.M_NPRED, met.M_TTC_H]] = 3.0, 0.707, 0.1, 16, 10
    mp[[met.M_TR, met.M_DBC, met.M_A_EGO, met.M_A_T]] = 0.7, 0.5, 12.6, 12.6
    target = np.zeros((1, N_TARGET_COLS))
    target[0, [T_X, T_Y, T_HEADING, T_VMEAN]] = 13.5, 7.0, 0.0, 15.0
    old = safety.collision_probability(ego, 13.5, 7.0, 0.0, 15.0, 0.0, 3.0, 0.707, 0.1, 16,
                                       2.5, 1.0, 2.5, 1.0)
    _, collided, p_now, _, _ = met.safety_metrics(ego, target, mp)
    assert old > 0.99 and not collided and p_now < 1e-6
    target[0, T_X] = 16.0  # overlapping now
    _, collided, p_now, _, _ = met.safety_metrics(ego, target, mp)
    assert collided and p_now == 1.0


# --------------------------------------------------------------------------- real episodes


class _ConstantPolicy:
    def __init__(self, action: tuple[float, float]) -> None:
        self.action = np.array(action, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.action, None


class _LaneKeeper:
    def __init__(self, fn) -> None:
        self.fn = fn

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.fn(obs, np.zeros(2), 8.0), None


def test_collision_offroad_and_idle_episodes_score_zero(make_env, lane_keeping_action):
    from merge_eval.evaluation.episode import EPISODE_FIELDS, run_episode

    rec, _ = run_episode(make_env("paper-1"), _LaneKeeper(lane_keeping_action), 0)
    assert rec["collision"] and rec["score"] == 0.0
    assert rec["score_terms"]["no_collision"] == 0.0 and rec["min_ttc_s"] == 0.0
    rec, _ = run_episode(make_env("paper-1-empty"), _ConstantPolicy((0.3, 1.0)), 0)
    assert rec["offroad"] and rec["score"] == 0.0
    assert rec["score_terms"]["drivable_area_compliance"] == 0.0
    from merge_agents.registry import make_policy
    from merge_env.road_map import RoadMap

    env = make_env("paper-1")
    idle = make_policy("idle", RoadMap.from_env_config(env.unwrapped.config), 0)
    rec, _ = run_episode(env, idle, 0)
    assert rec["timeout"] and rec["score"] == 0.0
    assert rec["score_terms"]["making_progress"] == 0.0 and rec["pet_s"] is None
    assert set(EPISODE_FIELDS) <= set(rec)
    assert set(rec["comfort_terms"]) == set(sc.COMFORT_TERMS)
    assert set(rec["score_terms"]) == set(sc.SCORE_TERMS)
    # The reading that decided comfort_feasible, and the key's meaning: the corrected one.
    from merge_eval.evaluation.episode import COMFORT_READINGS, FEASIBLE_READINGS

    assert rec["comfort_feasible_reading"] in (*COMFORT_READINGS, None)
    assert rec["comfort_feasible"] == (rec["comfort_feasible_reading"] in FEASIBLE_READINGS)


@pytest.mark.slow
def test_mpc_scores_above_0_7_on_paper_1():
    from merge_eval.evaluation.runner import EpisodeRunner

    rec, _ = EpisodeRunner("mpc", "paper-1").run(0)
    assert rec["success"] and rec["score"] > 0.7
    # It is not comfortable by nuPlan's bounds (docs/metrics.md): 8 kN per front tyre.
    assert rec["comfort_terms"]["max_lon_accel"] > sc.COMFORT_BOUNDS["max_lon_accel"]
    # The one-controller default turns in behind the second target with its footprint box
    # within half a metre of it (min centre distance 4.65 m): measured 0.089 on v1 (0.076 on
    # v0), docs/metrics.md. No contact: the ground-truth part of the probability is 0.
    assert not rec["collision"] and rec["max_collision_probability"] < 0.15


def test_malformed_trajectory_names_the_field():
    n = 5
    ego = _lane_ego(np.arange(n) * 1.0, 10.0)
    good = _traj(ego)
    with pytest.raises(ValueError, match="trajectory.speed"):
        sc.Trajectory(**{**good.__dict__, "speed": np.zeros(n + 1)})
    with pytest.raises(ValueError, match="trajectory.targets"):
        sc.Trajectory(**{**good.__dict__, "targets": np.zeros((n, 2, 3))})
    with pytest.raises(ValueError, match="trajectory.time"):
        sc.Trajectory(**{**good.__dict__, "time": np.zeros(0)})
