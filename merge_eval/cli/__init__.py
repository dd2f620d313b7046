"""``merge-env``: the command line. Each subcommand lives in its own module, which provides
``register(subparsers)``; the modules are listed in :data:`COMMAND_MODULES`."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from merge_eval.cli.errors import CliError

__all__ = ["CliError", "build_parser", "main", "run"]

DESCRIPTION = ("The merge_env benchmark: evaluate and compare policies (MPC, rule, RL) on the "
               "right-turn scenarios, reproduce the paper, measure speed and train RL agents. "
               "Bad input exits with code 2, Ctrl-C with 130.")

COMMAND_MODULES = (
    "merge_eval.cli.commands.benchmark",
    "merge_eval.cli.commands.evaluate",
    "merge_eval.cli.commands.robustness",
    "merge_eval.cli.commands.studies",
    "merge_eval.cli.commands.sweep",
    "merge_eval.cli.commands.train",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2 (argparse's convention)
        self.exit(2, f"merge-env: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="merge-env", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from merge_env import interrupt

    # Ctrl-C must also stop numba-compiled loops (merge_env/interrupt.py).
    restore = interrupt.install()
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"merge-env: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a result file that became unwritable during the run
        print(f"merge-env: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        interrupt.clear()
        interrupt.report()
        _stop_children()
        return interrupt.EXIT_CODE
    finally:
        restore()


def _stop_children(timeout_s: float = 1.0) -> None:
    """Terminate the worker processes this run started (whatever pool started them), so that
    an interrupted run exits now instead of waiting at exit for workers that ignore SIGINT."""
    mp = sys.modules.get("multiprocessing")
    if mp is None:
        return
    children = mp.active_children()
    for child in children:
        child.terminate()
    for child in children:
        child.join(timeout_s)
        if child.is_alive():
            child.kill()


def run() -> None:
    """The ``merge-env`` script: :func:`main`, then exit. After Ctrl-C it exits at once (the
    results are written atomically or not at all), skipping an interpreter teardown that took
    over a second on a loaded machine."""
    from merge_env.interrupt import EXIT_CODE

    code = main()
    if code == EXIT_CODE:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)

