"""``merge-env paper-check`` and ``merge-env merge-window``: the studies that are one table or
one JSON document (merge_eval.studies.paper_check, merge_eval.studies.merge_window).

* ``paper-check [--config paper] [--set KEY=VALUE] [--seed 0] [--workers 2] [--quick]
  [--env ID]``: the MPC in paper-1, paper-2 and the gap sweep, one row per run; exit 1 if a
  check of docs/mpc-design.md fails.
* ``merge-window [--scenario paper-2] [--follower 1] [--comfort-accel 3] [--accel-max 2.4]
  [--decel-max 4.05] [--required-gap 2] [--racing-line D] [--json FILE]``: the earliest merge
  a comfortable car can make (docs/comfort.md), printed as JSON.

Bad input is one line naming the field, exit code 2, before any work starts.
"""

from __future__ import annotations

import argparse

from merge_eval.cli.checks import check_at_least, check_outputs
from merge_eval.cli.errors import CliError


def register(sub: argparse._SubParsersAction) -> None:
    from merge_env.registration import RIGHT_TURN_V0, RIGHT_TURN_V1, RIGHT_TURN_V2
    from merge_env.scoring import COMFORT_BOUNDS  # nuPlan's comfort box: the bound's defaults

    pc = sub.add_parser("paper-check", help="The paper's decision in one command: paper-1, "
                        "paper-2 and the gap sweep (exit 1 if a check fails).",
                        description="Run the MPC in paper-1, paper-2 and paper-1 with the "
                                    "second target moved; one row per run (docs/mpc-design.md).")
    pc.add_argument("--config", default=None, help="MPC config name or YAML (default: paper)")
    pc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config field (repeatable), e.g. --set barrier_p=3")
    pc.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    pc.add_argument("--quick", action="store_true", help="paper-1, paper-2 and two sweep points")
    pc.add_argument("--seed", type=int, default=0, help="episode seed (the targets' noise)")
    pc.add_argument("--env", default=RIGHT_TURN_V0,
                    help=f"env id (default {RIGHT_TURN_V0}, the paper's model; "
                         f"{RIGHT_TURN_V1} the saturating-tyre world, {RIGHT_TURN_V2} "
                         "the benchmark)")
    pc.set_defaults(func=_run_paper_check)

    mw = sub.add_parser("merge-window", help="The earliest merge a comfortable car can make: "
                        "a bound no controller beats (JSON).",
                        description="Fastest comfortable profile along the centre line and "
                                    "the gaps it leaves to the target behind (docs/comfort.md).")
    mw.add_argument("--scenario", default="paper-2")
    mw.add_argument("--follower", type=int, default=1,
                    help="index of the target to merge ahead of (default 1: paper-2's second)")
    mw.add_argument("--comfort-accel", type=float, default=3.0, help="alpha [m/s^2]")
    mw.add_argument("--accel-max", type=float, default=COMFORT_BOUNDS["max_lon_accel"],
                    help="[m/s^2] (default: nuPlan's max_lon_accel)")
    mw.add_argument("--decel-max", type=float, default=-COMFORT_BOUNDS["min_lon_accel"],
                    help="[m/s^2] (default: nuPlan's -min_lon_accel)")
    mw.add_argument("--required-gap", type=float, default=2.0, help="[m] bumper to bumper")
    mw.add_argument("--racing-line", type=float, default=None, metavar="D",
                    help="also search paths within |D| <= D m of the centre line")
    mw.add_argument("--json", default=None, metavar="FILE", help="also write the result here")
    mw.set_defaults(func=_run_merge_window)


def _run_paper_check(args: argparse.Namespace) -> int:
    from merge_eval.studies.paper_check import run_paper_check

    check_at_least(args, workers=1, seed=0)
    try:
        ok = run_paper_check(args.config, tuple(args.set), args.workers, args.quick, args.seed,
                             args.env)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return 0 if ok else 1


def _run_merge_window(args: argparse.Namespace) -> int:
    from merge_eval.io import json_text, write_json_atomic
    from merge_eval.studies.merge_window import merge_window_report

    check_outputs(args, "json")
    try:
        out = merge_window_report(args.scenario, args.follower, args.comfort_accel,
                                  args.accel_max, args.decel_max, args.required_gap,
                                  args.racing_line)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(json_text(out))  # inf (the gap closes) as null
    if args.json is not None:
        write_json_atomic(args.json, out)
    return 0
