"""Predicted occupancy of a tracked target: the box ``mean ± k sigma`` of eqs (19)-(21) plus the
track's own estimate covariance (docs/failsafe.md, "Occupancy").

A target ``j`` is given by its estimated state ``m = [x, y, v_x, v_y]`` (world frame), the
4x4 covariance ``P`` of that estimate and its heading (the lane tangent). At a time ``t`` ahead:

* mean position ``p(t) = p + v t`` (eq 19 with the mean velocity W' = v);
* estimate covariance propagated at constant velocity,
  ``P_pp(t) = P_pp + t (P_pv + P_vp) + t^2 P_vv``;
* the paper's process noise, eq (20) with T = 0.1 s (docs/traffic-noise.md): along the lane
  ``sigma_x^2 T t``; across it the same recursion with the env's lane-keeping pull k_lat,
  ``P_{i+1} = (1 - k_lat T)^2 P_i + sigma_y^2 T^2``, i.e. ``sigma_y^2 T^2 (1 - r^{2n}) / (1 - r^2)``
  with ``r = 1 - k_lat T``, ``n = t / T`` (k_lat = 0 gives eq 20 exactly);
* the occupancy is the target's footprint grown by ``k sigma`` on each of its lane axes,
  ``sigma_l^2 = e_l' P(t) e_l + sigma_x^2 T t`` and ``sigma_c^2 = e_c' P(t) e_c + P_c(t)``: the
  smallest box in the lane frame that contains the footprint swept over the ``k sigma``
  ellipse of the position.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

NOISE_STEP = 0.1  # [s] T of eq (20): the hold time of the simulated velocity noise


@nb.njit(cache=True)
def lateral_process_variance(t: float, sigma_y2: float, k_lat: float, noise_dt: float) -> float:
    """Across-lane position variance [m^2] that the velocity noise adds after ``t`` [s]: eq (20)
    with the lane-keeping pull (the module docstring); bounded by its stationary value."""
    if t <= 0.0:
        return 0.0
    n = t / noise_dt
    step = sigma_y2 * noise_dt * noise_dt
    r = 1.0 - k_lat * noise_dt
    if k_lat <= 0.0 or r >= 1.0:
        return step * n
    r2 = r * r
    return step * (1.0 - r2 ** n) / (1.0 - r2)


@nb.njit(cache=True)
def stationary_lateral_variance(sigma_y2: float, k_lat: float, noise_dt: float) -> float:
    """The limit of :func:`lateral_process_variance` as t -> inf (inf without lane keeping)."""
    r = 1.0 - k_lat * noise_dt
    if k_lat <= 0.0 or r >= 1.0:
        return math.inf
    return sigma_y2 * noise_dt * noise_dt / (1.0 - r * r)


@nb.njit(cache=True)
def lane_sigmas(mean: np.ndarray, cov: np.ndarray, heading: float, t: float, sigma_x2: float,
                sigma_y2: float, k_lat: float, noise_dt: float) -> tuple[float, float]:
    """(sigma_l, sigma_c) [m]: the position standard deviations along and across the target's
    lane at time ``t`` ahead (estimate covariance propagated plus process noise)."""
    c, s = math.cos(heading), math.sin(heading)
    # P_pp(t) = P_pp + t (P_pv + P_vp) + t^2 P_vv
    p00 = cov[0, 0] + t * (cov[0, 2] + cov[2, 0]) + t * t * cov[2, 2]
    p01 = cov[0, 1] + t * (cov[0, 3] + cov[2, 1]) + t * t * cov[2, 3]
    p11 = cov[1, 1] + t * (cov[1, 3] + cov[3, 1]) + t * t * cov[3, 3]
    var_l = c * c * p00 + 2.0 * c * s * p01 + s * s * p11
    var_c = s * s * p00 - 2.0 * c * s * p01 + c * c * p11
    var_l += sigma_x2 * noise_dt * max(t, 0.0)
    var_c += lateral_process_variance(t, sigma_y2, k_lat, noise_dt)
    return math.sqrt(max(var_l, 0.0)), math.sqrt(max(var_c, 0.0))


@nb.njit(cache=True)
def speed_sigma(cov: np.ndarray, heading: float) -> float:
    """Standard deviation [m/s] of the estimated speed along the lane (the track's own)."""
    c, s = math.cos(heading), math.sin(heading)
    var = c * c * cov[2, 2] + 2.0 * c * s * cov[2, 3] + s * s * cov[3, 3]
    return math.sqrt(max(var, 0.0))


@nb.njit(cache=True)
def occupancy_box(mean: np.ndarray, cov: np.ndarray, heading: float, t0: float, t1: float,
                  k: float, half_length: float, half_width: float, sigma_x2: float,
                  sigma_y2: float, k_lat: float, noise_dt: float
                  ) -> tuple[float, float, float, float]:
    """The box (centre x, centre y, half length, half width; heading = the target's) that
    contains the target's ``k sigma`` occupancy at every time in [t0, t1] (t1 >= t0 >= 0):
    centred at the mean of the interval's midpoint, grown along and across the lane by the
    mean's travel over half the interval, with the larger of the two ends' sigmas."""
    tm = 0.5 * (t0 + t1)
    half_dt = 0.5 * (t1 - t0)
    c, s = math.cos(heading), math.sin(heading)
    vl = c * mean[2] + s * mean[3]
    vc = -s * mean[2] + c * mean[3]
    sl0, sc0 = lane_sigmas(mean, cov, heading, t0, sigma_x2, sigma_y2, k_lat, noise_dt)
    sl1, sc1 = lane_sigmas(mean, cov, heading, t1, sigma_x2, sigma_y2, k_lat, noise_dt)
    hl = half_length + k * max(sl0, sl1) + abs(vl) * half_dt
    hc = half_width + k * max(sc0, sc1) + abs(vc) * half_dt
    return mean[0] + mean[2] * tm, mean[1] + mean[3] * tm, hl, hc
