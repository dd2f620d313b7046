"""Constructed observations for the perception and fail-safe tests."""

from __future__ import annotations

import math

import numpy as np

from merge_env.observation import N_TARGET, TARGET_INDEX, TARGETS_START, observation_size

N_SLOTS = 6


def observation_with_targets(targets: list[tuple[float, float, float, float]]) -> np.ndarray:
    """An observation with these (x, y, vx, vy) in its slots, in the given order (the ego at the
    origin, its fields zero: the tracker reads the target slots only)."""
    obs = np.zeros(observation_size(N_SLOTS), dtype=np.float32)
    for k, (x, y, vx, vy) in enumerate(targets):
        base = TARGETS_START + N_TARGET * k
        obs[base + TARGET_INDEX["present"]] = 1.0
        obs[base + TARGET_INDEX["x"]], obs[base + TARGET_INDEX["y"]] = x, y
        obs[base + TARGET_INDEX["vx"]], obs[base + TARGET_INDEX["vy"]] = vx, vy
        obs[base + TARGET_INDEX["heading"]] = math.atan2(vy, vx)
    return obs
