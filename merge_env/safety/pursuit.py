"""Pure pursuit of the route (Coulter 1992): the one steering law of the fail-safes, the rule
baseline and PDM's proposals (docs/safety-core.md).

Pure pursuit is exact on a circle when measured from the rear axle: the arc through the rear
axle and the look-ahead point has curvature 2 sin(alpha) / d. The linear bicycle's understeer
feed-forward K_us v^2 kappa (Rajamani eq 3.15) makes the dynamic bicycle hold that arc instead
of drifting wide.
"""

from __future__ import annotations

import math

import numba as nb

from merge_env import geometry as geo
from merge_env.safety.route import route_point


@nb.njit(cache=True)
def lookahead(speed: float, ld_min: float, ld_gain: float, ld_max: float) -> float:
    """Look-ahead distance [m]: ld_min + ld_gain v, within [ld_min, ld_max]."""
    return min(max(ld_min + ld_gain * speed, ld_min), ld_max)


@nb.njit(cache=True)
def rear_axle_s(x: float, y: float, theta: float, b: float) -> float:
    """Route coordinate [m] of the rear axle of a car at (x, y, theta), ``b`` behind its centre
    of gravity (a closest-point search on the route)."""
    return geo.route_features(x - b * math.cos(theta), y - b * math.sin(theta))[4]


@nb.njit(cache=True)
def pursuit_steer(x: float, y: float, theta: float, speed: float, s_rear: float, offset: float,
                  b: float, wheelbase: float, kus: float, ld_min: float, ld_gain: float,
                  ld_max: float, steer_max: float) -> float:
    """Commanded front steering angle [rad] that pursues the centre line shifted ``offset`` [m]
    to the left of travel, from the rear axle at route coordinate ``s_rear``, for a car at
    (x, y, theta) [m, m, rad] driving at ``speed`` [m/s]; within +-``steer_max``."""
    rx, ry = x - b * math.cos(theta), y - b * math.sin(theta)
    px, py, ph = route_point(s_rear + lookahead(speed, ld_min, ld_gain, ld_max))
    if offset != 0.0:
        px -= offset * math.sin(ph)
        py += offset * math.cos(ph)
    dx, dy = px - rx, py - ry
    alpha = math.atan2(dy, dx) - theta
    kappa = 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-3)
    delta = math.atan(wheelbase * kappa) + kus * speed * speed * kappa
    return min(max(delta, -steer_max), steer_max)
