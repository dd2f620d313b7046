"""``rule``: a classical gap-acceptance baseline (the honest floor for the MPC and RL).

It acts from the observation and the static map only, like every policy here:

* **Steering**: pure pursuit of the centre line (Coulter 1992) from the rear axle, plus the
  linear bicycle's understeer feed-forward ``K_us v^2 kappa`` so that the dynamic bicycle holds
  the pursuit arc instead of drifting wide.
* **Speed**: the eq (17) cap, ``sqrt(alpha / |k|)`` in the turn and ``v_limit`` elsewhere, scaled
  by ``speed_margin`` and previewed along the route with a comfortable deceleration, so the car
  is already slow when it reaches the curvature jump at C1. A P-controller on speed gives an
  acceleration, mapped to the per-tyre force ``F_lf = m a / 2`` (two driven front tyres).
* **Gap acceptance at C1** (``gap_check``): until it commits, the ego decides every step whether
  to go on or to stop at the stop line.

  - ``"verifier"`` (default, docs/model.md §9): the shared fail-safe verifier
    (merge_env.failsafe) simulates the "go" action one step and checks that *clear* (drive
    through the conflict zone at the allowed maximum, RSS distance to the target behind and
    ahead, every target inside its predicted occupancy: mean +- k sigma of eqs 19-21, no
    reaction assumed) is verified from the state it leads to. Only then does the ego go on;
    otherwise it follows a stopping profile that ends at the stop line and waits there.
  - ``"time"`` (the first baseline): the *time gap* of a target is the time its front needs to
    reach the near edge of the ego's crossing path at its current speed; the ego goes only if
    every such gap exceeds ``gap_time`` plus the ego's own time to the stop line. It counts on
    the targets' IDM braking once the ego is in their lane (issue 21).
* **Following**: once in (or entering) road gamma, an IDM term keeps a safe headway to the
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
from merge_env.failsafe import FailSafeConfig, FailSafeVerifier, TargetSet
from merge_env.observation import (
    EGO_INDEX,
    N_TARGET,
    ROUTE_INDEX,
    TARGET_INDEX,
    TARGETS_START,
    ObservationLayout,
    decode_observation,
)
from merge_env.road_map import RoadMap

# Observation indices, from the layout's owner (merge_env.observation).
_VL, _VC, _X, _Y, _TH = (EGO_INDEX[k] for k in ("v_l", "v_c", "x", "y", "theta"))
_DIST_C1 = ROUTE_INDEX["dist_to_c1"]  # = -s
_T0 = TARGETS_START
_T_PRESENT, _T_X, _T_Y, _T_VX = (TARGET_INDEX[k] for k in ("present", "x", "y", "vx"))


GAP_CHECKS = ("verifier", "time")


@dataclass(frozen=True)
class RuleConfig:
    """Tunable constants of :class:`RulePolicy` (defaults are the documented baseline)."""

    gap_time: float = 3.0  # [s] accepted time gap to the next target reaching the conflict zone
    stop_s: float = 0.0  # [m] stop line: the ego centre waits at C1 (its front 3 m short of road
    # gamma's lane edge)
    commit_s: float = 2.0  # [m] past this route coordinate the ego no longer stops: its front is
    # about to enter the lane. Between stop_s and commit_s it keeps checking the gap, because a
    # target can come into sensing range (35 m) after the ego has started.
    conflict_x: float = -1.0  # [m] near edge of the ego's crossing path on road gamma (x)
    clear_x: float = 2.0  # [m] a target whose rear is beyond this x has cleared the crossing
    lookahead_min: float = 3.0  # [m] pure-pursuit look-ahead at standstill
    lookahead_gain: float = 0.4  # [s] look-ahead grows with speed
    lookahead_max: float = 10.0  # [m]
    speed_margin: float = 0.92  # fraction of v_cap aimed for (keeps a_c under alpha)
    preview_decel: float = 2.0  # [m/s^2] deceleration used to preview slow-downs along s
    stop_decel: float = 3.0  # [m/s^2] comfortable stopping deceleration at the stop line
    max_brake: float = 6.0  # [m/s^2] hardest braking used to decide "can still stop"
    speed_gain: float = 1.5  # [1/s] P gain: a = gain * (v_ref - v)
    accel_max: float = 3.0  # [m/s^2]
    decel_max: float = 8.0  # [m/s^2]
    follow_headway: float = 1.2  # [s] IDM desired time headway to a target ahead
    follow_s0: float = 3.0  # [m] IDM jam gap (bumper to bumper)
    follow_b: float = 3.0  # [m/s^2] IDM comfortable deceleration
    lane_tolerance: float = 2.0  # [m] |y - y_gamma| under which a target is in road gamma's lane
    target_half_length: float = 2.5  # [m] assumed half length of a sensed target
    gap_check: str = "verifier"  # "verifier" (fail-safe clear verified) or "time" (gap_time)
    # verifier: the commitment must also be clear of an unseen target just outside the sensing
    # radius at the speed limit. Off by default: with the 35 m radius and 15 m/s targets no
    # start from the stop line clears it (docs/rule-baseline.md).
    phantom: bool = False
    # The verifier's constants. RSS at the end of clear only ("terminal"): with "in_lane" (the
    # RSS distance at every in-lane sample) a 15 m/s follower needs about 47 m behind an ego
    # entering at 6 m/s, and on `random` the rule waited out most streams (5 of seeds
    # 100-111 succeeded; "terminal": 19 of 20 fresh seeds, docs/rule-baseline.md).
    failsafe: FailSafeConfig = field(
        default_factory=lambda: FailSafeConfig(rss_mode="terminal"))

    def __post_init__(self) -> None:
        for name in ("gap_time", "lookahead_min", "lookahead_max", "speed_margin",
                     "preview_decel", "stop_decel", "max_brake", "speed_gain", "accel_max",
                     "decel_max", "follow_headway", "follow_b"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"rule.{name} must be a finite number > 0, got {v!r}")
        if self.gap_check not in GAP_CHECKS:
            raise ValueError(f"rule.gap_check must be one of {list(GAP_CHECKS)}, got "
                             f"{self.gap_check!r}")
        if self.lookahead_max < self.lookahead_min:
            raise ValueError("rule.lookahead_max must be >= lookahead_min")


@dataclass
class _Slot:
    committed: bool = False  # past the stop line with the gap accepted: never stop in the zone
    waiting: bool = False  # last decision (for inspection / plots)
    gap_s: float = math.inf  # smallest time gap seen at the last decision
    reason: str = ""  # the verifier's clear reason at the last decision ("ok" = accepted)
    command: np.ndarray | None = None  # v0: the physical command sent last [N, rad]


class RulePolicy(Policy):
    """Pure pursuit + v_cap speed profile + gap acceptance at C1 (see the module docstring)."""

    name = "rule"

    def __init__(self, road_map: RoadMap | None = None, config: RuleConfig | None = None,
                 vehicle: VehicleParams | None = None, *, env_config: Any = None,
                 traffic: Any = None, **overrides: Any) -> None:
        super().__init__(road_map)
        cfg = config or RuleConfig()
        self.config = replace(cfg, **overrides) if overrides else cfg
        # The policy's knowledge of its own car (not of the simulator state).
        self.vehicle = vehicle or (env_config.vehicle if env_config is not None
                                   else VehicleParams())
        # The verifier of the gap check: the env's car, step and sensor noise and the
        # scenario's traffic noise model if given (the registry passes them), else this car
        # with the paper's traffic and a noiseless sensor.
        self._sensing_radius = (env_config.sensing_radius if env_config is not None else 35.0)
        self._phantom_speed = (env_config.speed_limit if env_config is not None else 15.0)
        if env_config is not None:
            self._verifier = FailSafeVerifier.from_env_config(env_config, traffic,
                                                              self.config.failsafe)
            self._noise = (env_config.sensors.position_noise, env_config.sensors.velocity_noise)
        else:
            self._verifier = FailSafeVerifier(self.vehicle, self.config.failsafe)
            self._noise = (0.0, 0.0)
        # Route coordinate [m] where the ego is fully inside road gamma's lane (the end of the
        # conflict zone): past it the profile and the IDM follower drive alone.
        self._verifier_in_lane_s = float(self._verifier.params["s_in_lane"])
        self._wheelbase = self.vehicle.wheelbase
        self._action_map = ActionMap.from_vehicle(self.vehicle)
        self.last_decision: _Slot | None = None

    def new_slot(self) -> _Slot:
        return _Slot()

    # ------------------------------------------------------------------ pieces

    def _steer(self, x: float, y: float, theta: float, s: float, speed: float) -> float:
        cfg, veh = self.config, self.vehicle
        # Pure pursuit is exact on a circle when measured from the rear axle.
        rx, ry = x - veh.b * math.cos(theta), y - veh.b * math.sin(theta)
        ld = min(max(cfg.lookahead_min + cfg.lookahead_gain * speed, cfg.lookahead_min),
                 cfg.lookahead_max)
        s_rear = geo.route_features(rx, ry)[4]
        px, py, _ = geo.point_at_s(s_rear + ld)
        dx, dy = px - rx, py - ry
        alpha = math.atan2(dy, dx) - theta
        dist = max(math.hypot(dx, dy), 1e-3)
        kappa = 2.0 * math.sin(alpha) / dist
        delta = math.atan(self._wheelbase * kappa) + veh.understeer_gradient * speed**2 * kappa
        return min(max(delta, -veh.steer_max), veh.steer_max)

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

    def _targets(self, obs: np.ndarray) -> list[tuple[float, float, float]]:
        out = []
        n_slots = ObservationLayout.from_size(obs.size).n_slots  # v1's tail follows the slots
        for k in range(n_slots):
            b = _T0 + N_TARGET * k
            if obs[b + _T_PRESENT] > 0.5:
                out.append((float(obs[b + _T_X]), float(obs[b + _T_Y]), float(obs[b + _T_VX])))
        return out

    def _min_gap(self, targets: list[tuple[float, float, float]]) -> float:
        """Smallest time [s] until a not-yet-clear target's front reaches the conflict zone."""
        cfg = self.config
        gap = math.inf
        for tx, ty, vx in targets:
            if abs(ty - geo.GAMMA_Y) > cfg.lane_tolerance:
                continue
            if tx - cfg.target_half_length > cfg.clear_x:
                continue  # already past the crossing: the following term handles it
            dist = cfg.conflict_x - (tx + cfg.target_half_length)
            g = 0.0 if dist <= 0.0 else dist / max(vx, 0.1)
            gap = min(gap, g)
        return gap

    def _with_phantom(self, targets: TargetSet, ego: np.ndarray) -> TargetSet:
        """``targets`` plus the worst unseen one: in road gamma's lane just outside the sensing
        radius, upstream of the ego, at the speed limit (a car the sensor cannot see yet)."""
        dy = geo.GAMMA_Y - float(ego[4])
        reach = math.sqrt(max(self._sensing_radius ** 2 - dy * dy, 0.0))
        phantom = np.array([[float(ego[3]) - reach - self.config.target_half_length,
                             geo.GAMMA_Y, self._phantom_speed, 0.0]])
        return TargetSet.from_arrays(np.vstack([targets.means, phantom]),
                                     np.concatenate([targets.covs, np.zeros((1, 4, 4))]),
                                     np.concatenate([targets.headings, [0.0]]))

    def _check(self, obs: np.ndarray, action: np.ndarray, slot: _Slot,
               phantom: bool = False) -> tuple[Any, Any]:
        """The verifier's verdict from the state ``action`` leads to (the predicted occupancy
        of every sensed target; no reaction assumed) and the verdict from the current state
        (its stop and clear actions and feasibility)."""
        d = decode_observation(obs)
        applied = d.applied_input if d.applied_input is not None else slot.command
        targets = TargetSet.from_observation(obs, *self._noise)
        mu_hat = d.mu_hat if d.mu_hat is not None else 1.0
        checked = self._with_phantom(targets, d.ego_state) if phantom else targets
        chk = self._verifier.check_action(d.ego_state, applied, action, checked, mu_hat)
        v = chk.verdict
        slot.reason = f"clear: {v.clear_reason}, stop: {v.stop_reason}"
        now = self._verifier.verify(d.ego_state, applied, targets, mu_hat)
        return v, now

    def _follow_accel(self, x: float, speed: float, v_des: float,
                      targets: list[tuple[float, float, float]]) -> float:
        """IDM acceleration behind the nearest target ahead in road gamma's lane."""
        cfg = self.config
        lead = None
        for tx, ty, vx in targets:
            if abs(ty - geo.GAMMA_Y) <= cfg.lane_tolerance and tx > x:
                if lead is None or tx < lead[0]:
                    lead = (tx, vx)
        free = cfg.accel_max * (1.0 - (speed / max(v_des, 0.5)) ** 4)
        if lead is None:
            return free
        gap = max(lead[0] - x - 2.0 * cfg.target_half_length, 0.1)
        s_star = cfg.follow_s0 + max(0.0, speed * cfg.follow_headway + speed * (speed - lead[1])
                                     / (2.0 * math.sqrt(cfg.accel_max * cfg.follow_b)))
        return free - cfg.accel_max * (s_star / gap) ** 2

    # ------------------------------------------------------------------ policy

    def act(self, obs: np.ndarray, slot: _Slot) -> np.ndarray:
        cfg = self.config
        v_l, v_c = float(obs[_VL]), float(obs[_VC])
        x, y, theta = float(obs[_X]), float(obs[_Y]), float(obs[_TH])
        s = -float(obs[_DIST_C1])
        speed = math.hypot(v_l, v_c)
        targets = self._targets(obs)

        v_ref = self._speed_profile(s)
        to_line = 0.0
        override: np.ndarray | None = None  # the verifier's stop or clear action, if used
        if not slot.committed:
            # Stop at the line, or (once past it but not committed) where the ego is.
            stop_at = cfg.stop_s if s <= cfg.stop_s + 0.05 else cfg.commit_s - 0.3
            to_line = stop_at - s
            gap = self._min_gap(targets)
            eta_line = max(to_line, 0.0) / max(speed, 1.0)
            can_stop = speed * speed / (2.0 * cfg.max_brake) < max(to_line, 0.0) + 0.5
            if cfg.gap_check == "time":
                accept = gap >= cfg.gap_time + eta_line
            else:
                go = self._command(x, y, theta, s, speed, v_ref, targets, waiting=False,
                                   to_line=to_line)
                after, verdict = self._check(obs, go, slot, phantom=cfg.phantom)
                # Go on only if clear is verified after the step and, before the stop line,
                # stop is too: the ego keeps the way back until it is at the line, where it
                # senses as far up road gamma as it will before committing (a target can
                # come into the 35 m sensing range at any step of the approach).
                accept = after.clear_safe and (after.stop_safe or s >= cfg.stop_s - 0.3)
                if not accept:
                    # Whether the ego can still stop is the verifier's stop (within f_stop
                    # mu_hat g), not the comfortable profile's: when the profile cannot stop
                    # any more, the verified stop brakes harder. With neither fail-safe
                    # verified (a target came into range late), braking is still the better
                    # way out while the stop ends short of road gamma's lane edge.
                    stop_ok = verdict.stop_safe or (
                        not verdict.clear_safe and verdict.stop_s_final
                        <= verdict.stop_line_s + self._verifier.config.stop_line_margin)
                    if stop_ok and (not can_stop or not verdict.stop_safe):
                        override = verdict.stop_action
                    can_stop = stop_ok
                    if not can_stop:
                        override = verdict.clear_action
            slot.gap_s, slot.waiting = gap, not accept
            if accept or not can_stop:
                if s >= cfg.commit_s or (not accept and not can_stop):
                    slot.committed = True
            else:
                # Stopping profile ending at the stop line; hold there (a small creep is cut).
                v_ref = min(v_ref, math.sqrt(2.0 * cfg.stop_decel * max(to_line, 0.0)))
        self.last_decision = slot
        action = self._command(x, y, theta, s, speed, v_ref, targets,
                               waiting=slot.waiting and not slot.committed, to_line=to_line)
        if (override is None and slot.committed and cfg.gap_check == "verifier"
                and s < self._verifier_in_lane_s):
            # Committed inside the conflict zone: the profile drives slower than the verified
            # clear assumes; if the profile's step no longer leaves clear verified, clear's own
            # action (the allowed maximum, RSS to the targets) is the way out.
            after, verdict = self._check(obs, action, slot)
            if not after.clear_safe:
                override = verdict.clear_action
        if override is not None:
            action = np.asarray(override, dtype=np.float64)
        slot.command = self._action_map.to_physical(np.clip(action, -1.0, 1.0))
        return action

    def _command(self, x: float, y: float, theta: float, s: float, speed: float, v_ref: float,
                 targets: list[tuple[float, float, float]], *, waiting: bool,
                 to_line: float) -> np.ndarray:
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
        force = 0.5 * veh.mass * accel
        force = min(max(force, veh.force_min), veh.force_max)
        delta = self._steer(x, y, theta, s, speed)
        return self._action_map.to_normalised(np.array([force, delta]))
