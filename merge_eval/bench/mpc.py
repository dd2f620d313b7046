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

import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from merge_agents.mpc.config import MPCConfig, NewtonSettings
from merge_env.registration import RIGHT_TURN_V0, RIGHT_TURN_V2

SCENARIOS = ("paper-1", "paper-2")
SEED = 0

_SETUP_SNIPPET = """
import json, time
t0, c0 = time.perf_counter(), time.process_time()
from merge_agents.mpc import MPCPolicy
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


def _solve_figures(times_s: list[float], iterations: list[int], converged: list[bool],
                   kkt: list[float]) -> dict:
    """Time percentiles [ms], iteration percentiles, the fraction of solves that met the
    solver's tolerance before its cap, and the projected gradient at the results."""
    ms = np.asarray(times_s, dtype=float) * 1e3
    it = np.asarray(iterations, dtype=float)
    pg = np.asarray(kkt, dtype=float)
    pg = pg[np.isfinite(pg)]
    return {
        "solves": int(ms.size),
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "iterations_median": float(np.median(it)),
        "iterations_p95": float(np.percentile(it, 95)),
        "iterations_max": int(it.max()),
        "converged_fraction": float(np.mean(converged)),
        "projected_gradient_median": float(np.median(pg)) if pg.size else math.nan,
        "projected_gradient_p95": float(np.percentile(pg, 95)) if pg.size else math.nan,
    }


def replay_solvers(records: list, config: MPCConfig, solvers: list[str],
                   reference: bool = True) -> dict:
    """Solve every recorded closed-loop problem again with each solver in ``solvers`` from
    the same warm start, interleaved (all solvers on a problem before the next problem, so
    the load of a shared machine falls on all alike). Per solver: the figures of
    :func:`_solve_figures` and the final cost relative to the best any solver found,
    (J - J_best) / max(|J_best|, 1). With ``reference``, an untimed tight Newton solve
    (200 iterations, gtol 1e-9, 200 failed steps) joins the best-found pool."""
    from merge_agents.mpc.solver import make_solver

    problems = [(r.problem.copy(), r.warm_start.copy()) for r in records
                if r.problem is not None and r.warm_start is not None]
    built = {name: make_solver(name, config) for name in solvers}
    pool = dict(built)
    if reference:
        tight = dataclasses.replace(config, newton=NewtonSettings(
            max_iterations=200, gtol=1e-9, max_failed_steps=200))
        pool["reference"] = make_solver("newton", tight)
    raw: dict[str, dict[str, list]] = {
        name: {"t": [], "it": [], "conv": [], "pg": [], "cost": []} for name in pool}
    if problems:  # compile (or load) every solver's kernels before timing anything
        for solver in pool.values():
            solver.solve(problems[0][0], problems[0][1])
    for prob, z0 in problems:
        for name, solver in pool.items():
            t0 = time.perf_counter()
            res = solver.solve(prob, z0)
            elapsed = time.perf_counter() - t0
            r = raw[name]
            r["t"].append(elapsed)
            r["it"].append(res.iterations)
            r["conv"].append(res.converged)
            r["pg"].append(res.projected_gradient)
            r["cost"].append(res.cost if res.success else math.inf)
    best = np.min(np.array([raw[n]["cost"] for n in pool]), axis=0)
    scale = np.maximum(np.abs(best), 1.0)
    out: dict[str, dict] = {}
    for name in built:
        r = raw[name]
        fig = _solve_figures(r["t"], r["it"], r["conv"], r["pg"])
        excess = (np.asarray(r["cost"]) - best) / scale
        fig["cost_excess_median"] = float(np.median(excess))
        fig["cost_excess_p95"] = float(np.percentile(excess, 95))
        fig["cost_excess_max"] = float(excess.max())
        out[name] = fig
    return {"problems": len(problems), "solvers": out}


def verifier_call_times(policy, calls: int = 2000) -> dict:
    """Per-call time [ms] of ``FailSafeVerifier.check_action`` and ``verify`` on paper-2's
    start state with both targets (median and p99 of ``calls`` calls each)."""
    from merge_env.safety.verifier import TargetSet

    ego = np.array([9.3, 0.01, 0.0, 0.3, -15.5, 0.5 * math.pi])
    targets = TargetSet.from_arrays(np.array([[-43.0, 7.0, 15.0, 0.0], [-78.0, 7.0, 15.0, 0.0]]),
                                    np.repeat(np.diag([0.1, 0.1, 0.5, 0.1])[None], 2, axis=0))
    ver = policy.verifier
    out = {}
    for name, call in (("check_action", lambda: ver.check_action(ego, None, np.zeros(2),
                                                                 targets)),
                       ("verify", lambda: ver.verify(ego, None, targets))):
        call()
        t = np.empty(calls)
        for i in range(calls):
            t0 = time.perf_counter()
            call()
            t[i] = time.perf_counter() - t0
        out[f"{name}_median_ms"] = float(np.median(t) * 1e3)
        out[f"{name}_p99_ms"] = float(np.percentile(t, 99) * 1e3)
    return out


def rule_step_times(world: str = RIGHT_TURN_V0) -> dict:
    """The rule policy's per-step time on paper-2 (seed 0) in ``world``: the machine's speed in
    the same run, for comparing benchmarks across machines and loads."""
    import gymnasium as gym

    from merge_agents.rule import RulePolicy
    from merge_eval.evaluation.episode import run_episode

    env = gym.make(world, scenario="paper-2")
    rule = RulePolicy(env_config=env.unwrapped.config, traffic=env.unwrapped.scenario.traffic)
    record, _ = run_episode(env, rule, seed=SEED, step_times=True)
    env.close()
    ms = np.asarray(record["step_times_s"]) * 1e3
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99))}


def run_mpc_benchmark(config: str | None = None, solvers: list[str] | None = None,
                      setup: bool = True) -> dict:
    """Closed-loop solves over paper-1 and paper-2 (seed 0) with the configured solver:
    solve-time percentiles [ms], iterations, converged fraction and the set-up time (cold and
    cached) [s]; then the same problems replayed with every solver in ``solvers`` (default:
    the configured one and ``bfgs``), side by side, with the median-time ratios."""
    import gymnasium as gym

    import merge_env  # noqa: F401  (registers the env)
    from merge_agents.mpc import MPCPolicy
    from merge_eval.evaluation.episode import run_episode

    figures: dict = {}
    if setup:
        with tempfile.TemporaryDirectory(prefix="mpc-numba-cache-") as cache:
            setup_cold = _setup_time(config, cache)
            setup_cached = _setup_time(config, cache)
        with tempfile.TemporaryDirectory(prefix="mpc-numba-cache-") as cache:
            _run_python(_ENV_SNIPPET, cache)
            setup_mpc_cold = _setup_time(config, cache)
        figures = {
            "setup_s": setup_mpc_cold[0],
            "setup_cpu_s": setup_mpc_cold[1],
            "setup_with_env_kernels_s": setup_cold[0],
            "setup_with_env_kernels_cpu_s": setup_cold[1],
            "setup_cached_s": setup_cached[0],
            "setup_cached_cpu_s": setup_cached[1],
        }

    from merge_agents.mpc.config import load_mpc_config
    from merge_agents.registry import DEFAULT_MPC_CONFIG

    config = DEFAULT_MPC_CONFIG if config is None else config
    # The plain NMPC runs in the paper's world; the default MPC (decision layer, tracker and
    # verifier) in the benchmark's, v2, with the verifier built from that env's config.
    world = RIGHT_TURN_V2 if load_mpc_config(config).decision else RIGHT_TURN_V0
    probe = gym.make(world, scenario=SCENARIOS[0])
    from merge_env.road_map import RoadMap

    policy = MPCPolicy(RoadMap.from_env_config(probe.unwrapped.config), config,
                       vehicle=probe.unwrapped.config.vehicle,
                       env_config=probe.unwrapped.config,
                       traffic=probe.unwrapped.scenario.traffic)
    probe.close()
    cfg = policy.config
    names = list(dict.fromkeys(solvers or [cfg.solver, "bfgs"]))
    policy.solve_log = []
    outcomes = {}
    step_s: list[float] = []
    t0 = time.perf_counter()
    for name in SCENARIOS:
        env = gym.make(world, scenario=name)
        record, _ = run_episode(env, policy, seed=SEED, step_times=True)
        step_s += record["step_times_s"]
        outcomes[name] = {k: record[k] for k in ("success", "collision", "min_eta",
                                                 "targets_ahead_at_merge", "failsafe_steps")}
        env.close()
    wall = time.perf_counter() - t0
    log = policy.solve_log
    policy.solve_log = None
    closed = _solve_figures([r.solve_time_s for r in log], [r.iterations for r in log],
                            [r.converged for r in log], [r.projected_gradient for r in log])
    replay = replay_solvers(log, cfg, names)
    base = replay["solvers"][names[0]]["median_ms"]
    ratios = {f"{n}_over_{names[0]}": replay["solvers"][n]["median_ms"] / base
              for n in names[1:]}
    steps_ms = np.asarray(step_s) * 1e3
    verifier_ms = np.asarray([r.verifier_time_s for r in log]) * 1e3
    return {
        "solver": cfg.solver,
        **closed,
        # The whole policy step (tracker, decision, solve, verifier): what issue 20 bounds.
        "step_median_ms": float(np.median(steps_ms)),
        "step_p99_ms": float(np.percentile(steps_ms, 99)),
        "step_max_ms": float(steps_ms.max()),
        "decision_layer": bool(cfg.decision),
        "verifier_step_median_ms": float(np.median(verifier_ms)),
        "verifier_step_p99_ms": float(np.percentile(verifier_ms, 99)),
        "verifier_call": verifier_call_times(policy),
        "rule_step": rule_step_times(world),
        **figures,
        "fallbacks": int(sum(r.fallback for r in log)),
        "closed_loop_wall_s": wall,
        "load_average_1min": os.getloadavg()[0],
        "scenarios": outcomes,
        "config": config,
        "env_id": world,
        "replay": {**replay, "median_ratio": ratios,
                   "load_average_1min": os.getloadavg()[0]},
    }
