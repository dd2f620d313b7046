"""Range validators for the frozen config dataclasses: the one owner of "bad value -> a
ValueError naming the field and the allowed range" (environment, MPC and training configs).

Messages read ``NAME must be ALLOWED, got VALUE``; :func:`merge_env.config.from_dict` prefixes
the dotted path of the field.
"""

from __future__ import annotations

import math
from typing import Any


def require(ok: bool, name: str, allowed: str, value: Any) -> None:
    """Raise ``ValueError("NAME must be ALLOWED, got VALUE")`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


def finite(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf,
           lo_open: bool = False) -> None:
    """A finite real number (not a bool) in [lo, hi], or (lo, hi] with ``lo_open``."""
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi)
    require(ok, name, f"a finite number in {'(' if lo_open else '['}{lo}, {hi}]", value)


def integer(name: str, value: Any, lo: int, hi: int) -> None:
    """An int (not a bool) in [lo, hi]."""
    require(isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi, name,
            f"an integer in [{lo}, {hi}]", value)


def range_pair(name: str, pair: Any, lo: float = -math.inf, hi: float = math.inf) -> None:
    """A pair [low, high] with low <= high, both finite and in [lo, hi]."""
    require(len(pair) == 2 and pair[0] <= pair[1], name, "a pair [low, high] with low <= high",
            pair)
    for v in pair:
        finite(name, v, lo, hi)


def one_of(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    """One of the ``allowed`` values (listed sorted in the message)."""
    require(value in allowed, name, f"one of {sorted(allowed)}", value)
