"""`merge-env evaluate --batched N` writes the records and summary the process path writes
(the same seeds; any N), and refuses the policies it cannot batch."""

from __future__ import annotations

import json

import pytest

from merge_eval.cli import main
from merge_eval.evaluation.fanout import evaluate, evaluate_batched


@pytest.mark.parametrize(("policy", "episodes"), [("idle", 10), ("rule", 5)])
def test_batched_records_equal_the_process_path(policy: str, episodes: int) -> None:
    ref = evaluate(policy, "random", episodes, seed=300, workers=1, progress=False)
    for worlds in (2, episodes):
        got = evaluate_batched(policy, "random", episodes, seed=300, worlds=worlds,
                               progress=False)
        assert got["episodes"] == ref["episodes"]
        assert got["summary"] == ref["summary"]
        assert got["timing"]["summary"]["backend"] == "batched"
        assert [e["seed"] for e in got["timing"]["episodes"]] == list(range(300, 300 + episodes))


def test_cli_batched_and_its_refusals(tmp_path, capsys) -> None:
    out = tmp_path / "idle.json"
    assert main(["evaluate", "--policy", "idle", "--scenario", "paper-1", "--episodes", "2",
                 "--batched", "2", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["episodes"][0]["seed"] == 0
    capsys.readouterr()
    for argv in (["--policy", "random", "--batched"], ["--policy", "idle", "--batched",
                                                        "--workers", "2"]):
        assert main(["evaluate", *argv, "--scenario", "random", "--episodes", "2", "--json",
                     str(tmp_path / "x.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--batched" in err[0]
