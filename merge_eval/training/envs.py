"""The training env: a picklable factory, the curriculum wrapper and the vec-env stack
(DummyVecEnv/SubprocVecEnv -> VecMonitor -> VecNormalize -> VecCheckNan)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from merge_env.config import EnvConfig, Scenario, TargetSpec, load_scenario
from merge_eval.training.config import (
    EnvSection,
    ShieldTrainConfig,
    TrafficMixConfig,
    TrainConfig,
)


def make_env_fn(section: EnvSection, seed: int | None = None,
                shield: ShieldTrainConfig | None = None,
                traffic_mix: TrafficMixConfig | None = None) -> Callable[[], gym.Env]:
    """A picklable thunk building one env (for DummyVecEnv / SubprocVecEnv); with an enabled
    ``shield``, the env is wrapped in merge_agents.shield.ShieldWrapper; an active
    ``traffic_mix`` draws each episode's stream (:class:`CurriculumWrapper`)."""
    return _EnvFactory(section.id, section.scenario, section.env_config, seed,
                       shield if shield is not None and shield.enabled else None,
                       traffic_mix if traffic_mix is not None and traffic_mix.active else None)


@dataclass
class _EnvFactory:
    env_id: str
    scenario: str
    env_config: EnvConfig
    seed: int | None
    shield: ShieldTrainConfig | None = None
    traffic_mix: TrafficMixConfig | None = None

    def __call__(self) -> gym.Env:
        import merge_env  # noqa: F401  (registers the id in a fresh subprocess)

        env = gym.make(self.env_id, scenario=self.scenario, env_config=self.env_config)
        if self.shield is not None:
            from merge_agents.shield import ShieldConfig, ShieldWrapper

            env = ShieldWrapper(env, penalty=self.shield.penalty,
                                config=ShieldConfig(track=self.shield.track))
        env = CurriculumWrapper(env, self.traffic_mix)
        if self.seed is not None:
            env.reset(seed=self.seed)
        return env


class CurriculumWrapper(gym.Wrapper):
    """Lets the training loop change the env's off-road margin and the number of targets in
    the random stream (through ``env_method``); both take effect at the next reset.

    With a :class:`TrafficMixConfig` it also draws each episode's stream (IDM, non-yielding,
    the paper's two-target pattern, wet) and whether its sensor is noisy. The draws use a
    generator of the wrapper's own, reseeded from every seed given to ``reset``, so the env's
    own streams (traffic, sensor noise) are exactly those of that seed and scenario."""

    def __init__(self, env: gym.Env, traffic_mix: TrafficMixConfig | None = None) -> None:
        super().__init__(env)
        self._base_scenario = env.unwrapped.scenario
        self._scenario = None
        self._mix = traffic_mix
        self._mix_rng = np.random.default_rng(0)
        self._clean_sensors = env.unwrapped.config.sensors
        self.stream = "idm"  # the current episode's stream (also info["training_stream"])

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
            scenario = self._scenario or self._base_scenario
            if self._mix is not None:
                if kwargs.get("seed") is not None:
                    self._mix_rng = np.random.default_rng([int(kwargs["seed"]), 0x6D6978])
                scenario = self._draw(scenario)
            options["scenario"] = scenario
        obs, info = self.env.reset(options=options, **kwargs)
        info["training_stream"] = self.stream
        return obs, info

    def _draw(self, scenario: Scenario) -> Scenario:
        """This episode's stream and sensor (the mix's weights), from the wrapper's generator."""
        mix, rng = self._mix, self._mix_rng
        self.stream = TrafficMixConfig.STREAMS[int(rng.choice(4, p=mix.weights))]
        noisy = bool(rng.random() < mix.sensor_noise)
        base = self.env.unwrapped
        sensors = (dataclasses.replace(self._clean_sensors, position_noise=mix.position_noise,
                                       velocity_noise=mix.velocity_noise, dropout=mix.dropout)
                   if noisy else self._clean_sensors)
        if base.config.sensors != sensors:
            base.config = dataclasses.replace(base.config, sensors=sensors)
        if noisy:
            self.stream += "+noise"
        if self.stream.startswith("nonreactive"):
            return nonreactive_scenario(scenario)
        if self.stream.startswith("wet"):
            return scenario.replace(mu=mix.wet_mu)
        if self.stream.startswith("paper_pattern"):
            return paper_pattern(mix, rng, scenario)
        return scenario


def nonreactive_scenario(scenario: str | Scenario) -> Scenario:
    """``scenario`` with ``behaviour: paper``: its targets keep their speed, nobody yields (the
    robustness suite's ``nonreactive`` condition; the training mix's and the evaluation
    callback's non-yielding streams)."""
    sc = load_scenario(scenario)
    return sc.replace(traffic=dataclasses.replace(sc.traffic, behaviour="paper"))


def paper_pattern(mix: TrafficMixConfig, rng: np.random.Generator,
                  like: Scenario) -> Scenario:
    """The paper's two-target scene with gaps and speeds drawn from ``mix.pattern``; the ego as
    in paper-2, randomised as ``like``'s ego (the ``random`` scenario's ranges)."""
    p = mix.pattern
    x1 = float(rng.uniform(*p.first_x))
    x2 = x1 - float(rng.uniform(*p.gap))
    v1, v2 = (float(rng.uniform(*p.speed)) for _ in range(2))
    paper = load_scenario("paper-2")
    return paper.replace(name="paper-pattern", ego=like.ego,
                         targets=(TargetSpec(x=x1, speed=v1), TargetSpec(x=x2, speed=v2)))


def make_vec_env(cfg: TrainConfig, seed: int) -> Any:
    """n_envs copies of the env in a DummyVecEnv/SubprocVecEnv, or n_envs worlds of the
    batched env (merge_eval.training.batched), monitored (episode stats)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if cfg.vec_env == "batched":
        from merge_eval.training.batched import BatchedVecEnv

        mix = cfg.traffic_mix
        # A mix of the idm stream alone without sensor noise leaves every episode as it is.
        mixing = mix.active and (mix.weights != (1.0, 0.0, 0.0, 0.0) or mix.sensor_noise > 0)
        if cfg.shield.enabled or mixing:
            raise ValueError(
                "vec_env batched: the " + ("shield" if cfg.shield.enabled else "traffic_mix")
                + " wraps single envs per episode; use vec_env dummy or subproc for it (or "
                "turn it off: traffic_mix weights idm 1, nonreactive 0, paper_pattern 0, wet "
                "0, sensor_noise 0)")
        venv = BatchedVecEnv(cfg.env.id, cfg.env.scenario, cfg.env.env_config, cfg.n_envs)
        venv.seed(seed)
        return VecMonitor(venv, info_keywords=("success", "collision", "offroad"))
    fns = [make_env_fn(cfg.env, shield=cfg.shield, traffic_mix=cfg.traffic_mix)
           for _ in range(cfg.n_envs)]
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
