"""Reward as named terms; the reward is their sum (weights in RewardConfig, docs/reward.md).

The rule terms (``overspeed``, ``accel_bounds``, ``tyre``, ``jerk``) penalise what the
closed-loop score checks (merge_env/scoring.py owns the bounds; they are imported, not copied).
Their env-default weight is 0, so v0's reward is the one the shipped v0 agents were trained
with; the v1 training configs switch them on (configs/rl/*.yaml).

The terms are one compiled kernel (:func:`reward_terms_into`) that the single env and the
batched env (merge_env.vector) both call; :func:`reward_terms` is its named-dict view. Its
arithmetic is the one the terms had as Python expressions (``** 2`` is the C library's pow,
``max`` keeps the first of equals), so rewards are bit for bit what they were.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.config import RewardConfig
from merge_env.pyfloat import py_pow
from merge_env.scoring import COMFORT_BOUNDS, OVERSPEED_NORM_MPS

TERMS = ("progress", "speed", "lateral", "comfort", "safety", "effort", "time", "overspeed",
         "accel_bounds", "tyre", "jerk", "collision", "offroad", "success")
N_TERMS = len(TERMS)

A_LAT_MAX = COMFORT_BOUNDS["max_abs_lat_accel"]  # [m/s^2] 4.89
A_LON_MIN = COMFORT_BOUNDS["min_lon_accel"]  # [m/s^2] -4.05
A_LON_MAX = COMFORT_BOUNDS["max_lon_accel"]  # [m/s^2] 2.40
JERK_LON_MAX = COMFORT_BOUNDS["max_abs_lon_jerk"]  # [m/s^3] 4.13

# The weights as the kernel reads them (reward_weights), in RewardConfig's field order.
WEIGHT_FIELDS = ("progress", "speed", "lateral", "comfort", "safety", "effort", "time",
                 "collision", "offroad", "success", "overspeed", "overspeed_tolerance",
                 "accel_bounds", "accel_margin", "tyre", "tyre_threshold", "jerk",
                 "speed_preview_decel")
(W_PROGRESS, W_SPEED, W_LATERAL, W_COMFORT, W_SAFETY, W_EFFORT, W_TIME, W_COLLISION,
 W_OFFROAD, W_SUCCESS, W_OVERSPEED, W_OVERSPEED_TOL, W_ACCEL_BOUNDS, W_ACCEL_MARGIN, W_TYRE,
 W_TYRE_THRESHOLD, W_JERK, W_PREVIEW_DECEL) = range(len(WEIGHT_FIELDS))


def reward_weights(w: RewardConfig) -> np.ndarray:
    """``w`` as the compiled kernels' weight vector (indices ``W_*``)."""
    return np.array([float(getattr(w, name)) for name in WEIGHT_FIELDS], dtype=np.float64)


@nb.njit(cache=True, inline="always")
def pymax(a: float, b: float) -> float:
    """Python's ``max(a, b)``: the first of equals (``max(0.0, -0.0)`` is ``0.0``)."""
    return b if b > a else a


@nb.njit(cache=True, inline="always")
def pymin(a: float, b: float) -> float:
    """Python's ``min(a, b)``: the first of equals."""
    return b if b < a else a


@nb.njit(cache=True)
def speed_target(v_cap: float, region: int, route_s: float, v_cap_entry: float,
                 preview_decel: float) -> float:
    """The speed the `speed` term tracks [m/s]: the printed v_cap (eq. 17), or on road zeta
    with ``preview_decel`` a > 0, min(v_cap, sqrt(v_entry^2 + 2 a |s|)): the turn's entry cap
    ``v_cap_entry`` seen ahead at a comfortable deceleration (the MPC's ``approach_decel``)."""
    if preview_decel <= 0.0 or region != geo.REGION_APPROACH:
        return v_cap
    return pymin(v_cap, geo.approach_preview(v_cap_entry, preview_decel, route_s))


@nb.njit(cache=True)
def accel_excess(accel_lon: float, accel_lat: float, margin: float) -> float:
    """How far [m/s^2] the body-frame acceleration is outside nuPlan's comfort box shrunk by
    ``margin`` on every side (sum of the lateral and the longitudinal excess, >= 0)."""
    lat = pymax(0.0, abs(accel_lat) - (A_LAT_MAX - margin))
    lon = pymax(0.0, accel_lon - (A_LON_MAX - margin)) + pymax(0.0, (A_LON_MIN + margin)
                                                                - accel_lon)
    return lat + lon


@nb.njit(cache=True)
def reward_terms_into(
    w: np.ndarray, progress_m: float, speed: float, v_cap: float, speed_limit: float,
    lateral_offset: float, half_lane: float, lateral_accel: float, comfort_accel: float,
    min_eta: float, action_sq: float, collision: bool, offroad: bool, success: bool,
    accel_lon: float, accel_lat: float, tyre_utilisation: float, jerk_lon: float,
    out: np.ndarray,
) -> float:
    """The named terms of one step into ``out`` (:data:`TERMS` order) and their sum (the
    reward, summed left to right from 0 as Python's ``sum`` of floats does)."""
    over = pymax(0.0, speed - (speed_limit + w[W_OVERSPEED_TOL]))
    tyre_span = 1.0 - w[W_TYRE_THRESHOLD]
    out[0] = w[W_PROGRESS] * progress_m
    out[1] = -w[W_SPEED] * abs(speed - v_cap) / speed_limit
    out[2] = -w[W_LATERAL] * py_pow(lateral_offset / half_lane, 2.0)
    out[3] = -w[W_COMFORT] * pymax(0.0, abs(lateral_accel) - comfort_accel) / comfort_accel
    out[4] = -w[W_SAFETY] * pymax(0.0, 1.0 - min_eta)
    out[5] = -w[W_EFFORT] * 0.5 * action_sq
    out[6] = -w[W_TIME]
    # Per m/s above the limit (+ tolerance), in units of nuPlan's overspeed norm 2.23 m/s.
    out[7] = -w[W_OVERSPEED] * over / OVERSPEED_NORM_MPS
    out[8] = -w[W_ACCEL_BOUNDS] * accel_excess(accel_lon, accel_lat, w[W_ACCEL_MARGIN])
    # 0 below the threshold, 1 at full saturation (v1 cannot exceed 1: sliding).
    out[9] = -w[W_TYRE] * pymax(0.0, tyre_utilisation - w[W_TYRE_THRESHOLD]) / tyre_span
    out[10] = -w[W_JERK] * pymax(0.0, abs(jerk_lon) - JERK_LON_MAX) / JERK_LON_MAX
    out[11] = -w[W_COLLISION] if collision else 0.0
    out[12] = -w[W_OFFROAD] if offroad else 0.0
    out[13] = w[W_SUCCESS] if success else 0.0
    total = 0.0
    for k in range(N_TERMS):
        total += out[k]
    return total


def reward_terms(
    w: RewardConfig, *, progress_m: float, speed: float, v_cap: float, speed_limit: float,
    lateral_offset: float, half_lane: float, lateral_accel: float, comfort_accel: float,
    min_eta: float, action_sq: float, collision: bool, offroad: bool, success: bool,
    accel_lon: float = 0.0, accel_lat: float = 0.0, tyre_utilisation: float = 0.0,
    jerk_lon: float = 0.0,
) -> dict[str, float]:
    """The named terms of one step. ``accel_lon``/``accel_lat`` [m/s^2] are the env's
    info values, ``tyre_utilisation`` the larger axle's, ``jerk_lon`` [m/s^3] the step's
    finite difference of ``accel_lon``."""
    out = np.empty(N_TERMS)
    reward_terms_into(reward_weights(w), progress_m, speed, v_cap, speed_limit, lateral_offset,
                      half_lane, lateral_accel, comfort_accel, min_eta, action_sq,
                      bool(collision), bool(offroad), bool(success), accel_lon, accel_lat,
                      tyre_utilisation, jerk_lon, out)
    return terms_dict(out)


def terms_dict(out: np.ndarray) -> dict[str, float]:
    """The kernel's term vector as the named dict of ``info["reward_terms"]``."""
    return dict(zip(TERMS, out.tolist(), strict=True))
