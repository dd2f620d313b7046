"""The fail-safe verifier: does a way out exist from this state? (docs/safety-core.md)

:class:`FailSafeVerifier` rolls out the ego's two fail-safes, *stop* and *clear*
(:mod:`merge_env.safety.rollouts`), from a state, against every sensed target's occupancy
(:mod:`merge_env.safety.occupancy`) and the phantom: the worst target the ego cannot see yet,
just outside the sensing radius in road gamma's lane at the speed limit (assumption (b), on by
default). :meth:`FailSafeVerifier.from_env_config` is its one constructor: the env's car,
control step, integrator, speed limit, sensing radius and road, the scenario's traffic model.

The assumptions the guarantee rests on (docs/safety-core.md, each tested):
  (a) a sensed target stays in its lane inside the occupancy of its behaviour class;
  (b) an unsensed one may be just outside the sensing radius at the speed limit;
  (c) the tracker's covariance widens (a);
and the road is at least (1 - mu_margin) mu_hat. Nobody is assumed to brake for the ego.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from merge_env import geometry as geo
from merge_env.actions import ActionMap
from merge_env.dynamics import P_MU, G, VehicleParams, integrator_code
from merge_env.safety import occupancy as occ
from merge_env.safety import rollouts as ro
from merge_env.safety.calibration import K_NON_YIELDING
from merge_env.safety.route import fully_in_lane_s
from merge_env.validation import finite, one_of, require

NEEDS = ("any", "both")


@dataclass(frozen=True)
class FailSafeConfig:
    """The verifier's constants (docs/safety-core.md gives each one's reason)."""

    k_sigma: float = K_NON_YIELDING  # occupancy half-width in sigmas, calibrated path-wise
    mu_margin: float = 0.1  # the one margin: the road may be this much worse than mu_hat
    headroom: float = 0.9  # the controllers' share of that road's ellipse (tracking)
    check_dt: float = 0.05  # [s] footprint checks along the rollouts
    substep: float = 0.01  # [s] the rollouts' integration step
    horizon: float = 10.0  # [s] the check's cap
    speed_tol: float = 0.05  # [m/s] "no slower than the follower" within this
    lookahead_min: float = 3.0  # [m] pure pursuit's look-ahead at standstill
    lookahead_gain: float = 0.4  # [s] its growth with speed
    lookahead_max: float = 10.0  # [m]
    # [m] an IDM target with no leader this close (and that lane sensed) keeps its speed
    free_gap: float = 100.0

    def __post_init__(self) -> None:
        finite("k_sigma", self.k_sigma, 0.0, 10.0)
        finite("mu_margin", self.mu_margin, 0.0, 0.9)
        finite("headroom", self.headroom, 0.0, 1.0, lo_open=True)
        finite("check_dt", self.check_dt, 0.005, 0.5)
        finite("substep", self.substep, 0.001, self.check_dt)
        finite("horizon", self.horizon, 0.5, 30.0)
        finite("speed_tol", self.speed_tol, 0.0, 5.0)
        finite("lookahead_min", self.lookahead_min, 0.5, 20.0)
        finite("lookahead_gain", self.lookahead_gain, 0.0, 5.0)
        finite("lookahead_max", self.lookahead_max, self.lookahead_min, 50.0)
        finite("free_gap", self.free_gap, 0.0, 1000.0)


@dataclass(frozen=True)
class TargetSet:
    """The targets as the verifier takes them: estimated states ``means`` (n, 4) =
    [x, y, v_x, v_y] (world frame, m and m/s), their covariances ``covs`` (n, 4, 4) and the
    lane headings ``headings`` (n,) [rad]. ``merge_env.perception.TargetTracker`` produces one;
    :meth:`from_observation` reads the observation's slots directly (measurement covariance)."""

    means: np.ndarray
    covs: np.ndarray
    headings: np.ndarray

    def __post_init__(self) -> None:
        n = self.means.shape[0] if np.ndim(self.means) == 2 else -1
        require(np.shape(self.means) == (n, 4), "means", "an array of shape (n, 4)",
                np.shape(self.means))
        require(np.shape(self.covs) == (n, 4, 4), "covs", f"an array of shape ({n}, 4, 4)",
                np.shape(self.covs))
        require(np.shape(self.headings) == (n,), "headings", f"an array of shape ({n},)",
                np.shape(self.headings))
        for name in ("means", "covs", "headings"):
            require(bool(np.all(np.isfinite(getattr(self, name)))), name, "finite",
                    "non-finite entries")

    @classmethod
    def empty(cls) -> TargetSet:
        return cls(np.zeros((0, 4)), np.zeros((0, 4, 4)), np.zeros(0))

    @classmethod
    def from_arrays(cls, means: np.ndarray, covs: np.ndarray | None = None,
                    headings: np.ndarray | None = None) -> TargetSet:
        m = np.ascontiguousarray(np.asarray(means, dtype=np.float64).reshape(-1, 4))
        n = m.shape[0]
        c = (np.zeros((n, 4, 4)) if covs is None
             else np.ascontiguousarray(np.asarray(covs, dtype=np.float64)))
        h = (np.arctan2(m[:, 3], m[:, 2]) if headings is None
             else np.ascontiguousarray(np.asarray(headings, dtype=np.float64).reshape(-1)))
        return cls(m, c, h)

    @classmethod
    def from_observation(cls, obs: np.ndarray, position_noise: float = 0.0,
                         velocity_noise: float = 0.0) -> TargetSet:
        """The observation's present target slots, each with the sensor's measurement
        covariance diag(pos^2, pos^2, vel^2, vel^2) (``SensorConfig``'s noise)."""
        from merge_env.observation import decode_observation

        return cls.from_slots(decode_observation(obs).targets, position_noise, velocity_noise)

    @classmethod
    def from_slots(cls, slots: list[dict], position_noise: float = 0.0,
                   velocity_noise: float = 0.0) -> TargetSet:
        """:meth:`from_observation` from an observation already decoded (its ``targets``)."""
        n = len(slots)
        means = np.array([[t["x"], t["y"], t["vx"], t["vy"]] for t in slots]).reshape(n, 4)
        cov = np.diag([position_noise ** 2] * 2 + [velocity_noise ** 2] * 2)
        headings = np.array([t["heading"] for t in slots]).reshape(n)
        return cls.from_arrays(means, np.repeat(cov[None], n, axis=0).reshape(n, 4, 4),
                               headings)

    def __len__(self) -> int:
        return int(self.means.shape[0])

    def with_phantom(self, ego_x: float, ego_y: float, sensing_radius: float, speed: float
                     ) -> TargetSet:
        """These targets plus the *phantom*: a target on road gamma's centre line where the
        lane leaves the sensing radius upstream of the ego, at ``speed``. The sensor reports a
        target whose centre is within the radius, so this is the nearest one it can miss."""
        dy = geo.GAMMA_Y - ego_y
        if abs(dy) >= sensing_radius:
            x_p = ego_x  # the lane is out of range here: the phantom is abeam
        else:
            x_p = ego_x - math.sqrt(sensing_radius * sensing_radius - dy * dy)
        row = np.array([[x_p, geo.GAMMA_Y, speed, 0.0]])
        return TargetSet(np.vstack([self.means, row]),
                         np.concatenate([self.covs, np.zeros((1, 4, 4))]),
                         np.append(self.headings, 0.0))


@dataclass(frozen=True)
class Verdict:
    """What :meth:`FailSafeVerifier.verify` found (figures in SI units)."""

    stop_safe: bool
    clear_safe: bool
    stop_action: np.ndarray  # normalised action of the stop controller now, in [-1, 1]^2
    clear_action: np.ndarray  # normalised action of the clear controller now
    stop_reason: str  # "ok" or why not (rollouts.REASON_NAMES)
    clear_reason: str  # "unchecked": not rolled out, stop was verified first
    stop_time_s: float  # [s] until the car stands (or the check ended)
    stop_clearance_m: float  # smallest separation from an occupancy or lane band
    stop_front_y: float  # [m] the front edge's y where the stop ended
    clear_time_s: float  # [s] until clear settled (or the check ended)
    clear_clearance_m: float
    stop_target: int  # index of the limiting target (-1: none; len(targets): the phantom)
    clear_target: int
    step_clearance_m: float  # check_action only: the proposed step's own separation

    @property
    def safe(self) -> bool:
        """At least one fail-safe is verified."""
        return self.stop_safe or self.clear_safe

    def action(self, prefer: str = "stop") -> np.ndarray | None:
        """The verified fail-safe's action (``prefer``'s if both are), None if neither."""
        one_of("prefer", prefer, ("stop", "clear"))
        if self.stop_safe and (prefer == "stop" or not self.clear_safe):
            return self.stop_action
        return self.clear_action if self.clear_safe else None


@dataclass(frozen=True)
class ActionCheck:
    """What :meth:`FailSafeVerifier.check_action` found."""

    safe: bool  # the step is clear of every occupancy and a fail-safe exists after it
    state: np.ndarray  # the ego state predicted after the step
    applied: np.ndarray  # the actuator state predicted after the step
    verdict: Verdict  # the fail-safe check from that state


class FailSafeVerifier:
    """The fail-safe verifier (module docstring): pure, shared by every policy.

    Built by :meth:`from_env_config`. ``stop_target`` and ``clear_target`` index the given
    targets; the phantom's index is ``len(targets)``."""

    def __init__(self, vehicle: VehicleParams, config: FailSafeConfig, *, sigma_x2: float,
                 sigma_y2: float, lane_keeping_gain: float, target_half_length: float,
                 target_half_width: float, behaviour: str, idm: Any,
                 brake_cap: float, speed_limit: float, dt: float, substep: float,
                 integrator: str, max_offset: float, sensing_radius: float | None,
                 phantom: bool = True) -> None:
        self.vehicle, self.config = vehicle, config
        if sensing_radius is not None:
            finite("sensing_radius", sensing_radius, 0.0, 500.0, lo_open=True)
        self.sensing_radius = sensing_radius  # None: every target is seen
        self.phantom = bool(phantom) and sensing_radius is not None
        finite("speed_limit", speed_limit, 0.0, 40.0, lo_open=True)
        self.speed_limit = float(speed_limit)
        finite("dt", dt, 0.0, 1.0, lo_open=True)
        finite("substep", substep, 0.0, dt, lo_open=True)
        ratio = dt / substep
        require(abs(ratio - round(ratio)) < 1e-9, "substep", "a divisor of dt", substep)
        self.dt, self.substep = dt, substep
        self._n_sub = int(round(ratio))
        self._method = integrator_code(integrator)
        self.action_map = ActionMap.from_vehicle(vehicle)
        self._vp = vehicle.as_array()
        one_of("behaviour", behaviour, tuple(occ.CLASSES))
        self.behaviour = behaviour
        cfg, veh = config, vehicle
        sp = np.zeros(1, dtype=ro.SP_DTYPE)[0]
        sp["k"] = cfg.k_sigma
        sp["ego_l"], sp["ego_w"] = veh.half_length, veh.half_width
        sp["t_l"], sp["t_w"] = target_half_length, target_half_width
        sp["mass"], sp["b"], sp["wheelbase"] = veh.mass, veh.b, veh.wheelbase
        sp["kus"] = veh.understeer_gradient
        sp["force_min"], sp["force_max"] = veh.force_min, veh.force_max
        sp["steer_max"] = veh.steer_max
        sp["ld_min"], sp["ld_gain"] = cfg.lookahead_min, cfg.lookahead_gain
        sp["ld_max"] = cfg.lookahead_max
        sp["speed_limit"], sp["speed_tol"] = speed_limit, cfg.speed_tol
        sp["mu_margin"], sp["headroom"] = cfg.mu_margin, cfg.headroom
        # Front drive: the driven axle carries b / L of the weight (static loads).
        sp["drive_share"] = veh.b / veh.wheelbase
        sp["control_dt"], sp["check_dt"] = dt, cfg.check_dt
        sp["substep"], sp["method"] = cfg.substep, self._method
        sp["horizon"] = cfg.horizon
        sp["sx2"], sp["sy2"], sp["klat"] = sigma_x2, sigma_y2, lane_keeping_gain
        sp["noise_dt"] = occ.NOISE_STEP
        sp["behaviour"] = occ.CLASSES[behaviour]
        sp["idm_a"], sp["idm_b"], sp["idm_delta"] = idm.a_max, idm.b_comf, idm.delta
        sp["idm_T"], sp["idm_s0"], sp["b_max"] = idm.headway, idm.s0, brake_cap
        sp["free_gap"] = cfg.free_gap
        sp["radius"] = math.inf if sensing_radius is None else sensing_radius
        sp["s_in_lane"] = fully_in_lane_s(veh.half_length, veh.half_width)
        sp["max_offset"] = max_offset
        self.params = sp

    @classmethod
    def from_env_config(cls, env_config: Any, traffic: Any = None,
                        config: FailSafeConfig | None = None, *, phantom: bool = True,
                        mu: float | None = None) -> FailSafeVerifier:
        """The verifier for an env's ``EnvConfig`` (its car, step, integrator, speed limit,
        sensing radius, off-road margin) and a scenario's ``TrafficConfig`` (behaviour, noise,
        lane keeping, target size, IDM; default the paper's). ``phantom``: the unseen target
        at the sensing radius (on by default). The targets' braking cap is the world's:
        min(max_decel, mu g) on a world whose targets brake within friction, ``mu`` the road's
        (default the car's)."""
        from merge_env.config import TrafficConfig

        tr = traffic or TrafficConfig()
        road_mu = env_config.vehicle.mu if mu is None else mu
        cap = (min(tr.max_decel, road_mu * G) if env_config.targets_within_friction
               else tr.max_decel)
        return cls(env_config.vehicle, config or FailSafeConfig(), sigma_x2=tr.sigma_x2,
                   sigma_y2=tr.sigma_y2, lane_keeping_gain=tr.lane_keeping_gain,
                   target_half_length=tr.half_length, target_half_width=tr.half_width,
                   behaviour=tr.behaviour, idm=tr.idm,
                   brake_cap=cap, speed_limit=env_config.speed_limit, dt=env_config.dt,
                   substep=env_config.substep, integrator=env_config.integrator,
                   max_offset=0.5 * geo.LANE_WIDTH + env_config.offroad_margin,
                   sensing_radius=env_config.sensing_radius, phantom=phantom)

    # ------------------------------------------------------------------ helpers

    @staticmethod
    def _state(ego: np.ndarray, applied: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        e = np.ascontiguousarray(ego, dtype=np.float64).reshape(-1)
        u = (np.zeros(2) if applied is None
             else np.ascontiguousarray(applied, dtype=np.float64).reshape(-1))
        if e.shape != (6,) or u.shape != (2,) or not math.isfinite(e.sum() + u.sum()):
            require(e.shape == (6,) and bool(np.all(np.isfinite(e))), "ego",
                    "a finite state [v_l, v_c, omega, x, y, theta]", np.asarray(ego).tolist())
            require(u.shape == (2,) and bool(np.all(np.isfinite(u))), "applied",
                    "a finite actuator state [F_l, delta_f]", np.asarray(applied).tolist())
        return e, u

    @staticmethod
    def _mu(mu_hat: float) -> float:
        finite("mu_hat", mu_hat, 0.05, 2.0)
        return float(mu_hat)

    @staticmethod
    def _need(need: str) -> bool:
        one_of("need", need, NEEDS)
        return need == "both"

    def with_phantom(self, ego: np.ndarray, targets: TargetSet) -> TargetSet:
        """``targets`` plus the phantom (assumption (b)) if the verifier has one."""
        if not self.phantom:
            return targets
        return targets.with_phantom(float(ego[3]), float(ego[4]), self.sensing_radius,
                                    self.speed_limit)

    def _normalised(self, force: float, steer: float) -> np.ndarray:
        return np.clip(self.action_map.to_normalised(np.array([force, steer])), -1.0, 1.0)

    def _verdict(self, out: np.ndarray) -> Verdict:
        commands = out[ro.OUT_STOP_FORCE:ro.OUT_CLEAR_STEER + 1].reshape(2, 2)
        actions = np.clip(self.action_map.to_normalised(commands), -1.0, 1.0)
        return Verdict(
            stop_safe=bool(out[ro.OUT_STOP_OK] > 0.5), clear_safe=bool(out[ro.OUT_CLEAR_OK] > 0.5),
            stop_action=actions[0], clear_action=actions[1],
            stop_reason=ro.REASON_NAMES[int(out[ro.OUT_STOP_REASON])],
            clear_reason=ro.REASON_NAMES[int(out[ro.OUT_CLEAR_REASON])],
            stop_time_s=float(out[ro.OUT_STOP_TIME]),
            stop_clearance_m=float(out[ro.OUT_STOP_CLEARANCE]),
            stop_front_y=float(out[ro.OUT_STOP_FRONT_Y]),
            clear_time_s=float(out[ro.OUT_CLEAR_TIME]),
            clear_clearance_m=float(out[ro.OUT_CLEAR_CLEARANCE]),
            stop_target=int(out[ro.OUT_STOP_TARGET]), clear_target=int(out[ro.OUT_CLEAR_TARGET]),
            step_clearance_m=float(out[ro.OUT_STEP_CLEARANCE]))

    # ------------------------------------------------------------------ API

    def verify(self, ego: np.ndarray, applied: np.ndarray | None, targets: TargetSet,
               mu_hat: float = 1.0, t0: float = 0.0, need: str = "both") -> Verdict:
        """Whether *stop* and *clear* keep the ego safe from ``ego`` (state [v_l, v_c, omega, x,
        y, theta]) with the actuators at ``applied`` ([F_l, delta_f]; None = zero), the
        targets' estimates of time 0 and the ego at time ``t0`` >= 0, on a road whose friction
        the ego estimates as ``mu_hat``; with each controller's action now. ``need="any"``
        skips *clear* once *stop* is verified."""
        e, u = self._state(ego, applied)
        mu = self._mu(mu_hat)
        finite("t0", t0, 0.0, 10.0)
        tg = self.with_phantom(e, targets)
        no_trace = np.empty((0, ro.TRACE_COLS))
        out = ro.verify_kernel(e, u, tg.means, tg.covs, tg.headings, float(t0), mu,
                               self._need(need), self.params, self._vp, no_trace, no_trace)
        return self._verdict(out)

    def check_action(self, ego: np.ndarray, applied: np.ndarray | None, action: np.ndarray,
                     targets: TargetSet, mu_hat: float = 1.0, need: str = "any",
                     n_chunks: int = 4) -> ActionCheck:
        """Simulate one control step (``dt``) of the normalised ``action`` under the world's
        dynamics (the env's car with mu = mu_hat and its actuator limits), check the step's
        footprint against the occupancy, then :meth:`verify` from the state reached (the
        targets' estimates advanced by ``dt``). ``need="any"`` (the default: what the
        invariant asks) skips *clear* once *stop* is verified; ``"both"`` rolls out both."""
        e, u = self._state(ego, applied)
        mu = self._mu(mu_hat)
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        require(a.shape == (2,) and bool(np.all(np.isfinite(a))), "action",
                "a finite array of shape (2,)", np.asarray(action).tolist())
        command = self.action_map.to_physical(np.clip(a, -1.0, 1.0))
        tg = self.with_phantom(e, targets)
        vp = self._vp.copy()
        vp[P_MU] = mu
        x, u_next, out = ro.step_and_verify(e, u, command, vp, self.substep, self._n_sub,
                                            self._method, int(n_chunks), tg.means, tg.covs,
                                            tg.headings, mu, self._need(need), self.params)
        verdict = self._verdict(out)
        return ActionCheck(safe=verdict.safe, state=x, applied=u_next, verdict=verdict)

    def trace(self, ego: np.ndarray, applied: np.ndarray | None, targets: TargetSet,
              mu_hat: float = 1.0, t0: float = 0.0) -> dict[str, np.ndarray]:
        """The two rollouts of :meth:`verify`, for tests and plots: ``{"stop": rows, "clear":
        rows}``, each row [t, v_l, v_c, omega, x, y, theta, s, speed] at every check sample
        until the rollout ended."""
        e, u = self._state(ego, applied)
        tg = self.with_phantom(e, targets)
        n = int(round(self.config.horizon / self.config.check_dt)) + 1
        stop = np.full((n, ro.TRACE_COLS), np.nan)
        clear = np.full((n, ro.TRACE_COLS), np.nan)
        ro.verify_kernel(e, u, tg.means, tg.covs, tg.headings, float(t0), self._mu(mu_hat),
                         True, self.params, self._vp, stop, clear)
        return {"stop": stop[~np.isnan(stop[:, 0])], "clear": clear[~np.isnan(clear[:, 0])]}

    def can_stop(self, ego: np.ndarray, applied: np.ndarray | None, mu_hat: float = 1.0
                 ) -> bool:
        """Whether *stop* from ``ego`` ends with the car standing, its front short of road
        gamma's lane, ignoring every target: "can the ego still stop before the line"."""
        e, u = self._state(ego, applied)
        empty = TargetSet.empty()
        no_trace = np.empty((0, ro.TRACE_COLS))
        out = ro.verify_kernel(e, u, empty.means, empty.covs, empty.headings, 0.0,
                               self._mu(mu_hat), False, self.params, self._vp, no_trace,
                               no_trace)
        return bool(out[ro.OUT_STOP_OK] > 0.5)

    def stop_action(self, ego: np.ndarray, mu_hat: float = 1.0) -> np.ndarray:
        """The *stop* controller's normalised action at ``ego`` (execute it step by step)."""
        e, _ = self._state(ego, None)
        return self._normalised(*ro.stop_command(e, self._mu(mu_hat), self.params))

    def clear_action(self, ego: np.ndarray, targets: TargetSet, mu_hat: float = 1.0,
                     t0: float = 0.0) -> np.ndarray:
        """The *clear* controller's normalised action at ``ego``."""
        e, _ = self._state(ego, None)
        mu = self._mu(mu_hat)
        tg = self.with_phantom(e, targets)
        rear, _, v_rear, _ = ro.tables(e, tg.means, tg.covs, tg.headings, t0 + self.dt,
                                       self.params)
        envelope = ro.clear_envelope(mu, self.params)
        return self._normalised(*ro.clear_command(e, float(t0), tg.means, tg.covs,
                                                  tg.headings, rear, v_rear, envelope, mu,
                                                  self.params))


__all__ = ["ActionCheck", "FailSafeConfig", "FailSafeVerifier", "TargetSet", "Verdict"]
