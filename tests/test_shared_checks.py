"""The shared pieces the commands and backends use: flag checks, result writing, the record
collector (merge_eval.cli.checks, merge_eval.evaluation.backends.Collector)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from merge_eval.cli.checks import check_at_least, check_outputs, write_table_results
from merge_eval.cli.errors import CliError
from merge_eval.evaluation.backends import Collector, WorkerLost, check_workers


def test_check_at_least_names_the_flag_and_skips_unset_ones():
    args = argparse.Namespace(workers=0, n_envs=None, seed=3)
    check_at_least(args, n_envs=1, seed=0)
    with pytest.raises(CliError, match=r"^--workers must be >= 1, got 0$"):
        check_at_least(args, workers=1)
    with pytest.raises(CliError, match="--n-envs"):
        check_at_least(argparse.Namespace(n_envs=0), n_envs=1)


def test_check_outputs_file_and_directory_flags(tmp_path: Path):
    check_outputs(argparse.Namespace(json=str(tmp_path / "a.json"), plots=str(tmp_path / "p")),
                  "json", "plots")
    with pytest.raises(CliError, match="--json: .*is a directory"):
        check_outputs(argparse.Namespace(json=str(tmp_path)), "json")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(CliError, match="--plots"):
        check_outputs(argparse.Namespace(plots=str(blocker / "sub")), "plots")


def test_write_table_results_writes_each_output(tmp_path: Path, capsys):
    args = argparse.Namespace(json=str(tmp_path / "r.json"), markdown=str(tmp_path / "r.md"),
                              plots=str(tmp_path))
    made = []

    def figure(d: Path) -> Path:
        made.append(d)
        return d / "f.png"

    write_table_results(args, {"a": float("inf")}, "| t |", figure)
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": None}
    assert (tmp_path / "r.md").read_text() == "| t |" and made == [tmp_path]
    out = capsys.readouterr().out
    assert "| t |" in out and out.strip().endswith(f"wrote {args.json}")


def test_collector_returns_records_in_seed_order_and_passes_each_on():
    seen = []
    got = Collector([3, 1, 2], seen.append)
    for s in (2, 3, 1):
        got.add(s, {"seed": s, "wall_time_s": 0.0})
    records, stats = got.result(2)
    assert [r["seed"] for r in records] == [3, 1, 2]
    assert [r["seed"] for r in seen] == [2, 3, 1]
    assert stats.workers == 2 and stats.startup_s >= 0.0


def test_collector_with_a_missing_seed_is_a_lost_worker():
    got = Collector([1, 2])
    got.add(1, {"wall_time_s": 0.0})
    with pytest.raises(WorkerLost, match="1 of 2 episodes finished"):
        got.result(1)
    assert Collector([]).result(1)[0] == []


def test_check_workers():
    assert check_workers(4, 2) == 2 and check_workers(1, 10) == 1
    with pytest.raises(ValueError, match="workers must be >= 1"):
        check_workers(0, 3)
