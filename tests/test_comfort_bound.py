"""Comfort as a passenger feels it: the score's filters see the reset sample (a = 0 before
t = 0), and `comfort_feasible` is read from the raw signal (merge_env.comfort_feasibility, and
docs/analysis/comfort_onset_bound.py, its thin caller)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from merge_env import comfort_feasibility as cf
from merge_env import scoring as sc

_PATH = Path(__file__).resolve().parents[1] / "docs" / "analysis" / "comfort_onset_bound.py"
DT = 0.1
V_CAP = cf.check_points(3.0, 15.0)[1][1]  # the turn's tightest cap at the default alpha


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("comfort_onset_bound", _PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _approach(a_lon: np.ndarray) -> sc.Trajectory:
    """A straight run on road zeta with the given a_lon per sample (sample 0 at reset)."""
    n = a_lon.size
    v = np.maximum(12.0 + np.concatenate([[0.0], np.cumsum(0.5 * DT * (a_lon[1:] + a_lon[:-1]))]),
                   0.0)
    ego = np.zeros((n, 6))
    ego[:, 0] = v
    ego[:, 4] = -60.0 + np.concatenate([[0.0], np.cumsum(0.5 * DT * (v[1:] + v[:-1]))])
    ego[:, 5] = 0.5 * math.pi
    zeros = np.zeros(n)
    return sc.Trajectory(time=np.arange(n) * DT, ego=ego, targets=np.zeros((n, 0, 7)),
                         route_s=ego[:, 4], speed=v, region=np.ones(n, dtype=np.int64),
                         accel_lon=a_lon, accel_lat=zeros, yaw_accel=zeros,
                         tyre_utilisation=np.zeros((n, 2)), collision=False, offroad=False)


def test_a_brake_step_at_reset_is_not_comfortable() -> None:
    # The car cruises (a = 0 at reset), then brakes at -3.5 m/s^2 from the first step on: in
    # nuPlan's box, but a jump of 35 m/s^3 the jerk filter sees from the reset sample.
    step = np.full(40, -3.5)
    step[0] = 0.0
    terms, raw = sc.comfort_terms(_approach(step), DT)
    assert terms["max_abs_lon_jerk"] > sc.COMFORT_BOUNDS["max_abs_lon_jerk"]
    assert raw["raw_max_abs_lon_jerk"] > sc.COMFORT_BOUNDS["max_abs_lon_jerk"]
    assert not sc.is_comfortable(terms)
    # The same braking without the step (already braking at reset) is comfortable: the step
    # is what fails.
    assert sc.is_comfortable(sc.comfort_terms(_approach(np.full(40, -3.5)), DT)[0])


@pytest.mark.parametrize("rate", [1.0, 2.5])
def test_a_brake_ramped_in_from_reset_is_comfortable(rate: float) -> None:
    ramp = np.maximum(-rate * np.arange(40) * DT, -3.0)
    terms, _ = sc.comfort_terms(_approach(ramp), DT)
    assert terms["max_abs_lon_jerk"] < sc.COMFORT_BOUNDS["max_abs_lon_jerk"]
    assert sc.is_comfortable(terms)


def test_nuplans_constants_are_unchanged() -> None:
    assert sc.COMFORT_BOUNDS == {"max_abs_lat_accel": 4.89, "min_lon_accel": -4.05,
                                 "max_lon_accel": 2.40, "max_abs_lon_jerk": 4.13,
                                 "max_abs_jerk": 8.37, "max_abs_yaw_rate": 0.95,
                                 "max_abs_yaw_accel": 1.93}
    assert (sc.ACCEL_WINDOW, sc.ACCEL_POLY, sc.JERK_WINDOW, sc.JERK_POLY) == (8, 2, 15, 2)
    assert (sc.YAW_WINDOW, sc.YAW_RATE_POLY, sc.YAW_ACCEL_POLY) == (5, 2, 3)
    assert sc.ROUND_DECIMALS == 8
    assert (cf.A_MIN, cf.A_MAX, cf.JERK) == (-4.05, 2.40, 4.13)


@pytest.mark.parametrize("v0", [5.0, 9.0, 14.0])
def test_the_jerk_limited_ramp_is_the_lps_least_distance(v0: float) -> None:
    closed = cf.reach_distance(v0, V_CAP, 0.0, DT, horizon=50)
    assert math.isfinite(closed)
    assert closed == pytest.approx(cf.reach_distance_lp(v0, V_CAP, 0.0, DT, horizon=50),
                                   abs=1e-6)
    a, v, _ = cf.brake_envelope(v0, 0.0, DT, 50)
    assert a[0] == 0.0 and np.all(np.diff(a) >= -cf.JERK * DT - 1e-12) and a.min() == cf.A_MIN
    # Too short a horizon: no profile in either.
    assert cf.reach_distance(v0, V_CAP, 0.0, DT, horizon=3) == math.inf
    assert cf.reach_distance_lp(v0, V_CAP, 0.0, DT, horizon=3) == math.inf


@pytest.mark.slow
def test_the_bisection_is_the_exhaustive_lp() -> None:
    for v0 in (6.0, 12.0):
        assert cf.reach_distance_lp(v0, V_CAP, 0.0, DT, horizon=40) == pytest.approx(
            cf.reach_distance_lp(v0, V_CAP, 0.0, DT, horizon=40, exhaustive=True), abs=1e-6)


def _start_needing(decel: float, v0: float, v_cap: float) -> float:
    """The s0 from which braking at ``decel`` from v0 reaches v_cap exactly at s = 0."""
    return -(v0 * v0 - v_cap * v_cap) / (2.0 * decel)


def test_braking_at_the_box_from_reset_is_not_raw_feasible() -> None:
    v0 = 11.0
    # the box-only reading's profile, -3.95 m/s^2 from the first instant: no raw profile
    assert not cf.brake_feasible(_start_needing(3.95, v0, V_CAP), v0, 0.0, 3.0, 15.0, DT)
    # a gentle start, and one already below the cap, have one; so has a start in the turn
    assert cf.brake_feasible(_start_needing(2.0, v0, V_CAP), v0, 0.0, 3.0, 15.0, DT)
    assert cf.brake_feasible(-1.0, 0.9 * V_CAP, 0.0, 3.0, 15.0, DT)
    assert cf.brake_feasible(1.0, 14.0, 0.0, 3.0, 15.0, DT)
    # a reset sample off the cruise (a jump from a = 0 above the jerk bound): none
    assert cf.reach_distance(v0, V_CAP, -1.0, DT) == math.inf


def _package_equals_script(script, seeds: range, horizon: int) -> None:
    rows = script.rows(seeds, lp=True, horizon=horizon)
    assert [r["raw"] for r in rows] == [r["raw_lp"] for r in rows]
    assert any(r["raw"] for r in rows) and not all(r["raw"] for r in rows)
    assert all(r["a_reset"] == 0.0 for r in rows)  # the env's reset sample is the cruise


def test_the_package_equals_the_script_on_20_seeds(script) -> None:
    # horizon 50 (5 s) covers these starts and keeps the LPs cheap
    _package_equals_script(script, range(20), 50)
    full = script.rows(range(20))
    assert [r["raw"] for r in full] == [r["raw"] for r in script.rows(range(20), horizon=50)]


@pytest.mark.slow
def test_the_package_equals_the_script_on_200_seeds(script) -> None:
    _package_equals_script(script, range(200), cf.HORIZON)
