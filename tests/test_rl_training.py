"""Training: smoke runs of PPO and SAC under VecCheckNan, determinism, save/load/predict,
and kill -9 then --resume (the step count, normalisation and replay buffer carried on)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from rl_helpers import tiny_config, tiny_config_dict

import merge_env  # noqa: F401
from merge_agents.rl import load_rl_policy
from merge_eval.training import (
    algo_class,
    export_policy,
    latest_checkpoint,
    make_vec_env,
    train,
)

ROOT = Path(__file__).resolve().parent.parent


def _params(model) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_smoke_training_under_vec_check_nan(algo: str, tmp_path: Path) -> None:
    from stable_baselines3.common.vec_env import VecCheckNan, VecNormalize

    # Two evaluations and a checkpoint (with SAC's replay buffer, past learning_starts) in
    # 1024 steps: half the steps of the shipped tiny config, the same files and wrappers.
    cfg = tiny_config(algo, n_timesteps=1024, eval={"freq": 512, "episodes": 1})
    assert cfg.check_nan
    summary = train(cfg, tmp_path / "run", quiet=True)
    assert summary["num_timesteps"] >= 1024 and summary["complete"]
    assert summary["steps_per_s"] > 0
    run = tmp_path / "run"
    for name in ("config.yaml", "command-0.json", "eval.csv", "train.log", "summary.json",
                 "final/model.zip", "final/normalize.json", "best/model.zip"):
        assert (run / name).exists(), name
    assert "steps_per_s" in (run / "train.log").read_text()
    rows = (run / "eval.csv").read_text().splitlines()
    assert rows[0].startswith("step,wall_s,success_rate,collision_rate")
    assert len(rows) >= 3  # header + evaluations at 512 and 1024
    progress = (run / "logs" / "session_0" / "progress.csv").read_text()
    assert "eval/success_rate" in progress and "eval/min_eta" in progress
    assert list((run / "logs" / "session_0").glob("events.out.tfevents.*"))
    command = json.loads((run / "command-0.json").read_text())
    assert command["stable_baselines3"] and "argv" in command
    # the env really was wrapped: rebuild the wrapper stack the way train() does
    from merge_eval.training import wrap_normalize

    venv = wrap_normalize(cfg, make_vec_env(cfg, 0), None)
    try:
        assert isinstance(venv, VecCheckNan) and isinstance(venv.venv, VecNormalize)
    finally:
        venv.close()
    if algo == "sac":
        ck, _ = latest_checkpoint(run)
        assert (ck / "replay_buffer.pkl").exists()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_smoke_training_on_v1_with_the_shipped_reward(algo: str, tmp_path: Path) -> None:
    """configs/rl/<algo>.yaml's env section (v1, the rule terms on), at tiny scale: the reward
    the eval callback reports is the sum of the named terms, rule terms included."""
    from merge_env.registration import RIGHT_TURN_V1
    from merge_eval.training import load_train_config

    shipped = load_train_config(algo)
    weights = dataclasses.asdict(shipped.env.env_config.reward)
    cfg = tiny_config(algo, n_timesteps=1024, eval={"freq": 1024, "episodes": 1},
                      env={"id": RIGHT_TURN_V1, "env_config": {"reward": weights}})
    assert cfg.env.id == RIGHT_TURN_V1 and cfg.env.env_config.reward.overspeed > 0
    assert cfg.env.env_config.vehicle == shipped.env.env_config.vehicle  # v1's car
    summary = train(cfg, tmp_path / "run", quiet=True)
    assert summary["num_timesteps"] >= 1024 and summary["complete"]
    recorded = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert recorded["env"]["id"] == RIGHT_TURN_V1
    assert recorded["env"]["env_config"]["reward"]["accel_bounds"] == weights["accel_bounds"]
    assert recorded["env"]["env_config"]["vehicle"]["tyre_model"] == "fiala"  # not the paper's
    rows = (tmp_path / "run" / "eval.csv").read_text().splitlines()
    assert len(rows) >= 2


@pytest.mark.parametrize("algo", ["ppo", "sac", "sac-gsde"])
def test_initial_action_sets_the_untrained_mean(algo: str) -> None:
    """Also for SAC with gSDE (the shipped v1 config), whose mean ends in a Hardtanh clip."""
    from merge_eval.training import build_model, set_initial_action, wrap_normalize

    changes = {}
    if algo == "sac-gsde":
        algo, changes = "sac", {"hyperparameters": {"use_sde": True}}
    cfg = tiny_config(algo, initial_action=[0.273, -0.1], **changes)
    venv = wrap_normalize(cfg, make_vec_env(cfg, 0), None)
    try:
        model = build_model(cfg, venv)
        set_initial_action(model, algo, cfg.initial_action)
        obs = venv.reset()
        mean, _ = model.predict(obs, deterministic=True)
        np.testing.assert_allclose(mean.mean(axis=0), [0.273, -0.1], atol=0.08)
    finally:
        venv.close()


def test_vec_check_nan_raises_on_nan_actions() -> None:
    from merge_eval.training import wrap_normalize

    cfg = tiny_config("ppo")
    venv = wrap_normalize(cfg, make_vec_env(cfg, 0), None)
    try:
        venv.reset()
        with pytest.raises(ValueError, match="NaN|nan"):
            venv.step(np.full((cfg.n_envs, 2), np.nan, dtype=np.float32))
    finally:
        venv.close()


def test_same_seed_same_result(tmp_path: Path) -> None:
    # two PPO updates (2 envs x n_steps 128 each) and an evaluation at the end
    cfg = tiny_config("ppo", n_timesteps=512, eval={"freq": 512, "episodes": 1})
    a = train(cfg, tmp_path / "a", quiet=True)
    b = train(cfg, tmp_path / "b", quiet=True)
    assert a["last_eval"]["return_mean"] == b["last_eval"]["return_mean"]
    pa = _params(algo_class("ppo").load(tmp_path / "a" / "final" / "model.zip"))
    pb = _params(algo_class("ppo").load(tmp_path / "b" / "final" / "model.zip"))
    assert pa.keys() == pb.keys()
    for k in pa:
        np.testing.assert_array_equal(pa[k], pb[k], err_msg=k)
    na = json.loads((tmp_path / "a" / "final" / "normalize.json").read_text())
    nb = json.loads((tmp_path / "b" / "final" / "normalize.json").read_text())
    assert na["mean"] == nb["mean"] and na["var"] == nb["var"]
    c = train(cfg.replace(seed=4), tmp_path / "c", quiet=True)
    pc = _params(algo_class("ppo").load(tmp_path / "c" / "final" / "model.zip"))
    assert any(not np.array_equal(pa[k], pc[k]) for k in pa)
    assert c["num_timesteps"] == a["num_timesteps"]


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_save_load_predict_same_actions(algo: str, tmp_path: Path) -> None:
    from merge_agents.rl import RLPolicy
    from merge_eval.training import normalize_stats, vec_normalize_of

    # SAC: 640 steps, 70 gradient steps past learning_starts (500): trained weights to compare
    cfg = tiny_config(algo, n_timesteps=1024 if algo == "ppo" else 640, eval={"freq": 0})
    run = tmp_path / "run"
    train(cfg, run, quiet=True)
    dest = export_policy(run, tmp_path / "models" / f"{algo}.zip", "final")
    assert (tmp_path / "models" / f"{algo}.normalize.json").exists()
    assert "commands:" in (tmp_path / "models" / f"{algo}.config.yaml").read_text()
    loaded = load_rl_policy(str(dest))
    # the same model object as training left it, wrapped the same way
    model = algo_class(algo).load(run / "final" / "model.zip")
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize.load(str(run / "final" / "vecnormalize.pkl"), make_vec_env(cfg, 0))
    venv.training = False
    direct = RLPolicy(model, normalize_stats(venv))
    env = gym.make(cfg.env.id, scenario="random")  # the observation layout it was trained on
    obs, _ = env.reset(seed=11)
    batch = []
    for _ in range(30):
        a1, _ = loaded.predict(obs, deterministic=True)
        a2, _ = direct.predict(obs, deterministic=True)
        # SB3's own path: VecNormalize.normalize_obs then model.predict
        a3, _ = model.predict(venv.normalize_obs(obs[None, :]), deterministic=True)
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_allclose(a1, a3[0], rtol=0, atol=1e-6)
        assert a1.shape == (2,) and a1.dtype == np.float32
        batch.append(obs)
        obs, _, term, trunc, _ = env.step(a1)
        if term or trunc:
            obs, _ = env.reset(seed=12)
    ab, _ = loaded.predict(np.stack(batch), deterministic=True)
    assert ab.shape == (len(batch), 2)
    # What training saves from: the VecNormalize a model runs in, and a clear error without one.
    with pytest.raises(RuntimeError, match="no VecNormalize"):
        vec_normalize_of(model)
    model.set_env(venv)
    assert vec_normalize_of(model) is venv
    venv.close()
    from merge_eval.training import validate_candidates

    val = validate_candidates(run, episodes=2)
    assert val["chosen"] == "final" and "best" not in val  # no evaluation ran: no best/
    assert val["final"]["episodes"] == 2


def test_training_evaluation_is_the_evaluation_modules() -> None:
    """The callback's evaluate_suite gives the summary `merge-env evaluate` gives."""
    from merge_agents.registry import make_policy
    from merge_env.config import load_env_config, load_scenario
    from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS
    from merge_eval.evaluation.fanout import evaluate
    from merge_eval.training import evaluate_suite, headline

    ref = evaluate("rule", "random", episodes=3, seed=40, progress=False, env_id=DEFAULT_ENV_ID)
    rule = make_policy("rule", None, 0,
                       env_config=load_env_config(None, ENV_IDS.index(DEFAULT_ENV_ID)),
                       traffic=load_scenario("random").traffic)
    got = evaluate_suite(rule, "random", range(40, 43), env_id=DEFAULT_ENV_ID)
    assert got["summary"] == ref["summary"]
    assert [e["seed"] for e in got["episodes"]] == [40, 41, 42]
    head = got["headline"]
    assert head == headline(ref["summary"], ref["episodes"])
    assert head["success_rate"] == ref["summary"]["rates"]["success"]["rate"]
    assert head["return_mean"] == ref["summary"]["means"]["return"]["mean"]


def test_load_rl_policy_missing_path(tmp_path: Path) -> None:
    missing = str(tmp_path / "nope.zip")
    with pytest.raises(ValueError, match="nope.zip"):
        load_rl_policy(missing)
    lonely = tmp_path / "lonely.zip"
    lonely.write_bytes(b"PK")
    with pytest.raises(ValueError, match="lonely.normalize.json"):
        load_rl_policy(str(lonely))


def _wait_for_checkpoint(run: Path, proc: subprocess.Popen, min_step: int,
                         timeout: float = 90.0) -> int:
    t0 = time.time()
    while time.time() - t0 < timeout:
        ptr = run / "checkpoints" / "latest.json"
        if ptr.exists():
            step = json.loads(ptr.read_text())["num_timesteps"]
            if step >= min_step:
                return step
        if proc.poll() is not None:
            raise AssertionError(f"training exited early: {proc.stderr.read()}")
        time.sleep(0.1)
    raise AssertionError("no checkpoint in time")


def test_kill_9_then_resume(tmp_path: Path) -> None:
    """SAC, so that the replay buffer must survive too (PPO: test_resume_carries_step_count)."""
    algo = "sac"
    cfg_path = tmp_path / f"{algo}.yaml"
    # no gradient steps (learning_starts beyond the run) so the test stays fast
    cfg_path.write_text(yaml.safe_dump(tiny_config_dict(
        algo, n_timesteps=10**7, checkpoint_freq=500, eval={"freq": 0},
        hyperparameters={"learning_starts": 10**6})))
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), "--config", str(cfg_path),
                             "--run-dir", str(run), "--quiet"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_checkpoint(run, proc, 1000)  # the second checkpoint: one to fall back on
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    ck, meta = latest_checkpoint(run)
    step = meta["num_timesteps"]
    assert step >= 1000
    summary = train(None, run, resume=True, n_timesteps=step + 1000, quiet=True)
    assert summary == json.loads((run / "summary.json").read_text())
    assert summary["session_start_step"] == step
    assert step + 1000 <= summary["num_timesteps"] < step + 1000 + 1024
    log = (run / "train.log").read_text()
    assert f"resumed from {ck.name} at step {step}" in log
    # SB3 calls the callback before it stores the step's transition: a checkpoint holds
    # every transition but that one vec step's
    n_envs = tiny_config(algo).n_envs
    held = int(log.split("with a replay buffer of ")[1].split()[0])
    assert step // n_envs - 1 <= held <= step // n_envs
    # the command of every session is kept next to the model
    assert (run / "command-0.json").exists() and (run / "command-1.json").exists()
    assert json.loads((run / "command-1.json").read_text())["resumed_from_step"] == step


def test_resume_carries_step_count(tmp_path: Path) -> None:
    run = tmp_path / "run"
    cfg = tiny_config("ppo", n_timesteps=1024, checkpoint_freq=512, eval={"freq": 512,
                                                                          "episodes": 1})
    first = train(cfg, run, quiet=True)
    assert first["num_timesteps"] == 1024
    with pytest.raises(ValueError, match="already holds a run"):
        train(cfg, run, quiet=True)
    with pytest.raises(ValueError, match="differs from the run's config.yaml"):
        train(cfg.replace(seed=9), run, resume=True)
    second = train(None, run, resume=True, n_timesteps=2048, quiet=True)
    assert second["session_start_step"] == 1024 and second["num_timesteps"] == 2048
    model = algo_class("ppo").load(run / "final" / "model.zip")
    assert model.num_timesteps == 2048
    # the evaluation log continues: one row per evaluation step, in order
    steps = [int(r.split(",")[0]) for r in (run / "eval.csv").read_text().splitlines()[1:]]
    assert steps == sorted(steps) and steps[-1] == 2048 and 1024 in steps
