"""``pdm`` parameters: frozen, validated, loaded from YAML (``configs/pdm/default.yaml``).

The loader is the project's :func:`merge_env.config.from_dict` (unknown keys and wrong types
raise ``ValueError`` naming the dotted field); ``__post_init__`` checks ranges with
:mod:`merge_env.validation`. Values taken from PDM-Closed's public configuration
(autonomousvision/tuplan_garage, ``pdm_closed_planner.yaml``, ``batch_idm_policy.py``,
``pdm_scorer.py``) are cited in the YAML; the rest are this intersection's adaptation
(docs/pdm.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from merge_env.config import config_dir, load_named_config
from merge_env.validation import finite as _finite
from merge_env.validation import integer as _integer
from merge_env.validation import one_of as _one_of
from merge_env.validation import require as _require

FORECASTS = ("cv", "kalman")
INTEGRATORS = ("euler", "rk4")


@dataclass(frozen=True)
class IdmConfig:
    """The proposals' longitudinal policy (Treiber et al. 2000, PDM's BatchIDMPolicy)."""

    speed_fractions: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)  # of the speed limit
    min_gap: float = 1.0  # [m] s0, bumper to bumper
    headway: float = 1.5  # [s] T
    accel_max: float = 1.5  # [m/s^2] a
    decel_comfort: float = 3.0  # [m/s^2] b (PDM: decel_max, also its clip)
    exponent: float = 10.0  # delta of (v / v0)^delta (PDM's hard-coded acceleration_exponent)
    brake_max: float = 7.0  # [m/s^2] the IDM's own braking is clipped here, not at b
    jerk_max: float = 2.5  # [m/s^3] command jerk limit inside [-jerk_band_decel, a]
    commit_accel: float = 2.0  # [m/s^2] the IDM's a once committed (PDM: 1.5 throughout)
    jerk_band_decel: float = 3.8  # [m/s^2] braking beyond this passes at once (an emergency)
    curve_preview_decel: float = 2.0  # [m/s^2] v0 is previewed down to the turn's v_cap

    def __post_init__(self) -> None:
        _require(1 <= len(self.speed_fractions) <= 10, "speed_fractions",
                 "a list of 1 to 10 fractions", self.speed_fractions)
        for f in self.speed_fractions:
            _finite("speed_fractions", f, 0.0, 1.5, lo_open=True)
        _require(len(set(self.speed_fractions)) == len(self.speed_fractions), "speed_fractions",
                 "a list without duplicates", self.speed_fractions)
        _finite("min_gap", self.min_gap, 0.0, 20.0, lo_open=True)
        _finite("headway", self.headway, 0.0, 10.0)
        _finite("accel_max", self.accel_max, 0.0, 10.0, lo_open=True)
        _finite("decel_comfort", self.decel_comfort, 0.0, 10.0, lo_open=True)
        _finite("exponent", self.exponent, 1.0, 20.0)
        _finite("brake_max", self.brake_max, self.decel_comfort, 15.0)
        _finite("jerk_max", self.jerk_max, 0.0, 1000.0, lo_open=True)
        _finite("commit_accel", self.commit_accel, 0.0, 10.0, lo_open=True)
        _finite("jerk_band_decel", self.jerk_band_decel, 0.0, self.brake_max)
        _finite("curve_preview_decel", self.curve_preview_decel, 0.0, 10.0, lo_open=True)


@dataclass(frozen=True)
class GapConfig:
    """The gap choice: where the virtual leader of each proposal stands (docs/pdm.md)."""

    stop_s: float = 0.0  # [m] route coordinate where the ego's centre stops (C1)
    stop_overrun: float = 2.0  # [m] past stop_s + this the stop line is behind: committed
    clear_x: float = 2.0  # [m] a target whose rear is beyond this x has cleared the crossing
    max_gaps: int = 3  # merge-behind proposals for at most this many conflicting targets
    # An ego at most hold_speed fast past the overrun zone (it stopped there) may still wait:
    # its yield rests where it is, at most hold_extra past the zone, and it is committed at
    # any speed only beyond hold_limit past it (its front in road gamma's lane).
    hold_speed: float = 1.0  # [m/s]
    hold_extra: float = 0.3  # [m] the rest point of a yield at most this far past the zone
    hold_limit: float = 3.0  # [m] committed at any speed beyond the zone's end plus this
    # An ego that drives off past the overrun zone is committed once a stop (at the IDM's
    # comfortable b) would end more than abort_extra past the zone: giving its go up then would
    # leave its front at road gamma's lane edge (proposals.committed).
    abort_extra: float = 0.6  # [m]
    line_speed: float = 3.0  # [m/s] the uncommitted ego crosses the stop line at most this fast
    line_decel: float = 2.0  # [m/s^2] ... previewed at this deceleration before it

    def __post_init__(self) -> None:
        _finite("stop_s", self.stop_s, -20.0, 5.0)
        _finite("stop_overrun", self.stop_overrun, 0.0, 10.0)
        _finite("clear_x", self.clear_x, -5.0, 20.0)
        _integer("max_gaps", self.max_gaps, 0, 8)
        _finite("hold_speed", self.hold_speed, 0.0, 10.0)
        _finite("hold_extra", self.hold_extra, 0.0, 5.0)
        _finite("hold_limit", self.hold_limit, self.hold_extra, 5.0)
        _finite("abort_extra", self.abort_extra, self.hold_extra, self.hold_limit)
        _finite("line_speed", self.line_speed, 0.0, 40.0, lo_open=True)
        _finite("line_decel", self.line_decel, 0.0, 10.0, lo_open=True)


@dataclass(frozen=True)
class TrackerConfig:
    """Path tracking in the simulation: pure pursuit of the offset centre line (rear axle)
    with the understeer feed-forward of the ``rule`` baseline."""

    lookahead_min: float = 3.0  # [m]
    lookahead_gain: float = 0.4  # [s]
    lookahead_max: float = 10.0  # [m]

    def __post_init__(self) -> None:
        _finite("lookahead_min", self.lookahead_min, 0.0, 50.0, lo_open=True)
        _finite("lookahead_gain", self.lookahead_gain, 0.0, 5.0)
        _finite("lookahead_max", self.lookahead_max, self.lookahead_min, 100.0)


@dataclass(frozen=True)
class EscapeConfig:
    """The emergency manoeuvre, PDM-Closed's emergency brake turned round: considered only
    when no proposal scores above 0. Paper targets never brake, so once the ego is in the
    conflict zone with a target closing from behind, braking is the collision; clearing the
    zone at the car's drive limit may not be (docs/pdm.md)."""

    enabled: bool = True
    # [m/s^2] IDM a of the comfortable escape, tried first (below nuPlan's 2.40 bound on a_lon)
    comfort_accel: float = 2.0
    accel_max: float = 5.0  # [m/s^2] IDM a of the hard escape (v1's full drive is 5.4 m/s^2)
    lateral_accel: float = 4.5  # [m/s^2] the turn's v_cap = sqrt(this / |k|) (nuPlan: 4.89)

    def __post_init__(self) -> None:
        _require(isinstance(self.enabled, bool), "enabled", "true or false", self.enabled)
        _finite("accel_max", self.accel_max, 0.0, 15.0, lo_open=True)
        _finite("comfort_accel", self.comfort_accel, 0.0, self.accel_max, lo_open=True)
        _finite("lateral_accel", self.lateral_accel, 0.0, 15.0, lo_open=True)


@dataclass(frozen=True)
class ScorerConfig:
    """PDM's aggregation: multipliers times a weighted average (pdm_scorer.py)."""

    w_progress: float = 5.0
    w_ttc: float = 5.0
    w_comfort: float = 2.0
    progress_min: float = 0.1  # [m] below this best progress every safe proposal scores 1
    target_half_length: float = 2.5  # [m] a sensed target's footprint
    target_half_width: float = 1.0  # [m]
    target_margin: float = 0.5  # [m] added to a target's half length and width (forecast error)
    shoulder: float = 0.5  # [m] paved beyond the lane edge (the env's offroad_margin)

    def __post_init__(self) -> None:
        for name in ("w_progress", "w_ttc", "w_comfort"):
            _finite(name, getattr(self, name), 0.0, 100.0)
        _require(self.w_progress + self.w_ttc + self.w_comfort > 0, "w_progress",
                 "weights with a positive sum", (self.w_progress, self.w_ttc, self.w_comfort))
        _finite("progress_min", self.progress_min, 0.0, 10.0)
        _finite("target_half_length", self.target_half_length, 0.0, 20.0, lo_open=True)
        _finite("target_half_width", self.target_half_width, 0.0, 5.0, lo_open=True)
        _finite("target_margin", self.target_margin, 0.0, 5.0)
        _finite("shoulder", self.shoulder, 0.0, 5.0)


@dataclass(frozen=True)
class PDMConfig:
    """PDM-Closed-style proposal planner (Dauner et al., CoRL 2023) on this intersection."""

    horizon: float = 4.0  # [s] proposals are simulated this long
    control_period: float = 0.1  # [s] the tracker's command is held this long (10 Hz)
    substep: float = 0.01  # [s] integration step of the vehicle model in the simulation
    integrator: str = "euler"  # "euler" or "rk4" (the env's default plant integrator)
    lateral_offsets: tuple[float, ...] = (0.0, -0.3, 0.3)  # [m] from the centre line, left +
    forecast: str = "cv"  # "cv" (constant velocity) or "kalman" (the shared filter)
    idm: IdmConfig = field(default_factory=IdmConfig)
    gaps: GapConfig = field(default_factory=GapConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    scorer: ScorerConfig = field(default_factory=ScorerConfig)
    escape: EscapeConfig = field(default_factory=EscapeConfig)

    def __post_init__(self) -> None:
        _finite("horizon", self.horizon, 0.0, 10.0, lo_open=True)
        _finite("control_period", self.control_period, 0.0, 1.0, lo_open=True)
        _finite("substep", self.substep, 0.0, self.control_period, lo_open=True)
        ratio = self.control_period / self.substep
        _require(abs(ratio - round(ratio)) < 1e-9, "substep", "a divisor of control_period",
                 self.substep)
        ratio = self.horizon / self.control_period
        _require(abs(ratio - round(ratio)) < 1e-9, "horizon", "a multiple of control_period",
                 self.horizon)
        _one_of("integrator", self.integrator, INTEGRATORS)
        _require(1 <= len(self.lateral_offsets) <= 7, "lateral_offsets",
                 "a list of 1 to 7 offsets", self.lateral_offsets)
        for d in self.lateral_offsets:
            # The lane is 3 m wide and the car 2 m: beyond 0.5 m its side leaves the lane.
            _finite("lateral_offsets", d, -0.5, 0.5)
        _require(len(set(self.lateral_offsets)) == len(self.lateral_offsets), "lateral_offsets",
                 "a list without duplicates", self.lateral_offsets)
        _one_of("forecast", self.forecast, FORECASTS)

    @property
    def n_control(self) -> int:
        """Control steps in the horizon (40 at 4 s and 10 Hz)."""
        return int(round(self.horizon / self.control_period))

    @property
    def substeps(self) -> int:
        return int(round(self.control_period / self.substep))


def default_config_path() -> Path:
    return config_dir() / "pdm" / "default.yaml"


def load_pdm_config(spec: PDMConfig | dict | str | Path | None = None) -> PDMConfig:
    """A ``PDMConfig`` from an object, a mapping, a YAML path, a name of
    ``configs/pdm/NAME.yaml``, or (None) ``configs/pdm/default.yaml``."""
    return load_named_config(PDMConfig, "pdm", spec, default_config_path().stem)
