"""The occupancy's k, calibrated path-wise against the world's own traffic kernel (issue 32,
item 3, for the non-yielding class; docs/safety-core.md).

The occupancy (:mod:`merge_env.occupancy`) is the target's footprint grown by k sigma on each
lane axis, sigma from the paper's eq (20) with the lane-keeping pull. A target *leaves* it when,
at any 0.1 s sample over the horizon, its deviation from the mean path exceeds k sigma on
either axis. :func:`exit_fraction` counts the targets that ever do, in a Monte Carlo of
``traffic_step`` itself: the paper's behaviour (constant mean speed, nobody yields) with the
world's noise, and on RightTurn-v2 the world's bound on speed changes (mu g). The bar is at most
0.2 % of the targets, along the whole path (not per sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from merge_env.dynamics import G
from merge_env.occupancy import NOISE_STEP, lateral_process_variance
from merge_env.traffic import (
    BEHAVIOUR_PAPER,
    N_TARGET_COLS,
    T_HEADING,
    T_V0,
    T_VMEAN,
    T_WX,
    T_X,
    T_Y,
    traffic_step,
)

EXIT_BAR = 0.002  # at most this share of the targets may ever leave the occupancy
# k for non-yielding targets, path-wise (the module docstring): the least k with at most
# EXIT_BAR exits is 4.20 on v1 and 4.30-4.33 on v2 (20 000 targets, 8 s, two seeds each);
# rounded up so that held-out seeds stay below the bar (v2 dry: 0.105-0.115 % exits).
K_NON_YIELDING = 4.5


def simulate_deviations(n: int, steps: int, speed: float, sigma_x2: float, sigma_y2: float,
                        k_lat: float, speed_rate: float, rng: np.random.Generator,
                        lane_y: float = 7.0) -> tuple[np.ndarray, np.ndarray]:
    """(along, across) [m], each (steps, n): non-yielding targets' deviations from their mean
    path at t = 0.1, 0.2, ... s, simulated with the world's kernel from a perfectly known start
    (``speed_rate`` = math.inf: v0/v1; mu g: v2)."""
    targets = np.zeros((n, N_TARGET_COLS))
    targets[:, T_Y] = lane_y
    targets[:, T_HEADING] = 0.0
    targets[:, T_VMEAN] = targets[:, T_V0] = targets[:, T_WX] = speed
    along = np.empty((steps, n))
    across = np.empty((steps, n))
    idm = np.zeros(6)
    for i in range(steps):
        noise = rng.standard_normal((n, 2))
        traffic_step(targets, noise, NOISE_STEP, math.sqrt(sigma_x2), math.sqrt(sigma_y2),
                     lane_y, k_lat, BEHAVIOUR_PAPER, idm, -1e9, 0.0, 0.0, False, 5.0,
                     speed_rate)
        along[i] = targets[:, T_X] - speed * NOISE_STEP * (i + 1)
        across[i] = targets[:, T_Y] - lane_y
    return along, across


def occupancy_sigmas(steps: int, sigma_x2: float, sigma_y2: float, k_lat: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(sigma_along, sigma_across) [m] of the occupancy at the same samples (the module
    docstring of merge_env.occupancy: eq (20) and its lane-keeping recursion)."""
    t = NOISE_STEP * np.arange(1, steps + 1)
    s_l = np.sqrt(sigma_x2 * NOISE_STEP * t)
    s_c = np.sqrt([lateral_process_variance(float(x), sigma_y2, k_lat, NOISE_STEP) for x in t])
    return s_l, s_c


def exit_fraction(along: np.ndarray, across: np.ndarray, sigma_along: np.ndarray,
                  sigma_across: np.ndarray, k: float) -> float:
    """Share of the targets whose deviation ever exceeds k sigma on either axis."""
    out = (np.abs(along) > k * sigma_along[:, None]) | (np.abs(across)
                                                        > k * sigma_across[:, None])
    return float(out.any(axis=0).mean())


def path_wise_k(along: np.ndarray, across: np.ndarray, sigma_along: np.ndarray,
                sigma_across: np.ndarray, bar: float = EXIT_BAR) -> float:
    """The least k with :func:`exit_fraction` <= ``bar``: the (1 - bar) quantile over targets
    of each one's largest deviation in sigmas along its path."""
    worst = np.maximum(np.abs(along) / sigma_along[:, None],
                       np.abs(across) / sigma_across[:, None]).max(axis=0)
    return float(np.quantile(worst, 1.0 - bar, method="higher"))


@dataclass(frozen=True)
class IdmPaths:
    """:func:`idm_paths`' samples, with the world's own IDM parameters for the band: for each
    target and start, the centre x and mean speed at the start and the centre x at the 0.1 s
    samples after it (n, horizon); ``b_max`` the episodes' braking cap (min(max_decel, mu g)
    with ``targets_within_friction``, else max_decel)."""

    x0: np.ndarray
    v0: np.ndarray
    future: np.ndarray
    a_max: float
    delta: float
    b_max: float


def idm_paths(env_id: str, seeds: range, scenario: str = "random", horizon_steps: int = 80,
              start_every: int = 10) -> IdmPaths:
    """Paths of the world's IDM targets for the reachable-band calibration: episodes of
    ``env_id`` (``scenario``'s IDM stream) in which the ego brakes to a stop on road zeta and
    never enters the lane, so the targets only follow each other; a start every
    ``start_every`` steps with ``horizon_steps`` samples after it."""
    import gymnasium as gym

    env = gym.make(env_id, scenario=scenario)
    brake = np.array([-1.0, 0.0], dtype=np.float32)
    x0s, v0s, futures, mus = [], [], [], set()
    for seed in seeds:
        _, info = env.reset(seed=seed)
        mus.add(info["mu"])
        xs, vs = [], []
        done = False
        while not done:
            states = env.unwrapped.target_states
            xs.append(states[:, T_X])
            vs.append(states[:, T_VMEAN])
            _, _, term, trunc, info = env.step(brake)
            done = term or trunc
        x, v = np.array(xs), np.array(vs)
        for i0 in range(0, x.shape[0] - horizon_steps, start_every):
            x0s.append(x[i0])
            v0s.append(v[i0])
            futures.append(x[i0 + 1:i0 + 1 + horizon_steps].T)
    traffic, within = env.unwrapped.scenario.traffic, env.unwrapped.config.targets_within_friction
    env.close()
    if len(mus) != 1:
        raise ValueError(f"the episodes' friction differs ({sorted(mus)}): one mu per call")
    mu = mus.pop()
    b_max = min(traffic.max_decel, mu * G) if within else traffic.max_decel
    return IdmPaths(np.concatenate(x0s), np.concatenate(v0s), np.concatenate(futures),
                    traffic.idm.a_max, traffic.idm.delta, float(b_max))
