"""Point-mass speed profiles along the route: the forward-backward passes of the classic
minimum-time problem (docs/comfort.md), shared by ``merge_eval.merge_window`` (the comfort
bound) and :mod:`merge_env.failsafe` (the *clear* manoeuvre's speed envelope).

On samples ``i`` of the route with spacing ``h[i] = s[i+1] - s[i]`` and a speed cap
``cap[i]``, the forward pass keeps ``v[i] <= sqrt(v[i-1]^2 + 2 a h)`` (accelerating at most
``a``) and the backward pass ``v[i] <= sqrt(v[i+1]^2 + 2 b h)`` (able to brake at ``b`` for
every cap ahead).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


def speed_caps(kappa: np.ndarray, comfort_accel: float, speed_limit: float) -> np.ndarray:
    """v_cap = min(v_limit, sqrt(alpha / |k|)) per sample (eq 17; the limit where k = 0)."""
    k = np.abs(kappa)
    with np.errstate(divide="ignore"):
        return np.where(k > 0.0, np.minimum(speed_limit, np.sqrt(comfort_accel / k)),
                        speed_limit)


@nb.njit(cache=True)
def backward_pass(v: np.ndarray, h: np.ndarray, decel_max: float) -> None:
    """In place: ``v[i] = min(v[i], sqrt(v[i+1]^2 + 2 decel_max h[i]))`` from the end, so that
    braking at ``decel_max`` keeps every later sample's speed."""
    for i in range(v.size - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * decel_max * h[i]))


@nb.njit(cache=True)
def profile_passes(cap: np.ndarray, h: np.ndarray, v0: float, accel_max: float,
                   decel_max: float) -> np.ndarray:
    """The pointwise-fastest profile under ``cap`` from ``v0`` (forward, then backward pass)."""
    v = np.empty(cap.size)
    v[0] = min(v0, cap[0])
    for i in range(1, cap.size):  # forward: no faster than a_lon <= accel_max allows
        v[i] = min(cap[i], math.sqrt(v[i - 1] ** 2 + 2.0 * accel_max * h[i - 1]))
    backward_pass(v, h, decel_max)
    return v
