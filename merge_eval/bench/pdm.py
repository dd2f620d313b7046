"""``merge-env benchmark pdm``: the ``pdm`` planner's time per control step, and the paper's
MPC's on the same episodes in the same run.

One seeded episode per paper scenario plus ``random`` seeds 0 .. n-1 on RightTurn-v1 (the
benchmark's world), the two policies interleaved episode by episode so that the load of a
shared machine falls on both alike. Every ``predict`` call is timed in wall-clock time and in
the calling thread's CPU time (what an idle machine would show; the two differ by the other
processes' load). Set-up (compilation or numba's cache) happens in the constructors, before
any timed step.
"""

from __future__ import annotations

import os
import time

import numpy as np

SCENARIOS = ("paper-1", "paper-2")


def _percentiles(values_s: list[float]) -> dict:
    ms = np.asarray(values_s, dtype=float) * 1e3
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def _episode(env, policy, seed: int, wall: list[float], cpu: list[float]) -> dict:
    obs, info = env.reset(seed=seed)
    start, done = True, False
    while not done:
        t0, c0 = time.perf_counter(), time.thread_time()
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - t0)
        start = False
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
    return {"success": bool(info["success"]), "collision": bool(info["collision"]),
            "time_s": float(info["time"])}


def run_pdm_benchmark(random_episodes: int = 5, with_mpc: bool = True,
                      env_id: str | None = None) -> dict:
    """Per-step times [ms] of ``pdm`` (and of ``mpc``) over paper-1, paper-2 (seed 0) and
    ``random_episodes`` random seeds, wall clock and CPU, with the episodes' outcomes."""
    import gymnasium as gym

    import merge_env  # noqa: F401  (registers the env)
    from merge_agents.registry import make_policy
    from merge_env.registration import DEFAULT_ENV_ID
    from merge_env.road_map import RoadMap

    env_id = env_id or DEFAULT_ENV_ID
    runs = [(name, 0) for name in SCENARIOS] + [("random", s) for s in range(random_episodes)]
    names = ["pdm", "mpc"] if with_mpc else ["pdm"]
    envs = {sc: gym.make(env_id, scenario=sc) for sc in dict.fromkeys(r[0] for r in runs)}
    first = next(iter(envs.values())).unwrapped
    road_map, vehicle = RoadMap.from_env_config(first.config), first.config.vehicle
    setup = {}
    policies = {}
    for name in names:
        t0 = time.perf_counter()
        policies[name] = make_policy(name, road_map, 0, vehicle=vehicle)
        setup[name] = time.perf_counter() - t0
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    outcomes: dict[str, dict] = {n: {} for n in names}
    for scenario, seed in runs:
        for name in names:
            rec = _episode(envs[scenario], policies[name], seed, wall[name], cpu[name])
            outcomes[name][f"{scenario}:{seed}"] = rec
    for env in envs.values():
        env.close()
    out: dict = {"env_id": env_id, "episodes": [f"{s}:{k}" for s, k in runs],
                 "load_average_1min": os.getloadavg()[0]}
    for name in names:
        out[name] = {"steps": len(wall[name]), "wall": _percentiles(wall[name]),
                     "cpu": _percentiles(cpu[name]), "setup_s": setup[name],
                     "outcomes": outcomes[name]}
    if with_mpc:
        out["mpc_over_pdm_median"] = {
            k: out["mpc"][k]["median_ms"] / out["pdm"][k]["median_ms"] for k in ("wall", "cpu")}
    return out


if __name__ == "__main__":
    import argparse
    import json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="random seeds (default 5)")
    parser.add_argument("--no-mpc", action="store_true")
    ns = parser.parse_args()
    print(json.dumps(run_pdm_benchmark(ns.episodes, not ns.no_mpc), indent=2))
