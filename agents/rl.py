"""Trained stable-baselines3 agents behind the shared Policy contract (SB3 ``predict``).

A shipped model is ``NAME.zip`` (the SB3 archive) with ``NAME.normalize.json`` beside it: the
running mean and variance of the observation the model was trained on (VecNormalize), applied
here exactly as VecNormalize does, ``clip((obs - mean) / sqrt(var + eps), -clip, clip)``.
A training run's ``RUN/best/model.zip`` with ``RUN/best/normalize.json`` loads the same way.

RightTurn-v1's observation gained three fields after the target slots (issue 20: the applied
actuator state and a friction estimate). A model trained on the earlier layout (the shipped
``ppo``/``sac`` v1 agents, 62 entries) is fed that layout, the new fields dropped
(:func:`merge_env.observation.legacy_observation`); any other size mismatch is a ValueError
naming the change.

RightTurn-v2 sees 8 slots to 150 m (81 entries). An agent trained on v1 sees v2 through its own
sight line: its slots, holding only the targets within the sensing radius it was trained with
(``normalize.json``'s ``env.env_config.sensing_radius``, 35 m for every shipped v1 agent), which
is the observation its own sensor would give of the same scene. The world behind it is v2's
(targets that brake within friction); retraining on v2 is issue 35's.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from merge_agents.base import Policy
from merge_env.observation import legacy_observation

ALGOS = ("ppo", "sac", "td3")  # the one owner: training (merge_eval.training) imports it
RL_MODULES = ("torch", "stable_baselines3")  # what the [rl] extra provides for these agents


class MissingExtraError(ImportError):
    """An optional dependency group is not installed; the message names the extra."""


def missing_rl_modules() -> list[str]:
    """The [rl] extra's modules that cannot be imported here (found without importing them)."""
    missing = []
    for name in RL_MODULES:
        if name in sys.modules:
            if sys.modules[name] is None:  # import explicitly blocked
                missing.append(name)
        elif importlib.util.find_spec(name) is None:
            missing.append(name)
    return missing


def require_rl_extra(what: str) -> None:
    """Raise MissingExtraError naming the [rl] extra if its modules are not installed."""
    missing = missing_rl_modules()
    if missing:
        raise MissingExtraError(
            f"{what} needs the [rl] extra (missing: {', '.join(missing)}); install it with "
            "pip install -c constraints.txt 'merge_env[rl]' (README: Installing PyTorch)")


def normalization_path(model_path: str | Path) -> Path:
    """``models/ppo.zip`` -> ``models/ppo.normalize.json``; ``RUN/best/model.zip`` ->
    ``RUN/best/normalize.json``."""
    p = Path(model_path)
    beside = p.with_suffix(".normalize.json")
    if beside.exists() or p.name != "model.zip":
        return beside
    return p.with_name("normalize.json")


def algo_class(algo: str) -> type:
    """The stable-baselines3 class of ``algo`` (one of :data:`ALGOS`)."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


# normalize.json: VecNormalize's observation statistics, written by training
# (merge_eval.training.rundir) through normalize_stats and read back by RLPolicy. Besides these
# keys the file carries the algorithm (``algo``) and the run's provenance.
NORMALIZE_KEYS = ("norm_obs", "mean", "var", "count", "clip_obs", "epsilon")


def normalize_stats(vec_normalize: Any) -> dict[str, Any]:
    """The observation normalisation of a VecNormalize as plain data (:data:`NORMALIZE_KEYS`)."""
    rms = vec_normalize.obs_rms
    return {
        "norm_obs": bool(vec_normalize.norm_obs),
        "mean": np.asarray(rms.mean, dtype=np.float64).tolist(),
        "var": np.asarray(rms.var, dtype=np.float64).tolist(),
        "count": float(rms.count),
        "clip_obs": float(vec_normalize.clip_obs),
        "epsilon": float(vec_normalize.epsilon),
    }


class RLPolicy(Policy):
    """An SB3 model plus its saved observation normalisation."""

    def __init__(self, model: Any, stats: dict[str, Any], name: str | None = None) -> None:
        super().__init__()
        self.model = model
        self.name = name or str(stats.get("algo", "rl"))
        self.norm_obs = bool(stats.get("norm_obs", True))
        self.mean = np.asarray(stats["mean"], dtype=np.float64)
        self.var = np.asarray(stats["var"], dtype=np.float64)
        self.clip_obs = float(stats["clip_obs"])
        self.epsilon = float(stats["epsilon"])
        n_obs = model.observation_space.shape[0]
        self.n_obs = n_obs  # the layout it was trained on (legacy_observation adapts newer ones)
        # the sight line it was trained with (None: unknown, so no narrower view is made)
        trained = (stats.get("env") or {}).get("env_config") or {}
        radius = trained.get("sensing_radius")
        self.sensing_radius = float(radius) if radius is not None else None
        if self.mean.shape != (n_obs,) or self.var.shape != (n_obs,):
            raise ValueError(f"normalisation statistics have shape {self.mean.shape}, the model "
                             f"expects observations of shape ({n_obs},)")

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if not self.norm_obs:
            return obs.astype(np.float32)
        z = (obs - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def act(self, obs: np.ndarray, slot: Any) -> np.ndarray:
        action, _ = self.predict(obs)
        return np.asarray(action, dtype=np.float64)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        for row in np.atleast_2d(obs):  # the base class's checks, before torch sees a NaN
            self.check_observation(row)
        # An agent trained on an earlier layout sees the one it was trained on (v1's new fields
        # dropped; v2's wider view narrowed to its slots and radius); other mismatches raise a
        # ValueError naming the observation change.
        try:
            obs = legacy_observation(obs, self.n_obs, self.sensing_radius)
        except ValueError as exc:
            raise ValueError(f"{self.name}: {exc}") from None
        action, _ = self.model.predict(self.normalize(obs), state=None,
                                       episode_start=episode_start,
                                       deterministic=deterministic)
        action = np.asarray(action, dtype=np.float32)
        for row in np.atleast_2d(action):
            self.check_action(row)
        return action, state


def load_rl_policy(path: str, device: str = "cpu", torch_threads: int | None = 1) -> RLPolicy:
    """Load ``path`` (an SB3 .zip saved by ``merge-env train``) and its normalisation.

    ``torch_threads`` (default 1) is applied with ``torch.set_num_threads``: one observation
    per call is far too small for intra-op parallelism, and on a busy 2-core machine two
    threads made each ``predict`` ≈ 8 ms instead of ≈ 0.2 ms (measured). None leaves torch's
    setting alone."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"RL model not found: {path!r} (expected an SB3 .zip file)")
    norm = normalization_path(p)
    if not norm.is_file():
        raise ValueError(f"RL model {path!r}: its observation normalisation {str(norm)!r} "
                         "is missing")
    try:
        stats = json.loads(norm.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"RL model {path!r}: {str(norm)!r} is not valid JSON ({exc})") from None
    algo = stats.get("algo")
    if algo not in ALGOS:
        raise ValueError(f"{str(norm)!r}: algo must be one of {list(ALGOS)}, got {algo!r}")
    require_rl_extra(f"RL model {path!r}")
    missing = [k for k in NORMALIZE_KEYS if k not in stats]
    if missing:
        raise ValueError(f"{str(norm)!r}: missing {missing} (normalize.json carries "
                         f"{list(NORMALIZE_KEYS)})")
    import torch

    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    model = algo_class(algo).load(str(p), device=device)
    return RLPolicy(model, stats, name=algo)
