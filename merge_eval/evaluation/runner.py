"""One process's side of an evaluation: an env and a policy built once, running episodes by
seed (:class:`EpisodeRunner`), each from a freshly reset and re-seeded policy
(:func:`prepare_policy`). The backends' workers build one from a TaskSpec; the fan-out above
them (merge_eval.evaluation.fanout) never needs to."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from merge_agents.registry import make_policy, mpc_config_name, split_shield
from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS
from merge_eval.evaluation.episode import run_episode

ENV_ID = DEFAULT_ENV_ID  # the world evaluations run on unless told otherwise


def check_env_id(env_id: str) -> None:
    """Raise ValueError unless ``env_id`` is one of this package's env ids."""
    if env_id not in ENV_IDS:
        raise ValueError(f"env id must be one of {list(ENV_IDS)}, got {env_id!r}")


class EpisodeRunner:
    """An env and a policy, built once, that run episodes by seed."""

    def __init__(self, policy_spec: str, scenario: Any, seed: int = 0,
                 render_mode: str | None = None, policy: Any = None, *,
                 env_id: str = ENV_ID, mpc_overrides: dict[str, Any] | None = None,
                 env_config: Any = None) -> None:
        import gymnasium as gym

        import merge_env  # noqa: F401  (registers the env id)
        from merge_env.road_map import RoadMap

        t0 = time.perf_counter()
        check_env_id(env_id)
        self.env_id = env_id
        self.env = gym.make(env_id, scenario=scenario, render_mode=render_mode,
                            env_config=env_config)
        self.env_setup_s = time.perf_counter() - t0
        road_map = RoadMap.from_env_config(self.env.unwrapped.config)
        t0 = time.perf_counter()
        # A caller may share one (expensive to build) policy between runners.
        base = self.env.unwrapped
        vehicle = base.config.vehicle  # the world's car: its command bounds
        # A +shield spec's verifier follows the world's car, step, sensors and traffic noise.
        world = {"env_config": base.config, "traffic": base.scenario.traffic}
        if policy is None and mpc_overrides:
            from merge_agents.mpc import MPCPolicy
            from merge_agents.mpc.config import mpc_config_with

            inner_spec, shielded = split_shield(policy_spec)
            policy = MPCPolicy(road_map=road_map, vehicle=vehicle,
                               config=mpc_config_with(mpc_config_name(inner_spec),
                                                      mpc_overrides), **world)
            if shielded:
                policy = make_policy(policy_spec, road_map, seed, vehicle=vehicle,
                                     inner=policy, **world)
        self.policy = (policy if policy is not None
                       else make_policy(policy_spec, road_map, seed, vehicle=vehicle, **world))
        self.policy_setup_s = time.perf_counter() - t0

    def run(self, seed: int, *, trace: bool = False, frames: bool = False
            ) -> tuple[dict[str, Any], Any]:
        prepare_policy(self.policy, seed)
        return run_episode(self.env, self.policy, seed, trace=trace, frames=frames,
                           step_times=True)

    def close(self) -> None:
        self.env.close()


def prepare_policy(policy: Any, seed: int) -> None:
    """Forget the previous episode and re-seed a stochastic policy from the episode seed.

    Without this, a policy's random stream (and any warm start) would carry over between the
    episodes a worker happens to run, and results would depend on the number of workers."""
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()
    if isinstance(getattr(policy, "rng", None), np.random.Generator):
        policy.rng = np.random.default_rng(seed)
    seed_fn = getattr(policy, "seed", None)
    if callable(seed_fn):
        seed_fn(seed)
