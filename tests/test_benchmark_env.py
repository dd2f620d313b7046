"""`merge-env benchmark env` writes the documented JSON (figures are not asserted here)."""

from __future__ import annotations

import json

from merge_eval.cli import main


def test_benchmark_env_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["benchmark", "env", "--steps", "300", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["merge_env"]) >= {"steps_per_s", "sim_seconds_per_s"}
    assert set(data["highway_env"]) >= {"id", "steps_per_s", "sim_seconds_per_s"}
    assert data["highway_env"]["id"] == "intersection-v0"
    assert data["merge_env"]["steps_per_s"] > 0 and data["highway_env"]["steps_per_s"] > 0
    ratio = data["merge_env"]["sim_seconds_per_s"] / data["highway_env"]["sim_seconds_per_s"]
    assert abs(data["ratio_sim_seconds"] - ratio) < 1e-9
    assert json.loads(capsys.readouterr().out) == data


def test_benchmark_env_rejects_bad_steps(capsys):
    assert main(["benchmark", "env", "--steps", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--steps" in err[0]
