"""``merge-env benchmark mpc``: closed-loop MPC solve times on paper-1 and paper-2.

Every 0.1 s control step of one seeded episode per scenario is one solve; the figures are
``MPCPolicy.last_solve.solve_time_s`` (the optimisation alone, fallbacks included as they
happened). ``setup_s`` is the model build and compilation on first use, measured in a fresh
subprocess with an empty numba cache (``NUMBA_CACHE_DIR`` pointed at a new temporary
directory); ``setup_cached_s`` is the same construction once the cache exists.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

SCENARIOS = ("paper-1", "paper-2")
SEED = 0

_SETUP_SNIPPET = """
import json, time
t0 = time.perf_counter()
from agents.mpc import MPCPolicy
policy = MPCPolicy(None, {config!r})
print(json.dumps({{"setup_s": time.perf_counter() - t0}}))
"""


def _setup_time(config: str | None, cache_dir: str) -> float:
    """Import + build + compile (or cache load) of MPCPolicy in a fresh interpreter."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", _SETUP_SNIPPET.format(config=config)],
                         env=env, capture_output=True, text=True, check=True)
    return float(json.loads(out.stdout.strip().splitlines()[-1])["setup_s"])


def run_mpc_benchmark(config: str | None = None) -> dict:
    """Closed-loop solves over paper-1 and paper-2 (seed 0): solve-time percentiles [ms],
    iterations, and the set-up time (cold and cached) [s]."""
    import gymnasium as gym

    import merge_env  # noqa: F401  (registers the env)
    from agents.mpc import MPCPolicy
    from merge_eval.episode import run_episode

    with tempfile.TemporaryDirectory(prefix="mpc-numba-cache-") as cache:
        setup_cold = _setup_time(config, cache)
        setup_cached = _setup_time(config, cache)

    policy = MPCPolicy(None, config)
    times: list[float] = []
    iterations: list[int] = []
    fallbacks = 0
    outcomes = {}
    act = policy.act

    def timed_act(obs, slot):
        action = act(obs, slot)
        ls = policy.last_solve
        times.append(ls.solve_time_s)
        iterations.append(ls.iterations)
        nonlocal fallbacks
        fallbacks += int(ls.fallback)
        return action

    policy.act = timed_act  # type: ignore[method-assign]
    t0 = time.perf_counter()
    for name in SCENARIOS:
        env = gym.make("merge_env/RightTurn-v0", scenario=name)
        record, _ = run_episode(env, policy, seed=SEED)
        outcomes[name] = {k: record[k] for k in ("success", "collision", "min_eta",
                                                 "targets_ahead_at_merge")}
        env.close()
    wall = time.perf_counter() - t0
    ms = np.asarray(times) * 1e3
    return {
        "solves": int(ms.size),
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "setup_s": setup_cold,
        "setup_cached_s": setup_cached,
        "iterations_median": float(np.median(iterations)),
        "fallbacks": int(fallbacks),
        "closed_loop_wall_s": wall,
        "load_average_1min": os.getloadavg()[0],
        "scenarios": outcomes,
        "config": config or "configs/mpc/paper.yaml",
    }
