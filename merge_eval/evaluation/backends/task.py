"""What a worker needs to build its env and policy: a small, picklable, frozen description."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from merge_env.registration import DEFAULT_ENV_ID

if TYPE_CHECKING:
    from merge_eval.evaluation.runner import EpisodeRunner


@dataclass(frozen=True)
class TaskSpec:
    """One policy on one scenario.

    ``seed`` is the evaluation's base seed S0 (it seeds a stochastic policy when it is built;
    every episode re-seeds it from its own seed anyway). ``mpc_overrides`` replaces fields of
    the MPC's configuration (``merge-env sweep``), as sorted (key, value) pairs so the spec
    stays hashable and its order canonical."""

    policy: str
    scenario: Any  # a scenario name, YAML path or merge_env.config.Scenario
    seed: int = 0
    env_id: str = DEFAULT_ENV_ID
    mpc_overrides: tuple[tuple[str, Any], ...] = field(default=())
    # EnvConfig overrides (a mapping, as gym.make's ``env_config`` takes it, merged onto the
    # id's defaults) or None: the env id's default config. Not hashed (a dict).
    env_config: Any = field(default=None, hash=False)

    @staticmethod
    def overrides(mapping: dict[str, Any] | None) -> tuple[tuple[str, Any], ...]:
        return tuple(sorted((mapping or {}).items()))

    def build_runner(self) -> EpisodeRunner:
        """The worker's EpisodeRunner (env and policy built once)."""
        # Imported here only so that a flag check (check_backend) need not load the simulator;
        # the runner sits below the backends and never imports them.
        from merge_eval.evaluation.runner import EpisodeRunner

        return EpisodeRunner(self.policy, self.scenario, self.seed, env_id=self.env_id,
                             mpc_overrides=dict(self.mpc_overrides) or None,
                             env_config=self.env_config)


def run_episode_record(runner: Any, seed: int, worker: str, first: bool = False
                       ) -> dict[str, Any]:
    """One episode's full record, tagged with where it ran; ``first`` (a worker's first
    episode) adds the worker's set-up times as ``_setup``."""
    record, _ = runner.run(seed)
    record["_worker"] = worker
    if first:
        record["_setup"] = [(runner.env_setup_s, runner.policy_setup_s)]
    return record


def local_worker_id() -> str:
    return f"local:{os.getpid()}"
