"""``merge-env robustness --policies P1,P2,... [--conditions NAME|YAML] [--episodes N]
[--seed S0] --json FILE [--markdown FILE] [--plots DIR] [--backend local|ray] [--workers W]``:
every policy on the same seeds under each robustness condition (docs/robustness.md).

The conditions file (default ``configs/robustness/default.yaml``) and every policy are
validated before any episode runs (one line naming the field, exit code 2); the JSON, table and
heat map are written atomically when every cell is done; the finished episodes are kept in
FILE.journal.jsonl until then, and ``--resume`` continues an interrupted run from them.
"""

from __future__ import annotations

import argparse
import dataclasses

from merge_eval.cli.checks import (
    check_at_least,
    check_outputs,
    check_policy_specs,
    episode_journal,
    policy_list,
    resume_arg,
    write_table_results,
)
from merge_eval.cli.commands.evaluate import backend_args, check_backend_args, open_session


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robustness", help="Evaluate policies under perturbed conditions (wet "
                       "road, sensor noise, denser or more aggressive traffic, unseen gaps).",
                       description="Every policy on the same seeds under every condition of "
                                   "a conditions file; one table and a heat map.")
    p.add_argument("--policies", required=True,
                   help="comma-separated policies, e.g. mpc,ppo,sac,rule,idle")
    p.add_argument("--conditions", default="default", metavar="NAME|YAML",
                   help="conditions file (default: configs/robustness/default.yaml)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per cell (default: the conditions file's)")
    p.add_argument("--seed", type=int, default=None,
                   help="first seed S0 (default: the conditions file's)")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help="comma-separated subset of the file's condition names")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    backend_args(p)
    p.add_argument("--json", required=True, metavar="FILE", help="result file (atomic)")
    p.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    p.add_argument("--plots", metavar="DIR", help="write the heat map robustness.png here")
    resume_arg(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from merge_eval.cli.errors import CliError
    from merge_eval.evaluation.backends import WorkerLost
    from merge_eval.studies.robustness import (
        heatmap_figure,
        load_conditions,
        markdown_table,
        run_robustness,
    )

    check_at_least(args, workers=1, episodes=1, seed=0)
    policies = policy_list(args)
    check_policy_specs(policies, "policies")
    check_backend_args(args)
    check_outputs(args, "json", "markdown", "plots")
    try:
        spec = load_conditions(args.conditions)
    except (OSError, ValueError) as exc:
        raise CliError(f"--conditions: {exc}") from None
    if args.only:
        wanted = [n.strip() for n in args.only.split(",") if n.strip()]
        known = [c.name for c in spec.conditions]
        bad = [n for n in wanted if n not in known]
        if bad or not wanted:
            raise CliError(f"--only: unknown condition(s) {bad} (the file has {known})")
        spec = dataclasses.replace(
            spec, conditions=tuple(c for c in spec.conditions if c.name in wanted))
    if args.episodes is not None:
        spec = dataclasses.replace(spec, episodes=args.episodes)
    if args.seed is not None:
        spec = dataclasses.replace(spec, seed=args.seed)
    print(f"{len(policies)} policies x {len(spec.conditions)} conditions x {spec.episodes} "
          f"episodes on {spec.env_id}, backend {args.backend}, {args.workers} worker(s)")

    def report(c: dict) -> None:
        print(f"  {c['policy']} / {c['condition']}: score {c['score']['mean']:.3f}, success "
              f"{100 * c['success']['rate']:.0f}%, collision "
              f"{100 * c['collision']['rate']:.0f}%", flush=True)

    identity = {"command": "robustness", "policies": policies, "env": spec.env_id,
                "seed": spec.seed, "conditions": [
                    {"name": c.name, "scenario": dataclasses.asdict(c.scenario),
                     "env_config": c.env_config} for c in spec.conditions]}
    with episode_journal(args, identity) as journal:
        try:
            with open_session(args) as backend:
                doc = run_robustness(spec, policies, backend, args.workers, on_cell=report,
                                     journal=journal)
        except WorkerLost as exc:
            raise CliError(str(exc)) from None
        except (ImportError, ValueError) as exc:
            raise CliError(str(exc)) from None
        write_table_results(args, doc, markdown_table(doc),
                            lambda d: heatmap_figure(doc, d / "robustness.png"))
        journal.finish()
    return 0
