"""MPC parameters (docs/model.md §6): frozen, validated, loaded from YAML.

Every field is documented in ``configs/mpc/paper.yaml``; the loader is the project's
``merge_env.config.from_dict`` (unknown keys and bad types raise ``ValueError`` naming the
field), and ``__post_init__`` checks ranges, so a bad value names the field and its range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from merge_env.config import config_dir, from_dict, load_named_config
from merge_env.validation import finite as _check
from merge_env.validation import integer as _check_int

SOLVER_NAMES = ("newton", "bfgs", "scipy-lbfgsb", "scipy-slsqp")
PREDICTION_TYRES = ("plant", "linear", "fiala")


@dataclass(frozen=True)
class NewtonSettings:
    """Projected Gauss-Newton (``solver: newton``, agents/mpc/newton.py)."""

    max_iterations: int = 40  # Gauss-Newton iterations (one model + box QP each)
    # Converged when the projected gradient ||z - P(z - dJ/dz)||_inf, the first-order KKT
    # residual of the box problem on the normalised inputs z in [-1, 1]^2M, is at most this.
    gtol: float = 1.0e-4
    # Stop (not converged) after this many consecutive rejected full steps: z sits on a kink
    # or jump of J, where no step reaches gtol (docs/mpc-solver.md).
    max_failed_steps: int = 10

    def __post_init__(self) -> None:
        _check_int("max_iterations", self.max_iterations, 1, 10000)
        _check("gtol", self.gtol, 0.0, 1.0, lo_open=True)
        _check_int("max_failed_steps", self.max_failed_steps, 1, 10000)


@dataclass(frozen=True)
class BfgsSettings:
    """Projected BFGS (``solver: bfgs``) and the scipy comparison back ends
    (``scipy-lbfgsb``, ``scipy-slsqp``)."""

    max_iterations: int = 40
    ftol: float = 1.0e-7  # stop when an iteration cuts J by less than this fraction
    gtol: float = 1.0e-6  # or when the projected gradient's largest entry is below this

    def __post_init__(self) -> None:
        _check_int("max_iterations", self.max_iterations, 1, 100000)
        _check("ftol", self.ftol, 0.0, 1.0, lo_open=True)
        _check("gtol", self.gtol, 0.0, 1.0, lo_open=True)


@dataclass(frozen=True)
class MPCConfig:
    """Move-blocking NMPC of Huang & Panagou (2017), Sec. III.

    The defaults are ``configs/mpc/paper.yaml`` (a test holds them equal), so ``MPCConfig()``
    and ``MPCPolicy()`` are the same controller."""

    # Horizon and move blocking, eqs (9)-(13).
    dt: float = 0.005  # [s] Euler step T
    n_steps: int = 320  # N
    n_blocks: int = 8  # M (r = N / M steps per block)
    n_samples: int = 16  # K (one sample every N / K steps)
    control_period: float = 0.1  # [s] re-solve period (10 Hz)
    # Cost weights, eqs (15)-(18), (23).
    w_force: float = 1.0e-3  # w1, on (F_lf / 1 kN)^2
    w_steer: float = 1.0  # w2, on (delta_i - delta_{i-1})^2 [rad^2]
    steer_cost: str = "change"  # "change" (text of Sec. III-B.1) or "absolute" (printed (15))
    w_dist: float = 50.0  # w3, on D^2 [m^2]
    w_curv: float = 100.0  # w4, on (k_v - k_c)^2 [1/m^2]
    w_speed: float = 1.0  # w5, on (|v| - v_cap)^2 [m^2/s^2]
    w_col: float = 1.0  # w6, on the barrier h(eta)
    w_comfort: float = 100.0  # on max(0, |omega| |v| - alpha)^2 [m^2/s^4] (soft a_c <= alpha)
    w_overspeed: float = 100.0  # on max(0, |v| - v_limit)^2 [m^2/s^2] (soft speed limit)
    # Comfort and actuator terms on the block inputs (our additions, docs/mpc-design.md):
    # a_cmd = 2 F / m, the force's longitudinal acceleration.
    w_lon_accel: float = 0.0  # on max(0, a_cmd - max)^2 + max(0, min - a_cmd)^2 [m^2/s^4]
    lon_accel_min: float = -3.8  # [m/s^2]
    lon_accel_max: float = 2.2  # [m/s^2]
    w_lon_jerk: float = 10.0  # on max(0, |a_cmd change| - lon_jerk_max T)^2 per block [m^2/s^4]
    lon_jerk_max: float = 4.0  # [m/s^3]
    w_steer_rate: float = 1.0e5  # on max(0, |delta change| - steer_rate T)^2 per block [rad^2],
    # steer_rate the vehicle's actuator limit (no term if the vehicle has none)
    approach_decel: float = 3.0  # [m/s^2] v_cap preview on road zeta (0 = the printed cliff)
    # With a friction estimate mu_hat in the observation (v1): v_cap's lateral acceleration
    # (alpha) and approach_decel are kept within this share of mu_hat g, leaving the rest of the
    # friction circle for braking (0.5: sqrt(1 - 0.5^2) = 87 % of mu_hat g left); the dry
    # road's mu_hat = 1 leaves alpha = 3 m/s^2 as it is (0.5 * 9.81 = 4.9).
    friction_share: float = 0.5
    exit_cap_blend: float = 0.0  # [m] v_cap's rise at C2 as a smoothstep over this (0 = jump)
    curvature_blend: float = 0.0  # [m] C1 easement of the tracked k_c at C1, C2 (0 = printed step)
    curvature_speed_eps: float = 0.5  # [m/s] k_v = omega / sqrt(v^2 + eps^2) (regularised)
    # Barrier (22): h = P / ((eta - c)^5 + d (eta - c) + c^5 + d c).
    barrier_p: float = 1.0
    barrier_c: float = 0.3
    barrier_d: float = 0.05
    col_weight_floor: float = 0.5  # w_n falls linearly from 1 to this over the second half
    # Safe region (Fig. 4) and target model (19)-(21).
    reaction_time: float = 0.7  # [s] t_r
    # [m/s^2] a_e,max; None: the vehicle's own (VehicleParams.max_decel: 2 |F_min| / m, at most
    # mu g with saturating tyres)
    ego_max_decel: float | None = None
    target_max_decel: float = 12.6  # [m/s^2] a_j,max
    lateral_braking_space: float = 0.5  # [m] d_bc
    # d_bl of the controller's region: "symmetric" (the paper's, as the metric) or "directional"
    # (the braking space of whoever must brake; docs/mpc-design.md).
    braking_space: str = "directional"
    braking_switch_width: float = 1.0  # [m] w of the directional switch sigma(dl / w)
    braking_corner_width: float = 1.0  # [m] the max(0, .) of the directional d_bl, rounded
    target_half_length: float = 3.5  # [m] d_sl of the targets plus a 1 m margin (mpc-design.md)
    target_half_width: float = 1.0  # [m] d_sc of the targets
    ego_half_length: float = 2.5  # [m] d_sl of the ego
    sigma_x2: float = 3.0  # [m^2/s^2] sigma_x^2 of the target velocity model
    sigma_y2: float = 0.707  # [m^2/s^2] sigma_y^2
    covariance_dt: float = 0.1  # [s] T of eq (20) per sample (the simulator redraws W at 10 Hz)
    # Solver on the normalised inputs, exact derivatives (docs/mpc-solver.md): one of
    # SOLVER_NAMES, each with its own settings below.
    solver: str = "newton"
    newton: NewtonSettings = field(default_factory=NewtonSettings)
    bfgs: BfgsSettings = field(default_factory=BfgsSettings)
    # [s] a solve slower than this is discarded (fallback); None: no wall-clock limit, so the
    # closed loop is reproducible whatever the machine's load (the iteration cap bounds work).
    time_budget: float | None = None
    # Tyre model of the prediction: "plant" (the env's vehicle as it is), or "linear" / "fiala"
    # on the env's vehicle (its mass, geometry, brake balance, mu, input bounds).
    prediction_tyre: str = "plant"
    # Decision layer (docs/model.md §9, agents/mpc/decision.py, docs/mpc-design.md):
    # explicit gap choice, commitment and the fail-safe verifier around the NMPC. False: the
    # paper's plain NMPC (configs/mpc/paper.yaml, `mpc:paper`).
    decision: bool = False
    stop_line_obstacle: bool = True  # while yielding: the stop line as a virtual obstacle
    hold_decel: float = 3.5  # [m/s^2] a_e of the braking space while holding (comfortable stop)
    stop_line_margin: float = 0.0  # [m] the yielding stop is planned this far short of the line
    tracker: bool = False  # targets from the shared Kalman tracker (merge_env/perception.py)
    decision_k_sigma: float = 1.0  # occupancy in the gap ranking: mean +- k sigma
    decision_min_follower_gap: float = 0.0  # [m] bumper gap a gap must keep to its follower
    decision_keep_margin: float = 1.0  # [m] hysteresis: keep the gap while slack >= -this
    decision_switch_margin: float = 2.0  # [m] move to an earlier gap with slack >= this
    decision_delayed_entry_speed: float = 3.0  # [m/s] entry speed behind a delaying leader
    # The comfort box's weight (w_lon_accel) while the chosen gap is reachable within nuPlan's
    # comfortable a_lon: comfort where physics allows it (issue 20 item 5).
    comfort_w_lon_accel: float = 100.0
    # Failure handling.
    max_failures: int = 3  # consecutive failures before braking
    brake_force: float = -7000.0  # [N] F_lf of the braking action

    def __post_init__(self) -> None:
        _check("dt", self.dt, 0.0, 0.1, lo_open=True)
        _check_int("n_steps", self.n_steps, 1, 10000)
        _check_int("n_blocks", self.n_blocks, 1, self.n_steps)
        _check_int("n_samples", self.n_samples, 1, self.n_steps)
        if self.n_steps % self.n_blocks:
            raise ValueError(f"n_blocks must divide n_steps={self.n_steps}, got {self.n_blocks}")
        if self.n_steps % self.n_samples:
            raise ValueError(
                f"n_samples must divide n_steps={self.n_steps}, got {self.n_samples}")
        _check("control_period", self.control_period, 0.0, self.n_steps * self.dt,
               lo_open=True)
        for name in ("w_force", "w_steer", "w_dist", "w_curv", "w_speed", "w_col", "w_comfort",
                     "w_overspeed", "w_lon_accel", "w_lon_jerk", "w_steer_rate"):
            _check(name, getattr(self, name), 0.0, 1.0e9)
        _check("lon_accel_min", self.lon_accel_min, -20.0, 0.0, lo_open=False)
        _check("lon_accel_max", self.lon_accel_max, 0.0, 20.0)
        _check("lon_jerk_max", self.lon_jerk_max, 0.0, 100.0, lo_open=True)
        if self.prediction_tyre not in PREDICTION_TYRES:
            raise ValueError(f"prediction_tyre must be one of {list(PREDICTION_TYRES)}, got "
                             f"{self.prediction_tyre!r}")
        if self.steer_cost not in ("change", "absolute"):
            raise ValueError(
                f"steer_cost must be one of ['absolute', 'change'], got {self.steer_cost!r}")
        _check("approach_decel", self.approach_decel, 0.0, 20.0)
        _check("friction_share", self.friction_share, 0.0, 1.0, lo_open=True)
        _check("braking_corner_width", self.braking_corner_width, 0.0, 10.0)
        _check("exit_cap_blend", self.exit_cap_blend, 0.0, 20.0)
        _check("curvature_blend", self.curvature_blend, 0.0, 5.0)
        _check("curvature_speed_eps", self.curvature_speed_eps, 0.0, 10.0, lo_open=True)
        _check("barrier_p", self.barrier_p, 0.0, 1.0e12, lo_open=True)
        _check("barrier_c", self.barrier_c, 0.0, 10.0)
        _check("barrier_d", self.barrier_d, 0.0, 1.0e6, lo_open=True)
        _check("col_weight_floor", self.col_weight_floor, 0.0, 1.0)
        _check("reaction_time", self.reaction_time, 0.0, 5.0)
        if self.ego_max_decel is not None:
            _check("ego_max_decel", self.ego_max_decel, 0.0, 50.0, lo_open=True)
        _check("target_max_decel", self.target_max_decel, 0.0, 50.0, lo_open=True)
        _check("lateral_braking_space", self.lateral_braking_space, 0.0, 10.0)
        if self.braking_space not in ("symmetric", "directional"):
            raise ValueError("braking_space must be one of ['directional', 'symmetric'], got "
                             f"{self.braking_space!r}")
        _check("braking_switch_width", self.braking_switch_width, 0.0, 100.0, lo_open=True)
        for name in ("target_half_length", "target_half_width", "ego_half_length"):
            _check(name, getattr(self, name), 0.0, 20.0, lo_open=True)
        _check("sigma_x2", self.sigma_x2, 0.0, 100.0)
        _check("sigma_y2", self.sigma_y2, 0.0, 100.0)
        _check("covariance_dt", self.covariance_dt, 0.0, 1.0, lo_open=True)
        if self.solver not in SOLVER_NAMES:
            raise ValueError(f"solver must be one of {list(SOLVER_NAMES)}, got {self.solver!r}")
        for name, cls in (("newton", NewtonSettings), ("bfgs", BfgsSettings)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__} (a mapping in YAML), got "
                                 f"{getattr(self, name)!r}")
        if self.time_budget is not None:
            _check("time_budget", self.time_budget, 0.0, 10.0, lo_open=True)
        for name in ("decision", "tracker", "stop_line_obstacle"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        _check("hold_decel", self.hold_decel, 0.0, 20.0, lo_open=True)
        _check("stop_line_margin", self.stop_line_margin, 0.0, 20.0)
        _check("decision_k_sigma", self.decision_k_sigma, 0.0, 10.0)
        _check("decision_min_follower_gap", self.decision_min_follower_gap, -10.0, 100.0)
        _check("decision_keep_margin", self.decision_keep_margin, 0.0, 50.0)
        _check("decision_switch_margin", self.decision_switch_margin, 0.0, 50.0)
        _check("decision_delayed_entry_speed", self.decision_delayed_entry_speed, 0.0, 15.0,
               lo_open=True)
        _check("comfort_w_lon_accel", self.comfort_w_lon_accel, 0.0, 1.0e9)
        _check_int("max_failures", self.max_failures, 1, 1000)
        _check("brake_force", self.brake_force, -14000.0, 0.0)

    @property
    def block_length(self) -> int:
        """r = N / M steps per block."""
        return self.n_steps // self.n_blocks

    @property
    def sample_every(self) -> int:
        """N / K steps between trajectory samples."""
        return self.n_steps // self.n_samples

    @property
    def steps_per_period(self) -> int:
        """Euler steps in one control period (20 at 10 Hz, T = 0.005 s)."""
        return int(round(self.control_period / self.dt))


def default_config_path() -> Path:
    return config_dir() / "mpc" / "paper.yaml"


def load_mpc_config(spec: MPCConfig | dict | str | Path | None = None) -> MPCConfig:
    """An ``MPCConfig`` from an object, a mapping, a YAML path, a name of
    ``configs/mpc/NAME.yaml`` (e.g. ``"paper-symmetric"``), or (None) the paper defaults in
    ``configs/mpc/paper.yaml``."""
    return load_named_config(MPCConfig, "mpc", spec, default_config_path().stem)


def mpc_config_with(config: MPCConfig | dict | str | Path | None, overrides: dict[str, Any],
                    path: str = "mpc") -> MPCConfig:
    """The MPCConfig ``config`` (as :func:`load_mpc_config` takes it; the CONFIG of an
    ``mpc:CONFIG`` spec is merge_agents.registry.mpc_config_name's) with ``overrides`` applied,
    validated like a YAML file (unknown field, bad type or range: ValueError naming it)."""
    base = load_mpc_config(config)
    allowed = tuple(f.name for f in dataclasses.fields(MPCConfig))
    for key in overrides:
        if key not in allowed:
            raise ValueError(f"{path}.{key}: unknown MPC config field "
                             f"(allowed: {', '.join(allowed)})")
    return from_dict(MPCConfig, {**dataclasses.asdict(base), **overrides}, path)
