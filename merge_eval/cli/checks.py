"""The checks every command runs on its flags before any work starts, and the way the table
commands write their results: one owner, so the same bad flag reads the same everywhere."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from merge_eval.cli.errors import CliError

DIRECTORY_FLAGS = ("plots", "video", "out")  # flags that name a directory; the rest name files


def check_at_least(args: argparse.Namespace, **lows: int) -> None:
    """``--flag must be >= lo, got v`` for each ``flag=lo`` whose value is set and below lo
    (``check_at_least(args, workers=1, seed=0)``); flags left at None are not checked."""
    for flag, lo in lows.items():
        value = getattr(args, flag)
        if value is not None and value < lo:
            raise CliError(f"--{flag.replace('_', '-')} must be >= {lo}, got {value}")


def policy_list(args: argparse.Namespace, flag: str = "policies") -> list[str]:
    """The comma-separated policies of ``--flag``: at least one, no duplicates, each a known
    policy (merge_agents.registry.check_policy_spec), or one line naming the flag."""
    value = getattr(args, flag)
    policies = [p.strip() for p in value.split(",") if p.strip()]
    if not policies:
        raise CliError(f"--{flag}: give at least one policy, e.g. mpc,rule")
    if len(set(policies)) != len(policies):
        raise CliError(f"--{flag}: duplicate entries in {value!r}")
    return policies


def check_policy_specs(specs: list[str], flag: str) -> None:
    """Each spec names a policy that can be built here (``--flag: <why not>`` otherwise)."""
    from merge_agents.registry import check_policy_spec

    for spec in specs:
        try:
            check_policy_spec(spec)
        except (ImportError, ValueError) as exc:
            raise CliError(f"--{flag}: {exc}") from None


def check_outputs(args: argparse.Namespace, *flags: str) -> None:
    """Every output flag that is set can be written (a file, or files in a directory for
    :data:`DIRECTORY_FLAGS`): checked before the run, not after it."""
    from merge_eval.io import check_writable

    for flag in flags:
        target = getattr(args, flag, None)
        if target is not None:
            try:
                check_writable(target, directory=flag in DIRECTORY_FLAGS)
            except ValueError as exc:
                raise CliError(f"--{flag}: {exc}") from None


def write_table_results(args: argparse.Namespace, doc: dict[str, Any], table: str,
                        figure: Callable[[Path], Path] | None = None) -> None:
    """``--json`` (always), the table printed and in ``--markdown``, and ``figure(dir)`` in
    ``--plots``; each file written atomically, each named as it is written."""
    from merge_eval.io import write_json_atomic, write_text_atomic

    write_json_atomic(args.json, doc)
    print(table)
    if getattr(args, "markdown", None):
        write_text_atomic(args.markdown, table)
        print(f"wrote {args.markdown}")
    if getattr(args, "plots", None) and figure is not None:
        print(f"wrote {figure(Path(args.plots))}")
    print(f"wrote {args.json}")


def resume_arg(p: argparse.ArgumentParser) -> None:
    """``--resume``: continue an interrupted run from its episode journal (FILE.journal.jsonl)."""
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run of this command from --json FILE's "
                        "episode journal (FILE.journal.jsonl): only the missing episodes run "
                        "(docs/evaluation.md)")


@contextlib.contextmanager
def episode_journal(args: argparse.Namespace, identity: dict[str, Any]) -> Iterator[Any]:
    """The run's :class:`~merge_eval.evaluation.journal.Journal` beside ``--json``; closed (and
    kept) if the run stops, so ``--resume`` can continue it. The caller calls ``finish()``
    once the result is written."""
    from merge_eval.evaluation.journal import Journal, JournalMismatch, journal_path

    try:
        journal = Journal(journal_path(args.json), identity, bool(getattr(args, "resume", False)))
    except JournalMismatch as exc:
        raise CliError(f"--resume: {exc}" if getattr(args, "resume", False) else str(exc)
                       ) from None
    if journal.count():
        print(f"resuming: {journal.count()} episode(s) from {journal.path}", flush=True)
    try:
        yield journal
    finally:
        journal.close()
