"""One policy contract for every agent: stable-baselines3's ``predict``.

``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)`` takes
one observation (shape (n_obs,)) or a batch (shape (n_envs, n_obs)), as
``stable_baselines3.common.evaluation.evaluate_policy`` passes it, and returns normalised
actions (in [-1, 1] for a well-behaved policy; the env clips and reports anything outside) of the
matching shape. Subclasses implement :meth:`act` for a single
observation and :meth:`reset` for the start of an episode; per-environment internal state
(e.g. an MPC's warm start) is kept per batch index, and ``episode_start`` resets it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from merge_env.observation import non_finite_fields
from merge_env.road_map import RoadMap


def as_batch(observation: np.ndarray, episode_start: np.ndarray | None
             ) -> tuple[np.ndarray, bool, np.ndarray]:
    """SB3's ``predict`` inputs as a batch: the observations (n, obs_dim) as float64, whether a
    single observation was given, and each row's episode-start flag (all False if None)."""
    obs = np.asarray(observation, dtype=np.float64)
    single = obs.ndim == 1
    batch = obs[None, :] if single else obs
    starts = (np.zeros(len(batch), dtype=bool) if episode_start is None
              else np.atleast_1d(np.asarray(episode_start, dtype=bool)))
    return batch, single, starts


class Policy(ABC):
    """Base class: batching, episode starts and the SB3 signature."""

    name = "policy"
    # A NaN/inf observation is a ValueError naming the entries; a policy that degrades safely
    # on one instead (the MPC brakes and flags it) sets this False and checks it itself.
    rejects_invalid_observation = True

    def __init__(self, road_map: RoadMap | None = None) -> None:
        self.road_map = road_map or RoadMap()
        self._slots: dict[int, Any] = {}

    @abstractmethod
    def act(self, obs: np.ndarray, slot: Any) -> np.ndarray:
        """Normalised action in [-1, 1]^2 for one observation; ``slot`` is this env's state."""

    def new_slot(self) -> Any:
        """Fresh per-environment state at an episode start (None for stateless policies)."""
        return None

    def reset(self) -> None:
        """Forget every environment's internal state."""
        self._slots.clear()

    def check_observation(self, obs: np.ndarray) -> None:
        """Raise ValueError naming the observation's non-finite entries, if any."""
        bad = non_finite_fields(obs)
        if bad:
            raise ValueError(f"{self.name}: the observation has non-finite entries: "
                             f"{', '.join(bad)}")

    def check_action(self, action: np.ndarray) -> np.ndarray:
        """The action as float64 (2,); RuntimeError if it is the wrong shape or not finite."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise RuntimeError(f"{self.name} produced an invalid action {a!r}")
        return a

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        batch, single, starts = as_batch(observation, episode_start)
        actions = np.empty((len(batch), 2), dtype=np.float32)
        for i, o in enumerate(batch):
            if starts[i] or i not in self._slots:
                self._slots[i] = self.new_slot()
            if self.rejects_invalid_observation:
                self.check_observation(o)
            a = self.check_action(self.act(o, self._slots[i]))
            # Not clipped here: the env clips and counts it (input_bound_violations).
            actions[i] = a
        return (actions[0] if single else actions), state


class IdlePolicy(Policy):
    """The zero action of the normalised space: straight wheels and the middle of the force
    range, a gentle brake: -3000 N on v0 (about 2.7 m/s^2), -2500 N on v1 (about 2.3 m/s^2;
    merge_env.actions.ActionMap): the floor for "do nothing"."""

    name = "idle"

    def act(self, obs: np.ndarray, slot: Any) -> np.ndarray:
        return np.zeros(2)

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, Any]:
        """The base class's predict without its per-row loop (the batched evaluation passes
        hundreds of rows): the same checks, the same zeros."""
        batch, single, _ = as_batch(observation, episode_start)
        if not np.all(np.isfinite(batch)):
            for row in batch:
                self.check_observation(row)  # names the entries
        actions = np.zeros((len(batch), 2), dtype=np.float32)
        return (actions[0] if single else actions), state


class RandomPolicy(Policy):
    """Uniform random actions from an explicit, seeded generator."""

    name = "random"

    def __init__(self, road_map: RoadMap | None = None, seed: int | None = 0) -> None:
        super().__init__(road_map)
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, slot: Any) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=2)
