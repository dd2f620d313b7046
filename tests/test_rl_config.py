"""RL training configuration: shipped configs load, bad keys and values name the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rl_helpers import tiny_config_dict

from merge_eval.training import (
    OffPolicyHyperparameters,
    PPOHyperparameters,
    dump_config,
    load_train_config,
    train_config_from_dict,
)

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_shipped_configs_load(name: str) -> None:
    cfg = load_train_config(name)
    assert cfg.algo == name
    assert cfg.env.scenario == "random"
    hp_type = PPOHyperparameters if name == "ppo" else OffPolicyHyperparameters
    assert isinstance(cfg.hyperparameters, hp_type)
    assert cfg.normalize.norm_obs
    # the RL reward overrides reach the env config
    assert cfg.env.env_config.reward.success == 20.0
    # the resolved dump round-trips
    again = train_config_from_dict(yaml.safe_load(dump_config(cfg)), "dump")
    assert again == cfg


@pytest.mark.parametrize(("change", "needle"), [
    ({"n_envs": 0}, "n_envs must be an integer in [1, 256]"),
    ({"algo": "dqn"}, "algo must be one of"),
    ({"vec_env": "ray"}, "vec_env must be one of"),
    ({"learning_rat": 1e-3}, "learning_rat: unknown key(s)"),
    ({"hyperparameters": {"gamma": 1.5}}, "gamma must be a finite number in [0.0, 1.0]"),
    ({"hyperparameters": {"n_step": 64}}, "hyperparameters.n_step: unknown key(s)"),
    ({"hyperparameters": {"batch_size": 100}}, "batch_size must divide n_steps * n_envs"),
    ({"env": {"scenario": "nowhere"}}, "env.scenario"),
    ({"env": {"id": "merge_env/Nowhere-v9"}}, "env.id must be one of ['merge_env/RightTurn-v0'"),
    ({"env": {"env_config": {"reward": {"succes": 1.0}}}},
     "env.env_config.reward.succes: unknown key(s)"),
    ({"env": {"env_config": {"reward": {"collision": -1.0}}}}, "collision must be"),
    ({"eval": {"episodes": 0}}, "eval.episodes must be an integer in [1, 10000]"),
])
def test_bad_config_names_the_field(change: dict, needle: str) -> None:
    with pytest.raises(ValueError) as err:
        train_config_from_dict(tiny_config_dict("ppo", **change), "cfg.yaml")
    assert needle in str(err.value)
    assert str(err.value).startswith("cfg.yaml: ")


def test_env_id_is_a_registered_id_and_reaches_gym_make() -> None:
    from merge_env.registration import ENV_IDS
    from merge_eval.training import DEFAULT_ENV_ID, EnvSection, make_env_fn

    assert DEFAULT_ENV_ID in ENV_IDS
    for name in ("ppo", "sac"):
        # the shipped configs name their env explicitly
        data = yaml.safe_load((ROOT / "configs" / "rl" / f"{name}.yaml").read_text())
        assert data["env"]["id"] in ENV_IDS
        assert load_train_config(name).env.id == data["env"]["id"]
    assert EnvSection().id == DEFAULT_ENV_ID
    env = make_env_fn(EnvSection(scenario="paper-1"))()
    try:
        assert env.unwrapped.spec.id == DEFAULT_ENV_ID
    finally:
        env.close()


def test_sac_hyperparameters_are_checked() -> None:
    with pytest.raises(ValueError, match="ent_coef must be"):
        train_config_from_dict(tiny_config_dict("sac", hyperparameters={"ent_coef": "often"}))
    with pytest.raises(ValueError, match="gradient_steps must be -1 or"):
        train_config_from_dict(tiny_config_dict("sac", hyperparameters={"gradient_steps": 0}))


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_cli_errors_are_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Each bad input is one line and exit 2: the train command in this process, and train.py
    itself once (the script is a two-line alias of ``merge-env train``)."""
    from merge_eval.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(tiny_config_dict("ppo", n_envs=-2)))
    cases = [
        (["--config", str(bad)], "n_envs must be an integer in [1, 256], got -2"),
        (["--config", "nope"], "config must be one of"),
        (["--config", "ppo", "--n-envs", "0"], "--n-envs must be >= 1, got 0"),
        (["--resume", str(tmp_path / "missing")], "no such run directory"),
    ]
    monkeypatch.chdir(tmp_path)
    for args, needle in cases:
        capsys.readouterr()
        rc = main(["train", *args])
        err = capsys.readouterr().err
        assert rc == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], (args, err)
    out = _cli(cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "one of --config NAME|YAML or --resume DIR is required" in lines[0]


def test_curriculum_schedule_and_wrapper() -> None:
    from merge_eval.training import CurriculumConfig, make_env_fn

    cur = CurriculumConfig(offroad_margin_start=6.0, anneal_steps=1000)
    assert cur.margin(0, 0.5) == 6.0
    assert cur.margin(500, 0.5) == pytest.approx(3.25)
    assert cur.margin(1000, 0.5) == 0.5 and cur.margin(10**6, 0.5) == 0.5
    assert CurriculumConfig().margin(0, 0.5) == 0.5
    with pytest.raises(ValueError, match="offroad_margin_start must be"):
        CurriculumConfig(offroad_margin_start=-1.0)
    cfg = load_train_config("ppo")
    env = make_env_fn(cfg.env)()
    try:
        env.set_offroad_margin(4.0)
        assert env.unwrapped.config.offroad_margin == 4.0
        # only the margin changes: the reward weights of the config stay
        assert env.unwrapped.config.reward == cfg.env.env_config.reward
        env.set_traffic_count(2)
        env.reset(seed=5)
        assert env.unwrapped.target_states.shape[0] == 2
        env.set_traffic_count(8)
        env.reset(seed=5)
        assert env.unwrapped.target_states.shape[0] == 8
    finally:
        env.close()
    cur = CurriculumConfig(traffic_count_start=1, anneal_steps=700)
    assert [cur.traffic_count(s, 8) for s in (0, 100, 350, 699, 700)] == [1, 2, 4, 8, 8]
