"""The occupancy's k, calibrated path-wise against the world's own traffic kernel (issue 32,
item 3, for the non-yielding class; docs/safety-core.md).

The occupancy (:mod:`merge_env.safety.occupancy`) is the target's footprint grown by k sigma on each
lane axis, sigma from the paper's eq (20) with the lane-keeping pull. A target *leaves* it when,
at any 0.1 s sample over the horizon, its deviation from the mean path exceeds k sigma on
either axis. :func:`exit_fraction` counts the targets that ever do, in a Monte Carlo of
``traffic_step`` itself: the paper's behaviour (constant mean speed, nobody yields) with the
world's noise, and on RightTurn-v2 the world's bound on speed changes (mu g). The bar is at most
0.2 % of the targets, along the whole path (not per sample).

:func:`occupancy_exits` checks the verifier's whole occupancy (both behaviour classes, the
tracker's estimates, the free-target test) against the world's own episodes.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env.safety import occupancy as occ
from merge_env.safety.occupancy import NOISE_STEP, lateral_process_variance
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
    docstring of merge_env.safety.occupancy: eq (20) and its lane-keeping recursion)."""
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


@nb.njit(cache=True)
def _leaves(mean: np.ndarray, cov: np.ndarray, heading: float, rear: np.ndarray,
            front: np.ndarray, path: np.ndarray, k: float, sigma_x2: float, sigma_y2: float,
            k_lat: float) -> bool:
    """Whether the true centres ``path`` (H, 2), at t = 0.1, 0.2, ... s, ever leave the
    occupancy's centre box (the footprint taken off) of one target."""
    c, s = math.cos(heading), math.sin(heading)
    table_r, table_f = rear.reshape(1, -1), front.reshape(1, -1)
    for h in range(path.shape[0]):
        t = (h + 1) * NOISE_STEP
        cx, cy, hl, hc = occ.occupancy_interval(
            mean, cov, heading, occ.edge_at(table_r, 0, t, NOISE_STEP, False),
            occ.edge_at(table_f, 0, t, NOISE_STEP, True), t, t, k, 0.0, 0.0, sigma_x2,
            sigma_y2, k_lat, NOISE_STEP)
        dx, dy = path[h, 0] - cx, path[h, 1] - cy
        if abs(c * dx + s * dy) > hl or abs(-s * dx + c * dy) > hc:
            return True
    return False


def occupancy_exits(env_id: str, seeds: range, scenario: str = "random",
                    behaviour: str | None = None, horizon_steps: int = 80,
                    start_every: int = 10) -> tuple[int, int]:
    """(targets that ever leave their occupancy, targets checked): the verifier's occupancy
    (merge_env.safety.occupancy at the verifier's calibrated k, each behaviour class's edges,
    the free-target test) built from the Kalman tracker's estimates, against the world's own
    targets. Episodes of ``env_id`` on ``scenario`` (its traffic's ``behaviour`` replaced if
    given) in which the ego brakes to a stop on road zeta and never enters the lane, so nobody
    reacts to it; every ``start_every`` steps each track is checked at the ``horizon_steps``
    0.1 s samples that follow: its true centre must lie in the occupancy's centre box (the
    target's footprint taken off) at every one of them, along the whole path."""
    import dataclasses

    import gymnasium as gym

    from merge_env.config import load_scenario
    from merge_env.perception import TargetTracker, TrackerConfig
    from merge_env.safety import rollouts as ro
    from merge_env.safety.verifier import FailSafeVerifier

    sc = load_scenario(scenario)
    if behaviour is not None:
        sc = dataclasses.replace(sc, traffic=dataclasses.replace(sc.traffic,
                                                                 behaviour=behaviour))
    env = gym.make(env_id, scenario=sc)
    base = env.unwrapped
    brake = np.array([-1.0, 0.0], dtype=np.float32)
    exits = checked = 0
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        ver = FailSafeVerifier.from_env_config(base.config, base.scenario.traffic,
                                               mu=float(info["mu"]))
        sp = ver.params
        tracker = TargetTracker(TrackerConfig.from_env(base.config, base.scenario.traffic))
        starts, truth = [], []
        done, i = False, 0
        while not done:
            tracker.update(obs)
            states = base.target_states
            truth.append(states[:, [T_X, T_Y]].copy())
            if i % start_every == 0 and tracker.tracks:
                tset = tracker.target_set()
                # each track's world target: the nearest true centre now
                ids = [int(np.argmin(np.hypot(states[:, T_X] - m[0], states[:, T_Y] - m[1])))
                       for m in tset.means]
                starts.append((i, tset, ids, base.ego_state.copy()))
            obs, _, term, trunc, info = env.step(brake)
            done = term or trunc
            i += 1
        n_steps = len(truth)
        for i0, tset, ids, ego in starts:
            if i0 + horizon_steps >= n_steps:
                continue
            rear, front, _, _ = ro.tables(ego, tset.means, tset.covs, tset.headings,
                                          horizon_steps * NOISE_STEP, sp)
            for j, w in enumerate(ids):
                path = np.array([truth[i0 + h][w] for h in range(1, horizon_steps + 1)])
                exits += int(_leaves(tset.means[j], tset.covs[j], float(tset.headings[j]),
                                     rear[j], front[j], path, sp["k"], sp["sx2"], sp["sy2"],
                                     sp["klat"]))
                checked += 1
    env.close()
    return exits, checked
