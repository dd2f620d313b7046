"""Shared helpers for the environment test suite.

Helpers are exposed as fixtures (``lane_keeping_action``, ``assert_identical``, ``make_env``) so
that the test modules need not import this file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import merge_env
from merge_env.dynamics import VehicleParams

ENV_ID = "merge_env/RightTurn-v0"
_VP = VehicleParams()


def _lane_keeping_action(obs: np.ndarray, noise: np.ndarray, target_speed: float = 8.0
                         ) -> np.ndarray:
    """A deterministic function of the observation plus seeded noise, that keeps the ego on the
    road long enough for 200-step rollouts (random steering leaves the road within seconds).

    ``noise`` is a pair of uniform draws in [-1, 1]: it perturbs the force by up to 30 % of the
    action range and the steer by up to 0.05 rad, so the rollout still exercises the inputs.
    """
    v_l, offset, heading_err, kappa = obs[0], obs[6], obs[7], obs[8]
    steer = kappa * _VP.wheelbase - 1.2 * heading_err - 0.25 * offset + 0.05 * noise[1]
    force = 1500.0 * (target_speed - v_l) + 400.0
    a_force = (2.0 * (force - _VP.force_min) / (_VP.force_max - _VP.force_min) - 1.0
               + 0.3 * noise[0])
    a_steer = steer / _VP.steer_max
    return np.clip(np.array([a_force, a_steer]), -1.0, 1.0).astype(np.float32)


def _assert_identical(a: Any, b: Any, where: str = "value") -> None:
    """Exact, recursive equality of rollout data (arrays, dicts, floats incl. inf and NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict), f"{where}: dict vs {type(b).__name__}"
        assert a.keys() == b.keys(), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            _assert_identical(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{where}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_identical(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        assert a_arr.shape == b_arr.shape, f"{where}: shape {a_arr.shape} != {b_arr.shape}"
        assert a_arr.dtype == b_arr.dtype, f"{where}: dtype {a_arr.dtype} != {b_arr.dtype}"
        assert np.array_equal(a_arr, b_arr, equal_nan=a_arr.dtype.kind == "f"), (
            f"{where}: {a_arr} != {b_arr}")
    elif isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        assert math.isnan(b), f"{where}: nan != {b}"
    else:
        assert type(a) is type(b), f"{where}: type {type(a).__name__} != {type(b).__name__}"
        assert a == b, f"{where}: {a!r} != {b!r}"


@pytest.fixture
def lane_keeping_action() -> Callable[..., np.ndarray]:
    return _lane_keeping_action


@pytest.fixture
def assert_identical() -> Callable[..., None]:
    return _assert_identical


@pytest.fixture
def make_env() -> Callable[..., gym.Env]:
    """``make_env(scenario, **kwargs)``: gym.make on the registered id; closes what it made."""
    made: list[gym.Env] = []

    def factory(scenario: Any = "paper-1", env_id: str = ENV_ID, **kwargs: Any) -> gym.Env:
        env = gym.make(env_id, scenario=scenario, **kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


@pytest.fixture(params=merge_env.ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    return request.param
