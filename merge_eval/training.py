"""Training RL agents (PPO, SAC, TD3) on RightTurn-v0 with stable-baselines3.

The configuration is rl-zoo style YAML (``configs/rl/<algo>.yaml``), validated into frozen
dataclasses by :func:`merge_env.config.from_dict`, so an unknown key or a value out of range is
an error naming the field. One run lives in one directory::

    RUN/config.yaml           resolved configuration (every default filled in)
    RUN/command.json          argv, cwd, git commit, versions, start time (one per session)
    RUN/checkpoints/step_N/   model.zip, vecnormalize.pkl (+ replay_buffer.pkl for off-policy)
    RUN/checkpoints/latest.json   pointer to the newest complete checkpoint (atomic)
    RUN/eval.csv              evaluation callback: success, collision rate, min_eta, ...
    RUN/logs/session_K/       SB3 logger: progress.csv and TensorBoard events
    RUN/train.log             one line per log interval, with steps_per_s
    RUN/best/, RUN/final/     model.zip + normalize.json (observation normalisation)
    RUN/summary.json          totals of the run (atomic)

A run that died (even under ``kill -9``) continues with ``--resume RUN``: the newest checkpoint
is loaded with its step count, normalisation statistics and, for SAC/TD3, its replay buffer.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from merge_env.config import EnvConfig, config_dir, from_dict, load_scenario
from merge_env.registration import RIGHT_TURN_V0
from merge_env.validation import finite as _num_in
from merge_env.validation import integer as _int_in
from merge_env.validation import one_of as _one_of
from merge_env.validation import require as _check
from merge_eval.io import write_json_atomic, write_text_atomic

ALGOS = ("ppo", "sac", "td3")
OFF_POLICY = ("sac", "td3")
ENV_ID = RIGHT_TURN_V0
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")


# --------------------------------------------------------------------------- validation


def _net_arch(name: str, value: tuple[int, ...]) -> None:
    _check(1 <= len(value) <= 6 and all(isinstance(v, int) and 1 <= v <= 4096 for v in value),
           name, "a list of 1 to 6 layer widths in [1, 4096]", list(value))


def _ent_coef(name: str, value: str) -> None:
    if value == "auto" or value.startswith("auto_"):
        rest = value[5:] or "1"
    else:
        rest = value
    try:
        ok = float(rest) > 0 or (value == rest and float(rest) == 0)
    except ValueError:
        ok = False
    _check(ok, name, "'auto', 'auto_<initial value>' or a number >= 0 (as a string)", value)


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class PPOHyperparameters:
    """stable_baselines3.PPO arguments (see its docs); ``net_arch`` etc. go to policy_kwargs."""

    learning_rate: float = 3e-4
    lr_schedule: str = "constant"  # "constant" or "linear" (decays to 0 at n_timesteps)
    n_steps: int = 512  # per env, per rollout
    batch_size: int = 256
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None
    net_arch: tuple[int, ...] = (256, 256)
    activation_fn: str = "tanh"
    log_std_init: float = 0.0
    ortho_init: bool = True

    def __post_init__(self) -> None:
        _num_in("learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        _one_of("lr_schedule", self.lr_schedule, ("constant", "linear"))
        _int_in("n_steps", self.n_steps, 2, 100_000)
        _int_in("batch_size", self.batch_size, 2, 1_000_000)
        _int_in("n_epochs", self.n_epochs, 1, 1000)
        _num_in("gamma", self.gamma, 0.0, 1.0)
        _num_in("gae_lambda", self.gae_lambda, 0.0, 1.0)
        _num_in("clip_range", self.clip_range, 0.0, 10.0, lo_open=True)
        _num_in("ent_coef", self.ent_coef, 0.0, 10.0)
        _num_in("vf_coef", self.vf_coef, 0.0, 100.0)
        _num_in("max_grad_norm", self.max_grad_norm, 0.0, 1e6, lo_open=True)
        if self.target_kl is not None:
            _num_in("target_kl", self.target_kl, 0.0, 10.0, lo_open=True)
        _net_arch("net_arch", self.net_arch)
        _one_of("activation_fn", self.activation_fn, ACTIVATIONS)
        _num_in("log_std_init", self.log_std_init, -20.0, 5.0)


@dataclass(frozen=True)
class OffPolicyHyperparameters:
    """stable_baselines3.SAC / TD3 arguments; SAC-only fields are ignored by TD3 and back."""

    learning_rate: float = 3e-4
    lr_schedule: str = "constant"
    buffer_size: int = 300_000
    learning_starts: int = 5_000
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.99
    train_freq: int = 1  # in vec-env steps (each is n_envs transitions)
    gradient_steps: int = 1  # per train_freq; -1 = as many as transitions collected
    net_arch: tuple[int, ...] = (256, 256)
    activation_fn: str = "relu"
    # SAC
    ent_coef: str = "auto"  # "auto", "auto_0.1" (learned, initial 0.1) or a fixed number
    target_entropy: str = "auto"  # "auto" (-dim(A)) or a number
    use_sde: bool = False
    # TD3
    action_noise_std: float = 0.1  # Gaussian exploration noise (fraction of the [-1, 1] range)
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5

    def __post_init__(self) -> None:
        _num_in("learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        _one_of("lr_schedule", self.lr_schedule, ("constant", "linear"))
        _int_in("buffer_size", self.buffer_size, 1_000, 20_000_000)
        _int_in("learning_starts", self.learning_starts, 0, 10_000_000)
        _int_in("batch_size", self.batch_size, 2, 100_000)
        _num_in("tau", self.tau, 0.0, 1.0, lo_open=True)
        _num_in("gamma", self.gamma, 0.0, 1.0)
        _int_in("train_freq", self.train_freq, 1, 100_000)
        _check(isinstance(self.gradient_steps, int) and (self.gradient_steps == -1
               or 1 <= self.gradient_steps <= 10_000), "gradient_steps",
               "-1 or an integer in [1, 10000]", self.gradient_steps)
        _net_arch("net_arch", self.net_arch)
        _one_of("activation_fn", self.activation_fn, ACTIVATIONS)
        _ent_coef("ent_coef", self.ent_coef)
        if self.target_entropy != "auto":
            try:
                float(self.target_entropy)
            except ValueError:
                _check(False, "target_entropy", "'auto' or a number (as a string)",
                       self.target_entropy)
        _num_in("action_noise_std", self.action_noise_std, 0.0, 10.0)
        _int_in("policy_delay", self.policy_delay, 1, 100)
        _num_in("target_policy_noise", self.target_policy_noise, 0.0, 10.0)
        _num_in("target_noise_clip", self.target_noise_clip, 0.0, 10.0)


HYPERPARAMETERS: dict[str, type] = {
    "ppo": PPOHyperparameters, "sac": OffPolicyHyperparameters, "td3": OffPolicyHyperparameters,
}


@dataclass(frozen=True)
class NormalizeConfig:
    """VecNormalize: running mean/variance of the observation (saved with the model)."""

    norm_obs: bool = True
    norm_reward: bool = False  # return-based reward scaling (training only)
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    def __post_init__(self) -> None:
        _num_in("clip_obs", self.clip_obs, 0.0, 1e6, lo_open=True)
        _num_in("clip_reward", self.clip_reward, 0.0, 1e6, lo_open=True)


@dataclass(frozen=True)
class EvalConfig:
    """The evaluation callback: deterministic episodes on fixed seeds, every ``freq`` steps.

    The seeds start at ``seed_start`` (far from the 0..199 benchmark suite, so the best-model
    selection never sees the test seeds)."""

    freq: int = 50_000  # [env steps, all envs together]; 0 disables
    episodes: int = 40
    seed_start: int = 100_000
    scenario: str | None = None  # default: the training scenario

    def __post_init__(self) -> None:
        _int_in("freq", self.freq, 0, 10**10)
        _int_in("episodes", self.episodes, 1, 10_000)
        _int_in("seed_start", self.seed_start, 0, 2**31 - 1)


@dataclass(frozen=True)
class EnvSection:
    """The env, exactly as ``gym.make(ENV_ID, scenario=..., env_config=...)`` takes it.

    ``env_config`` overrides EnvConfig fields (e.g. ``reward:`` weights); everything not given
    keeps the env's default, and the resolved config records all of them."""

    id: str = ENV_ID
    scenario: str = "random"
    env_config: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        _one_of("id", self.id, (ENV_ID,))
        try:
            load_scenario(self.scenario)
        except ValueError as exc:
            raise ValueError(f"scenario: {exc}") from None


@dataclass(frozen=True)
class CurriculumConfig:
    """Training-only schedule of the off-road termination margin (docs/reward.md).

    Early in training the car leaves the lane all the time; ending those episodes at once
    teaches the agent to stop short of the turn (the "freeze" optimum). With a wide margin
    it stays in the episode and the dense ``lateral`` term teaches it to steer back. The
    margin shrinks linearly from ``offroad_margin_start`` to the env's ``offroad_margin``
    (the benchmark value) over ``anneal_steps``; evaluation always uses the benchmark value."""

    offroad_margin_start: float | None = None  # [m]; None = no margin curriculum
    traffic_count_start: int | None = None  # targets in the stream; None = no traffic curriculum
    anneal_steps: int = 0  # [env steps]
    update_every: int = 10_000  # [env steps]

    def __post_init__(self) -> None:
        if self.offroad_margin_start is not None:
            _num_in("offroad_margin_start", self.offroad_margin_start, 0.0, 10.0)
        if self.traffic_count_start is not None:
            _int_in("traffic_count_start", self.traffic_count_start, 0, 64)
        _int_in("anneal_steps", self.anneal_steps, 0, 10**10)
        _int_in("update_every", self.update_every, 1, 10**10)

    def margin(self, step: int, final: float) -> float:
        if self.offroad_margin_start is None or step >= self.anneal_steps:
            return final
        frac = step / self.anneal_steps
        return self.offroad_margin_start + (final - self.offroad_margin_start) * frac

    def traffic_count(self, step: int, final: int) -> int:
        if self.traffic_count_start is None or step >= self.anneal_steps:
            return final
        frac = step / self.anneal_steps
        return int(round(self.traffic_count_start + (final - self.traffic_count_start) * frac))


@dataclass(frozen=True)
class TrainConfig:
    """One training run (rl-zoo style)."""

    algo: str
    n_timesteps: int
    seed: int = 0
    n_envs: int = 8
    policy: str = "MlpPolicy"
    vec_env: str = "dummy"  # "dummy" (one process) or "subproc" (one process per env)
    torch_threads: int = 1
    device: str = "cpu"
    check_nan: bool = True  # wrap the vec env in VecCheckNan(raise_exception=True)
    checkpoint_freq: int = 50_000  # [env steps]
    keep_checkpoints: int = 2
    log_interval_s: float = 30.0  # train.log line / steps_per_s every this many seconds
    max_minutes: float | None = None  # wall-clock budget of one session (stops cleanly)
    # mean of the untrained policy in normalised action units (the bias of the last layer);
    # [0.273, 0] is zero tyre force and straight wheels (action 0 brakes at -3000 N per tyre)
    initial_action: tuple[float, float] | None = None
    env: EnvSection = field(default_factory=EnvSection)
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    hyperparameters: Any = None  # PPOHyperparameters | OffPolicyHyperparameters

    def __post_init__(self) -> None:
        _one_of("algo", self.algo, ALGOS)
        _int_in("n_timesteps", self.n_timesteps, 1, 10**10)
        _int_in("seed", self.seed, 0, 2**31 - 1)
        _int_in("n_envs", self.n_envs, 1, 256)
        _one_of("policy", self.policy, ("MlpPolicy",))
        _one_of("vec_env", self.vec_env, ("dummy", "subproc"))
        _int_in("torch_threads", self.torch_threads, 1, 64)
        _one_of("device", self.device, ("cpu", "auto", "cuda"))
        _int_in("checkpoint_freq", self.checkpoint_freq, 1, 10**10)
        _int_in("keep_checkpoints", self.keep_checkpoints, 1, 1000)
        _num_in("log_interval_s", self.log_interval_s, 0.0, 86400.0, lo_open=True)
        if self.max_minutes is not None:
            _num_in("max_minutes", self.max_minutes, 0.0, 1e6, lo_open=True)
        if self.initial_action is not None:
            for i, a in enumerate(self.initial_action):
                _num_in(f"initial_action[{i}]", a, -0.95, 0.95)
        hp = self.hyperparameters
        if hp is None:
            object.__setattr__(self, "hyperparameters", HYPERPARAMETERS[self.algo]())
        elif not isinstance(hp, HYPERPARAMETERS[self.algo]):
            raise ValueError(f"hyperparameters must be {HYPERPARAMETERS[self.algo].__name__} "
                             f"for algo {self.algo!r}, got {type(hp).__name__}")
        if self.algo == "ppo":
            hp = self.hyperparameters
            if (hp.n_steps * self.n_envs) % hp.batch_size:
                raise ValueError(
                    f"hyperparameters.batch_size must divide n_steps * n_envs = "
                    f"{hp.n_steps * self.n_envs}, got {hp.batch_size}")

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)


def train_config_from_dict(data: Any, source: str = "config") -> TrainConfig:
    """Validate a mapping into a :class:`TrainConfig`; errors name ``source`` and the field."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: must be a mapping, got {type(data).__name__}")
    data = dict(data)
    hp = data.pop("hyperparameters", None) or {}
    algo = data.get("algo")
    try:
        _one_of("algo", algo, ALGOS)
        hyper = from_dict(HYPERPARAMETERS[algo], hp, "hyperparameters")
        return dataclasses.replace(from_dict(TrainConfig, data), hyperparameters=hyper)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def load_train_config(spec: str | Path) -> TrainConfig:
    """``configs/rl/<name>.yaml`` by name (``ppo``, ``sac``) or a YAML path."""
    text = str(spec)
    path = Path(text)
    if not (text.endswith((".yaml", ".yml")) and path.exists()):
        path = config_dir() / "rl" / f"{text}.yaml"
        if not path.exists():
            names = sorted(p.stem for p in (config_dir() / "rl").glob("*.yaml"))
            raise ValueError(f"config must be one of {names} or a YAML file, got {text!r}")
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    return train_config_from_dict(data, str(path))


def config_to_dict(cfg: Any) -> Any:
    """Plain YAML-able data of a (nested) config dataclass."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (tuple, list)):
        return [config_to_dict(v) for v in cfg]
    return cfg


def dump_config(cfg: TrainConfig) -> str:
    return yaml.safe_dump(config_to_dict(cfg), sort_keys=False)


# --------------------------------------------------------------------------- env construction


def make_env_fn(section: EnvSection, seed: int | None = None):
    """A picklable thunk building one env (for DummyVecEnv / SubprocVecEnv)."""
    return _EnvFactory(section.id, section.scenario, section.env_config, seed)


@dataclass
class _EnvFactory:
    env_id: str
    scenario: str
    env_config: EnvConfig
    seed: int | None

    def __call__(self):
        import gymnasium as gym

        import merge_env  # noqa: F401  (registers the id in a fresh subprocess)

        env = CurriculumWrapper(gym.make(self.env_id, scenario=self.scenario,
                                         env_config=self.env_config))
        if self.seed is not None:
            env.reset(seed=self.seed)
        return env


def _gym_wrapper_base():
    import gymnasium as gym

    return gym.Wrapper


class CurriculumWrapper(_gym_wrapper_base()):
    """Lets the training loop change the env's off-road margin and the number of targets in
    the random stream (through ``env_method``); both take effect at the next reset."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self._base_scenario = env.unwrapped.scenario
        self._scenario = None

    def set_offroad_margin(self, margin: float) -> None:
        base = self.env.unwrapped
        if base.config.offroad_margin != margin:
            base.config = dataclasses.replace(base.config, offroad_margin=float(margin))

    def set_traffic_count(self, count: int) -> None:
        sc = self._base_scenario
        if sc.random_traffic is None:
            raise ValueError(f"scenario {sc.name!r} has no random_traffic to schedule")
        self._scenario = (None if count == sc.random_traffic.count else sc.replace(
            random_traffic=dataclasses.replace(sc.random_traffic, count=int(count))))

    def reset(self, **kwargs):
        options = dict(kwargs.pop("options", None) or {})
        if "scenario" not in options:
            options["scenario"] = self._scenario or self._base_scenario
        return self.env.reset(options=options, **kwargs)


def make_vec_env(cfg: TrainConfig, seed: int):
    """n_envs copies of the env in a DummyVecEnv/SubprocVecEnv, monitored (episode stats)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    fns = [make_env_fn(cfg.env) for _ in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns) if cfg.vec_env == "subproc" else DummyVecEnv(fns)
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("success", "collision", "offroad"))


def _wrap_normalize(cfg: TrainConfig, venv, stats_path: Path | None):
    from stable_baselines3.common.vec_env import VecCheckNan, VecNormalize

    if stats_path is not None:
        venv = VecNormalize.load(str(stats_path), venv)
        venv.training = True
    else:
        n = cfg.normalize
        venv = VecNormalize(venv, norm_obs=n.norm_obs, norm_reward=n.norm_reward,
                            clip_obs=n.clip_obs, clip_reward=n.clip_reward,
                            gamma=cfg.hyperparameters.gamma)
    if cfg.check_nan:
        venv = VecCheckNan(venv, raise_exception=True, warn_once=False)
    return venv


def _activation(name: str):
    import torch.nn as nn

    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[name]


def _schedule(lr: float, kind: str):
    if kind == "linear":
        return lambda progress_remaining: lr * progress_remaining
    return lr


def build_model(cfg: TrainConfig, venv, tensorboard_log: str | None = None):
    """The SB3 algorithm object described by ``cfg`` on ``venv``."""
    from stable_baselines3 import PPO, SAC, TD3

    hp = cfg.hyperparameters
    common = dict(policy=cfg.policy, env=venv, seed=cfg.seed, device=cfg.device, verbose=0,
                  tensorboard_log=tensorboard_log, gamma=hp.gamma,
                  learning_rate=_schedule(hp.learning_rate, hp.lr_schedule))
    if cfg.algo == "ppo":
        pk = dict(net_arch=dict(pi=list(hp.net_arch), vf=list(hp.net_arch)),
                  activation_fn=_activation(hp.activation_fn), log_std_init=hp.log_std_init,
                  ortho_init=hp.ortho_init)
        return PPO(**common, n_steps=hp.n_steps, batch_size=hp.batch_size, n_epochs=hp.n_epochs,
                   gae_lambda=hp.gae_lambda, clip_range=hp.clip_range, ent_coef=hp.ent_coef,
                   vf_coef=hp.vf_coef, max_grad_norm=hp.max_grad_norm, target_kl=hp.target_kl,
                   policy_kwargs=pk)
    pk = dict(net_arch=list(hp.net_arch), activation_fn=_activation(hp.activation_fn))
    off = dict(buffer_size=hp.buffer_size, learning_starts=hp.learning_starts,
               batch_size=hp.batch_size, tau=hp.tau, train_freq=hp.train_freq,
               gradient_steps=hp.gradient_steps, policy_kwargs=pk)
    if cfg.algo == "sac":
        ent = hp.ent_coef if hp.ent_coef.startswith("auto") else float(hp.ent_coef)
        te = hp.target_entropy if hp.target_entropy == "auto" else float(hp.target_entropy)
        return SAC(**common, **off, ent_coef=ent, target_entropy=te, use_sde=hp.use_sde)
    from stable_baselines3.common.noise import NormalActionNoise

    n_act = venv.action_space.shape[0]
    noise = NormalActionNoise(np.zeros(n_act), hp.action_noise_std * np.ones(n_act))
    return TD3(**common, **off, action_noise=noise, policy_delay=hp.policy_delay,
               target_policy_noise=hp.target_policy_noise,
               target_noise_clip=hp.target_noise_clip)


def set_initial_action(model, algo: str, action: tuple[float, float]) -> None:
    """Set the bias of the policy's last layer so the untrained mean action is ``action``.

    PPO's Gaussian mean is linear (``action_net``); SAC's is squashed by tanh (``mu``) and
    TD3's actor ends in tanh, so those get atanh(action)."""
    import torch

    a = torch.as_tensor(action, dtype=torch.float32)
    with torch.no_grad():
        if algo == "ppo":
            layer = model.policy.action_net
            layer.bias.copy_(a)
        elif algo == "sac":
            layer = model.policy.actor.mu
            layer.bias.copy_(torch.atanh(a))
        else:
            for actor in (model.policy.actor, model.policy.actor_target):
                last = [m for m in actor.mu if isinstance(m, torch.nn.Linear)][-1]
                last.bias.copy_(torch.atanh(a))


def algo_class(algo: str):
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


# --------------------------------------------------------------------------- normalisation


def normalize_stats(vec_normalize) -> dict[str, Any]:
    """The observation normalisation of a VecNormalize as plain data (normalize.json)."""
    rms = vec_normalize.obs_rms
    return {
        "norm_obs": bool(vec_normalize.norm_obs),
        "mean": np.asarray(rms.mean, dtype=np.float64).tolist(),
        "var": np.asarray(rms.var, dtype=np.float64).tolist(),
        "count": float(rms.count),
        "clip_obs": float(vec_normalize.clip_obs),
        "epsilon": float(vec_normalize.epsilon),
    }


def _vec_normalize_of(model):
    vn = model.get_vec_normalize_env()
    if vn is None:
        raise RuntimeError("the model's env has no VecNormalize wrapper")
    return vn


def save_policy_dir(model, cfg: TrainConfig, directory: Path, extra: dict | None = None) -> Path:
    """model.zip + normalize.json (+ vecnormalize.pkl) in ``directory``, replaced atomically."""
    directory = Path(directory)
    tmp = directory.with_name(f".{directory.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(str(tmp / "model.zip"))
    vn = _vec_normalize_of(model)
    vn.save(str(tmp / "vecnormalize.pkl"))
    meta = {"algo": cfg.algo, "num_timesteps": int(model.num_timesteps),
            "env": config_to_dict(cfg.env), **normalize_stats(vn), **(extra or {})}
    write_json_atomic(tmp / "normalize.json", meta)
    old = directory.with_name(f".{directory.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if directory.exists():
        directory.rename(old)
    tmp.rename(directory)
    shutil.rmtree(old, ignore_errors=True)
    return directory


VALIDATION_SEED_START = 200_000  # validation seeds: neither the eval callback's nor 0..199


def validate_candidates(run_dir: str | Path, episodes: int = 200,
                        seed_start: int = VALIDATION_SEED_START) -> dict[str, Any]:
    """Score RUN/best and RUN/final on ``episodes`` validation seeds of the benchmark scenario
    (the training scenario with the default env config), for choosing which one to ship."""
    from agents.rl import load_rl_policy

    run_dir = Path(run_dir)
    cfg = train_config_from_dict(yaml.safe_load((run_dir / "config.yaml").read_text(
        encoding="utf-8")), str(run_dir / "config.yaml"))
    seeds = range(seed_start, seed_start + episodes)
    out: dict[str, Any] = {"seeds": [seed_start, seed_start + episodes - 1],
                           "scenario": cfg.env.scenario}
    for which in ("best", "final"):
        path = run_dir / which / "model.zip"
        if path.exists():
            res = evaluate_suite(load_rl_policy(str(path)), cfg.env.scenario, seeds)["summary"]
            res["score"] = res["success_rate"] - 2.0 * res["collision_rate"]
            out[which] = res
    scored = [w for w in ("best", "final") if w in out]
    if not scored:
        raise ValueError(f"no best/ or final/ model in {run_dir}")
    out["chosen"] = max(scored, key=lambda w: out[w]["score"])
    return out


def export_policy(run_dir: str | Path, dest: str | Path, which: str = "best") -> Path:
    """Copy RUN/<which>/ to ``dest`` (``models/ppo.zip``) with ``<stem>.normalize.json`` and
    ``<stem>.config.yaml`` (the resolved config and commands) beside it. ``which`` is
    ``best``, ``final`` or ``validate`` (the better of the two on validation seeds, see
    :func:`validate_candidates`; the scores go to ``<stem>.validation.json``)."""
    run_dir, dest = Path(run_dir), Path(dest)
    _one_of("which", which, ("best", "final", "validate"))
    if dest.suffix != ".zip":
        raise ValueError(f"export path must end in .zip, got {str(dest)!r}")
    if which == "validate":
        val = validate_candidates(run_dir)
        write_json_atomic(dest.with_suffix(".validation.json"), val)
        which = val["chosen"]
    src = run_dir / which
    if not (src / "model.zip").exists():
        if which == "best" and (run_dir / "final" / "model.zip").exists():
            src = run_dir / "final"
        else:
            raise ValueError(f"no {which} model in {run_dir} (expected {src / 'model.zip'})")
    dest.parent.mkdir(parents=True, exist_ok=True)
    stem = dest.with_suffix("")
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.copyfile(src / "model.zip", tmp)
    os.replace(tmp, dest)
    meta = json.loads((src / "normalize.json").read_text(encoding="utf-8"))
    meta["source"] = {"run_dir": str(run_dir), "which": src.name}
    write_json_atomic(f"{stem}.normalize.json", meta)
    text = (run_dir / "config.yaml").read_text(encoding="utf-8")
    commands = []
    for p in sorted(run_dir.glob("command*.json")):
        commands.append(json.loads(p.read_text(encoding="utf-8")))
    header = (f"# Resolved training config of {dest.name} (from {run_dir}/{src.name}, "
              f"step {meta.get('num_timesteps')}).\n")
    body = text + yaml.safe_dump({"commands": commands}, sort_keys=False)
    write_text_atomic(f"{stem}.config.yaml", header + body)
    return dest


# --------------------------------------------------------------------------- evaluation


def evaluate_suite(policy: Any, scenario: str, seeds: list[int] | range,
                   env_config: EnvConfig | None = None) -> dict[str, Any]:
    """Run ``policy`` on ``scenario`` for each seed (merge_eval.episode.run_episode) and
    aggregate the shared metrics; returns the summary and the per-episode records."""
    import gymnasium as gym

    import merge_env  # noqa: F401
    from merge_eval.episode import run_episode

    env = gym.make(ENV_ID, scenario=scenario, env_config=env_config)
    records = []
    try:
        for s in seeds:
            rec, _ = run_episode(env, policy, int(s))
            records.append(rec)
    finally:
        env.close()
    return {"summary": summarize(records), "episodes": records}


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(records)
    etas = [r["min_eta"] for r in records if r["min_eta"] is not None]
    ttg = [r["time_to_goal_s"] for r in records if r["time_to_goal_s"] is not None]
    return {
        "episodes": n,
        "success_rate": sum(r["success"] for r in records) / n if n else 0.0,
        "collision_rate": sum(r["collision"] for r in records) / n if n else 0.0,
        "offroad_rate": sum(r["offroad"] for r in records) / n if n else 0.0,
        "timeout_rate": sum(r["timeout"] for r in records) / n if n else 0.0,
        "min_eta_mean": float(np.mean(etas)) if etas else None,
        "min_eta_median": float(np.median(etas)) if etas else None,
        "time_to_goal_s_mean": float(np.mean(ttg)) if ttg else None,
        "return_mean": float(np.mean([r["return"] for r in records])) if n else 0.0,
        "steps_mean": float(np.mean([r["steps"] for r in records])) if n else 0.0,
    }


# --------------------------------------------------------------------------- callbacks


def _callbacks_base():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class _Sink:
    """train.log lines (to the file and stdout)."""

    def __init__(self, path: Path, quiet: bool = False) -> None:
        self.path, self.quiet = path, quiet

    def __call__(self, msg: str) -> None:
        line = f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {msg}"
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
        if not self.quiet:
            print(line, flush=True)


def make_callbacks(cfg: TrainConfig, run_dir: Path, log: _Sink, session_start_step: int,
                   eval_rows: list[dict[str, Any]], best_score: list[float]):
    BaseCallback = _callbacks_base()

    class TrainingCallback(BaseCallback):
        """Checkpoints, the evaluation callback, episode stats and steps_per_s."""

        def __init__(self) -> None:
            super().__init__()
            self.t0 = time.perf_counter()
            self.last_log_t = self.t0
            self.last_log_step = session_start_step
            self.eval_time = 0.0
            self.next_ckpt = (session_start_step // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
            f = cfg.eval.freq
            self.next_eval = (session_start_step // f + 1) * f if f else None
            self.episodes: list[dict[str, float]] = []
            self.term_sums: np.ndarray | None = None
            self.term_names: tuple[str, ...] = ()
            self.stopped_by_budget = False
            self.next_curriculum = session_start_step
            self.margin: float | None = None
            self.traffic_count: int | None = None

        def _curriculum(self, n: int) -> None:
            cur = cfg.curriculum
            m = cur.margin(n, cfg.env.env_config.offroad_margin)
            if m != self.margin:
                self.training_env.env_method("set_offroad_margin", m)
                self.margin = m
            self.logger.record("train/offroad_margin", m)
            rt = load_scenario(cfg.env.scenario).random_traffic
            if cur.traffic_count_start is not None and rt is not None:
                c = cur.traffic_count(n, rt.count)
                if c != self.traffic_count:
                    self.training_env.env_method("set_traffic_count", c)
                    self.traffic_count = c
                self.logger.record("train/traffic_count", c)
            self.next_curriculum = (n // cur.update_every + 1) * cur.update_every

        def _on_training_start(self) -> None:
            self._curriculum(self.num_timesteps)

        # ---- per step
        def _on_step(self) -> bool:
            infos = self.locals.get("infos", [])
            dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
            for i, info in enumerate(infos):
                ep = info.get("episode")
                if ep is not None or (i < len(dones) and dones[i]):
                    if ep is not None:
                        self.episodes.append({
                            "r": float(ep["r"]), "l": float(ep["l"]),
                            "success": float(info.get("success", False)),
                            "collision": float(info.get("collision", False)),
                            "offroad": float(info.get("offroad", False)),
                            "timeout": float(info.get("TimeLimit.truncated", False)
                                             or not (info.get("success") or info.get("collision")
                                                     or info.get("offroad"))),
                        })
            self.episodes = self.episodes[-200:]
            n = self.num_timesteps
            if n >= self.next_curriculum:
                self._curriculum(n)
            now = time.perf_counter()
            if now - self.last_log_t >= cfg.log_interval_s:
                self._log_progress(now)
            if self.next_eval is not None and n >= self.next_eval:
                self._evaluate()
                self.next_eval = (n // cfg.eval.freq + 1) * cfg.eval.freq
            if n >= self.next_ckpt:
                self.save_checkpoint()
                self.next_ckpt = (n // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
            if cfg.max_minutes is not None and (now - self.t0) > 60.0 * cfg.max_minutes:
                log(f"step {n} wall-clock budget of {cfg.max_minutes} min reached: stopping")
                self.stopped_by_budget = True
                return False
            return True

        def steps_per_s(self, now: float | None = None) -> float:
            now = time.perf_counter() if now is None else now
            wall = now - self.t0
            return (self.num_timesteps - session_start_step) / wall if wall > 0 else 0.0

        def _log_progress(self, now: float) -> None:
            n = self.num_timesteps
            window = (n - self.last_log_step) / max(now - self.last_log_t, 1e-9)
            sps = self.steps_per_s(now)
            self.logger.record("train/steps_per_s", sps)
            self.logger.record("train/steps_per_s_window", window)
            msg = f"step {n} steps_per_s {sps:.0f} (window {window:.0f})"
            if cfg.curriculum.offroad_margin_start is not None:
                msg += f" offroad_margin {self.margin:.2f}"
            if self.traffic_count is not None:
                msg += f" traffic_count {self.traffic_count}"
            if self.episodes:
                last = self.episodes[-100:]
                for k in ("success", "collision", "offroad", "timeout"):
                    v = float(np.mean([e[k] for e in last]))
                    self.logger.record(f"rollout/{k}_rate", v)
                    msg += f" {k} {v:.2f}"
                msg += f" ep_rew {np.mean([e['r'] for e in last]):.2f}"
            log(msg)
            self.last_log_t, self.last_log_step = now, n

        def _on_rollout_end(self) -> None:
            if self.episodes:
                last = self.episodes[-100:]
                for k in ("success", "collision", "offroad", "timeout"):
                    self.logger.record(f"rollout/{k}_rate", float(np.mean([e[k] for e in last])))
            self.logger.record("train/steps_per_s", self.steps_per_s())

        # ---- evaluation callback
        def _evaluate(self) -> None:
            from agents.rl import RLPolicy

            t = time.perf_counter()
            vn = _vec_normalize_of(self.model)
            policy = RLPolicy(self.model, normalize_stats(vn), name=cfg.algo)
            seeds = range(cfg.eval.seed_start, cfg.eval.seed_start + cfg.eval.episodes)
            res = evaluate_suite(policy, cfg.eval.scenario or cfg.env.scenario, seeds,
                                 cfg.env.env_config)["summary"]
            dt = time.perf_counter() - t
            self.eval_time += dt
            n = self.num_timesteps
            row = {"step": n, "wall_s": round(time.perf_counter() - self.t0, 2),
                   "success_rate": res["success_rate"], "collision_rate": res["collision_rate"],
                   "offroad_rate": res["offroad_rate"], "timeout_rate": res["timeout_rate"],
                   "min_eta_mean": res["min_eta_mean"], "min_eta_median": res["min_eta_median"],
                   "time_to_goal_s_mean": res["time_to_goal_s_mean"],
                   "return_mean": res["return_mean"], "eval_s": round(dt, 2)}
            eval_rows.append(row)
            _write_eval_csv(run_dir / "eval.csv", eval_rows)
            for k in ("success_rate", "collision_rate", "offroad_rate", "timeout_rate",
                      "return_mean"):
                self.logger.record(f"eval/{k}", res[k])
            if res["min_eta_mean"] is not None:
                self.logger.record("eval/min_eta", res["min_eta_mean"])
                self.logger.record("eval/min_eta_median", res["min_eta_median"])
            score = res["success_rate"] - 2.0 * res["collision_rate"]
            best = score > best_score[0]
            if best:
                best_score[0] = score
                save_policy_dir(self.model, cfg, run_dir / "best",
                                {"eval": row, "score": score})
            log(f"step {n} eval success {res['success_rate']:.3f} collision "
                f"{res['collision_rate']:.3f} offroad {res['offroad_rate']:.3f} timeout "
                f"{res['timeout_rate']:.3f} min_eta {res['min_eta_mean']} return "
                f"{res['return_mean']:.2f}{' (new best)' if best else ''} [{dt:.1f}s]")
            self.logger.dump(n)

        # ---- checkpoints
        def save_checkpoint(self) -> Path:
            return save_checkpoint(self.model, cfg, run_dir, eval_rows, best_score[0], log)

    return TrainingCallback()


def _write_eval_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())


def _read_eval_csv(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    with open(path, encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            rows.append({k: (float(v) if v not in ("", None) else None) for k, v in r.items()})
    for r in rows:
        r["step"] = int(r["step"])
    return rows


def save_checkpoint(model, cfg: TrainConfig, run_dir: Path, eval_rows: list[dict[str, Any]],
                    best_score: float, log: Any = None) -> Path:
    """RUN/checkpoints/step_N/ (model, VecNormalize, replay buffer), then latest.json."""
    ckdir = run_dir / "checkpoints"
    n = int(model.num_timesteps)
    final = ckdir / f"step_{n:010d}"
    tmp = ckdir / f".step_{n:010d}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    t = time.perf_counter()
    model.save(str(tmp / "model.zip"))
    _vec_normalize_of(model).save(str(tmp / "vecnormalize.pkl"))
    if cfg.algo in OFF_POLICY:
        model.save_replay_buffer(str(tmp / "replay_buffer.pkl"))
    write_json_atomic(tmp / "state.json", {"num_timesteps": n, "best_score": best_score,
                                           "eval_rows": len(eval_rows)})
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    # fsync the directory so the rename survives a crash before latest.json points to it
    fd = os.open(ckdir, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    write_json_atomic(ckdir / "latest.json", {"num_timesteps": n, "path": final.name,
                                              "best_score": best_score})
    for old in sorted(ckdir.glob("step_*"))[:-cfg.keep_checkpoints]:
        shutil.rmtree(old, ignore_errors=True)
    if log is not None:
        log(f"step {n} checkpoint {final.name} [{time.perf_counter() - t:.1f}s]")
    return final


def latest_checkpoint(run_dir: Path) -> tuple[Path, dict[str, Any]] | None:
    ptr = run_dir / "checkpoints" / "latest.json"
    if not ptr.exists():
        return None
    meta = json.loads(ptr.read_text(encoding="utf-8"))
    path = run_dir / "checkpoints" / meta["path"]
    if not (path / "model.zip").exists():
        raise ValueError(f"checkpoint {path} named by {ptr} is missing its model.zip")
    return path, meta


# --------------------------------------------------------------------------- running


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent.parent, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _command_record(argv: list[str] | None, resumed_from: int | None) -> dict[str, Any]:
    import gymnasium
    import stable_baselines3
    import torch

    return {
        "argv": list(argv) if argv is not None else list(sys.argv),
        "cwd": os.getcwd(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "git_commit": _git_commit(),
        "resumed_from_step": resumed_from,
        "python": platform.python_version(),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "host_cpus": os.cpu_count(),
    }


def train(cfg: TrainConfig | None, run_dir: str | Path, *, resume: bool = False,
          n_timesteps: int | None = None, max_minutes: float | None = None,
          argv: list[str] | None = None,
          quiet: bool = False) -> dict[str, Any]:
    """Train (or, with ``resume``, continue) one run in ``run_dir``; returns the summary.

    With ``resume`` the run's own ``config.yaml`` is used (``cfg`` must be None or equal) and
    training continues from the newest checkpoint; ``n_timesteps`` may raise the total and
    ``max_minutes`` bounds this session's wall time."""
    import torch
    from stable_baselines3.common.logger import configure

    run_dir = Path(run_dir)
    ckpt = None
    if resume:
        cfg_path = run_dir / "config.yaml"
        if not cfg_path.exists():
            raise ValueError(f"--resume {run_dir}: no config.yaml there (not a training run)")
        saved = train_config_from_dict(yaml.safe_load(cfg_path.read_text(encoding="utf-8")),
                                       str(cfg_path))
        if cfg is not None and cfg != saved:
            raise ValueError(f"--resume {run_dir}: the given config differs from the run's "
                             f"config.yaml (resume uses the run's own config)")
        cfg = saved
        ckpt = latest_checkpoint(run_dir)
    elif cfg is None:
        raise ValueError("train: a config is required unless resuming")
    elif (run_dir / "config.yaml").exists():
        raise ValueError(f"run directory {run_dir} already holds a run; use --resume {run_dir} "
                         f"or a new directory")
    if n_timesteps is not None:
        cfg = cfg.replace(n_timesteps=n_timesteps)
    if max_minutes is not None:
        cfg = cfg.replace(max_minutes=max_minutes)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run_dir / "config.yaml", dump_config(cfg))
    log = _Sink(run_dir / "train.log", quiet=quiet)

    torch.set_num_threads(cfg.torch_threads)
    start_step = 0
    eval_rows: list[dict[str, Any]] = []
    best_score = [-math.inf]
    if ckpt is not None:
        path, meta = ckpt
        start_step = int(meta["num_timesteps"])
        bs = meta.get("best_score")
        best_score[0] = float(bs) if bs is not None else -math.inf
        # evaluations after the checkpoint belong to the lost future: drop them
        eval_rows = [r for r in _read_eval_csv(run_dir / "eval.csv") if r["step"] <= start_step]
    session = len(list(run_dir.glob("command*.json")))
    write_json_atomic(run_dir / f"command-{session}.json",
                      _command_record(argv, start_step if resume else None))
    # the env stream after a resume must not replay the first episodes
    venv = make_vec_env(cfg, cfg.seed + start_step)
    if ckpt is not None:
        path, _ = ckpt
        venv = _wrap_normalize(cfg, venv, path / "vecnormalize.pkl")
        model = algo_class(cfg.algo).load(str(path / "model.zip"), env=venv, device=cfg.device)
        if cfg.algo in OFF_POLICY:
            rb = path / "replay_buffer.pkl"
            if not rb.exists():
                raise ValueError(f"checkpoint {path} has no replay_buffer.pkl")
            model.load_replay_buffer(str(rb))
        log(f"resumed from {path.name} at step {start_step}"
            + (f" with a replay buffer of {model.replay_buffer.size()} transitions"
               if cfg.algo in OFF_POLICY else ""))
    else:
        venv = _wrap_normalize(cfg, venv, None)
        model = build_model(cfg, venv)
        if cfg.initial_action is not None:
            set_initial_action(model, cfg.algo, cfg.initial_action)
        if resume:
            log("resume: no checkpoint yet, starting from step 0")
        else:
            log(f"new run {cfg.algo} seed {cfg.seed} n_envs {cfg.n_envs} ({cfg.vec_env})")
    logdir = run_dir / "logs" / f"session_{session}"
    model.set_logger(configure(str(logdir), ["csv", "tensorboard"]))
    cb = make_callbacks(cfg, run_dir, log, start_step, eval_rows, best_score)
    remaining = cfg.n_timesteps - start_step
    t0 = time.perf_counter()
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=False,
                        log_interval=1 if cfg.algo == "ppo" else 10, progress_bar=False)
        wall = time.perf_counter() - t0
        eval_time = cb.eval_time
        steps = int(model.num_timesteps) - start_step
        final_ckpt = save_checkpoint(model, cfg, run_dir, eval_rows, best_score[0], log)
        complete = model.num_timesteps >= cfg.n_timesteps
        save_policy_dir(model, cfg, run_dir / "final")
        if cfg.eval.freq and (not eval_rows or eval_rows[-1]["step"] < model.num_timesteps):
            cb._evaluate()
        summary = {
            "algo": cfg.algo, "seed": cfg.seed, "num_timesteps": int(model.num_timesteps),
            "n_timesteps": cfg.n_timesteps, "complete": bool(complete),
            "stopped_by_budget": cb.stopped_by_budget,
            "session_start_step": start_step, "session_steps": steps,
            "session_wall_s": round(wall, 2),
            "steps_per_s": round(steps / wall, 1) if wall > 0 else None,
            "steps_per_s_excluding_eval": (round(steps / (wall - eval_time), 1)
                                           if wall - eval_time > 0 else None),
            "last_checkpoint": final_ckpt.name,
            "best_score": best_score[0] if math.isfinite(best_score[0]) else None,
            "last_eval": eval_rows[-1] if eval_rows else None,
        }
        log(f"done: step {model.num_timesteps} steps_per_s {summary['steps_per_s']} "
            f"(excluding eval {summary['steps_per_s_excluding_eval']}) wall {wall:.0f}s")
        write_json_atomic(run_dir / "summary.json", summary)
        return summary
    finally:
        venv.close()


# --------------------------------------------------------------------------- throughput


def benchmark_throughput(cfg: TrainConfig, steps: int,
                         vec_envs: tuple[str, ...] = ("dummy", "subproc")) -> dict[str, Any]:
    """Measured env steps/s of ``cfg``'s training (no evaluation, no checkpoints) and of the
    bare vec env under random actions, for each vec env class. Nothing is kept on disk."""
    import tempfile

    results: dict[str, Any] = {"algo": cfg.algo, "n_envs": cfg.n_envs, "steps": steps,
                               "cpus": os.cpu_count(), "load_avg_before": os.getloadavg()[0]}
    for kind in vec_envs:
        c = cfg.replace(vec_env=kind, n_timesteps=steps, checkpoint_freq=10**10,
                        eval=dataclasses.replace(cfg.eval, freq=0), max_minutes=None)
        venv = make_vec_env(c, c.seed)
        try:
            venv.reset()
            rng = np.random.default_rng(0)
            n_vec = max(1, steps // (2 * c.n_envs))
            acts = rng.uniform(-1, 1, size=(n_vec, c.n_envs, 2)).astype(np.float32)
            t = time.perf_counter()
            for a in acts:
                venv.step(a)
            env_sps = n_vec * c.n_envs / (time.perf_counter() - t)
        finally:
            venv.close()
        with tempfile.TemporaryDirectory() as tmp:
            summary = train(c, Path(tmp) / "run", quiet=True)
        results[kind] = {"env_only_steps_per_s": round(env_sps, 1),
                         "train_steps_per_s": summary["steps_per_s"]}
    return results
