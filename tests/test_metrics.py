"""Shared safety metrics: collision, eta, collision probability, time to collision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env import metrics as met
from merge_env import safety
from merge_env.dynamics import VehicleParams
from merge_env.traffic import N_TARGET_COLS, T_HEADING, T_VMEAN, T_X, T_Y

EGO_L, EGO_W, T_L, T_W = 2.5, 1.0, 2.5, 1.0  # half sizes [m]
T_R, D_BC, A_T = 0.7, 0.5, 12.6
A_EGO = VehicleParams().max_decel  # 2 |F_min| / m = 12.61 m/s^2


# --------------------------------------------------------------------------- independent checks


def _corners(x: float, y: float, heading: float, half_l: float, half_w: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    local = np.array([[half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w]])
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def _clip(subject: np.ndarray, clipper: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of convex polygon ``subject`` inside convex CCW ``clipper``."""
    out = list(subject)
    for i in range(len(clipper)):
        a, b = clipper[i], clipper[(i + 1) % len(clipper)]
        edge = b - a

        def inside(p, a=a, edge=edge):
            return edge[0] * (p[1] - a[1]) - edge[1] * (p[0] - a[0]) >= 0.0

        polygon, out = out, []
        for j in range(len(polygon)):
            p, q = polygon[j], polygon[(j + 1) % len(polygon)]
            if inside(q):
                if not inside(p):
                    out.append(_intersection(p, q, a, b))
                out.append(q)
            elif inside(p):
                out.append(_intersection(p, q, a, b))
        if not out:
            return np.zeros((0, 2))
    return np.array(out)


def _intersection(p, q, a, b):
    d1, d2 = q - p, b - a
    t = ((a[0] - p[0]) * d2[1] - (a[1] - p[1]) * d2[0]) / (d1[0] * d2[1] - d1[1] * d2[0])
    return p + t * d1


def _overlap_area(r1: tuple, r2: tuple) -> float:
    poly = _clip(_corners(*r1), _corners(*r2))
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))


def _metric_params(n_pred: int = 16, sx2: float = 3.0, sy2: float = 0.707) -> np.ndarray:
    mp = np.zeros(met.N_METRIC_PARAMS)
    mp[met.M_EGO_L], mp[met.M_EGO_W], mp[met.M_T_L], mp[met.M_T_W] = EGO_L, EGO_W, T_L, T_W
    mp[met.M_TR], mp[met.M_DBC], mp[met.M_A_EGO], mp[met.M_A_T] = T_R, D_BC, A_EGO, A_T
    mp[met.M_SX2], mp[met.M_SY2], mp[met.M_DT], mp[met.M_NPRED] = sx2, sy2, 0.1, n_pred
    mp[met.M_TTC_H] = 10.0
    return mp


def _target_rows(*rows: tuple[float, float, float, float]) -> np.ndarray:
    targets = np.zeros((len(rows), N_TARGET_COLS))
    for j, (x, y, heading, v) in enumerate(rows):
        targets[j, [T_X, T_Y, T_HEADING, T_VMEAN]] = x, y, heading, v
    return targets


def _expected_axes(v_target: float, v_ego: float) -> tuple[float, float]:
    """docs/safe-region.md: target size + ego disc + braking space on each axis (d_u = 0)."""
    d_bl = T_R * max(v_target, v_ego) + abs(v_ego ** 2 / (2 * A_EGO) - v_target ** 2 / (2 * A_T))
    return T_L + EGO_L + d_bl, T_W + EGO_L + D_BC


# --------------------------------------------------------------------------- collision


HAND_MADE = [
    # (ego x, y, heading), (target x, y, heading), overlap?
    pytest.param((0, 0, 0), (0, 0, 0), True, id="same-place"),
    pytest.param((0, 0, 0), (4.9, 0, 0), True, id="nose-to-tail-overlap"),
    pytest.param((0, 0, 0), (5.0 + 1e-6, 0, 0), False, id="nose-to-tail-gap"),
    pytest.param((0, 0, 0), (0, 1.99, 0), True, id="side-by-side-overlap"),
    pytest.param((0, 0, 0), (0, 2.01, 0), False, id="side-by-side-gap"),
    pytest.param((0, 0, 0.5 * math.pi), (0, 3.4, 0), True, id="t-bone-overlap"),
    pytest.param((0, 0, 0.5 * math.pi), (0, 3.6, 0), False, id="t-bone-gap"),
    pytest.param((0, 0, 0.5 * math.pi), (3.6, 0, 0), False, id="crossing-beside"),
    # Diagonal near a corner: the axis-aligned boxes overlap but the rectangles do not.
    pytest.param((0, 0, 0), (4.5, 3.0, 0.25 * math.pi), False, id="diagonal-near-corner"),
    pytest.param((0, 0, 0), (3.3, 1.9, 0.25 * math.pi), True, id="diagonal-corner-overlap"),
]


@pytest.mark.parametrize(("ego", "target", "expected"), HAND_MADE)
def test_collision_exactly_when_rectangles_overlap(ego, target, expected):
    # floats, as the env passes them: an int coordinate would compile another specialisation
    ego, target = tuple(map(float, ego)), tuple(map(float, target))
    area = _overlap_area((*ego, EGO_L, EGO_W), (*target, T_L, T_W))
    assert (area > 0.0) == expected, "the hand-made case itself is wrong"
    assert safety.rectangles_overlap(*ego, EGO_L, EGO_W, *target, T_L, T_W) is expected
    assert safety.rectangles_overlap(*target, T_L, T_W, *ego, EGO_L, EGO_W) is expected
    # The kernel the env uses reports the same.
    ego_state = np.array([5.0, 0.0, 0.0, *ego])
    _, collided, p_col, _, _ = met.safety_metrics(
        ego_state, _target_rows((*target, 10.0)), _metric_params())
    assert collided is expected
    if expected:
        assert p_col == 1.0


def test_rectangles_overlap_agrees_with_polygon_clipping_on_random_configurations():
    rng = np.random.default_rng(0)
    seen = {True: 0, False: 0}
    for _ in range(3000):
        ego = (0.0, 0.0, rng.uniform(-math.pi, math.pi), EGO_L, EGO_W)
        target = (*rng.uniform(-7, 7, 2), rng.uniform(-math.pi, math.pi),
                  rng.uniform(0.5, 3), rng.uniform(0.3, 1.5))
        area = _overlap_area(ego, target)
        if 0.0 < area < 1e-6:
            continue  # grazing contact: not a configuration to decide by round-off
        expected = bool(area > 0.0)
        assert safety.rectangles_overlap(*ego, *target) is expected, (ego, target, area)
        seen[expected] += 1
    assert min(seen.values()) > 500


# --------------------------------------------------------------------------- eta


@pytest.mark.parametrize("heading", [0.0, 0.3, -2.0, math.pi])
def test_eta_is_one_on_the_safe_region_boundary(heading):
    d_l, d_c = 9.0, 4.0
    tx, ty = 3.0, -2.0
    c, s = math.cos(heading), math.sin(heading)
    for phi in np.linspace(0.0, 2 * math.pi, 25):
        for scale, check in ((1.0, lambda e: e == pytest.approx(1.0, rel=1e-12)),
                             (0.9, lambda e: e < 1.0), (1.1, lambda e: e > 1.0)):
            dl, dc = scale * d_l * math.cos(phi), scale * d_c * math.sin(phi)
            ex, ey = tx + c * dl - s * dc, ty + s * dl + c * dc
            assert check(safety.eta(ex, ey, tx, ty, heading, d_l, d_c))


def test_safe_axes_follow_the_documented_reading():
    for v_target, v_ego in ((15.0, 9.3), (10.0, 0.0), (0.0, 12.0)):
        d_l, d_c = safety.safe_axes(0.0, 0.0, v_target, v_ego, T_L, T_W, EGO_L, D_BC, T_R,
                                    A_EGO, A_T)
        assert (d_l, d_c) == pytest.approx(_expected_axes(v_target, v_ego), rel=1e-12)
    # The 3-sigma uncertainty adds 3 sqrt(P) on each axis.
    base = safety.safe_axes(0.0, 0.0, 15.0, 9.3, T_L, T_W, EGO_L, D_BC, T_R, A_EGO, A_T)
    wide = safety.safe_axes(4.0, 0.25, 15.0, 9.3, T_L, T_W, EGO_L, D_BC, T_R, A_EGO, A_T)
    assert wide[0] - base[0] == pytest.approx(6.0) and wide[1] - base[1] == pytest.approx(1.5)


def test_metric_kernel_eta_is_one_on_the_boundary_and_counts_targets_ahead():
    v_ego, v_t = 8.0, 14.0
    d_l, d_c = _expected_axes(v_t, v_ego)
    heading = 0.0
    ego_xy = np.array([10.0, 7.0])
    rows = []
    for phi in (0.3, 2.0, 4.0):  # targets placed so the ego is on each one's boundary
        rows.append((ego_xy[0] - d_l * math.cos(phi), ego_xy[1] - d_c * math.sin(phi),
                     heading, v_t))
    ego = np.array([v_ego, 0.0, 0.0, ego_xy[0], ego_xy[1], 0.0])
    etas, collided, p_col, ttc, ahead = met.safety_metrics(ego, _target_rows(*rows),
                                                           _metric_params())
    np.testing.assert_allclose(etas, 1.0, rtol=1e-12)
    assert not collided and 0.0 <= p_col <= 1.0
    assert ahead == sum(r[0] > ego_xy[0] for r in rows)


# --------------------------------------------------------------------------- probability, ttc


def test_collision_probability_is_a_probability_and_one_when_overlapping_now():
    rng = np.random.default_rng(1)
    for _ in range(500):
        ego = np.array([rng.uniform(0, 15), rng.uniform(-1, 1), rng.uniform(-0.5, 0.5),
                        *rng.uniform(-20, 20, 2), rng.uniform(-math.pi, math.pi)])
        t = (*rng.uniform(-30, 30, 2), rng.uniform(-math.pi, math.pi))
        v = rng.uniform(0, 15)
        p = safety.collision_probability(ego, *t, v * math.cos(t[2]), v * math.sin(t[2]), 3.0,
                                         0.707, 0.1, 16, EGO_L, EGO_W, T_L, T_W)
        assert 0.0 <= p <= 1.0
    ego = np.array([5.0, 0.0, 0.0, 1.0, 7.0, 0.5 * math.pi])
    p_now = safety.collision_probability(ego, 2.0, 7.5, 0.0, 15.0, 0.0, 3.0, 0.707, 0.1, 16,
                                         EGO_L, EGO_W, T_L, T_W)
    assert p_now == 1.0
    p_far = safety.collision_probability(ego, -200.0, 7.0, 0.0, 15.0, 0.0, 3.0, 0.707, 0.1, 16,
                                         EGO_L, EGO_W, T_L, T_W)
    assert p_far == pytest.approx(0.0, abs=1e-12)


def test_collision_probability_grows_as_a_target_closes_in():
    ego = np.array([0.0, 0.0, 0.0, 0.0, 7.0, 0.0])  # stopped on the target's lane
    probs = [safety.collision_probability(ego, x, 7.0, 0.0, 15.0, 0.0, 3.0, 0.707, 0.1, 16,
                                          EGO_L, EGO_W, T_L, T_W)
             for x in (-60.0, -35.0, -25.0, -15.0)]
    assert probs == sorted(probs) and probs[0] < 1e-6 and probs[-1] > 0.99


def test_ttc_of_a_head_on_approach():
    # Ego eastbound at 10 m/s on y = 7; target 50 m ahead, westbound at 10 m/s.
    ego = np.array([10.0, 0.0, 0.0, 0.0, 7.0, 0.0])
    ttc = safety.time_to_collision(ego, 50.0, 7.0, math.pi, -10.0, 0.0, EGO_L, EGO_W, T_L, T_W,
                                   10.0)
    # Bumpers meet when the centres are 2.5 + 2.5 m apart: (50 - 5) / 20 = 2.25 s.
    assert ttc == pytest.approx(2.25, rel=1e-12)
    assert math.isfinite(ttc)


def test_ttc_is_inf_when_diverging_and_zero_when_touching():
    ego = np.array([10.0, 0.0, 0.0, 0.0, 7.0, 0.0])
    args = (EGO_L, EGO_W, T_L, T_W, 10.0)
    assert safety.time_to_collision(ego, 20.0, 7.0, 0.0, 15.0, 0.0, *args) == math.inf
    assert safety.time_to_collision(ego, -20.0, 7.0, 0.0, 5.0, 0.0, *args) == math.inf
    assert safety.time_to_collision(ego, 30.0, 12.0, 0.0, 0.0, 0.0, *args) == math.inf
    assert safety.time_to_collision(ego, 500.0, 7.0, math.pi, -10.0, 0.0, *args) == math.inf
    assert safety.time_to_collision(ego, 3.0, 7.0, 0.0, 10.0, 0.0, *args) == 0.0
    # Closing from behind: 20 m gap at 5 m/s relative -> (20 - 5) / 5 = 3 s.
    assert safety.time_to_collision(ego, -20.0, 7.0, 0.0, 15.0, 0.0, *args) == pytest.approx(3.0)


def test_ttc_of_a_turned_ego_clear_of_a_passing_target_is_not_zero():
    """paper-1 on v1 with w_lon_accel 10, t = 4.1 s: the ego turned 70 degrees, its front edge
    0.47 m below the rear corner of the second target, which drives away at 15 m/s. The
    ego's bounding box in the target's frame overlaps the target (so the old, two-axis test
    said 0.012 s); the footprints do not, and they separate."""
    ego = np.array([2.75, 0.0, 0.0, 1.01, 3.16, math.radians(70.0)])
    args = (EGO_L, EGO_W, T_L, T_W, 3.0)
    assert not safety.rectangles_overlap(1.01, 3.16, math.radians(70.0), EGO_L, EGO_W,
                                         4.74, 6.84, 0.0, T_L, T_W)
    assert safety.time_to_collision(ego, 4.74, 6.84, 0.0, 15.0, 0.0, *args) == math.inf


def test_ttc_is_zero_exactly_when_the_footprints_overlap():
    """Swept over time, the separating-axis test is the collision check's: TTC = 0 if and
    only if rectangles_overlap holds now, and the footprints overlap at t = TTC + 0, not
    before (random poses and velocities)."""
    rng = np.random.default_rng(7)
    zero = finite = 0
    for _ in range(3000):
        ex, ey, eth = rng.uniform(-6, 6), rng.uniform(-6, 6), rng.uniform(-math.pi, math.pi)
        tx, ty, tth = rng.uniform(-6, 6), rng.uniform(-6, 6), rng.uniform(-math.pi, math.pi)
        v, tvx, tvy = rng.uniform(0, 10), rng.uniform(-10, 10), rng.uniform(-10, 10)
        ego = np.array([v, 0.0, 0.0, ex, ey, eth])
        ttc = safety.time_to_collision(ego, tx, ty, tth, tvx, tvy, EGO_L, EGO_W, T_L, T_W, 3.0)
        now = safety.rectangles_overlap(ex, ey, eth, EGO_L, EGO_W, tx, ty, tth, T_L, T_W)
        assert (ttc == 0.0) == now
        zero += now
        if 0.0 < ttc < math.inf:
            finite += 1
            evx, evy = v * math.cos(eth), v * math.sin(eth)
            overlap = [safety.rectangles_overlap(ex + evx * t, ey + evy * t, eth, EGO_L, EGO_W,
                                                 tx + tvx * t, ty + tvy * t, tth, T_L, T_W)
                       for t in (ttc - 1e-6, ttc + 1e-6)]
            assert overlap == [False, True]
    assert zero > 100 and finite > 100  # both cases were exercised


# --------------------------------------------------------------------------- env info


def test_env_info_metrics_are_consistent_with_the_state(make_env, lane_keeping_action):
    """paper-1 with a lane keeper that does not yield: the ego drives into the first target.
    At every step, ``collision`` is the independent rectangle overlap of the simulator state,
    ``eta`` is the documented formula, ``min_eta`` is its minimum."""
    env = make_env("paper-1")
    obs, info = env.reset(seed=0)
    cfg, sc = env.unwrapped.config, env.unwrapped.scenario
    assert (cfg.reaction_time, cfg.lateral_braking_space) == (T_R, D_BC)
    assert (sc.traffic.half_length, sc.traffic.half_width) == (T_L, T_W)
    collided_at = None
    for step in range(200):
        obs, reward, terminated, truncated, info = env.step(
            lane_keeping_action(obs, np.zeros(2), 8.0))
        ego, targets = env.unwrapped.ego_state, env.unwrapped.target_states
        overlap = any(_overlap_area((*ego[3:6], EGO_L, EGO_W),
                                    (t[T_X], t[T_Y], t[T_HEADING], T_L, T_W)) > 0.0
                      for t in targets)
        assert info["collision"] is overlap, f"step {step}"
        assert info["min_eta"] == np.min(info["eta"])
        for j, t in enumerate(targets):
            d_l, d_c = _expected_axes(t[T_VMEAN], max(ego[0], 0.0))
            dx, dy = ego[3] - t[T_X], ego[4] - t[T_Y]
            c, s = math.cos(t[T_HEADING]), math.sin(t[T_HEADING])
            expected = ((c * dx + s * dy) / d_l) ** 2 + ((-s * dx + c * dy) / d_c) ** 2
            assert info["eta"][j] == pytest.approx(expected, rel=1e-9)
        assert 0.0 <= info["collision_probability"] <= 1.0
        assert info["ttc"] >= 0.0
        assert info["speed"] == pytest.approx(math.hypot(ego[0], ego[1]))
        if info["collision"]:
            collided_at = step
            assert terminated and info["reward_terms"]["collision"] < 0
            assert info["collision_probability"] == 1.0
            assert info["min_eta"] < 1.0
            break
        assert not terminated, f"step {step}: terminated without a collision"
    assert collided_at is not None, "the non-yielding ego should hit the first target"


def test_env_without_targets_reports_empty_metrics(make_env):
    env = make_env("paper-1-empty")
    _, info = env.reset(seed=0)
    *_, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["eta"].shape == (0,) and info["min_eta"] == math.inf
    assert info["collision"] is False and info["collision_probability"] == 0.0
    assert info["ttc"] == math.inf
