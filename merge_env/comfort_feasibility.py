"""Whether a start admits a longitudinal profile that is comfortable in the raw signal: the
braking half of the episode record's ``comfort_feasible`` (docs/metrics.md, "Comfort
feasibility").

A profile is raw-comfortable when its unfiltered a_lon stays in nuPlan's box [-4.05, 2.40]
m/s^2 and its jerk (a_k - a_{k-1}) / dt within +-4.13 m/s^3 from the reset sample on, with
a = 0 before t = 0 (the car cruised at its start speed before reset). The start is feasible
when such a profile, on a point mass along the centre line, is down to the turn's speed cap
(eq 17 at the env's comfort_accel) by the cap's route coordinate, at C1 and at the turn's
tightest cap (:func:`check_points`). The samples are the env's, dt apart, with a linear
a_lon between them: v and s by the trapezoidal rule.

The fastest-braking raw-comfortable profile is the jerk-limited ramp :func:`brake_envelope`:
every feasible profile's a_k is at least max(a_min, a_0 - k J dt), the envelope reaches that
bound at every sample at once, so its v and s are the pointwise least; it is down to a cap
at its first sample K with v_K <= cap, at the least distance any profile can be
(:func:`reach_distance`; :func:`reach_distance_lp` solves the same question as a linear
programme, tests/test_comfort_bound.py holds the two equal).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from merge_env import geometry as geo
from merge_env.scoring import COMFORT_BOUNDS
from merge_env.speed_profile import speed_caps

A_MIN = COMFORT_BOUNDS["min_lon_accel"]  # [m/s^2] nuPlan's box, applied to the raw a_lon
A_MAX = COMFORT_BOUNDS["max_lon_accel"]  # [m/s^2]
JERK = COMFORT_BOUNDS["max_abs_lon_jerk"]  # [m/s^3] applied to (a_k - a_{k-1}) / dt
HORIZON = 100  # samples after reset the profile may use; 10 s at the env's 0.1 s covers the
# slowest random start (15 m/s to 4 m/s in about 3.7 s) with room to spare
CHECK_SAMPLES = 2001  # route samples of the turn searched for its tightest cap


@functools.lru_cache(maxsize=8)
def check_points(comfort_accel: float, speed_limit: float) -> tuple[tuple[float, float], ...]:
    """``((0, v_cap(C1)), (s*, v_cap(s*)))``: the cap at C1 and the turn's tightest cap (eq 17
    at ``comfort_accel``, the speed limit where the curvature is 0). Past s* the caps rise, so a
    profile down to the tightest cap by s* stays under every later one."""
    s = np.linspace(0.0, geo.ARC_LENGTH, CHECK_SAMPLES)
    kappa = np.array([abs(geo.curvature_at_s(float(x))) for x in s])
    caps = speed_caps(kappa, comfort_accel, speed_limit)
    i = int(np.argmin(caps))
    return (0.0, float(caps[0])), (float(s[i]), float(caps[i]))


def brake_envelope(v0: float, a0: float, dt: float, horizon: int = HORIZON
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a, v, s)`` over samples 0..horizon of the fastest-braking raw-comfortable profile from
    speed ``v0`` and the reset sample's ``a0``: a_k = max(A_MIN, a_{k-1} - JERK dt), v and s
    by the trapezoidal rule from (v0, 0). Not clipped at v = 0: the caller stops at its cap."""
    k = np.arange(horizon + 1, dtype=float)
    a = np.maximum(A_MIN, a0 - JERK * dt * k)
    v = v0 + np.concatenate([[0.0], np.cumsum(0.5 * dt * (a[1:] + a[:-1]))])
    s = np.concatenate([[0.0], np.cumsum(0.5 * dt * (v[1:] + v[:-1]))])
    return a, v, s


def reach_distance(v0: float, v_cap: float, a0: float, dt: float,
                   horizon: int = HORIZON) -> float:
    """The least distance [m] from the start at which a raw-comfortable profile's speed is at
    most ``v_cap`` (0 if v0 already is; inf if no sample within ``horizon`` gets there, or the
    reset sample itself is outside the box or its jump from a = 0 is above the jerk bound).

    Exact when, after its first sample under the cap, the envelope can release its braking at
    the jerk bound without stopping: v_cap > A_MIN^2 / (2 JERK) + |A_MIN| dt (2.4 m/s at
    0.1 s; the turn's tightest cap is 4.04 m/s). ValueError otherwise."""
    if v0 <= v_cap:
        return 0.0
    if not A_MIN <= a0 <= A_MAX or abs(a0) > JERK * dt:
        return math.inf
    if v_cap <= A_MIN * A_MIN / (2.0 * JERK) + abs(A_MIN) * dt:
        raise ValueError(f"v_cap: must be above {A_MIN * A_MIN / (2 * JERK) + abs(A_MIN) * dt:.3f}"
                         f" m/s (the envelope's release must not stop the car), got {v_cap}")
    _, v, s = brake_envelope(v0, a0, dt, horizon)
    under = np.flatnonzero(v[1:] <= v_cap)
    return float(s[under[0] + 1]) if under.size else math.inf


def brake_feasible(s0: float, v0: float, a0: float, comfort_accel: float, speed_limit: float,
                   dt: float, lp: bool = False, horizon: int = HORIZON) -> bool:
    """Whether a raw-comfortable profile from route coordinate ``s0`` (< 0 on the approach),
    speed ``v0`` and reset acceleration ``a0`` is down to the turn's caps in time: at each
    :func:`check_points` point (s_c, v_c), :func:`reach_distance` is at most s_c - s0. A start
    in the turn (s0 > 0) has nothing to bound. ``lp``: by :func:`reach_distance_lp` (slow; a
    check); ``horizon``: samples after reset the profile may use."""
    if s0 > 0.0:
        return True
    reach = reach_distance_lp if lp else reach_distance
    return all(s0 + reach(v0, v_c, a0, dt, horizon) <= s_c
               for s_c, v_c in check_points(float(comfort_accel), float(speed_limit)))


def reach_distance_lp(v0: float, v_cap: float, a0: float, dt: float,
                      horizon: int = HORIZON, exhaustive: bool = False) -> float:
    """:func:`reach_distance` as linear programmes (a check on it, tests/
    test_comfort_bound.py): the free samples a_1..a_horizon in the box, |a_k - a_{k-1}|
    <= JERK dt from a_0 = ``a0``, v_k >= 0 at every sample; for each K, f(K) = the least s_K
    subject to v_K <= v_cap; the least f(K) over K.

    f is infinite below some K* and nondecreasing from K* on (a profile optimal for K + 1,
    blended with the envelope braked to K and released, is down to the cap at K no further
    on), and "v_K <= v_cap has a solution" holds from K* on; so K* is found by bisection on
    that feasibility and f(K*) is the answer. ``exhaustive`` solves every K instead.
    scipy.optimize is imported here (0.23-0.26 s, measured): an evaluating process never
    pays for it."""
    from scipy.optimize import linprog

    if v0 <= v_cap:
        return 0.0
    n = horizon
    # v_k = v0 + vel[k] @ a + vel0[k], s_k = pos[k] @ a + pos0[k] (a = a_1..a_n)
    vel = np.zeros((n + 1, n))
    vel0 = np.zeros(n + 1)
    for k in range(1, n + 1):
        vel[k] = vel[k - 1]
        vel[k, k - 1] += 0.5 * dt
        if k == 1:
            vel0[k] = 0.5 * dt * a0
        else:
            vel0[k] = vel0[k - 1]
            vel[k, k - 2] += 0.5 * dt
    pos = np.zeros((n + 1, n))
    pos0 = np.zeros(n + 1)
    for k in range(1, n + 1):
        pos[k] = pos[k - 1] + 0.5 * dt * (vel[k - 1] + vel[k])
        pos0[k] = pos0[k - 1] + 0.5 * dt * (2.0 * v0 + vel0[k - 1] + vel0[k])
    diff = np.eye(n) - np.eye(n, k=-1)
    first = np.zeros(n)
    first[0] = a0
    a_ub = np.vstack([diff, -diff, -vel[1:]])
    b_ub = np.concatenate([JERK * dt + first, JERK * dt - first, v0 + vel0[1:]])
    bounds = [(A_MIN, A_MAX)] * n

    def least_s(k: int) -> float:
        res = linprog(pos[k], A_ub=np.vstack([a_ub, vel[k]]),
                      b_ub=np.concatenate([b_ub, [v_cap - v0 - vel0[k]]]), bounds=bounds,
                      method="highs")
        return float(res.fun) + pos0[k] if res.status == 0 else math.inf

    if exhaustive:
        return min(least_s(k) for k in range(1, n + 1))
    if not math.isfinite(least_s(n)):
        return math.inf
    lo, hi = 0, n  # f(lo) infinite (v0 > v_cap), f(hi) finite
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if math.isfinite(least_s(mid)):
            hi = mid
        else:
            lo = mid
    return least_s(hi)
