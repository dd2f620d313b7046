"""Confidence intervals of the evaluation summary."""

from __future__ import annotations

import math

import pytest

from merge_eval.evaluation.stats import mean_summary, rate_summary, wilson_interval


def test_wilson_matches_reference_values() -> None:
    # Newcombe (1998), Table I: 81/263 -> (0.2553, 0.3662); 0/10 -> (0, 0.2775)
    lo, hi = wilson_interval(81, 263)
    assert lo == pytest.approx(0.2553, abs=1e-4) and hi == pytest.approx(0.3662, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.2775, abs=1e-4)


def test_rate_and_mean_summaries() -> None:
    r = rate_summary([True, False, True, True])
    assert r["rate"] == 0.75 and r["count"] == 3 and r["n"] == 4
    m = mean_summary([1.0, 2.0, 3.0, None])
    assert m["n"] == 3 and m["mean"] == 2.0
    half = 4.302652729911275 * 1.0 / math.sqrt(3)  # t_{0.975, 2} * s / sqrt(n)
    assert m["ci95"] == pytest.approx([2.0 - half, 2.0 + half])
    assert mean_summary([5.0])["ci95"] is None
    assert mean_summary([None])["mean"] is None


def test_mean_interval_uses_students_t_quantile() -> None:
    # t_{0.975, df} for df = 9, 29, 999 (scipy.stats.t.ppf; the module takes it from
    # scipy.special.stdtrit, the function t.ppf calls): the interval's half-width is t s / sqrt(n).
    for df, t975 in ((9, 2.262157162798205), (29, 2.045229642132703),
                     (999, 1.9623414611334493)):
        values = [0.0, 2.0] * ((df + 1) // 2)
        n = len(values)
        assert n == df + 1
        m = mean_summary(values)
        s = math.sqrt(sum((v - 1.0) ** 2 for v in values) / (n - 1))
        assert m["ci95"] == pytest.approx([1.0 - t975 * s / math.sqrt(n),
                                           1.0 + t975 * s / math.sqrt(n)], rel=1e-14)


def test_wilson_stays_in_unit_interval() -> None:
    for n in (1, 2, 7, 100):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
