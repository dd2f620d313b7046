"""``rule``: a classical gap-acceptance baseline (the honest floor for the MPC and RL).

It acts from the observation and the static map only, like every policy here, and takes its
safety from the safety core (merge_env.safety, docs/safety-core.md):

* **Steering**: the core's pure pursuit of the centre line (merge_env.safety.pursuit).
* **Speed**: the eq (17) cap, ``sqrt(alpha / |k|)`` in the turn and ``v_limit`` elsewhere, scaled
  by ``speed_margin`` and previewed along the route with a comfortable deceleration, so the car
  is already slow when it reaches the curvature jump at C1. A P-controller on speed gives an
  acceleration, mapped to the per-tyre force ``F_lf = m a / 2`` (two driven front tyres).
* **Gap acceptance**: until it commits, the ego simulates its "go" step with the verifier
  (``check_action``) and goes on only if *clear* is verified from the state it leads to (and,
  before the stop line, *stop* too: it keeps the way back until it is at the line). Otherwise
  it follows a comfortable stopping profile that ends at the stop line. It commits once the
  step leaves *stop* unverified.
* **The way out**: whenever the step it would take is not verified, the ego executes the core's
  fail-safe choice (merge_env.safety.choice).
* **Following**: near and in road gamma's lane, the traffic's own IDM keeps a headway to the
  nearest target ahead in the lane.

Parameters are documented on :class:`RuleConfig` and in docs/rule-baseline.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from merge_agents.base import Policy
from merge_env import geometry as geo
from merge_env.actions import ActionMap
from merge_env.dynamics import VehicleParams
from merge_env.observation import decode_observation
from merge_env.road_map import RoadMap
from merge_env.safety.choice import choose_failsafe
from merge_env.safety.pursuit import pursuit_steer, rear_axle_s
from merge_env.safety.route import target_in_gamma_lane
from merge_env.safety.verifier import FailSafeConfig, FailSafeVerifier, TargetSet
from merge_env.traffic import idm_acceleration


@dataclass(frozen=True)
class RuleConfig:
    """Tunable constants of :class:`RulePolicy` (defaults are the documented baseline)."""

    stop_s: float = 0.0  # [m] stop line: the ego centre waits at C1 (its front 3 m short of road
    # gamma's lane edge)
    lookahead_min: float = 3.0  # [m] pure-pursuit look-ahead at standstill
    lookahead_gain: float = 0.4  # [s] look-ahead grows with speed
    lookahead_max: float = 10.0  # [m]
    speed_margin: float = 0.92  # fraction of v_cap aimed for (keeps a_c under alpha)
    preview_decel: float = 2.0  # [m/s^2] deceleration used to preview slow-downs along s
    stop_decel: float = 3.0  # [m/s^2] comfortable stopping deceleration at the stop line
    speed_gain: float = 1.5  # [1/s] P gain: a = gain * (v_ref - v)
    accel_max: float = 3.0  # [m/s^2]
    decel_max: float = 8.0  # [m/s^2]
    follow_headway: float = 1.2  # [s] IDM desired time headway to a target ahead
    follow_s0: float = 3.0  # [m] IDM jam gap (bumper to bumper)
    follow_b: float = 3.0  # [m/s^2] IDM comfortable deceleration
    follow_delta: float = 4.0  # IDM acceleration exponent
    target_length: float = 5.0  # [m] assumed length of a sensed target (IDM bumper gap)
    # The unseen target at the env's sensing radius (docs/safety-core.md, assumption (b)).
    phantom: bool = True
    failsafe: FailSafeConfig = field(default_factory=FailSafeConfig)

    def __post_init__(self) -> None:
        for name in ("lookahead_min", "lookahead_max", "speed_margin", "preview_decel",
                     "stop_decel", "speed_gain", "accel_max", "decel_max", "follow_headway",
                     "follow_b", "follow_delta", "target_length"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"rule.{name} must be a finite number > 0, got {v!r}")
        if self.lookahead_max < self.lookahead_min:
            raise ValueError("rule.lookahead_max must be >= lookahead_min")
        if not isinstance(self.phantom, bool):
            raise ValueError(f"rule.phantom must be a bool, got {self.phantom!r}")


@dataclass
class _Slot:
    committed: bool = False  # the ego has passed the point where stop is verified: never stop
    waiting: bool = False  # last decision (for inspection / plots)
    reason: str = ""  # the verifier's reasons at the last decision
    failsafe: str = ""  # the fail-safe executed at the last step ("" none, "stop", "clear")
    command: np.ndarray | None = None  # v0: the physical command sent last [N, rad]


class RulePolicy(Policy):
    """Pure pursuit + v_cap speed profile + verified gap acceptance (the module docstring)."""

    name = "rule"

    def __init__(self, road_map: RoadMap | None = None, config: RuleConfig | None = None,
                 vehicle: VehicleParams | None = None, *, env_config: Any = None,
                 traffic: Any = None, **overrides: Any) -> None:
        if env_config is None:
            from merge_env.config import load_env_config
            from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS

            env_config = load_env_config(None, ENV_IDS.index(DEFAULT_ENV_ID))
            if vehicle is not None:
                env_config = replace(env_config, vehicle=vehicle)
        super().__init__(road_map or RoadMap.from_env_config(env_config))
        cfg = config or RuleConfig()
        self.config = replace(cfg, **overrides) if overrides else cfg
        # The policy's knowledge of its own car (not of the simulator state).
        self.vehicle = vehicle or env_config.vehicle
        # The verifier of the env's car, step, integrator, sensing radius and the scenario's
        # traffic (the registry passes them; default the default world's).
        self._verifier = FailSafeVerifier.from_env_config(
            env_config, traffic, self.config.failsafe, phantom=self.config.phantom)
        self._noise = (env_config.sensors.position_noise, env_config.sensors.velocity_noise)
        self._action_map = ActionMap.from_vehicle(self.vehicle)
        self.last_decision: _Slot | None = None

    def new_slot(self) -> _Slot:
        return _Slot()

    # ------------------------------------------------------------------ pieces

    def _steer(self, x: float, y: float, theta: float, speed: float) -> float:
        cfg, veh = self.config, self.vehicle
        return pursuit_steer(x, y, theta, speed, rear_axle_s(x, y, theta, veh.b), 0.0, veh.b,
                             veh.wheelbase, veh.understeer_gradient, cfg.lookahead_min,
                             cfg.lookahead_gain, cfg.lookahead_max, veh.steer_max)

    def _speed_profile(self, s: float) -> float:
        """Previewed v_cap: the highest speed from which every later cap is reachable."""
        cfg, rm = self.config, self.road_map
        v_best = rm.speed_limit
        # Sampling the arc every 0.5 m is enough: v_cap changes smoothly inside the turn.
        for ds in np.arange(0.0, 40.0, 0.5):
            sp = s + float(ds)
            kappa = geo.curvature_at_s(sp)
            if kappa == 0.0:
                cap = rm.speed_limit
            else:
                cap = min(math.sqrt(rm.comfort_accel / abs(kappa)), rm.speed_limit)
            cap *= cfg.speed_margin if kappa != 0.0 else 1.0
            v_best = min(v_best, math.sqrt(cap * cap + 2.0 * cfg.preview_decel * ds))
        return v_best

    def _follow_accel(self, x: float, speed: float, v_des: float, targets: TargetSet
                      ) -> float:
        """The traffic's IDM behind the nearest target ahead in road gamma's lane."""
        cfg = self.config
        gap, v_lead = math.inf, 0.0
        for m, h in zip(targets.means, targets.headings, strict=True):
            if m[0] > x and target_in_gamma_lane(float(m[1]), float(h)):
                g = float(m[0]) - x - cfg.target_length
                if g < gap:
                    gap, v_lead = g, float(math.hypot(m[2], m[3]))
        return idm_acceleration(speed, max(v_des, 0.5), gap, v_lead, cfg.accel_max,
                                cfg.follow_b, cfg.follow_headway, cfg.follow_s0,
                                cfg.follow_delta, cfg.decel_max)

    def _command(self, x: float, y: float, theta: float, speed: float, v_ref: float,
                 targets: TargetSet, *, waiting: bool, to_line: float) -> np.ndarray:
        """The normalised action tracking ``v_ref`` (stopping at the line if ``waiting``)."""
        cfg, veh = self.config, self.vehicle
        accel = cfg.speed_gain * (v_ref - speed)
        if waiting:
            # A P-loop lags a stopping profile; add the kinematic deceleration v^2 / (2 d) that
            # stops the car exactly at the line.
            accel = min(accel, -speed * speed / (2.0 * max(to_line, 0.05)))
        if y > geo.GAMMA_Y - 4.0:
            # Car following only once the ego nears road gamma's lane: earlier, a target that
            # has just cleared the crossing is far ahead by the time the ego gets there.
            accel = min(accel, self._follow_accel(x, speed, v_ref, targets))
        if waiting and v_ref < 0.05:
            accel = -cfg.decel_max  # hold the car still at the line
        accel = min(max(accel, -cfg.decel_max), cfg.accel_max)
        force = min(max(0.5 * veh.mass * accel, veh.force_min), veh.force_max)
        return self._action_map.to_normalised(np.array([force, self._steer(x, y, theta, speed)]))

    # ------------------------------------------------------------------ policy

    def act(self, obs: np.ndarray, slot: _Slot) -> np.ndarray:
        cfg = self.config
        d = decode_observation(obs)
        ego = d.ego_state
        applied = d.applied_input if d.applied_input is not None else slot.command
        mu_hat = d.mu_hat if d.mu_hat is not None else 1.0
        targets = TargetSet.from_slots(d.targets, *self._noise)
        x, y, theta = (float(v) for v in ego[3:6])
        speed = float(math.hypot(ego[0], ego[1]))
        s = -float(d.route["dist_to_c1"])
        v_ref = self._speed_profile(s)
        ver = self._verifier
        slot.failsafe = ""
        verified = False  # the action to execute has been checked and leaves a way out
        if not slot.committed:
            go = self._command(x, y, theta, speed, v_ref, targets, waiting=False, to_line=0.0)
            v = ver.check_action(ego, applied, go, targets, mu_hat, need="both").verdict
            # Go on only if clear is verified after the step and, before the stop line, stop
            # is too: the ego keeps the way back until it is at the line.
            accept = v.clear_safe and (v.stop_safe or s >= cfg.stop_s - 0.3)
            slot.reason = f"clear: {v.clear_reason}, stop: {v.stop_reason}"
            slot.waiting = not accept
            if accept:
                action, verified = go, True
                slot.committed = not v.stop_safe
            else:
                to_line = cfg.stop_s - s
                v_stop = min(v_ref, math.sqrt(2.0 * cfg.stop_decel * max(to_line, 0.0)))
                action = self._command(x, y, theta, speed, v_stop, targets, waiting=True,
                                       to_line=to_line)
        else:
            slot.waiting = False
            action = self._command(x, y, theta, speed, v_ref, targets, waiting=False,
                                   to_line=0.0)
        # Every step it takes must leave a verified way out (the invariant); else the core's
        # fail-safe choice.
        if not verified:
            chk = ver.check_action(ego, applied, action, targets, mu_hat)
            if not chk.safe:
                v = chk.verdict
                slot.reason = f"clear: {v.clear_reason}, stop: {v.stop_reason}"
                pick = choose_failsafe(ver, ego, applied, targets, mu_hat, slot.committed)
                action, slot.committed, slot.failsafe = pick.action, pick.committed, pick.mode
        self.last_decision = slot
        slot.command = self._action_map.to_physical(np.clip(action, -1.0, 1.0))
        return np.asarray(action, dtype=np.float64)
