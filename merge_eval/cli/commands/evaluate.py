"""``merge-env evaluate``, ``compare`` and ``demo``: score policies with the shared metrics.

* ``evaluate --policy P --scenario S --episodes N --seed S0 --workers W --json FILE
  [--backend local|ray [--address auto|HOST:PORT]] [--plots DIR] [--video DIR]``
* ``compare --policies mpc,rule,... --scenario S --episodes N [--seed S0] [--workers W]
  [--backend ...] --json FILE [--markdown FILE] [--plots DIR]``
* ``demo [--out DIR]``: the MPC on paper-1 and paper-2 on v0 and v1 (or ``--env``), one metrics
  table with a world column, the paper's figures and videos (the README's main job).

``--env ID`` picks the world: ``merge_env/RightTurn-v2`` (default of evaluate and compare), -v1 or
``-v0`` (the paper's model); the demo runs both unless given one. Result JSON records
``env_id``.

Bad input (unknown policy or scenario, missing model file, --episodes 0, ...) is one line on
stderr naming it, exit code 2. Results are written atomically at the end, so an interrupted run
leaves no partial JSON (and an older file of the same name intact). Its finished episodes are
kept in FILE.journal.jsonl, and ``--resume`` continues from them
(merge_eval.evaluation.journal).
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Iterator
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
    demo.add_argument("--policy", default=None,
                      help="policy to demonstrate on every world (any evaluate --policy value; "
                           "default: mpc:paper, the paper's NMPC, on v0 and mpc on v2)")
    demo.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    demo.add_argument("--no-video", action="store_true", help="skip the videos")
    _env_arg(demo, "both, merge_env/RightTurn-v0 (the paper's world) and -v2")
    demo.set_defaults(func=_run_demo)


def _policy_args(p: argparse.ArgumentParser, single: bool) -> None:
    if single:
        p.add_argument("--policy", required=True,
                       help="mpc, pdm, rule, idle, random, a shipped RL model (ppo, sac) or the "
                            "path of a trained RL model")
    else:
        p.add_argument("--policies", required=True,
                       help="comma-separated list, e.g. mpc,rule,models/ppo.zip")
    p.add_argument("--scenario", required=True,
                   help="paper-1, paper-2, paper-1-empty, random, or a scenario YAML")
    p.add_argument("--episodes", type=int, required=True, help="number of episodes (>= 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (default 0)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--batched", type=int, nargs="?", const=256, default=None, metavar="N",
                   help="run the episodes N at a time on the batched env (merge_env.vector; "
                        "N default 256) in this process: the same records; idle, rule and "
                        "RL models (docs/evaluation.md)")
    backend_args(p)
    p.add_argument("--json", required=True, metavar="FILE", help="result file (atomic)")
    from merge_eval.cli.checks import resume_arg

    resume_arg(p)
    _env_arg(p, "v2, the benchmark")


def _env_arg(p: argparse.ArgumentParser, default: str) -> None:
    from merge_env.registration import RIGHT_TURN_V0, RIGHT_TURN_V1, RIGHT_TURN_V2

    p.add_argument("--env", metavar="ID", default=None,
                   help=f"env id: {RIGHT_TURN_V0} (the paper's model), {RIGHT_TURN_V1} (the "
                        f"physically honest world at the paper's 35 m) or {RIGHT_TURN_V2} "
                        f"(v1 with a 150 m sight line); default {default}")


def _env_id(args: argparse.Namespace, default: str | None = None) -> str:
    """The validated ``--env`` (its default is the registration's DEFAULT_ENV_ID)."""
    from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS
    from merge_eval.cli.errors import CliError

    env_id = args.env or default or DEFAULT_ENV_ID
    if env_id not in ENV_IDS:
        raise CliError(f"--env must be one of {list(ENV_IDS)}, got {env_id!r}")
    return env_id


def backend_args(p: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--address``, shared by every command that runs episodes."""
    p.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="where episodes run: local processes (default) or Ray (docs/scaling.md)")
    p.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                   help="join this Ray cluster (--backend ray; default: start a local one)")


def check_backend_args(args: argparse.Namespace) -> None:
    """One line naming the problem (and the extra to install), before any work starts."""
    from merge_eval.cli.errors import CliError
    from merge_eval.evaluation.backends import BackendUnavailable, check_backend

    try:
        check_backend(args.backend, args.address)
    except BackendUnavailable as exc:
        raise CliError(f"--backend ray: {exc}") from None
    except ValueError as exc:
        raise CliError(f"--address: {exc}") from None


# --------------------------------------------------------------------------- validation


def _check_common(args: argparse.Namespace, policies: list[str]) -> str:
    """Validate before any work starts; returns the scenario's name."""
    from merge_env.config import load_scenario
    from merge_eval.cli.checks import check_at_least, check_outputs, check_policy_specs
    from merge_eval.cli.errors import CliError

    check_at_least(args, episodes=1, workers=1, seed=0, batched=1)
    if args.batched is not None:
        from merge_eval.evaluation.batched import check_batched_spec

        if args.workers != 1 or args.backend != "local":
            raise CliError("--batched runs in this process (numba threads): leave out "
                           "--workers and --backend")
        for spec in policies:
            try:
                check_batched_spec(spec)
            except ValueError as exc:
                raise CliError(f"--batched: {exc}") from None
    check_backend_args(args)
    args.env = _env_id(args)
    check_outputs(args, "json", "markdown", "plots", "video")
    check_policy_specs(policies, "policy")
    try:
        return load_scenario(args.scenario).name
    except ValueError as exc:
        raise CliError(f"--scenario: {exc}") from None
    except OSError as exc:
        raise CliError(f"--scenario: cannot read {args.scenario!r}: {exc}") from None


def _identity(command: str, policies: list[str], args: argparse.Namespace) -> dict[str, Any]:
    """What a resumed run must share with the interrupted one (not the episode count)."""
    import dataclasses

    from merge_env.config import load_scenario

    return {"command": command, "policies": policies, "env": args.env, "seed": args.seed,
            "scenario": dataclasses.asdict(load_scenario(args.scenario))}


def _evaluate(spec: str, args: argparse.Namespace, backend: Any, journal: Any = None
              ) -> dict[str, Any]:
    from merge_eval.cli.errors import CliError
    from merge_eval.evaluation.backends import WorkerLost
    from merge_eval.evaluation.fanout import evaluate, evaluate_batched

    try:
        if getattr(args, "batched", None) is not None:
            return evaluate_batched(spec, args.scenario, args.episodes, args.seed,
                                    args.batched, env_id=args.env, journal=journal, cell=spec)
        return evaluate(spec, args.scenario, args.episodes, args.seed, args.workers,
                        backend=backend, env_id=args.env, journal=journal, cell=spec)
    except WorkerLost as exc:
        raise CliError(str(exc)) from None
    except (ImportError, ValueError) as exc:
        # e.g. the MPC's or RL's back end missing, or a model file that will not load
        raise CliError(f"policy {spec!r}: {exc}") from None


@contextlib.contextmanager
def open_session(args: argparse.Namespace) -> Iterator[Any]:
    """The backend session of ``--backend``/``--address`` (a Ray instance lives as long as it);
    record its start-up with :func:`charge_startup`. A cluster that cannot be joined is one
    line, exit 2."""
    from merge_eval.cli.errors import CliError
    from merge_eval.evaluation.backends import BackendUnavailable, open_backend

    backend = open_backend(args.backend, args.address, args.workers)
    try:
        backend.__enter__()
    except BackendUnavailable as exc:
        raise CliError(f"--address: {exc}") from None
    try:
        yield backend
    finally:
        backend.__exit__(None, None, None)


def charge_startup(result: dict[str, Any], backend: Any) -> None:
    """The session's own start-up (Ray's), paid once, goes into the first result it ran."""
    result["timing"]["summary"]["backend_startup_s"] = backend.startup_s


def _overhead_line(result: dict[str, Any]) -> str:
    t = result["timing"]["summary"]
    return (f"{result['policy']}: wall {t['wall_s']:.1f} s x {t['workers']} worker(s); policy "
            f"compute {t['policy_compute_s']:.1f} s (set-up {t['policy_setup_s']:.1f} s), env "
            f"steps {t['env_step_s']:.1f} s, harness {t['harness_s']:.2f} s; overhead beyond "
            f"the policy {100 * t['overhead_fraction']:.1f}% of wall "
            f"(evaluation machinery alone {100 * t['harness_overhead_fraction']:.1f}%)")


# --------------------------------------------------------------------------- commands


def _run_evaluate(args: argparse.Namespace) -> int:
    from merge_eval.cli.checks import episode_journal
    from merge_eval.cli.errors import CliError
    from merge_eval.evaluation.report import summary_row, text_table
    from merge_eval.io import write_json_atomic

    _check_common(args, [args.policy])
    if not 0 <= args.plot_episode < args.episodes:
        raise CliError(f"--plot-episode must be in [0, {args.episodes - 1}], "
                       f"got {args.plot_episode}")
    with episode_journal(args, _identity("evaluate", [args.policy], args)) as journal:
        with open_session(args) as backend:
            result = _evaluate(args.policy, args, backend, journal)
            charge_startup(result, backend)
        write_json_atomic(args.json, result)
        journal.finish()
    print(text_table([summary_row(result)]))
    print(_overhead_line(result))
    seed = args.seed + args.plot_episode
    _artifacts(args.policy, args.scenario, seed, args.plots, args.video, args.env)
    print(f"wrote {args.json}")
    return 0


def _artifacts(spec: str, scenario: str, seed: int, plots: str | None, video: str | None,
               env_id: str) -> None:
    from merge_eval.media.artifacts import episode_figures, episode_video

    trace = None
    if video:
        path, trace = episode_video(spec, scenario, seed, video, env_id=env_id)
        print(f"wrote {path}")
    if plots:
        for path in episode_figures(spec, scenario, seed, plots, trace=trace, env_id=env_id):
            print(f"wrote {path}")


def _run_compare(args: argparse.Namespace) -> int:
    from merge_eval.cli.checks import episode_journal, policy_list
    from merge_eval.evaluation.report import markdown_table, table_rows, text_table
    from merge_eval.io import write_json_atomic, write_text_atomic

    policies = policy_list(args)
    scenario = _check_common(args, policies)
    with episode_journal(args, _identity("compare", policies, args)) as journal:
        with open_session(args) as backend:  # one Ray instance for every policy
            results = [_evaluate(p, args, backend, journal) for p in policies]
            charge_startup(results[0], backend)
        rows = table_rows(results)
        out = {"env_id": args.env, "scenario": scenario, "seed": args.seed,
               "episodes": args.episodes, "policies": [r["policy"] for r in results],
               "results": results}
        write_json_atomic(args.json, out)
        journal.finish()
    print(text_table(rows))
    for r in results:
        print(_overhead_line(r))
    if args.markdown:
        write_text_atomic(args.markdown, f"# {scenario}: {args.episodes} episodes, seeds "
                          f"{args.seed}-{args.seed + args.episodes - 1}\n\n"
                          + markdown_table(rows))
        print(f"wrote {args.markdown}")
    if args.plots:
        from merge_eval.media.artifacts import overlay_figure

        print(f"wrote {overlay_figure(policies, args.scenario, args.seed, args.plots, args.env)}")
    print(f"wrote {args.json}")
    return 0


def _run_demo(args: argparse.Namespace) -> int:
    from merge_eval.cli.checks import check_outputs, check_policy_specs
    from merge_eval.cli.errors import CliError
    from merge_eval.studies.demo import run_demo

    if args.policy is not None:
        check_policy_specs([args.policy], "policy")
    check_outputs(args, "out")

    from merge_eval.studies.demo import WORLDS

    env_ids = WORLDS if args.env is None else (_env_id(args, WORLDS[0]),)
    t0 = time.perf_counter()
    try:
        paths = run_demo(args.policy, Path(args.out), seed=args.seed, video=not args.no_video,
                         env_ids=env_ids)
    except ImportError as exc:
        raise CliError(f"policy {args.policy!r} is not available: {exc}") from None
    for p in paths:
        print(f"wrote {p}")
    print(f"demo finished in {time.perf_counter() - t0:.0f} s")
    return 0
