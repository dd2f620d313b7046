"""The occupancy of a target whose speed can change: the IDM class (issue 32, item 3;
docs/safety-core.md).

An IDM target's mean speed follows a = a_max (1 - (v / v0)^delta - (s* / s)^2), braking at
most b_max = min(max_decel, mu g) on RightTurn-v2 (merge_env.traffic). Its occupancy along the
lane is the band of positions its mean can reach, widened by the noise at k sigma (the path-wise
k of :mod:`merge_env.safety.calibration`):

* **forward edge**: the interaction term is never positive, so a <= a_max (1 - (v / v0)^delta).
  The desired speed v0 is the target's own and unobserved. It is assumed at most ``v0_max``
  (the speed limit: assumption (a) of docs/safety-core.md). So the edge is the free-road IDM
  trajectory with v0 = max(v0_max, v): exact for a target with no leader at v0 = v0_max, and
  a bound for every other one. A target already at the limit keeps its speed; a slower one
  accelerates back as the IDM does, not at a_max all the way;
* **backward edge**: braking at b_max until it stops (a leader of its own may make it brake;
  nobody is assumed to brake for the ego, but the edge covers that too).

Positions are integrated on the noise step T (0.1 s), as the world does.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def travel_band(v: float, t: float, a_max: float, delta: float, v0_max: float,
                b_max: float, step: float) -> tuple[float, float]:
    """(least, largest) distance [m] the mean of an IDM target at speed ``v`` can travel in
    ``t`` [s] (the module docstring), integrated every ``step`` [s] (semi-implicit, as
    merge_env.traffic.traffic_step advances a target: speed first, then position)."""
    v0 = max(v0_max, v)
    lo, hi = 0.0, 0.0
    v_lo, v_hi = v, v
    n = int(math.floor(t / step + 1e-9))
    for _ in range(n):
        a = a_max * (1.0 - (v_hi / v0) ** delta) if v0 > 0.0 else 0.0
        v_hi = min(v_hi + max(a, 0.0) * step, v0)
        v_lo = max(v_lo - b_max * step, 0.0)
        hi += v_hi * step
        lo += v_lo * step
    rest = t - n * step
    return lo + v_lo * rest, hi + v_hi * rest


@nb.njit(cache=True)
def band_edges(x: float, v: float, times: np.ndarray, k: float, half_length: float,
               sigma_x2: float, noise_dt: float, a_max: float, delta: float, v0_max: float,
               b_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(rear, front) [m] along the lane of the occupancy at each of ``times``: the footprint
    over the reachable band of the mean, grown by k sigma of eq (20)'s along-lane noise."""
    rear = np.empty(times.shape[0])
    front = np.empty(times.shape[0])
    for i in range(times.shape[0]):
        t = times[i]
        lo, hi = travel_band(v, t, a_max, delta, v0_max, b_max, noise_dt)
        grow = half_length + k * math.sqrt(sigma_x2 * noise_dt * max(t, 0.0))
        rear[i] = x + lo - grow
        front[i] = x + hi + grow
    return rear, front
