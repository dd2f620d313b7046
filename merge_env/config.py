"""Frozen, validated configuration: the environment, its scenarios, and the YAML loader.

Every dataclass validates its own ranges in ``__post_init__``; :func:`from_dict` builds nested
dataclasses from plain mappings, rejects unknown keys and wrong types, and prefixes every error
with the dotted path of the offending field (``scenario.traffic.sigma_x2: ...``).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from merge_env import geometry as geo
from merge_env.dynamics import VehicleParams, v1_vehicle
from merge_env.resources import config_dir, config_file, config_names  # noqa: F401 (re-export)
from merge_env.validation import finite as _finite
from merge_env.validation import one_of as _one_of
from merge_env.validation import range_pair as _range_pair
from merge_env.validation import require as _require

# How the score counts a collision (EnvConfig.collision_scoring; merge_env/scoring.py): "any"
# contact scores 0, or only one nuPlan's no_ego_at_fault_collisions holds the ego at fault for.
COLLISION_SCORING = ("any", "at_fault")

T = TypeVar("T")


@dataclass(frozen=True)
class TargetSpec:
    """One target on road gamma: its initial centre x [m] and nominal speed [m/s]."""

    x: float
    speed: float = 15.0

    def __post_init__(self) -> None:
        _finite("x", self.x, -2000.0, 2000.0)
        _finite("speed", self.speed, 0.0, 40.0)


@dataclass(frozen=True)
class EgoRandomization:
    """Uniform ranges [low, high] for the ego's start (replacing the fixed values)."""

    x: tuple[float, float] = (-0.3, 0.3)  # [m] offset from the road-zeta centre line
    y: tuple[float, float] = (-25.0, -10.0)  # [m] distance before C1 (negative)
    v_l: tuple[float, float] = (6.0, 12.0)  # [m/s]

    def __post_init__(self) -> None:
        _range_pair("x", self.x, -1.0, 1.0)
        _range_pair("y", self.y, -100.0, -3.0)
        _range_pair("v_l", self.v_l, 0.0, 20.0)


@dataclass(frozen=True)
class EgoStart:
    """The ego's initial state on road zeta (heading north, along the lane)."""

    x: float = 0.3  # [m] paper: 0.3 m off the centre line
    y: float = -15.5  # [m] paper: 22.5 m from the intersection centre (0, 7)
    v_l: float = 9.3  # [m/s]
    v_c: float = 0.01  # [m/s]
    randomize: EgoRandomization | None = None

    def __post_init__(self) -> None:
        _finite("x", self.x, -1.0, 1.0)
        _finite("y", self.y, -100.0, -3.0)
        _finite("v_l", self.v_l, 0.0, 20.0)
        _finite("v_c", self.v_c, -2.0, 2.0)


@dataclass(frozen=True)
class IdmParams:
    """Intelligent Driver Model (Treiber et al. 2000) for ``behaviour: idm`` targets."""

    a_max: float = 1.5  # [m/s^2] maximum acceleration
    b_comf: float = 3.0  # [m/s^2] comfortable deceleration
    headway: float = 1.2  # [s] desired time headway
    s0: float = 2.0  # [m] jam distance
    delta: float = 4.0  # acceleration exponent

    def __post_init__(self) -> None:
        for name in ("a_max", "b_comf", "headway", "delta"):
            _finite(name, getattr(self, name), 0.0, 100.0, lo_open=True)
        _finite("s0", self.s0, 0.0, 50.0)


@dataclass(frozen=True)
class TrafficConfig:
    """Target behaviour and noise (docs/model.md §3)."""

    behaviour: str = "paper"  # "paper" (constant mean speed) or "idm" (reacts to the car ahead)
    sigma_x2: float = 3.0  # [m^2/s^2] longitudinal velocity variance sigma_x^2 (paper)
    sigma_y2: float = 0.707  # [m^2/s^2] lateral velocity variance sigma_y^2 (paper)
    lane_keeping_gain: float = 1.0  # [1/s] k_lat: mean lateral velocity -k_lat * e_y
    half_length: float = 2.5  # [m] target d_sl
    half_width: float = 1.0  # [m] target d_sc
    max_decel: float = 12.6  # [m/s^2] a_j,max, as the ego's 2 |F_min| / m (same class of car)
    idm: IdmParams = field(default_factory=IdmParams)

    def __post_init__(self) -> None:
        _require(self.behaviour in ("paper", "idm"), "behaviour", "one of ['idm', 'paper']",
                 self.behaviour)
        _finite("sigma_x2", self.sigma_x2, 0.0, 100.0)
        _finite("sigma_y2", self.sigma_y2, 0.0, 100.0)
        _finite("lane_keeping_gain", self.lane_keeping_gain, 0.0, 10.0)
        _finite("half_length", self.half_length, 0.0, 20.0, lo_open=True)
        _finite("half_width", self.half_width, 0.0, 5.0, lo_open=True)
        _finite("max_decel", self.max_decel, 0.0, 50.0, lo_open=True)


@dataclass(frozen=True)
class RandomTraffic:
    """A seeded stream of targets: the first at x ~ U(first_x), then gaps ~ U(gap) upstream."""

    count: int = 8
    first_x: tuple[float, float] = (-70.0, -15.0)  # [m]
    gap: tuple[float, float] = (12.0, 70.0)  # [m] centre-to-centre
    speed: tuple[float, float] = (10.0, 15.0)  # [m/s] nominal speeds

    def __post_init__(self) -> None:
        _require(isinstance(self.count, int) and 0 <= self.count <= 64, "count",
                 "an integer in [0, 64]", self.count)
        _range_pair("first_x", self.first_x, -1000.0, 100.0)
        _range_pair("gap", self.gap, 6.0, 1000.0)
        _range_pair("speed", self.speed, 0.0, 40.0)


@dataclass(frozen=True)
class Scenario:
    """Initial conditions and traffic of one episode family."""

    name: str = "custom"
    description: str = ""
    ego: EgoStart = field(default_factory=EgoStart)
    targets: tuple[TargetSpec, ...] = ()
    random_traffic: RandomTraffic | None = None
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    time_limit: float = 20.0  # [s] the episode is truncated after this
    mu: float | None = None  # road friction of this scenario (e.g. wet 0.5); None: the car's

    def __post_init__(self) -> None:
        _require(isinstance(self.name, str) and self.name != "", "name", "a non-empty string",
                 self.name)
        _finite("time_limit", self.time_limit, 0.0, 600.0, lo_open=True)
        if self.mu is not None:
            _finite("mu", self.mu, 0.05, 2.0)
        _require(len(self.targets) <= 64, "targets", "at most 64 targets", len(self.targets))

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed, e.g. ``targets=(...)``; validated again."""
        return dataclasses.replace(self, **changes)

    def with_target(self, index: int, **changes: Any) -> Scenario:
        """A copy with target ``index`` changed, e.g. ``with_target(1, x=-70.0)``."""
        targets = list(self.targets)
        targets[index] = dataclasses.replace(targets[index], **changes)
        return self.replace(targets=tuple(targets))


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms (docs/reward.md); the reward is their sum.

    The defaults are the weights the shipped RL agents were trained with: the earlier,
    smaller progress/speed weights made "brake before the turn and wait" the optimum."""

    progress: float = 0.5  # per metre of route progress
    speed: float = 0.1  # per step, times -(|v - v_cap| / v_limit)
    lateral: float = 0.2  # per step, times -(D / (lane_width / 2))^2
    comfort: float = 0.05  # per step, times -max(0, |a_c| - alpha) / alpha
    safety: float = 0.2  # per step, times -max(0, 1 - min_eta)
    effort: float = 0.0  # per step, times -|action|^2 / 2
    time: float = 0.01  # per step, a constant -1
    collision: float = 30.0  # once, on collision
    offroad: float = 5.0  # once, on leaving the road
    success: float = 20.0  # once, on reaching the goal
    # Rule terms (what the score checks; off by default so v0's reward is unchanged; the v1
    # training configs switch them on).
    overspeed: float = 0.0  # per step, times -max(0, v - limit - tolerance) / 2.23 m/s
    overspeed_tolerance: float = 0.0  # [m/s] above the limit before `overspeed` starts
    accel_bounds: float = 0.0  # per step, times -(excess outside nuPlan's comfort box) [m/s^2]
    accel_margin: float = 0.0  # [m/s^2] the box is shrunk by this on every side
    tyre: float = 0.0  # per step, times -max(0, util - threshold) / (1 - threshold)
    tyre_threshold: float = 0.9  # tyre utilisation where `tyre` starts, in [0, 1)
    jerk: float = 0.0  # per step, times -max(0, |da_lon/dt| - 4.13) / 4.13
    # [m/s^2] > 0: on road zeta the `speed` term's v_cap is min(v_cap, sqrt(v_cap(C1)^2 +
    # 2 a |s|)), the speed from which the turn's entry cap is reached braking at a, instead of
    # the printed cliff from the limit to 4 m/s at C1 (which rewards arriving at the turn at
    # 15 m/s; on v1 that leaves the road). 0: the printed v_cap (v0's agents).
    speed_preview_decel: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _finite(f.name, getattr(self, f.name), 0.0, 1e4)
        _finite("speed_preview_decel", self.speed_preview_decel, 0.0, 20.0)
        _finite("tyre_threshold", self.tyre_threshold, 0.0, 0.99)
        _finite("accel_margin", self.accel_margin, 0.0, 2.0)


@dataclass(frozen=True)
class SensorConfig:
    """What the ego senses of the targets and of the road (docs/dynamics.md, "Options"). All
    off by default.

    Noise and dropouts act on the observation only, never on the simulator state; they are
    drawn from the env's seeded generator. ``mu_noise`` and ``mu_bias`` shape v1's friction
    estimate ``mu_hat = mu (1 + mu_bias) + mu_noise n`` (n ~ N(0, 1) every step); v0's
    observation has no mu_hat, so they are RightTurn-v1 options."""

    position_noise: float = 0.0  # [m] std of white Gaussian noise on each sensed x, y
    velocity_noise: float = 0.0  # [m/s] std of white Gaussian noise on each sensed vx, vy
    dropout: float = 0.0  # probability that a target in range is missed in a step
    mu_noise: float = 0.0  # [-] std of white Gaussian noise on mu_hat (v1)
    mu_bias: float = 0.0  # [-] relative bias of mu_hat: 0.2 reports mu 20 % high (v1)

    def __post_init__(self) -> None:
        _finite("position_noise", self.position_noise, 0.0, 10.0)
        _finite("velocity_noise", self.velocity_noise, 0.0, 10.0)
        _finite("dropout", self.dropout, 0.0, 1.0)
        _finite("mu_noise", self.mu_noise, 0.0, 1.0)
        _finite("mu_bias", self.mu_bias, -0.9, 1.0)

    @property
    def active(self) -> bool:
        """True if the sensed targets differ from the simulator's (noise or dropouts)."""
        return self.position_noise > 0 or self.velocity_noise > 0 or self.dropout > 0

    @property
    def friction_active(self) -> bool:
        """True if mu_hat differs from the episode's mu."""
        return self.mu_noise > 0 or self.mu_bias != 0


@dataclass(frozen=True)
class EnvConfig:
    """Simulation, sensing, map and reward settings of RightTurn-v0, -v1 and -v2 (the defaults
    below are v0's and v1's; :data:`VERSION_DEFAULTS` lists v2's differences).

    ``vehicle`` defaults to the paper's car. RightTurn-v1 resolves the config with
    :func:`load_env_config`: there the default car becomes v1's saturating-tyre,
    actuator-limited one (:func:`default_vehicle`), and a mapping overrides fields of it."""

    dt: float = 0.1  # [s] one env step: the controller runs at 10 Hz (Sec. IV)
    substep: float = 0.005  # [s] integration step T of eq (9)
    integrator: str = "rk4"  # "rk4" (default plant) or "euler" (the paper's eq (9))
    n_target_slots: int = 6  # target slots in the observation, nearest first
    sensing_radius: float = 35.0  # [m] (Sec. IV)
    speed_limit: float = 15.0  # [m/s] v_limit, eq (17)
    comfort_accel: float = 3.0  # [m/s^2] alpha, eq (17)
    x_goal: float = 45.0  # [m] goal: on road gamma with x >= x_goal
    offroad_margin: float = 0.5  # [m] off road when |D| > lane_width/2 + margin
    reaction_time: float = 0.7  # [s] t_r (Sec. IV)
    lateral_braking_space: float = 0.5  # [m] d_bc (Sec. IV)
    prediction_samples: int = 16  # samples of 0.1 s for collision_probability (1.6 s)
    ttc_horizon: float = 10.0  # [s]
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    reward: RewardConfig = field(default_factory=RewardConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    mu_range: tuple[float, float] | None = None  # draw mu ~ U(range) per episode (option)
    # How the score counts a collision: "any" contact scores 0 (the benchmark's default), or
    # only one nuPlan holds the ego "at_fault" for (merge_env/scoring.py, docs/metrics.md).
    collision_scoring: str = "any"  # one of COLLISION_SCORING
    # Targets' speed changes within the tyres' limit, mu g of the episode's road: IDM braking
    # at most min(max_decel, mu g), and the driven speed W_x moving by at most mu g dt a step
    # (RightTurn-v2; docs/world-v2.md). v1's IDM brakes at 12.6 m/s^2 > 1.0 g.
    targets_within_friction: bool = False

    def __post_init__(self) -> None:
        _finite("dt", self.dt, 0.0, 1.0, lo_open=True)
        _finite("substep", self.substep, 0.0, self.dt, lo_open=True)
        ratio = self.dt / self.substep
        _require(abs(ratio - round(ratio)) < 1e-9, "substep", "a divisor of dt", self.substep)
        _require(self.integrator in ("euler", "rk4"), "integrator", "one of ['euler', 'rk4']",
                 self.integrator)
        _require(isinstance(self.n_target_slots, int) and 1 <= self.n_target_slots <= 32,
                 "n_target_slots", "an integer in [1, 32]", self.n_target_slots)
        _finite("sensing_radius", self.sensing_radius, 0.0, 500.0, lo_open=True)
        _finite("speed_limit", self.speed_limit, 0.0, 40.0, lo_open=True)
        _finite("comfort_accel", self.comfort_accel, 0.0, 20.0, lo_open=True)
        _finite("x_goal", self.x_goal, 9.0, 110.0)
        _finite("offroad_margin", self.offroad_margin, 0.0, 10.0)
        _finite("reaction_time", self.reaction_time, 0.0, 5.0)
        _finite("lateral_braking_space", self.lateral_braking_space, 0.0, 10.0)
        _require(isinstance(self.prediction_samples, int) and 1 <= self.prediction_samples <= 100,
                 "prediction_samples", "an integer in [1, 100]", self.prediction_samples)
        _finite("ttc_horizon", self.ttc_horizon, 0.0, 100.0, lo_open=True)
        if self.mu_range is not None:
            _range_pair("mu_range", self.mu_range, 0.05, 2.0)
        _one_of("collision_scoring", self.collision_scoring, COLLISION_SCORING)

    @property
    def substeps_per_step(self) -> int:
        return int(round(self.dt / self.substep))

    @property
    def s_goal(self) -> float:
        """[m] route coordinate of the goal line (merge_env.geometry.goal_route_s)."""
        return geo.goal_route_s(self.x_goal)


# --------------------------------------------------------------------------- loading


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _convert(tp: Any, value: Any, path: str) -> Any:
    tp, optional = _strip_optional(tp)
    if value is None:
        if optional:
            return None
        raise ValueError(f"{path}: must not be empty")
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        return from_dict(tp, value, path)
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{path}: must be a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{path}: must be a list of {len(args)} values, got {len(value)}")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in pairs)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{path}: must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{path}: must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{path}: must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{path}: must be a string, got {value!r}")
        return value
    raise TypeError(f"{path}: unsupported config type {tp!r}")


def from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass ``cls`` from a mapping; unknown keys and bad values raise ValueError."""
    name = path or cls.__name__
    if not isinstance(data, dict):
        raise ValueError(f"{name}: must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted((k for k in data if k not in fields), key=str)
    if unknown:
        keys = ", ".join(f"{path}.{k}" if path else str(k) for k in unknown)
        raise ValueError(f"{keys}: unknown key(s) in {name} (allowed: {sorted(fields)})")
    missing = [k for k, f in fields.items() if k not in data and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        keys = ", ".join(f"{path}.{k}" if path else k for k in missing)
        raise ValueError(f"{keys}: required key(s) missing in {name}")
    kwargs = {k: _convert(hints[k], v, f"{name}.{k}" if path else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(f"{path}.{msg}" if path else msg) from None


def load_yaml(cls: type[T], path: str | Path, prefix: str = "") -> T:
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    return from_dict(cls, data, prefix)


def load_named_config(cls: type[T], kind: str, spec: Any, default: str) -> T:
    """A ``cls`` config (a frozen dataclass) from an instance, a mapping, a YAML path, a name of
    ``configs/<kind>/NAME.yaml``, or (None) ``configs/<kind>/<default>.yaml``; errors name the
    field under ``kind`` (``mpc.n_steps ...``), or the configs there is to choose from. The one
    loader of the policies' configs (merge_agents.mpc, merge_agents.pdm)."""
    if isinstance(spec, cls):
        return spec
    if isinstance(spec, dict):
        return from_dict(cls, spec, kind)
    path = config_file(kind, default if spec is None else spec)
    if path is None or not path.is_file():
        raise ValueError(f"{kind} config not found: {str(spec)!r} (a YAML path or one of: "
                         f"{', '.join(config_names(kind))})")
    return load_yaml(cls, path, kind)


def scenario_names() -> list[str]:
    return config_names("scenarios")


def load_scenario(spec: str | Path | Scenario | dict) -> Scenario:
    """A scenario by registered name (``configs/scenarios/NAME.yaml``), YAML path, mapping or
    object."""
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, dict):
        return from_dict(Scenario, spec, "scenario")
    path = config_file("scenarios", spec)
    if path is None:
        raise ValueError(
            f"scenario must be one of {scenario_names()} or a YAML file, got {str(spec)!r}")
    return load_yaml(Scenario, path, "scenario")


ENV_VERSIONS = (0, 1, 2)
# Where a world version's defaults differ from EnvConfig's own (v0's and v1's): v2 sees 150 m
# (AASHTO's right-turn sight distance, 97.5 m at 15 m/s, with room for the speed noise and
# the phantom), holds every target of the shipped scenarios (8 for `random`) and has targets
# that brake within friction (docs/world-v2.md).
VERSION_DEFAULTS: dict[int, dict[str, Any]] = {
    0: {},
    1: {},
    2: {"sensing_radius": 150.0, "n_target_slots": 8, "targets_within_friction": True},
}


def default_vehicle(version: int) -> VehicleParams:
    """The car of RightTurn-v{version}: 0 the paper's; 1 and 2 the physically honest one."""
    _require(version in ENV_VERSIONS, "version", f"one of {list(ENV_VERSIONS)}", version)
    return VehicleParams() if version == 0 else v1_vehicle()


def version_defaults(version: int) -> EnvConfig:
    """RightTurn-v{version}'s default config: its car and VERSION_DEFAULTS on EnvConfig's."""
    return EnvConfig(vehicle=default_vehicle(version), **VERSION_DEFAULTS[version])


def _merge(base: Any, override: Any) -> Any:
    """``override`` on top of ``base``, recursively for mappings (unknown keys are kept, so
    that validation reports them)."""
    if isinstance(base, dict) and isinstance(override, dict):
        out = dict(base)
        for k, v in override.items():
            out[k] = _merge(base[k], v) if k in base else v
        return out
    return override


def load_env_config(spec: str | Path | EnvConfig | dict | None, version: int = 0) -> EnvConfig:
    """The env's config with its ``vehicle`` resolved for RightTurn-v{version}.

    A mapping or YAML file overrides fields of the version's defaults (so ``vehicle: {mu:
    0.5}`` on v1 is v1's car on a wet road, and ``sensing_radius: 35`` on v2 is v2 with the
    paper's sight line); an ``EnvConfig`` is taken as it is, except that its fields left at
    EnvConfig's defaults take the version's (:data:`VERSION_DEFAULTS`; on v1 and v2 the
    default, paper's, car becomes v1's: the paper's car on v1 would be v0). To set such a
    field to EnvConfig's default on v2 explicitly, pass a mapping."""
    base = default_vehicle(version)
    if spec is None:
        return version_defaults(version)
    if isinstance(spec, EnvConfig):
        if version != 0 and spec.vehicle == VehicleParams():
            spec = dataclasses.replace(spec, vehicle=base)
        plain = EnvConfig()
        left = {k: v for k, v in VERSION_DEFAULTS[version].items()
                if getattr(spec, k) == getattr(plain, k)}
        if left:
            spec = dataclasses.replace(spec, **left)
        return _check_version_options(spec, version)
    if not isinstance(spec, dict):
        with open(spec, encoding="utf-8") as fh:
            spec = yaml.safe_load(fh) or {}
    if not isinstance(spec, dict):
        raise ValueError(f"env_config: must be a mapping, got {type(spec).__name__}")
    spec = {**VERSION_DEFAULTS[version], **spec}
    vehicle = spec.get("vehicle")
    if isinstance(vehicle, dict) or "vehicle" not in spec:
        spec = {**spec, "vehicle": _merge(dataclasses.asdict(base), vehicle or {})}
    return _check_version_options(from_dict(EnvConfig, spec, "env_config"), version)


def _check_version_options(cfg: EnvConfig, version: int) -> EnvConfig:
    """Options that only one version's observation carries: the friction estimate is v1's."""
    if version == 0:
        for name in ("mu_noise", "mu_bias"):
            value = getattr(cfg.sensors, name)
            _require(value == 0, f"env_config.sensors.{name}",
                     "0 on RightTurn-v0 (only v1's observation has the friction estimate "
                     "mu_hat)", value)
    return cfg
