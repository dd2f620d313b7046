"""``merge-env demo``: the paper's two scenarios end to end (docs/model.md §7).

Runs the policy (the MPC by default) on ``paper-1`` and ``paper-2`` and, for the speed
comparison of Figs 7a/9a, on ``paper-1-empty``; prints the metrics table; writes
``metrics.json``/``metrics.md``, the paper's figures for both scenarios and a GIF of each.
The policy is built once and shared by every run (its set-up is counted once).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from merge_env.config import load_scenario
from merge_env.registration import RIGHT_TURN_V0
from merge_eval.artifacts import REFERENCE_SCENARIO
from merge_eval.evaluation import EpisodeRunner, build_result
from merge_eval.io import write_json_atomic, write_text_atomic
from merge_eval.plots import paper_figures
from merge_eval.report import markdown_table, summary_row, text_table
from merge_eval.video import write_video

SCENARIOS = ("paper-1", "paper-2")


def run_demo(policy_spec: str, out: Path, seed: int = 0, video: bool = True,
             env_id: str = RIGHT_TURN_V0) -> list[Path]:
    """Everything the README shows, on world ``env_id`` (default the paper's, v0); returns the
    files written."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    results: list[dict[str, Any]] = []
    traces = {}
    policy = None
    for name in (*SCENARIOS, REFERENCE_SCENARIO):
        t0 = time.perf_counter()
        runner = EpisodeRunner(policy_spec, name, seed, policy=policy, env_id=env_id)
        policy = runner.policy
        record, trace = runner.run(seed, trace=True)
        runner.close()
        wall = time.perf_counter() - t0
        results.append(build_result(policy_spec, name, seed, [record],
                                    [(runner.env_setup_s, runner.policy_setup_s)], wall, 1,
                                    env_id=env_id))
        traces[name] = (trace, runner.env.unwrapped.config)
    rows = [summary_row(r) for r in results]
    print(text_table(rows))
    written.append(write_json_atomic(out / "metrics.json",
                                     {"env_id": env_id, "seed": seed, "results": results}))
    written.append(write_text_atomic(
        out / "metrics.md", f"# {results[0]['policy']} on the paper's scenarios (seed {seed})\n\n"
        + markdown_table(rows)))
    reference = traces[REFERENCE_SCENARIO][0]
    label = results[0]["policy"]
    for name in SCENARIOS:
        trace, config = traces[name]
        written += paper_figures(trace, out, f"{label}-{name}", load_scenario(name), config,
                                 reference=reference, label=label)
    if video:
        for name in SCENARIOS:
            runner = EpisodeRunner(policy_spec, name, seed, render_mode="rgb_array",
                                   policy=policy, env_id=env_id)
            _, trace = runner.run(seed, trace=True, frames=True)
            runner.close()
            written.append(write_video(trace.frames, out / f"{label}-{name}.gif"))
    return written
