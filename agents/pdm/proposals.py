"""The proposal set: gap choice x speed fraction x lateral offset (docs/pdm.md).

PDM-Closed's proposals are IDM policies (target speeds at fractions of the speed limit) on the
centre line and on offset copies of it. At this intersection the decisive choice is *which gap*
the ego takes, so every IDM policy is also given a virtual leader
(:func:`merge_agents.pdm.simulate.leader`): the stop line (yield to every sensed target), the
stop line until target k has cleared the crossing and then target k itself (merge behind
target k), or no virtual leader (go now, ahead of every sensed target; free road behind the
last one).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from merge_agents.pdm.config import PDMConfig
from merge_agents.pdm.simulate import MODE_FREE, MODE_YIELD, N_TG, REST_SPEED, TG_CLEAR
from merge_env import geometry as geo
from merge_env.observation import N_TARGET, TARGET_INDEX, TARGETS_START
from merge_env.safety.route import target_in_gamma_lane

_PRESENT, _X, _Y, _VX, _VY, _HEAD = (TARGET_INDEX[k]
                                     for k in ("present", "x", "y", "vx", "vy", "heading"))


@dataclass(frozen=True)
class ProposalSet:
    """P proposals as parallel arrays, yield first (ties go to the cautious end)."""

    offsets: np.ndarray  # [m] lateral offset of the tracked line (left +)
    v0s: np.ndarray  # [m/s] IDM desired speed on a free road (fraction x speed limit)
    fractions: np.ndarray  # the speed fraction of each proposal
    modes: np.ndarray  # gap mode: MODE_YIELD, MODE_FREE, or k >= 0 (merge behind target k)
    twins: np.ndarray  # the yield proposal a "merge behind k" equals until k clears (or -1)
    siblings: np.ndarray  # the same gap and offset at the next lower speed fraction (or -1)

    def __len__(self) -> int:
        return int(self.offsets.shape[0])


def sensed_targets(obs: np.ndarray) -> np.ndarray:
    """The observation's present target slots as rows [x, y, vx, vy, heading] (n, 5)."""
    n_slots = (obs.size - TARGETS_START) // N_TARGET
    rows = []
    for k in range(n_slots):
        b = TARGETS_START + N_TARGET * k
        if obs[b + _PRESENT] > 0.5:
            rows.append([obs[b + _X], obs[b + _Y], obs[b + _VX], obs[b + _VY], obs[b + _HEAD]])
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def target_table(forecast_rows: np.ndarray, cfg: PDMConfig) -> tuple[np.ndarray, int]:
    """The simulation's target rows (n, N_TG), the conflicting targets first in the order they
    reach the crossing, and how many conflict. A target conflicts while it is in road gamma's
    lane and its rear has not passed ``clear_x``; its clear time is when it will have, at its
    sensed speed (inf if it is not moving towards it)."""
    g, half = cfg.gaps, cfg.scorer.target_half_length
    n = forecast_rows.shape[0]
    table = np.zeros((n, N_TG))
    table[:, :5] = forecast_rows
    rear = forecast_rows[:, 0] - half
    in_lane = np.array([target_in_gamma_lane(float(r[1]), float(r[4])) for r in forecast_rows],
                       dtype=bool).reshape(n)
    conflict = in_lane & (rear <= g.clear_x)
    vx = forecast_rows[:, 2]
    with np.errstate(divide="ignore"):
        clear = np.where(vx > 0.1, (g.clear_x - rear) / np.maximum(vx, 0.1), math.inf)
    table[:, TG_CLEAR] = np.where(conflict, clear, 0.0)
    # Conflicting targets first, nearest the crossing (largest x) first; then the others.
    order = np.lexsort((-forecast_rows[:, 0], ~conflict))
    return table[order], int(np.count_nonzero(conflict))


def committed(s_ego: float, speed: float, cfg: PDMConfig, accel: float = 0.0) -> bool:
    """Whether the ego is past every point where it may still wait: its centre beyond the
    stop line's overrun zone at more than ``hold_speed`` (it cannot stop there any more),
    beyond the zone's end plus ``hold_limit`` at any speed (its front in road gamma's lane),
    or driving off (``accel`` [m/s^2], the last command, > 0, faster than REST_SPEED) where a
    stop at the IDM's comfortable b would end more than ``abort_extra`` past the zone.

    The last: giving up a go there leaves the front at road gamma's lane edge. Before it,
    every go the ego started past the zone and gave up (a target coming into range, a TTC)
    stopped it a few decimetres further, until it stood with its front at the lane edge and
    a target's lateral wander grazed it (docs/pdm.md, fourth pass)."""
    g = cfg.gaps
    end = g.stop_s + g.stop_overrun
    stop_at = s_ego + speed * speed / (2.0 * cfg.idm.decel_comfort)
    return (s_ego > end + g.hold_limit or (s_ego > end and speed > g.hold_speed)
            or (s_ego > end and stop_at > end + g.abort_extra and speed > REST_SPEED
                and accel > 0.0))


def rest_point(s_ego: float, cfg: PDMConfig) -> float:
    """Where a yield stops the ego's centre: the stop line, or where the ego already is once
    past it (it stopped, or is stopping, in the overrun zone; at most ``hold_extra`` beyond).
    ``hold_limit`` > ``hold_extra``: an ego that a late yield stops a little beyond the rest
    point keeps its yield (the first pass committed it there, and it drove into the target)."""
    g = cfg.gaps
    return min(max(g.stop_s, s_ego), g.stop_s + g.stop_overrun + g.hold_extra)


def gap_modes(table: np.ndarray, n_conflict: int, s_ego: float, cfg: PDMConfig,
              speed: float = math.inf, accel: float = 0.0) -> list[int]:
    """The gap choices worth simulating: yield, merge behind each of the first ``max_gaps``
    conflicting targets that clears within the horizon (one that does not is the yield within
    it), and go now. Once the ego is committed (:func:`committed`; ``speed`` = inf: by its
    position alone) the line is behind it and every choice is the same: only go."""
    g = cfg.gaps
    if committed(s_ego, speed, cfg, accel):
        return [MODE_FREE]
    modes = [MODE_YIELD]
    for k in range(min(n_conflict, g.max_gaps)):
        if table[k, TG_CLEAR] < cfg.horizon:
            modes.append(k)
    modes.append(MODE_FREE)
    return modes


def build_proposals(modes: list[int], speed_limit: float, cfg: PDMConfig,
                    fractions: tuple[float, ...] | None = None) -> ProposalSet:
    """Every gap mode x speed fraction x lateral offset (``fractions``: instead of the
    configured ones). The sets are cached by their inputs: a planning step meets the same few
    mode lists again and again (their arrays are read, never written, by the simulation)."""
    fr = tuple(float(f) for f in (cfg.idm.speed_fractions if fractions is None else fractions))
    return _proposal_set(tuple(int(m) for m in modes), float(speed_limit), fr,
                         tuple(float(o) for o in cfg.lateral_offsets))


@functools.lru_cache(maxsize=256)
def _proposal_set(modes: tuple[int, ...], speed_limit: float, fractions: tuple[float, ...],
                  offsets: tuple[float, ...]) -> ProposalSet:
    fr = np.asarray(fractions, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.float64)
    m = np.asarray(modes, dtype=np.int64)
    mm, ff, oo = np.meshgrid(m, fr, off, indexing="ij")
    modes_flat = mm.ravel().copy()
    inner = np.arange(modes_flat.size) % (fr.size * off.size)
    has_yield = bool(m.size) and m[0] == MODE_YIELD
    twins = np.where((modes_flat >= 0) & has_yield, inner, -1).astype(np.int64)
    index = np.arange(modes_flat.size)
    siblings = np.where(inner >= off.size, index - off.size, -1).astype(np.int64)
    return ProposalSet(offsets=oo.ravel().copy(), v0s=(ff * speed_limit).ravel().copy(),
                       fractions=ff.ravel().copy(), modes=modes_flat, twins=twins,
                       siblings=siblings)


def speed_preview(speed_limit: float, comfort_accel: float, decel: float, s_goal: float,
                  ds: float = 0.25, line: tuple[float, float, float, float] | None = None
                  ) -> np.ndarray:
    """The desired-speed cap along the route: v_cap of eq (17) (the turn's comfortable speed,
    the limit on the straights), previewed backwards at ``decel`` so that the cap of the turn
    is reached braking gently: v(s) = min over s' >= s of sqrt(v_cap(s')^2 + 2 decel (s' - s)).
    Returned as the (2, n) table of :func:`merge_agents.pdm.simulate.preview_speed`.

    ``line = (stop_s, overrun, speed, decel)`` adds the approach cap of the uncommitted ego:
    at most ``speed`` from the stop line to ``overrun`` past it, previewed at ``decel`` before
    it, so that a target appearing at the edge of the sensing radius can still be yielded to
    at a comfortable deceleration (docs/pdm.md, "Approach")."""
    s = np.arange(-120.0, s_goal + 60.0, ds)
    cap = np.empty_like(s)
    for i, si in enumerate(s):
        region = geo.REGION_TURN if 0.0 < si < geo.ARC_LENGTH else geo.REGION_APPROACH
        cap[i] = geo.v_cap(geo.curvature_at_s(si), region, comfort_accel, speed_limit)
    v = cap.copy()
    for i in range(s.size - 2, -1, -1):
        v[i] = min(cap[i], math.sqrt(v[i + 1] ** 2 + 2.0 * decel * ds))
    if line is not None:
        stop_s, overrun, speed, line_decel = line
        before = np.sqrt(speed ** 2 + 2.0 * line_decel * np.maximum(stop_s - s, 0.0))
        v = np.where(s <= stop_s + overrun, np.minimum(v, before), v)
    table = np.zeros((2, s.size))
    table[0, 0], table[0, 1] = s[0], ds
    table[1] = v
    return table
