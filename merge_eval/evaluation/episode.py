"""Run one episode of any policy and reduce it to the shared per-episode metrics."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from merge_env import geometry as geo
from merge_env import interrupt
from merge_env.scoring import METRIC_FIELDS, ScoringParams, Trajectory, episode_metrics
from merge_env.traffic import T_VMEAN
from merge_eval.evaluation.stats import percentiles_ms

# What this runner measures while the episode runs, in the order it is written.
RUN_FIELDS = (
    "seed", "success", "collision", "offroad", "timeout", "min_eta", "targets_ahead_at_merge",
    "input_bound_violations", "final_speed_mps", "min_distance_m", "max_collision_probability",
    "time_to_goal_s", "rms_lateral_offset_m", "max_lateral_accel_mps2", "comfort_violation_s",
    "steps", "return",
    # Decision layer: steps whose action was the fail-safe (None: the policy does not report
    # it); whether the start state permits a comfortable run (comfort_feasible below).
    "failsafe_steps", "comfort_feasible",
    # The reading that made it so (comfort_feasibility: in_turn, raw; box_only or None: not).
    "comfort_feasible_reading",
)
# The shield's steps that replaced the policy's action (merge_agents.shield): None for an
# unshielded policy.
SHIELD_FIELDS = ("shield_interventions", "shield_intervention_fraction")
# Deterministic fields of an episode record, in the order they are written: a function of the
# policy, the scenario and the seed only (docs/evaluation.md). The closed-loop score, comfort
# and surrogate safety are merge_env.scoring.episode_metrics' (docs/metrics.md).
EPISODE_FIELDS = RUN_FIELDS + METRIC_FIELDS + SHIELD_FIELDS
# Measured fields: wall-clock timings, which differ from run to run. The evaluation keeps them
# apart from the episode list so that list is byte-identical for any number of workers.
TIMING_FIELDS = ("solve_time_ms", "policy_time_s", "env_step_time_s", "harness_time_s",
                 "metrics_time_s", "wall_time_s")


@dataclass
class Trace:
    """Per-step record of an episode, for plots and videos."""

    time: list[float] = field(default_factory=list)
    ego: list[np.ndarray] = field(default_factory=list)  # simulator state [v_l, v_c, w, x, y, th]
    targets: list[np.ndarray] = field(default_factory=list)  # (n, 2) positions
    target_states: list[np.ndarray] = field(default_factory=list)  # (n, 7) merge_env.traffic.T_*
    action: list[np.ndarray] = field(default_factory=list)  # normalised, as returned
    inputs: list[np.ndarray] = field(default_factory=list)  # physical, as applied [N, rad]
    eta: list[np.ndarray] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    lateral_offset: list[float] = field(default_factory=list)
    lateral_accel: list[float] = field(default_factory=list)
    v_cap: list[float] = field(default_factory=list)  # eq (17) at the ego's position [m/s]
    region: list[int] = field(default_factory=list)
    plans: list[np.ndarray | None] = field(default_factory=list)  # policy's predicted (K, 2) path
    # The shield's decision per step (ShieldDecision.as_dict; None for an unshielded policy).
    shield: list[dict[str, Any] | None] = field(default_factory=list)
    # The MPC's decision per step (gap, committed, fail-safe and why; MPCPolicy.decision_of;
    # None for a policy without the decision layer).
    decision: list[dict[str, Any] | None] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)


class _Recorder:
    """The per-sample arrays of a :class:`merge_env.scoring.Trajectory`, appended as the
    episode runs (sample 0 at reset)."""

    def __init__(self) -> None:
        self.time: list[float] = []
        self.ego: list[np.ndarray] = []
        self.targets: list[np.ndarray] = []
        self.scalars: list[tuple[float, float, int, float, float, float, float]] = []
        self.util: list[np.ndarray] = []

    def add(self, info: dict[str, Any], ego: np.ndarray, targets: np.ndarray) -> None:
        self.time.append(info["time"])
        self.ego.append(ego)
        self.targets.append(targets)
        self.scalars.append((info["route_s"], info["speed"], info["region"], info["accel_lon"],
                             info["accel_lat"], info["yaw_accel"], info["ttc"]))
        self.util.append(info["tyre_utilisation"])

    def trajectory(self, collision: bool, offroad: bool, success: bool) -> Trajectory:
        sc = np.array(self.scalars, dtype=float)
        return Trajectory(time=np.array(self.time), ego=np.array(self.ego),
                          targets=np.array(self.targets), route_s=sc[:, 0], speed=sc[:, 1],
                          region=sc[:, 2].astype(np.int64), accel_lon=sc[:, 3],
                          accel_lat=sc[:, 4], yaw_accel=sc[:, 5],
                          tyre_utilisation=np.array(self.util, dtype=float),
                          collision=bool(collision), offroad=bool(offroad),
                          success=bool(success), ttc=sc[:, 6])


def _plan_of(policy: Any) -> np.ndarray | None:
    solve = getattr(policy, "last_solve", None)
    plan = getattr(solve, "predicted_trajectory", None) if solve is not None else None
    if plan is None:
        return None
    plan = np.asarray(plan, dtype=float)
    return plan[:, 3:5] if plan.ndim == 2 and plan.shape[1] >= 5 else plan


def shield_fields(policy: Any) -> dict[str, Any]:
    """The episode's shield counts (``shield_stats`` of a shielded policy; None otherwise)."""
    stats = getattr(policy, "shield_stats", None)
    if stats is None:
        return {"shield_interventions": None, "shield_intervention_fraction": None}
    return {"shield_interventions": int(stats["shield_interventions"]),
            "shield_intervention_fraction": float(stats["shield_intervention_fraction"])}


def _decision_of(policy: Any) -> dict[str, Any] | None:
    fn = getattr(policy, "decision_of_last_step", None)
    return fn() if callable(fn) else None


def _shield_of(policy: Any) -> dict[str, Any] | None:
    dec = getattr(policy, "last_shield", None)
    return dec.as_dict() if dec is not None else None


def comfort_feasibility(ego0: np.ndarray, targets0: np.ndarray, ahead_at_merge: int | None,
                        comfort_accel: float, speed_limit: float, a_reset: float = 0.0,
                        dt: float = 0.1) -> str | None:
    """The reading by which the start state permits a comfortable run into the gap the
    episode took (:data:`COMFORT_READINGS`), or None if none does.

    ``raw`` (the record's ``comfort_feasible``): a profile whose unfiltered a_lon stays in
    nuPlan's box and its jerk within +-4.13 m/s^3 from the reset sample ``a_reset`` on (a = 0
    before t = 0) brakes to the turn's caps in time
    (:func:`merge_env.comfort_feasibility.brake_feasible`), and the pointwise-fastest profile
    within nuPlan's a_lon bounds and v_cap at ``comfort_accel`` (merge_window's minimum-time
    bound, docs/comfort.md) keeps a non-negative bumper gap to the first start-time target on
    road gamma left behind the ego (constant speed, as the bound's). That gap test ignores the
    jerk bound, so it can only admit more. ``box_only``: only that box-bounded profile, which
    brakes at -4.05 m/s^2 from the first instant, gets there: not feasible, since that
    braking is a step at t = 0 (docs/metrics.md). ``in_turn``: the start is past C1, nothing
    to bound. paper-2's merge between fails the gap (-3.4 m): exempt."""
    from merge_env.comfort_feasibility import brake_feasible
    from merge_env.safety.route import ego_on_route
    from merge_env.scoring import COMFORT_BOUNDS
    from merge_env.speed_profile import earliest_profile

    s0 = float(ego_on_route(ego0)[0])
    if s0 > 0.0:
        return "in_turn"
    v0 = float(math.hypot(ego0[0], ego0[1]))
    try:
        prof = earliest_profile(s0, v0, comfort_accel, COMFORT_BOUNDS["max_lon_accel"],
                                -COMFORT_BOUNDS["min_lon_accel"], speed_limit, ds=0.05)
    except ValueError:
        return None
    reading = "raw" if brake_feasible(s0, v0, a_reset, comfort_accel, speed_limit,
                                      dt) else "box_only"
    if ahead_at_merge is None:
        return reading
    lane = [t for t in targets0 if abs(t[1] - geo.GAMMA_Y) < 2.5 and t[0] < geo.C2[0]]
    lane.sort(key=lambda t: -t[0])
    if ahead_at_merge >= len(lane):
        return reading  # no start-time target behind the ego at the merge
    back = lane[ahead_at_merge]
    on_gamma = prof.s >= geo.ARC_LENGTH
    x_ego = geo.C2[0] + (prof.s[on_gamma] - geo.ARC_LENGTH)
    speed = float(back[T_VMEAN])
    gap = x_ego - (back[0] + speed * prof.t[on_gamma]) - 5.0  # two 2.5 m half-lengths
    return reading if np.min(gap) >= 0.0 else None


# comfort_feasibility's readings; the record's comfort_feasible is True for the first two.
COMFORT_READINGS = ("in_turn", "raw", "box_only")
FEASIBLE_READINGS = ("in_turn", "raw")


@dataclass
class StepSeries:
    """What the record reduces of an episode's steps 1..T (not the reset sample), in order:
    the single path (run_episode) appends every step's info, the batched one
    (merge_eval.evaluation.batched) slices its per-world buffers."""

    input_clipped: list[bool] = field(default_factory=list)
    min_eta: list[float] = field(default_factory=list)
    collision_probability: list[float] = field(default_factory=list)
    lateral_accel: list[float] = field(default_factory=list)
    lateral_offset: list[float] = field(default_factory=list)
    region: list[int] = field(default_factory=list)
    targets_ahead: list[int] = field(default_factory=list)
    reward: list[float] = field(default_factory=list)
    # the nearest target centre's distance at each step with targets (np.hypot per target)
    min_distance: list[float] = field(default_factory=list)

    def add(self, info: dict[str, Any], reward: float, min_distance: float | None) -> None:
        self.input_clipped.append(bool(info["input_clipped"]))
        self.min_eta.append(info["min_eta"])
        self.collision_probability.append(info["collision_probability"])
        self.lateral_accel.append(info["lateral_accel"])
        self.lateral_offset.append(info["lateral_offset"])
        self.region.append(int(info["region"]))
        self.targets_ahead.append(int(info["targets_ahead"]))
        self.reward.append(float(reward))
        if min_distance is not None:
            self.min_distance.append(min_distance)


def run_fields(seed: int, series: StepSeries, final: dict[str, Any], terminated: bool,
               truncated: bool, dt: float, comfort_accel: float, speed_limit: float,
               ego0: np.ndarray, targets0: np.ndarray, a_reset: float) -> dict[str, Any]:
    """The :data:`RUN_FIELDS` of an episode (but the policy's ``failsafe_steps``) from its
    step series, final info and start (``a_reset``: the reset sample's a_lon): the one
    reduction of both evaluation paths."""
    def finite(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None

    min_eta = math.inf
    for v in series.min_eta:
        min_eta = min(min_eta, v)
    max_pcol = 0.0
    for v in series.collision_probability:
        max_pcol = max(max_pcol, v)
    max_alat = 0.0
    comfort_steps = 0
    for v in series.lateral_accel:
        max_alat = max(max_alat, abs(v))
        comfort_steps += int(abs(v) > comfort_accel)
    min_dist = math.inf
    for v in series.min_distance:
        min_dist = min(min_dist, v)
    reward_sum = 0.0
    for r in series.reward:
        reward_sum += r
    offsets_sq = [o ** 2 for o in series.lateral_offset]
    ahead_at_merge = next((int(a) for g, a in zip(series.region, series.targets_ahead,
                                                   strict=True)
                           if g == geo.REGION_TARGET_ROAD), None)
    out = {
        "seed": int(seed),
        "success": bool(final["success"]),
        "collision": bool(final["collision"]),
        "offroad": bool(final["offroad"]),
        "timeout": bool(truncated and not terminated),
        "min_eta": finite(min_eta),
        "targets_ahead_at_merge": ahead_at_merge,
        "input_bound_violations": int(sum(series.input_clipped)),
        "final_speed_mps": float(final["speed"]),
        "min_distance_m": finite(min_dist),
        "max_collision_probability": float(max_pcol),
        "time_to_goal_s": float(final["time"]) if final["success"] else None,
        "rms_lateral_offset_m": float(math.sqrt(np.mean(offsets_sq))) if offsets_sq else 0.0,
        "max_lateral_accel_mps2": float(max_alat),
        "comfort_violation_s": float(comfort_steps * dt),
        "steps": len(series.reward),
        "return": float(reward_sum),
        "failsafe_steps": None,
    }
    reading = comfort_feasibility(ego0, targets0, ahead_at_merge, comfort_accel, speed_limit,
                                  a_reset, dt)
    return {**out, "comfort_feasible": reading in FEASIBLE_READINGS,
            "comfort_feasible_reading": reading}


def run_episode(env: Any, policy: Any, seed: int, *, trace: bool = False,
                frames: bool = False, step_times: bool = False
                ) -> tuple[dict[str, Any], Trace | None]:
    """Roll ``policy`` (SB3 ``predict`` contract) out in ``env`` from ``reset(seed=seed)``.

    Returns the episode's metrics (:data:`EPISODE_FIELDS`) and, if asked, its :class:`Trace`.
    Timing (:data:`TIMING_FIELDS`): ``policy_time_s`` is the wall time inside ``predict``,
    ``env_step_time_s`` inside ``reset``/``step``, ``metrics_time_s`` recording the trajectory
    and reducing it to the score and safety figures, ``harness_time_s`` the rest of the
    episode's wall time (other bookkeeping, tracing, rendering). With ``step_times``, the
    record also carries ``step_times_s`` (every per-step policy time) so callers can pool
    percentiles.
    """
    t_start = time.perf_counter()
    base = env.unwrapped
    dt = base.config.dt
    comfort = base.config.comfort_accel
    t_env = time.perf_counter()
    obs, info = env.reset(seed=seed)
    env_time = time.perf_counter() - t_env
    ego0, targets0 = np.array(base.ego_state), np.array(base.target_states)
    a_reset = float(info["accel_lon"])
    failsafe_steps: int | None = None
    t_met = time.perf_counter()
    rec = _Recorder()
    rec.add(info, base.ego_state, base.target_states)
    metrics_time = time.perf_counter() - t_met
    tr = Trace() if (trace or frames) else None
    episode_start = np.ones(1, dtype=bool)
    compute: list[float] = []
    series = StepSeries()
    terminated = truncated = False
    while not (terminated or truncated):
        interrupt.check()  # a Ctrl-C deferred out of compiled code stops here
        t0 = time.perf_counter()
        action, _ = policy.predict(obs, state=None, episode_start=episode_start,
                                   deterministic=True)
        compute.append(time.perf_counter() - t0)
        used = getattr(getattr(policy, "last_solve", None), "failsafe", None)
        if used is not None:
            failsafe_steps = (failsafe_steps or 0) + int(bool(used))
        episode_start = np.zeros(1, dtype=bool)
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        if tr is not None:
            tr.plans.append(_plan_of(policy))
            tr.shield.append(_shield_of(policy))
            tr.decision.append(_decision_of(policy))
            if frames:
                # Drawn before the step, so the plan appears on the state it was computed from.
                base.set_overlay({"plan": tr.plans[-1]} if tr.plans[-1] is not None else None)
                tr.frames.append(env.render())
        t_env = time.perf_counter()
        obs, reward, terminated, truncated, info = env.step(action)
        env_time += time.perf_counter() - t_env
        ego = base.ego_state
        tstates = base.target_states
        tpos = tstates[:, :2]
        t_met = time.perf_counter()
        rec.add(info, ego, tstates)
        metrics_time += time.perf_counter() - t_met
        series.add(info, reward, float(np.min(np.hypot(tpos[:, 0] - ego[3], tpos[:, 1] - ego[4])))
                   if len(tpos) else None)
        if tr is not None:
            tr.time.append(info["time"])
            tr.ego.append(ego)
            tr.targets.append(tpos.copy())
            tr.target_states.append(base.target_states)
            tr.action.append(action.copy())
            tr.inputs.append(np.asarray(info["input"]).copy())
            tr.eta.append(np.asarray(info["eta"]).copy())
            tr.speed.append(info["speed"])
            tr.lateral_offset.append(info["lateral_offset"])
            tr.lateral_accel.append(info["lateral_accel"])
            tr.v_cap.append(info["v_cap"])
            tr.region.append(int(info["region"]))
    if tr is not None and frames:
        base.set_overlay(None)
        tr.frames.append(env.render())  # the final state
    t_met = time.perf_counter()
    scores = episode_metrics(rec.trajectory(info["collision"], info["offroad"], info["success"]),
                             ScoringParams.from_env_config(base.config, base.scenario))
    metrics_time += time.perf_counter() - t_met
    wall = time.perf_counter() - t_start
    policy_time = float(sum(compute))

    record = {
        **run_fields(seed, series, info, terminated, truncated, dt, comfort,
                     base.config.speed_limit, ego0, targets0, a_reset),
        "failsafe_steps": failsafe_steps,
        **{k: scores[k] for k in METRIC_FIELDS},
        **shield_fields(policy),
        "solve_time_ms": percentiles_ms(compute),
        "policy_time_s": policy_time,
        "env_step_time_s": float(env_time),
        "metrics_time_s": float(metrics_time),
        "harness_time_s": float(max(wall - policy_time - env_time - metrics_time, 0.0)),
        "wall_time_s": float(wall),
    }
    if step_times:
        record["step_times_s"] = compute
    return record, tr
