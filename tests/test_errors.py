"""Clean failures: a missing extra, an unwritable path or a bad input is one line naming it (exit
code 2), and bad observations are named (or flagged, by the MPC) instead of crashing deep down."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401
from merge_agents.rule import RulePolicy
from merge_env.observation import field_name, non_finite_fields
from merge_env.registration import RIGHT_TURN_V0
from merge_eval import cli

ROOT = Path(__file__).resolve().parent.parent
EVAL = ["evaluate", "--scenario", "paper-1", "--episodes", "1", "--json"]


def _one_line_error(capsys: pytest.CaptureFixture, argv: list[str], *needles: str) -> str:
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = int(exc.code)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.fixture
def no_torch(monkeypatch: pytest.MonkeyPatch) -> None:
    """As if the [rl] extra were not installed (an import of torch fails)."""
    monkeypatch.setitem(sys.modules, "torch", None)


@pytest.mark.parametrize("policy", ["models/ppo.zip", "ppo"])
def test_rl_policy_without_the_rl_extra_names_it(capsys, tmp_path, no_torch, policy) -> None:
    argv = ["evaluate", "--policy", str(ROOT / policy) if "/" in policy else policy,
            *EVAL[1:], str(tmp_path / "out.json")]
    _one_line_error(capsys, argv, "[rl] extra", "torch")
    assert not (tmp_path / "out.json").exists()


def test_training_without_the_rl_extra_names_it(capsys, no_torch) -> None:
    _one_line_error(capsys, ["train", "--config", "ppo"], "[rl] extra", "torch")


def _forbid_evaluation(monkeypatch: pytest.MonkeyPatch) -> None:
    import merge_eval.evaluation.fanout as evaluation

    def fail(*args, **kwargs):
        raise AssertionError("the evaluation ran before the output path was checked")

    monkeypatch.setattr(evaluation, "evaluate", fail)


def test_json_in_an_unwritable_place_fails_before_the_run(capsys, monkeypatch) -> None:
    _forbid_evaluation(monkeypatch)
    # /proc accepts no new files, even for root (a chmod-ed directory does not stop root).
    target = "/proc/merge-env-out/result.json"
    _one_line_error(capsys, ["evaluate", "--policy", "idle", *EVAL[1:], target],
                    "--json", target, "not writable")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores modes")
def test_json_in_a_read_only_directory_fails_before_the_run(capsys, monkeypatch,
                                                            tmp_path) -> None:
    _forbid_evaluation(monkeypatch)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _one_line_error(capsys, ["evaluate", "--policy", "idle", *EVAL[1:],
                                 str(ro / "out.json")], "not writable")
    finally:
        ro.chmod(0o755)


def test_json_under_a_file_fails_before_the_run(capsys, monkeypatch, tmp_path) -> None:
    _forbid_evaluation(monkeypatch)
    (tmp_path / "file").write_text("x")
    _one_line_error(capsys, ["evaluate", "--policy", "idle", *EVAL[1:],
                             str(tmp_path / "file" / "out.json")], "not a directory")


def test_field_names_cover_the_layout() -> None:
    assert field_name(0) == "ego.v_l"
    assert field_name(11) == "route.dist_to_c1"
    assert field_name(14 + 8 + 3) == "target[1].x"
    obs = np.zeros(62)
    obs[[4, 14]] = [np.nan, np.inf]
    assert non_finite_fields(obs) == ["ego.y", "target[0].present"]


def _observation() -> np.ndarray:
    env = gym.make(RIGHT_TURN_V0, scenario="paper-1")
    obs, _ = env.reset(seed=0)
    env.close()
    return obs


def test_rule_names_a_nan_ego_state() -> None:
    obs = _observation()
    obs[0] = np.nan
    with pytest.raises(ValueError, match=r"rule: .*non-finite.*ego\.v_l"):
        RulePolicy().predict(obs)


def test_rl_policy_names_a_nan_observation_before_torch_sees_it() -> None:
    from merge_agents.rl import load_rl_policy

    policy = load_rl_policy(str(ROOT / "models" / "ppo.zip"))
    obs = _observation()
    obs[3] = np.nan
    with pytest.raises(ValueError, match=r"non-finite.*ego\.x"):
        policy.predict(obs)
    with pytest.raises(ValueError, match=r"ego\.x"):
        policy.predict(np.stack([_observation(), obs]))


def test_mpc_flags_a_nan_observation_in_its_last_solve() -> None:
    from merge_agents.mpc import MPCPolicy

    policy = MPCPolicy()
    obs = _observation()
    obs[1] = np.nan
    action, _ = policy.predict(obs, episode_start=np.array([True]))
    assert np.all(np.isfinite(action))
    last = policy.last_solve
    assert last.fallback and last.invalid_observation == ("ego.v_c",)
    assert "ego.v_c" in last.fallback_reason
    policy.predict(_observation(), episode_start=np.array([True]))
    assert policy.last_solve.invalid_observation == ()


def test_step_before_reset_is_a_clear_error() -> None:
    from merge_env.env import RightTurnEnv

    env = RightTurnEnv(scenario="paper-1")
    with pytest.raises(RuntimeError, match=r"before reset"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    env.step(np.zeros(2))
