"""``merge-env evaluate/compare/demo``: one-line errors with exit code 2, atomic results."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from merge_eval import cli


def _main(argv: list[str]) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exc:  # argparse's own errors
        return int(exc.code)


def _one_line_error(capsys: pytest.CaptureFixture, argv: list[str], needle: str) -> None:
    code = _main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert err.startswith("merge-env: error:") and needle in err, err


BASE = ["--scenario", "paper-1", "--episodes", "1", "--json"]


@pytest.mark.parametrize("argv, needle", [
    (["evaluate", "--policy", "nosuch", *BASE, "x.json"], "nosuch"),
    (["evaluate", "--policy", "models/missing.zip", *BASE, "x.json"], "models/missing.zip"),
    (["evaluate", "--policy", "rule", "--scenario", "nowhere", "--episodes", "1", "--json",
      "x.json"], "nowhere"),
    (["evaluate", "--policy", "rule", "--scenario", "paper-1", "--episodes", "0", "--json",
      "x.json"], "--episodes"),
    (["evaluate", "--policy", "rule", *BASE, "x.json", "--workers", "0"], "--workers"),
    (["evaluate", "--policy", "rule", "--scenario", "paper-1", "--episodes", "two", "--json",
      "x.json"], "--episodes"),
    (["evaluate", "--policy", "rule", *BASE, "x.json", "--bogus"], "--bogus"),
    (["evaluate", "--policy", "rule", "--scenario", "paper-1", "--episodes", "1"], "--json"),
    (["compare", "--policies", "rule,nosuch", *BASE, "x.json"], "nosuch"),
    (["demo", "--policy", "nosuch"], "nosuch"),
])
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, monkeypatch, argv, needle) -> None:
    monkeypatch.chdir(tmp_path)
    _one_line_error(capsys, argv, needle)
    assert not (tmp_path / "x.json").exists()


def test_evaluate_writes_json_and_figures(tmp_path: Path, capsys) -> None:
    out = tmp_path / "res.json"
    code = _main(["evaluate", "--policy", "rule", "--scenario", "paper-1", "--episodes", "2",
                  "--seed", "3", "--json", str(out), "--plots", str(tmp_path / "plots")])
    assert code == 0
    res = json.loads(out.read_text())
    assert res["policy"] == "rule" and res["scenario"] == "paper-1"
    assert [e["seed"] for e in res["episodes"]] == [3, 4]
    assert "overhead" in capsys.readouterr().out
    assert len(list((tmp_path / "plots").glob("*.png"))) == 4


def test_interrupted_run_leaves_old_file_intact(tmp_path: Path, monkeypatch, capsys) -> None:
    import merge_eval.evaluation.runner as evaluation

    out = tmp_path / "res.json"
    out.write_text('{"old": true}\n')
    real = evaluation.run_episode
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluation, "run_episode", interrupted)
    code = _main(["evaluate", "--policy", "rule", "--scenario", "paper-1", "--episodes", "3",
                  "--json", str(out)])
    assert code == 130
    assert out.read_text() == '{"old": true}\n'
    # no temp file left; the finished episode is kept for --resume (tests/test_journal.py)
    journal = tmp_path / "res.json.journal.jsonl"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res.json", journal.name]
    assert len(journal.read_text().splitlines()) == 2  # the run's identity, one episode
    # And with no previous file, no result file is written.
    out.unlink()
    journal.unlink()
    calls["n"] = 0
    assert _main(["evaluate", "--policy", "rule", "--scenario", "paper-1", "--episodes", "3",
                  "--json", str(out)]) == 130
    assert [p.name for p in tmp_path.iterdir()] == [journal.name]


def test_compare_one_row_per_policy_same_seeds(tmp_path: Path, capsys) -> None:
    out, md = tmp_path / "cmp.json", tmp_path / "cmp.md"
    code = _main(["compare", "--policies", "rule,idle", "--scenario", "paper-1", "--episodes",
                  "2", "--json", str(out), "--markdown", str(md), "--plots", str(tmp_path)])
    assert code == 0
    res = json.loads(out.read_text())
    assert res["policies"] == ["rule", "idle"]
    seeds = [[e["seed"] for e in r["episodes"]] for r in res["results"]]
    assert seeds[0] == seeds[1] == [0, 1]
    table = md.read_text()
    assert sum(line.startswith("| rule ") or line.startswith("| idle ")
               for line in table.splitlines()) == 2
    header = next(line for line in table.splitlines() if line.startswith("| policy"))
    for column in ("score", "success", "collision", "comfortable", "speeding_s", "min_ttc_s",
                   "pet_s", "compute_ms"):
        assert column in header
    idle_row = next(line for line in table.splitlines() if line.startswith("| idle "))
    assert "| 0.000" in idle_row  # idle makes no progress: score 0
    printed = capsys.readouterr().out.splitlines()
    assert sum(line.startswith(("rule ", "idle ")) for line in printed) == 2
    assert list(tmp_path.glob("overlay-*.png"))


def test_compare_gives_a_shielded_row_its_intervention_share_and_cost(tmp_path: Path) -> None:
    """Beside its unshielded row, `rule+shield` gets the share of steps the shield acted and
    what the shield cost it (success points and score, on the same seeds)."""
    out, md = tmp_path / "cmp.json", tmp_path / "cmp.md"
    assert _main(["compare", "--policies", "rule,rule+shield", "--scenario", "paper-1",
                  "--episodes", "2", "--env", "merge_env/RightTurn-v1", "--json", str(out),
                  "--markdown", str(md)]) == 0
    plain, shielded = json.loads(out.read_text())["results"]
    lines = md.read_text().splitlines()
    header = [c.strip() for c in lines[2].strip("|").split("|")]
    rows = {r[0]: dict(zip(header, r, strict=True)) for r in
            ([c.strip() for c in line.strip("|").split("|")] for line in lines[4:6])}
    assert rows["rule"]["shield"] == "-" and rows["rule"]["shield cost"] == "-"
    share = shielded["summary"]["means"]["shield_intervention_fraction"]["mean"]
    assert rows["rule+shield"]["shield"] == f"{100 * share:.1f}%"
    d_success = 100 * (shielded["summary"]["rates"]["success"]["rate"]
                       - plain["summary"]["rates"]["success"]["rate"])
    d_score = (shielded["summary"]["means"]["score"]["mean"]
               - plain["summary"]["means"]["score"]["mean"])
    assert rows["rule+shield"]["shield cost"] == f"{d_success:+.1f} pts, {d_score:+.3f}"


def test_demo_writes_table_and_figures(tmp_path: Path, capsys,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    # The rule policy stands in for the MPC to keep the suite fast, and videos are skipped
    # (tests/test_eval_artifacts.py covers them); `merge-env demo` itself runs the MPC. The
    # figures are drawn but not rasterised: each PNG is a placeholder written where the figure
    # would be saved (tests/test_eval_artifacts.py checks real images; encoding the demo's
    # sixteen took half of this test's time).
    from merge_eval.media import plots

    def placeholder(fig, path):
        plots.plt.close(fig)
        Path(path).write_bytes(b"figure")
        return Path(path)

    monkeypatch.setattr(plots, "_save", placeholder)
    code = _main(["demo", "--policy", "rule", "--out", str(tmp_path), "--no-video"])
    assert code == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert {"metrics.json", "metrics.md"} <= names
    assert not any(":" in n for n in names)
    for world in ("v0", "v2"):
        for sc in ("paper-1", "paper-2"):
            for kind in ("snapshots", "speed", "eta", "inputs"):
                assert f"rule-{world}-{sc}-{kind}.png" in names
    out = capsys.readouterr().out
    # Progress lines, then one table with a world column and a row per world and scenario.
    assert "[1/6] v0 paper-1 ..." in out and "[6/6] v2 paper-1-empty" in out
    table = [line for line in out.splitlines() if line.startswith(("world", "v0 ", "v2 "))]
    assert table[0].split()[:3] == ["world", "policy", "scenario"]
    assert max(len(line) for line in table) <= 100  # fits a 100-column terminal
    assert sum(line.startswith("v2  ") and "paper-2" in line for line in table) == 1
    assert len(table) == 1 + 6
    # The rule (the safety core's verifier) yields to both paper-2 targets on v2: the demo says
    # why, with the follower distance clear needs against the one it had.
    why = [line for line in out.splitlines() if line.startswith("why rule yields")]
    assert len(why) == 1 and "clear needs the follower" in why[0]
    meta = json.loads((tmp_path / "metrics.json").read_text())
    assert set(meta["paper_2_yield"]) == {"v2"}
    need, has = (float(v) for v in re.findall(r"([0-9.]+) m back", meta["paper_2_yield"]["v2"]))
    assert need > has  # it needed more room than it had: that is why it yielded


def test_demo_default_policies_are_the_papers_nmpc_on_v0_and_the_safe_mpc_on_v2() -> None:
    from merge_env.registration import RIGHT_TURN_V0, RIGHT_TURN_V2
    from merge_eval.studies.demo import DEFAULT_POLICIES

    assert DEFAULT_POLICIES == {RIGHT_TURN_V0: "mpc:paper", RIGHT_TURN_V2: "mpc"}


def test_demo_file_names_carry_no_colon() -> None:
    from merge_eval.studies.demo import file_label, world_tag

    assert file_label("mpc:paper-symmetric") == "mpc-paper-symmetric"
    assert file_label("models/ppo.zip") == "models-ppo.zip"
    assert world_tag("merge_env/RightTurn-v1") == "v1"


@pytest.mark.parametrize("workers", ["1", "2"])
def test_unloadable_model_is_one_line_exit_2(tmp_path: Path, capsys, workers: str) -> None:
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a model")
    # With workers the error is raised inside a worker process and must still surface as one
    # line, not as a broken pool.
    _one_line_error(capsys, ["evaluate", "--policy", str(bad), "--scenario", "paper-1",
                             "--episodes", "2", "--workers", workers, "--json",
                             str(tmp_path / "x.json")], "bad.zip")
    assert not (tmp_path / "x.json").exists()


def test_json_pointing_at_a_directory(tmp_path: Path, capsys) -> None:
    _one_line_error(capsys, ["evaluate", "--policy", "rule", *BASE, str(tmp_path)], "--json")


def test_video_frames_carry_time_labels_and_legend() -> None:
    """annotate_frames writes the time, a label per target, a legend and a scale bar into
    each frame (pixels change there) and leaves the input frames untouched."""
    import numpy as np

    from merge_env.traffic import N_TARGET_COLS, T_X, T_Y
    from merge_eval.evaluation.episode import Trace
    from merge_eval.media.video import annotate_frames

    tr = Trace()
    tr.time = [0.1, 0.2]
    ts = np.zeros((1, N_TARGET_COLS))
    ts[0, T_X], ts[0, T_Y] = -10.0, 7.0
    tr.target_states = [ts, ts]
    frames = [np.full((500, 800, 3), 255, dtype=np.uint8) for _ in range(3)]
    out = annotate_frames(frames, tr, "demo")
    assert len(out) == 3 and all(np.all(f == 255) for f in frames)
    for f in out:
        assert np.any(f[:20, :200] != 255)  # the time line
        assert np.any(f[-90:, :200] != 255)  # the legend
        assert np.any(f[-30:, -100:] != 255)  # the scale bar
    # T1 above the target (x = -10, y = 7 -> column 358, row 228 in the renderer's camera);
    # frame 0 (the reset) has no recorded target state, so no label.
    assert np.any(out[1][200:222, 345:375] != 255) and np.all(out[0][200:222, 345:375] == 255)
