"""Subcommands of ``merge-env`` (one module each)."""
