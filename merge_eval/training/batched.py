"""The batched env (merge_env.vector) as a stable-baselines3 ``VecEnv`` (``vec_env:
batched``, ``train.py --vec batched``).

SB3 resets a finished env within the same step and reports its last observation as
``info["terminal_observation"]`` (and ``info["TimeLimit.truncated"]``); the Gymnasium vector
env resets it on the next step. The adapter resets the finished worlds right after the step
(``reset_mask``, each world's stream continued, as DummyVecEnv's ``env.reset()``), so an
episode's transitions are the single env's. Only finished worlds get an info dict with
entries (``success``, ``collision``, ``offroad`` for VecMonitor and the training callback);
the rest are empty, which keeps the per-step cost independent of the info metrics.

The training curriculum's ``env_method`` calls (``set_offroad_margin``,
``set_traffic_count``) apply to each world's next episode. The traffic mix and the shield
wrapper are per-episode Python wrappers of single envs; with ``vec_env: batched`` they are
refused (merge_eval.training.envs.make_vec_env).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from merge_env.vector import RightTurnVectorEnv


class BatchedVecEnv(VecEnv):
    """``num_envs`` worlds of one RightTurn id stepped by one compiled call."""

    def __init__(self, env_id: str, scenario: Any, env_config: Any, num_envs: int,
                 threads: int | None = None) -> None:
        self.venv = RightTurnVectorEnv(num_envs, env_id, scenario=scenario,
                                       env_config=env_config, info_metrics=False,
                                       threads=threads)
        self._base_scenario = self.venv.scenario
        super().__init__(num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._started = False

    # ------------------------------------------------------------------ VecEnv

    def reset(self) -> np.ndarray:
        # SB3's seed(): each env's next reset uses its seed once; None continues the stream.
        seeds = list(self._seeds) if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, 2)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if not self._started:
            self.reset()
        obs, reward, terminated, truncated, _ = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            collision, offroad, success = self.venv.end_flags()
            for i in np.flatnonzero(dones).tolist():
                infos[i] = {"terminal_observation": obs[i].copy(),
                            "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                            "success": bool(success[i]), "collision": bool(collision[i]),
                            "offroad": bool(offroad[i])}
            fresh, _ = self.venv.reset(options={"reset_mask": dones})
            obs[dones] = fresh[dones]
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    # ------------------------------------------------------------------ attributes

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"the batched env's worlds share their attributes; cannot set "
                             f"{attr_name!r} per env")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = {"set_offroad_margin": self._set_offroad_margin,
                  "set_traffic_count": self._set_traffic_count}.get(method_name)
        if method is None:
            raise AttributeError(f"the batched env has no per-env method {method_name!r}")
        method(*method_args, **method_kwargs)
        return [None for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices

    # ------------------------------------------------------------------ curriculum

    def _set_offroad_margin(self, margin: float) -> None:
        cfg = self.venv.config
        if cfg.offroad_margin != margin:
            self.venv.set_config(dataclasses.replace(cfg, offroad_margin=float(margin)))

    def _set_traffic_count(self, count: int) -> None:
        sc = self._base_scenario
        if sc.random_traffic is None:
            raise ValueError(f"scenario {sc.name!r} has no random_traffic to schedule")
        self.venv.set_scenario(sc if count == sc.random_traffic.count else sc.replace(
            random_traffic=dataclasses.replace(sc.random_traffic, count=int(count))))
