"""merge-env sweep: validated sweep files, one evaluation per point, table and Pareto front."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from merge_eval.cli import main
from merge_eval.studies.sweep import pareto_front
from merge_eval.studies.sweep_spec import load_sweep

ROOT = Path(__file__).resolve().parent.parent


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(text)
    return p


def test_shipped_horizon_sweep_is_valid_and_has_the_paper_point() -> None:
    spec = load_sweep(ROOT / "configs" / "sweeps" / "mpc-horizon.yaml")
    points = spec.points()
    assert len(points) == 12 and spec.episodes == 50 and spec.scenario == "random"
    assert {p["n_steps"] for p in points} == {160, 240, 320, 480}
    assert {p["n_blocks"] for p in points} == {4, 8, 16}
    from merge_eval.studies.sweep import paper_overrides_match

    assert [p for p in points if paper_overrides_match(spec, p)] == [
        {"n_samples": 16, "n_steps": 320, "n_blocks": 8}]


def test_shipped_random_search_is_valid() -> None:
    spec = load_sweep(ROOT / "configs" / "sweeps" / "mpc-barrier.yaml")
    points = spec.points()
    assert spec.search == "random" and len(points) == 24
    assert {p["solver"] for p in points} <= {"newton", "bfgs"}


@pytest.mark.parametrize(("body", "message"), [
    ("scenario: random\nepisodes: 2\ngrid: {horizon: [1, 2]}\n",
     r"s\.grid\.horizon: unknown MPC config field"),
    ("scenario: random\nepisodes: 2\nbogus: 1\ngrid: {n_steps: [320]}\n",
     r"s\.bogus: unknown key"),
    ("scenario: random\nepisodes: 2\ngrid: {n_steps: [300]}\n",
     r"s\.point\[0\]\(n_steps=300\)\.n_blocks must divide n_steps=300"),
    ("scenario: random\nepisodes: 0\ngrid: {n_steps: [320]}\n",
     r"s\.episodes: must be an integer in \[1, 100000\]"),
    ("scenario: random\nepisodes: 2\nsearch: random\ngrid: {n_steps: [320]}\n",
     r"s\.samples: required"),
    ("scenario: random\nepisodes: 2\ngrid: {w_col: [-1.0]}\n", r"w_col must be a finite"),
])
def test_bad_sweep_files_name_the_field(tmp_path: Path, body: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        load_sweep(_write(tmp_path, body))


def test_random_search_draws_reproducibly_from_the_lists(tmp_path: Path) -> None:
    body = ("scenario: random\nepisodes: 2\nsearch: random\nsamples: 5\nsample_seed: 3\n"
            "grid: {w_dist: [10.0, 50.0], barrier_p: [100.0, 1000.0, 10000.0]}\n")
    a, b = load_sweep(_write(tmp_path, body)).points(), load_sweep(tmp_path / "s.yaml").points()
    assert a == b and len(a) == 5
    assert all(p["w_dist"] in (10.0, 50.0) and p["barrier_p"] in (100.0, 1e3, 1e4) for p in a)


def test_overrides_reach_the_policy() -> None:
    from merge_eval.evaluation.runner import EpisodeRunner

    runner = EpisodeRunner("mpc", "paper-1", mpc_overrides={"n_steps": 160, "n_blocks": 4})
    assert (runner.policy.config.n_steps, runner.policy.config.n_blocks) == (160, 4)
    from merge_agents.mpc.config import mpc_config_with
    from merge_agents.registry import mpc_config_name

    with pytest.raises(ValueError, match=r"mpc\.nope: unknown MPC config field"):
        mpc_config_with(None, {"nope": 1})
    with pytest.raises(ValueError, match="MPC overrides need an mpc policy, got 'rule'"):
        mpc_config_name("rule")
    assert mpc_config_name("mpc") == "safe" and mpc_config_name("mpc:paper-cost") == "paper-cost"


def test_pareto_front_keeps_the_undominated_points() -> None:
    def pt(t: float, s: float) -> dict:
        return {"solve_time_ms": {"median": t}, "score": None, "success": {"rate": s}}

    pts = [pt(10, 0.9), pt(5, 0.8), pt(12, 0.85), pt(20, 1.0), pt(5, 0.7)]
    assert pareto_front(pts) == [1, 0, 3]


def test_sweep_command_writes_json_table_and_figure(tmp_path: Path, capsys) -> None:
    sweep = _write(tmp_path, "policy: mpc\nscenario: paper-1\nepisodes: 1\n"
                             "grid: {n_steps: [160, 320]}\n")
    out = tmp_path / "sweep.json"
    rc = main(["sweep", str(sweep), "--json", str(out), "--markdown", str(tmp_path / "s.md"),
               "--plots", str(tmp_path / "plots")])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert [p["overrides"] for p in doc["points"]] == [{"n_steps": 160}, {"n_steps": 320}]
    assert [p["paper"] for p in doc["points"]] == [False, True]
    assert doc["results"][0]["mpc_overrides"] == {"n_steps": 160}
    assert doc["objective"] in ("score", "success_rate")
    assert doc["pareto_front"] and (tmp_path / "plots" / "sweep-s-pareto.png").stat().st_size
    assert "| 320 |" in (tmp_path / "s.md").read_text()


def test_bad_sweep_on_the_command_line_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    sweep = _write(tmp_path, "scenario: random\nepisodes: 1\ngrid: {N: [160]}\n")
    assert main(["sweep", str(sweep), "--json", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "s.grid.N: unknown MPC config field" in err
    assert not (tmp_path / "x.json").exists()


def test_backend_ray_without_ray_names_the_extra(tmp_path: Path, capsys,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    for argv in (["evaluate", "--policy", "rule"], ["compare", "--policies", "rule,idle"]):
        rc = main([*argv, "--scenario", "random", "--episodes", "1", "--backend", "ray",
                   "--json", str(tmp_path / "x.json")])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1
        assert 'pip install "merge_env[distributed]"' in err
    sweep = _write(tmp_path, "scenario: random\nepisodes: 1\ngrid: {n_steps: [320]}\n")
    assert main(["sweep", str(sweep), "--backend", "ray", "--json", str(tmp_path / "x.json")]) == 2
    assert 'merge_env[distributed]' in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_address_without_ray_backend_is_an_error(tmp_path: Path, capsys) -> None:
    rc = main(["evaluate", "--policy", "rule", "--scenario", "random", "--episodes", "1",
               "--address", "auto", "--json", str(tmp_path / "x.json")])
    assert rc == 2 and "--address" in capsys.readouterr().err
