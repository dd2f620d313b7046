"""``python -m merge_eval.cli``: the ``merge-env`` script."""

from merge_eval.cli import run

run()
