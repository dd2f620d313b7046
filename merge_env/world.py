"""One RightTurn world's reset and step as compiled kernels: the single env and the batched env
(merge_env.vector) both call them, so a world evolves by the same code in either.

A world is its arrays: the ego state, the applied input, the vehicle parameters (the episode's
mu), the targets (``merge_env.traffic.T_*`` columns) and the constants of its EnvConfig and
Scenario packed by :func:`world_params` (indices ``WP_*``), :func:`scenario_arrays` (the
start) and the metric and IDM vectors. Random numbers come in as arrays (uniform draws for the
start, standard normal noise for the traffic), so each caller keeps its own generator: the
single env its ``np_random``, the batched env a compiled copy of the same stream
(merge_env.vector.rng).

Every kernel does what RightTurnEnv's Python did before it was compiled, operation for
operation (``math.hypot`` and ``** 2`` as CPython rounds them, merge_env.pyfloat), so its
episodes are unchanged.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env import metrics as met
from merge_env.config import EnvConfig, Scenario
from merge_env.dynamics import (
    P_MU,
    VR_A_LAT,
    VR_A_LON,
    VR_UTIL_F,
    VR_UTIL_R,
    VR_YAW_ACC,
    G,
    integrate_actuated_into,
    integrator_code,
    vehicle_report,
)
from merge_env.pyfloat import py_hypot
from merge_env.reward import (
    N_TERMS,
    W_PREVIEW_DECEL,
    pymax,
    pymin,
    reward_terms_into,
    speed_target,
)
from merge_env.traffic import (
    BEHAVIOURS,
    N_TARGET_COLS,
    T_HEADING,
    T_V0,
    T_VMEAN,
    T_WX,
    T_X,
    T_Y,
    traffic_step,
)

# The world's constants (world_params).
(WP_DT, WP_SUBSTEP, WP_NSUB, WP_METHOD, WP_SIGMA_X, WP_SIGMA_Y, WP_K_LAT, WP_BEHAVIOUR,
 WP_VEH_LENGTH, WP_OFFROAD, WP_X_GOAL, WP_COMFORT, WP_SPEED_LIMIT, WP_V_CAP_ENTRY,
 WP_MAX_STEPS, WP_SENSING_RADIUS, WP_S_GOAL, WP_N_SLOTS, WP_MU_FACTOR, WP_MAX_DECEL,
 WP_WITHIN_FRICTION, WP_SPEED_RATE) = range(22)
N_WORLD_PARAMS = 22

# What world_metrics and world_step report (the single env's info is built from it).
(O_COLLISION, O_MIN_ETA, O_PCOL, O_TTC, O_OFFSET, O_ROUTE_DIST, O_REF_HEADING, O_KAPPA,
 O_ROUTE_S, O_REGION, O_SPEED, O_LAT_ACCEL, O_AHEAD, O_V_CAP, O_OFFROAD, O_SUCCESS, O_A_LON,
 O_A_LAT, O_YAW_ACC, O_UTIL_F, O_UTIL_R, O_REWARD, O_TERMINATED, O_TRUNCATED) = range(24)
O_TERMS = 24  # the reward terms follow, in merge_env.reward.TERMS order
N_OUT = O_TERMS + N_TERMS

# The scenario's start (scenario_arrays): the ego's fixed state and its randomisation ranges,
# the random traffic stream's ranges.
(S_X, S_Y, S_VL, S_VC, S_RANDOMIZE, S_RX0, S_RX1, S_RY0, S_RY1, S_RV0, S_RV1) = range(11)
N_START = 11
(RT_COUNT, RT_FIRST0, RT_FIRST1, RT_SPEED0, RT_SPEED1, RT_GAP0, RT_GAP1) = range(7)
N_RANDOM_TRAFFIC = 7


def world_params(cfg: EnvConfig, scenario: Scenario) -> np.ndarray:
    """The constants of a world of ``cfg`` and ``scenario`` (indices ``WP_*``)."""
    tr = scenario.traffic
    wp = np.zeros(N_WORLD_PARAMS)
    wp[WP_DT], wp[WP_SUBSTEP] = cfg.dt, cfg.substep
    wp[WP_NSUB], wp[WP_METHOD] = cfg.substeps_per_step, integrator_code(cfg.integrator)
    wp[WP_SIGMA_X], wp[WP_SIGMA_Y] = math.sqrt(tr.sigma_x2), math.sqrt(tr.sigma_y2)
    wp[WP_K_LAT], wp[WP_BEHAVIOUR] = tr.lane_keeping_gain, BEHAVIOURS[tr.behaviour]
    wp[WP_VEH_LENGTH] = tr.half_length + cfg.vehicle.half_length
    wp[WP_OFFROAD] = 0.5 * geo.LANE_WIDTH + cfg.offroad_margin
    wp[WP_X_GOAL], wp[WP_COMFORT], wp[WP_SPEED_LIMIT] = (cfg.x_goal, cfg.comfort_accel,
                                                         cfg.speed_limit)
    # v_cap at the turn's entry C1 (eq. 17 at k_c = k(t = 0)): the reward's preview target.
    wp[WP_V_CAP_ENTRY] = float(geo.entry_v_cap(cfg.comfort_accel, cfg.speed_limit))
    wp[WP_MAX_STEPS] = int(round(scenario.time_limit / cfg.dt))
    wp[WP_SENSING_RADIUS], wp[WP_S_GOAL] = cfg.sensing_radius, cfg.s_goal
    wp[WP_N_SLOTS] = cfg.n_target_slots
    wp[WP_MU_FACTOR] = 1.0 + cfg.sensors.mu_bias  # mu_hat = mu (1 + bias), without noise
    wp[WP_MAX_DECEL] = tr.max_decel
    wp[WP_WITHIN_FRICTION] = 1.0 if cfg.targets_within_friction else 0.0
    wp[WP_SPEED_RATE] = math.inf  # this episode's (limit_targets, from its mu)
    return wp


def metric_params(cfg: EnvConfig, scenario: Scenario) -> np.ndarray:
    """merge_env.metrics' packed parameters (``M_*``) of a world."""
    tr = scenario.traffic
    mp = np.zeros(met.N_METRIC_PARAMS)
    mp[met.M_EGO_L], mp[met.M_EGO_W] = cfg.vehicle.half_length, cfg.vehicle.half_width
    mp[met.M_T_L], mp[met.M_T_W] = tr.half_length, tr.half_width
    mp[met.M_TR], mp[met.M_DBC] = cfg.reaction_time, cfg.lateral_braking_space
    mp[met.M_A_EGO], mp[met.M_A_T] = cfg.vehicle.max_decel, tr.max_decel
    mp[met.M_SX2], mp[met.M_SY2] = tr.sigma_x2, tr.sigma_y2
    mp[met.M_DT], mp[met.M_NPRED] = cfg.dt, cfg.prediction_samples
    mp[met.M_TTC_H] = cfg.ttc_horizon
    return mp


def idm_params(scenario: Scenario) -> np.ndarray:
    """traffic_step's IDM vector [a_max, b_comf, headway, s0, delta, max_decel]."""
    tr = scenario.traffic
    i = tr.idm
    return np.array([i.a_max, i.b_comf, i.headway, i.s0, i.delta, tr.max_decel])


def scenario_arrays(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scenario's start as the kernels read it: the ego (``S_*``), the fixed targets
    (k, 2) [x, speed] and the random stream (``RT_*``; count 0 without one)."""
    e = scenario.ego
    start = np.zeros(N_START)
    start[S_X], start[S_Y], start[S_VL], start[S_VC] = e.x, e.y, e.v_l, e.v_c
    if e.randomize is not None:
        r = e.randomize
        start[S_RANDOMIZE] = 1.0
        start[S_RX0], start[S_RX1] = r.x
        start[S_RY0], start[S_RY1] = r.y
        start[S_RV0], start[S_RV1] = r.v_l
    fixed = np.array([[t.x, t.speed] for t in scenario.targets], dtype=np.float64).reshape(-1, 2)
    stream = np.zeros(N_RANDOM_TRAFFIC)
    rt = scenario.random_traffic
    if rt is not None and rt.count > 0:
        stream[RT_COUNT] = rt.count
        stream[RT_FIRST0], stream[RT_FIRST1] = rt.first_x
        stream[RT_SPEED0], stream[RT_SPEED1] = rt.speed
        stream[RT_GAP0], stream[RT_GAP1] = rt.gap
    return start, fixed, stream


def start_draws(start: np.ndarray, stream: np.ndarray) -> int:
    """How many uniform draws :func:`start_state` takes (the order it takes them in: the
    ego's x, y, v_l if randomised; then the stream's first x and each target's speed and gap)."""
    n = 3 if start[S_RANDOMIZE] else 0
    count = int(stream[RT_COUNT])
    return n + (1 + 2 * count if count > 0 else 0)


def n_start_targets(fixed: np.ndarray, stream: np.ndarray) -> int:
    return fixed.shape[0] + int(stream[RT_COUNT])


@nb.njit(cache=True, inline="always")
def _uniform(lo: float, hi: float, u: float) -> float:
    """numpy's ``Generator.uniform(lo, hi)`` from its underlying draw ``u = random()``."""
    return lo + (hi - lo) * u


@nb.njit(cache=True)
def start_state(start: np.ndarray, fixed: np.ndarray, stream: np.ndarray, u: np.ndarray,
                ego: np.ndarray, targets: np.ndarray) -> None:
    """The episode's start into ``ego`` (6,) and ``targets`` (n_start_targets, 7) from the
    uniform draws ``u`` (:func:`start_draws` of them, in that order)."""
    x, y, v_l = start[S_X], start[S_Y], start[S_VL]
    k = 0
    if start[S_RANDOMIZE] != 0.0:
        x = _uniform(start[S_RX0], start[S_RX1], u[0])
        y = _uniform(start[S_RY0], start[S_RY1], u[1])
        v_l = _uniform(start[S_RV0], start[S_RV1], u[2])
        k = 3
    ego[0], ego[1], ego[2], ego[3], ego[4], ego[5] = v_l, start[S_VC], 0.0, x, y, 0.5 * math.pi
    targets[:, :] = 0.0
    n_fixed = fixed.shape[0]
    for j in range(n_fixed):
        _place_target(targets, j, fixed[j, 0], fixed[j, 1])
    count = int(stream[RT_COUNT])
    if count > 0:
        tx = _uniform(stream[RT_FIRST0], stream[RT_FIRST1], u[k])
        k += 1
        for j in range(count):
            v = _uniform(stream[RT_SPEED0], stream[RT_SPEED1], u[k])
            _place_target(targets, n_fixed + j, tx, v)
            tx -= _uniform(stream[RT_GAP0], stream[RT_GAP1], u[k + 1])
            k += 2


@nb.njit(cache=True, inline="always")
def _place_target(targets: np.ndarray, j: int, x: float, v: float) -> None:
    targets[j, T_X], targets[j, T_Y], targets[j, T_HEADING] = x, geo.GAMMA_Y, 0.0
    targets[j, T_VMEAN] = v
    targets[j, T_V0] = v
    targets[j, T_WX] = v


@nb.njit(cache=True)
def world_metrics(ego: np.ndarray, targets: np.ndarray, mp: np.ndarray, wp: np.ndarray,
                  etas: np.ndarray, out: np.ndarray) -> None:
    """The per-step metrics of the current state into ``out`` (``O_COLLISION`` ...
    ``O_V_CAP``) and ``etas`` (one per target)."""
    offset, dist, heading, kappa, s, region = geo.route_features(ego[3], ego[4])
    speed = py_hypot(ego[0], ego[1])
    if targets.shape[0]:
        e, collision, p_col, ttc, ahead = met.safety_metrics(ego, targets, mp)
        etas[:] = e
        min_eta = e.min()
    else:
        collision, p_col, ttc, ahead, min_eta = False, 0.0, math.inf, 0, math.inf
    out[O_COLLISION] = 1.0 if collision else 0.0
    out[O_MIN_ETA], out[O_PCOL], out[O_TTC] = min_eta, p_col, ttc
    out[O_OFFSET], out[O_ROUTE_DIST], out[O_REF_HEADING] = offset, dist, heading
    out[O_KAPPA], out[O_ROUTE_S], out[O_REGION] = kappa, s, region
    out[O_SPEED], out[O_LAT_ACCEL], out[O_AHEAD] = speed, ego[2] * speed, ahead
    out[O_V_CAP] = geo.v_cap(kappa, region, wp[WP_COMFORT], wp[WP_SPEED_LIMIT])


@nb.njit(cache=True)
def world_report(ego: np.ndarray, applied: np.ndarray, params: np.ndarray,
                 out: np.ndarray) -> None:
    """merge_env.dynamics.vehicle_report into ``out`` (``O_A_LON`` ... ``O_UTIL_R``)."""
    rep = vehicle_report(ego, applied, params)
    out[O_A_LON], out[O_A_LAT], out[O_YAW_ACC] = rep[VR_A_LON], rep[VR_A_LAT], rep[VR_YAW_ACC]
    out[O_UTIL_F], out[O_UTIL_R] = rep[VR_UTIL_F], rep[VR_UTIL_R]


@nb.njit(cache=True)
def limit_targets(params: np.ndarray, wp: np.ndarray, idm: np.ndarray, mp: np.ndarray) -> None:
    """This episode's target braking (``params`` holds its mu): with
    ``targets_within_friction`` (v2) the IDM's braking cap, the driven speed's rate bound and
    the braking a_j,max of the paper's safe region (eta) all become min(max_decel, mu g)
    (docs/world-v2.md); otherwise max_decel and no rate bound."""
    max_decel = wp[WP_MAX_DECEL]
    rate = math.inf
    if wp[WP_WITHIN_FRICTION] != 0.0:
        rate = params[P_MU] * G
        max_decel = pymin(max_decel, rate)
    wp[WP_SPEED_RATE] = rate
    idm[5] = max_decel
    mp[met.M_A_T] = max_decel


@nb.njit(cache=True)
def world_reset(start: np.ndarray, fixed: np.ndarray, stream: np.ndarray, u: np.ndarray,
                ego: np.ndarray, applied: np.ndarray, params: np.ndarray, targets: np.ndarray,
                mp: np.ndarray, wp: np.ndarray, idm: np.ndarray, etas: np.ndarray,
                out: np.ndarray) -> None:
    """A new episode (``params`` holds its mu): the start from the draws ``u``, the applied
    input zero, the targets' braking (:func:`limit_targets`), and the metrics and vehicle
    report of the start (what ``reset``'s info holds)."""
    start_state(start, fixed, stream, u, ego, targets)
    limit_targets(params, wp, idm, mp)
    applied[0], applied[1] = 0.0, 0.0
    world_metrics(ego, targets, mp, wp, etas, out)
    world_report(ego, applied, params, out)
    out[O_OFFROAD], out[O_SUCCESS], out[O_REWARD] = 0.0, 0.0, 0.0
    out[O_TERMINATED], out[O_TRUNCATED] = 0.0, 0.0
    out[O_TERMS:] = 0.0


@nb.njit(cache=True)
def world_step(ego: np.ndarray, applied: np.ndarray, command: np.ndarray, action_sq: float,
               params: np.ndarray, targets: np.ndarray, noise: np.ndarray, steps: int,
               wp: np.ndarray, mp: np.ndarray, idm: np.ndarray, rw: np.ndarray,
               work: np.ndarray, etas: np.ndarray, out: np.ndarray) -> None:
    """One env step of 0.1 s, in place: hold the physical ``command`` over the substeps, move
    the targets with ``noise`` (n, 2) standard normal draws, and write the metrics, the
    vehicle report, termination and the reward terms into ``out``. ``out`` holds the previous
    step's ``O_ROUTE_S`` and ``O_A_LON`` on entry (the progress and jerk are differences);
    ``steps`` counts this step; ``action_sq`` is the clipped action's squared norm (the
    effort term); ``work`` a (5, 6) scratch array."""
    route_s_prev, accel_lon_prev = out[O_ROUTE_S], out[O_A_LON]
    integrate_actuated_into(ego, applied, command, params, wp[WP_SUBSTEP], int(wp[WP_NSUB]),
                            int(wp[WP_METHOD]), work)
    if targets.shape[0]:
        speed = py_hypot(ego[0], ego[1])
        in_lane = geo.in_gamma_lane(ego[3], ego[4])
        traffic_step(targets, noise, wp[WP_DT], wp[WP_SIGMA_X], wp[WP_SIGMA_Y], geo.GAMMA_Y,
                     wp[WP_K_LAT], int(wp[WP_BEHAVIOUR]), idm, ego[3], ego[4], speed, in_lane,
                     wp[WP_VEH_LENGTH], wp[WP_SPEED_RATE])
    world_metrics(ego, targets, mp, wp, etas, out)
    offset = out[O_OFFSET]
    region = int(out[O_REGION])
    collision = out[O_COLLISION] != 0.0
    offroad = abs(offset) > wp[WP_OFFROAD]
    success = (region == geo.REGION_TARGET_ROAD and ego[3] >= wp[WP_X_GOAL]
               and abs(offset) <= 0.5 * geo.LANE_WIDTH)
    world_report(ego, applied, params, out)
    jerk_lon = (out[O_A_LON] - accel_lon_prev) / wp[WP_DT]
    v_target = speed_target(out[O_V_CAP], region, out[O_ROUTE_S], wp[WP_V_CAP_ENTRY],
                            rw[W_PREVIEW_DECEL])
    reward = reward_terms_into(
        rw, out[O_ROUTE_S] - route_s_prev, out[O_SPEED], v_target, wp[WP_SPEED_LIMIT], offset,
        0.5 * geo.LANE_WIDTH, out[O_LAT_ACCEL], wp[WP_COMFORT], out[O_MIN_ETA], action_sq,
        collision, offroad, success, out[O_A_LON], out[O_A_LAT],
        pymax(out[O_UTIL_F], out[O_UTIL_R]), jerk_lon, out[O_TERMS:])
    terminated = collision or offroad or success
    out[O_OFFROAD] = 1.0 if offroad else 0.0
    out[O_SUCCESS] = 1.0 if success else 0.0
    out[O_REWARD] = reward
    out[O_TERMINATED] = 1.0 if terminated else 0.0
    out[O_TRUNCATED] = 1.0 if (not terminated and steps >= wp[WP_MAX_STEPS]) else 0.0


def new_targets(n: int) -> np.ndarray:
    return np.zeros((n, N_TARGET_COLS))
