"""Env throughput: a merge_env id (RightTurn-v2 by default, -v1 or -v0) vs highway-env's
intersection-v0, same process; and (``--batched N``) the batched env merge_env.vector on the
same run.

All run random actions from a seeded generator, resetting on episode end; the figure of merit
is simulated seconds per wall second (our step is 0.1 s; highway-env's step is
1 / policy_frequency s of simulation). ``worlds`` times every registered world in the same run,
in alternating rounds (the machine's speed drifts between runs), and gives each one's median
steps/s and its ratio to v1's: what a world version costs against another. The batched figure
is env steps per second summed over the worlds (each world steps 0.1 s per call), with and
without the per-step info metrics.
"""

from __future__ import annotations

import os
import platform
import time
import warnings

import gymnasium as gym
import numpy as np

import merge_env  # noqa: F401  (registers the ids)
from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS

HIGHWAY_ID = "intersection-v0"


def _time_env(env: gym.Env, steps: int, seed: int, warmup: int) -> tuple[float, float]:
    """Return (steps_per_s, sim_seconds_per_s) over ``steps`` timed steps."""
    rng = np.random.default_rng(seed)
    space = env.action_space
    env.action_space.seed(seed)
    env.reset(seed=seed)

    def sample() -> np.ndarray:
        if isinstance(space, gym.spaces.Box):
            return rng.uniform(space.low, space.high).astype(space.dtype)
        return space.sample()

    episode = 0
    for _ in range(warmup):  # compile / warm caches before timing
        _, _, term, trunc, _ = env.step(sample())
        if term or trunc:
            episode += 1
            env.reset(seed=seed + episode)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(sample())
        if term or trunc:
            episode += 1
            env.reset(seed=seed + episode)
    wall = time.perf_counter() - t0
    return steps / wall, wall


def _time_worlds(steps: int, seed: int, rounds: int = 3) -> dict:
    """Median steps/s of every registered world over ``rounds`` alternating rounds of ``steps``
    steps each, and each one's ratio to RightTurn-v1's."""
    envs = {env_id: gym.make(env_id, scenario="random") for env_id in ENV_IDS}
    rates: dict[str, list[float]] = {env_id: [] for env_id in ENV_IDS}
    for r in range(rounds):
        for env_id, env in envs.items():
            rates[env_id].append(_time_env(env, steps, seed + 1000 * r, warmup=100)[0])
    for env in envs.values():
        env.close()
    med = {env_id: float(np.median(r)) for env_id, r in rates.items()}
    v1 = med[ENV_IDS[1]]
    return {env_id: {"steps_per_s": med[env_id], "rounds": rates[env_id],
                     "ratio_to_v1": med[env_id] / v1} for env_id in ENV_IDS}


def time_batched(env_id: str, n: int, steps: int, seed: int, *, info_metrics: bool,
                 threads: int | None = None, repeats: int = 1) -> dict:
    """Steps/s of RightTurnVectorEnv with ``n`` worlds on ``random``: random actions from a
    seeded generator (as the single env's run), autoreset; the best of ``repeats`` timings of
    ``steps`` env steps each (the machine is shared: the best is the least disturbed)."""
    import numba

    from merge_env.vector import RightTurnVectorEnv

    venv = RightTurnVectorEnv(n, env_id, scenario="random", info_metrics=info_metrics,
                              threads=threads)
    rng = np.random.default_rng(seed)
    low, high = venv.action_space.low, venv.action_space.high
    t0 = time.perf_counter()
    venv.reset(seed=seed)
    venv.step(rng.uniform(low, high).astype(np.float32))  # compiles, or loads the cache
    setup = time.perf_counter() - t0
    calls = max(1, steps // n)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            venv.step(rng.uniform(low, high).astype(np.float32))
        rates.append(calls * n / (time.perf_counter() - t0))
    return {"n": n, "threads": numba.get_num_threads(), "info_metrics": info_metrics,
            "steps": calls * n, "repeats": repeats, "steps_per_s": max(rates),
            "steps_per_s_runs": rates, "setup_s": setup}


def run_batched_benchmark(sizes: list[int], steps: int = 200_000, seed: int = 0,
                          env_id: str = DEFAULT_ENV_ID, threads: int | None = None,
                          repeats: int = 5) -> dict:
    """The batched env at each batch size (info metrics off, the training case) and at the
    best size with them on."""
    if env_id not in ENV_IDS:
        raise ValueError(f"env id must be one of {list(ENV_IDS)}, got {env_id!r}")
    runs = [time_batched(env_id, n, steps, seed, info_metrics=False, threads=threads,
                         repeats=repeats) for n in sizes]
    best = max(runs, key=lambda r: r["steps_per_s"])
    with_info = time_batched(env_id, best["n"], steps, seed, info_metrics=True,
                             threads=threads, repeats=repeats)
    return {"id": env_id, "scenario": "random", "step_s": 0.1, "runs": runs,
            "best": {"n": best["n"], "steps_per_s": best["steps_per_s"],
                     "sim_seconds_per_s": best["steps_per_s"] * 0.1},
            "best_with_info": {"n": with_info["n"], "steps_per_s": with_info["steps_per_s"]}}


def _time_highway(result: dict, steps: int, seed: int, highway_steps: int | None) -> None:
    """highway-env's intersection-v0 on the same run, and our ratio to it, into ``result``."""
    import highway_env  # noqa: F401  (registers intersection-v0)

    with warnings.catch_warnings():  # "intersection-v0 is out of date": v0 is the reference
        warnings.simplefilter("ignore", DeprecationWarning)
        hw = gym.make(HIGHWAY_ID)
    hw_dt = 1.0 / hw.unwrapped.config["policy_frequency"]
    # highway-env is ~100x slower per step: time fewer steps, enough for a stable rate.
    n_hw = highway_steps or max(200, steps // 50)
    hw_sps, _ = _time_env(hw, n_hw, seed, warmup=20)
    hw.close()
    result["highway_env"] = {"id": HIGHWAY_ID, "steps": n_hw, "step_s": hw_dt,
                             "steps_per_s": hw_sps, "sim_seconds_per_s": hw_sps * hw_dt}
    result["ratio_sim_seconds"] = (result["merge_env"]["sim_seconds_per_s"]
                                   / result["highway_env"]["sim_seconds_per_s"])


def run_env_benchmark(steps: int = 20000, seed: int = 0, highway_steps: int | None = None,
                      env_id: str = DEFAULT_ENV_ID, batched: list[int] | None = None,
                      batched_steps: int = 200_000, threads: int | None = None,
                      highway: bool = True, worlds: bool = True) -> dict:
    if env_id not in ENV_IDS:
        raise ValueError(f"env id must be one of {list(ENV_IDS)}, got {env_id!r}")
    ours = gym.make(env_id, scenario="random")
    dt = ours.unwrapped.config.dt
    sps, _ = _time_env(ours, steps, seed, warmup=min(500, steps))
    ours.close()
    result = {
        "merge_env": {"id": env_id, "scenario": "random", "steps": steps,
                      "step_s": dt, "steps_per_s": sps, "sim_seconds_per_s": sps * dt},
        "machine": {"python": platform.python_version(), "processor": platform.machine(),
                    "cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]},
    }
    if batched:
        b = run_batched_benchmark(batched, batched_steps, seed, env_id, threads)
        b["over_single_env"] = b["best"]["steps_per_s"] / sps
        result["batched"] = b
    if highway:
        _time_highway(result, steps, seed, highway_steps)
    if worlds:
        result["worlds"] = _time_worlds(max(100, steps // 4), seed)
    return result
