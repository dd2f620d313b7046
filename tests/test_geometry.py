"""The SPEC section 1 layout: continuity, curvature, closest points, the highway-env lanes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from merge_env import geometry as geo
from merge_env.lanes import (
    ROUTE,
    TARGET_LANE,
    TARGET_ROUTE,
    EllipticArcLane,
    build_road_network,
)

HALF_PI = 0.5 * math.pi
L_ARC = geo.ARC_LENGTH


def _spec_curvature(t: float) -> float:
    """SPEC section 1, literally."""
    return -63.0 / (81.0 * math.sin(t) ** 2 + 49.0 * math.cos(t) ** 2) ** 1.5


def _angle_diff(a: float, b: float) -> float:
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------- layout


def test_arc_endpoints_are_c1_and_c2_with_the_spec_headings():
    assert geo.arc_point(0.0) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert geo.arc_point(HALF_PI) == pytest.approx((9.0, 7.0), abs=1e-12)
    assert geo.arc_heading(0.0) == pytest.approx(HALF_PI)
    assert geo.arc_heading(HALF_PI) == pytest.approx(0.0, abs=1e-12)
    assert (geo.C1, geo.C2, geo.INTERSECTION_CENTRE) == ((0.0, 0.0), (9.0, 7.0), (0.0, 7.0))
    assert geo.LANE_WIDTH == 3.0


def test_arc_length_is_about_12_62_m():
    exact, _ = quad(lambda t: math.hypot(9.0 * math.sin(t), 7.0 * math.cos(t)), 0.0, HALF_PI,
                    epsabs=1e-12)
    assert L_ARC == pytest.approx(exact, abs=1e-5)
    assert round(L_ARC, 2) == 12.62
    assert EllipticArcLane().length == pytest.approx(exact, abs=1e-5)


@pytest.mark.parametrize("s_joint", [0.0, L_ARC], ids=["C1", "C2"])
def test_route_position_and_heading_are_continuous_at_the_joints(s_joint):
    eps = 1e-7
    before = geo.point_at_s(s_joint - eps)
    after = geo.point_at_s(s_joint + eps)
    joint = geo.C1 if s_joint == 0.0 else geo.C2
    for side in (before, after):
        assert math.dist(side[:2], joint) < 10 * eps
    assert abs(_angle_diff(before[2], after[2])) < 1e-5
    # A coarser step shows the position changes at unit speed across the joint (no kink in s).
    h = 1e-3
    p_minus, p_plus = geo.point_at_s(s_joint - h), geo.point_at_s(s_joint + h)
    assert math.dist(p_minus[:2], p_plus[:2]) == pytest.approx(2 * h, rel=1e-3)


def test_route_s_increases_at_unit_speed_along_the_whole_route():
    s = np.linspace(-20.0, L_ARC + 20.0, 4001)
    pts = np.array([geo.point_at_s(v)[:2] for v in s])
    steps = np.hypot(*np.diff(pts, axis=0).T)
    np.testing.assert_allclose(steps, np.diff(s), rtol=2e-4)


def test_lane_network_joints_match():
    net = build_road_network()
    lanes = [net.get_lane(index) for index in ROUTE]
    for first, second in zip(lanes, lanes[1:], strict=False):
        end = first.position(first.length, 0.0)
        start = second.position(0.0, 0.0)
        np.testing.assert_allclose(end, start, atol=1e-9)
        assert abs(_angle_diff(first.heading_at(first.length), second.heading_at(0.0))) < 1e-9
    np.testing.assert_allclose(lanes[0].position(lanes[0].length, 0.0), geo.C1, atol=1e-9)
    np.testing.assert_allclose(lanes[1].position(0.0, 0.0), geo.C1, atol=1e-9)
    np.testing.assert_allclose(lanes[1].position(lanes[1].length, 0.0), geo.C2, atol=1e-9)
    # The targets' lanes exist, join at C2 and run along y = 7 heading east.
    upstream, downstream = (net.get_lane(index) for index in TARGET_ROUTE)
    assert TARGET_LANE == TARGET_ROUTE[0] and TARGET_ROUTE[1] == ROUTE[2]
    np.testing.assert_allclose(upstream.position(upstream.length, 0.0), geo.C2, atol=1e-9)
    np.testing.assert_allclose(downstream.position(0.0, 0.0), geo.C2, atol=1e-9)
    for lane in (upstream, downstream):
        assert lane.heading_at(1.0) == pytest.approx(0.0)
        assert lane.position(1.0, 0.0)[1] == pytest.approx(geo.GAMMA_Y)


# --------------------------------------------------------------------------- curvature


@pytest.mark.parametrize("t", np.linspace(0.0, HALF_PI, 13))
def test_arc_curvature_equals_the_spec_formula(t):
    assert geo.arc_curvature(t) == pytest.approx(_spec_curvature(t), rel=1e-12)


@pytest.mark.parametrize("t", np.linspace(0.05, HALF_PI - 0.05, 9))
def test_arc_curvature_matches_finite_differences_of_the_curve(t):
    """k = (x' y'' - y' x'') / (x'^2 + y'^2)^(3/2) from central differences of arc_point."""
    h = 1e-4
    (xm, ym), (x0, y0), (xp, yp) = geo.arc_point(t - h), geo.arc_point(t), geo.arc_point(t + h)
    dx, dy = (xp - xm) / (2 * h), (yp - ym) / (2 * h)
    ddx, ddy = (xp - 2 * x0 + xm) / h ** 2, (yp - 2 * y0 + ym) / h ** 2
    k_fd = (dx * ddy - dy * ddx) / (dx * dx + dy * dy) ** 1.5
    assert geo.arc_curvature(t) == pytest.approx(k_fd, rel=1e-5)


def test_curvature_values_at_c1_and_c2():
    assert round(geo.arc_curvature(0.0), 3) == -0.184
    assert round(geo.arc_curvature(HALF_PI), 3) == -0.086
    assert geo.arc_curvature(0.0) == pytest.approx(-63.0 / 343.0)
    assert geo.arc_curvature(HALF_PI) == pytest.approx(-63.0 / 729.0)


def test_curvature_along_s_is_the_heading_rate_and_zero_on_the_straights():
    for s in np.linspace(0.2, L_ARC - 0.2, 25):
        h = 1e-4
        dtheta = _angle_diff(geo.point_at_s(s + h)[2], geo.point_at_s(s - h)[2]) / (2 * h)
        assert geo.curvature_at_s(s) == pytest.approx(dtheta, rel=1e-3)
    for s in (-50.0, -0.01, L_ARC + 0.01, L_ARC + 40.0):
        assert geo.curvature_at_s(s) == 0.0
    # reference_point reports the region's own curvature k_c.
    assert geo.reference_point(0.2, -5.0)[3] == 0.0
    assert geo.reference_point(30.0, 7.3)[3] == 0.0
    t = 0.7
    px, py = geo.arc_point(t)
    assert geo.reference_point(px, py)[3] == pytest.approx(_spec_curvature(t), rel=1e-9)


def test_lane_curvature_matches_geometry():
    lane = EllipticArcLane()
    for s in np.linspace(0.0, lane.length, 11):
        assert lane.curvature_at(s) == pytest.approx(_spec_curvature(geo.arc_t_of_s(s)),
                                                     rel=1e-6)


# --------------------------------------------------------------------------- regions, closest


def test_regions():
    assert geo.region_of(0.0, -30.0) == geo.REGION_APPROACH
    assert geo.region_of(0.5, 0.0) == geo.REGION_APPROACH
    assert geo.region_of(2.6, 4.9) == geo.REGION_TURN
    assert geo.region_of(9.0, 7.0) == geo.REGION_TARGET_ROAD
    assert geo.region_of(40.0, 6.0) == geo.REGION_TARGET_ROAD


@pytest.mark.parametrize("d", [-3.0, -1.5, -0.3, 0.0, 0.4, 1.5, 3.0])
def test_closest_point_distance_is_exact_on_the_approach(d):
    for y in (-60.0, -15.5, -0.5):
        offset, dist, heading, kappa, s, region = geo.route_features(-d, y)
        assert region == geo.REGION_APPROACH
        # Travel +y: left of travel is -x.
        assert offset == pytest.approx(d, abs=1e-12) and dist == pytest.approx(abs(d), abs=1e-12)
        assert heading == pytest.approx(HALF_PI) and kappa == 0.0 and s == pytest.approx(y)


@pytest.mark.parametrize("d", [-3.0, -1.5, -0.3, 0.0, 0.4, 1.5, 3.0])
def test_closest_point_distance_is_exact_on_the_target_road(d):
    for x in (9.5, 20.0, 80.0):
        offset, dist, heading, kappa, s, region = geo.route_features(x, 7.0 + d)
        assert region == geo.REGION_TARGET_ROAD
        assert offset == pytest.approx(d, abs=1e-12) and dist == pytest.approx(abs(d), abs=1e-12)
        assert heading == 0.0 and kappa == 0.0
        assert s == pytest.approx(L_ARC + x - 9.0)


@pytest.mark.parametrize("d", [-4.0, -3.0, -1.5, -0.3, 0.0, 0.4, 1.5, 3.0, 4.0])
def test_closest_point_distance_is_exact_on_the_arc(d):
    """Points offset along the arc's normal by d come back with offset d and foot point t.

    |d| stays below the smallest radius of curvature (5.4 m at C1): farther inside the ellipse
    the foot of a normal need not be the closest point (see the brute-force test)."""
    checked = 0
    for t in np.linspace(0.01, HALF_PI - 0.01, 41):
        px, py = geo.arc_point(t)
        psi = geo.arc_heading(t)
        qx, qy = px - d * math.sin(psi), py + d * math.cos(psi)  # left normal
        if geo.region_of(qx, qy) != geo.REGION_TURN:
            continue
        offset, dist, heading, kappa, s, region = geo.route_features(qx, qy)
        assert offset == pytest.approx(d, abs=1e-9)
        assert dist == pytest.approx(abs(d), abs=1e-9)
        assert geo.arc_closest_t(qx, qy) == pytest.approx(t, abs=1e-8)
        assert heading == pytest.approx(psi, abs=1e-8)
        assert s == pytest.approx(geo.arc_s_of_t(t), abs=1e-6)
        checked += 1
    assert checked >= 35


@pytest.mark.parametrize("where", ["near-the-arc", "anywhere-in-region-2"])
def test_arc_closest_point_agrees_with_brute_force_search(where):
    """Near the arc (within 4 m), and anywhere in region 2 including deep inside the ellipse,
    where a point has several normal feet (beyond the evolute, > 5.4 m from the arc)."""
    t_dense = np.linspace(0.0, HALF_PI, 50_001)  # spacing 0.25 mm
    curve = np.stack([9.0 - 9.0 * np.cos(t_dense), 7.0 * np.sin(t_dense)], axis=1)
    rng = np.random.default_rng(0)
    checked = 0
    while checked < 300:
        if where == "near-the-arc":
            t0, d = rng.uniform(0.0, HALF_PI), rng.uniform(-4.0, 4.0)
            px, py = geo.arc_point(t0)
            psi = geo.arc_heading(t0)
            q = np.array([px - d * math.sin(psi), py + d * math.cos(psi)]) + rng.normal(0, 0.3, 2)
        else:
            q = np.array([rng.uniform(-6.0, 9.0), rng.uniform(0.0, 12.0)])
        if geo.region_of(q[0], q[1]) != geo.REGION_TURN:
            continue
        brute = np.min(np.hypot(*(curve - q).T))
        _, dist, *_ = geo.route_features(q[0], q[1])
        t = geo.arc_closest_t(q[0], q[1])
        assert dist == pytest.approx(brute, abs=1e-6)
        assert math.dist(geo.arc_point(t), q) == pytest.approx(brute, abs=1e-6)
        checked += 1


def test_lateral_offset_sign_is_positive_left_of_travel():
    # On the arc the car heads roughly north-east, so the ellipse's outside (up-left) is left.
    t = 0.8
    px, py = geo.arc_point(t)
    assert geo.route_features(px - 0.5, py + 0.5)[0] > 0
    assert geo.route_features(px + 0.5, py - 0.5)[0] < 0


# --------------------------------------------------------------------------- highway-env lane


def test_elliptic_arc_lane_round_trip():
    lane = EllipticArcLane()
    for s in np.linspace(0.0, lane.length, 17):
        for lat in (-1.5, -0.4, 0.0, 0.7, 1.5):
            longitudinal, lateral = lane.local_coordinates(lane.position(s, lat))
            assert longitudinal == pytest.approx(s, abs=1e-6)
            assert lateral == pytest.approx(lat, abs=1e-7)


def test_elliptic_arc_lane_agrees_with_route_features():
    lane = EllipticArcLane()
    rng = np.random.default_rng(1)
    for _ in range(200):
        s, lat = rng.uniform(0.05, lane.length - 0.05), rng.uniform(-2.0, 2.0)
        x, y = lane.position(s, lat)
        offset, _, heading, kappa, route_s, region = geo.route_features(x, y)
        assert region == geo.REGION_TURN
        longitudinal, lateral = lane.local_coordinates(np.array([x, y]))
        assert lateral == pytest.approx(offset, abs=1e-7)
        assert longitudinal == pytest.approx(route_s, abs=1e-5)
        assert lane.heading_at(longitudinal) == pytest.approx(heading, abs=1e-6)
        assert lane.curvature_at(longitudinal) == pytest.approx(kappa, rel=1e-5)


def test_elliptic_arc_lane_config_round_trip_and_highway_env_queries():
    lane = EllipticArcLane()
    clone = EllipticArcLane.from_config(lane.to_config()["config"])
    for s in (0.0, 3.3, lane.length):
        np.testing.assert_allclose(clone.position(s, 0.5), lane.position(s, 0.5))
    # highway-env's own tools work on the network: the closest lane of an arc point is the arc.
    net = build_road_network()
    for t in (0.3, 0.8, 1.2):
        assert net.get_closest_lane_index(np.array(geo.arc_point(t))) == ("C1", "C2", 0)
    assert net.get_closest_lane_index(np.array([0.2, -30.0])) == ("zeta_in", "C1", 0)
    assert lane.on_lane(lane.position(5.0, 1.0)) and not lane.on_lane(lane.position(5.0, 2.0))
