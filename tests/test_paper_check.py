"""merge_eval.studies.paper_check: the gap and DRAC of a hand-built trace, and the pass/fail
rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env.traffic import N_TARGET_COLS, T_HEADING, T_VMEAN, T_X, T_Y
from merge_eval.evaluation.episode import Trace
from merge_eval.studies.paper_check import (
    HEADER,
    comfort_text,
    expected_ahead,
    failures,
    format_row,
    merge_metrics,
    run_paper_check,
)


def _trace(ego_xs: list[float], ego_v: float, target_xs: list[float], target_v: float,
           target_y: float = 7.0) -> Trace:
    tr = Trace()
    for ex, tx in zip(ego_xs, target_xs, strict=True):
        tr.ego.append(np.array([ego_v, 0.0, 0.0, ex, 7.0, 0.0]))
        ts = np.zeros((1, N_TARGET_COLS))
        ts[0, T_X], ts[0, T_Y], ts[0, T_HEADING], ts[0, T_VMEAN] = tx, target_y, 0.0, target_v
        tr.target_states.append(ts)
    return tr


def test_drac_of_a_target_closing_from_behind() -> None:
    # Ego at 6 m/s, 15 m/s target 20 m then 12 m behind (centres): bumper gaps 15 m and 7 m.
    mm = merge_metrics(_trace([10.0, 12.0], 6.0, [-10.0, 0.0], 15.0), 2.5, 1.0, 2.5, 1.0)
    assert mm.min_gap_m[0] == pytest.approx(7.0)
    assert mm.max_drac[0] == pytest.approx(9.0 ** 2 / (2 * 7.0))


def test_no_drac_for_a_target_ahead_or_in_another_lane() -> None:
    ahead = merge_metrics(_trace([0.0], 6.0, [20.0], 15.0), 2.5, 1.0, 2.5, 1.0)
    assert ahead.max_drac[0] == 0.0 and ahead.min_gap_m[0] == pytest.approx(15.0)
    beside = merge_metrics(_trace([0.0], 6.0, [-8.0], 15.0, target_y=12.0), 2.5, 1.0, 2.5, 1.0)
    assert beside.max_drac[0] == 0.0 and math.isinf(beside.min_gap_m[0])


def _row(**kw: object) -> dict:
    row = {"scenario": "paper-2", "second_x": -78.0, "targets_ahead_at_merge": 1,
           "success": True, "collision": False, "input_bound_violations": 0,
           "final_speed_mps": 15.1, "min_gap_m": (3.0, 5.0), "max_drac": (0.0, 4.0)}
    row.update(kw)
    return row


def test_failures_name_each_requirement() -> None:
    assert failures(_row()) == []
    assert failures(_row(targets_ahead_at_merge=2)) == ["ahead=2 (want 1)"]
    assert failures(_row(max_drac=(0.0, 6.5))) == ["DRAC > 6"]
    assert failures(_row(min_gap_m=(1.5, 5.0))) == ["gap < 2 m"]
    assert failures(_row(final_speed_mps=15.7)) == ["final speed"]
    assert failures(_row(final_speed_mps=15.7, sweep=True)) == []  # sweep rows: no speed rule
    assert expected_ahead(_row(second_x=-60.0)) == 2
    assert expected_ahead(_row(second_x=-70.0)) is None


def test_bad_override_is_named(capsys) -> None:
    with pytest.raises(ValueError, match="barrier_q"):
        run_paper_check(quick=True, sets=("barrier_q=1",))
    # merge-env paper-check: one line naming it, exit 2, before any episode runs.
    from merge_eval.cli import main

    assert main(["paper-check", "--quick", "--set", "barrier_q=1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("merge-env: error:") and "barrier_q" in err and err.count("\n") == 1


def test_row_reports_score_and_comfort_without_checking_them() -> None:
    terms = {"min_lon_accel": -4.23, "max_lon_accel": 5.30, "max_abs_lon_jerk": 4.91}
    row = _row(score=0.874, comfort_terms=terms, comfortable=False, min_eta=0.2,
               time_to_goal_s=7.8)
    text = format_row(row)
    assert "0.874" in text and "-4.23..5.30 4.91" in text and text.endswith("ok")
    assert comfort_text({**row, "comfortable": True}).endswith("*")
    assert len(HEADER.split()) >= 12 and "lon jerk" in HEADER
