"""``merge-env train``: train PPO / SAC / TD3 (RightTurn-v2 by default; ``python train.py``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from merge_eval.cli.checks import check_at_least


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="Train an RL agent (PPO, SAC, TD3) from configs/rl/NAME.yaml; "
                 "needs the [rl] extra.",
        description="Train PPO/SAC/TD3 with stable-baselines3 on the same env, observation and "
                    "action as the MPC (docs/rl-training.md).")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--config", "--algo", dest="config", metavar="NAME|YAML",
                     help="configs/rl/NAME.yaml (ppo, sac) or a YAML file")
    src.add_argument("--resume", metavar="DIR",
                     help="continue the run in DIR from its newest checkpoint (step count, "
                          "normalisation and replay buffer carried on)")
    p.add_argument("--run-dir", metavar="DIR",
                   help="output directory (default runs/<algo>-<seed>-<UTC time>)")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--n-timesteps", type=int, help="override the total env steps")
    p.add_argument("--n-envs", type=int, help="override the number of parallel envs")
    p.add_argument("--vec-env", "--vec", dest="vec_env", choices=("dummy", "subproc", "batched"),
                   help="override the vec env class (batched: merge_env.vector, all envs in "
                        "one compiled call; without traffic_mix and shield)")
    p.add_argument("--max-minutes", type=float,
                   help="stop this session cleanly (with a checkpoint) after this wall time")
    p.add_argument("--export", metavar="ZIP",
                   help="afterwards copy the best (or --export-which) model to ZIP with its "
                        "normalisation and config (e.g. models/ppo.zip)")
    p.add_argument("--export-which", choices=("best", "final", "validate"), default="best",
                   help="validate: the better of best/ and final/ on 200 validation seeds "
                        "(200000..200199, neither the callback's nor the 0..199 suite)")
    p.add_argument("--export-only", action="store_true",
                   help="with --resume DIR --export ZIP: export without training further")
    p.add_argument("--quiet", action="store_true", help="log to RUN/train.log only")
    p.add_argument("--benchmark", type=int, metavar="STEPS",
                   help="instead of a run: measure training steps/s of the config with "
                        "DummyVecEnv and SubprocVecEnv over STEPS env steps (JSON on stdout)")
    p.add_argument("--json", metavar="FILE", help="with --benchmark: also write the JSON here")
    p.add_argument("--shield", action="store_true",
                   help="train (or --benchmark) with the fail-safe shield wrapper in the loop "
                        "(the config's shield: section, enabled)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from merge_agents.rl import MissingExtraError, require_rl_extra
    from merge_eval.cli.errors import CliError

    try:
        require_rl_extra("training")
    except MissingExtraError as exc:
        raise CliError(str(exc)) from None
    from merge_eval.training import export_policy, load_train_config, train

    if args.config is None and args.resume is None:
        raise CliError("one of --config NAME|YAML or --resume DIR is required")
    check_at_least(args, seed=0, n_timesteps=1, n_envs=1)
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise CliError(f"--max-minutes must be > 0, got {args.max_minutes}")
    if args.benchmark is not None:
        return _benchmark(args)
    try:
        if args.resume:
            for flag in ("seed", "n_envs", "vec_env"):
                if getattr(args, flag) is not None:
                    raise CliError(f"--{flag.replace('_', '-')} cannot change on --resume "
                                   "(the run keeps its own config.yaml)")
            if args.run_dir is not None:
                raise CliError("--run-dir cannot be combined with --resume DIR")
            run_dir = Path(args.resume)
            if not run_dir.is_dir():
                raise CliError(f"--resume: no such run directory {str(run_dir)!r}")
            cfg = None
        else:
            cfg = load_train_config(args.config)
            changes = {k: getattr(args, k) for k in ("seed", "n_timesteps", "n_envs", "vec_env")
                       if getattr(args, k) is not None}
            if changes:
                from merge_eval.training import config_to_dict, train_config_from_dict

                data = config_to_dict(cfg)
                data.update(changes)
                cfg = train_config_from_dict(data, "command line")
            if args.shield:
                cfg = _with_shield(cfg)
            run_dir = Path(args.run_dir or Path("runs") / (
                f"{cfg.algo}-s{cfg.seed}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}"))
        if args.export_only:
            if not (args.resume and args.export):
                raise CliError("--export-only needs --resume DIR and --export ZIP")
            dest = export_policy(run_dir, args.export, args.export_which)
            print(f"exported {dest}")
            return 0
        summary = train(cfg, run_dir, resume=bool(args.resume), n_timesteps=args.n_timesteps,
                        max_minutes=args.max_minutes, argv=list(sys.argv), quiet=args.quiet)
        print(f"run {run_dir}: step {summary['num_timesteps']}/{summary['n_timesteps']} "
              f"steps_per_s {summary['steps_per_s']}")
        if args.export:
            dest = export_policy(run_dir, args.export, args.export_which)
            print(f"exported {dest}")
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    import json

    from merge_eval.cli.errors import CliError
    from merge_eval.io import write_json_atomic
    from merge_eval.training import (
        benchmark_throughput,
        config_to_dict,
        load_train_config,
        train_config_from_dict,
    )

    if args.benchmark < 1000:
        raise CliError(f"--benchmark must be >= 1000 steps, got {args.benchmark}")
    if args.config is None:
        raise CliError("--benchmark needs --config NAME|YAML")
    try:
        cfg = load_train_config(args.config)
        changes = {k: getattr(args, k) for k in ("n_envs", "vec_env")
                   if getattr(args, k) is not None}
        if changes:
            data = config_to_dict(cfg)
            data.update(changes)
            cfg = train_config_from_dict(data, "command line")
        if args.shield:
            cfg = _with_shield(cfg)
        kinds = (args.vec_env,) if args.vec_env else ("dummy", "subproc")
        result = benchmark_throughput(cfg, args.benchmark, kinds)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(json.dumps(result, indent=2))
    if args.json:
        write_json_atomic(args.json, result)
    return 0


def _with_shield(cfg):  # noqa: ANN001, ANN202  (TrainConfig; the import stays lazy)
    """``cfg`` with the shield wrapper enabled (the --shield flag)."""
    import dataclasses

    return cfg.replace(shield=dataclasses.replace(cfg.shield, enabled=True))
