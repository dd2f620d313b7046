"""Targets (SPEC section 3): the simulated noise is the paper's, and so is its prediction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env.traffic import (
    BEHAVIOUR_IDM,
    BEHAVIOUR_PAPER,
    N_TARGET_COLS,
    T_HEADING,
    T_V0,
    T_VMEAN,
    T_WX,
    T_WY,
    T_X,
    T_Y,
    covariance_ellipse,
    predict_gaussian,
    traffic_step,
)

SIGMA_X2, SIGMA_Y2 = 3.0, 0.707  # [m^2/s^2] paper values
DT = 0.1  # [s] one environment step
IDM = np.array([1.5, 3.0, 1.2, 2.0, 4.0, 12.6])


def _targets(n: int, speed: float = 15.0, heading: float = 0.0, x0: float = -50.0) -> np.ndarray:
    targets = np.zeros((n, N_TARGET_COLS))
    targets[:, T_X] = x0
    targets[:, T_Y] = geo.GAMMA_Y
    targets[:, T_HEADING] = heading
    targets[:, T_VMEAN] = targets[:, T_V0] = targets[:, T_WX] = speed
    return targets


def _step(targets: np.ndarray, noise: np.ndarray, k_lat: float = 0.0,
          behaviour: int = BEHAVIOUR_PAPER) -> None:
    traffic_step(targets, noise, DT, math.sqrt(SIGMA_X2), math.sqrt(SIGMA_Y2), geo.GAMMA_Y,
                 k_lat, behaviour, IDM, 0.0, -50.0, 0.0, False, 5.0, math.inf)


def test_empirical_velocity_variance_matches_sigma_squared():
    """Realised velocity (from the position change over one step) minus the mean W' has
    variance sigma_x^2 along the lane and sigma_y^2 across it, zero mean, no correlation."""
    rng = np.random.default_rng(0)
    n_targets, n_steps = 4000, 10
    targets = _targets(n_targets)
    dev_x, dev_y = [], []
    for _ in range(n_steps):
        before = targets[:, [T_X, T_Y]].copy()
        _step(targets, rng.standard_normal((n_targets, 2)))
        velocity = (targets[:, [T_X, T_Y]] - before) / DT
        dev_x.append(velocity[:, 0] - 15.0)
        dev_y.append(velocity[:, 1] - 0.0)
        # The reported realised velocity W is the one that moved the target.
        np.testing.assert_allclose(targets[:, T_WX], velocity[:, 0], rtol=1e-9)
        np.testing.assert_allclose(targets[:, T_WY], velocity[:, 1], rtol=1e-9, atol=1e-9)
    dev_x, dev_y = np.concatenate(dev_x), np.concatenate(dev_y)
    n = dev_x.size
    # Standard error of a Gaussian sample variance: sigma^2 sqrt(2 / (n - 1)); allow 5 of them.
    for dev, var in ((dev_x, SIGMA_X2), (dev_y, SIGMA_Y2)):
        assert np.var(dev, ddof=1) == pytest.approx(var, abs=5 * var * math.sqrt(2 / (n - 1)))
        assert abs(dev.mean()) < 5 * math.sqrt(var / n)
    corr = np.corrcoef(dev_x, dev_y)[0, 1]
    assert abs(corr) < 5 / math.sqrt(n)


def test_velocity_noise_is_white_in_time():
    rng = np.random.default_rng(1)
    targets = _targets(2000)
    draws = []
    for _ in range(20):
        _step(targets, rng.standard_normal((2000, 2)))
        draws.append(targets[:, T_WX] - 15.0)
    draws = np.array(draws)
    lag1 = np.mean(draws[1:] * draws[:-1]) / np.mean(draws * draws)
    assert abs(lag1) < 5 / math.sqrt(draws[1:].size)


def test_zero_noise_paper_targets_keep_lane_and_speed():
    targets = _targets(3, speed=12.0)
    for _ in range(50):
        _step(targets, np.zeros((3, 2)), k_lat=1.0)
    np.testing.assert_allclose(targets[:, T_X], -50.0 + 12.0 * 5.0)
    np.testing.assert_allclose(targets[:, T_Y], geo.GAMMA_Y)
    np.testing.assert_allclose(targets[:, T_VMEAN], 12.0)


def test_lane_keeping_gain_pulls_targets_back_to_the_centre_line():
    targets = _targets(1)
    targets[0, T_Y] = geo.GAMMA_Y + 1.0
    _step(targets, np.zeros((1, 2)), k_lat=1.0)
    assert targets[0, T_WY] == pytest.approx(-1.0)
    assert targets[0, T_Y] == pytest.approx(geo.GAMMA_Y + 1.0 - DT)


@pytest.mark.parametrize("heading", [0.0, 0.6], ids=["road-gamma", "rotated-lane"])
def test_predicted_covariance_matches_monte_carlo(heading):
    """eqs (19)-(21) with T = 0.1 s against 16 steps of the simulated process (k_lat = 0)."""
    rng = np.random.default_rng(2)
    m, n_samples = 20_000, 16
    targets = _targets(m, speed=14.0, heading=heading, x0=-40.0)
    x0, y0 = -40.0, geo.GAMMA_Y
    means, covs = predict_gaussian(x0, y0, heading, 14.0, 0.0, SIGMA_X2, SIGMA_Y2, DT, n_samples)
    assert means.shape == (n_samples + 1, 2) and covs.shape == (n_samples + 1, 2, 2)
    np.testing.assert_array_equal(covs[0], 0.0)
    for i in range(1, n_samples + 1):
        _step(targets, rng.standard_normal((m, 2)))
        pos = targets[:, [T_X, T_Y]]
        mc_mean, mc_cov = pos.mean(axis=0), np.cov(pos.T)
        p = covs[i]
        # Standard errors of the sample mean and covariance of a Gaussian; allow 5 of them.
        se_mean = np.sqrt(np.diag(p) / m)
        se_cov = np.sqrt((np.outer(np.diag(p), np.diag(p)) + p ** 2) / m)
        assert np.all(np.abs(mc_mean - means[i]) <= 5 * se_mean + 1e-9), f"step {i}"
        assert np.all(np.abs(mc_cov - p) <= 5 * se_cov + 1e-12), f"step {i}: {mc_cov} vs {p}"
    # The closed form: P_k = k R Q R^T T^2.
    c, s = math.cos(heading), math.sin(heading)
    r = np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(covs[n_samples],
                               n_samples * DT ** 2 * r @ np.diag([SIGMA_X2, SIGMA_Y2]) @ r.T,
                               rtol=1e-12)
    np.testing.assert_allclose(means[n_samples], [x0 + 14.0 * c * 1.6, y0 + 14.0 * s * 1.6])


def test_env_targets_realise_the_paper_noise(make_env):
    """The env's targets (seeded from reset) move with the paper's longitudinal variance."""
    env = make_env("paper-1")
    env.reset(seed=0)
    xs, vs = [env.unwrapped.target_states[:, T_X]], []
    for _ in range(150):  # the braking ego waits on road zeta: no episode end
        *_, terminated, truncated, _ = env.step(np.array([-1.0, 0.0], dtype=np.float32))
        assert not (terminated or truncated)
        targets = env.unwrapped.target_states
        xs.append(targets[:, T_X])
        vs.append(targets[:, T_WX])
    dev = (np.diff(np.array(xs), axis=0) / DT - 15.0).ravel()
    n = dev.size
    assert np.var(dev, ddof=1) == pytest.approx(SIGMA_X2,
                                                abs=5 * SIGMA_X2 * math.sqrt(2 / (n - 1)))
    np.testing.assert_allclose(np.array(vs).ravel() - 15.0, dev, atol=1e-9)


def test_idm_targets_brake_behind_a_slow_leader():
    targets = _targets(2, speed=15.0)
    targets[0, T_X] = 0.0  # leader
    targets[1, T_X] = -12.0  # follower, 7 m gap bumper to bumper
    targets[0, T_VMEAN] = 2.0
    for _ in range(5):
        _step(targets, np.zeros((2, 2)), behaviour=BEHAVIOUR_IDM)
    assert targets[1, T_VMEAN] < 15.0 - 5 * DT * 1.5, "the follower must brake"
    assert targets[0, T_VMEAN] > 2.0, "the free leader accelerates towards v0"
    assert targets[1, T_X] < targets[0, T_X]


def test_covariance_ellipse_axes_and_orientation():
    angle = 0.4
    r = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    cov = r @ np.diag([4.0, 0.25]) @ r.T
    major, minor, theta = covariance_ellipse(cov)
    assert major == pytest.approx(6.0) and minor == pytest.approx(1.5)
    assert math.tan(theta) == pytest.approx(math.tan(angle))
    assert covariance_ellipse(np.zeros((2, 2)))[:2] == (0.0, 0.0)
