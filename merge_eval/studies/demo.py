"""``merge-env demo``: the paper's two scenarios end to end (docs/model.md §7), on the paper's
world (RightTurn-v0) and on the benchmark's, RightTurn-v2.

Per world, runs that world's policy on ``paper-1`` and ``paper-2`` and, for the speed
comparison of Figs 7a/9a, on ``paper-1-empty``. By default (:data:`DEFAULT_POLICIES`) v0 runs
``mpc:paper``, the paper's plain NMPC (its two outcomes), and v2 runs ``mpc``, the safe MPC.
Prints one metrics table with a column for the world and the policy; writes
``metrics.json``/``metrics.md``, the paper's figures for both scenarios and a GIF of each,
named ``POLICY-WORLD-SCENARIO-*`` (no ``:`` in file names). Where a policy with the safety
core's verifier yields to both paper-2 targets, the figure and the table say why: the follower
distance *clear* needs against the one it had (:func:`yield_reason`). The policy is built once
per world (each world has its own car, which the MPC predicts with) and shared by that world's
runs. Progress goes to stdout as each run starts and ends.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from merge_env.config import load_scenario
from merge_env.registration import RIGHT_TURN_V0, RIGHT_TURN_V2
from merge_eval.evaluation.fanout import build_result
from merge_eval.evaluation.report import COLUMNS, markdown_table, summary_row, text_table
from merge_eval.evaluation.runner import EpisodeRunner
from merge_eval.io import write_json_atomic, write_text_atomic
from merge_eval.media.artifacts import REFERENCE_SCENARIO
from merge_eval.media.plots import paper_figures
from merge_eval.media.video import annotate_frames, write_video

SCENARIOS = ("paper-1", "paper-2")
WORLDS = (RIGHT_TURN_V0, RIGHT_TURN_V2)
# The demo's policy per world: the paper's NMPC on the paper's world, the default MPC on v2.
DEFAULT_POLICIES = {RIGHT_TURN_V0: "mpc:paper", RIGHT_TURN_V2: "mpc"}
TABLE_COLUMNS = ("world", *COLUMNS)  # metrics.md: every column (COLUMNS has the policy)
# The terminal table: one episode per row, so single values (no intervals), within 100 columns.
DEMO_COLUMNS = ("world", "policy", "scenario", "success", "collision", "ahead", "min_eta", "score",
                "comfort", "goal_s", "solve_ms")


def demo_row(world: str, result: dict[str, Any]) -> dict[str, str]:
    """The terminal table's row of one single-episode result."""
    (e,) = result["episodes"]

    def num(value: Any, fmt: str) -> str:
        return "-" if value is None else f"{value:{fmt}}"

    return {
        "world": world, "policy": result["policy"], "scenario": result["scenario"],
        "success": "yes" if e["success"] else "no", "collision": "yes" if e["collision"] else "no",
        "ahead": num(e["targets_ahead_at_merge"], "d"), "min_eta": num(e["min_eta"], ".2f"),
        "score": num(e["score"], ".3f"), "comfort": "yes" if e["comfortable"] else "no",
        "goal_s": num(e["time_to_goal_s"], ".1f"), "final_v": num(e["final_speed_mps"], ".2f"),
        "solve_ms": f"{result['timing']['summary']['solve_time_ms']['median']:.2f}",
    }


def world_tag(env_id: str) -> str:
    """``merge_env/RightTurn-v2`` -> ``v2`` (the table's world column, the file names)."""
    return env_id.rsplit("-", 1)[-1]


def file_label(text: str) -> str:
    """``text`` safe in a file name on every platform: ``mpc:paper`` -> ``mpc-paper``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-") or "policy"


def _progress(msg: str) -> None:
    print(msg, flush=True)


def run_demo(policy_spec: str | None, out: Path, seed: int = 0, video: bool = True,
             env_ids: tuple[str, ...] = WORLDS) -> list[Path]:
    """Everything the README shows, on each world of ``env_ids`` (default v0, the paper's,
    and v2), with ``policy_spec`` on every world or (None) :data:`DEFAULT_POLICIES`' policy of
    each; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    results: list[dict[str, Any]] = []
    rows: list[dict[str, str]] = []
    short_rows: list[dict[str, str]] = []
    runs = [(env_id, name) for env_id in env_ids for name in (*SCENARIOS, REFERENCE_SCENARIO)]
    figures = []
    policy = None
    traces: dict[tuple[str, str], Any] = {}
    specs = {e: policy_spec or DEFAULT_POLICIES.get(e, "mpc") for e in env_ids}
    reasons: dict[str, str] = {}
    for k, (env_id, name) in enumerate(runs, 1):
        world = world_tag(env_id)
        policy_spec_w = specs[env_id]
        if name == SCENARIOS[0]:
            policy = None  # a new world: the policy is built for its car
        _progress(f"[{k}/{len(runs)}] {world} {name} ...")
        t0 = time.perf_counter()
        runner = EpisodeRunner(policy_spec_w, name, seed, policy=policy, env_id=env_id)
        policy = runner.policy
        record, trace = runner.run(seed, trace=True)
        if name == "paper-2" and record["targets_ahead_at_merge"] == 2:
            why = yield_reason(trace, policy, runner.env.unwrapped)
            if why:
                reasons[world] = why
                _progress(f"why {world} {name} yields to both targets: {why}")
        runner.close()
        wall = time.perf_counter() - t0
        result = build_result(policy_spec_w, name, seed, [record],
                              [(runner.env_setup_s, runner.policy_setup_s)], wall, 1,
                              env_id=env_id)
        results.append(result)
        rows.append({"world": world, **summary_row(result)})
        short_rows.append(demo_row(world, result))
        traces[(env_id, name)] = (trace, runner.env.unwrapped.config, policy)
        _progress(f"[{k}/{len(runs)}] {world} {name}: success={record['success']} "
                  f"collision={record['collision']} ahead={record['targets_ahead_at_merge']} "
                  f"score={record.get('score', float('nan')):.3f} ({wall:.1f} s)")
    print(text_table(short_rows, DEMO_COLUMNS))
    for world, why in reasons.items():
        print(f"why {specs_by_world(specs)[world]} yields to both paper-2 targets on {world}: "
              f"{why}")
    written.append(write_json_atomic(out / "metrics.json",
                                     {"env_ids": list(env_ids), "seed": seed,
                                      "policies": specs, "paper_2_yield": reasons,
                                      "results": results}))
    labels = ", ".join(f"{world_tag(e)}: {specs[e]}" for e in env_ids)
    notes = "".join(f"\n{world} paper-2 yields to both targets: {why}\n"
                    for world, why in reasons.items())
    written.append(write_text_atomic(
        out / "metrics.md", f"# The paper's scenarios ({labels}; seed {seed})\n\n"
        + markdown_table(rows, TABLE_COLUMNS) + notes))
    for env_id in env_ids:
        reference = traces[(env_id, REFERENCE_SCENARIO)][0]
        label, world = specs[env_id], world_tag(env_id)
        for name in SCENARIOS:
            trace, config, _ = traces[(env_id, name)]
            figures.append((env_id, name))
            note = reasons.get(world) if name == "paper-2" else None
            written += paper_figures(trace, out, f"{file_label(label)}-{world}-{name}",
                                     load_scenario(name), config, reference=reference,
                                     label=f"{label} ({world})", note=note)
    if video:
        for env_id, name in figures:
            label, world = specs[env_id], world_tag(env_id)
            _progress(f"video {world} {name} ...")
            runner = EpisodeRunner(label, name, seed, render_mode="rgb_array",
                                   policy=traces[(env_id, name)][2], env_id=env_id)
            _, trace = runner.run(seed, trace=True, frames=True)
            runner.close()
            frames = annotate_frames(trace.frames, trace, f"{label} on {name}, {world}")
            written.append(write_video(frames, out / f"{file_label(label)}-{world}-{name}.gif"))
    return written


def specs_by_world(specs: dict[str, str]) -> dict[str, str]:
    """``{env_id: spec}`` keyed by the world's tag (``v0``, ``v2``)."""
    return {world_tag(e): s for e, s in specs.items()}


def yield_reason(trace: Any, policy: Any, env: Any) -> str | None:
    """Why a policy with the safety core's verifier did not merge between paper-2's targets:
    at the step where the first target's rear passed the ego's footprint at the stop line (the
    gap opened), the follower distance *clear* needs (merge_env.safety.capability's bisection
    on the policy's own verifier, the follower's estimate exact) against the one it had. None
    for a policy without a verifier, or if the first target never passed the line."""
    from merge_env.safety.capability import required_distance
    from merge_env.safety.route import route_point, stop_line_s
    from merge_env.traffic import T_VMEAN, T_X

    verifier = getattr(policy, "verifier", None) or getattr(policy, "_verifier", None)
    if verifier is None or not len(trace.target_states):
        return None
    veh, tr = env.config.vehicle, env.scenario.traffic
    # The largest x of the ego's footprint standing at the stop line (as the gap ranking's).
    px, _, th = route_point(float(stop_line_s(veh.half_length, veh.half_width)))
    line_front = px + abs(math.cos(th)) * veh.half_length + abs(math.sin(th)) * veh.half_width
    for k, states in enumerate(trace.target_states):
        if len(states) < 2 or states[0, T_X] - tr.half_length < line_front:
            continue
        follower = states[1]
        applied = np.asarray(trace.inputs[k - 1]) if 0 < k <= len(trace.inputs) else np.zeros(2)
        ego = np.asarray(trace.ego[k])
        speed = float(follower[T_VMEAN])
        need = required_distance(verifier, ego, applied, speed)
        has = float(ego[3] - follower[T_X])
        return (f"at t = {trace.time[k]:.1f} s clear needs the follower {need:.1f} m back "
                f"at {speed:.1f} m/s (its mean speed), it was {has:.1f} m back")
    return None
    veh = env.config.vehicle
    tr = env.scenario.traffic
    line_x = float(stop_line_s(veh.half_length, veh.half_width))  # road gamma's x at the line
    targets = np.asarray(trace.targets)  # (steps, n, >= 4): x, y, vx, vy
    ego = np.asarray(trace.ego)
    for k in range(len(ego)):
        if targets[k, 0, 0] - tr.half_length < line_x + veh.half_length:
            continue
        follower = targets[k, 1]
        applied = np.asarray(trace.inputs[k]) if len(trace.inputs) > k else np.zeros(2)
        speed = float(np.hypot(follower[2], follower[3]))
        need = required_distance(verifier, ego[k], applied, speed)
        has = float(ego[k, 3] - follower[0])
        return (f"at t = {k * env.config.dt:.1f} s clear needs the follower {need:.1f} m back "
                f"at {speed:.1f} m/s (its mean speed), it was {has:.1f} m back")
    return None
