"""The fail-safe verifier (merge_env/failsafe.py, docs/failsafe.md) on constructed scenes: the
conservatism of its rollouts against the real dynamics (v0, v1), the traced paper-2 failures,
a target at the edge of its occupancy, a dropout at the commitment point, the stop line at
speed, a biased friction estimate, and check_action."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from obs_helpers import observation_with_targets as _obs

from merge_env import geometry as geo
from merge_env import occupancy as occ
from merge_env.dynamics import P_MU, VehicleParams, integrate_actuated, v1_vehicle
from merge_env.failsafe import (
    LANE_LOW_EDGE,
    FailSafeConfig,
    FailSafeVerifier,
    TargetSet,
    ego_on_route,
)
from merge_env.perception import TargetTracker
from merge_env.safety import rectangles_overlap

V0, V1 = VehicleParams(), v1_vehicle()
NO_RSS = FailSafeConfig(rss_mode="off")


def _on_route(veh: VehicleParams, s: float, v: float, offset: float = 0.0,
              heading_error: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A state on the route at s (steady cornering: yaw rate v k, applied steer of the linear
    bicycle) and its actuator state."""
    px, py, h = geo.point_at_s(s)
    k = geo.curvature_at_s(s)
    ego = np.array([v, 0.0, v * k, px - offset * math.sin(h), py + offset * math.cos(h),
                    h + heading_error])
    steer = math.atan(veh.wheelbase * k) + veh.understeer_gradient * v * v * k
    return ego, np.array([0.0, steer])


def _execute(ver: FailSafeVerifier, kind: str, ego: np.ndarray, applied: np.ndarray,
             targets: TargetSet, mu_true: float, mu_hat: float, duration: float,
             target_path=None) -> list[tuple[float, np.ndarray, np.ndarray | None]]:
    """Run the fail-safe controller step by step on the real dynamics (RK4, 0.005 s substeps,
    the car's actuator limits, friction mu_true); ``target_path(t) -> (x, y)`` moves a target.
    Returns (t, state, target position) every 0.1 s."""
    vp = ver.vehicle.as_array()
    vp[P_MU] = mu_true
    x, u = ego.copy(), applied.copy()
    out, t = [], 0.0
    while t <= duration + 1e-9:
        pos = None if target_path is None else np.asarray(target_path(t))
        out.append((t, x.copy(), pos))
        a = (ver.stop_action(x, mu_hat) if kind == "stop"
             else ver.clear_action(x, targets, mu_hat, t0=t))
        x, u = integrate_actuated(x, u, ver.action_map.to_physical(a), vp, 0.005, 20, 1)
        t += 0.1
    return out


def _top_y(ego: np.ndarray, veh: VehicleParams) -> float:
    """Highest y of the ego's footprint."""
    th = ego[5]
    return ego[4] + veh.half_length * abs(math.sin(th)) + veh.half_width * abs(math.cos(th))


# --------------------------------------------------------------------------- conservatism


@pytest.mark.parametrize("veh", [V0, V1], ids=["v0", "v1"])
@pytest.mark.parametrize("kind", ["stop", "clear"])
def test_rollouts_bracket_the_real_car_and_its_tracking_error(veh, kind):
    """From a grid of start states (on the approach, in the turn; offsets, heading errors,
    the force applied), the real car executing the fail-safe stays between the lower and upper
    point-mass models (within the footprint's along-route margin) and within the lateral and
    heading margins the footprint assumes: the rollouts are conservative."""
    ver = FailSafeVerifier(veh)
    empty = TargetSet.empty()
    long_margin = ver.config.track_longitudinal
    checked = 0
    for s0, v0, d0, psi0, f0 in itertools.product([-6.0, -1.0, 3.0, 8.0], [3.0, 6.0, 9.0],
                                                  [-0.3, 0.3], [-0.05, 0.05], [0.0, 3000.0]):
        ego, applied = _on_route(veh, s0, v0, d0, psi0)
        applied[0] = f0
        verdict = ver.verify(ego, applied, empty)
        if (verdict.stop_reason if kind == "stop" else verdict.clear_reason) == "tracking":
            continue  # outside the manoeuvre's domain: the verifier says so itself
        trace = ver.trace(ego, applied, empty)[kind]
        run = _execute(ver, kind, ego, applied, empty, 1.0, 1.0, float(trace[-1, 0]))
        for t, x, _ in run:
            s, offset, e_psi, _, _ = ego_on_route(x)
            s_lo = np.interp(t, trace[:, 0], trace[:, 1])
            s_hi = np.interp(t, trace[:, 0], trace[:, 3])
            assert s_lo - long_margin <= s <= s_hi + long_margin, (s0, v0, d0, psi0, f0, t)
            m_c, psi_m = ver.margins(ego, s)
            assert abs(offset) <= m_c, (s0, v0, d0, psi0, f0, t, offset, m_c)
            assert abs(e_psi) <= psi_m, (s0, v0, d0, psi0, f0, t, e_psi, psi_m)
        checked += 1
    assert checked >= 60


# --------------------------------------------------------------------------- paper-2 traces


def test_late_abort_into_road_gamma_is_rejected():
    """paper-2 (v1 seed 15, v0 seed 4): the ego gives up the merge late and stops at (1.1, 3.2),
    heading 67 deg, its corner inside road gamma, with target 2 31 m from the conflict point.
    The verifier finds no way out there, and rejects the braking action that leads there."""
    ver = FailSafeVerifier(V1)
    target2 = TargetSet.from_arrays([[-31.0, 7.0, 15.0, 0.0]])
    stopped = np.array([0.0, 0.0, 0.0, 1.1, 3.2, math.radians(67.0)])
    v = ver.verify(stopped, np.array([-5000.0, -0.3]), target2)
    assert not v.stop_safe and v.stop_reason == "stop line"
    assert v.stop_s_final > v.stop_line_s
    assert not v.clear_safe and v.clear_reason == "overlap"
    # the footprint's corner is beyond the stop line: inside road gamma's lane edge - margin
    assert _top_y(stopped, V1) > LANE_LOW_EDGE - ver.config.stop_line_margin
    # a second earlier, crawling into the turn at 2.7 m/s: braking hard ends past the stop line
    ego, applied = _on_route(V1, 1.0, 2.7)
    check = ver.check_action(ego, applied, np.array([-1.0, -0.8]), target2)
    assert not check.safe
    assert check.verdict.stop_reason == "stop line" and check.verdict.clear_reason == "overlap"
    # at C1 the same braking still stops before the line: accepted, with stop as the way out
    ego, applied = _on_route(V1, 0.0, 2.7)
    check = ver.check_action(ego, applied, np.array([-1.0, -0.8]), target2)
    assert check.safe and check.verdict.stop_safe


def test_faster_than_nominal_follower_after_the_merge_is_caught():
    """paper-2 (v1 seed 4): after the merge target 2 averages 15.4 m/s and rear-ends the ego,
    which is still at 14.2 m/s. clear from just after C2 at 6 m/s: with target 2 close behind
    at 15.4 m/s its occupancy reaches the ego (unsafe); far enough behind it does not."""
    ver = FailSafeVerifier(V1, NO_RSS)
    ego, applied = _on_route(V1, geo.ARC_LENGTH + 1.0, 6.0)
    near = ver.verify(ego, applied, TargetSet.from_arrays([[-8.0, 7.0, 15.4, 0.0]]))
    assert not near.clear_safe and near.clear_reason == "overlap"
    far = ver.verify(ego, applied, TargetSet.from_arrays([[-30.0, 7.0, 15.4, 0.0]]))
    assert far.clear_safe, far
    # the default (RSS distance to the follower, SPEC §8's constants) asks for more: ~47 m
    default = FailSafeVerifier(V1).verify(ego, applied,
                                          TargetSet.from_arrays([[-30.0, 7.0, 15.4, 0.0]]))
    assert not default.clear_safe and default.clear_reason == "rss"


# --------------------------------------------------------------------------- occupancy edge


def _closest_safe_follower(ver, ego, applied, speed, cov=None, lo=-80.0, hi=0.0) -> float:
    """The largest x of a follower (at ``speed`` on road gamma) for which clear is safe."""
    def safe(x0):
        covs = None if cov is None else cov[None]
        return ver.verify(ego, applied, TargetSet.from_arrays([[x0, 7.0, speed, 0.0]],
                                                               covs)).clear_safe
    assert safe(lo) and not safe(hi)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if safe(mid) else (lo, mid)
    return lo


def test_follower_speeding_up_to_the_edge_of_its_occupancy_does_not_reach_the_ego():
    """The ego commits (clear verified, the follower as close as the verifier allows); the
    follower then drives along the front edge of its k-sigma occupancy (mean + k sigma_l(t):
    it speeds up as much as the occupancy admits) and its lateral edge towards the ego. The
    real v1 ego executing clear keeps its footprint disjoint from the follower's."""
    ver = FailSafeVerifier(V1, NO_RSS)
    ego, applied = _on_route(V1, 6.0, 5.0)
    x0 = _closest_safe_follower(ver, ego, applied, 15.0)
    targets = TargetSet.from_arrays([[x0, 7.0, 15.0, 0.0]])
    k, fp = ver.config.k_sigma, ver.params
    mean, cov = targets.means[0], targets.covs[0]

    def edge(t):
        sl, sc = occ.lane_sigmas(mean, cov, 0.0, t, 3.0, 0.707, 1.0, occ.NOISE_STEP)
        return x0 + 15.0 * t + k * sl, 7.0 - k * sc

    v = ver.verify(ego, applied, targets)
    run = _execute(ver, "clear", ego, applied, targets, 1.0, 1.0, v.clear_time_s, edge)
    gaps = []
    for _, x, (tx, ty) in run:
        assert not rectangles_overlap(x[3], x[4], x[5], V1.half_length, V1.half_width, tx, ty,
                                      0.0, 2.5, 1.0)
        gaps.append(x[3] - V1.half_length - (tx + 2.5))
    assert x0 > -60.0 and min(gaps) < 15.0  # a close call, not a trivially far target
    del fp


# --------------------------------------------------------------------------- dropout


def test_dropout_at_the_commitment_point_widens_the_occupancy():
    """The follower is tracked by the Kalman filter; at the commitment point it drops out for
    0.5 s. The coasting track's covariance widens the occupancy: clear's clearance shrinks, and
    the closest follower position the verifier accepts moves back (a dropout is never read as
    'no target')."""
    ver = FailSafeVerifier(V1, NO_RSS)
    ego, applied = _on_route(V1, 6.0, 5.0)

    def tracked(x_now: float, missed: int) -> TargetSet:
        tracker = TargetTracker()
        n = 10
        for i in range(n + missed):
            x = x_now - 1.5 * (n + missed - 1 - i)
            tracker.update(_obs([(x, 7.0, 15.0, 0.0)] if i < n else []))
        assert len(tracker.tracks) == 1 and tracker.tracks[0].mean[0] == pytest.approx(
            x_now, abs=0.05)
        return tracker.target_set()

    measured, coasting = tracked(-35.0, 0), tracked(-35.0, 5)
    assert coasting.covs[0, 0, 0] > 2.0 * measured.covs[0, 0, 0]
    v_m = ver.verify(ego, applied, measured)
    v_c = ver.verify(ego, applied, coasting)
    assert v_c.clear_clearance_m < v_m.clear_clearance_m
    x_m = _closest_safe_follower(ver, ego, applied, 15.0, measured.covs[0])
    x_c = _closest_safe_follower(ver, ego, applied, 15.0, coasting.covs[0])
    assert x_c < x_m
    # at the measured case's limit, the coasting track is not accepted
    at_limit = TargetSet.from_arrays([[x_m, 7.0, 15.0, 0.0]], coasting.covs)
    assert not ver.verify(ego, applied, at_limit).clear_safe


# --------------------------------------------------------------------------- stop line


def _last_safe_stop_s(ver, speed, mu_hat=1.0):
    """The largest route coordinate on road zeta from which stop is verified at ``speed``."""
    lo, hi = -40.0, 5.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        ego, applied = _on_route(ver.vehicle, mid, speed)
        lo, hi = (mid, hi) if ver.verify(ego, applied, TargetSet.empty(),
                                         mu_hat).stop_safe else (lo, mid)
    return lo


@pytest.mark.parametrize("veh", [V0, V1], ids=["v0", "v1"])
@pytest.mark.parametrize("speed", [6.0, 9.0, 12.0])
def test_stop_line_reached_at_speed(veh, speed):
    """From the last state at which stop is verified (at 6, 9, 12 m/s), the real car stops with
    its footprint before the stop line (y_stop = road gamma's edge - margin); the verifier's
    stopping point is an upper bound of the real one."""
    ver = FailSafeVerifier(veh)
    s0 = _last_safe_stop_s(ver, speed)
    ego, applied = _on_route(veh, s0, speed)
    v = ver.verify(ego, applied, TargetSet.empty())
    assert v.stop_safe and v.stop_s_final <= v.stop_line_s
    run = _execute(ver, "stop", ego, applied, TargetSet.empty(), 1.0, 1.0, v.stop_time_s + 1.0)
    y_stop = LANE_LOW_EDGE - ver.config.stop_line_margin
    assert max(_top_y(x, veh) for _, x, _ in run) <= y_stop
    final = run[-1][1]
    assert math.hypot(final[0], final[1]) < 0.05
    assert ego_on_route(final)[0] <= v.stop_s_final + ver.config.track_longitudinal
    # 0.5 m later the same speed cannot stop in time: rejected
    later, applied = _on_route(veh, s0 + 0.5, speed)
    assert not ver.verify(later, applied, TargetSet.empty()).stop_safe


@pytest.mark.parametrize("mu_true", [1.0 / 1.2, 0.5 / 1.2])
def test_mu_hat_biased_20_percent_high_still_stops_before_the_line(mu_true):
    """v1 on a road whose friction is 20 % below the estimate (mu_hat = 1.2 mu: dry 1.0 vs
    0.83, wet 0.5 vs 0.42): from the last verified state at 12 m/s, the real car still stops
    before the stop line. Margin: stop brakes within f_stop mu_hat g = 0.75 mu_hat g, and the
    front axle (65 % of the braking, 61 % of the load) transmits up to 0.94 mu g, so any
    mu_hat <= 0.94 / 0.75 mu = 1.25 mu is covered (docs/failsafe.md)."""
    mu_hat = 1.2 * mu_true
    ver = FailSafeVerifier(V1)
    speed = 12.0 if mu_hat > 0.6 else 9.0
    s0 = _last_safe_stop_s(ver, speed, mu_hat)
    ego, applied = _on_route(V1, s0, speed)
    v = ver.verify(ego, applied, TargetSet.empty(), mu_hat)
    run = _execute(ver, "stop", ego, applied, TargetSet.empty(), mu_true, mu_hat,
                   v.stop_time_s + 1.5)
    y_stop = LANE_LOW_EDGE - ver.config.stop_line_margin
    assert max(_top_y(x, V1) for _, x, _ in run) <= y_stop
    assert math.hypot(run[-1][1][0], run[-1][1][1]) < 0.05


# --------------------------------------------------------------------------- API


def test_paper1_start_yields_and_actions_are_in_the_action_space():
    ver = FailSafeVerifier.from_env_config(__import__("merge_env.config").config.load_env_config(
        None, version=1))
    ego = np.array([9.3, 0.01, 0.0, 0.3, -15.5, 0.5 * math.pi])
    targets = TargetSet.from_arrays([[-43.0, 7.0, 15.0, 0.0], [-56.0, 7.0, 15.0, 0.0]])
    v = ver.verify(ego, None, targets)
    assert v.stop_safe and not v.clear_safe and v.safe
    assert np.all(np.abs(v.stop_action) <= 1.0) and v.stop_action[0] < 0.0  # braking
    assert np.array_equal(v.action(), v.stop_action)
    # full throttle at the turn with the targets this close: no way out after it
    ego2, applied = _on_route(V1, -2.0, 9.0)
    assert not ver.check_action(ego2, applied, np.array([1.0, 0.0]), targets).safe


def test_bad_inputs_name_the_field():
    ver = FailSafeVerifier(V1)
    ego = np.array([5.0, 0.0, 0.0, 0.0, -5.0, 0.5 * math.pi])
    with pytest.raises(ValueError, match="mu_hat"):
        ver.verify(ego, None, TargetSet.empty(), mu_hat=0.0)
    with pytest.raises(ValueError, match="ego"):
        ver.verify(np.full(6, np.nan), None, TargetSet.empty())
    with pytest.raises(ValueError, match="action"):
        ver.check_action(ego, None, np.array([np.inf, 0.0]), TargetSet.empty())
    with pytest.raises(ValueError, match="covs"):
        TargetSet(np.zeros((1, 4)), np.zeros((2, 4, 4)), np.zeros(1))
    with pytest.raises(ValueError, match="rss_mode"):
        FailSafeConfig(rss_mode="sometimes")
    with pytest.raises(ValueError, match="k_sigma"):
        FailSafeConfig(k_sigma=-1.0)


def test_phantom_target_at_the_sensing_radius_blocks_a_blind_merge():
    """With no target in sight, clear from the stop line is safe against the seen traffic; the
    phantom (the worst target just outside the 35 m sensing radius, at 15 m/s) makes it unsafe:
    a merge from a standstill cannot outrun a target the ego cannot see yet."""
    ego, applied = _on_route(V1, 1.0, 0.0)
    seen = FailSafeVerifier(V1, NO_RSS).verify(ego, applied, TargetSet.empty())
    assert seen.clear_safe and seen.stop_safe
    blind = FailSafeVerifier(V1, NO_RSS, sensing_radius=35.0).verify(ego, applied,
                                                                     TargetSet.empty())
    assert not blind.clear_safe and blind.clear_target == 0 and blind.stop_safe


def test_sensing_range_a_verified_merge_from_the_stop_line_needs():
    """docs/sensing-limit.md: from a standstill at the stop line, clear in front of a 15 m/s
    target (its occupancy, RSS at clear's end, the shield's constants) is verified only when
    the target is beyond about 106 m up road gamma. At the 35 m sensing radius's edge it is
    not, so against non-yielding traffic no policy can verify a merge against a target it
    cannot see yet; with a 110 m radius the phantom no longer blocks it."""
    terminal = FailSafeConfig(rss_mode="terminal")
    ego, applied = _on_route(V1, 0.0, 0.0)
    ver = FailSafeVerifier(V1, terminal)

    def clear(d: float) -> bool:
        target = TargetSet.from_arrays([[float(ego[3]) - d, geo.GAMMA_Y, 15.0, 0.0]])
        return ver.verify(ego, applied, target).clear_safe

    assert not clear(35.0) and not clear(100.0)
    assert clear(110.0)
    for radius, merges in ((35.0, False), (70.0, False), (110.0, True)):
        blind = FailSafeVerifier(V1, terminal, sensing_radius=radius, phantom_speed=15.0)
        assert blind.verify(ego, applied, TargetSet.empty()).clear_safe is merges, radius
