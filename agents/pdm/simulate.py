"""Closed-loop simulation of the proposals with the world's own vehicle model (compiled).

Each proposal is (lateral offset d, desired speed v0, gap mode). Every ``control_period`` the
proposal's controller reads the simulated state and commands ``[F_l, delta_f]``:

* longitudinal: the IDM acceleration behind the proposal's leader (:func:`idm_accel`), the
  leader being the nearest of the virtual stop line (while the gap mode holds it) and the
  sensed targets that have cleared the crossing, forecast at constant velocity; the
  acceleration becomes the per-tyre-equivalent force ``F = m a / 2`` (2 F is the total);
* lateral: the safety core's pure pursuit (merge_env.safety.pursuit) of the centre line shifted
  by d, from the rear axle, with the linear bicycle's understeer feed-forward.

The command is held over the period and integrated with ``merge_env.dynamics`` (the env's
actuator rate limits, tyres and integrators, :func:`integrate_actuated_into`). Samples are
taken every period: the state, the body-frame accelerations the env reports, and the route
coordinate and region of the centre.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.dynamics import (
    N_STATE,
    OMEGA,
    VC,
    VL,
    _actuate,
    derivatives_into,
    integrate_actuated_into,
)
from merge_env.safety.pursuit import pursuit_steer as _pursuit
from merge_env.safety.route import route_point, target_in_gamma_lane
from merge_env.traffic import idm_acceleration

# Gap modes of a proposal (>= 0: merge behind conflicting target k, a row of the targets).
MODE_YIELD = -2
MODE_FREE = -1

# The simulation's scalar parameters as one named record (the form numba reads by field and
# passes by reference, as the MPC's CostParams.record; docs/mpc-params.md). Built by
# PDMPolicy (agents/pdm/policy.py) from the PDMConfig and the car; sim_params() makes one.
SIM_DTYPE = np.dtype([
    ("substep", np.float64),  # [s] integration substep
    ("n_substeps", np.float64),  # substeps per control period
    ("integrator", np.float64),  # merge_env.dynamics integrator code (euler / rk4)
    ("n_control", np.float64),  # control periods in the horizon
    ("control_period", np.float64),  # [s] the tracker holds its command this long
    ("min_gap", np.float64),  # [m] IDM s0
    ("headway", np.float64),  # [s] IDM T
    ("accel_max", np.float64),  # [m/s^2] IDM a (the commit and escape plans raise it)
    ("decel_comfort", np.float64),  # [m/s^2] IDM b, and the free-road term's braking clip
    ("exponent", np.float64),  # IDM delta
    ("brake_max", np.float64),  # [m/s^2] the hardest braking a leader may ask for
    ("stop_s", np.float64),  # [m] route s where a yield stops the ego's centre
    ("stop_overrun", np.float64),  # [m] past stop_s + this the line is behind (committed)
    ("clear_x", np.float64),  # [m] a target has cleared the crossing when its rear is past this x
    ("target_half_length", np.float64),  # [m]
    ("ego_half_length", np.float64),  # [m]
    ("lookahead_min", np.float64),  # [m] pure pursuit
    ("lookahead_gain", np.float64),  # [s] pure pursuit lookahead per m/s
    ("lookahead_max", np.float64),  # [m]
    ("wheelbase", np.float64),  # [m]
    ("rear_axle", np.float64),  # [m] centre to rear axle (the car's b)
    ("understeer", np.float64),  # [rad s^2/m^2] understeer gradient K_us
    ("steer_max", np.float64),  # [rad]
    ("mass", np.float64),  # [kg]
    ("force_min", np.float64),  # [N] per tyre-equivalent
    ("force_max", np.float64),  # [N]
    ("jerk_max", np.float64),  # [m/s^3] of the commanded acceleration
    ("jerk_band_decel", np.float64),  # [m/s^2] braking beyond this passes the jerk limit at once
    ("line_speed", np.float64),  # [m/s] the approach cap at the stop line (inf: none)
    ("rest_point", np.float64),  # [m] route s where this plan's yield rests (set per plan)
], align=True)


def sim_params(**values: float) -> np.void:
    """A simulation parameter record: every field of SIM_DTYPE given (KeyError otherwise)."""
    missing = [n for n in SIM_DTYPE.names if n not in values]
    unknown = [k for k in values if k not in SIM_DTYPE.names]
    if missing or unknown:
        raise KeyError(f"sim_params: missing {missing}, unknown {unknown}")
    rec = np.zeros(1, dtype=SIM_DTYPE)
    for name, v in values.items():
        rec[name] = v
    return rec[0]


# Target rows: x, y, vx, vy, heading, clear time [s] (when the rear passes clear_x).
TG_X, TG_Y, TG_VX, TG_VY, TG_H, TG_CLEAR = range(6)
N_TG = 6

STILL = 1e-6  # [m/s, rad/s] below this the car is at rest (see simulate_proposals)
# [m/s] Below this forward speed the brake's command is not the car's acceleration: a car
# (nearly) at rest decelerates by (nearly) nothing, whatever it is braking with. The jerk
# limit then starts from 0, not from the brake command: without this an ego that braked hard
# to a stop stood for seconds (from -6.6 m/s^2 at 2.5 m/s^3) while its chosen go plan needed it
# to drive, and waited on with its nose in road gamma's lane (seeds 682, 915, 994, 500427).
REST_SPEED = 0.05


@nb.njit(cache=True)
def idm_accel(v: float, v0: float, gap: float, v_lead: float, s0: float, headway: float,
              a_max: float, b: float, exponent: float, brake_max: float, slack: float = 0.0
              ) -> float:
    """The traffic's IDM (merge_env.traffic.idm_acceleration) with PDM-Closed's three clips:
    the free-road term a (1 - (v / v0)^delta) brakes at most b (PDM's clip); the IDM's
    braking for a leader is limited to max(b, the kinematic deceleration that stops the
    closing speed within the gap less s0) -- the IDM over-brakes for a standing obstacle seen
    from afar (-6 m/s^2 at 12 m/s and 25 m, where 3 m/s^2 stops the car), the reason for the
    constant-acceleration heuristic of Kesting, Treiber & Helbing (2010); and everything is
    clipped at ``brake_max``. ``gap`` = inf: free road. The gap is floored at s0 as in PDM.
    ``slack`` [m] lengthens the distance of the kinematic limit: the stop line's overrun zone,
    where stopping is still safe (its front short of road gamma's lane)."""
    v, v0 = max(v, 0.0), max(v0, 0.1)
    # The traffic's IDM kernel, free road and behind the leader; PDM's clips around it.
    free = idm_acceleration(v, v0, math.inf, 0.0, a_max, b, headway, s0, exponent, math.inf)
    acc = max(free, -b)
    if math.isfinite(gap):
        acc += idm_acceleration(v, v0, max(gap, s0), v_lead, a_max, b, headway, s0, exponent,
                                math.inf) - free
        closing = max(v - max(v_lead, 0.0), 0.0)
        kinematic = closing * closing / (2.0 * max(gap - s0 + slack, 0.05))
        acc = max(acc, -max(b, kinematic))
    return min(max(acc, -brake_max), a_max)


@nb.njit(cache=True)
def leader(t: float, s_ego: float, mode: int, targets: np.ndarray, sp: np.void
           ) -> tuple[float, float, float]:
    """(bumper gap [m], speed [m/s], slack [m]) of the proposal's IDM leader at time ``t`` for
    an ego centre at route coordinate ``s_ego``; (inf, 0, 0) on a free road. The slack is the
    stop line's overrun zone (:func:`idm_accel`), 0 behind a target.

    The virtual leader is the stop line, a standing obstacle whose gap puts the IDM's rest
    point (gap s0) with the ego's centre at ``stop_s``: always in the yield mode, and in the
    mode "merge behind k" until target k has cleared the crossing. Once the ego's centre is
    ``stop_overrun`` past the line it is behind: the ego is committed. A sensed target leads
    once it has cleared the crossing (its rear beyond clear_x) and is ahead along the route,
    its route coordinate that of its x on road gamma."""
    gap, v_lead, slack = math.inf, 0.0, 0.0
    holds_line = mode == MODE_YIELD or (mode >= 0 and t < targets[mode, TG_CLEAR])
    if holds_line:
        # The rest point: the stop line, or (an ego that stopped or is stopping past it) where
        # the plan starts (sp.rest_point, set per plan: proposals.rest_point); the slack is what is
        # left of the overrun zone beyond it. The line stands for the whole proposal: a yield
        # that creeps past the zone's end brakes (the kinematic limit), it does not drive on.
        # Whether the ego is still uncommitted is decided once per plan (proposals.gap_modes).
        rest = sp.rest_point
        gap = rest - s_ego + sp.min_gap
        slack = max(sp.stop_s + sp.stop_overrun, rest) - rest
    for j in range(targets.shape[0]):
        x = targets[j, TG_X] + targets[j, TG_VX] * t
        y = targets[j, TG_Y] + targets[j, TG_VY] * t
        if (not target_in_gamma_lane(y, targets[j, TG_H])
                or x - sp.target_half_length <= sp.clear_x):
            continue
        s_j = geo.gamma_route_s(x)
        if s_j <= s_ego:
            continue
        g = s_j - s_ego - sp.target_half_length - sp.ego_half_length
        if g < gap:
            gap, v_lead, slack = g, targets[j, TG_VX], 0.0
    return gap, v_lead, slack


@nb.njit(cache=True)
def route_coordinate(x: float, y: float, s_guess: float) -> tuple[float, float, int]:
    """(s, reference heading, region) of a point: ``geometry.route_features`` on the straights;
    in the turn (where its global closest-point search costs ~1 us) a projection on the
    safety core's tabulated centre line warm-started at ``s_guess`` (the previous step's s), three
    tangent steps, within 5 mm of route_features within 1 m of the line (tests/test_pdm.py)."""
    region = geo.region_of(x, y)
    if region != geo.REGION_TURN:
        feat = geo.route_features(x, y)
        return feat[4], feat[2], region
    s = min(max(s_guess, 0.0), geo.ARC_LENGTH)
    h = 0.0
    for _ in range(3):
        px, py, h = route_point(s)
        s = min(max(s + (x - px) * math.cos(h) + (y - py) * math.sin(h), 0.0), geo.ARC_LENGTH)
    px, py, h = route_point(s)
    return s, h, region


@nb.njit(cache=True, inline="always")
def preview_speed(table: np.ndarray, s: float) -> float:
    """The desired-speed cap at ``s`` from (2, n) [[s0, ds, ...], v] sampled every ds."""
    f = (s - table[0, 0]) / table[0, 1]
    n = table.shape[1]
    if f <= 0.0:
        return table[1, 0]
    if f >= n - 1:
        return table[1, n - 1]
    i = int(f)
    w = f - i
    return (1.0 - w) * table[1, i] + w * table[1, i + 1]


@nb.njit(cache=True)
def pursuit_steer(x: np.ndarray, s_ego: float, heading_ref: float, offset: float,
                  sp: np.void) -> float:
    """The safety core's pure pursuit of the centre line shifted ``offset`` [m] to the left,
    the rear axle's route coordinate taken from the centre's (saves a closest-point search)."""
    s_rear = s_ego - sp.rear_axle * math.cos(x[5] - heading_ref)
    return _pursuit(x[3], x[4], x[5], math.hypot(x[VL], x[VC]), s_rear, offset, sp.rear_axle,
                    sp.wheelbase, sp.understeer, sp.lookahead_min, sp.lookahead_gain,
                    sp.lookahead_max, sp.steer_max)


# Sample 0 passed as a literal 0 would compile _sample a second time (numba specialises a callee
# on a literal argument); this global's value shares the one compiled for i + 1.
_FIRST = np.int64(0)


@nb.njit(cache=True)
def _sample(x: np.ndarray, u: np.ndarray, p: np.ndarray, k: np.ndarray, states: np.ndarray,
            acc: np.ndarray, route_s: np.ndarray, region: np.ndarray, i: int, pi: int,
            s_guess: float) -> tuple[float, float]:
    derivatives_into(x, u, p, k)
    for c in range(N_STATE):
        states[pi, i, c] = x[c]
    acc[pi, i, 0] = k[VL] - x[VC] * x[OMEGA]  # body-frame a_lon = 2 F_x / m
    acc[pi, i, 1] = k[VC] + x[VL] * x[OMEGA]  # a_lat = 2 F_y / m
    acc[pi, i, 2] = k[OMEGA]  # yaw acceleration
    s, h, reg = route_coordinate(x[3], x[4], s_guess)
    route_s[pi, i] = s
    region[pi, i] = reg
    return s, h


@nb.njit(cache=True, inline="always")  # per copied step of the hot loop: no call
def _copy_samples(dst: int, src: int, lo: int, hi: int, states: np.ndarray, acc: np.ndarray,
                  route_s: np.ndarray, region: np.ndarray, applied: np.ndarray,
                  heading_ref: np.ndarray) -> None:
    """Proposal ``dst``'s samples lo .. hi - 1 of every per-sample series from ``src``'s (the
    twin's and the sibling's copies of :func:`simulate_proposals`)."""
    states[dst, lo:hi] = states[src, lo:hi]
    acc[dst, lo:hi] = acc[src, lo:hi]
    route_s[dst, lo:hi] = route_s[src, lo:hi]
    region[dst, lo:hi] = region[src, lo:hi]
    applied[dst, lo:hi] = applied[src, lo:hi]
    heading_ref[dst, lo:hi] = heading_ref[src, lo:hi]


@nb.njit(cache=True)
def simulate_proposals(
    x0: np.ndarray, applied0: np.ndarray, p: np.ndarray, offsets: np.ndarray,
    v0s: np.ndarray, modes: np.ndarray, twins: np.ndarray, siblings: np.ndarray,
    targets: np.ndarray, preview: np.ndarray, sp: np.void, a_prev0: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Simulate every proposal from the ego state ``x0`` and applied input ``applied0``.

    Returns states (P, N+1, 6), accelerations (P, N+1, 3) [a_lon, a_lat, yaw_acc], route s
    (P, N+1), region (P, N+1), the first command (P, 2) and the applied input after the first
    period (P, 2). ``preview`` tabulates the desired-speed cap along the route
    (:func:`preview_speed`). ``a_prev0`` is
    the acceleration commanded last period: the command's jerk is limited from it.

    ``twins[i]`` >= 0 names an earlier proposal (the yield with the same speed and offset) that
    proposal i, a "merge behind k", equals until target k clears: its samples up to then are
    copied with the route coordinate and heading they were sampled with, not recomputed: the
    same arithmetic, so the same numbers (tests/test_pdm.py).

    ``siblings[i]`` >= 0 names an earlier proposal that differs from proposal i only in its
    desired speed (the next lower fraction). While the two have been equal from their start
    and the speed cap (the preview, the line's approach speed) binds both desired speeds, a
    step's inputs are the same, so its result is copied from the sibling: the approach, where
    every fraction above the cap drives the same, is simulated once.

    A car at rest (|v_l|, |v_c|, |omega| < STILL) with the brake applied and commanded stays
    where it is: its tyre forces vanish (braking fades out as tanh(v_l / v_brake)), so only the
    actuators are advanced (the state's residual drift, below STILL, is dropped)."""
    n_p = offsets.shape[0]
    n_ctrl = int(sp.n_control)
    n_sub = int(sp.n_substeps)
    method = int(sp.integrator)
    dt = sp.control_period
    states = np.empty((n_p, n_ctrl + 1, N_STATE))
    acc = np.empty((n_p, n_ctrl + 1, 3))
    route_s = np.empty((n_p, n_ctrl + 1))
    region = np.empty((n_p, n_ctrl + 1), dtype=np.int64)
    first_cmd = np.empty((n_p, 2))
    first_applied = np.empty((n_p, 2))
    x = np.empty(N_STATE)
    u = np.empty(2)
    cmd = np.empty(2)
    k = np.empty(N_STATE)
    work = np.empty((5, N_STATE))
    applied = np.empty((n_p, n_ctrl + 1, 2))
    acc_cmd = np.empty((n_p, n_ctrl))  # the commanded acceleration of every period
    heading_ref = np.empty((n_p, n_ctrl + 1))  # the route's heading at every sample
    # same[i]: proposal i's steps before this index equal its sibling's (-1: none equal)
    same = np.full(n_p, -1, dtype=np.int64)
    for pi in range(n_p):
        start = 0
        tw = twins[pi]
        sb = siblings[pi]
        if tw >= 0 and modes[pi] >= 0:
            # The first step at which the line is released: t = i dt >= the clear time.
            start = min(int(math.ceil(targets[modes[pi], TG_CLEAR] / dt - 1e-9)), n_ctrl)
            start = max(start, 0)
        if start > 0:
            _copy_samples(pi, tw, 0, start + 1, states, acc, route_s, region, applied,
                          heading_ref)
            first_cmd[pi] = first_cmd[tw]
            first_applied[pi] = first_applied[tw]
            x[:] = states[pi, start]
            u[:] = applied[pi, start]
            s_ego, h_ref = route_s[pi, start], heading_ref[pi, start]
            # the sibling copied the twin's sibling up to the same step: equal if those were
            if sb >= 0 and same[tw] >= start:
                same[pi] = start
        else:
            x[:] = x0
            u[:] = applied0
            s0 = geo.route_features(x0[3], x0[4])[4]
            s_ego, h_ref = _sample(x, u, p, k, states, acc, route_s, region, _FIRST, pi, s0)
            applied[pi, 0] = u
            heading_ref[pi, 0] = h_ref
            if sb >= 0:  # the same start state, input and route coordinate
                same[pi] = 0
        a_prev = a_prev0 if start == 0 else acc_cmd[tw, start - 1]
        for i in range(start, n_ctrl):
            t = i * dt
            v = max(x[VL], 0.0)
            if v < REST_SPEED and a_prev < 0.0:
                a_prev = 0.0
            cap = preview_speed(preview, s_ego)
            v0 = min(v0s[pi], cap)
            if same[pi] == i and v0 == min(v0s[sb], cap):
                # every input of this step equals the sibling's: so does its result
                acc_cmd[pi, i] = a_prev = acc_cmd[sb, i]
                if i == 0:
                    first_cmd[pi] = first_cmd[sb]
                    first_applied[pi] = first_applied[sb]
                _copy_samples(pi, sb, i + 1, i + 2, states, acc, route_s, region, applied,
                              heading_ref)
                x[:] = states[pi, i + 1]
                u[:] = applied[pi, i + 1]
                s_ego, h_ref = route_s[pi, i + 1], heading_ref[pi, i + 1]
                same[pi] = i + 1
                continue
            gap, v_lead, slack = leader(t, s_ego, modes[pi], targets, sp)
            a = idm_accel(v, v0, gap, v_lead, sp.min_gap, sp.headway, sp.accel_max,
                          sp.decel_comfort, sp.exponent, sp.brake_max, slack)
            if s_ego < sp.stop_s and v > sp.line_speed:
                # The approach cap is a constraint, not a wish: where braking at b no longer
                # reaches line_speed at the stop line (a start above the preview), brake at the
                # kinematic deceleration that does: a target appearing at the edge of the
                # sensing radius must still find the ego able to stop in the overrun zone.
                need = (v * v - sp.line_speed ** 2) / (2.0 * max(sp.stop_s - s_ego, 0.05))
                if need > sp.decel_comfort:
                    a = min(a, -min(need, sp.brake_max))
            # Jerk-limited within the comfortable band [-jerk_band_decel, a]; braking beyond
            # it (an emergency) passes at once.
            step = sp.jerk_max * dt
            a = min(a, a_prev + step) if a < -sp.jerk_band_decel else min(max(a, a_prev - step),
                                                                   a_prev + step)
            a_prev = a
            cmd[0] = min(max(0.5 * sp.mass * a, sp.force_min), sp.force_max)
            cmd[1] = pursuit_steer(x, s_ego, h_ref, offsets[pi], sp)
            acc_cmd[pi, i] = a
            if i == 0:
                first_cmd[pi, 0], first_cmd[pi, 1] = cmd[0], cmd[1]
            still = (abs(x[VL]) < STILL and abs(x[VC]) < STILL and abs(x[OMEGA]) < STILL
                     and cmd[0] <= 0.0 and u[0] <= 0.0)
            if still:
                for _ in range(n_sub):
                    _actuate(u, cmd, p, sp.substep)
            else:
                integrate_actuated_into(x, u, cmd, p, sp.substep, n_sub, method, work)
            if i == 0:
                first_applied[pi, 0], first_applied[pi, 1] = u[0], u[1]
            s_ego, h_ref = _sample(x, u, p, k, states, acc, route_s, region, i + 1, pi,
                                   s_ego + max(x[VL], 0.0) * dt)
            applied[pi, i + 1] = u
            heading_ref[pi, i + 1] = h_ref
    return states, acc, route_s, region, first_cmd, first_applied
