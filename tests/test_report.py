"""The tables' number formats (merge_eval/evaluation/report.py)."""

from __future__ import annotations

from merge_eval.evaluation.report import _pct


def test_a_rate_that_is_not_a_whole_percent_keeps_its_decimal() -> None:
    # One collision in 200 episodes must not read as "0%".
    assert _pct({"rate": 1 / 200, "ci95": [0.00088, 0.0278]}) == "0.5% [0.1-2.8]"
    assert _pct({"rate": 199 / 200, "ci95": [0.9722, 0.99912]}) == "99.5% [97.2-99.9]"
    assert _pct({"rate": 1.0, "ci95": [0.9812, 1.0]}) == "100% [98-100]"
    assert _pct({"rate": 0.0, "ci95": [0.0, 0.0188]}) == "0% [0-2]"
