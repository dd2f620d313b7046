"""``merge-env evaluate``, ``compare`` and ``demo``: score policies with the shared metrics.

* ``evaluate --policy P --scenario S --episodes N --seed S0 --workers W --json FILE
  [--plots DIR] [--video DIR]``
* ``compare --policies mpc,rule,... --scenario S --episodes N [--seed S0] [--workers W]
  --json FILE [--markdown FILE] [--plots DIR]``
* ``demo [--out DIR]``: the MPC on paper-1 and paper-2, its metrics table, the paper's figures
  and videos (the README's main job).

Bad input (unknown policy or scenario, missing model file, --episodes 0, ...) is one line on
stderr naming it, exit code 2. Results are written atomically at the end, so an interrupted run
leaves no partial JSON (and an older file of the same name intact).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser("evaluate",
                        help="Score one policy over seeded episodes of a scenario (JSON, "
                             "table, optional figures and video).",
                        description="Evaluate a policy; episode k uses seed S0 + k.")
    _policy_args(ev, single=True)
    ev.add_argument("--plots", metavar="DIR", help="write the paper's figures of one episode")
    ev.add_argument("--video", metavar="DIR", help="write a GIF of one episode")
    ev.add_argument("--plot-episode", type=int, default=0, metavar="K",
                    help="which episode (0-based) --plots/--video show (default 0)")
    ev.set_defaults(func=_run_evaluate)

    cmp = sub.add_parser("compare",
                         help="Score several policies on the same seeds and put them in one "
                              "table.",
                         description="Evaluate several policies on the same seeds.")
    _policy_args(cmp, single=False)
    cmp.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    cmp.add_argument("--plots", metavar="DIR",
                     help="write every policy's trajectory on the first seed, overlaid")
    cmp.set_defaults(func=_run_compare)

    demo = sub.add_parser("demo",
                          help="Reproduce the paper: the MPC on paper-1 and paper-2 with its "
                               "table, figures and videos.",
                          description="Reproduce the paper's two scenarios with the MPC.")
    demo.add_argument("--out", metavar="DIR", default="demo-out",
                      help="output directory (default ./demo-out)")
    demo.add_argument("--policy", default="mpc",
                      help="policy to demonstrate (default mpc; any evaluate --policy value)")
    demo.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    demo.add_argument("--no-video", action="store_true", help="skip the videos")
    demo.set_defaults(func=_run_demo)


def _policy_args(p: argparse.ArgumentParser, single: bool) -> None:
    if single:
        p.add_argument("--policy", required=True,
                       help="mpc, rule, idle, random, a shipped RL model (ppo, sac) or the "
                            "path of a trained RL model")
    else:
        p.add_argument("--policies", required=True,
                       help="comma-separated list, e.g. mpc,rule,models/ppo.zip")
    p.add_argument("--scenario", required=True,
                   help="paper-1, paper-2, paper-1-empty, random, or a scenario YAML")
    p.add_argument("--episodes", type=int, required=True, help="number of episodes (>= 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (default 0)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--json", required=True, metavar="FILE", help="result file (atomic)")


# --------------------------------------------------------------------------- validation


def _check_common(args: argparse.Namespace, policies: list[str]) -> str:
    """Validate before any work starts; returns the scenario's name."""
    from agents.registry import check_policy_spec
    from merge_env.config import load_scenario
    from merge_eval.errors import CliError
    from merge_eval.io import check_writable

    if args.episodes < 1:
        raise CliError(f"--episodes must be >= 1, got {args.episodes}")
    if args.workers < 1:
        raise CliError(f"--workers must be >= 1, got {args.workers}")
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    for flag in ("json", "markdown", "plots", "video"):
        target = getattr(args, flag, None)
        if target is not None:
            try:  # before the run, not after it
                check_writable(target, directory=flag in ("plots", "video"))
            except ValueError as exc:
                raise CliError(f"--{flag}: {exc}") from None
    for spec in policies:
        try:
            check_policy_spec(spec)
        except (ImportError, ValueError) as exc:
            raise CliError(f"--policy: {exc}") from None
    try:
        return load_scenario(args.scenario).name
    except ValueError as exc:
        raise CliError(f"--scenario: {exc}") from None
    except OSError as exc:
        raise CliError(f"--scenario: cannot read {args.scenario!r}: {exc}") from None


def _evaluate(spec: str, args: argparse.Namespace) -> dict[str, Any]:
    from merge_eval.errors import CliError
    from merge_eval.evaluation import evaluate

    try:
        return evaluate(spec, args.scenario, args.episodes, args.seed, args.workers)
    except (ImportError, ValueError) as exc:
        # e.g. the MPC's or RL's back end missing, or a model file that will not load
        raise CliError(f"policy {spec!r}: {exc}") from None


def _overhead_line(result: dict[str, Any]) -> str:
    t = result["timing"]["summary"]
    return (f"{result['policy']}: wall {t['wall_s']:.1f} s x {t['workers']} worker(s); policy "
            f"compute {t['policy_compute_s']:.1f} s (set-up {t['policy_setup_s']:.1f} s), env "
            f"steps {t['env_step_s']:.1f} s, harness {t['harness_s']:.2f} s; overhead beyond "
            f"the policy {100 * t['overhead_fraction']:.1f}% of wall "
            f"(evaluation machinery alone {100 * t['harness_overhead_fraction']:.1f}%)")


# --------------------------------------------------------------------------- commands


def _run_evaluate(args: argparse.Namespace) -> int:
    from merge_eval.errors import CliError
    from merge_eval.io import write_json_atomic
    from merge_eval.report import summary_row, text_table

    _check_common(args, [args.policy])
    if not 0 <= args.plot_episode < args.episodes:
        raise CliError(f"--plot-episode must be in [0, {args.episodes - 1}], "
                       f"got {args.plot_episode}")
    result = _evaluate(args.policy, args)
    write_json_atomic(args.json, result)
    print(text_table([summary_row(result)]))
    print(_overhead_line(result))
    seed = args.seed + args.plot_episode
    _artifacts(args.policy, args.scenario, seed, args.plots, args.video)
    print(f"wrote {args.json}")
    return 0


def _artifacts(spec: str, scenario: str, seed: int, plots: str | None, video: str | None
               ) -> None:
    from merge_eval.artifacts import episode_figures, episode_video

    trace = None
    if video:
        path, trace = episode_video(spec, scenario, seed, video)
        print(f"wrote {path}")
    if plots:
        for path in episode_figures(spec, scenario, seed, plots, trace=trace):
            print(f"wrote {path}")


def _run_compare(args: argparse.Namespace) -> int:
    from merge_eval.errors import CliError
    from merge_eval.io import write_json_atomic, write_text_atomic
    from merge_eval.report import markdown_table, summary_row, text_table

    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    if not policies:
        raise CliError("--policies: give at least one policy, e.g. mpc,rule")
    if len(set(policies)) != len(policies):
        raise CliError(f"--policies: duplicate entries in {args.policies!r}")
    scenario = _check_common(args, policies)
    results = [_evaluate(p, args) for p in policies]
    rows = [summary_row(r) for r in results]
    out = {"scenario": scenario, "seed": args.seed, "episodes": args.episodes,
           "policies": [r["policy"] for r in results], "results": results}
    write_json_atomic(args.json, out)
    print(text_table(rows))
    for r in results:
        print(_overhead_line(r))
    if args.markdown:
        write_text_atomic(args.markdown, f"# {scenario}: {args.episodes} episodes, seeds "
                          f"{args.seed}-{args.seed + args.episodes - 1}\n\n"
                          + markdown_table(rows))
        print(f"wrote {args.markdown}")
    if args.plots:
        from merge_eval.artifacts import overlay_figure

        print(f"wrote {overlay_figure(policies, args.scenario, args.seed, args.plots)}")
    print(f"wrote {args.json}")
    return 0


def _run_demo(args: argparse.Namespace) -> int:
    from agents.registry import check_policy_spec
    from merge_eval.demo import run_demo
    from merge_eval.errors import CliError
    from merge_eval.io import check_writable

    try:
        check_policy_spec(args.policy)
    except (ImportError, ValueError) as exc:
        raise CliError(f"--policy: {exc}") from None
    try:
        check_writable(args.out, directory=True)
    except ValueError as exc:
        raise CliError(f"--out: {exc}") from None
    t0 = time.perf_counter()
    try:
        paths = run_demo(args.policy, Path(args.out), seed=args.seed, video=not args.no_video)
    except ImportError as exc:
        raise CliError(f"policy {args.policy!r} is not available: {exc}") from None
    for p in paths:
        print(f"wrote {p}")
    print(f"demo finished in {time.perf_counter() - t0:.0f} s")
    return 0
