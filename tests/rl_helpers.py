"""Small, fast training configs shared by the tests/test_rl_*.py modules."""

from __future__ import annotations

from typing import Any

from merge_eval.training import TrainConfig, train_config_from_dict


def tiny_config_dict(algo: str, /, **changes: Any) -> dict[str, Any]:
    """A config of the same shape as configs/rl/<algo>.yaml, scaled down for seconds-long runs."""
    if algo == "ppo":
        hp = {"n_steps": 128, "batch_size": 128, "n_epochs": 2, "net_arch": [32, 32]}
    else:
        hp = {"buffer_size": 20_000, "learning_starts": 500, "batch_size": 64,
              "net_arch": [32, 32], "train_freq": 1, "gradient_steps": 1}
    data: dict[str, Any] = {
        "algo": algo, "seed": 3, "n_envs": 2, "n_timesteps": 2048, "vec_env": "dummy",
        "check_nan": True, "checkpoint_freq": 1024, "keep_checkpoints": 2,
        "log_interval_s": 0.5,
        "env": {"scenario": "random", "env_config": {"reward": {"progress": 0.2,
                                                                "success": 20.0}}},
        "normalize": {"norm_obs": True, "norm_reward": algo == "ppo"},
        "eval": {"freq": 1024, "episodes": 2, "seed_start": 100_000},
        "hyperparameters": hp,
    }
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(data.get(k), dict):
            data[k] = {**data[k], **v}
        else:
            data[k] = v
    return data


def tiny_config(algo: str, /, **changes: Any) -> TrainConfig:
    return train_config_from_dict(tiny_config_dict(algo, **changes), "test config")
