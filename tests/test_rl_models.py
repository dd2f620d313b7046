"""The shipped agents (models/*.zip) load with their normalisation and drive an episode."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import merge_env  # noqa: F401
from merge_agents.rl import load_rl_policy
from merge_eval.evaluation.episode import run_episode
from merge_eval.training import train_config_from_dict

MODELS = Path(__file__).resolve().parent.parent / "models"


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_shipped_model_loads_and_drives(algo: str) -> None:
    path = MODELS / f"{algo}.zip"
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    policy = load_rl_policy(str(path))
    assert policy.name == algo
    # its resolved config is a valid training config of the same algorithm
    text = (MODELS / f"{algo}.config.yaml").read_text()
    data = yaml.safe_load(text)
    data.pop("commands")
    assert train_config_from_dict(data, "shipped config").algo == algo
    env = gym.make(data["env"]["id"], scenario="random")  # the world it was trained for
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (2,) and np.all(np.isfinite(action))
    record, _ = run_episode(env, policy, seed=0)
    assert record["steps"] > 0 and record["input_bound_violations"] >= 0
    env.close()


@pytest.mark.parametrize("name", ["sac", "ppo-v1c"])
def test_shipped_v1_model_runs_on_v1s_new_observation(name: str) -> None:
    """The 2026-12-14 v1 agents were trained on the 62-entry v1 observation, before it gained
    the actuator state and mu_hat (issue 20): they are fed that layout (the new fields
    dropped), so they act exactly as on the old observation; a size that is not an older
    layout of the observation is a ValueError naming the change."""
    path = MODELS / f"{name}.zip"
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    policy = load_rl_policy(str(path))
    algo = policy.name
    assert policy.n_obs == 62
    env = gym.make("merge_env/RightTurn-v1", scenario="random")
    obs, _ = env.reset(seed=3)
    assert obs.shape == (65,)
    for _ in range(5):
        action, _ = policy.predict(obs)
        old, _ = policy.model.predict(policy.normalize(obs[:62]), deterministic=True)
        np.testing.assert_array_equal(action, old)
        obs, *_ = env.step(action)
    batch, _ = policy.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 2)
    with pytest.raises(ValueError, match=f"{algo}: .*RightTurn-v1's observation gained 3"):
        policy.predict(np.zeros(14 + 8 * 5 + 3, dtype=np.float32))  # 5 slots: no adapter
    record, _ = run_episode(env, policy, seed=3)
    assert record["steps"] > 0
    env.close()


def test_the_retrained_ppo_reads_v1s_65_entries_and_names_the_change_on_v0() -> None:
    """models/ppo.zip (2026-12-17) reads the actuator state and mu_hat; v0's 62-entry
    observation, which lacks them, is a ValueError naming the fields it misses."""
    policy = load_rl_policy(str(MODELS / "ppo.zip"))
    assert policy.n_obs == 65
    v0 = gym.make("merge_env/RightTurn-v0", scenario="random")
    obs, _ = v0.reset(seed=0)
    with pytest.raises(ValueError, match="actuator.force, actuator.steer, friction.mu_hat"):
        policy.predict(obs)
    v0.close()
