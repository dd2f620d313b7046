"""What the ego's real capability buys: the distance a verified merge in front of a single
non-yielding target needs (docs/sensing-limit.md's table, docs/safety-core.md).

The distance is the least one, along road gamma from the ego's x to the target's centre, at
which the verifier's *clear* (merge_env.safety.rollouts: the world's own car at mu_hat with the
one margin) is verified; found by bisection on :meth:`FailSafeVerifier.verify` itself, so the
table measures the verifier the policies use.
"""

from __future__ import annotations

import math

import numpy as np

from merge_env import geometry as geo
from merge_env.safety.rollouts import route_steer
from merge_env.safety.route import route_point, stop_line_s
from merge_env.safety.verifier import FailSafeVerifier, TargetSet


def route_state(s: float, speed: float) -> np.ndarray:
    """An ego state on the centre line at route coordinate ``s``, along the route at ``speed``,
    not rotating (v_l = speed, v_c = 0, omega = 0)."""
    x, y, heading = route_point(s)
    return np.array([speed, 0.0, 0.0, x, y, heading])


def stop_line_start(verifier: FailSafeVerifier, speed: float, before: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(ego, applied) of a start on the centre line ``before`` metres short of the stop line
    (the last place the car may stand, merge_env.safety.route.stop_line_s), at ``speed``, the
    wheels at the pursuit's angle and no force applied."""
    veh = verifier.vehicle
    ego = route_state(float(stop_line_s(veh.half_length, veh.half_width)) - before, speed)
    return ego, np.array([0.0, route_steer(ego, speed, verifier.params)])


def merge_holds(verifier: FailSafeVerifier, ego: np.ndarray, applied: np.ndarray,
                distance: float, speed: float, mu_hat: float = 1.0) -> bool:
    """Whether *clear* is verified in front of one target on road gamma's centre line
    ``distance`` [m] upstream of the ego's x at ``speed`` [m/s] (its estimate exact)."""
    target = TargetSet.from_arrays(np.array([[float(ego[3]) - distance, geo.GAMMA_Y, speed,
                                              0.0]]))
    return verifier.verify(ego, applied, target, mu_hat).clear_safe


def required_distance(verifier: FailSafeVerifier, ego: np.ndarray, applied: np.ndarray,
                      speed: float, mu_hat: float = 1.0, resolution: float = 0.25,
                      far: float = 300.0) -> float:
    """The least distance (module docstring), rounded up to ``resolution`` [m]; inf if even
    ``far`` does not verify."""
    if not merge_holds(verifier, ego, applied, far, speed, mu_hat):
        return math.inf
    lo, hi = 0.0, far
    while hi - lo > 0.5 * resolution:
        mid = 0.5 * (lo + hi)
        if merge_holds(verifier, ego, applied, mid, speed, mu_hat):
            hi = mid
        else:
            lo = mid
    return math.ceil(hi / resolution) * resolution


__all__ = ["merge_holds", "required_distance", "route_state", "stop_line_start"]
