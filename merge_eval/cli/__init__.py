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


# merge_env.interrupt.EXIT_CODE (128 + SIGINT), also needed before that module is imported;
# tests/test_interrupt.py holds the two equal.
EXIT_INTERRUPTED = 130


def _interrupted() -> int:
    """One line on stderr for a Ctrl-C, and the exit code. The line is merge_env.interrupt's
    (printed once per process); before that module is imported (its import is most of the
    start-up: numba, gymnasium, the simulator) the same line is written here."""
    interrupt = sys.modules.get("merge_env.interrupt")
    if interrupt is not None and hasattr(interrupt, "report"):
        interrupt.report()
    else:
        sys.stderr.write("merge-env: interrupted\n")
        sys.stderr.flush()
    return EXIT_INTERRUPTED


def main(argv: list[str] | None = None) -> int:
    try:
        from merge_env import interrupt
    except KeyboardInterrupt:  # during start-up's imports, before the handler below exists
        return _interrupted()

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
        _stop_children()
        return _interrupted()
    finally:
        restore()


def _stop_children(timeout_s: float = 1.0) -> None:
    """Terminate the worker processes this run started (whatever pool started them), and the
    forkserver they come from, so that an interrupted run exits now instead of waiting at exit
    for workers that ignore SIGINT."""
    mp = sys.modules.get("multiprocessing")
    if mp is None:
        return
    from merge_env.interrupt import kill_forkserver

    kill_forkserver()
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
    over a second on a loaded machine. A Ctrl-C outside :func:`main`'s handler (the first
    imports, or on the way out) is the same one line and exit code, never a traceback."""
    try:
        code = main()
    except KeyboardInterrupt:
        code = _interrupted()
    if code == EXIT_INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)

