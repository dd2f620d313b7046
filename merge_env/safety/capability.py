"""The ego's *clear* at its real capability, and the distance a merge in front of a
non-yielding target needs (issue 32, items 2 and 5; docs/safety-core.md).

*clear* is an emergency manoeuvre. It is rolled out here with the world's own dynamics: the
env's car, RK4 at the env's substep, the tyres with their friction ellipse, and the actuator
rate limits (:func:`merge_env.dynamics.integrate_actuated`). The controller is the fail-safe's
pure-pursuit steering (:func:`merge_env.failsafe.pursuit_steer`). Its speed and traction
budgets use the friction ellipse of mu_hat up to one stated margin (``MU_MARGIN``, for the
estimate's error). Nothing else is made pessimistic: no lower model of the ego, no comfort
cap in the turn, and no RSS distance added at the end.

:func:`required_distance` then asks how far upstream a non-yielding target at speed v may be
for the rollout's footprints to stay disjoint from its occupancy. The occupancy is
:func:`merge_env.occupancy.occupancy_box` at ``k`` sigma. The check ends where the design
ends it (docs/safety-core.md): the ego is fully in road gamma's lane, at least as fast as the
target's mean speed, and ahead of its occupancy. The rollout of one start is computed once;
targets and distances are checked against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.dynamics import (
    P_MU,
    VR_UTIL_F,
    VR_UTIL_R,
    G,
    integrate_actuated,
    integrator_code,
    vehicle_report,
)
from merge_env.failsafe import (
    FailSafeVerifier,
    clear_envelope,
    clear_speed_cap,
    ego_on_route,
    fully_in_lane_s,
    pursuit_steer,
    traction_accel,
)
from merge_env.occupancy import NOISE_STEP, occupancy_box
from merge_env.safety.region import rectangles_overlap

MU_MARGIN = 0.1  # the one margin: the road may be this much worse than mu_hat says
CONTROL_HEADROOM = 0.9  # the controller's share of the road's friction ellipse (tracking)
CHECK_DT = 0.05  # [s] interval of the rollout's samples and of the overlap tests
HORIZON = 10.0  # [s] the check's cap: a stated time (docs/safety-core.md)
SPEED_TOLERANCE = 0.05  # [m/s] "at least as fast as the target": v_ego >= v - this


@dataclass(frozen=True)
class ClearRollout:
    """Samples of one *clear* every CHECK_DT from t = 0: time [s], ego state (K, 6), applied
    input (K, 2), route coordinate s [m], speed [m/s], and the peak tyre utilisation."""

    t: np.ndarray
    ego: np.ndarray
    applied: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    peak_utilisation: float


def route_state(s: float, speed: float) -> np.ndarray:
    """An ego state on the centre line at route coordinate ``s``, along the route at ``speed``,
    not rotating (v_l = speed, v_c = 0, omega = 0)."""
    x, y, heading = geo.point_at_s(s)
    return np.array([speed, 0.0, 0.0, x, y, heading])


@nb.njit(cache=True)
def _clear_kernel(ego0: np.ndarray, applied0: np.ndarray, p: np.ndarray, fp: np.void,
                  mu: float, budget: float, substep: float, n_sub: int, method: int,
                  egos: np.ndarray, applied: np.ndarray, s_arr: np.ndarray,
                  v_arr: np.ndarray) -> float:
    """:func:`clear_rollout`'s loop, compiled: fills the sample arrays, returns the peak tyre
    utilisation."""
    envelope = clear_envelope(mu, fp)
    ego, u = ego0.copy(), applied0.copy()
    command = np.zeros(2)
    peak = 0.0
    n = egos.shape[0]
    for i in range(n):
        s, _, _, speed, _ = ego_on_route(ego)
        egos[i], applied[i], s_arr[i], v_arr[i] = ego, u, s, speed
        if i == n - 1:
            break
        # the cap a little ahead: the speed loop's lag and the car's length
        cap = min(clear_speed_cap(s, envelope, mu, fp),
                  clear_speed_cap(s + speed * 2.0 * CHECK_DT, envelope, mu, fp))
        if speed < cap:  # a deadbeat speed loop: reach the cap within about one interval
            a = min(traction_accel(s, speed, mu, fp), (cap - speed) / CHECK_DT)
        else:
            a = -min((speed - cap) / CHECK_DT, budget * mu * G)
        command[0] = min(max(0.5 * fp.mass * a, fp.force_min), fp.force_max)
        command[1] = pursuit_steer(ego, fp)
        ego, u = integrate_actuated(ego, u, command, p, substep, n_sub, method)
        rep = vehicle_report(ego, u, p)
        peak = max(peak, rep[VR_UTIL_F], rep[VR_UTIL_R])
    return peak


def clear_rollout(verifier: FailSafeVerifier, params: np.ndarray, ego0: np.ndarray,
                  applied0: np.ndarray, mu_hat: float, *, margin: float = MU_MARGIN,
                  horizon: float = HORIZON, substep: float = 0.005, integrator: str = "rk4"
                  ) -> ClearRollout:
    """*clear* from ``ego0`` with the actuators at ``applied0``: pure pursuit of the route and a
    speed loop on the allowed maximum (the speed limit; in the turn sqrt(a_lat / |k|) with
    a_lat = CONTROL_HEADROOM mu g, braking ahead of each cap at the ellipse's remainder),
    accelerating with the drive's full force within the driven axle's remainder of the
    ellipse, integrated with ``params`` (the env's car: :meth:`VehicleParams.as_array`) on
    a road of friction (1 - margin) mu_hat, the worst that mu_hat's error allows. Every
    budget is CONTROL_HEADROOM of that road's ellipse. ``substep`` is the integration step
    (the env's 5 ms by default; a coarser one is cheaper, docs/safety-core.md).

    The command is held for CHECK_DT, as the verifier's own controllers are."""
    # The margin is on the road: the car is rolled out on the worst road mu_hat's error
    # allows, so a real road at least that good leaves the tyres room. The controller keeps
    # CONTROL_HEADROOM of that road's ellipse for tracking: at the whole ellipse the front
    # tyres saturate in the turn and the car runs wide of the lane (docs/safety-core.md).
    mu = (1.0 - margin) * mu_hat
    budget = CONTROL_HEADROOM
    fp = verifier.params.copy()
    fp["clear_frac"] = budget  # the turn's speed cap and the braking for it
    fp["clear_lat"] = budget * mu * G
    # Front drive: the driven axle carries b / L of the weight (static loads), so the drive's
    # ellipse is that share of the car's.
    veh = verifier.vehicle
    fp["traction_frac"] = budget * veh.b / veh.wheelbase
    p = params.copy()
    p[P_MU] = mu
    n_sub = max(1, int(round(CHECK_DT / substep)))
    n = int(round(horizon / CHECK_DT)) + 1
    t = CHECK_DT * np.arange(n)
    egos, applied = np.empty((n, 6)), np.empty((n, 2))
    s_arr, v_arr = np.empty(n), np.empty(n)
    peak = _clear_kernel(np.asarray(ego0, dtype=np.float64), np.asarray(applied0, dtype=np.float64),
                         p, fp, mu, budget, CHECK_DT / n_sub, n_sub,
                         integrator_code(integrator), egos, applied, s_arr, v_arr)
    return ClearRollout(t, egos, applied, s_arr, v_arr, float(peak))


def _target(x0: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """A target's estimate as the occupancy takes it: mean [x, y, vx, vy] on road gamma, known
    exactly at t = 0 (the noise is the process's, not the tracker's)."""
    return np.array([x0, geo.GAMMA_Y, speed, 0.0]), np.zeros((4, 4))


def merge_holds(roll: ClearRollout, x0: float, speed: float, k: float, *, ego_l: float,
                ego_w: float, t_l: float, t_w: float, sigma_x2: float, sigma_y2: float,
                k_lat: float) -> tuple[bool, float]:
    """(holds, end time): the rollout's footprints are disjoint from the occupancy of a
    non-yielding target starting at ``x0`` at ``speed``, over every CHECK_DT interval, until
    the ego is fully in the lane, no slower than the target and ahead of its occupancy."""
    mean, cov = _target(x0, speed)
    s_in = fully_in_lane_s(ego_l, ego_w)
    for i in range(len(roll.t) - 1):
        t0, t1 = roll.t[i], roll.t[i + 1]
        cx, cy, hl, hw = occupancy_box(mean, cov, 0.0, t0, t1, k, t_l, t_w, sigma_x2,
                                       sigma_y2, k_lat, NOISE_STEP)
        for e in (roll.ego[i], roll.ego[i + 1]):
            if rectangles_overlap(e[3], e[4], e[5], ego_l, ego_w, cx, cy, 0.0, hl, hw):
                return False, float(t1)
        e = roll.ego[i + 1]
        ahead = e[3] - ego_l > cx + hl  # the ego's rear beyond the occupancy's front
        if roll.s[i + 1] >= s_in and roll.speed[i + 1] >= speed - SPEED_TOLERANCE and ahead:
            return True, float(t1)
    return False, float(roll.t[-1])


def required_distance(roll: ClearRollout, speed: float, k: float, *, resolution: float = 0.25,
                      max_distance: float = 400.0, **occupancy: float) -> float:
    """The least distance d [m] (the ego's x at t = 0 minus the target's centre's) at which the
    merge holds, to ``resolution``; inf if it fails at ``max_distance``. Bisection: a target
    further upstream has its occupancy further back at every time, so the merge that holds
    at d holds beyond it (tests/test_safety_capability.py checks it on a grid)."""
    x_ego = float(roll.ego[0, 3])

    def holds(d: float) -> bool:
        return merge_holds(roll, x_ego - d, speed, k, **occupancy)[0]

    if not holds(max_distance):
        return math.inf
    lo, hi = 0.0, max_distance
    if holds(lo):
        return 0.0
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if holds(mid):
            hi = mid
        else:
            lo = mid
    return math.ceil(hi / resolution) * resolution


def stop_line_start(verifier: FailSafeVerifier, speed: float, before: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(ego, applied) of a start on the centre line ``before`` metres ahead of the stop line,
    at ``speed``, the wheels at the pursuit's angle; at rest the brake holds the car (the
    verifier's stop holding force), moving the force is 0."""
    s_line = verifier.stop_line(route_state(0.0, 0.0))
    ego = route_state(s_line - before, speed)
    steer = pursuit_steer(ego, verifier.params)
    hold = -0.5 * verifier.vehicle.mass * verifier.config.stop_friction_fraction * G
    force = max(hold, verifier.vehicle.force_min) if speed == 0.0 else 0.0
    return ego, np.array([force, steer])


def occupancy_args(verifier: FailSafeVerifier) -> dict[str, float]:
    """The occupancy's geometry and noise as :func:`merge_holds` takes them."""
    fp = verifier.params
    return {"ego_l": float(fp["ego_l"]), "ego_w": float(fp["ego_w"]), "t_l": float(fp["t_l"]),
            "t_w": float(fp["t_w"]), "sigma_x2": float(fp["sx2"]), "sigma_y2": float(fp["sy2"]),
            "k_lat": float(fp["klat"])}


__all__ = [
    "CHECK_DT", "HORIZON", "MU_MARGIN", "ClearRollout", "clear_rollout", "merge_holds",
    "occupancy_args", "required_distance", "route_state", "stop_line_start",
]
