"""Evaluation: run seeded episodes of a policy and summarise them, in layers.

* :mod:`~merge_eval.evaluation.episode`: one episode and its record (the metrics' fields).
* :mod:`~merge_eval.evaluation.runner`: one process's env and policy, running episodes by seed.
* :mod:`~merge_eval.evaluation.backends`: where the runners run (local processes, Ray).
* :mod:`~merge_eval.evaluation.fanout`: :func:`~merge_eval.evaluation.fanout.evaluate`, many
  episodes over a backend, and the result's summary and layout.
* :mod:`~merge_eval.evaluation.stats` and :mod:`~merge_eval.evaluation.report`: intervals and
  tables.

Each imports only those listed before it (tests/test_repo.py holds the order).
"""
