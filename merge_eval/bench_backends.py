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


def run_backend_benchmark(policy: str = "mpc", scenario: str = "random", episodes: int = 200,
                          workers: int = 2, seed: int = 0) -> dict[str, Any]:
    from merge_eval.backends import open_backend
    from merge_eval.evaluation import evaluate

    load_before = os.getloadavg()
    out: dict[str, Any] = {"policy": policy, "scenario": scenario, "episodes": episodes,
                           "workers": workers, "seed": seed, "cpus": os.cpu_count()}
    episodes_json = {}
    for name in ("local", "ray"):
        t0 = time.perf_counter()
        session = open_backend(name, None, workers)
        with session as backend:
            t_open = time.perf_counter() - t0
            res = evaluate(policy, scenario, episodes, seed, workers, progress=False,
                           backend=backend)
            t_closing = time.perf_counter()
        wall = time.perf_counter() - t0
        t = res["timing"]["summary"]
        episodes_json[name] = json.dumps(res["episodes"])
        out[name] = {
            "wall_s": wall,
            "episodes_per_s": episodes / wall,
            "backend_startup_s": t_open,  # ray.init (0 for local)
            "worker_startup_s": t["worker_startup_s"],  # until the first episode began
            "shutdown_s": time.perf_counter() - t_closing,
            "evaluation_wall_s": t["wall_s"],
            "policy_compute_s": t["policy_compute_s"],
            "solve_time_ms": t["solve_time_ms"],
            "success_rate": res["summary"]["rates"]["success"]["rate"],
        }
    out["ray_over_local_episodes_per_s"] = (out["ray"]["episodes_per_s"]
                                            / out["local"]["episodes_per_s"])
    out["identical_episodes"] = episodes_json["local"] == episodes_json["ray"]
    out["load_average_before"] = list(load_before)
    out["load_average_after"] = list(os.getloadavg())
    return out
