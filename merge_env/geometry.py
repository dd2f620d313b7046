"""Reference layout of the orthogonal right-turn intersection (docs/model.md §1, paper Fig. 1).

Pure, compiled functions of a position: region, closest centre-line point, signed distance,
heading and curvature of the reference, and the arc-length coordinate along the ego's route.
The environment, the metrics and the MPC share them.

Frame G: metres, x east, y north, headings counter-clockwise from +x.

* Road zeta (region 1): centre line x = 0, travel +y, y <= 0.  C1 = (0, 0).
* Turn (region 2): quarter ellipse p(t) = (CX - A cos t, B sin t), t in [0, pi/2],
  centre (CX, 0) = (9, 0), semi-axes A = 9 m (x), B = 7 m (y).  C2 = (9, 7).
* Road gamma (region 3): centre line y = 7, travel +x, x >= 9.

Route coordinate ``s`` [m]: 0 at C1, negative on road zeta, ARC_LENGTH at C2.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

C1 = (0.0, 0.0)  # [m] intersection entrance
C2 = (9.0, 7.0)  # [m] intersection exit
ARC_CX = 9.0  # [m] ellipse centre x
ARC_A = 9.0  # [m] semi-axis along x
ARC_B = 7.0  # [m] semi-axis along y
GAMMA_Y = 7.0  # [m] road gamma centre line
LANE_WIDTH = 3.0  # [m] "the road width is 3 m"
INTERSECTION_CENTRE = (0.0, 7.0)  # [m] crossing of the two straight centre lines
HALF_PI = 0.5 * math.pi

REGION_APPROACH = 1
REGION_TURN = 2
REGION_TARGET_ROAD = 3


@nb.njit(cache=True)
def arc_point(t: float) -> tuple[float, float]:
    return ARC_CX - ARC_A * math.cos(t), ARC_B * math.sin(t)


@nb.njit(cache=True)
def arc_heading(t: float) -> float:
    """Tangent direction of the arc: pi/2 at C1, 0 at C2."""
    return math.atan2(ARC_B * math.cos(t), ARC_A * math.sin(t))


@nb.njit(cache=True)
def arc_curvature(t: float) -> float:
    """Signed curvature k(t) = -A B / (A^2 sin^2 t + B^2 cos^2 t)^(3/2) [1/m] (negative: right)."""
    s, c = math.sin(t), math.cos(t)
    return -ARC_A * ARC_B / (ARC_A * ARC_A * s * s + ARC_B * ARC_B * c * c) ** 1.5


@nb.njit(cache=True)
def arc_speed(t: float) -> float:
    """|p'(t)| [m/rad]: arc length per unit of the ellipse parameter (ds = |p'(t)| dt)."""
    s, c = math.sin(t), math.cos(t)
    return math.sqrt(ARC_A * ARC_A * s * s + ARC_B * ARC_B * c * c)


def _arc_length_table(n: int = 4097) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, HALF_PI, n)
    speed = np.sqrt((ARC_A * np.sin(t)) ** 2 + (ARC_B * np.cos(t)) ** 2)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
    return t, s


ARC_T_TABLE, ARC_S_TABLE = _arc_length_table()
ARC_LENGTH = float(ARC_S_TABLE[-1])  # [m] about 12.62


@nb.njit(cache=True)
def gamma_route_s(x: float) -> float:
    """Route coordinate s [m] (0 at C1) of the point at ``x`` on road gamma: the turn's arc,
    then road gamma from C2 (compiled: planners call it inside their kernels)."""
    return ARC_LENGTH + (x - C2[0])


def goal_route_s(x_goal: float) -> float:
    """Route coordinate s [m] (0 at C1) of the goal line x = ``x_goal`` on road gamma: the turn's
    arc, then road gamma from C2. The one owner of the goal's s (env, observation, scores)."""
    return float(gamma_route_s(x_goal))


@nb.njit(cache=True)
def in_gamma_lane(x: float, y: float) -> bool:
    """The point (the ego's centre) occupies road gamma's lane: the targets' IDM then treats
    the ego as a leader, and the longitudinal safety measures pair it with the targets."""
    return x > -LANE_WIDTH and abs(y - GAMMA_Y) < LANE_WIDTH


@nb.njit(cache=True)
def in_gamma_lane_mask(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`in_gamma_lane` per sample."""
    out = np.empty(x.shape[0], dtype=np.bool_)
    for k in range(x.shape[0]):
        out[k] = in_gamma_lane(x[k], y[k])
    return out


@nb.njit(cache=True)
def arc_s_of_t(t: float) -> float:
    return np.interp(t, ARC_T_TABLE, ARC_S_TABLE)


@nb.njit(cache=True)
def arc_t_of_s(s: float) -> float:
    return np.interp(s, ARC_S_TABLE, ARC_T_TABLE)


_N_GRID = 16  # coarse grid of arc_closest_t's starting guess (0.8 m apart along the arc)


@nb.njit(cache=True)
def arc_closest_t(x: float, y: float) -> float:
    """Parameter of the closest point of the arc to (x, y), by Newton on (p - q) . p' = 0."""
    # Eccentric-angle guess, exact on the ellipse itself.
    t = math.atan2(y / ARC_B, (ARC_CX - x) / ARC_A)
    t = min(max(t, 0.0), HALF_PI)
    # Deep inside the ellipse (beyond its evolute, > 5.4 m from the arc) a point has several
    # normal feet and Newton can settle on a far one: start from the best of a coarse grid.
    px, py = arc_point(t)
    best = (px - x) ** 2 + (py - y) ** 2
    for k in range(_N_GRID + 1):
        tk = HALF_PI * k / _N_GRID
        px, py = arc_point(tk)
        dk = (px - x) ** 2 + (py - y) ** 2
        if dk < best:
            best, t = dk, tk
    for _ in range(8):
        st, ct = math.sin(t), math.cos(t)
        px, py = ARC_CX - ARC_A * ct, ARC_B * st
        dx, dy = ARC_A * st, ARC_B * ct  # p'(t)
        ddx, ddy = ARC_A * ct, -ARC_B * st  # p''(t)
        ex, ey = px - x, py - y
        g = ex * dx + ey * dy
        h = dx * dx + dy * dy + ex * ddx + ey * ddy
        if h <= 1e-9:
            h = dx * dx + dy * dy
        step = g / h
        t = min(max(t - step, 0.0), HALF_PI)
        if abs(step) < 1e-12:
            break
    return t


@nb.njit(cache=True)
def region_of(x: float, y: float) -> int:
    """Paper Fig. 1 control regions: 1 before C1, 2 in the turn, 3 on road gamma after C2."""
    if x >= C2[0]:
        return REGION_TARGET_ROAD
    if y <= C1[1]:
        return REGION_APPROACH
    return REGION_TURN


@nb.njit(cache=True)
def reference_point(x: float, y: float) -> tuple[float, float, float, float, float, int]:
    """Closest point on the region's own centre-line section.

    Returns ``(px, py, heading, curvature, s, region)``: the point [m], the reference heading
    [rad] and curvature k_c [1/m] there, its route coordinate s [m], and the region.
    """
    region = region_of(x, y)
    if region == REGION_APPROACH:
        return 0.0, y, HALF_PI, 0.0, y, region
    if region == REGION_TARGET_ROAD:
        return x, GAMMA_Y, 0.0, 0.0, ARC_LENGTH + (x - C2[0]), region
    t = arc_closest_t(x, y)
    px, py = arc_point(t)
    return px, py, arc_heading(t), arc_curvature(t), arc_s_of_t(t), region


@nb.njit(cache=True)
def route_features(x: float, y: float) -> tuple[float, float, float, float, float, int]:
    """Signed lateral offset D [m] (positive left of travel), distance |D| [m], reference heading
    [rad], curvature k_c [1/m], route coordinate s [m] and region."""
    px, py, heading, kappa, s, region = reference_point(x, y)
    offset = -(x - px) * math.sin(heading) + (y - py) * math.cos(heading)
    return offset, abs(offset), heading, kappa, s, region


@nb.njit(cache=True)
def curvature_at_s(s: float) -> float:
    """Reference curvature at route coordinate s (0 on the straights)."""
    if s <= 0.0 or s >= ARC_LENGTH:
        return 0.0
    return arc_curvature(arc_t_of_s(s))


@nb.njit(cache=True)
def abs_curvature_grid(s: np.ndarray) -> np.ndarray:
    """|curvature_at_s| at every route coordinate of ``s`` (one compiled loop: the speed
    profile's grid has thousands of samples, and a Python call per sample was most of an
    evaluated episode's bookkeeping)."""
    out = np.empty(s.shape[0])
    for i in range(s.shape[0]):
        out[i] = abs(curvature_at_s(s[i]))
    return out


@nb.njit(cache=True)
def point_at_s(s: float) -> tuple[float, float, float]:
    """Centre-line point and heading at route coordinate s."""
    if s <= 0.0:
        return 0.0, s, HALF_PI
    if s >= ARC_LENGTH:
        return C2[0] + (s - ARC_LENGTH), GAMMA_Y, 0.0
    t = arc_t_of_s(s)
    px, py = arc_point(t)
    return px, py, arc_heading(t)


@nb.njit(cache=True)
def entry_v_cap(comfort_accel: float, speed_limit: float) -> float:
    """v_cap at the turn's entry C1, eq (17) at k_c = k(t = 0) [m/s]."""
    return v_cap(arc_curvature(0.0), REGION_TURN, comfort_accel, speed_limit)


@nb.njit(cache=True)
def approach_preview(v_entry: float, decel: float, s: float) -> float:
    """sqrt(v_entry^2 + 2 decel |s|) [m/s] on road zeta (s <= 0): the speed from which braking
    at ``decel`` reaches the turn's entry cap ``v_entry`` at C1 (the MPC's ``approach_decel``
    and the RL reward's ``speed_preview_decel`` both read v_cap this way)."""
    return math.sqrt(v_entry * v_entry + 2.0 * decel * max(-s, 0.0))


@nb.njit(cache=True)
def v_cap(kappa: float, region: int, comfort_accel: float, speed_limit: float) -> float:
    """Soft speed bound, eq (17): sqrt(alpha / |k_c|) in the turn, the limit on the straights."""
    if region == REGION_TURN and kappa != 0.0:
        return min(math.sqrt(comfort_accel / abs(kappa)), speed_limit)
    return speed_limit
