"""``merge-env benchmark backends``: episodes per second of ``--backend ray`` against
``local`` on the same evaluation, start-up included, and what the start-up costs.

Both runs evaluate the same policy on the same seeds with the same number of workers; each is
timed from the call until the last record (local: pool start, imports, env and policy set-up;
ray: ``ray.init`` of a fresh local instance, actor start-up, and ``ray.shutdown``). The episode
lists are compared too: they must be identical.
"""

from __future__ import annotations

import json
import os
import time
from typing import Any


def _timed_run(name: str, policy: str, scenario: str, episodes: int, workers: int,
               seed: int) -> tuple[dict[str, Any], str]:
    """One evaluation on backend ``name``, timed from the call until the backend is closed."""
    from merge_eval.evaluation.backends import open_backend
    from merge_eval.evaluation.fanout import evaluate

    t0 = time.perf_counter()
    session = open_backend(name, None, workers)
    with session as backend:
        t_open = time.perf_counter() - t0
        res = evaluate(policy, scenario, episodes, seed, workers, progress=False,
                       backend=backend)
        t_closing = time.perf_counter()
    wall = time.perf_counter() - t0
    t = res["timing"]["summary"]
    return {
        "wall_s": wall,
        "episodes_per_s": episodes / wall,
        "backend_startup_s": t_open,  # ray.init (0 for local)
        "worker_startup_s": t["worker_startup_s"],  # until the first episode began
        "shutdown_s": time.perf_counter() - t_closing,
        "evaluation_wall_s": t["wall_s"],
        "policy_compute_s": t["policy_compute_s"],
        "solve_time_ms": t["solve_time_ms"],
        "success_rate": res["summary"]["rates"]["success"]["rate"],
    }, json.dumps(res["episodes"])


def run_backend_benchmark(policy: str = "mpc", scenario: str = "random", episodes: int = 200,
                          workers: int = 2, seed: int = 0, repeats: int = 1) -> dict[str, Any]:
    """``repeats`` pairs of runs, local then ray, interleaved so that a change of the machine's
    load falls on both; the ratio is that of the mean wall times (the same episodes each)."""
    load_before = os.getloadavg()
    out: dict[str, Any] = {"policy": policy, "scenario": scenario, "episodes": episodes,
                           "workers": workers, "seed": seed, "cpus": os.cpu_count(),
                           "repeats": repeats}
    runs: dict[str, list[dict[str, Any]]] = {"local": [], "ray": []}
    lists: dict[str, set[str]] = {"local": set(), "ray": set()}
    for _ in range(repeats):
        for name in ("local", "ray"):
            fig, episodes_json = _timed_run(name, policy, scenario, episodes, workers, seed)
            runs[name].append(fig)
            lists[name].add(episodes_json)
    for name in ("local", "ray"):
        mean = {k: sum(r[k] for r in runs[name]) / repeats for k in runs[name][0]
                if isinstance(runs[name][0][k], float)}
        mean["episodes_per_s"] = episodes / mean["wall_s"]
        out[name] = {**mean, "runs": runs[name]}
    out["ray_over_local_episodes_per_s"] = out["local"]["wall_s"] / out["ray"]["wall_s"]
    out["ray_over_local_per_repeat"] = [lo["wall_s"] / ra["wall_s"]
                                        for lo, ra in zip(runs["local"], runs["ray"],
                                                          strict=True)]
    out["identical_episodes"] = len(lists["local"] | lists["ray"]) == 1
    out["load_average_before"] = list(load_before)
    out["load_average_after"] = list(os.getloadavg())
    return out
