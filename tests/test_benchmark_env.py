"""`merge-env benchmark env` writes the documented JSON (figures are not asserted here)."""

from __future__ import annotations

import json

from merge_env.registration import ENV_IDS, RIGHT_TURN_V1
from merge_eval.cli import main


def test_benchmark_env_json(tmp_path, capsys, monkeypatch):
    import functools

    from merge_eval.bench import env as bench_env

    # highway-env takes ~100x longer per step: 8 of its steps (the command's minimum is 200)
    # are enough to check the figures and the JSON; the rates themselves are not asserted.
    monkeypatch.setattr(bench_env, "run_env_benchmark",
                        functools.partial(bench_env.run_env_benchmark, highway_steps=8))
    out = tmp_path / "bench.json"
    assert main(["benchmark", "env", "--steps", "300", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["merge_env"]) >= {"steps_per_s", "sim_seconds_per_s"}
    assert set(data["highway_env"]) >= {"id", "steps_per_s", "sim_seconds_per_s"}
    assert data["highway_env"]["id"] == "intersection-v0"
    assert data["merge_env"]["steps_per_s"] > 0 and data["highway_env"]["steps_per_s"] > 0
    ratio = data["merge_env"]["sim_seconds_per_s"] / data["highway_env"]["sim_seconds_per_s"]
    assert abs(data["ratio_sim_seconds"] - ratio) < 1e-9
    # every world timed in the same run, each against v1
    worlds = data["worlds"]
    assert set(worlds) == set(ENV_IDS)
    assert worlds[RIGHT_TURN_V1]["ratio_to_v1"] == 1.0
    for figures in worlds.values():
        assert len(figures["rounds"]) == 3 and figures["steps_per_s"] > 0
    assert json.loads(capsys.readouterr().out) == data


def test_benchmark_env_rejects_bad_steps(capsys):
    assert main(["benchmark", "env", "--steps", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--steps" in err[0]


def test_benchmark_backends_rejects_bad_repeats(capsys):
    assert main(["benchmark", "backends", "--repeats", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--repeats" in err[0] and ">= 1" in err[0]


def test_benchmark_backends_pairs_interleaved_runs(monkeypatch):
    """`--repeats N` runs N local/ray pairs in that order and reports the ratio of the mean
    walls, each run's figures, and whether all episode lists were identical."""
    from merge_eval.bench import backends as bench_backends

    order = []

    def fake(name, policy, scenario, episodes, workers, seed):
        order.append(name)
        wall = 10.0 if name == "local" else 12.5
        return {"wall_s": wall, "episodes_per_s": episodes / wall}, "[]"

    monkeypatch.setattr(bench_backends, "_timed_run", fake)
    out = bench_backends.run_backend_benchmark("rule", "random", 20, 2, repeats=2)
    assert order == ["local", "ray", "local", "ray"]
    assert out["ray_over_local_episodes_per_s"] == 0.8
    assert out["ray_over_local_per_repeat"] == [0.8, 0.8]
    assert len(out["ray"]["runs"]) == 2 and out["identical_episodes"]


def test_benchmark_env_batched_json(tmp_path, capsys):
    """`--batched N,M` adds the batched env's figures: one run per size, the best size, the
    best size with the info metrics on, the ratio to the single env of the same run."""
    out = tmp_path / "bench.json"
    assert main(["benchmark", "env", "--steps", "200", "--batched", "2,3", "--batched-steps",
                 "1000", "--no-highway", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert "highway_env" not in data
    b = data["batched"]
    assert [r["n"] for r in b["runs"]] == [2, 3]
    assert b["best"]["n"] in (2, 3) and b["best_with_info"]["n"] == b["best"]["n"]
    assert all(r["steps_per_s"] > 0 and not r["info_metrics"] for r in b["runs"])
    assert b["over_single_env"] == b["best"]["steps_per_s"] / data["merge_env"]["steps_per_s"]
    assert json.loads(capsys.readouterr().out) == data
    assert main(["benchmark", "env", "--batched", "0"]) == 2
