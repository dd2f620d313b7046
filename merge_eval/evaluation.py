"""Evaluate one policy on one scenario over seeded episodes, optionally in worker processes.

Episode k uses seed ``seed + k``. Every worker builds its own env and policy, and the policy is
reset (and re-seeded, if it is stochastic) from the episode's seed before each episode, so an
episode's record depends on (policy, scenario, seed) only and the episode list is byte-identical
for any number of workers. Wall-clock timings cannot be: they live in a separate ``timing``
section (docs/evaluation.md).
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

import numpy as np

from agents.registry import check_policy_spec, make_policy, policy_label
from merge_env.config import load_scenario
from merge_eval.episode import EPISODE_FIELDS, TIMING_FIELDS, run_episode
from merge_eval.stats import mean_summary, percentiles_ms, rate_summary

ENV_ID = "merge_env/RightTurn-v0"

RATE_FIELDS = ("success", "collision", "offroad", "timeout")
MEAN_FIELDS = ("min_eta", "targets_ahead_at_merge", "input_bound_violations", "final_speed_mps",
               "min_distance_m", "max_collision_probability", "time_to_goal_s",
               "rms_lateral_offset_m", "max_lateral_accel_mps2", "comfort_violation_s", "steps",
               "return")


# --------------------------------------------------------------------------- one process


class EpisodeRunner:
    """An env and a policy, built once, that run episodes by seed."""

    def __init__(self, policy_spec: str, scenario: str, seed: int = 0,
                 render_mode: str | None = None, policy: Any = None) -> None:
        import gymnasium as gym

        import merge_env  # noqa: F401  (registers the env id)
        from merge_env.road_map import RoadMap

        t0 = time.perf_counter()
        self.env = gym.make(ENV_ID, scenario=scenario, render_mode=render_mode)
        self.env_setup_s = time.perf_counter() - t0
        road_map = RoadMap.from_env_config(self.env.unwrapped.config)
        t0 = time.perf_counter()
        # A caller may share one (expensive to build) policy between runners.
        self.policy = policy if policy is not None else make_policy(policy_spec, road_map, seed)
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


# --------------------------------------------------------------------------- worker processes

_RUNNER: EpisodeRunner | None = None
_INIT_ERROR: BaseException | None = None
_SETUP_REPORTED = False


def _init_worker(policy_spec: str, scenario: str, seed: int) -> None:
    global _RUNNER, _INIT_ERROR
    # The parent handles Ctrl-C and stops the pool; workers must not die mid-episode first.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _RUNNER = EpisodeRunner(policy_spec, scenario, seed)
    except Exception as exc:  # noqa: BLE001
        # An initializer that raises breaks the whole pool with an anonymous BrokenProcessPool;
        # keep the error and raise it from the first task instead, so the caller sees it.
        _INIT_ERROR = exc
        return
    if "torch" in sys.modules:  # one intra-op thread per worker: the workers are the parallelism
        sys.modules["torch"].set_num_threads(1)


def _worker_episode(seed: int) -> dict[str, Any]:
    global _SETUP_REPORTED
    if _INIT_ERROR is not None:
        raise _INIT_ERROR
    assert _RUNNER is not None
    record, _ = _RUNNER.run(seed)
    if not _SETUP_REPORTED:  # each worker reports its set-up once
        record["_setup"] = (_RUNNER.env_setup_s, _RUNNER.policy_setup_s)
        _SETUP_REPORTED = True
    return record


# --------------------------------------------------------------------------- evaluate


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates with Wilson intervals and means with t intervals over the episode records."""
    return {
        "episodes": len(episodes),
        "rates": {f: rate_summary([e[f] for e in episodes]) for f in RATE_FIELDS}
        | {"input_bound_violation": rate_summary(
            [e["input_bound_violations"] > 0 for e in episodes])},
        "means": {f: mean_summary([e[f] for e in episodes]) for f in MEAN_FIELDS},
    }


def _timing(records: list[dict[str, Any]], setups: list[tuple[float, float]], wall: float,
            workers: int) -> dict[str, Any]:
    steps = [t for r in records for t in r["step_times_s"]]
    policy_s = float(sum(r["policy_time_s"] for r in records))
    env_s = float(sum(r["env_step_time_s"] for r in records))
    harness_s = float(sum(r["harness_time_s"] for r in records))
    env_setup = float(sum(s[0] for s in setups))
    policy_setup = float(sum(s[1] for s in setups))
    capacity = wall * workers  # process-seconds the run had available
    policy_compute = policy_s + policy_setup
    beyond = max(capacity - policy_compute, 0.0)
    return {
        "episodes": [{"seed": r["seed"], **{k: r[k] for k in TIMING_FIELDS}} for r in records],
        "summary": {
            "workers": workers,
            "wall_s": wall,
            "steps": len(steps),
            "solve_time_ms": percentiles_ms(steps),
            "policy_compute_s": policy_compute,
            "policy_step_s": policy_s,
            "policy_setup_s": policy_setup,
            "env_step_s": env_s,
            "env_setup_s": env_setup,
            "harness_s": harness_s,
            "overhead_s": beyond,
            # Everything that is not the policy thinking (the simulator, bookkeeping, process
            # start-up, idle workers at the tail), as a share of the capacity wall * workers.
            "overhead_fraction": beyond / capacity if capacity > 0 else 0.0,
            # The same without the simulator's own stepping: the evaluation machinery alone.
            "harness_overhead_fraction": (max(beyond - env_s, 0.0) / capacity
                                          if capacity > 0 else 0.0),
        },
    }


def evaluate(policy_spec: str, scenario: str, episodes: int, seed: int = 0, workers: int = 1,
             *, progress: bool | None = None,
             on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run ``episodes`` episodes (seeds ``seed + k``) of ``policy_spec`` on ``scenario``.

    Returns ``{"policy", "scenario", "seed", "episodes", "summary", "timing"}``. ``progress``
    defaults to a tqdm bar only when stderr is a terminal. ValueError on a bad argument."""
    check_policy_spec(policy_spec)
    scen = load_scenario(scenario)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    workers = min(workers, episodes)
    seeds = [seed + k for k in range(episodes)]
    show = sys.stderr.isatty() if progress is None else progress
    from tqdm import tqdm

    bar = tqdm(total=episodes, desc=f"{policy_label(policy_spec)} on {scen.name}", unit="ep",
               disable=not show, file=sys.stderr)
    t_start = time.perf_counter()
    by_seed: dict[int, dict[str, Any]] = {}
    setups: list[tuple[float, float]] = []

    def collect(rec: dict[str, Any]) -> None:
        setup = rec.pop("_setup", None)
        if setup is not None:
            setups.append(setup)
        by_seed[rec["seed"]] = rec
        if on_episode is not None:
            on_episode(rec)
        bar.update(1)

    try:
        if workers == 1:
            runner = EpisodeRunner(policy_spec, scenario, seed)
            setups.append((runner.env_setup_s, runner.policy_setup_s))
            try:
                for s in seeds:
                    collect(runner.run(s)[0])
            finally:
                runner.close()
        else:
            _run_pool(policy_spec, scenario, seed, seeds, workers, collect)
    finally:
        bar.close()
    wall = time.perf_counter() - t_start
    return build_result(policy_spec, scen.name, seed, [by_seed[s] for s in seeds], setups, wall,
                        workers)


def build_result(policy_spec: str, scenario: str, seed: int, records: list[dict[str, Any]],
                 setups: list[tuple[float, float]], wall: float, workers: int
                 ) -> dict[str, Any]:
    """The evaluation JSON from full episode records (run_episode with ``step_times=True``)."""
    episodes_out = [{k: r[k] for k in EPISODE_FIELDS} for r in records]
    return {
        "policy": policy_label(policy_spec),
        "policy_spec": policy_spec,
        "scenario": scenario,
        "seed": seed,
        "episodes": episodes_out,
        "summary": summarize(episodes_out),
        "timing": _timing(records, setups, wall, workers),
    }


# Modules the forkserver imports once; each worker is forked from it with them loaded. torch is
# deliberately absent (it is not fork-safe once its thread pools exist; RL workers import it).
PRELOAD = ["merge_eval._forkserver_preload", "merge_eval.evaluation", "agents.rule",
           "agents.mpc"]


def _pool_context() -> mp.context.BaseContext:
    """forkserver where available: a fresh server process (not a fork of this one, which may
    hold threads, a tqdm monitor or a pygame surface) that pays the imports once; spawn
    elsewhere."""
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        return ctx
    return mp.get_context("spawn")


def _run_pool(policy_spec: str, scenario: str, seed: int, seeds: list[int], workers: int,
              collect: Callable[[dict[str, Any]], None]) -> None:
    ctx = _pool_context()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(policy_spec, scenario, seed))
    try:
        pending = {pool.submit(_worker_episode, s) for s in seeds}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                collect(fut.result())
    except BaseException:
        # Interrupted or a worker failed: drop the queue and stop the workers now rather than
        # letting them finish episodes nobody will read.
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    pool.shutdown(wait=True)
