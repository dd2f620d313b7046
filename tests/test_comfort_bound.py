"""docs/analysis/comfort_onset_bound.py: the linear programme behind docs/pdm.md's comfort
ceiling. Without the reset sample it admits what `comfort_feasible` admits (braking at the
bound from the first instant); with nuPlan's bounds on the raw signal too, a start that needs
that braking from t = 0 has no comfortable profile, and a gentle one still has."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "docs" / "analysis" / "comfort_onset_bound.py"


@pytest.fixture(scope="module")
def bound():
    spec = importlib.util.spec_from_file_location("comfort_onset_bound", _PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.N = n = 50  # 5 s: these starts reach their cap within 2 s (the script's 10 s
    # covers the slowest start of the seeds)
    ops = ({k: module.filters(k)[0] for k in (n, n + 1)},
           {k: module.filters(k)[1] for k in (n, n + 1)})
    return module, ops


def _start_needing(decel: float, v0: float, v_cap: float) -> float:
    """The s0 from which braking at ``decel`` from v0 reaches v_cap exactly at s = 0."""
    return -(v0 * v0 - v_cap * v_cap) / (2.0 * decel)


@pytest.mark.parametrize("reading", ["without_reset", "with_reset", "raw"])
def test_a_start_below_the_cap_is_reachable_in_every_reading(bound, reading) -> None:
    module, ops = bound
    _, with_reset, raw = next(r for r in module.READINGS if r[0] == reading)
    assert module.reachable(-10.0, 3.5, 0.0, (0.0, 4.0), with_reset, ops, raw)


def test_braking_at_the_bound_from_t0_passes_the_filters_but_not_a_raw_onset(bound) -> None:
    module, ops = bound
    v0, v_cap = 11.0, 4.0
    s0 = _start_needing(3.95, v0, v_cap)  # comfort_feasible's profile: -3.95 from the start
    assert module.reachable(s0, v0, 0.0, (0.0, v_cap), False, ops, False)
    # from the reset acceleration (0) at most 4.13 m/s^3 of raw jerk: the onset's lost
    # distance leaves no comfortable profile
    assert not module.reachable(s0, v0, 0.0, (0.0, v_cap), False, ops, True)
    # harder than the bound: no profile in any reading the score uses
    assert not module.reachable(_start_needing(4.6, v0, v_cap), v0, 0.0, (0.0, v_cap), False,
                                ops, False)


def test_a_gentle_start_has_a_raw_comfortable_profile(bound) -> None:
    module, ops = bound
    v0, v_cap = 9.0, 4.0
    s0 = _start_needing(2.0, v0, v_cap)
    assert module.reachable(s0, v0, 0.0, (0.0, v_cap), False, ops, True)
