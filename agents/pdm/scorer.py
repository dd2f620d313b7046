"""PDM-Closed's proposal score with this project's metrics (merge_env.scoring,
merge_env.surrogate_safety, merge_env.safety): called, not copied.

Per proposal (a simulated short trajectory, the targets forecast at the same samples):

* multipliers: no collision (``safety.rectangles_overlap`` at any sample; every collision
  counts: paper targets never brake, so merging in front of one is the ego's fault), drivable
  area (``scoring.max_outside_depth`` within ``scoring.DRIVABLE_TOLERANCE_M``), driving
  direction (``scoring.driving_direction_compliance``);
* weighted average (PDM: progress 5, TTC 5, comfort 2): progress along the route, normalised
  by the best progress among the proposals that keep every multiplier (PDM's normalisation);
  TTC within bound (``surrogate_safety.ttc_series`` with nuPlan's selection of relevant
  targets, no TTC under ``scoring.TTC_BOUND_S`` at any sample); comfort
  (``scoring.comfortable_rows``: nuPlan's comfort bounds on the predicted accelerations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from merge_env import safety
from merge_env import scoring as sc
from merge_env import surrogate_safety as ss
from merge_env.traffic import N_TARGET_COLS, T_HEADING, T_VMEAN, T_X, T_Y


@dataclass
class ProposalScores:
    """Every sub-score per proposal (arrays of length P) and the final score."""

    no_collision: np.ndarray
    drivable_area: np.ndarray
    driving_direction: np.ndarray
    progress_m: np.ndarray
    progress: np.ndarray
    ttc: np.ndarray
    comfortable: np.ndarray
    first_collision: np.ndarray  # sample index of the first collision (N + 1: none)
    score: np.ndarray


def forecast_constant_velocity(targets: np.ndarray, n_samples: int, dt: float) -> np.ndarray:
    """Target states (n_samples, n, 7) in ``merge_env.traffic``'s columns at t = k dt, each
    target moving at its sensed velocity with its heading held (rows of ``targets``: x, y,
    vx, vy, heading, ...)."""
    n = targets.shape[0]
    t = np.arange(n_samples)[:, None] * dt
    out = np.zeros((n_samples, n, N_TARGET_COLS))
    out[:, :, T_X] = targets[None, :, 0] + targets[None, :, 2] * t
    out[:, :, T_Y] = targets[None, :, 1] + targets[None, :, 3] * t
    out[:, :, T_HEADING] = targets[None, :, 4]
    out[:, :, T_VMEAN] = np.hypot(targets[:, 2], targets[:, 3])[None, :]
    return out


# nuPlan's relevant-target selection for the TTC term. A literal True would compile ttc_series a
# second time beside the score's (numba specialises a callee on a literal argument).
_RELEVANT_ONLY = np.bool_(True)


@nb.njit(cache=True)
def _hard_terms(states: np.ndarray, route_s: np.ndarray, region: np.ndarray,
                forecast: np.ndarray, e_l: float, e_w: float, t_l: float, t_w: float,
                shoulder: float) -> np.ndarray:
    """Per proposal: [first collision sample, drivable, direction, progress, ttc ok]."""
    n_p, n_s = states.shape[0], states.shape[1]
    n_t = forecast.shape[1]
    out = np.empty((n_p, 5))
    for p in range(n_p):
        first = n_s
        for k in range(n_s):
            for j in range(n_t):
                if safety.rectangles_overlap(
                        states[p, k, 3], states[p, k, 4], states[p, k, 5], e_l, e_w,
                        forecast[k, j, T_X], forecast[k, j, T_Y], forecast[k, j, T_HEADING],
                        t_l, t_w):
                    first = k
                    break
            if first < n_s:
                break
        out[p, 0] = first
        if first < n_s:  # scores 0 whatever the rest: skip the costlier terms
            out[p, 1], out[p, 2], out[p, 4] = 1.0, 1.0, 0.0
            out[p, 3] = route_s[p, n_s - 1] - route_s[p, 0]
            continue
        depth = sc.max_outside_depth(states[p], e_l, e_w, shoulder)
        out[p, 1] = 1.0 if depth <= sc.DRIVABLE_TOLERANCE_M else 0.0
        out[p, 2] = sc.driving_direction_compliance(route_s[p])
        out[p, 3] = route_s[p, n_s - 1] - route_s[p, 0]
        if n_t:
            ttc = ss.ttc_series(states[p], forecast, e_l, e_w, t_l, t_w, sc.TTC_BOUND_S,
                                _RELEVANT_ONLY, region[p])
            out[p, 4] = 1.0 if np.min(ttc) > sc.TTC_BOUND_S else 0.0
        else:
            out[p, 4] = 1.0
    return out


def score_proposals(states: np.ndarray, acc: np.ndarray, route_s: np.ndarray,
                    region: np.ndarray, forecast: np.ndarray, dt: float, ego_half_length: float,
                    ego_half_width: float, cfg) -> ProposalScores:
    """PDM's aggregation of the sub-scores (``cfg``: a ScorerConfig)."""
    hard = _hard_terms(states, route_s, region, forecast, ego_half_length, ego_half_width,
                       cfg.target_half_length + cfg.target_margin,
                       cfg.target_half_width + cfg.target_margin, cfg.shoulder)
    n_s = states.shape[1]
    first = hard[:, 0].astype(np.int64)
    no_col = (first >= n_s).astype(float)
    multipliers = no_col * hard[:, 1] * hard[:, 2]
    raw = hard[:, 3] * multipliers
    best = float(raw.max()) if raw.size else 0.0
    if best > cfg.progress_min:
        progress = np.clip(raw / best, 0.0, 1.0)
    else:
        progress = np.where(multipliers > 0.0, 1.0, 0.0)
    comfortable = sc.comfortable_rows(acc[:, 1:, 0], acc[:, 1:, 1], states[:, :, 5],
                                      dt).astype(float)
    ttc = hard[:, 4]
    weights = cfg.w_progress + cfg.w_ttc + cfg.w_comfort
    average = (cfg.w_progress * progress + cfg.w_ttc * ttc + cfg.w_comfort * comfortable
               ) / weights
    return ProposalScores(no_collision=no_col, drivable_area=hard[:, 1],
                          driving_direction=hard[:, 2], progress_m=hard[:, 3],
                          progress=progress, ttc=ttc, comfortable=comfortable,
                          first_collision=first, score=multipliers * average)
