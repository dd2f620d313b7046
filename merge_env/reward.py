"""Reward as named terms; the reward is their sum (weights in RewardConfig, docs/reward.md)."""

from __future__ import annotations

from merge_env.config import RewardConfig

TERMS = ("progress", "speed", "lateral", "comfort", "safety", "effort", "time", "collision",
         "offroad", "success")


def reward_terms(
    w: RewardConfig, *, progress_m: float, speed: float, v_cap: float, speed_limit: float,
    lateral_offset: float, half_lane: float, lateral_accel: float, comfort_accel: float,
    min_eta: float, action_sq: float, collision: bool, offroad: bool, success: bool,
) -> dict[str, float]:
    return {
        "progress": w.progress * progress_m,
        "speed": -w.speed * abs(speed - v_cap) / speed_limit,
        "lateral": -w.lateral * (lateral_offset / half_lane) ** 2,
        "comfort": -w.comfort * max(0.0, abs(lateral_accel) - comfort_accel) / comfort_accel,
        "safety": -w.safety * max(0.0, 1.0 - min_eta),
        "effort": -w.effort * 0.5 * action_sq,
        "time": -w.time,
        "collision": -w.collision if collision else 0.0,
        "offroad": -w.offroad if offroad else 0.0,
        "success": w.success if success else 0.0,
    }
