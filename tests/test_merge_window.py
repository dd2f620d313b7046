"""The earliest-merge bound of merge_eval.studies.merge_window (docs/comfort.md): the profile
keeps its bounds, and the paper-2 figures the docs quote."""

from __future__ import annotations

import json

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env.config import load_scenario
from merge_env.scoring import COMFORT_BOUNDS
from merge_eval.cli import main
from merge_eval.studies import merge_window as mw

A_MAX = COMFORT_BOUNDS["max_lon_accel"]
B_MAX = -COMFORT_BOUNDS["min_lon_accel"]


def test_profile_keeps_the_speed_cap_and_the_acceleration_bounds():
    prof = mw.earliest_profile(-15.5, 9.3, 3.0, A_MAX, B_MAX, 15.0, ds=0.01)
    assert prof.v[0] == pytest.approx(9.3)
    assert np.all(prof.v <= 15.0 + 1e-12)
    turn = (prof.s > 0.0) & (prof.s < geo.ARC_LENGTH)
    kappa = np.array([abs(geo.curvature_at_s(float(s))) for s in prof.s[turn]])
    assert np.all(prof.v[turn] ** 2 * kappa <= 3.0 + 1e-9)  # |a_c| <= alpha
    accel = np.diff(prof.v) / np.diff(prof.t)
    assert accel.max() <= A_MAX + 1e-3 and accel.min() >= -B_MAX - 1e-3
    assert np.all(np.diff(prof.t) > 0.0)
    # it brakes for the turn: the entry cap sqrt(alpha / k(C1)) at C1, 5.89 m/s at C2
    t1, v1 = prof.at(0.0)
    assert v1 == pytest.approx(geo.entry_v_cap(3.0, 15.0), abs=0.02)
    assert prof.at(geo.ARC_LENGTH)[1] == pytest.approx(5.89, abs=0.02)


def test_a_profile_that_cannot_brake_in_time_is_an_error_naming_v0():
    with pytest.raises(ValueError, match="v0"):
        mw.earliest_profile(-2.0, 14.0, 3.0, A_MAX, 1.0, 15.0)


@pytest.mark.parametrize(("field", "kwargs"), [
    ("comfort_accel", {"comfort_accel": 0.0}),
    ("accel_max", {"accel_max": -1.0}),
    ("decel_max", {"decel_max": float("nan")}),
    ("s0", {"s0": 5.0}),
])
def test_bad_arguments_name_the_field(field, kwargs):
    args = {"s0": -15.5, "v0": 9.3, "comfort_accel": 3.0, "accel_max": A_MAX,
            "decel_max": B_MAX, "speed_limit": 15.0} | kwargs
    with pytest.raises(ValueError, match=field):
        mw.earliest_profile(**args)


def test_paper2_comfortable_merge_is_infeasible_on_the_centre_line():
    """With alpha = 3 and nuPlan's [-4.05, 2.40], even the earliest profile lets the second
    target close to an overlap; 5.3 m/s^2 (RightTurn-v1's full drive) leaves over 2 m."""
    sc = load_scenario("paper-2")
    comfy = mw.merge_bound(sc, 1, 3.0, A_MAX, B_MAX)
    assert comfy.follower_min_gap_m < 0.0  # the bumpers overlap: a collision for any controller
    assert comfy.leader_min_gap_m is not None and comfy.leader_min_gap_m > 5.0
    assert comfy.c2_time_s == pytest.approx(4.54, abs=0.03)
    full = mw.merge_bound(sc, 1, 3.0, 5.3, B_MAX)
    assert full.follower_min_gap_m > 2.0 and full.follower_max_drac < 6.0
    least = mw.least_accel_for_gap(sc, 1, 3.0, B_MAX, 2.0)
    assert least is not None and A_MAX < least < 5.3


def test_the_bound_grows_with_the_acceleration_and_the_comfort_cap():
    sc = load_scenario("paper-2")
    gaps_a = [mw.merge_bound(sc, 1, 3.0, a, B_MAX, ds=0.02).follower_min_gap_m
              for a in (2.0, 2.4, 3.0, 4.0)]
    gaps_alpha = [mw.merge_bound(sc, 1, al, A_MAX, B_MAX, ds=0.02).follower_min_gap_m
                  for al in (2.5, 3.0, 4.0)]
    assert np.all(np.diff(gaps_a) > 0.0) and np.all(np.diff(gaps_alpha) > 0.0)


def test_merge_bound_rejects_a_target_index_out_of_range():
    with pytest.raises(ValueError, match="follower"):
        mw.merge_bound(load_scenario("paper-2"), 2, 3.0, A_MAX, B_MAX)


def test_cli_prints_json_and_writes_it(tmp_path, capsys):
    out = tmp_path / "bound.json"
    assert main(["merge-window", "--scenario", "paper-2", "--json", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert printed == written
    assert printed["feasible"] is False and printed["follower_max_drac"] is None
    assert A_MAX < printed["least_accel_max_for_required_gap"] < 5.3


def test_cli_bad_value_exits_2_naming_it(capsys):
    assert main(["merge-window", "--accel-max", "-1"]) == 2
    assert "accel_max" in capsys.readouterr().err


def test_a_corner_cutting_path_inside_the_lane_leaves_room_for_a_comfortable_merge():
    """The bound is the centre line's: within 0.6 m of it (the body inside the 3 m lane) the
    search finds a path whose fastest comfortable profile keeps over 2 m to both targets, deep
    inside target 1's safe region (docs/comfort.md)."""
    sc = load_scenario("paper-2")
    race = mw.racing_line(sc, 1, 0.6, 3.0, A_MAX, B_MAX, restarts=1)
    assert race.follower_min_gap_m > 2.0
    assert race.leader_min_gap_m is not None and race.leader_min_gap_m > 2.0
    assert max(abs(d) for d in race.offsets_m) <= 0.6 + 1e-12
    assert race.turn_entry_time_s < 43.0 / 15.0  # in the turn before target 1 reaches x = 0
    assert race.min_eta[0] < 0.5
    with pytest.raises(ValueError, match="max_offset"):
        mw.racing_line(sc, 1, 0.0, 3.0, A_MAX, B_MAX)
