"""Configuration: shipped files load; a bad value raises ValueError naming the dotted field."""

from __future__ import annotations

import math

import pytest
import yaml

from merge_env.config import (
    EnvConfig,
    RandomTraffic,
    Scenario,
    TargetSpec,
    config_dir,
    from_dict,
    load_env_config,
    load_scenario,
    scenario_names,
)
from merge_env.dynamics import VehicleParams

BAD_SCENARIOS = [
    # wrong types
    pytest.param({"time_limit": "20"}, "scenario.time_limit", id="type-time_limit"),
    pytest.param({"name": 5}, "scenario.name", id="type-name"),
    pytest.param({"traffic": {"sigma_x2": "big"}}, "scenario.traffic.sigma_x2",
                 id="type-sigma_x2"),
    pytest.param({"traffic": {"behaviour": 3}}, "scenario.traffic.behaviour", id="type-behaviour"),
    pytest.param({"traffic": 3}, "scenario.traffic", id="type-traffic-not-a-mapping"),
    pytest.param({"ego": {"v_l": [1.0]}}, "scenario.ego.v_l", id="type-ego-v_l"),
    pytest.param({"targets": 3}, "scenario.targets", id="type-targets-not-a-list"),
    pytest.param({"targets": [{"x": "far"}]}, "scenario.targets[0].x", id="type-target-x"),
    pytest.param({"targets": [{"x": -40.0}, {"x": True}]}, "scenario.targets[1].x",
                 id="type-target-bool"),
    pytest.param({"random_traffic": {"count": 2.5}}, "scenario.random_traffic.count",
                 id="type-count-float"),
    pytest.param({"random_traffic": {"count": True}}, "scenario.random_traffic.count",
                 id="type-count-bool"),
    pytest.param({"random_traffic": {"gap": [10.0, 20.0, 30.0]}}, "scenario.random_traffic.gap",
                 id="type-gap-length"),
    # negative counts
    pytest.param({"random_traffic": {"count": -1}}, "scenario.random_traffic.count",
                 id="negative-count"),
    # unknown keys, at every depth
    pytest.param({"colour": "red"}, "scenario.colour", id="unknown-top"),
    pytest.param({"traffic": {"sigma": 1.0}}, "scenario.traffic.sigma", id="unknown-traffic"),
    pytest.param({"traffic": {"idm": {"accel": 1.0}}}, "scenario.traffic.idm.accel",
                 id="unknown-idm"),
    pytest.param({"ego": {"randomize": {"z": [0.0, 1.0]}}}, "scenario.ego.randomize.z",
                 id="unknown-randomize"),
    pytest.param({"targets": [{"x": -40.0, "lane": 2}]}, "scenario.targets[0].lane",
                 id="unknown-target"),
    # out of range
    pytest.param({"time_limit": 0.0}, "scenario.time_limit", id="range-time_limit"),
    pytest.param({"traffic": {"sigma_x2": -1.0}}, "scenario.traffic.sigma_x2",
                 id="range-sigma_x2"),
    pytest.param({"traffic": {"sigma_y2": math.nan}}, "scenario.traffic.sigma_y2",
                 id="range-sigma_y2-nan"),
    pytest.param({"traffic": {"behaviour": "aggressive"}}, "scenario.traffic.behaviour",
                 id="range-behaviour"),
    pytest.param({"traffic": {"idm": {"a_max": 0.0}}}, "scenario.traffic.idm.a_max",
                 id="range-idm-a_max"),
    pytest.param({"ego": {"y": 5.0}}, "scenario.ego.y", id="range-ego-y"),
    pytest.param({"ego": {"randomize": {"v_l": [0.0, 99.0]}}}, "scenario.ego.randomize.v_l",
                 id="range-randomize-v_l"),
    pytest.param({"random_traffic": {"gap": [50.0, 10.0]}}, "scenario.random_traffic.gap",
                 id="range-gap-reversed"),
    pytest.param({"random_traffic": {"count": 1000}}, "scenario.random_traffic.count",
                 id="range-count"),
    pytest.param({"targets": [{"x": 0.0, "speed": -3.0}]}, "scenario.targets[0].speed",
                 id="range-target-speed"),
    # missing required field
    pytest.param({"targets": [{"speed": 10.0}]}, "scenario.targets[0].x", id="missing-target-x"),
]

BAD_ENV_CONFIGS = [
    pytest.param({"dt": "0.1"}, "env_config.dt", id="type-dt"),
    pytest.param({"n_target_slots": 2.0}, "env_config.n_target_slots", id="type-slots"),
    pytest.param({"n_target_slots": -2}, "env_config.n_target_slots", id="negative-slots"),
    pytest.param({"prediction_samples": -16}, "env_config.prediction_samples",
                 id="negative-samples"),
    pytest.param({"integrator": "leapfrog"}, "env_config.integrator", id="range-integrator"),
    pytest.param({"substep": 0.003}, "env_config.substep", id="range-substep-divisor"),
    pytest.param({"sensing_radius": -5.0}, "env_config.sensing_radius", id="range-sensing"),
    pytest.param({"x_goal": 500.0}, "env_config.x_goal", id="range-x_goal"),
    pytest.param({"foo": 1}, "env_config.foo", id="unknown-top"),
    pytest.param({"vehicle": {"mass": "heavy"}}, "env_config.vehicle.mass", id="type-mass"),
    pytest.param({"vehicle": {"mass": -1.0}}, "env_config.vehicle.mass", id="range-mass"),
    pytest.param({"vehicle": {"c_f": math.inf}}, "env_config.vehicle.c_f", id="range-c_f-inf"),
    pytest.param({"vehicle": {"force_min": 5.0}}, "env_config.vehicle.force_min",
                 id="range-force_min"),
    pytest.param({"vehicle": {"steer_max": 2.0}}, "env_config.vehicle.steer_max",
                 id="range-steer_max"),
    pytest.param({"vehicle": {"wheels": 4}}, "env_config.vehicle.wheels", id="unknown-vehicle"),
    pytest.param({"reward": {"collision": -10.0}}, "env_config.reward.collision",
                 id="range-reward"),
    pytest.param({"reward": {"progress": "lots"}}, "env_config.reward.progress",
                 id="type-reward"),
    pytest.param({"reward": {"bonus": 1.0}}, "env_config.reward.bonus", id="unknown-reward"),
    pytest.param({"reward": [1.0]}, "env_config.reward", id="type-reward-not-a-mapping"),
]


def _assert_names(exc: pytest.ExceptionInfo, field: str) -> None:
    message = str(exc.value)
    assert message.startswith(field), f"{message!r} does not start with the field {field!r}"
    rest = message[len(field):]
    assert not (rest[:1].isalnum() or rest[:1] in "_["), f"{message!r} names a longer field"


@pytest.mark.parametrize(("change", "field"), BAD_SCENARIOS)
def test_bad_scenario_mapping_names_the_field(change, field):
    with pytest.raises(ValueError) as exc:
        load_scenario({"name": "bad", **change})
    _assert_names(exc, field)


@pytest.mark.parametrize(("change", "field"), BAD_SCENARIOS)
def test_bad_scenario_yaml_names_the_field(change, field, tmp_path):
    data = yaml.safe_load((config_dir() / "scenarios" / "paper-1.yaml").read_text("utf-8"))
    data.update(change)  # a shipped scenario with one bad entry
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ValueError) as exc:
        load_scenario(path)
    _assert_names(exc, field)


@pytest.mark.parametrize(("change", "field"), BAD_ENV_CONFIGS)
def test_bad_env_config_mapping_names_the_field(change, field):
    with pytest.raises(ValueError) as exc:
        load_env_config(change)
    _assert_names(exc, field)


@pytest.mark.parametrize(("change", "field"), BAD_ENV_CONFIGS[:6] + BAD_ENV_CONFIGS[9:12])
def test_bad_env_config_yaml_names_the_field(change, field, tmp_path):
    path = tmp_path / "env.yaml"
    path.write_text(yaml.safe_dump(change), encoding="utf-8")
    with pytest.raises(ValueError) as exc:
        load_env_config(path)
    _assert_names(exc, field)


def test_env_constructor_reports_bad_configs(make_env):
    with pytest.raises(ValueError) as exc:
        make_env("paper-1", env_config={"vehicle": {"mass": 0.0}})
    _assert_names(exc, "env_config.vehicle.mass")
    with pytest.raises(ValueError) as exc:
        make_env({"name": "x", "traffic": {"sigma_x2": -3.0}})
    _assert_names(exc, "scenario.traffic.sigma_x2")


def test_unknown_scenario_name_lists_the_registered_ones():
    with pytest.raises(ValueError, match="paper-1"):
        load_scenario("paper-3")


def test_direct_construction_validates_ranges():
    with pytest.raises(ValueError, match="^dt"):
        EnvConfig(dt=-0.1)
    with pytest.raises(ValueError, match="^count"):
        RandomTraffic(count=-1)
    with pytest.raises(ValueError, match="^speed"):
        TargetSpec(x=0.0, speed=-1.0)
    with pytest.raises(ValueError, match="^mass"):
        VehicleParams(mass=-5.0)
    with pytest.raises(ValueError, match="^speed"):
        load_scenario("paper-1").with_target(0, speed=-2.0)
    with pytest.raises(ValueError, match="^time_limit"):
        load_scenario("paper-1").replace(time_limit=-1.0)


def test_shipped_scenarios_load_with_the_paper_values():
    assert {"paper-1", "paper-2", "paper-1-empty", "random"} <= set(scenario_names())
    for name in scenario_names():
        assert load_scenario(name).name == name
    p1, p2 = load_scenario("paper-1"), load_scenario("paper-2")
    assert [t.x for t in p1.targets] == [-43.0, -56.0]
    assert [t.x for t in p2.targets] == [-43.0, -78.0]
    for sc in (p1, p2, load_scenario("paper-1-empty")):
        assert (sc.ego.x, sc.ego.y, sc.ego.v_l, sc.ego.v_c) == (0.3, -15.5, 9.3, 0.01)
        assert (sc.traffic.sigma_x2, sc.traffic.sigma_y2) == (3.0, 0.707)
    assert load_scenario("paper-1-empty").targets == ()
    rnd = load_scenario("random")
    assert rnd.random_traffic is not None and rnd.random_traffic.count > 0
    assert rnd.ego.randomize is not None


def test_good_mappings_build_typed_nested_configs():
    cfg = load_env_config({"dt": 0.1, "vehicle": {"mass": 2000}, "reward": {"time": 0}})
    assert isinstance(cfg.vehicle, VehicleParams) and cfg.vehicle.mass == 2000.0
    assert isinstance(cfg.vehicle.mass, float) and cfg.reward.time == 0.0
    sc = from_dict(Scenario, {"targets": [{"x": -10}], "random_traffic": None})
    assert sc.targets == (TargetSpec(x=-10.0),) and sc.random_traffic is None
    assert load_scenario(sc) is sc
    assert load_env_config(None) == EnvConfig()
    assert load_scenario({"name": "same", **{}}) == Scenario(name="same")
