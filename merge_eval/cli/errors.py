"""The CLI's user-error type, in its own module so command modules need not import the CLI."""

from __future__ import annotations


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""
