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
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from queue import Empty, Queue
from typing import Any

import numpy as np

from agents.registry import check_policy_spec, make_policy, policy_label
from merge_env.config import load_scenario
from merge_env.registration import RIGHT_TURN_V0
from merge_eval.episode import EPISODE_FIELDS, TIMING_FIELDS, run_episode
from merge_eval.stats import mean_summary, percentiles_ms, rate_summary

ENV_ID = RIGHT_TURN_V0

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
        record["_setup"] = [(_RUNNER.env_setup_s, _RUNNER.policy_setup_s)]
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
            # Steady state, inside episodes only (no start-up, no idle tail): env + bookkeeping
            # as a share of episode time.
            "episode_overhead_fraction": ((env_s + harness_s) / (policy_s + env_s + harness_s)
                                          if policy_s + env_s + harness_s > 0 else 0.0),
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
        setups.extend(rec.pop("_setup", []))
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
PRELOAD = ["merge_eval._forkserver_preload"]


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
    """Run ``seeds`` on this process plus ``workers - 1`` pool processes.

    This process is a worker too: it has everything imported already, so it starts on the first
    episode at once instead of idling through the pool's start-up (a few seconds of imports),
    which on a short evaluation was most of the overhead. A feeder thread keeps each pool worker
    two episodes deep once it is up, so a worker never waits for this process to finish its
    own episode.
    Seeds are taken in order from one shared queue; the caller re-orders the records by seed.
    At the end this process re-runs episodes still outstanding in the pool rather than idle.
    """
    queue: deque[int] = deque(seeds)
    in_pool: dict[int, None] = {}  # seeds handed to the pool and not yet delivered, in order
    lock = threading.Lock()
    finished: Queue = Queue()
    stop = threading.Event()

    def take() -> int | None:
        with lock:
            return queue.popleft() if queue else None

    pool = ProcessPoolExecutor(max_workers=workers - 1, mp_context=_pool_context(),
                               initializer=_init_worker, initargs=(policy_spec, scenario, seed))

    def feeder() -> None:
        in_flight: set = set()
        # One episode per worker until the pool has delivered a result: a booting worker (a few
        # seconds of imports) should not sit on episodes this process could run meanwhile.
        depth = workers - 1
        try:
            while not stop.is_set():
                while len(in_flight) < depth:
                    s = take()
                    if s is None:
                        break
                    with lock:
                        in_pool[s] = None
                    in_flight.add(pool.submit(_worker_episode, s))
                if not in_flight:
                    return
                done, in_flight = wait(in_flight, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    finished.put(fut)
                    depth = 2 * (workers - 1)
        except BaseException as exc:  # noqa: BLE001  (handed to the main thread)
            finished.put(exc)

    thread = threading.Thread(target=feeder, name="merge-eval-feeder", daemon=True)
    runner: EpisodeRunner | None = None
    done: set[int] = set()
    stolen: set[int] = set()

    spare_setups: list[tuple[float, float]] = []

    def deliver(record: dict[str, Any]) -> None:
        if record["seed"] in done:
            # The other copy of a re-run episode, identical by construction; keep only the set-up
            # time it carries (often a booting worker's first episode), for the accounting.
            spare_setups.extend(record.get("_setup", []))
            return
        done.add(record["seed"])
        if spare_setups:
            record["_setup"] = record.get("_setup", []) + spare_setups
            spare_setups.clear()
        with lock:
            in_pool.pop(record["seed"], None)
        collect(record)

    def drain(block: bool) -> None:
        first = True
        while True:
            try:
                item = finished.get(timeout=0.2) if block and first else finished.get_nowait()
            except Empty:
                return
            first = False
            if isinstance(item, BaseException):
                raise item
            deliver(item.result())

    try:
        thread.start()
        runner = EpisodeRunner(policy_spec, scenario, seed)
        setup: tuple[float, float] | None = (runner.env_setup_s, runner.policy_setup_s)
        while len(done) < len(seeds):
            drain(block=False)
            s = take()
            if s is None:
                # Nothing left to hand out: rather than wait for a pool episode (possibly on a
                # worker still importing), run the oldest one here too; an episode depends on
                # its seed alone, and whichever copy finishes first is kept.
                with lock:
                    s = next((k for k in in_pool if k not in stolen and k not in done), None)
                if s is None:
                    drain(block=True)
                    continue
                stolen.add(s)
            record = runner.run(s)[0]
            if setup is not None:
                record["_setup"], setup = [setup], None
            deliver(record)
    finally:
        # Done, interrupted or failed: every wanted result is in (or none will be read), so stop
        # the workers now instead of waiting for one that may still be importing.
        stop.set()
        with lock:
            queue.clear()
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=5.0)
        thread.join(timeout=5.0)
        if runner is not None:
            runner.close()
