"""Confidence intervals for the evaluation summary (docs/evaluation.md).

* Rates (success, collision, ...): the Wilson score interval. Unlike the normal ("Wald")
  interval it stays inside [0, 1] and does not collapse to a point at 0 or n successes, which
  is exactly where a benchmark's collision rate sits.
* Means: Student's t interval, mean +- t_{0.975, n-1} s / sqrt(n). With one value there is no
  spread estimate and the interval is reported as ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.special import stdtrit  # t.ppf's own function; scipy.stats: see mean_summary

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion k / n (n >= 1)."""
    if n <= 0:
        raise ValueError("wilson_interval needs n >= 1")
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # The bounds are exactly 0 at k = 0 and 1 at k = n; rounding would leave 1e-17 there.
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def rate_summary(flags: Sequence[bool]) -> dict[str, object]:
    n = len(flags)
    k = int(sum(bool(f) for f in flags))
    lo, hi = wilson_interval(k, n)
    return {"rate": k / n, "count": k, "n": n, "ci95": [lo, hi]}


def mean_summary(values: Sequence[float | None]) -> dict[str, object]:
    """Mean, t-interval, min and max of the non-null values (``n`` says how many)."""
    vals = np.asarray([v for v in values if v is not None], dtype=float)
    n = int(vals.size)
    if n == 0:
        return {"mean": None, "ci95": None, "n": 0, "min": None, "max": None}
    mean = float(vals.mean())
    ci: list[float] | None = None
    if n >= 2:
        # t_{0.975, n-1} from scipy.special.stdtrit, the function scipy.stats' t.ppf calls:
        # importing scipy.stats costs 0.5-1.2 s in every evaluating process (the CLI, each pool
        # worker and Ray actor), which need only this quantile.
        half = float(stdtrit(n - 1, 0.975) * vals.std(ddof=1) / math.sqrt(n))
        ci = [mean - half, mean + half]
    return {"mean": mean, "ci95": ci, "n": n, "min": float(vals.min()), "max": float(vals.max())}


def percentiles_ms(times_s: Sequence[float]) -> dict[str, float]:
    """Median, 95th percentile and max of times given in seconds, in milliseconds."""
    if len(times_s) == 0:
        return {"median": 0.0, "p95": 0.0, "max": 0.0}
    a = np.asarray(times_s, dtype=float) * 1e3
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max())}
