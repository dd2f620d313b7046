"""The MPC cost's continuity options (docs/mpc-solver.md "Continuity"): the rounded corner of
the directional braking space (on by default), and the tracked curvature's easement at C1 and
C2 and v_cap's blended rise at C2 (options, off by default). With them, values are continuous
across the region boundaries, the derivatives the solver uses match finite differences inside
the blends, and a zero width restores the printed form exactly."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from merge_agents.mpc import MPCPolicy, load_mpc_config
from merge_agents.mpc.cost import (
    N_RESIDUALS,
    _braking_space_and_slope,
    _smooth_max0,
    tracking_residuals,
)
from merge_env import geometry as geo
from merge_env import safety


@pytest.fixture(params=[0.0, 1.5])
def policy(request: pytest.FixtureRequest) -> MPCPolicy:
    """The MPC with the curvature easement (2 m), and with v_cap's rise at C2 blended over
    1.5 m too."""
    return MPCPolicy(None, dataclasses.replace(load_mpc_config(), curvature_blend=2.0,
                                               exit_cap_blend=request.param))


def _residuals(s: np.ndarray, cp: np.void) -> tuple[np.ndarray, np.ndarray]:
    r, dr = np.empty(N_RESIDUALS), np.empty((N_RESIDUALS, 6))
    tracking_residuals(np.asarray(s, dtype=float), cp, r, dr)
    return r, dr


# Sample states along the centre line through both region boundaries: (v_l, v_c, omega,
# x, y, psi). Road zeta is x = 0 up to C1 = (0, 0); road gamma is y = 7 from C2 = (9, 7).
NEAR_C1 = [[5.0, 0.1, -0.5, 0.2, y, 1.5] for y in (-0.9, -0.4, -0.05, 0.05, 0.4, 0.9)]
NEAR_C2 = [[6.0, 0.1, -0.3, x, 6.9, 0.1] for x in (8.2, 8.7, 8.95, 9.05, 9.4, 10.4)]


@pytest.mark.parametrize("s", NEAR_C1 + NEAR_C2)
def test_tracking_residuals_match_finite_differences_in_the_blends(policy: MPCPolicy,
                                                                   s: list[float]) -> None:
    cp = policy.cost_params.record()[0]
    _, dr = _residuals(s, cp)
    for q in range(6):
        e = np.zeros(6)
        e[q] = 1e-6
        rp, _ = _residuals(np.add(s, e), cp)
        rm, _ = _residuals(np.subtract(s, e), cp)
        np.testing.assert_allclose(dr[:, q], (rp - rm) / 2e-6, rtol=1e-5, atol=2e-5)


def test_residuals_are_continuous_across_c1_and_c2(policy: MPCPolicy) -> None:
    """The printed k_c steps by 0.18 1/m at C1: sqrt(w4) times that is a jump of 1.8 in r_1.
    With the easement, a 2 mm step across either boundary moves every residual by < 0.01."""
    cp = policy.cost_params.record()[0]
    for lo, hi in (([5.0, 0.1, -0.5, 0.2, -0.001, 1.5], [5.0, 0.1, -0.5, 0.2, 0.001, 1.5]),
                   ([6.0, 0.1, -0.3, 8.999, 6.9, 0.1], [6.0, 0.1, -0.3, 9.001, 6.9, 0.1])):
        assert geo.region_of(lo[3], lo[4]) != geo.region_of(hi[3], hi[4])
        r_lo, _ = _residuals(lo, cp)
        r_hi, _ = _residuals(hi, cp)
        # the speed residual jumps at C2 (printed v_cap) unless its rise is blended too
        rows = [0, 1, 3, 4] if policy.config.exit_cap_blend == 0.0 else list(range(5))
        assert np.max(np.abs(r_lo - r_hi)[rows]) < 0.01


def test_zero_blend_is_the_printed_step() -> None:
    printed = MPCPolicy(None, load_mpc_config())  # the default: the printed k_c
    assert printed.config.curvature_blend == 0.0
    before, _ = _residuals([5.0, 0.1, -0.5, 0.2, -0.001, 1.5], printed.cost_params.record()[0])
    after, _ = _residuals([5.0, 0.1, -0.5, 0.2, 0.001, 1.5], printed.cost_params.record()[0])
    jump = math.sqrt(printed.config.w_curv) * abs(geo.arc_curvature(0.0))
    assert abs(after[1] - before[1]) == pytest.approx(jump, rel=0.02)


def test_smooth_max_is_c1_and_within_an_eighth_of_the_width() -> None:
    width = 1.0
    xs = np.linspace(-2.0, 2.0, 4001)
    vals = np.array([_smooth_max0(x, width)[0] for x in xs])
    slopes = np.array([_smooth_max0(x, width)[1] for x in xs])
    exact = np.maximum(xs, 0.0)
    assert np.all(vals >= exact) and np.max(vals - exact) == pytest.approx(width / 8)
    assert np.max(np.abs(np.diff(slopes))) < 2e-3  # no jump in the slope
    np.testing.assert_allclose(np.gradient(vals, xs)[1:-1], slopes[1:-1], atol=1e-3)
    assert _smooth_max0(0.3, 0.0) == (0.3, 1.0) and _smooth_max0(-0.3, 0.0) == (0.0, 0.0)


@pytest.mark.parametrize("ego_follows", [True, False])
def test_rounded_braking_space_and_its_slope(ego_follows: bool) -> None:
    """The directional d_bl at matched speeds (the corner) and away from it: never below the
    printed RSS distance, at most width / 8 above, and the slope is its derivative."""
    cp = MPCPolicy(None).cost_params
    t_r, a_e, a_t = cp.reaction_time, cp.ego_max_decel, cp.target_max_decel
    width = cp.braking_corner_width
    assert width > 0.0
    for v_ego in (5.0, 9.9, 10.0, 10.1, 14.0):
        v_t = 10.0
        args = (v_ego, v_t, t_r, a_e, a_t) if ego_follows else (v_t, v_ego, t_r, a_t, a_e)
        value, slope = _braking_space_and_slope(*args, ego_follows, width)
        printed = safety.follower_braking_space(*args)
        assert printed <= value <= printed + width / 8 + 1e-12
        h = 1e-6
        up = (v_ego + h, v_t, t_r, a_e, a_t) if ego_follows else (v_t, v_ego + h, t_r, a_t, a_e)
        dn = (v_ego - h, v_t, t_r, a_e, a_t) if ego_follows else (v_t, v_ego - h, t_r, a_t, a_e)
        fd = (_braking_space_and_slope(*up, ego_follows, width)[0]
              - _braking_space_and_slope(*dn, ego_follows, width)[0]) / (2 * h)
        assert slope == pytest.approx(fd, rel=1e-6, abs=1e-6)
