"""A fingerprint of an env's episodes (every observation, reward, flag and info value, bit for
bit), so that a change to one world version can be shown to leave the others as they were."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import merge_env  # noqa: F401  (registers the ids)


def _feed(h: Any, value: Any) -> None:
    if isinstance(value, dict):
        for k in sorted(value):
            h.update(str(k).encode())
            _feed(h, value[k])
    elif isinstance(value, (list, tuple)):
        for v in value:
            _feed(h, v)
    elif isinstance(value, np.ndarray):
        h.update(str(value.dtype).encode() + str(value.shape).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (float, np.floating)):
        h.update(np.float64(value).tobytes())
    else:
        h.update(repr(value).encode())


def episode_fingerprint(env_id: str, scenario: str, seed: int, action: Callable[..., np.ndarray],
                        steps: int = 200, env_config: Any = None) -> str:
    """sha256 of ``steps`` steps (or until the episode ends) of ``action(obs, noise)``, the
    noise drawn from a generator seeded with ``seed``."""
    env = gym.make(env_id, scenario=scenario, env_config=env_config)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    obs, info = env.reset(seed=seed)
    _feed(h, (obs, info))
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(action(obs, rng.uniform(-1, 1, 2)))
        _feed(h, (obs, float(reward), terminated, truncated, info))
        if terminated or truncated:
            break
    env.close()
    return h.hexdigest()
