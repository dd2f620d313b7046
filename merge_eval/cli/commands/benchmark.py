"""``merge-env benchmark {env,mpc,failsafe,pdm,backends} --json FILE``: speed figures as JSON."""

from __future__ import annotations

import argparse

from merge_eval.cli.checks import check_at_least, check_outputs
from merge_eval.io import json_text, write_json_atomic


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("benchmark",
                       help="Measure the env's or the MPC's speed and print the figures as JSON.")
    which = p.add_subparsers(dest="which", required=True, parser_class=type(p))
    env = which.add_parser("env", help="env steps/s (--id) vs highway-env intersection-v0")
    env.add_argument("--json", metavar="FILE", help="write the figures here (atomically)")
    env.add_argument("--steps", type=int, default=20000, help="env steps to time (default 20000)")
    env.add_argument("--seed", type=int, default=0)
    env.add_argument("--id", default=None, metavar="ID",
                     help="env id to time: merge_env/RightTurn-v2 (default), -v1 or -v0")
    env.add_argument("--batched", default=None, metavar="N[,N...]",
                     help="also time the batched env (merge_env.vector) with N worlds, at each "
                          "N given; the best N is reported (docs/benchmarks.md)")
    env.add_argument("--batched-steps", type=int, default=200_000, metavar="STEPS",
                     help="env steps (summed over the worlds) per batched timing; the best "
                          "of 5 timings is reported (default 200000)")
    env.add_argument("--threads", type=int, default=None,
                     help="numba threads of the batched env (default: one per core)")
    env.add_argument("--no-highway", action="store_true", help="leave out highway-env")
    env.set_defaults(func=_run_env)
    mpc = which.add_parser("mpc", help="closed-loop MPC solve times on paper-1 and paper-2")
    mpc.add_argument("--json", metavar="FILE", help="write the figures here (atomically)")
    mpc.add_argument("--config", default=None,
                     help="MPC config name or YAML (default: the default MPC, "
                          "configs/mpc/safe.yaml, on v2; a config without the decision layer "
                          "runs on v0)")
    mpc.add_argument("--solvers", default=None, metavar="A,B",
                     help="solvers to replay the same closed-loop problems with, side by side "
                          "(default: the configured one and bfgs; choices: "
                          "newton, bfgs, scipy-lbfgsb, scipy-slsqp)")
    mpc.add_argument("--no-failsafe", action="store_true",
                     help="leave out the fail-safe verifier's per-call times (its 'failsafe' "
                          "entry, as `benchmark failsafe` measures them)")
    mpc.set_defaults(func=_run_mpc)
    fs = which.add_parser("failsafe", help="the fail-safe verifier's and the tracker's time "
                          "per call on RightTurn `random` states (docs/failsafe.md)")
    fs.add_argument("--json", metavar="FILE", help="write the figures here (atomically)")
    fs.add_argument("--version", type=int, default=2, choices=(0, 1, 2), help="env version")
    fs.add_argument("--episodes", type=int, default=5, help="random seeds 0..N-1 (default 5)")
    fs.add_argument("--repeats", type=int, default=5, help="timed calls per state (default 5)")
    fs.set_defaults(func=_run_failsafe)
    pdm = which.add_parser("pdm", help="the pdm planner's time per step, and the MPC's on the "
                           "same episodes of the default world (paper-1, paper-2, random seeds)")
    pdm.add_argument("--json", metavar="FILE", help="write the figures here (atomically)")
    pdm.add_argument("--episodes", type=int, default=5, help="random seeds 0..N-1 (default 5)")
    pdm.add_argument("--no-mpc", action="store_true", help="time pdm alone")
    pdm.set_defaults(func=_run_pdm)
    be = which.add_parser("backends", help="episodes/s of --backend ray vs local, start-up "
                          "included, and the start-up cost (docs/scaling.md)")
    be.add_argument("--json", metavar="FILE", help="write the figures here (atomically)")
    be.add_argument("--policy", default="mpc", help="policy (default mpc)")
    be.add_argument("--scenario", default="random", help="scenario (default random)")
    be.add_argument("--episodes", type=int, default=200, help="episodes (default 200)")
    be.add_argument("--workers", type=int, default=2, help="workers of both runs (default 2)")
    be.add_argument("--repeats", type=int, default=1,
                    help="interleaved local/ray pairs; the ratio is of the mean walls "
                         "(default 1)")
    be.set_defaults(func=_run_backends)


def _check_json(args: argparse.Namespace) -> None:
    check_outputs(args, "json")  # before the benchmark runs


def _emit(result: dict, path: str | None) -> int:
    print(json_text(result))
    if path:
        write_json_atomic(path, result)
    return 0


def _run_env(args: argparse.Namespace) -> int:
    from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS
    from merge_eval.bench.env import run_env_benchmark
    from merge_eval.cli.errors import CliError

    if args.steps < 100:
        raise CliError(f"--steps must be >= 100, got {args.steps}")
    _check_json(args)
    env_id = args.id or DEFAULT_ENV_ID
    if env_id not in ENV_IDS:
        raise CliError(f"--id must be one of {list(ENV_IDS)}, got {env_id!r}")
    sizes = None
    if args.batched is not None:
        try:
            sizes = [int(v) for v in args.batched.split(",") if v.strip()]
        except ValueError:
            sizes = []
        if not sizes or min(sizes) < 1:
            raise CliError(f"--batched must be a comma-separated list of integers >= 1, got "
                           f"{args.batched!r}")
        check_at_least(args, batched_steps=1000, threads=1)
    return _emit(run_env_benchmark(steps=args.steps, seed=args.seed, env_id=env_id,
                                   batched=sizes, batched_steps=args.batched_steps,
                                   threads=args.threads, highway=not args.no_highway),
                 args.json)


def _run_mpc(args: argparse.Namespace) -> int:
    from merge_agents.mpc.config import SOLVER_NAMES
    from merge_eval.bench.mpc import run_mpc_benchmark
    from merge_eval.cli.errors import CliError

    _check_json(args)
    solvers = None
    if args.solvers is not None:
        solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
        bad = [s for s in solvers if s not in SOLVER_NAMES]
        if bad or not solvers:
            raise CliError(f"--solvers must be a comma-separated list of {list(SOLVER_NAMES)}, "
                           f"got {args.solvers!r}")
    result = run_mpc_benchmark(config=args.config, solvers=solvers)
    if not args.no_failsafe:
        from merge_eval.bench.failsafe import run_failsafe_benchmark

        result["failsafe"] = run_failsafe_benchmark(1, 3, 3)
    return _emit(result, args.json)


def _run_failsafe(args: argparse.Namespace) -> int:
    from merge_eval.bench.failsafe import run_failsafe_benchmark

    check_at_least(args, episodes=1, repeats=1)
    _check_json(args)
    return _emit(run_failsafe_benchmark(args.version, args.episodes, args.repeats), args.json)


def _run_pdm(args: argparse.Namespace) -> int:
    from merge_eval.bench.pdm import run_pdm_benchmark

    check_at_least(args, episodes=0)
    _check_json(args)
    return _emit(run_pdm_benchmark(args.episodes, with_mpc=not args.no_mpc), args.json)


def _run_backends(args: argparse.Namespace) -> int:
    from merge_eval.bench.backends import run_backend_benchmark
    from merge_eval.cli.errors import CliError
    from merge_eval.evaluation.backends import BackendUnavailable, check_backend

    check_at_least(args, episodes=1, workers=1, repeats=1)
    try:
        check_backend("ray")
    except BackendUnavailable as exc:
        raise CliError(f"benchmark backends: {exc}") from None
    return _emit(run_backend_benchmark(args.policy, args.scenario, args.episodes,
                                       args.workers, repeats=args.repeats), args.json)
