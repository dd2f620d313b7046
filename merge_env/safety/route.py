"""The ego's route as the safety core reads it: tabulated centre line and curvature, the ego's
route coordinates, the conflict zone's end, and the two geometric questions every safety check
asks (docs/safety-core.md):

* "is this target in road gamma's lane" (:func:`target_in_gamma_lane`);
* "is the ego still short of road gamma's lane" (:func:`front_edge_y`, :data:`LANE_LOW_EDGE`).

The route runs up road zeta (s < 0, along +y at x = 0), round the turn's ellipse arc from C1
(s = 0) to C2 (s = ARC_LENGTH), then along road gamma (+x at y = GAMMA_Y). Units: SI, rad.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.dynamics import wrap_angle

# Largest |curvature| of the route [1/m]: the turn's at C1, A B / B^3 (geometry).
KAPPA_MAX = geo.ARC_A * geo.ARC_B / geo.ARC_B ** 3
LANE_LOW_EDGE = geo.GAMMA_Y - 0.5 * geo.LANE_WIDTH  # [m] road gamma's near (south) lane edge
# A sensed target is in road gamma's lane when its centre is within this of the lane's centre
# line [m] and its heading within TARGET_HEADING_TOL of the lane's: the lane's half width plus
# the target's half width (a target whose body overlaps the lane counts), wide of every
# position noise the sensors add (docs/safety-core.md).
TARGET_LATERAL_TOL = 0.5 * geo.LANE_WIDTH + 1.0
TARGET_HEADING_TOL = 0.5  # [rad]

# |curvature| of the turn on a uniform grid of route coordinates (table lookups in the hot loop
# instead of the ellipse's arc-length inversion).
GRID_DS = 0.25  # [m]
GRID_N = int(math.ceil(geo.ARC_LENGTH / GRID_DS)) + 1
GRID_KAPPA = np.array([abs(geo.curvature_at_s(min(i * GRID_DS, geo.ARC_LENGTH - 1e-9)))
                       for i in range(GRID_N)])
GRID_KAPPA[0] = abs(geo.arc_curvature(0.0))  # the turn's own value at C1 (the grid's cell)

# The turn's centre line on a uniform grid, for O(1) lookups in the hot loop. Linear
# interpolation between points 5 cm apart departs from the ellipse by < k ds^2 / 8 = 0.06 mm.
ROUTE_DS = 0.05  # [m]
ROUTE_N = int(math.ceil(geo.ARC_LENGTH / ROUTE_DS)) + 1
ROUTE_TABLE = np.array([geo.point_at_s(min(i * ROUTE_DS, geo.ARC_LENGTH))
                        for i in range(ROUTE_N)])


@nb.njit(cache=True)
def route_point(s: float) -> tuple[float, float, float]:
    """Centre-line point and heading at route coordinate s (geometry.point_at_s, tabulated)."""
    if s <= 0.0:
        return 0.0, s, geo.HALF_PI
    if s >= geo.ARC_LENGTH:
        return geo.C2[0] + (s - geo.ARC_LENGTH), geo.GAMMA_Y, 0.0
    x = s / ROUTE_DS
    i = min(int(x), ROUTE_N - 2)
    f = x - i
    a, b = ROUTE_TABLE[i], ROUTE_TABLE[i + 1]
    return ((1.0 - f) * a[0] + f * b[0], (1.0 - f) * a[1] + f * b[1],
            (1.0 - f) * a[2] + f * b[2])


@nb.njit(cache=True)
def max_kappa(s_a: float, s_b: float) -> float:
    """Largest |k| of the route on [s_a, s_b] (grid cells that the interval touches)."""
    if s_b < 0.0 or s_a > geo.ARC_LENGTH:
        return 0.0
    i0 = max(int(math.floor(max(s_a, 0.0) / GRID_DS)), 0)
    i1 = min(int(math.ceil(min(s_b, geo.ARC_LENGTH) / GRID_DS)), GRID_N - 1)
    best = 0.0
    for i in range(i0, i1 + 1):
        best = max(best, GRID_KAPPA[i])
    return best


@nb.njit(cache=True)
def ego_on_route(ego: np.ndarray) -> tuple[float, float, float, float, float]:
    """(s, lateral offset D, heading error, speed, speed along the route) of an ego state
    [v_l, v_c, omega, x, y, theta]."""
    offset, _, ref_heading, _, s, _ = geo.route_features(ego[3], ego[4])
    e_psi = wrap_angle(ego[5] - ref_heading)
    speed = math.hypot(ego[0], ego[1])
    along = max(ego[0] * math.cos(e_psi) - ego[1] * math.sin(e_psi), 0.0)
    return s, offset, e_psi, speed, along


@nb.njit(cache=True)
def _bottom_y(s: float, l: float, w: float) -> float:
    px, py, heading = route_point(s)
    return py - l * abs(math.sin(heading)) - w * abs(math.cos(heading))


@nb.njit(cache=True)
def fully_in_lane_s(l: float, w: float) -> float:
    """Smallest route coordinate from which the nominal footprint (half sizes l, w, on the
    route) lies above road gamma's near lane edge: the end of the conflict zone."""
    lo, hi = 0.0, geo.ARC_LENGTH + 10.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _bottom_y(mid, l, w) >= LANE_LOW_EDGE:
            hi = mid
        else:
            lo = mid
    return hi


@nb.njit(cache=True)
def stop_line_s(l: float, w: float) -> float:
    """Largest route coordinate at which the nominal footprint (half sizes l, w, on the route)
    still lies below road gamma's near lane edge: the last place the car may stand."""
    lo, hi = -20.0, geo.ARC_LENGTH
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        x, y, heading = route_point(mid)
        if front_edge_y(y, heading, l, w) > LANE_LOW_EDGE:
            hi = mid
        else:
            lo = mid
    return lo


@nb.njit(cache=True)
def front_edge_y(y: float, theta: float, half_length: float, half_width: float) -> float:
    """Highest y [m] of a footprint at (y, theta): its corner nearest road gamma."""
    return y + half_length * abs(math.sin(theta)) + half_width * abs(math.cos(theta))


@nb.njit(cache=True)
def target_in_gamma_lane(y: float, heading: float) -> bool:
    """A sensed target (centre y, heading) drives in road gamma's lane (the module docstring):
    the one test of it that every policy and the verifier use."""
    return (abs(y - geo.GAMMA_Y) <= TARGET_LATERAL_TOL
            and abs(wrap_angle(heading)) <= TARGET_HEADING_TOL)


__all__ = [
    "GRID_DS", "GRID_KAPPA", "GRID_N", "KAPPA_MAX", "LANE_LOW_EDGE", "ROUTE_DS", "ROUTE_N",
    "ROUTE_TABLE", "TARGET_HEADING_TOL", "TARGET_LATERAL_TOL", "ego_on_route",
    "front_edge_y", "fully_in_lane_s", "max_kappa", "route_point", "stop_line_s",
    "target_in_gamma_lane",
]
