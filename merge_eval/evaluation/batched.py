"""Evaluation on the batched env (``merge-env evaluate --batched N``): N worlds of
merge_env.vector step together; each runs the seeds queued for it, one episode after another,
and every finished episode becomes the record the single path writes for its seed
(merge_eval.evaluation.episode: the same reduction, :func:`run_fields`, and the same scores).

World i's episode of seed s is ``gym.make(id)``'s (merge_env.vector), and the policy acts on
it as it does on one env:

* ``idle``, ``rule`` (merge_agents.base.Policy subclasses): one ``predict`` over the batch, a
  slot per world (``episode_start`` starts a world's new episode), i.e. ``act`` per row;
* RL models: ``predict`` per row. A batch through torch's matrix products rounds differently
  from one row (actions 3.6e-7 apart on the shipped PPO), which would change the episodes;
  row by row they are the single path's.

Not batched (ValueError): ``random`` (its generator is re-seeded per episode, one stream for
the whole policy), ``mpc``, ``pdm`` and ``+shield`` specs (per-episode state and solvers;
the process pool is their fast path).

Timings are per batch step, shared equally by the worlds that took the step (a world's
``policy_time_s`` is its share of the batch's predict time); the episode list does not depend
on them, on N or on the thread count.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from merge_agents.base import IdlePolicy, Policy
from merge_agents.registry import make_policy, split_shield
from merge_env.road_map import RoadMap
from merge_env.scoring import METRIC_FIELDS, ScoringParams, Trajectory, episode_metrics
from merge_eval.evaluation.episode import StepSeries, run_fields, shield_fields
from merge_eval.evaluation.stats import percentiles_ms

BATCHED_POLICIES = ("idle", "rule")


def check_batched_spec(spec: str) -> None:
    """ValueError unless ``spec`` can act on the batched env as it acts on one env."""
    base, shielded = split_shield(spec)
    if shielded or base in ("random", "mpc", "pdm") or base.startswith(("mpc:", "pdm:")):
        raise ValueError(f"policy {spec!r} cannot be evaluated batched (per-episode "
                         f"generators or solver state); batched: {', '.join(BATCHED_POLICIES)} "
                         "and RL models. Leave out --batched for it")


class _Buffers:
    """Per-world arrays of the running episodes' samples (sample 0 is the reset)."""

    def __init__(self, n: int, length: int, capacity: int) -> None:
        self.count = np.zeros(n, dtype=np.int64)  # samples recorded
        self.time = np.zeros((n, length))
        self.ego = np.zeros((n, length, 6))
        self.targets = np.zeros((n, length, capacity, 7))
        self.scalars = np.zeros((n, length, 7))  # route_s speed region a_lon a_lat yaw ttc
        self.util = np.zeros((n, length, 2))
        # step series (index k is step k + 1)
        self.clipped = np.zeros((n, length), dtype=np.bool_)
        self.series = np.zeros((n, length, 6))  # min_eta pcol lat_acc offset region ahead
        self.reward = np.zeros((n, length))
        self.min_dist = np.full((n, length), np.nan)
        self.policy_s = np.zeros(n)
        self.env_s = np.zeros(n)
        self.step_s: list[list[float]] = [[] for _ in range(n)]

    def sample(self, rows: np.ndarray, info: dict[str, Any], ego: np.ndarray,
               targets: np.ndarray) -> None:
        """Record the current sample of ``rows`` (what episode.py's _Recorder.add keeps)."""
        k = self.count[rows]
        self.time[rows, k] = info["time"][rows]
        self.ego[rows, k] = ego[rows]
        self.targets[rows, k] = targets[rows]
        for j, key in enumerate(("route_s", "speed", "region", "accel_lon", "accel_lat",
                                 "yaw_accel", "ttc")):
            self.scalars[rows, k, j] = info[key][rows]
        self.util[rows, k] = info["tyre_utilisation"][rows]
        self.count[rows] += 1

    def step(self, rows: np.ndarray, info: dict[str, Any], reward: np.ndarray,
             min_dist: np.ndarray) -> None:
        """Record the step that led to the current sample of ``rows`` (before :meth:`sample`)."""
        k = self.count[rows] - 1
        self.clipped[rows, k] = info["input_clipped"][rows]
        for j, key in enumerate(("min_eta", "collision_probability", "lateral_accel",
                                 "lateral_offset", "region", "targets_ahead")):
            self.series[rows, k, j] = info[key][rows]
        self.reward[rows, k] = reward[rows]
        self.min_dist[rows, k] = min_dist[rows]


def _record(buf: _Buffers, i: int, seed: int, nt: int, final: dict[str, Any], terminated: bool,
            truncated: bool, venv: Any, policy: Any) -> dict[str, Any]:
    """World i's finished episode as run_episode's record."""
    t0 = time.perf_counter()
    n = int(buf.count[i])  # samples: the reset and every step
    steps = n - 1
    ser = buf.series[i, :steps]
    series = StepSeries(
        input_clipped=buf.clipped[i, :steps].tolist(), min_eta=ser[:, 0].tolist(),
        collision_probability=ser[:, 1].tolist(), lateral_accel=ser[:, 2].tolist(),
        lateral_offset=ser[:, 3].tolist(), region=[int(v) for v in ser[:, 4]],
        targets_ahead=[int(v) for v in ser[:, 5]], reward=buf.reward[i, :steps].tolist(),
        min_distance=buf.min_dist[i, :steps].tolist() if nt else [])
    cfg = venv.config
    ego0 = buf.ego[i, 0].copy()
    targets0 = buf.targets[i, 0, :nt].copy()
    fields = run_fields(seed, series, final, terminated, truncated, cfg.dt, cfg.comfort_accel,
                        cfg.speed_limit, ego0, targets0, float(buf.scalars[i, 0, 3]))
    sc = buf.scalars[i, :n]
    traj = Trajectory(time=buf.time[i, :n].copy(), ego=buf.ego[i, :n].copy(),
                      targets=np.ascontiguousarray(buf.targets[i, :n, :nt]),
                      route_s=sc[:, 0].copy(), speed=sc[:, 1].copy(),
                      region=sc[:, 2].astype(np.int64), accel_lon=sc[:, 3].copy(),
                      accel_lat=sc[:, 4].copy(), yaw_accel=sc[:, 5].copy(),
                      tyre_utilisation=buf.util[i, :n].copy(),
                      collision=bool(final["collision"]), offroad=bool(final["offroad"]),
                      success=bool(final["success"]), ttc=sc[:, 6].copy())
    scores = episode_metrics(traj, ScoringParams.from_env_config(cfg, venv.scenario))
    metrics_s = time.perf_counter() - t0
    policy_s, env_s = float(buf.policy_s[i]), float(buf.env_s[i])
    return {
        **fields,
        **{k: scores[k] for k in METRIC_FIELDS},
        **shield_fields(policy),
        "solve_time_ms": percentiles_ms(buf.step_s[i]),
        "policy_time_s": policy_s,
        "env_step_time_s": env_s,
        "metrics_time_s": metrics_s,
        "harness_time_s": 0.0,
        "wall_time_s": policy_s + env_s + metrics_s,
        "step_times_s": list(buf.step_s[i]),
    }


def _min_distances(ego: np.ndarray, targets: np.ndarray, nt: np.ndarray) -> np.ndarray:
    """Per world, the nearest target centre (np.hypot per target, as episode.py), inf
    without targets."""
    d = np.hypot(targets[:, :, 0] - ego[:, 3:4], targets[:, :, 1] - ego[:, 4:5])
    d[np.arange(d.shape[1])[None, :] >= nt[:, None]] = math.inf
    return d.min(axis=1) if d.shape[1] else np.full(ego.shape[0], math.inf)


def run_batched(policy_spec: str, scenario: Any, seeds: list[int], env_id: str,
                worlds: int, env_config: Any = None, threads: int | None = None,
                on_episode: Any = None) -> tuple[list[dict[str, Any]], tuple[float, float]]:
    """The records of ``seeds`` (in seed order) and the (env, policy) set-up times."""
    from merge_env.vector import RightTurnVectorEnv

    check_batched_spec(policy_spec)
    seeds = [int(s) for s in seeds]
    n = max(1, min(worlds, len(seeds)))
    t0 = time.perf_counter()
    venv = RightTurnVectorEnv(n, env_id, scenario=scenario, env_config=env_config,
                              threads=threads)
    env_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    cfg = venv.config
    policy = make_policy(policy_spec, RoadMap.from_env_config(cfg), seeds[0],
                         vehicle=cfg.vehicle, env_config=cfg, traffic=venv.scenario.traffic)
    # Policy.predict's per-row loop (and idle's zeros) give each row what it would get alone;
    # any other predict (RLPolicy's torch batch) is called row by row.
    rowwise = getattr(type(policy), "predict", None) not in (Policy.predict, IdlePolicy.predict)
    policy_setup = time.perf_counter() - t0
    length = int(round(venv.scenario.time_limit / cfg.dt)) + 2
    queue = list(reversed(seeds))
    current = np.array([queue.pop() for _ in range(n)], dtype=np.int64)
    t0 = time.perf_counter()
    obs, info = venv.reset(seed=current.tolist())
    reset_s = (time.perf_counter() - t0) / n
    buf = _Buffers(n, length, venv.target_states.shape[1])
    buf.env_s[:] = reset_s
    active = np.ones(n, dtype=np.bool_)  # the world plays a queued seed
    running = np.ones(n, dtype=np.bool_)  # ... and its episode has started (not awaiting reset)
    starts = np.ones(n, dtype=np.bool_)
    all_rows = np.arange(n)
    buf.sample(all_rows, info, venv.ego_states, venv.target_states)
    records: dict[int, dict[str, Any]] = {}
    while active.any():
        live = np.flatnonzero(active & running)
        t0 = time.perf_counter()
        actions = np.zeros((n, 2), dtype=np.float32)
        if rowwise:
            for i in live.tolist():
                actions[i] = np.asarray(policy.predict(obs[i], deterministic=True)[0],
                                        dtype=np.float32).reshape(-1)
        else:
            actions[:] = np.asarray(policy.predict(obs, episode_start=starts,
                                                   deterministic=True)[0], dtype=np.float32)
        dt_policy = time.perf_counter() - t0
        starts[:] = False
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = venv.step(actions)
        dt_env = time.perf_counter() - t0
        was_reset = venv.was_reset
        if live.size:
            buf.policy_s[live] += dt_policy / live.size
            buf.env_s[live] += dt_env / live.size
            for i in live.tolist():
                buf.step_s[i].append(dt_policy / live.size)
            ego, targets = venv.ego_states, venv.target_states
            buf.step(live, info, reward, _min_distances(ego, targets, venv.n_targets))
            buf.sample(live, info, ego, targets)
        # worlds reset by this step (their seeds were queued when the last episode ended)
        fresh = np.flatnonzero(was_reset & active)
        if fresh.size:
            buf.count[fresh] = 0
            buf.policy_s[fresh] = 0.0
            buf.env_s[fresh] = dt_env / max(live.size + fresh.size, 1)
            for i in fresh.tolist():
                buf.step_s[i] = []
            buf.sample(fresh, info, venv.ego_states, venv.target_states)
            running[fresh] = True
            starts[fresh] = True
        done = np.flatnonzero((terminated | truncated) & active & running & ~was_reset)
        nt = venv.n_targets
        for i in done.tolist():
            final = {k: info[k][i] for k in ("success", "collision", "offroad", "speed",
                                             "time")}
            rec = _record(buf, i, int(current[i]), int(nt[i]), final, bool(terminated[i]),
                          bool(truncated[i]), venv, policy)
            records[int(current[i])] = rec
            if on_episode is not None:
                on_episode(rec)
            running[i] = False
            if queue:
                current[i] = queue.pop()
                venv.queue_seeds([int(current[i])], mask=all_rows == i)
            else:
                active[i] = False
    venv.close()
    return [records[s] for s in seeds], (env_setup, policy_setup)
