"""``merge-env demo``: the paper's two scenarios end to end (docs/model.md §7), on the paper's
world (RightTurn-v0) and on the benchmark's, RightTurn-v2.

Per world, runs the policy (the MPC by default) on ``paper-1`` and ``paper-2`` and, for the
speed comparison of Figs 7a/9a, on ``paper-1-empty``; prints one metrics table with a column
for the world; writes ``metrics.json``/``metrics.md``, the paper's figures for both scenarios
and a GIF of each, named ``POLICY-WORLD-SCENARIO-*`` (no ``:`` in file names). The policy is
built once per world (each world has its own car, which the MPC predicts with) and shared by
that world's runs. Progress goes to stdout as each run starts and ends.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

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
TABLE_COLUMNS = ("world", *COLUMNS)  # metrics.md: every column
# The terminal table: one episode per row, so single values (no intervals), within 100 columns.
DEMO_COLUMNS = ("world", "scenario", "success", "collision", "ahead", "min_eta", "score",
                "comfort", "goal_s", "final_v", "solve_ms")


def demo_row(world: str, result: dict[str, Any]) -> dict[str, str]:
    """The terminal table's row of one single-episode result."""
    (e,) = result["episodes"]

    def num(value: Any, fmt: str) -> str:
        return "-" if value is None else f"{value:{fmt}}"

    return {
        "world": world, "scenario": result["scenario"],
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


def run_demo(policy_spec: str, out: Path, seed: int = 0, video: bool = True,
             env_ids: tuple[str, ...] = WORLDS) -> list[Path]:
    """Everything the README shows, on each world of ``env_ids`` (default v0, the paper's,
    and v1); returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    results: list[dict[str, Any]] = []
    rows: list[dict[str, str]] = []
    short_rows: list[dict[str, str]] = []
    runs = [(env_id, name) for env_id in env_ids for name in (*SCENARIOS, REFERENCE_SCENARIO)]
    figures = []
    policy = None
    traces: dict[tuple[str, str], Any] = {}
    for k, (env_id, name) in enumerate(runs, 1):
        world = world_tag(env_id)
        if name == SCENARIOS[0]:
            policy = None  # a new world: the policy is built for its car
        _progress(f"[{k}/{len(runs)}] {world} {name} ...")
        t0 = time.perf_counter()
        runner = EpisodeRunner(policy_spec, name, seed, policy=policy, env_id=env_id)
        policy = runner.policy
        record, trace = runner.run(seed, trace=True)
        runner.close()
        wall = time.perf_counter() - t0
        result = build_result(policy_spec, name, seed, [record],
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
    written.append(write_json_atomic(out / "metrics.json",
                                     {"env_ids": list(env_ids), "seed": seed,
                                      "results": results}))
    label = results[0]["policy"]
    written.append(write_text_atomic(
        out / "metrics.md", f"# {label} on the paper's scenarios (seed {seed})\n\n"
        + markdown_table(rows, TABLE_COLUMNS)))
    stem = file_label(label)
    for env_id in env_ids:
        reference = traces[(env_id, REFERENCE_SCENARIO)][0]
        for name in SCENARIOS:
            trace, config, _ = traces[(env_id, name)]
            figures.append((env_id, name))
            written += paper_figures(trace, out, f"{stem}-{world_tag(env_id)}-{name}",
                                     load_scenario(name), config, reference=reference,
                                     label=f"{label} ({world_tag(env_id)})")
    if video:
        for env_id, name in figures:
            _progress(f"video {world_tag(env_id)} {name} ...")
            runner = EpisodeRunner(policy_spec, name, seed, render_mode="rgb_array",
                                   policy=traces[(env_id, name)][2], env_id=env_id)
            _, trace = runner.run(seed, trace=True, frames=True)
            runner.close()
            frames = annotate_frames(trace.frames, trace,
                                     f"{label} on {name}, {world_tag(env_id)}")
            written.append(write_video(frames, out / f"{stem}-{world_tag(env_id)}-{name}.gif"))
    return written
