"""``merge-env``: the command line. Each subcommand lives in its own module, which provides
``register(subparsers)``; the modules are listed in :data:`COMMAND_MODULES`."""

from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = (
    "merge_eval.commands.benchmark",
    "merge_eval.commands.evaluate",
    "merge_eval.commands.sweep",
    "merge_eval.commands.train",
)


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2 (argparse's convention)
        self.exit(2, f"merge-env: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="merge-env", description=__doc__.splitlines()[0])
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
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"merge-env: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("merge-env: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # Run as `python -m merge_eval.cli`, this module is __main__, while the commands raise
    # merge_eval.cli.CliError: use that module's main so its except clauses match.
    from merge_eval.cli import main as _main

    sys.exit(_main())
