"""``merge-env benchmark mpc``: closed-loop MPC solve times on paper-1 and paper-2.

Every 0.1 s control step of one seeded episode per scenario is one solve; the figures are
``MPCPolicy.last_solve.solve_time_s`` (the optimisation alone, fallbacks included as they
happened). Set-up is measured in fresh subprocesses, wall clock and CPU time (the CPU figure is
what an idle machine would show; wall clock includes other processes' load):

* ``setup_s``: the MPC's set-up on first use: import, model build and compilation of the
  MPC's kernels (cost, adjoint gradient, solver) with the env's own kernels (dynamics,
  geometry, safety, which the env compiles on its first step anyway) already cached; numba's
  cache is pointed at a new temporary directory (``NUMBA_CACHE_DIR``);
* ``setup_with_env_kernels_s``: the same with an empty cache, so that the env's shared kernels
  compile inside the MPC's set-up too (a user whose very first call is the MPC);
* ``setup_cached_s``: once the cache holds everything.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from merge_env.registration import RIGHT_TURN_V0

SCENARIOS = ("paper-1", "paper-2")
SEED = 0

_SETUP_SNIPPET = """
import json, time
t0, c0 = time.perf_counter(), time.process_time()
from agents.mpc import MPCPolicy
policy = MPCPolicy(None, {config!r})
print(json.dumps({{"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}}))
"""

_ENV_SNIPPET = """
import gymnasium as gym, numpy as np, merge_env
from merge_env.registration import RIGHT_TURN_V0
env = gym.make(RIGHT_TURN_V0, scenario="paper-1")
env.reset(seed=0)
env.step(np.zeros(2, dtype=np.float32))
"""


def _run_python(code: str, cache_dir: str) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return out.stdout


def _setup_time(config: str | None, cache_dir: str) -> tuple[float, float]:
    """(wall, CPU) seconds of import + build + compile (or cache load) of MPCPolicy in a fresh
    interpreter using ``cache_dir`` as numba's cache."""
    out = _run_python(_SETUP_SNIPPET.format(config=config), cache_dir)
    figures = json.loads(out.strip().splitlines()[-1])
    return float(figures["wall"]), float(figures["cpu"])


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
    with tempfile.TemporaryDirectory(prefix="mpc-numba-cache-") as cache:
        _run_python(_ENV_SNIPPET, cache)
        setup_mpc_cold = _setup_time(config, cache)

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
        env = gym.make(RIGHT_TURN_V0, scenario=name)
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
        "setup_s": setup_mpc_cold[0],
        "setup_cpu_s": setup_mpc_cold[1],
        "setup_with_env_kernels_s": setup_cold[0],
        "setup_with_env_kernels_cpu_s": setup_cold[1],
        "setup_cached_s": setup_cached[0],
        "setup_cached_cpu_s": setup_cached[1],
        "iterations_median": float(np.median(iterations)),
        "fallbacks": int(fallbacks),
        "closed_loop_wall_s": wall,
        "load_average_1min": os.getloadavg()[0],
        "scenarios": outcomes,
        "config": config or "configs/mpc/paper.yaml",
    }


def compare_solvers(config: str | None = None, fd_samples: int = 10) -> dict:
    """The solver comparison of docs/mpc-solver.md: record every problem (initial state,
    predictions, warm start) of the closed-loop paper-1 and paper-2 runs, then solve each one
    again with every candidate from the same warm start, and report time, iterations and the
    cost reached relative to the best of all candidates."""
    import gymnasium as gym
    from scipy.optimize import minimize

    import merge_env  # noqa: F401
    from agents.mpc import MPCPolicy
    from agents.mpc.solver import LbfgsbSolver, ProjectedBfgsSolver, SlsqpSolver, objective
    from merge_eval.episode import run_episode

    policy = MPCPolicy(None, config)
    cfg = policy.config
    problems: list[tuple[tuple, np.ndarray]] = []
    solve = policy._solver.solve

    def recording_solve(args: tuple, z0: np.ndarray):
        problems.append((tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args),
                         z0.copy()))
        return solve(args, z0)

    policy._solver.solve = recording_solve  # type: ignore[method-assign]
    for name in SCENARIOS:
        env = gym.make(RIGHT_TURN_V0, scenario=name)
        run_episode(env, policy, seed=SEED)
        env.close()

    def value(z: np.ndarray, args: tuple) -> float:
        return objective(np.asarray(z, dtype=np.float64), *args, False)[0]

    bounds = [(-1.0, 1.0)] * (2 * cfg.n_blocks)
    pbfgs = ProjectedBfgsSolver(cfg.max_iterations, cfg.ftol, cfg.gtol)
    lbfgsb = LbfgsbSolver(cfg.max_iterations, cfg.ftol, cfg.gtol)
    slsqp = SlsqpSolver(cfg.max_iterations, cfg.ftol, cfg.gtol)
    pbfgs_200 = ProjectedBfgsSolver(200, 1e-12, 1e-8)
    candidates = {
        "projected-bfgs (compiled, exact gradient)": lambda a, z0: pbfgs.solve(a, z0).z,
        "scipy L-BFGS-B (exact gradient)": lambda a, z0: lbfgsb.solve(a, z0).z,
        "scipy SLSQP (exact gradient)": lambda a, z0: slsqp.solve(a, z0).z,
        "projected-bfgs, 200 iterations (reference optimum)": lambda a, z0: pbfgs_200.solve(
            a, z0).z,
    }
    # Interleaved (every candidate on a problem before the next problem), so that the load of
    # a shared machine falls on all candidates alike.
    times: dict[str, list[float]] = {label: [] for label in candidates}
    costs: dict[str, list[float]] = {label: [] for label in candidates}
    for args, z0 in problems:
        for label, run in candidates.items():
            t = time.perf_counter()
            z = run(args, z0)
            times[label].append(time.perf_counter() - t)
            costs[label].append(value(z, args))
    results: dict[str, dict] = {}
    for label in candidates:
        ms = np.asarray(times[label]) * 1e3
        results[label] = {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
                          "max_ms": float(ms.max())}
    # Finite differences: far slower, so only on a few problems.
    fd_times, fd_vals, fd_best = [], [], []
    step = max(1, len(problems) // fd_samples)
    for args, z0 in problems[::step][:fd_samples]:
        t = time.perf_counter()
        z = minimize(lambda zz, a=args: value(zz, a), z0, method="L-BFGS-B", bounds=bounds,
                     options={"maxiter": cfg.max_iterations, "ftol": cfg.ftol}).x
        fd_times.append(time.perf_counter() - t)
        fd_vals.append(value(z, args))
    best = np.min(np.array(list(costs.values())), axis=0)
    scale = np.maximum(np.abs(best), 1.0)
    for label, vals in costs.items():
        excess = (np.asarray(vals) - best) / scale
        results[label]["cost_excess_median"] = float(np.median(excess))
        results[label]["cost_excess_p95"] = float(np.percentile(excess, 95))
    fd_idx = list(range(0, len(problems), step))[:fd_samples]
    fd_best = best[fd_idx]
    ms = np.asarray(fd_times) * 1e3
    results["scipy L-BFGS-B (finite-difference gradient)"] = {
        "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()), "problems": len(fd_times),
        "cost_excess_median": float(np.median((np.asarray(fd_vals) - fd_best)
                                              / np.maximum(np.abs(fd_best), 1.0)))}
    return {"problems": len(problems), "load_average_1min": os.getloadavg()[0],
            "solvers": results}


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compare", action="store_true", help="the solver comparison")
    parser.add_argument("--config", default=None)
    ns = parser.parse_args()
    out = compare_solvers(ns.config) if ns.compare else run_mpc_benchmark(ns.config)
    print(json.dumps(out, indent=2))
