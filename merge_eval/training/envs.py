"""The training env: a picklable factory, the curriculum wrapper and the vec-env stack
(DummyVecEnv/SubprocVecEnv -> VecMonitor -> VecNormalize -> VecCheckNan)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from merge_env.config import EnvConfig
from merge_eval.training.config import EnvSection, ShieldTrainConfig, TrainConfig


def make_env_fn(section: EnvSection, seed: int | None = None,
                shield: ShieldTrainConfig | None = None) -> Callable[[], gym.Env]:
    """A picklable thunk building one env (for DummyVecEnv / SubprocVecEnv); with an enabled
    ``shield``, the env is wrapped in merge_agents.shield.ShieldWrapper."""
    return _EnvFactory(section.id, section.scenario, section.env_config, seed,
                       shield if shield is not None and shield.enabled else None)


@dataclass
class _EnvFactory:
    env_id: str
    scenario: str
    env_config: EnvConfig
    seed: int | None
    shield: ShieldTrainConfig | None = None

    def __call__(self) -> gym.Env:
        import merge_env  # noqa: F401  (registers the id in a fresh subprocess)

        env = gym.make(self.env_id, scenario=self.scenario, env_config=self.env_config)
        if self.shield is not None:
            from merge_agents.shield import ShieldConfig, ShieldWrapper

            env = ShieldWrapper(env, penalty=self.shield.penalty,
                                config=ShieldConfig(track=self.shield.track))
        env = CurriculumWrapper(env)
        if self.seed is not None:
            env.reset(seed=self.seed)
        return env


class CurriculumWrapper(gym.Wrapper):
    """Lets the training loop change the env's off-road margin and the number of targets in
    the random stream (through ``env_method``); both take effect at the next reset."""

    def __init__(self, env: gym.Env) -> None:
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

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        options = dict(kwargs.pop("options", None) or {})
        if "scenario" not in options:
            options["scenario"] = self._scenario or self._base_scenario
        return self.env.reset(options=options, **kwargs)


def make_vec_env(cfg: TrainConfig, seed: int) -> Any:
    """n_envs copies of the env in a DummyVecEnv/SubprocVecEnv, monitored (episode stats)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    fns = [make_env_fn(cfg.env, shield=cfg.shield) for _ in range(cfg.n_envs)]
    if cfg.vec_env == "subproc":
        from merge_eval.evaluation.backends.local import start_forkserver

        start_forkserver()  # its workers never see Ctrl-C; the parent stops them
        venv = SubprocVecEnv(fns)
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("success", "collision", "offroad"))


def wrap_normalize(cfg: TrainConfig, venv: Any, stats_path: Path | None) -> Any:
    """VecNormalize (fresh, or loaded from a checkpoint's ``vecnormalize.pkl``), then
    VecCheckNan if the config asks for it."""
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
