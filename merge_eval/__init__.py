"""Evaluation, benchmarks, training and the ``merge-env`` command (the top layer)."""
