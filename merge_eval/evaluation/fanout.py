"""Evaluate one policy on one scenario over seeded episodes, on an execution backend.

Episode k uses seed ``seed + k``. Every worker builds its own env and policy, and the policy is
reset (and re-seeded, if it is stochastic) from the episode's seed before each episode, so an
episode's record depends on (policy, scenario, seed) only and the episode list is byte-identical
for any number of workers and either backend. Wall-clock timings cannot be: they live in a
separate ``timing`` section (docs/evaluation.md). This is the fan-out, above the backends:
where episodes run (a process pool, Ray) is merge_eval.evaluation.backends' job, and what one
worker runs is merge_eval.evaluation.runner's; this module owns the summary and the result
layout.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from merge_agents.registry import check_policy_spec, mpc_config_name, policy_label
from merge_env.config import load_scenario
from merge_env.registration import ENV_IDS
from merge_env.scoring import COMFORT_TERMS, SCORE_TERMS
from merge_eval.evaluation.backends import Backend, TaskSpec, open_backend
from merge_eval.evaluation.episode import EPISODE_FIELDS, TIMING_FIELDS
from merge_eval.evaluation.journal import Journal, round_trip
from merge_eval.evaluation.runner import ENV_ID, check_env_id
from merge_eval.evaluation.stats import mean_summary, percentiles_ms, rate_summary

RATE_FIELDS = ("success", "collision", "offroad", "timeout", "comfortable")
MEAN_FIELDS = ("min_eta", "targets_ahead_at_merge", "input_bound_violations", "final_speed_mps",
               "min_distance_m", "max_collision_probability", "time_to_goal_s",
               "rms_lateral_offset_m", "max_lateral_accel_mps2", "comfort_violation_s", "steps",
               "return", "score", "speeding_s", "max_overspeed_mps", "min_ttc_s", "pet_s",
               "max_drac_mps2", "rss_violation_s", "max_tyre_utilisation",
               "shield_interventions", "shield_intervention_fraction")
# Dict-valued episode fields: each entry is summarised as "<field>.<key>" in summary.means.
NESTED_MEAN_FIELDS = {"score_terms": SCORE_TERMS, "comfort_terms": COMFORT_TERMS}


# --------------------------------------------------------------------------- evaluate


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates with Wilson intervals and means with t intervals over the episode records."""
    out = {
        "episodes": len(episodes),
        "rates": {f: rate_summary([e[f] for e in episodes]) for f in RATE_FIELDS}
        | {"input_bound_violation": rate_summary(
            [e["input_bound_violations"] > 0 for e in episodes])},
        "means": {f: mean_summary([e[f] for e in episodes]) for f in MEAN_FIELDS}
        | {f"{f}.{k}": mean_summary([e[f][k] for e in episodes])
           for f, keys in NESTED_MEAN_FIELDS.items() for k in keys},
    }
    # docs/model.md §9's figures: comfort among the episodes whose start permits it, and how often
    # the fail-safe ran (policies that report it).
    feasible = [e for e in episodes if e.get("comfort_feasible")]
    if any("comfort_feasible" in e for e in episodes):
        out["rates"]["comfort_feasible"] = rate_summary(
            [bool(e.get("comfort_feasible")) for e in episodes])
        if feasible:
            out["rates"]["comfortable_if_feasible"] = rate_summary(
                [bool(e["comfortable"]) for e in feasible])
    steps = [e.get("failsafe_steps") for e in episodes]
    if steps and all(v is not None for v in steps):
        out["failsafe"] = {"steps": int(sum(steps)),
                           "episodes": int(sum(v > 0 for v in steps)),
                           "max_per_episode": int(max(steps))}
    return out


def _timing(records: list[dict[str, Any]], setups: list[tuple[float, float]], wall: float,
            workers: int, execution: dict[str, Any]) -> dict[str, Any]:
    steps = [t for r in records for t in r["step_times_s"]]
    policy_s = float(sum(r["policy_time_s"] for r in records))
    env_s = float(sum(r["env_step_time_s"] for r in records))
    harness_s = float(sum(r["harness_time_s"] for r in records))
    metrics_s = float(sum(r["metrics_time_s"] for r in records))
    env_setup = float(sum(s[0] for s in setups))
    policy_setup = float(sum(s[1] for s in setups))
    capacity = wall * workers  # process-seconds the run had available
    policy_compute = policy_s + policy_setup
    beyond = max(capacity - policy_compute, 0.0)
    return {
        # "worker" (node:pid) says where the episode ran; only the backends set it.
        "episodes": [{"seed": r["seed"], **{k: r[k] for k in TIMING_FIELDS},
                      **({"worker": r["_worker"]} if "_worker" in r else {})} for r in records],
        "summary": {
            "workers": workers,
            **execution,
            "wall_s": wall,
            "steps": len(steps),
            "solve_time_ms": percentiles_ms(steps),
            "policy_compute_s": policy_compute,
            "policy_step_s": policy_s,
            "policy_setup_s": policy_setup,
            "env_step_s": env_s,
            "env_setup_s": env_setup,
            "harness_s": harness_s,
            # Recording the trajectory and computing the score and safety figures
            # (merge_env/scoring.py), and its share of the run's capacity wall * workers.
            "metrics_s": metrics_s,
            "metrics_fraction": metrics_s / capacity if capacity > 0 else 0.0,
            "overhead_s": beyond,
            # Everything that is not the policy thinking (the simulator, bookkeeping, process
            # start-up, idle workers at the tail), as a share of the capacity wall * workers.
            "overhead_fraction": beyond / capacity if capacity > 0 else 0.0,
            # The same without the simulator's own stepping: the evaluation machinery alone.
            "harness_overhead_fraction": (max(beyond - env_s, 0.0) / capacity
                                          if capacity > 0 else 0.0),
            # Steady state, inside episodes only (no start-up, no idle tail): env + bookkeeping
            # as a share of episode time.
            "episode_overhead_fraction": (
                (env_s + harness_s + metrics_s) / (policy_s + env_s + harness_s + metrics_s)
                if policy_s + env_s + harness_s + metrics_s > 0 else 0.0),
        },
    }


def evaluate(policy_spec: str, scenario: str, episodes: int, seed: int = 0, workers: int = 1,
             *, progress: bool | None = None,
             on_episode: Callable[[dict[str, Any]], None] | None = None,
             backend: str | Backend = "local", address: str | None = None,
             env_id: str = ENV_ID, mpc_overrides: dict[str, Any] | None = None,
             env_config: dict[str, Any] | None = None, journal: Journal | None = None,
             cell: str = "") -> dict[str, Any]:
    """Run ``episodes`` episodes (seeds ``seed + k``) of ``policy_spec`` on ``scenario``.

    ``backend`` is ``"local"`` or ``"ray"`` (a session opened and closed here; ``address``
    joins a Ray cluster) or an open :class:`~merge_eval.evaluation.backends.Backend` session,
    which a caller running several evaluations reuses. ``mpc_overrides`` replaces MPC config fields;
    ``env_config`` overrides EnvConfig fields of the id's defaults (e.g. ``{"sensors":
    {"position_noise": 0.5}}``, merge_env.config.load_env_config), validated here.
    ``journal`` (:class:`~merge_eval.evaluation.journal.Journal`) records every finished
    episode under ``cell`` and supplies the episodes an interrupted run already finished, which
    are not run again (``--resume``).
    Returns ``{"policy", "scenario", "seed", "episodes", "summary", "timing"}``. ``progress``
    defaults to a tqdm bar only when stderr is a terminal. ValueError on a bad argument."""
    scen, seeds, done, todo = _plan(policy_spec, scenario, episodes, seed, env_id, env_config,
                                    journal, cell)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if mpc_overrides:
        from merge_agents.mpc.config import mpc_config_with

        # A bad key fails here, not in a worker.
        mpc_config_with(mpc_config_name(policy_spec), mpc_overrides)
    workers = max(min(workers, len(todo)), 1)
    # The loaded scenario, not its name or path: a worker on another node need not have the
    # YAML file.
    task = TaskSpec(policy_spec, scen, seed, env_id, TaskSpec.overrides(mpc_overrides),
                    env_config)
    bar = _progress_bar(policy_spec, scen.name, episodes, len(todo), progress)

    def collect(rec: dict[str, Any]) -> None:
        if journal is not None:
            journal.add(cell, rec)
        if on_episode is not None:
            on_episode(rec)
        bar.update(1)

    session = (open_backend(backend, address, workers)
               if isinstance(backend, str) and todo else None)
    t_start = time.perf_counter()
    new: list[dict[str, Any]] = []
    n_workers, worker_startup, backend_startup = workers, 0.0, 0.0
    try:
        if session is not None:
            with session as b:
                new, stats = b.run(task, todo, workers, collect)
                backend_startup = b.startup_s
            n_workers, worker_startup = stats.workers, stats.startup_s
        elif todo:
            assert not isinstance(backend, str)
            new, stats = backend.run(task, todo, workers, collect)
            n_workers, worker_startup = stats.workers, stats.startup_s
            # the session's own start-up was paid when the caller opened it
    finally:
        bar.close()
    wall = time.perf_counter() - t_start
    records = _in_seed_order(seeds, done, new)
    setups = [tuple(s) for r in records for s in r.pop("_setup", [])]
    name = backend if isinstance(backend, str) else backend.name
    execution = {"backend": name, "backend_startup_s": backend_startup,
                 "worker_startup_s": worker_startup}
    if done:
        execution["resumed_episodes"] = len(seeds) - len(todo)
    return build_result(policy_spec, scen.name, seed, records, setups, wall, n_workers,
                        execution=execution, env_id=env_id)


def _plan(policy_spec: str, scenario: str, episodes: int, seed: int, env_id: str,
          env_config: dict[str, Any] | None, journal: Journal | None, cell: str
          ) -> tuple[Any, list[int], dict[int, dict[str, Any]], list[int]]:
    """The checks every evaluation path makes before any episode runs (a bad spec, id,
    scenario, count or env_config key fails here, not in a worker), then (scenario, the run's
    seeds, the journal's finished records by seed, the seeds still to run)."""
    check_policy_spec(policy_spec)
    check_env_id(env_id)
    scen = load_scenario(scenario)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if env_config is not None:
        from merge_env.config import load_env_config

        load_env_config(env_config, ENV_IDS.index(env_id))
    seeds = [seed + k for k in range(episodes)]
    done = journal.done(cell) if journal is not None else {}
    return scen, seeds, done, [s for s in seeds if s not in done]


def _progress_bar(policy_spec: str, what: str, episodes: int, n_todo: int,
                  progress: bool | None) -> Any:
    """The run's tqdm bar on stderr; ``progress`` None: only when stderr is a terminal."""
    from tqdm import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    return tqdm(total=episodes, initial=episodes - n_todo,
                desc=f"{policy_label(policy_spec)} on {what}", unit="ep", disable=not show,
                file=sys.stderr)


def _in_seed_order(seeds: list[int], done: dict[int, dict[str, Any]],
                   new: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every record, resumed or new, through the journal's JSON round trip (the summary and the
    result cannot depend on where a record came from), in seed order."""
    by_seed = {**done, **{int(r["seed"]): round_trip(r) for r in new}}
    return [by_seed[s] for s in seeds]


def evaluate_batched(policy_spec: str, scenario: str, episodes: int, seed: int = 0,
                     worlds: int = 256, *, env_id: str = ENV_ID,
                     env_config: dict[str, Any] | None = None, journal: Journal | None = None,
                     cell: str = "", threads: int | None = None,
                     progress: bool | None = None) -> dict[str, Any]:
    """:func:`evaluate` on the batched env (merge_eval.evaluation.batched): the same episode
    records and result layout, ``worlds`` episodes at a time in this process."""
    from merge_eval.evaluation.batched import check_batched_spec, run_batched

    scen, seeds, done, todo = _plan(policy_spec, scenario, episodes, seed, env_id, env_config,
                                    journal, cell)
    check_batched_spec(policy_spec)
    if worlds < 1:
        raise ValueError(f"worlds must be >= 1, got {worlds}")
    bar = _progress_bar(policy_spec, f"{scen.name} (batched)", episodes, len(todo), progress)

    def collect(rec: dict[str, Any]) -> None:
        if journal is not None:
            journal.add(cell, rec)
        bar.update(1)

    t_start = time.perf_counter()
    setups: list[tuple[float, float]] = []
    new: list[dict[str, Any]] = []
    try:
        if todo:
            new, setup = run_batched(policy_spec, scen, todo, env_id, worlds, env_config,
                                     threads, on_episode=collect)
            setups.append(setup)
    finally:
        bar.close()
    wall = time.perf_counter() - t_start
    records = _in_seed_order(seeds, done, new)
    execution = {"backend": "batched", "worlds": min(worlds, max(len(todo), 1)),
                 "backend_startup_s": 0.0, "worker_startup_s": 0.0}
    if done:
        execution["resumed_episodes"] = len(seeds) - len(todo)
    return build_result(policy_spec, scen.name, seed, records, setups, wall, 1,
                        execution=execution, env_id=env_id)


def build_result(policy_spec: str, scenario: str, seed: int, records: list[dict[str, Any]],
                 setups: list[tuple[float, float]], wall: float, workers: int,
                 execution: dict[str, Any] | None = None, env_id: str = ENV_ID
                 ) -> dict[str, Any]:
    """The evaluation JSON from full episode records (run_episode with ``step_times=True``).

    ``execution`` (backend name and start-up times) goes into ``timing.summary``."""
    episodes_out = [{k: r[k] for k in EPISODE_FIELDS} for r in records]
    return {
        "policy": policy_label(policy_spec),
        "policy_spec": policy_spec,
        "env_id": env_id,
        "scenario": scenario,
        "seed": seed,
        "episodes": episodes_out,
        "summary": summarize(episodes_out),
        "timing": _timing(records, setups, wall, workers, execution or {}),
    }
