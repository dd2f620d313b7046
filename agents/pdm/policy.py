"""PDMPolicy: a PDM-Closed-style proposal planner (Dauner et al., CoRL 2023) as an SB3-style
policy (merge_agents.base.Policy).

Every control step: forecast the targets (constant velocity, from the sensed targets or,
with ``forecast: kalman``, from the shared Kalman filter's estimates), build the proposals
(gap choice x speed fraction x lateral offset, merge_agents.pdm.proposals), simulate each for
the horizon with the env's vehicle model and a path-tracking controller
(merge_agents.pdm.simulate), score them with the project's metrics (merge_agents.pdm.scorer)
and execute the best proposal's first command through
merge_env.actions.ActionMap. It reads only the observation, the static map and its own car.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from merge_agents.base import Policy
from merge_agents.pdm.config import PDMConfig, load_pdm_config
from merge_agents.pdm.proposals import (
    ProposalSet,
    build_proposals,
    committed,
    gap_modes,
    rest_point,
    sensed_targets,
    speed_preview,
    target_table,
)
from merge_agents.pdm.scorer import ProposalScores, forecast_constant_velocity, score_proposals
from merge_agents.pdm.simulate import (
    MODE_FREE,
    sim_params,
    simulate_proposals,
)
from merge_env import geometry as geo
from merge_env.actions import ActionMap
from merge_env.dynamics import VehicleParams, integrator_code
from merge_env.observation import EGO_INDEX
from merge_env.perception import TargetTracker, TrackerConfig
from merge_env.road_map import RoadMap

_EGO = [EGO_INDEX[k] for k in ("v_l", "v_c", "omega", "x", "y", "theta")]


class ConstantVelocityForecast:
    """Targets as sensed: each keeps its velocity (PDM-Closed's forecast of other agents)."""

    def targets(self, obs: np.ndarray) -> np.ndarray:
        return sensed_targets(obs)


class KalmanForecast:
    """Targets as the shared constant-velocity Kalman filter estimates them
    (merge_env.perception, docs/model.md §9): gated, dropouts bridged by prediction, the
    sensor noise filtered. Each then keeps its estimated velocity, as in the constant-velocity
    forecast. One filter per episode (a new slot starts a new one)."""

    def __init__(self, config: TrackerConfig) -> None:
        self.tracker = TargetTracker(config)

    def targets(self, obs: np.ndarray) -> np.ndarray:
        self.tracker.update(obs)
        tracks = self.tracker.tracks
        rows = [[*t.mean, t.heading] for t in tracks]
        return np.array(rows, dtype=np.float64).reshape(-1, 5)


def make_forecast(name: str, tracker: TrackerConfig | None = None
                  ) -> ConstantVelocityForecast | KalmanForecast:
    """The forecast of ``PDMConfig.forecast``: ``cv`` the sensed targets, ``kalman`` the shared
    filter's tracks (``tracker``: the env's step and sensor noise, TrackerConfig.from_env;
    default the noise-free sensor at 0.1 s)."""
    if name == "cv":
        return ConstantVelocityForecast()
    if name == "kalman":
        return KalmanForecast(tracker or TrackerConfig())
    raise ValueError(f"pdm.forecast must be one of cv, kalman; got {name!r}")


@dataclass
class PDMPlan:
    """What the last call decided, for tests, plots and analysis."""

    mode: int  # gap mode of the best proposal (MODE_YIELD, MODE_FREE or target k)
    fraction: float
    offset: float
    score: float
    n_proposals: int
    states: np.ndarray  # (N+1, 6) the executed proposal's simulated states
    scores: ProposalScores
    modes: np.ndarray
    elapsed_s: float
    escape: bool = False  # the emergency manoeuvre was executed (EscapeConfig)
    escape_accel: float = 0.0  # [m/s^2] its IDM a: comfort_accel or accel_max (0: none)


@dataclass
class _Slot:
    applied: np.ndarray = field(default_factory=lambda: np.zeros(2))  # the env resets to 0
    a_prev: float = 0.0  # [m/s^2] the acceleration commanded last period (coasting at start)
    forecast: Any = None


class PDMPolicy(Policy):
    """PDM-Closed-style planner; ``config`` is a PDMConfig, mapping, name or YAML path."""

    name = "pdm"

    def __init__(self, road_map: RoadMap | None = None,
                 config: PDMConfig | dict | str | Path | None = None,
                 vehicle: VehicleParams | None = None,
                 tracker: TrackerConfig | None = None) -> None:
        super().__init__(road_map)
        self.config = cfg = load_pdm_config(config)
        # forecast: kalman filters with the env's sensor noise (TrackerConfig.from_env)
        self.tracker_config = tracker or TrackerConfig(dt=self.road_map.dt)
        make_forecast(cfg.forecast, self.tracker_config)  # a bad forecast fails here
        self.vehicle = veh = vehicle or VehicleParams()
        rm = self.road_map
        self._p = veh.as_array()
        self._action_map = ActionMap.from_vehicle(veh)
        s_goal = rm.s_goal
        g = cfg.gaps
        self._preview = speed_preview(
            rm.speed_limit, rm.comfort_accel, cfg.idm.curve_preview_decel, s_goal,
            line=(g.stop_s, g.stop_overrun, g.line_speed, g.line_decel))
        i, g, t = cfg.idm, cfg.gaps, cfg.tracker
        sp = sim_params(
            substep=cfg.substep, n_substeps=cfg.substeps,
            integrator=integrator_code(cfg.integrator), n_control=cfg.n_control,
            control_period=cfg.control_period,
            min_gap=i.min_gap, headway=i.headway, accel_max=i.accel_max,
            decel_comfort=i.decel_comfort, exponent=i.exponent, brake_max=i.brake_max,
            jerk_max=i.jerk_max, jerk_band_decel=i.jerk_band_decel,
            stop_s=g.stop_s, stop_overrun=g.stop_overrun, clear_x=g.clear_x,
            line_speed=g.line_speed,
            rest_point=g.stop_s,  # set per plan (proposals.rest_point)
            target_half_length=cfg.scorer.target_half_length, ego_half_length=veh.half_length,
            lookahead_min=t.lookahead_min, lookahead_gain=t.lookahead_gain,
            lookahead_max=t.lookahead_max,
            wheelbase=veh.wheelbase, rear_axle=veh.b, understeer=veh.understeer_gradient,
            steer_max=veh.steer_max, mass=veh.mass, force_min=veh.force_min,
            force_max=veh.force_max)
        self._sp = sp
        e = cfg.escape
        # The escapes, gentlest first: a comfortable one (a_lon within nuPlan's bound), then
        # the hard one at the drive limit; both take the turn at lateral_accel (EscapeConfig).
        sp_soft, sp_hard = sp.copy(), sp.copy()
        sp_soft["accel_max"], sp_hard["accel_max"] = e.comfort_accel, e.accel_max
        sp_soft["line_speed"] = sp_hard["line_speed"] = math.inf  # an escape clears: no cap
        # Committed, the only way out of the conflict zone is forward: at commit_accel.
        self._sp_commit = sp.copy()
        self._sp_commit["accel_max"] = i.commit_accel
        self._escapes = (
            (sp_soft, speed_preview(rm.speed_limit, e.lateral_accel,
                                    cfg.idm.curve_preview_decel, s_goal)),
            (sp_hard, speed_preview(rm.speed_limit, e.lateral_accel,
                                    cfg.idm.curve_preview_decel, s_goal)))
        self.last_plan: PDMPlan | None = None
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels outside the control loop."""
        from merge_env.observation import observation_size

        obs = np.zeros(observation_size(self.road_map.n_target_slots))
        obs[_EGO] = [9.3, 0.0, 0.0, 0.3, -15.5, 0.5 * np.pi]
        self.plan(obs, self.new_slot())

    def new_slot(self) -> _Slot:
        return _Slot(forecast=make_forecast(self.config.forecast, self.tracker_config))

    def plan(self, obs: np.ndarray, slot: _Slot) -> tuple[np.ndarray, np.ndarray, PDMPlan]:
        """The best proposal's first command [N, rad], the applied input it leaves after one
        period, and the plan."""
        t0 = time.perf_counter()
        cfg = self.config
        x0 = np.asarray(obs, dtype=np.float64)[_EGO].copy()
        rows = slot.forecast.targets(obs)
        table, n_conflict = target_table(rows, cfg)
        s_ego = geo.route_features(x0[3], x0[4])[4]
        speed = math.hypot(x0[0], x0[1])
        modes = gap_modes(table, n_conflict, s_ego, cfg, speed, slot.a_prev)
        props = build_proposals(modes, self.road_map.speed_limit, cfg)
        forecast = forecast_constant_velocity(rows, cfg.n_control + 1, cfg.control_period)
        go_only = committed(s_ego, speed, cfg, slot.a_prev)
        sp = (self._sp_commit if go_only else self._sp).copy()
        sp["rest_point"] = rest_point(s_ego, cfg)
        states, scores, cmd, applied = self._simulate_and_score(
            x0, slot.applied, slot.a_prev, props, table, forecast, sp, self._preview)
        escaped, escape_accel = False, 0.0
        if scores.score.max() > 0.0:
            best = int(np.argmax(scores.score))
        elif cfg.escape.enabled:
            # No proposal is admissible: try clearing, the comfortable escape first; the hard
            # one is taken if it scores, or if it stays clear longer than anything else.
            esc = build_proposals([MODE_FREE], self.road_map.speed_limit, cfg, fractions=(1.0,))
            best = int(np.argmax(scores.first_collision))
            for sp_e, preview_e in self._escapes:
                e_states, e_scores, e_cmd, e_applied = self._simulate_and_score(
                    x0, slot.applied, slot.a_prev, esc, table, forecast, sp_e, preview_e)
                if e_scores.score.max() > 0.0 or (
                        sp_e is self._escapes[-1][0]
                        and e_scores.first_collision.max() > scores.first_collision.max()):
                    escaped, escape_accel = True, float(sp_e["accel_max"])
                    best = int(np.argmax(e_scores.score) if e_scores.score.max() > 0.0
                               else np.argmax(e_scores.first_collision))
                    props, states, scores, cmd, applied = (esc, e_states, e_scores, e_cmd,
                                                           e_applied)
                    break
        else:  # nothing is admissible: the proposal that stays clear longest (yield first)
            best = int(np.argmax(scores.first_collision))
        plan = PDMPlan(mode=int(props.modes[best]), fraction=float(props.fractions[best]),
                       offset=float(props.offsets[best]), score=float(scores.score[best]),
                       n_proposals=len(props), states=states[best], scores=scores,
                       modes=props.modes, elapsed_s=time.perf_counter() - t0, escape=escaped,
                       escape_accel=escape_accel)
        return cmd[best], applied[best], plan

    def _simulate_and_score(self, x0: np.ndarray, applied0: np.ndarray, a_prev: float,
                            props: ProposalSet, table: np.ndarray, forecast: np.ndarray,
                            sp: np.void, preview: np.ndarray
                            ) -> tuple[np.ndarray, ProposalScores, np.ndarray, np.ndarray]:
        cfg = self.config
        states, acc, route_s, region, cmd, applied = simulate_proposals(
            x0, applied0, self._p, props.offsets, props.v0s, props.modes, props.twins,
            props.siblings, table, preview, sp, a_prev)
        scores = score_proposals(states, acc, route_s, region, forecast, cfg.control_period,
                                 self.vehicle.half_length, self.vehicle.half_width, cfg.scorer)
        return states, scores, cmd, applied

    def act(self, obs: np.ndarray, slot: Any) -> np.ndarray:
        if slot is None:
            slot = self.new_slot()
        command, applied, plan = self.plan(obs, slot)
        slot.applied = applied.copy()
        slot.a_prev = 2.0 * float(command[0]) / self.vehicle.mass
        self.last_plan = plan
        return np.clip(self._action_map.to_normalised(command), -1.0, 1.0)
