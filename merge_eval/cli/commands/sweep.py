"""``merge-env sweep SWEEP.yaml [--backend local|ray] [--workers W] --json FILE
[--markdown FILE] [--plots DIR]``: an MPC design sweep and its Pareto front (docs/scaling.md).

Bad input (a missing file, an unknown sweep key or MPC field, a point whose configuration is
invalid) is one line naming it, exit code 2, before any episode runs. The JSON, table and
figure are written only when every point is done (Ctrl-C: exit 130, nothing written).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from merge_eval.cli.checks import (
    check_at_least,
    check_outputs,
    episode_journal,
    resume_arg,
    write_table_results,
)
from merge_eval.cli.commands.evaluate import backend_args, check_backend_args, open_session


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="Sweep MPC configuration fields over a grid or at random, "
                       "with a Pareto front.",
                       description="Evaluate MPC configurations on the same seeds; table and "
                                   "Pareto front of median solve time against score.")
    p.add_argument("sweep", metavar="SWEEP.yaml", help="sweep file, e.g. configs/sweeps/"
                   "mpc-horizon.yaml (or its name, mpc-horizon)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    backend_args(p)
    p.add_argument("--episodes", type=int, default=None,
                   help="override the sweep's episode count (e.g. a quick look)")
    p.add_argument("--json", required=True, metavar="FILE", help="result file (atomic)")
    p.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    p.add_argument("--plots", metavar="DIR", help="write the Pareto-front figure here")
    resume_arg(p)
    p.set_defaults(func=_run)


def _sweep_path(name: str) -> Path | None:
    from merge_env.resources import config_file

    return config_file("sweeps", name)


def _run(args: argparse.Namespace) -> int:
    import dataclasses

    from merge_env.config import load_scenario
    from merge_eval.cli.errors import CliError
    from merge_eval.evaluation.backends import WorkerLost
    from merge_eval.studies.sweep import markdown_table, pareto_figure, run_sweep
    from merge_eval.studies.sweep_spec import load_sweep

    check_at_least(args, workers=1, episodes=1)
    check_outputs(args, "json", "markdown", "plots")
    check_backend_args(args)
    path = _sweep_path(args.sweep)
    if path is None:
        raise CliError(f"sweep file not found: {args.sweep!r}")
    try:
        spec = load_sweep(path)
        load_scenario(spec.scenario)
    except ValueError as exc:
        raise CliError(f"{path}: {exc}") from None
    if args.episodes is not None:
        spec = dataclasses.replace(spec, episodes=args.episodes)
    n = len(spec.points())
    print(f"{n} points x {spec.episodes} episodes of {spec.policy} on {spec.scenario}, "
          f"backend {args.backend}, {args.workers} worker(s)")

    def report(p: dict) -> None:
        print(f"  {p['label']}: success {100 * p['success']['rate']:.0f}%, collision "
              f"{100 * p['collision']['rate']:.0f}%, solve median "
              f"{p['solve_time_ms']['median']:.1f} ms", flush=True)

    identity = {"command": "sweep", "sweep": dataclasses.asdict(
        dataclasses.replace(spec, episodes=0))}  # the episode count may grow on --resume
    with episode_journal(args, identity) as journal:
        try:
            with open_session(args) as backend:
                doc = run_sweep(spec, backend, args.workers, on_point=report, journal=journal)
                doc["backend_startup_s"] = backend.startup_s
        except WorkerLost as exc:
            raise CliError(str(exc)) from None
        doc["sweep"]["file"] = str(path)
        write_table_results(args, doc, markdown_table(doc),
                            lambda d: pareto_figure(doc, d / f"sweep-{path.stem}-pareto.png"))
        journal.finish()
    return 0
