"""``merge-env benchmark {env,mpc} --json FILE``: speed figures as JSON."""

from __future__ import annotations

import argparse
import json

from merge_eval.io import write_json_atomic


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("benchmark",
                       help="Measure the env's or the MPC's speed and print the figures as JSON.")
    which = p.add_subparsers(dest="which", required=True, parser_class=type(p))
    env = which.add_parser("env", help="env steps/s vs highway-env intersection-v0")
    env.add_argument("--json", metavar="FILE", help="write the figures here (atomically)")
    env.add_argument("--steps", type=int, default=20000, help="env steps to time (default 20000)")
    env.add_argument("--seed", type=int, default=0)
    env.set_defaults(func=_run_env)
    mpc = which.add_parser("mpc", help="closed-loop MPC solve times on paper-1 and paper-2")
    mpc.add_argument("--json", metavar="FILE", help="write the figures here (atomically)")
    mpc.add_argument("--config", default=None,
                     help="MPC config YAML (default configs/mpc/paper.yaml)")
    mpc.set_defaults(func=_run_mpc)


def _check_json(args: argparse.Namespace) -> None:
    from merge_eval.errors import CliError
    from merge_eval.io import check_writable

    if args.json:
        try:  # before the benchmark runs
            check_writable(args.json)
        except ValueError as exc:
            raise CliError(f"--json: {exc}") from None


def _emit(result: dict, path: str | None) -> int:
    print(json.dumps(result, indent=2))
    if path:
        write_json_atomic(path, result)
    return 0


def _run_env(args: argparse.Namespace) -> int:
    from merge_eval.bench_env import run_env_benchmark
    from merge_eval.errors import CliError

    if args.steps < 100:
        raise CliError(f"--steps must be >= 100, got {args.steps}")
    _check_json(args)
    return _emit(run_env_benchmark(steps=args.steps, seed=args.seed), args.json)


def _run_mpc(args: argparse.Namespace) -> int:
    from merge_eval.bench_mpc import run_mpc_benchmark

    _check_json(args)

    return _emit(run_mpc_benchmark(config=args.config), args.json)
