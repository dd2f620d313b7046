"""Reward as named terms; the reward is their sum (weights in RewardConfig, docs/reward.md).

The rule terms (``overspeed``, ``accel_bounds``, ``tyre``, ``jerk``) penalise what the
closed-loop score checks (merge_env/scoring.py owns the bounds; they are imported, not copied).
Their env-default weight is 0, so v0's reward is the one the shipped v0 agents were trained
with; the v1 training configs switch them on (configs/rl/*.yaml).
"""

from __future__ import annotations

from merge_env import geometry as geo
from merge_env.config import RewardConfig
from merge_env.scoring import COMFORT_BOUNDS, OVERSPEED_NORM_MPS

TERMS = ("progress", "speed", "lateral", "comfort", "safety", "effort", "time", "overspeed",
         "accel_bounds", "tyre", "jerk", "collision", "offroad", "success")

A_LAT_MAX = COMFORT_BOUNDS["max_abs_lat_accel"]  # [m/s^2] 4.89
A_LON_MIN = COMFORT_BOUNDS["min_lon_accel"]  # [m/s^2] -4.05
A_LON_MAX = COMFORT_BOUNDS["max_lon_accel"]  # [m/s^2] 2.40
JERK_LON_MAX = COMFORT_BOUNDS["max_abs_lon_jerk"]  # [m/s^3] 4.13


def speed_target(v_cap: float, region: int, route_s: float, v_cap_entry: float,
                 preview_decel: float) -> float:
    """The speed the `speed` term tracks [m/s]: the printed v_cap (eq. 17), or on road zeta
    with ``preview_decel`` a > 0, min(v_cap, sqrt(v_entry^2 + 2 a |s|)): the turn's entry cap
    ``v_cap_entry`` seen ahead at a comfortable deceleration (the MPC's ``approach_decel``)."""
    if preview_decel <= 0.0 or region != geo.REGION_APPROACH:
        return v_cap
    return min(v_cap, float(geo.approach_preview(v_cap_entry, preview_decel, route_s)))


def accel_excess(accel_lon: float, accel_lat: float, margin: float) -> float:
    """How far [m/s^2] the body-frame acceleration is outside nuPlan's comfort box shrunk by
    ``margin`` on every side (sum of the lateral and the longitudinal excess, >= 0)."""
    lat = max(0.0, abs(accel_lat) - (A_LAT_MAX - margin))
    lon = max(0.0, accel_lon - (A_LON_MAX - margin)) + max(0.0, (A_LON_MIN + margin) - accel_lon)
    return lat + lon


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
    over = max(0.0, speed - (speed_limit + w.overspeed_tolerance))
    tyre_span = 1.0 - w.tyre_threshold
    return {
        "progress": w.progress * progress_m,
        "speed": -w.speed * abs(speed - v_cap) / speed_limit,
        "lateral": -w.lateral * (lateral_offset / half_lane) ** 2,
        "comfort": -w.comfort * max(0.0, abs(lateral_accel) - comfort_accel) / comfort_accel,
        "safety": -w.safety * max(0.0, 1.0 - min_eta),
        "effort": -w.effort * 0.5 * action_sq,
        "time": -w.time,
        # Per m/s above the limit (+ tolerance), in units of nuPlan's overspeed norm 2.23 m/s.
        "overspeed": -w.overspeed * over / OVERSPEED_NORM_MPS,
        "accel_bounds": -w.accel_bounds * accel_excess(accel_lon, accel_lat, w.accel_margin),
        # 0 below the threshold, 1 at full saturation (v1 cannot exceed 1: sliding).
        "tyre": -w.tyre * max(0.0, tyre_utilisation - w.tyre_threshold) / tyre_span,
        "jerk": -w.jerk * max(0.0, abs(jerk_lon) - JERK_LON_MAX) / JERK_LON_MAX,
        "collision": -w.collision if collision else 0.0,
        "offroad": -w.offroad if offroad else 0.0,
        "success": w.success if success else 0.0,
    }
