"""Point-mass speed profiles along the route: the forward-backward passes of the classic
minimum-time problem (docs/comfort.md), and the earliest profile along the centre line
(:func:`earliest_profile`), shared by ``merge-env merge-window`` (the comfort bound), the
episode record's ``comfort_feasible`` and the MPC's gap ranking.

On samples ``i`` of the route with spacing ``h[i] = s[i+1] - s[i]`` and a speed cap
``cap[i]``, the forward pass keeps ``v[i] <= sqrt(v[i-1]^2 + 2 a h)`` (accelerating at most
``a``) and the backward pass ``v[i] <= sqrt(v[i+1]^2 + 2 b h)`` (able to brake at ``b`` for
every cap ahead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.validation import finite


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


DEFAULT_DS = 0.01  # [m] profile resolution: the C2 arrival time moves by < 1 ms at half of it
EXTRA_ROAD_M = 120.0  # [m] of road gamma after C2 the profile covers


@dataclass(frozen=True)
class SpeedProfile:
    """Route coordinate s [m] (0 at C1), speed v [m/s] and arrival time t [s] per sample."""

    s: np.ndarray
    v: np.ndarray
    t: np.ndarray

    def at(self, s: float) -> tuple[float, float]:
        """(t, v) where the profile reaches ``s``."""
        return float(np.interp(s, self.s, self.t)), float(np.interp(s, self.s, self.v))


def fastest_profile(cap: np.ndarray, h: np.ndarray, v0: float, accel_max: float,
                     decel_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed and arrival time per sample of the forward-backward profile under the caps, with
    sample spacing ``h`` [m]; ValueError (naming v0) if it cannot start at ``v0``."""
    v = profile_passes(cap, h, v0, accel_max, decel_max)
    if v[0] < v0 - 1e-9:
        raise ValueError(f"v0: braking at decel_max = {decel_max} m/s^2 from {v0} m/s cannot "
                         f"reach the turn's cap; v0 must be at most {v[0]:.3f} m/s")
    mean = 0.5 * (v[1:] + v[:-1])
    if np.any(mean <= 0.0):
        raise ValueError("v0: the profile stops (v = 0) and never arrives; v0 must be > 0")
    return v, np.concatenate([[0.0], np.cumsum(h / mean)])


def earliest_profile(s0: float, v0: float, comfort_accel: float, accel_max: float,
                     decel_max: float, speed_limit: float, s_end: float | None = None,
                     ds: float = DEFAULT_DS) -> SpeedProfile:
    """The pointwise-fastest speed profile along the centre line from (s0, v0) (module doc).

    Raises ValueError naming the argument if one is out of range, or if braking at
    ``decel_max`` from ``v0`` cannot reach the turn's speed cap in time (no such profile)."""
    finite("s0", s0, -1000.0, 0.0)
    finite("v0", v0, 0.0, 40.0)
    finite("comfort_accel", comfort_accel, 0.0, 20.0, lo_open=True)
    finite("accel_max", accel_max, 0.0, 20.0, lo_open=True)
    finite("decel_max", decel_max, 0.0, 20.0, lo_open=True)
    finite("speed_limit", speed_limit, 0.0, 40.0, lo_open=True)
    finite("ds", ds, 1e-4, 1.0)
    end = geo.ARC_LENGTH + EXTRA_ROAD_M if s_end is None else s_end
    finite("s_end", end, geo.ARC_LENGTH, 10000.0)
    s = np.arange(s0, end + 0.5 * ds, ds)
    kappa = geo.abs_curvature_grid(s)
    v, t = fastest_profile(speed_caps(kappa, comfort_accel, speed_limit), np.diff(s), v0,
                            accel_max, decel_max)
    return SpeedProfile(s=s, v=v, t=t)
