"""The episode journal: an interrupted evaluate / compare / robustness run resumes where it
stopped and writes the same episodes as an uninterrupted one (merge_eval.evaluation.journal)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from merge_eval.cli import main
from merge_eval.evaluation import journal as jr
from merge_eval.evaluation.journal import Journal, JournalMismatch, journal_path


def _interrupt_after(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    """Ctrl-C once the journal holds ``n`` episodes of this run."""
    real = Journal.add
    count = {"n": 0}

    def add(self, cell, record):
        real(self, cell, record)
        count["n"] += 1
        if count["n"] >= n:
            raise KeyboardInterrupt

    monkeypatch.setattr(Journal, "add", add)


def _episodes(doc: dict) -> list:
    results = doc["results"] if "results" in doc else [doc]
    return [r["episodes"] for r in results]


def test_journal_round_trip_mismatch_and_a_torn_last_line(tmp_path: Path) -> None:
    path = tmp_path / "x.json.journal.jsonl"
    j = Journal(path, {"command": "evaluate", "seed": 0}, resume=False)
    j.add("rule", {"seed": 3, "score": float("inf"), "steps": 10})
    j.close()
    with open(path, "a", encoding="utf-8") as fh:
        fh.write('{"cell": "rule", "record": {"seed": 4, "sco')  # killed mid-line
    again = Journal(path, {"command": "evaluate", "seed": 0}, resume=True)
    assert again.done("rule") == {3: {"seed": 3, "score": float("inf"), "steps": 10}}
    again.close()
    with pytest.raises(JournalMismatch, match="different run"):
        Journal(path, {"command": "evaluate", "seed": 1}, resume=True)
    with pytest.raises(JournalMismatch, match="holds 2 episode"):
        Journal(path, {"command": "evaluate", "seed": 0}, resume=False)
    assert journal_path("out/r.json") == Path("out/r.json.journal.jsonl")
    assert jr.round_trip({"a": (1, 2)}) == {"a": [1, 2]}


def test_an_interrupted_compare_resumes_to_the_same_episodes(tmp_path: Path, monkeypatch,
                                                           capsys) -> None:
    args = ["compare", "--policies", "rule,idle", "--scenario", "random", "--episodes", "3",
            "--seed", "40"]
    ref = tmp_path / "ref.json"
    assert main([*args, "--json", str(ref)]) == 0
    assert not journal_path(ref).exists()  # finished: the journal is gone

    out = tmp_path / "out.json"
    with monkeypatch.context() as m:
        _interrupt_after(m, 4)  # rule's 3 episodes and idle's first
        assert main([*args, "--json", str(out)]) == 130
    assert not out.exists() and journal_path(out).exists()
    capsys.readouterr()
    # the same command without --resume would lose them: refused, naming the way on
    assert main([*args, "--json", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    # another command's journal is not taken for this one
    assert main([*args[:-1], "41", "--json", str(out), "--resume"]) == 2
    assert "different run" in capsys.readouterr().err

    assert main([*args, "--json", str(out), "--resume"]) == 0
    assert "resuming: 4 episode(s)" in capsys.readouterr().out
    a, b = json.loads(ref.read_text()), json.loads(out.read_text())
    assert _episodes(a) == _episodes(b)
    assert [r["summary"] for r in a["results"]] == [r["summary"] for r in b["results"]]
    resumed = [r["timing"]["summary"].get("resumed_episodes") for r in b["results"]]
    assert resumed == [3, 1]
    assert not journal_path(out).exists()


def test_resume_with_more_episodes_extends_a_run(tmp_path: Path, monkeypatch) -> None:
    base = ["evaluate", "--policy", "rule", "--scenario", "random", "--seed", "7"]
    out, ref = tmp_path / "out.json", tmp_path / "ref.json"
    with monkeypatch.context() as m:
        _interrupt_after(m, 2)  # both episodes journalled, the result not written
        assert main([*base, "--episodes", "2", "--json", str(out)]) == 130
    assert main([*base, "--episodes", "3", "--json", str(out), "--resume"]) == 0
    assert main([*base, "--episodes", "3", "--json", str(ref)]) == 0
    got, want = json.loads(out.read_text()), json.loads(ref.read_text())
    assert _episodes(got) == _episodes(want) and got["summary"] == want["summary"]
    assert got["timing"]["summary"]["resumed_episodes"] == 2


def test_an_interrupted_robustness_run_resumes(tmp_path: Path, monkeypatch, capsys) -> None:
    args = ["robustness", "--policies", "rule", "--only", "nominal,dense", "--episodes", "2",
            "--seed", "5"]
    ref, out = tmp_path / "ref.json", tmp_path / "out.json"
    assert main([*args, "--json", str(ref)]) == 0
    with monkeypatch.context() as m:
        _interrupt_after(m, 3)
        assert main([*args, "--json", str(out)]) == 130
    assert main([*args, "--json", str(out), "--resume"]) == 0
    a, b = json.loads(ref.read_text()), json.loads(out.read_text())
    assert a["cells"] == b["cells"]
    assert not journal_path(out).exists()


def test_an_interrupted_sweep_resumes(tmp_path: Path, monkeypatch) -> None:
    sweep = tmp_path / "s.yaml"
    sweep.write_text("policy: mpc\nscenario: paper-1\nepisodes: 1\n"
                     "grid: {n_steps: [160, 240]}\n")
    ref, out = tmp_path / "ref.json", tmp_path / "out.json"
    assert main(["sweep", str(sweep), "--json", str(ref)]) == 0
    with monkeypatch.context() as m:
        _interrupt_after(m, 1)  # the first point done, the second not
        assert main(["sweep", str(sweep), "--json", str(out)]) == 130
    assert main(["sweep", str(sweep), "--json", str(out), "--resume"]) == 0
    a, b = json.loads(ref.read_text()), json.loads(out.read_text())
    assert _episodes(a) == _episodes(b)
    assert [p["success"] for p in a["points"]] == [p["success"] for p in b["points"]]
