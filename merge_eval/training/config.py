"""The training configuration: frozen dataclasses, YAML loading, validation.

rl-zoo style YAML (``configs/rl/<algo>.yaml``) is validated by :func:`merge_env.config.from_dict`
into :class:`TrainConfig`, so an unknown key or a value out of range is an error naming the
dotted field and the allowed range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from merge_agents.rl import ALGOS
from merge_env.config import EnvConfig, from_dict, load_env_config, load_scenario
from merge_env.registration import DEFAULT_ENV_ID as _DEFAULT_WORLD
from merge_env.registration import ENV_IDS
from merge_env.resources import config_file, config_names

OFF_POLICY = ("sac", "td3")
# The env trained on unless the config's ``env.id`` says otherwise.
DEFAULT_ENV_ID = _DEFAULT_WORLD
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")


# --------------------------------------------------------------------------- range validators
# One owner: merge_env.validation (the env's and the MPC's configs use the same ones).
from merge_env.validation import finite as _num_in  # noqa: E402
from merge_env.validation import integer as _int_in  # noqa: E402
from merge_env.validation import one_of as _one_of  # noqa: E402
from merge_env.validation import require as _check  # noqa: E402

# --------------------------------------------------------------------------- training-specific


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


# --------------------------------------------------------------------------- sections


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
    # also run the same seeds with behaviour: paper (nobody yields, the robustness suite's
    # nonreactive); best/ is then chosen by the mean score over both sets of episodes
    nonreactive: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.nonreactive, bool):
            raise ValueError(f"eval.nonreactive must be true or false, got {self.nonreactive!r}")
        _int_in("freq", self.freq, 0, 10**10)
        _int_in("episodes", self.episodes, 1, 10_000)
        _int_in("seed_start", self.seed_start, 0, 2**31 - 1)


@dataclass(frozen=True)
class EnvSection:
    """The env, exactly as ``gym.make(id, scenario=..., env_config=...)`` takes it.

    ``id`` is one of the registered ids (``merge_env.registration.ENV_IDS``); training, the
    evaluation callback and validation all use it. ``env_config`` overrides EnvConfig fields
    (e.g. ``reward:`` weights); everything not given keeps the env's default, and the resolved
    config records all of them."""

    id: str = DEFAULT_ENV_ID
    scenario: str = "random"
    env_config: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        _one_of("id", self.id, ENV_IDS)
        # The id's car (v1: saturating tyres), so the resolved config.yaml records the car the
        # run really drove, not the paper's default that gym.make would swap.
        object.__setattr__(self, "env_config",
                           load_env_config(self.env_config, ENV_IDS.index(self.id)))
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
class ShieldTrainConfig:
    """The fail-safe shield in the training loop (merge_agents.shield.ShieldWrapper, issue 21):
    the agent's action is replaced by the verified fail-safe when it leaves none, and each
    replaced step costs ``penalty`` (the reward term ``shield``)."""

    enabled: bool = False
    penalty: float = 1.0  # reward per intervention (the term is -penalty)
    track: bool = False  # targets from the shared Kalman tracker instead of the raw slots

    def __post_init__(self) -> None:
        for name in ("enabled", "track"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"shield.{name} must be true or false, got "
                                 f"{getattr(self, name)!r}")
        _num_in("shield.penalty", self.penalty, 0.0, 1000.0)


@dataclass(frozen=True)
class PaperPatternConfig:
    """The paper's two-target pattern (its scenarios 1 and 2, docs/model.md) with randomised
    gaps and speeds: target 1 at x ~ U(first_x), target 2 a further U(gap) upstream, both at speeds
    ~ U(speed), constant mean speed (``behaviour: paper``, nobody yields). The ego starts as in
    the paper, randomised like the ``random`` scenario's ego. The paper's two scenes lie inside
    (43 m and 60 / 78 m, 15 m/s), the gap sweep's 45-120 m too."""

    first_x: tuple[float, float] = (-55.0, -30.0)  # [m] target 1's start
    gap: tuple[float, float] = (12.0, 80.0)  # [m] target 2 behind target 1
    speed: tuple[float, float] = (12.0, 15.5)  # [m/s]

    def __post_init__(self) -> None:
        for name, lo, hi in (("first_x", -300.0, -10.0), ("gap", 6.0, 300.0),
                             ("speed", 0.0, 30.0)):
            pair = getattr(self, name)
            _check(isinstance(pair, (tuple, list)) and len(pair) == 2
                   and all(isinstance(v, (int, float)) for v in pair)
                   and lo <= pair[0] <= pair[1] <= hi,
                   f"traffic_mix.paper_pattern.{name}", f"[low, high] with {lo} <= low <= "
                   f"high <= {hi}", pair)


@dataclass(frozen=True)
class TrafficMixConfig:
    """The training traffic (issue 21): each episode draws one stream with these weights, so
    the agent cannot learn that every target brakes for it.

    * ``idm``: the training scenario as it is (``random``: IDM targets, they yield);
    * ``nonreactive``: the same stream with ``behaviour: paper`` (the robustness suite's
      ``nonreactive``: nobody yields);
    * ``paper_pattern``: :class:`PaperPatternConfig`'s two targets;
    * ``wet``: the training scenario on a wet road (``mu``), so μ̂ in v1's observation matters.

    Independently, with probability ``sensor_noise`` an episode's target sensor is the
    robustness suite's ``sensor-noise`` (``position_noise``, ``velocity_noise``, ``dropout``).
    The draws come from the wrapper's own generator, seeded by the seed given to ``reset``, so
    a seed fixes its stream. All weights 0 (the default) and ``sensor_noise`` 0 = no mix."""

    idm: float = 0.0
    nonreactive: float = 0.0
    paper_pattern: float = 0.0
    wet: float = 0.0
    wet_mu: float = 0.5
    sensor_noise: float = 0.0  # probability per episode
    position_noise: float = 0.5  # [m]
    velocity_noise: float = 0.5  # [m/s]
    dropout: float = 0.05
    pattern: PaperPatternConfig = field(default_factory=PaperPatternConfig)

    STREAMS = ("idm", "nonreactive", "paper_pattern", "wet")

    def __post_init__(self) -> None:
        for name in self.STREAMS:
            _num_in(f"traffic_mix.{name}", getattr(self, name), 0.0, 1000.0)
        _num_in("traffic_mix.wet_mu", self.wet_mu, 0.05, 2.0)
        _num_in("traffic_mix.sensor_noise", self.sensor_noise, 0.0, 1.0)
        _num_in("traffic_mix.position_noise", self.position_noise, 0.0, 10.0)
        _num_in("traffic_mix.velocity_noise", self.velocity_noise, 0.0, 10.0)
        _num_in("traffic_mix.dropout", self.dropout, 0.0, 1.0)

    @property
    def active(self) -> bool:
        return self.sensor_noise > 0 or any(getattr(self, n) > 0 for n in self.STREAMS)

    @property
    def weights(self) -> tuple[float, ...]:
        """Normalised stream probabilities in STREAMS order (idm alone when all are 0)."""
        w = [float(getattr(self, n)) for n in self.STREAMS]
        total = sum(w)
        return (1.0, 0.0, 0.0, 0.0) if total == 0 else tuple(v / total for v in w)


@dataclass(frozen=True)
class DemonstrationConfig:
    """Demonstrations for SAC / TD3 (issue 21: "a replay buffer seeded with MPC or rule
    episodes"): for the first ``steps`` env steps the actions come from ``policy`` (a policy
    spec of merge_agents.registry, run on the training env's raw observations), not from the
    agent, and SB3 stores them in the replay buffer as its own transitions. Learning starts at
    ``hyperparameters.learning_starts`` as usual, so the agent learns from them while they are
    still collected. 0 steps (the default): no demonstrations."""

    policy: str = "rule"
    steps: int = 0  # [env steps, all envs together]

    def __post_init__(self) -> None:
        _int_in("demonstrations.steps", self.steps, 0, 10**9)
        _one_of("demonstrations.policy", self.policy, ("rule", "mpc", "pdm", "idle"))


VEC_ENVS = ("dummy", "subproc", "batched")


@dataclass(frozen=True)
class TrainConfig:
    """One training run (rl-zoo style)."""

    algo: str
    n_timesteps: int
    seed: int = 0
    n_envs: int = 8
    policy: str = "MlpPolicy"
    # "dummy" (one process), "subproc" (one process per env) or "batched" (merge_env.vector:
    # every env in one compiled call; no traffic_mix, no shield)
    vec_env: str = "dummy"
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
    shield: ShieldTrainConfig = field(default_factory=ShieldTrainConfig)
    traffic_mix: TrafficMixConfig = field(default_factory=TrafficMixConfig)
    demonstrations: DemonstrationConfig = field(default_factory=DemonstrationConfig)
    # an exported model (models/ppo.zip, RUN/best/model.zip, with its normalize.json) whose
    # weights and observation statistics start this run (models.warm_start); None: from scratch
    init_from: str | None = None
    hyperparameters: Any = None  # PPOHyperparameters | OffPolicyHyperparameters

    def __post_init__(self) -> None:
        _one_of("algo", self.algo, ALGOS)
        _int_in("n_timesteps", self.n_timesteps, 1, 10**10)
        _int_in("seed", self.seed, 0, 2**31 - 1)
        # the batched env is fastest with hundreds of worlds (docs/benchmarks.md)
        _int_in("n_envs", self.n_envs, 1, 65536 if self.vec_env == "batched" else 256)
        _one_of("policy", self.policy, ("MlpPolicy",))
        _one_of("vec_env", self.vec_env, VEC_ENVS)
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
        if self.init_from is not None:
            _check(isinstance(self.init_from, str) and self.init_from.endswith(".zip"),
                   "init_from", "the path of an exported model .zip", self.init_from)
        if self.algo == "ppo" and self.demonstrations.steps:
            raise ValueError("demonstrations.steps must be 0 for algo 'ppo' (an on-policy "
                             "algorithm cannot learn from another policy's actions)")
        if self.algo == "ppo":
            hp = self.hyperparameters
            if (hp.n_steps * self.n_envs) % hp.batch_size:
                raise ValueError(
                    f"hyperparameters.batch_size must divide n_steps * n_envs = "
                    f"{hp.n_steps * self.n_envs}, got {hp.batch_size}")

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------- loading, dumping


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
    path = config_file("rl", spec)
    if path is None:
        raise ValueError(f"config must be one of {config_names('rl')} or a YAML file, got "
                         f"{str(spec)!r}")
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    return train_config_from_dict(data, str(path))


def load_run_config(run_dir: Path) -> TrainConfig:
    """The resolved ``RUN/config.yaml`` of a training run."""
    path = Path(run_dir) / "config.yaml"
    return train_config_from_dict(yaml.safe_load(path.read_text(encoding="utf-8")), str(path))


def config_to_dict(cfg: Any) -> Any:
    """Plain YAML-able data of a (nested) config dataclass."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (tuple, list)):
        return [config_to_dict(v) for v in cfg]
    return cfg


def dump_config(cfg: TrainConfig) -> str:
    """The resolved configuration as YAML (every default filled in)."""
    return yaml.safe_dump(config_to_dict(cfg), sort_keys=False)
