"""`merge-env robustness`: condition-file validation, and a tiny run (rule + idle, 2 episodes,
2 conditions) that writes the JSON, the table and the heat map on the same seeds."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from merge_eval.cli import main
from merge_eval.studies.robustness import conditions_from_dict, load_conditions

GOOD = {"env": "merge_env/RightTurn-v1", "scenario": "random", "episodes": 2, "seed": 7,
        "conditions": [
            {"name": "nominal"},
            {"name": "noisy-dense", "env_config": {"sensors": {"position_noise": 0.5}},
             "scenario_overrides": {"random_traffic": {"gap": [8.0, 35.0]}}},
        ]}


def test_shipped_conditions_file_is_valid() -> None:
    spec = load_conditions("default")
    names = [c.name for c in spec.conditions]
    assert names == ["nominal", "wet", "sensor-noise", "dense", "aggressive-idm", "unseen-gaps",
                     "nonreactive"]
    by = {c.name: c for c in spec.conditions}
    assert by["wet"].scenario.mu == 0.5
    assert by["sensor-noise"].env_config["sensors"]["position_noise"] > 0
    assert by["dense"].scenario.random_traffic.gap[1] < by["nominal"].scenario.random_traffic.gap[1]
    assert by["aggressive-idm"].scenario.traffic.idm.headway < 1.2
    assert by["unseen-gaps"].scenario.random_traffic.gap != (12.0, 70.0)
    # nonreactive: the random stream with the paper's targets (nobody yields), nothing else.
    nonreactive, nominal = by["nonreactive"].scenario, by["nominal"].scenario
    assert nominal.traffic.behaviour == "idm" and nonreactive.traffic.behaviour == "paper"
    assert nonreactive.name == "random+nonreactive" and by["nonreactive"].env_config is None
    assert nonreactive.replace(name="random", traffic=nominal.traffic) == nominal


@pytest.mark.parametrize(("change", "field"), [
    ({"episodes": 0}, "episodes"),
    ({"env": "merge_env/Nowhere-v9"}, "env"),
    ({"colour": "red"}, "colour"),
    ({"conditions": []}, "conditions"),
    ({"conditions": [{"name": "a", "speed": 3}]}, r"conditions\[0\].speed"),
    ({"conditions": [{"name": ""}]}, r"conditions\[0\].name"),
    ({"conditions": [{"name": "a"}, {"name": "a"}]}, "duplicate"),
    ({"conditions": [{"name": "a", "scenario": "nowhere"}]}, r"conditions\[0\].scenario"),
    ({"conditions": [{"name": "a", "scenario_overrides": {"random_traffic": {"gap": [1, 2]}}}]},
     r"conditions\[0\].scenario_overrides.random_traffic.gap"),
    ({"conditions": [{"name": "a", "scenario_overrides": {"traffic": {"idm": {"hedway": 1}}}}]},
     r"conditions\[0\].scenario_overrides.traffic.idm.hedway"),
    ({"conditions": [{"name": "a", "env_config": {"sensors": {"dropout": 2.0}}}]},
     r"conditions\[0\].env_config.sensors.dropout"),
])
def test_bad_condition_file_names_the_field(change: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        conditions_from_dict({**GOOD, **change}, "test.yaml")


def test_tiny_run_writes_json_markdown_and_figure(tmp_path: Path, capsys) -> None:
    cond = tmp_path / "cond.yaml"
    cond.write_text(yaml.safe_dump(GOOD))
    out = tmp_path / "r.json"
    md = tmp_path / "r.md"
    code = main(["robustness", "--policies", "rule,idle", "--conditions", str(cond),
                 "--json", str(out), "--markdown", str(md), "--plots", str(tmp_path / "fig")])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    cells = doc["cells"]
    assert [(c["policy"], c["condition"]) for c in cells] == [
        ("rule", "nominal"), ("idle", "nominal"), ("rule", "noisy-dense"),
        ("idle", "noisy-dense")]
    assert all(c["seeds"] == [7, 8] for c in cells)  # the same seeds in every cell
    for c in cells:
        assert {"score", "success", "collision", "comfortable"} <= set(c)
    idle = [c for c in cells if c["policy"] == "idle"]
    assert all(c["success"]["rate"] == 0.0 for c in idle)
    assert cells[2]["scenario"] == "random+noisy-dense"
    table = md.read_text()
    assert "| rule | noisy-dense |" in table and "| idle | nominal |" in table
    png = tmp_path / "fig" / "robustness.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_rejects_a_bad_condition_file_before_running(tmp_path: Path, capsys) -> None:
    cond = tmp_path / "cond.yaml"
    cond.write_text(yaml.safe_dump({**GOOD, "conditions": [{"name": "a", "mu": 0.5}]}))
    code = main(["robustness", "--policies", "rule", "--conditions", str(cond),
                 "--json", str(tmp_path / "r.json")])
    assert code == 2
    assert "conditions[0].mu" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()
    code = main(["robustness", "--policies", "rule", "--only", "nope",
                 "--json", str(tmp_path / "r.json")])
    assert code == 2 and "--only" in capsys.readouterr().err
