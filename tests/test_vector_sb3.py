"""The batched env's stable-baselines3 adapter: the transitions DummyVecEnv gives with the
same seeds (same-step reset, terminal_observation, TimeLimit.truncated), the curriculum's
env_method calls, and the refusal of the per-episode wrappers."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import merge_env  # noqa: E402, F401
from merge_env.registration import RIGHT_TURN_V1  # noqa: E402


def test_adapter_steps_as_dummy_vec_env_does() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from merge_eval.training.batched import BatchedVecEnv

    n = 3
    batched = BatchedVecEnv(RIGHT_TURN_V1, "random", None, n)
    dummy = DummyVecEnv([lambda: gym.make(RIGHT_TURN_V1, scenario="random")] * n)
    batched.seed(7)
    dummy.seed(7)
    assert np.array_equal(batched.reset(), dummy.reset())
    rng = np.random.default_rng(7)
    ends = 0
    for _ in range(300):
        a = np.clip(rng.normal([0.4, 0.0], 0.5, (n, 2)), -1, 1).astype(np.float32)
        ob, rb, db, ib = batched.step(a)
        od, rd, dd, idd = dummy.step(a)
        assert np.array_equal(ob, od) and np.array_equal(rb, rd) and np.array_equal(db, dd)
        for i in np.flatnonzero(dd):
            ends += 1
            assert np.array_equal(ib[i]["terminal_observation"], idd[i]["terminal_observation"])
            for key in ("TimeLimit.truncated", "success", "collision", "offroad"):
                assert ib[i][key] == idd[i][key], key
    assert ends >= n


def test_curriculum_calls_and_refused_wrappers() -> None:
    from merge_eval.training import load_train_config
    from merge_eval.training.batched import BatchedVecEnv
    from merge_eval.training.envs import make_vec_env

    venv = BatchedVecEnv(RIGHT_TURN_V1, "random", None, 2)
    venv.env_method("set_traffic_count", 2)
    venv.env_method("set_offroad_margin", 1.5)
    venv.reset()
    assert venv.venv.n_targets.tolist() == [2, 2]
    assert venv.venv.config.offroad_margin == 1.5
    with pytest.raises(AttributeError):
        venv.env_method("render")
    cfg = load_train_config("ppo").replace(vec_env="batched")  # ppo.yaml mixes traffic
    with pytest.raises(ValueError, match="traffic_mix"):
        make_vec_env(cfg, 0)
    batched = load_train_config("ppo-batched")
    assert batched.vec_env == "batched" and not batched.traffic_mix.active
    with pytest.raises(ValueError, match="shield"):
        make_vec_env(batched.replace(shield=dataclasses.replace(batched.shield, enabled=True)),
                     0)
