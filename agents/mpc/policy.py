"""MPCPolicy: the move-blocking NMPC as an SB3-style policy (merge_agents.base.Policy).

It sees only the observation (decoded with merge_env.decode_observation) and the static
RoadMap; each call predicts the sensed targets with eqs (19)-(21), solves for the 2M block
inputs warm-started from the shifted previous plan, and applies the first 0.1 s of the plan.
Failures fall back to the previous plan, then to braking (see :meth:`MPCPolicy._fallback`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from merge_agents.base import Policy
from merge_agents.mpc.config import MPCConfig, load_mpc_config
from merge_agents.mpc.decision import DecisionConfig, GapDecision
from merge_agents.mpc.objective import COST_TERM_NAMES, CostTerms, objective
from merge_agents.mpc.params import CostParams
from merge_agents.mpc.problem import MPCProblem
from merge_agents.mpc.solver import SolveResult, evaluate, make_solver
from merge_env import (
    ActionMap,  # the package's public action-mapping contract
    interrupt,
)
from merge_env.dynamics import P_MU, VehicleParams
from merge_env.observation import decode_observation, non_finite_fields
from merge_env.perception import TargetTracker, TrackerConfig
from merge_env.road_map import RoadMap
from merge_env.safety.choice import choose_failsafe
from merge_env.safety.route import ego_on_route, route_point, stop_line_s
from merge_env.safety.verifier import FailSafeVerifier, TargetSet
from merge_env.traffic import predict_gaussian


@dataclass
class LastSolve:
    """What the last call did, for plots, rendering, benchmarks and tests."""

    status: str
    iterations: int
    solve_time_s: float
    cost: float
    cost_terms: dict[str, float]
    predicted_trajectory: np.ndarray  # (K+1, 6): x_0 and the K sampled states
    plan: np.ndarray  # (M, 2) block inputs [N, rad] in force from now on
    fallback: bool = False
    fallback_reason: str | None = None
    predicted_min_eta: float = math.inf
    converged: bool = False  # the solver met its tolerance before its iteration cap
    solver: str = ""  # config name of the solver (merge_agents.mpc.config.SOLVER_NAMES)
    evaluations: int = 0  # cost evaluations of the solve
    projected_gradient: float = math.nan  # ||z - P(z - dJ/dz)||_inf at the solver's result
    # The problem as solved and its warm start, to replay it (benchmarks). The arrays are the
    # policy's own (``problem.states`` is its work buffer): ``problem.copy()`` to keep one.
    problem: MPCProblem | None = None
    warm_start: np.ndarray | None = None
    invalid_observation: tuple[str, ...] = ()  # non-finite observation entries (then: brake)
    # Decision layer (config ``decision``; docs/mpc-design.md "Decision layer"); None / False
    # without it.
    gap: int | None = None  # index of the chosen gap (0: before the first target)
    gap_follower: int | None = None  # track id of the target to stay ahead of (None: none)
    gap_ranking: list[dict] | None = None  # every gap: GapRank.as_dict()
    committed: bool = False  # past the last point from which *stop* is feasible
    holding: bool = False  # the stop line is a virtual obstacle (yielding, not committed)
    failsafe: bool = False  # the applied action is the verifier's fail-safe, not the plan's
    failsafe_reason: str | None = None  # why the plan's first action was not applied
    # A gentler verified action applied instead of the fail-safe ("previous plan" or
    # "comfortable brake"; None: the plan's action or the fail-safe).
    substitute: str | None = None
    failsafe_mode: str | None = None  # the fail-safe executed ("stop" / "clear"), if one was
    verifier_time_s: float = 0.0  # [s] check_action / verify of this step


@dataclass
class _Slot:
    """Per-environment memory: the last good plan and how old it is."""

    plan: np.ndarray | None = None  # (2M,) normalised, as solved
    age_steps: int = 0  # Euler steps since the plan was solved
    failures: int = 0  # consecutive failed solves
    prev_delta: float = 0.0  # [rad] steering applied last period (wheels straight at start)
    prev_force: float = 0.0  # [N] force commanded last period (coasting at start)
    tracker: TargetTracker | None = None  # decision layer: the episode's Kalman tracks
    decision: GapDecision | None = None
    committed: bool = False
    clear_verified: bool = False  # the last executed step left *clear* verified


STANDING_SPEED = 0.2  # [m/s] below this the car counts as standing (the jerk term's origin)


class SolverFailure(Exception):
    """A solve whose result must not be used."""


class MPCPolicy(Policy):
    """Huang & Panagou (2017) move-blocking NMPC; ``config`` is an MPCConfig or YAML path."""

    name = "mpc"
    rejects_invalid_observation = False  # it brakes on a NaN observation and flags it (act)

    def __init__(self, road_map: RoadMap | None = None,
                 config: MPCConfig | str | Path | None = None,
                 vehicle: VehicleParams | None = None, *, env_config: Any = None,
                 traffic: Any = None) -> None:
        super().__init__(road_map)
        t0 = time.perf_counter()
        self.config = load_mpc_config(config)
        self.vehicle = vehicle or VehicleParams()
        cfg, veh, rm = self.config, self.vehicle, self.road_map
        self.prediction_vehicle = self._prediction_vehicle(cfg, veh)
        self._p = self.prediction_vehicle.as_array()
        self._action_map = ActionMap.from_vehicle(veh)
        self._u_low, self._u_high = self._action_map.low, self._action_map.high
        # What the cost reads besides the problem's data, and its compiled form (one record).
        self.cost_params = CostParams.build(cfg, rm, veh)
        self._cost_record = self.cost_params.record()
        # The last friction estimate's (mu_hat, vehicle params, cost record).
        self._friction: tuple[float, np.ndarray, np.ndarray] | None = None
        k = cfg.n_samples
        n = np.arange(1, k + 1)
        half = k / 2.0
        # w_n of (23): 1 over the first half, then linearly down to the floor at the last sample.
        self._col_w = np.where(n <= half, 1.0,
                               1.0 - (1.0 - cfg.col_weight_floor) * (n - half) / half)
        self._states = np.zeros((cfg.n_steps + 1, 6))
        self._solver = make_solver(cfg.solver, cfg)
        # Cost records per (mu_hat, directional, comfort box on) of the decision layer.
        self._mode_records: dict[tuple[float, bool, bool, bool], np.ndarray] = {}
        # The safety core's verifier of the env the policy drives (its car, step, integrator,
        # sensing radius and traffic; the registry passes them, default the default world's).
        if env_config is None:
            from merge_env.config import load_env_config
            from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS

            env_config = dataclasses.replace(
                load_env_config(None, ENV_IDS.index(DEFAULT_ENV_ID)), vehicle=veh)
        self.verifier = FailSafeVerifier.from_env_config(env_config, traffic)
        self.decision_config = DecisionConfig(
            k_sigma=cfg.decision_k_sigma, min_follower_gap=cfg.decision_min_follower_gap,
            keep_margin=cfg.decision_keep_margin, switch_margin=cfg.decision_switch_margin,
            delayed_entry_speed=cfg.decision_delayed_entry_speed)
        self._stop_line = float(stop_line_s(veh.half_length, veh.half_width))
        self.last_solve: LastSolve | None = None
        # Set to a list to collect every call's LastSolve (benchmarks, analysis).
        self.solve_log: list[LastSolve] | None = None
        self._warm_up()
        self.setup_time_s = time.perf_counter() - t0

    # ------------------------------------------------------------------ set-up

    @staticmethod
    def _prediction_vehicle(cfg: MPCConfig, veh: VehicleParams) -> VehicleParams:
        """The env's vehicle with the configured prediction tyre (``prediction_tyre``)."""
        pred = veh if cfg.prediction_tyre == "plant" else dataclasses.replace(
            veh, tyre_model=cfg.prediction_tyre)
        if pred.tyre_model != "linear" and pred.cg_height > 0.0:
            # The MPC's Jacobian (agents/mpc/model.py) has static axle loads.
            raise ValueError(
                "prediction_tyre: a saturating-tyre prediction needs static axle loads "
                f"(vehicle cg_height 0), got cg_height={pred.cg_height!r}; use "
                "prediction_tyre: linear")
        return pred

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel once, outside the control loop."""
        x0 = np.array([9.3, 0.0, 0.0, 0.0, -15.5, 0.5 * math.pi])
        obs_targets = [{"x": -20.0, "y": 7.0, "vx": 15.0, "vy": 0.0, "heading": 0.0}]
        args = self._problem(x0, obs_targets, 0.0)
        z = np.zeros(2 * self.config.n_blocks)
        self._solver.solve(args, z)
        evaluate(z, args)

    # ------------------------------------------------------------------ problem data

    def _friction_params(self, mu_hat: float | None) -> tuple[np.ndarray, np.ndarray]:
        """The prediction's vehicle and cost parameters on a road of friction ``mu_hat`` (v1's
        observation): the tyre model's mu, and the cost's friction-dependent fields
        (:meth:`CostParams.build` with ``mu_hat``). Without an estimate (v0, or a non-finite
        one) the constructor's, for the vehicle's own mu. The cost parameters come back in
        their compiled form (:meth:`CostParams.record`)."""
        if mu_hat is None or not math.isfinite(mu_hat):
            return self._p, self._cost_record
        mu = min(max(float(mu_hat), 0.05), 2.0)  # VehicleParams' range of mu
        if self._friction is None or self._friction[0] != mu:
            p = self._p.copy()  # a new array: earlier problems keep theirs
            p[P_MU] = mu
            cp = CostParams.build(self.config, self.road_map, self.vehicle, mu_hat=mu).record()
            self._friction = (mu, p, cp)
        return self._friction[1], self._friction[2]

    def _mode_record(self, mu_hat: float | None, directional: bool, comfort: bool,
                     hold: bool = False) -> np.ndarray:
        """The cost record of a decision: the region's reading (directional when merging
        ahead of a target, the paper's symmetric one when yielding to all) and the comfort
        box (``comfort_w_lon_accel``) when the chosen gap is comfortably reachable; while
        holding at the stop line, the braking space's a_e is ``hold_decel`` (a comfortable
        stop instead of the car's hardest)."""
        mu = 1.0 if mu_hat is None or not math.isfinite(mu_hat) else \
            min(max(float(mu_hat), 0.05), 2.0)
        key = (mu, directional, comfort, hold)
        if key not in self._mode_records:
            cfg = dataclasses.replace(
                self.config, braking_space="directional" if directional else "symmetric",
                w_lon_accel=self.config.comfort_w_lon_accel if comfort
                else self.config.w_lon_accel)
            if hold:
                cfg = dataclasses.replace(cfg, ego_max_decel=min(
                    self.config.hold_decel, self.config.friction_share * 2 * mu * 9.81))
            self._mode_records[key] = CostParams.build(
                cfg, self.road_map, self.vehicle,
                mu_hat=None if mu_hat is None or not math.isfinite(mu_hat) else mu).record()
        return self._mode_records[key]

    def _problem(self, x0: np.ndarray, targets: list[dict[str, float]], prev_delta: float,
                 prev_force: float = 0.0, mu_hat: float | None = None,
                 cost_record: np.ndarray | None = None,
                 track_covs: np.ndarray | None = None) -> MPCProblem:
        cfg = self.config
        params, cost_params = self._friction_params(mu_hat)
        if cost_record is not None:
            cost_params = cost_record
        k = cfg.n_samples
        nt = len(targets)
        means = np.zeros((nt, k + 1, 2))
        heading = np.zeros(nt)
        speed = np.zeros(nt)
        pll = np.zeros((nt, k + 1))
        pcc = np.zeros((nt, k + 1))
        for j, t in enumerate(targets):
            th = t["heading"]
            c, s = math.cos(th), math.sin(th)
            # W' in the target's lane frame from the reported global mean velocity.
            wx = c * t["vx"] + s * t["vy"]
            wy = -s * t["vx"] + c * t["vy"]
            mu, cov = predict_gaussian(t["x"], t["y"], th, wx, wy, cfg.sigma_x2, cfg.sigma_y2,
                                       cfg.covariance_dt, k)
            means[j] = mu
            heading[j] = th
            speed[j] = max(wx, 0.0)
            # Variances along / across the target's axes: R^T P R.
            pll[j] = c * c * cov[:, 0, 0] + 2 * c * s * cov[:, 0, 1] + s * s * cov[:, 1, 1]
            pcc[j] = s * s * cov[:, 0, 0] - 2 * c * s * cov[:, 0, 1] + c * c * cov[:, 1, 1]
            if track_covs is not None:  # the tracker's estimate covariance widens the region
                p0 = track_covs[j]
                tt = np.arange(k + 1) * cfg.sample_every * cfg.dt  # [s] sample times
                pxx = p0[0, 0] + p0[2, 2] * tt * tt
                pyy = p0[1, 1] + p0[3, 3] * tt * tt
                pxy = p0[0, 1] + p0[2, 3] * tt * tt
                pll[j] += c * c * pxx + 2 * c * s * pxy + s * s * pyy
                pcc[j] += s * s * pxx - 2 * c * s * pxy + c * c * pyy
        return MPCProblem(
            x0=np.asarray(x0, dtype=np.float64), params=params, u_low=self._u_low,
            u_high=self._u_high, dt=float(cfg.dt), n_steps=cfg.n_steps,
            block_len=cfg.block_length, every=cfg.sample_every, t_means=means,
            t_heading=heading, t_speed=speed, t_pll=pll, t_pcc=pcc, col_w=self._col_w,
            cost_params=cost_params, prev_delta=float(prev_delta),
            prev_force=float(prev_force), states=self._states)

    def _objective(self, z: np.ndarray, args: MPCProblem, want_grad: bool
                   ) -> tuple[float, np.ndarray, CostTerms]:
        """J, dJ/dz (adjoint) and the terms (tests and tools)."""
        return objective(np.ascontiguousarray(z, dtype=np.float64), args, want_grad)

    # ------------------------------------------------------------------ plans

    def _shift(self, z: np.ndarray, steps: int) -> np.ndarray:
        """The plan ``steps`` Euler steps later, re-blocked: each new block is the mean of the
        old per-step inputs it covers; beyond the horizon the last block is held."""
        cfg = self.config
        r, m = cfg.block_length, cfg.n_blocks
        per_step = np.repeat(z.reshape(m, 2), r, axis=0)
        idx = np.minimum(np.arange(steps, steps + cfg.n_steps), cfg.n_steps - 1)
        return per_step[idx].reshape(m, r, 2).mean(axis=1).reshape(-1)

    def _to_physical(self, z: np.ndarray) -> np.ndarray:
        return self._action_map.to_physical(np.asarray(z).reshape(-1, 2))

    def _normalise(self, u: np.ndarray) -> np.ndarray:
        return self._action_map.to_normalised(u)

    # ------------------------------------------------------------------ policy API

    def new_slot(self) -> _Slot:
        return _Slot()

    def act(self, obs: np.ndarray, slot: Any) -> np.ndarray:
        interrupt.check()  # a Ctrl-C deferred out of the compiled objective stops here
        if slot is None:
            slot = _Slot()
        cfg = self.config
        if cfg.decision:
            return self._act_decided(obs, slot)
        dec = decode_observation(obs, self.road_map.n_target_slots)
        x0 = dec.ego_state
        applied = dec.applied_input  # v1: what the rate-limited actuators hold, not the command
        if applied is not None and np.all(np.isfinite(applied)):
            slot.prev_force, slot.prev_delta = float(applied[0]), float(applied[1])
        args = self._problem(x0, dec.targets, slot.prev_delta, slot.prev_force, dec.mu_hat)
        bad = non_finite_fields(obs)
        if bad:
            action = self._fallback(slot, args, f"non-finite observation: {', '.join(bad)}", 0.0)
            self.last_solve.invalid_observation = tuple(bad)
            return action
        if slot.plan is not None:
            z0 = self._shift(slot.plan, slot.age_steps + cfg.steps_per_period)
        else:
            z0 = self._initial_guess()
        t0 = time.perf_counter()
        try:
            result = self._solve(args, z0)
            elapsed = time.perf_counter() - t0
            self._check(result, elapsed)
        except SolverFailure as exc:
            return self._fallback(slot, args, str(exc), time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001 - any solver crash must not stop the car
            interrupt.check()  # ... but a Ctrl-C that surfaced as an error must
            return self._fallback(slot, args, f"solver error: {type(exc).__name__}: {exc}",
                                  time.perf_counter() - t0)
        slot.plan, slot.age_steps, slot.failures = result.z.copy(), 0, 0
        cost, terms = evaluate(result.z, args)
        self._record(result.status, result.iterations, elapsed, cost, terms, result.z, False,
                     None, result, args, z0)
        action = result.z[:2].copy()
        slot.prev_force, slot.prev_delta = (float(v) for v in self._to_physical(action)[0])
        return action

    # ------------------------------------------------------------------ decision layer

    def _act_decided(self, obs: np.ndarray, slot: _Slot) -> np.ndarray:
        """One step with the decision layer (docs/mpc-design.md "Decision layer"): track,
        decide the gap, solve the NMPC inside it, and apply the plan's first action only if
        the verifier passes it; otherwise the fail-safe of the last safe state."""
        cfg = self.config
        dec = decode_observation(obs, self.road_map.n_target_slots)
        x0 = dec.ego_state
        applied = dec.applied_input
        if applied is not None and np.all(np.isfinite(applied)):
            slot.prev_force, slot.prev_delta = float(applied[0]), float(applied[1])
        u_now = np.array([slot.prev_force, slot.prev_delta])
        mu = dec.mu_hat if dec.mu_hat is not None and math.isfinite(dec.mu_hat) else 1.0
        mu = min(max(float(mu), 0.05), 2.0)
        bad = non_finite_fields(obs)
        if bad:
            args = self._problem(x0, [], slot.prev_delta, slot.prev_force, dec.mu_hat)
            action = self._fallback(slot, args, f"non-finite observation: {', '.join(bad)}", 0.0)
            self.last_solve.invalid_observation = tuple(bad)
            return action
        if slot.tracker is None:
            slot.tracker = TargetTracker(TrackerConfig(dt=self.road_map.dt,
                                                       sigma_x2=cfg.sigma_x2,
                                                       sigma_y2=cfg.sigma_y2))
            slot.decision = GapDecision(
                self.decision_config, speed_limit=self.road_map.speed_limit,
                ego_half_length=self.vehicle.half_length,
                ego_half_width=self.vehicle.half_width, sigma_x2=cfg.sigma_x2,
                stop_line_s=self._stop_line,
                drive_accel=min(2.0 * self.vehicle.force_max / self.vehicle.mass,
                                0.75 * mu * 9.81))
        if cfg.tracker:
            tracks = slot.tracker.update(obs)
            ids = np.array([t.id for t in tracks], dtype=np.int64)
            tset = slot.tracker.target_set()
            covs = tset.covs
        else:
            tset = TargetSet.from_observation(obs)
            ids = np.arange(len(tset), dtype=np.int64)
            covs = None
        targets = [{"x": float(m[0]), "y": float(m[1]), "vx": float(m[2]), "vy": float(m[3]),
                    "heading": float(h)} for m, h in zip(tset.means, tset.headings, strict=True)]
        s0 = float(ego_on_route(x0)[0])
        speed = float(math.hypot(x0[0], x0[1]))
        decision = slot.decision.update(s0, speed, ids, tset.means, tset.covs, tset.headings,
                                        slot.committed)
        # Yield at the stop line while the chosen gap's leader has not passed, unless the
        # verifier proved *clear* from here (the last step's check): the ranking is the
        # planner's preference, the verifier the authority on what is safe.
        hold = (cfg.stop_line_obstacle and not slot.committed and decision.gap is not None
                and not decision.gap.leader_clear and not slot.clear_verified)
        s_stop = self._stop_line - cfg.stop_line_margin
        if hold:  # yielding: a virtual obstacle (a standing car) that holds the ego at s_stop
            targets.append(self.stop_obstacle_at(s_stop))
            if covs is not None and len(covs):
                covs = np.concatenate([covs, np.zeros((1, 4, 4))])
        directional = cfg.braking_space == "directional" and not decision.yield_all
        comfort = decision.gap is None or decision.gap.comfortable
        record = self._mode_record(dec.mu_hat, directional, comfort, bool(hold))
        # The jerk term prices the change of the acceleration; a standing car's brake command
        # accelerates nothing, so from rest the last force counts as at most zero (else the
        # ego would ramp out of a fail-safe's full brake for seconds before it could start).
        prev_force = max(slot.prev_force, 0.0) if speed < STANDING_SPEED else slot.prev_force
        args = self._problem(x0, targets, slot.prev_delta, prev_force, dec.mu_hat,
                             record, None if covs is None or not len(covs) else covs[:, :, :])
        z0 = (self._shift(slot.plan, slot.age_steps + cfg.steps_per_period)
              if slot.plan is not None else self._initial_guess())
        t0 = time.perf_counter()
        reason = None
        result = None
        try:
            result = self._solve(args, z0)
            elapsed = time.perf_counter() - t0
            self._check(result, elapsed)
        except SolverFailure as exc:
            reason, elapsed = str(exc), time.perf_counter() - t0
        except Exception as exc:  # noqa: BLE001 - any solver crash must not stop the car
            interrupt.check()
            reason = f"solver error: {type(exc).__name__}: {exc}"
            elapsed = time.perf_counter() - t0
        tv = time.perf_counter()
        if reason is None:
            action = result.z[:2].copy()
            if hold and s0 >= s_stop:
                action = self._held(action, speed)
            # Before commitment both fail-safes are rolled out: whether *clear* holds after the
            # step decides the next step's hold.
            chk = self.verifier.check_action(x0, u_now, action, tset, mu,
                                             need="any" if slot.committed else "both")
            v = chk.verdict
            # The invariant: the step is executed only if stop or clear is verified after it;
            # passing the commitment point (stop no longer verified) needs a verified clear.
            ok = v.clear_safe or v.stop_safe
            slot.clear_verified = bool(v.clear_safe)
            if ok:
                slot.committed = not v.stop_safe
            else:
                reason = (f"first action fails the check (stop {v.stop_reason}, clear "
                          f"{v.clear_reason})")
        substitute = failsafe_mode = None
        if reason is not None:
            sub = self._substitute(x0, u_now, tset, mu, slot)
            if sub is not None:
                substitute, action = sub
            else:
                action, failsafe_mode = self._failsafe_action(x0, u_now, tset, mu, slot)
        verifier_time = time.perf_counter() - tv
        if result is not None and reason is None:
            slot.plan, slot.age_steps, slot.failures = result.z.copy(), 0, 0
        else:
            slot.failures += 1
            slot.age_steps += cfg.steps_per_period
            if slot.plan is not None and slot.age_steps + cfg.steps_per_period > cfg.n_steps:
                slot.plan = None
        z_rec = result.z if (result is not None and reason is None) else np.tile(
            action, cfg.n_blocks)
        cost, terms = evaluate(z_rec, args)
        status = (result.status if reason is None else
                  f"substitute: {substitute}" if substitute else "failsafe")
        self._record(status,
                     result.iterations if result is not None else 0, elapsed, cost, terms,
                     z_rec, reason is not None, reason,
                     result if reason is None else None, args, z0)
        ls = self.last_solve
        ls.gap = None if decision.gap is None else decision.gap.index
        ls.gap_follower = None if decision.gap is None else decision.gap.follower
        ls.gap_ranking = [r.as_dict() for r in decision.ranking]
        ls.committed = slot.committed
        ls.holding = bool(hold)
        ls.failsafe = reason is not None and substitute is None
        ls.failsafe_mode = failsafe_mode
        ls.failsafe_reason = reason
        ls.substitute = substitute
        ls.verifier_time_s = verifier_time
        action = np.clip(action, -1.0, 1.0)
        slot.prev_force, slot.prev_delta = (float(v) for v in self._to_physical(action)[0])
        return action

    def stop_obstacle_at(self, s_stop: float) -> dict:
        """The virtual obstacle that holds a yielding ego: a standing car on road zeta's axis
        whose safe region's edge at rest (target + ego half-lengths) falls on the ego's centre
        at route coordinate ``s_stop``, ``stop_line_margin`` short of the stop line (the
        barrier lets eta dip below 1, and a car standing past the line has no verified *stop*;
        docs/mpc-design.md)."""
        cfg = self.config
        _, py, _ = (float(v) for v in route_point(s_stop))
        return {"x": 0.0, "y": py + cfg.target_half_length + cfg.ego_half_length, "vx": 0.0,
                "vy": 0.0, "heading": 0.5 * math.pi}

    def _held(self, action: np.ndarray, speed: float) -> np.ndarray:
        """The plan's action with no drive while yielding at the stop line: the barrier is
        finite inside the safe region, so the plan may creep past the line, where no *stop* is
        verified; instead the car stops there (braking at ``hold_decel``) and stands."""
        u = self._to_physical(action)[0]
        cap = 0.5 * self.vehicle.mass * -self.config.hold_decel * min(speed / 1.0, 1.0)
        u[0] = min(u[0], cap)
        return self._normalise(u)

    def _substitute(self, x0: np.ndarray, u_now: np.ndarray, tset: TargetSet, mu: float,
                    slot: _Slot) -> tuple[str, np.ndarray] | None:
        """A gentler verified action than the fail-safe, for a step whose plan failed: the
        previous plan's action for this period, then a comfortable brake (the comfort box's
        ``lon_accel_min``, the stop controller's steering). Each is executed only if the
        verifier passes it by the same rule as the plan's (stop or clear verified after the
        step). None if neither passes: the fail-safe runs."""
        cfg = self.config
        candidates = []
        age = slot.age_steps + cfg.steps_per_period
        if slot.plan is not None and age + cfg.steps_per_period <= cfg.n_steps:
            candidates.append(("previous plan", slot.plan.reshape(-1, 2)[
                age // cfg.block_length].copy()))
        brake = 0.5 * self.vehicle.mass * cfg.lon_accel_min
        steer = float(self._to_physical(self.verifier.stop_action(x0, mu))[0, 1])
        candidates.append(("comfortable brake", self._normalise(np.array([
            max(brake, self.vehicle.force_min), steer]))))
        for name, cand in candidates:
            cand = np.clip(cand, -1.0, 1.0)
            v = self.verifier.check_action(x0, u_now, cand, tset, mu, need="both").verdict
            if v.clear_safe or v.stop_safe:
                slot.clear_verified = bool(v.clear_safe)
                slot.committed = not v.stop_safe
                return name, cand
        return None

    def _failsafe_action(self, x0: np.ndarray, u_now: np.ndarray, tset: TargetSet,
                         mu: float, slot: _Slot) -> tuple[np.ndarray, str]:
        """The safety core's fail-safe choice (merge_env.safety.choice) from here: its action
        and mode ("stop" / "clear")."""
        pick = choose_failsafe(self.verifier, x0, u_now, tset, mu, slot.committed)
        slot.committed = pick.committed
        slot.clear_verified = bool(pick.verdict.clear_safe)
        return pick.action, pick.mode

    def decision_of_last_step(self) -> dict[str, Any] | None:
        """The decision layer's record of the last step (the episode trace's ``decision``):
        the chosen gap and its follower, committed, holding, the action applied (``plan``,
        ``substitute: NAME`` or ``failsafe: stop|clear``) and why the plan's was not; None
        without the layer."""
        ls = self.last_solve
        if not self.config.decision or ls is None:
            return None
        applied = ("failsafe: " + str(ls.failsafe_mode) if ls.failsafe else
                   "substitute: " + ls.substitute if ls.substitute else "plan")
        return {"gap": ls.gap, "gap_follower": ls.gap_follower, "committed": ls.committed,
                "holding": ls.holding, "applied": applied, "why": ls.failsafe_reason}

    def _initial_guess(self) -> np.ndarray:
        """First solve of an episode: coast (F_lf = 0) with straight wheels."""
        return np.tile(self._normalise(np.array([0.0, 0.0])), self.config.n_blocks)

    def _solve(self, args: MPCProblem, z0: np.ndarray) -> SolveResult:
        return self._solver.solve(args, z0)

    def _check(self, result: SolveResult, elapsed: float) -> None:
        z = np.asarray(result.z, dtype=float)
        if z.shape != (2 * self.config.n_blocks,):
            raise SolverFailure(f"solver returned shape {z.shape}")
        if not (result.success and np.all(np.isfinite(z)) and math.isfinite(result.cost)):
            raise SolverFailure(f"non-finite or failed result ({result.status})")
        if np.any(np.abs(z) > 1.0 + 1e-9):
            raise SolverFailure(f"result out of bounds (max |z| = {np.max(np.abs(z)):.3g})")
        if self.config.time_budget is not None and elapsed > self.config.time_budget:
            raise SolverFailure(
                f"time budget overrun ({elapsed * 1e3:.1f} ms > "
                f"{self.config.time_budget * 1e3:.1f} ms)")

    def _fallback(self, slot: _Slot, args: MPCProblem, reason: str, elapsed: float
                  ) -> np.ndarray:
        """Apply the previous plan where it still covers the next period; after
        ``max_failures`` consecutive failures, or with no plan left, brake."""
        cfg = self.config
        slot.failures += 1
        slot.age_steps += cfg.steps_per_period
        usable = (slot.plan is not None and slot.failures < cfg.max_failures
                  and slot.age_steps + cfg.steps_per_period <= cfg.n_steps)
        if usable:
            z = self._shift(slot.plan, slot.age_steps)
            # Apply exactly what the old plan holds for the coming period (the re-blocked z
            # averages across the old block boundary).
            z[:2] = slot.plan.reshape(-1, 2)[slot.age_steps // cfg.block_length]
            status = "fallback: previous plan"
        else:
            # Hold the steering (a sudden straightening would leave the lane in the turn).
            brake = self._normalise(np.array([cfg.brake_force, slot.prev_delta]))
            z = np.tile(np.clip(brake, -1.0, 1.0), cfg.n_blocks)
            status = "fallback: braking"
        cost, terms = evaluate(z, args)
        self._record(status, 0, elapsed, cost, terms, z, True, reason)
        action = np.clip(z[:2], -1.0, 1.0)
        slot.prev_force, slot.prev_delta = (float(v) for v in self._to_physical(action)[0])
        return action

    def _record(self, status: str, iterations: int, elapsed: float, cost: float,
                terms: CostTerms, z: np.ndarray, fallback: bool, reason: str | None,
                result: SolveResult | None = None, problem: MPCProblem | None = None,
                z0: np.ndarray | None = None) -> None:
        every = self.config.sample_every
        self.last_solve = LastSolve(
            status=status, iterations=int(iterations), solve_time_s=float(elapsed),
            cost=float(cost),
            cost_terms={n: float(getattr(terms, n)) for n in COST_TERM_NAMES},
            predicted_trajectory=self._states[::every].copy(),
            plan=self._to_physical(z), fallback=fallback, fallback_reason=reason,
            predicted_min_eta=float(terms.min_eta), solver=self.config.solver,
            converged=bool(result is not None and result.converged),
            evaluations=int(result.evaluations) if result is not None else 0,
            projected_gradient=(float(result.projected_gradient) if result is not None
                                else math.nan),
            problem=problem, warm_start=None if z0 is None else np.array(z0, dtype=float))
        if self.solve_log is not None:
            self.solve_log.append(self.last_solve)
