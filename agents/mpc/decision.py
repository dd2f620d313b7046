"""The MPC's explicit gap decision (docs/model.md §9, docs/mpc-design.md "Decision layer").

The gaps on road gamma are enumerated in the order the targets reach the conflict zone: gap 0
is before the first target, gap ``g`` between targets ``g`` and ``g + 1``, gap ``n`` after the
last sensed one. Each gap is ranked by a reachability test on point-mass speed profiles along
the route (the forward-backward passes of ``merge_env.speed_profile``, the pure part of
``merge_env.speed_profile``):

* the ego's *fastest* admissible arrival (drive ``accel_max``, the turn's v_cap at
  ``comfort_accel``) fixes how far ahead of the gap's follower it can be;
* its *slowest* arrival is unbounded while *stop* is feasible (it can wait), so the gap's
  leader only delays the entry: the ego enters the conflict zone when the leader's rear
  (mean - k sigma) has passed the ego's footprint at the stop line, then at most at
  ``delayed_entry_speed``.

A gap's *slack* [m] is the smallest bumper gap to its follower (mean + k sigma) over the
merge, minus ``min_follower_gap``; reachable gaps have slack >= 0 (gap ``n``: always, unless
committed). The choice is the earliest reachable gap, with hysteresis (keep the current one
while its slack >= -``keep_margin``; move to an earlier one only with slack >=
``switch_margin``), locked once the ego is committed (the caller says when: the last point
from which *stop* is feasible has been passed).

Pure and cheap: numpy on a fixed route grid plus one numba profile pass per gap. The ranking
is the planner's preference, not a safety claim: what the ego may do is decided by the safety
core's verifier (merge_env.safety), which gates every action the MPC applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from merge_env import geometry as geo
from merge_env.safety.occupancy import NOISE_STEP
from merge_env.safety.route import fully_in_lane_s, route_point, target_in_gamma_lane
from merge_env.speed_profile import profile_passes, speed_caps
from merge_env.validation import finite

ROUTE_START = -80.0  # [m] route grid: far enough up road zeta for every start state
ROUTE_END = geo.ARC_LENGTH + 120.0  # [m] and along road gamma after C2
GRID_DS = 0.25  # [m] profile resolution (arrival times within a few ms)


@dataclass(frozen=True)
class DecisionConfig:
    """Constants of the reachability test and the hysteresis (docs/mpc-design.md)."""

    k_sigma: float = 3.0  # target occupancy along the lane: mean +- k sigma (the verifier's)
    comfort_accel: float = 3.0  # [m/s^2] alpha of v_cap in the turn (eq 17)
    accel_max: float | None = None  # [m/s^2] fastest profile's drive; None: 2 F_max / m
    decel_max: float = 6.0  # [m/s^2] fastest profile's braking for the turn's caps
    comfort_lon_accel: float = 2.4  # [m/s^2] nuPlan's bound: a gap is *comfortable* if
    comfort_lon_decel: float = 4.05  # reachable within these (the cost's comfort box then on)
    delayed_entry_speed: float = 3.0  # [m/s] entry speed behind a leader that delays the ego
    leader_gap: float = 1.0  # [m] leader's rear ahead of the ego's footprint at the stop line
    min_follower_gap: float = 2.0  # [m] bumper gap to the follower a gap must keep
    keep_margin: float = 1.0  # [m] keep the chosen gap while slack >= -keep_margin
    switch_margin: float = 2.0  # [m] move to an earlier gap only with slack >= this
    merge_horizon: float = 6.0  # [s] follower gap checked this long after the ego's entry

    def __post_init__(self) -> None:
        finite("decision.k_sigma", self.k_sigma, 0.0, 10.0)
        finite("decision.comfort_accel", self.comfort_accel, 0.0, 20.0, lo_open=True)
        if self.accel_max is not None:
            finite("decision.accel_max", self.accel_max, 0.0, 20.0, lo_open=True)
        finite("decision.decel_max", self.decel_max, 0.0, 20.0, lo_open=True)
        finite("decision.comfort_lon_accel", self.comfort_lon_accel, 0.0, 20.0, lo_open=True)
        finite("decision.comfort_lon_decel", self.comfort_lon_decel, 0.0, 20.0, lo_open=True)
        finite("decision.delayed_entry_speed", self.delayed_entry_speed, 0.0, 15.0,
               lo_open=True)
        finite("decision.leader_gap", self.leader_gap, 0.0, 50.0)
        finite("decision.min_follower_gap", self.min_follower_gap, -10.0, 100.0)
        finite("decision.keep_margin", self.keep_margin, 0.0, 50.0)
        finite("decision.switch_margin", self.switch_margin, 0.0, 50.0)
        finite("decision.merge_horizon", self.merge_horizon, 0.5, 30.0)


@dataclass(frozen=True)
class GapRank:
    """One gap of the ranking: between ``leader`` and ``follower`` (track ids; None = no such
    target), its slack [m] (inf: no follower) and whether it is reachable / comfortably so."""

    index: int
    leader: int | None
    follower: int | None
    slack_m: float
    reachable: bool
    comfortable: bool
    entry_time_s: float  # [s] the ego's entry into the conflict zone in the test
    leader_clear: bool = True  # the leader's rear (mean - k sigma) has passed the ego's
    # footprint at the stop line: nothing left to yield to before entering this gap

    def as_dict(self) -> dict:
        return {"index": self.index, "leader": self.leader, "follower": self.follower,
                "slack_m": self.slack_m, "reachable": self.reachable,
                "comfortable": self.comfortable, "entry_time_s": self.entry_time_s,
                "leader_clear": self.leader_clear}


@dataclass
class Decision:
    """The decision of one step (what the MPC optimises inside, and why)."""

    gap: GapRank | None  # the chosen gap (None: no targets sensed, nothing to decide)
    ranking: list[GapRank] = field(default_factory=list)
    committed: bool = False
    locked: bool = False  # the choice was kept because the ego is committed
    switched: bool = False  # the choice changed at this step

    @property
    def yield_all(self) -> bool:
        """No sensed target will be behind the ego (the paper's symmetric region applies)."""
        return self.gap is None or self.gap.follower is None


def _route_grid() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.arange(ROUTE_START, ROUTE_END + 0.5 * GRID_DS, GRID_DS)
    kappa = np.array([abs(geo.curvature_at_s(float(v))) for v in s])
    x = np.array([route_point(float(v))[0] for v in s])
    return s, kappa, x


class GapDecision:
    """Gap enumeration, ranking and choice with hysteresis and lock (module doc).

    ``update`` once per control step with the ego's route coordinate and speed, the tracked
    targets (ids, means [x, y, vx, vy], covariances, headings) and whether the ego is
    committed; ``reset`` at every episode start."""

    def __init__(self, config: DecisionConfig | None = None, *, speed_limit: float = 15.0,
                 ego_half_length: float = 2.5, ego_half_width: float = 1.0,
                 target_half_length: float = 2.5, sigma_x2: float = 3.0,
                 stop_line_s: float = 1.19, drive_accel: float = 7.2) -> None:
        self.config = config or DecisionConfig()
        finite("speed_limit", speed_limit, 0.0, 40.0, lo_open=True)
        self.speed_limit = speed_limit
        self.ego_l, self.ego_w = ego_half_length, ego_half_width
        self.target_l = target_half_length
        self.sigma_x2 = sigma_x2
        self.s_line = float(stop_line_s)
        self.s_in = float(fully_in_lane_s(ego_half_length, ego_half_width))
        self.accel = self.config.accel_max or drive_accel
        self._s, kappa, self._x = _route_grid()
        self._cap = speed_caps(kappa, self.config.comfort_accel, speed_limit)
        self._h = np.diff(self._s)
        # The ego footprint's largest x at the stop line (heading there from the route).
        px, _, th = route_point(self.s_line)
        self.x_line_front = px + abs(math.cos(th)) * ego_half_length + abs(math.sin(th)) * \
            ego_half_width
        self.i_line = int(np.searchsorted(self._s, self.s_line))
        self.i_in = int(np.searchsorted(self._s, self.s_in))
        self._memo: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.reset()

    def reset(self) -> None:
        self.choice_follower: int | None | str = "none"  # "none": nothing chosen yet
        self.choice_leader: int | None = None
        self.last: Decision | None = None

    # ------------------------------------------------------------------ profiles

    def _profile(self, i0: int, v0: float, accel: float, decel: float
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(speed, time) on the grid from sample i0 at v0: the pointwise-fastest profile.
        Every gap of one ranking starts from the same state, so the profiles are memoised for
        the ranking (:meth:`rank` clears the memo)."""
        key = (i0, v0, accel, decel)
        hit = self._memo.get(key)
        if hit is None:
            hit = self._memo[key] = self._compute_profile(i0, v0, accel, decel)
        return hit

    def _compute_profile(self, i0: int, v0: float, accel: float, decel: float
                         ) -> tuple[np.ndarray, np.ndarray]:
        cap = self._cap[i0:]
        v = profile_passes(cap, self._h[i0:], min(v0, cap[0]) if v0 > cap[0] else v0, accel,
                           decel)
        mean = np.maximum(0.5 * (v[1:] + v[:-1]), 1e-3)
        t = np.concatenate([[0.0], np.cumsum(self._h[i0:] / mean)])
        return v, t

    def _sigma(self, var0: float, var_v: float, t: np.ndarray) -> np.ndarray:
        """Along-lane std of a target's position after t (KF covariance, eq 20 growth)."""
        return np.sqrt(np.maximum(var0 + var_v * t * t + self.sigma_x2 * NOISE_STEP * t, 0.0))

    def _follower_slack(self, x_ego: np.ndarray, t: np.ndarray, tgt: tuple) -> float:
        """Smallest bumper gap [m] ahead of a follower (mean + k sigma) over the samples, minus
        min_follower_gap."""
        _, x, v, var0, var_v = tgt
        k = self.config.k_sigma
        front = x + v * t + k * self._sigma(var0, var_v, t) + self.target_l
        return float(np.min(x_ego - self.ego_l - front)) - self.config.min_follower_gap

    def _test(self, s0: float, v0: float, leader: tuple | None, follower: tuple | None,
              accel: float, decel: float) -> tuple[float, float]:
        """(slack [m], entry time [s]) of one gap for profiles with this drive / braking."""
        cfg = self.config
        i0 = int(np.clip(np.searchsorted(self._s, s0), 0, self._s.size - 2))
        v, t = self._profile(i0, v0, accel, decel)
        i_line = max(self.i_line - i0, 0)
        t_entry = float(t[i_line])
        if leader is not None and s0 < self.s_line:
            _, x, vl, var0, var_v = leader
            # Time the leader's rear (mean - k sigma) passes the footprint at the stop line.
            need = self.x_line_front + cfg.leader_gap + self.target_l
            sig = math.sqrt(max(var0, 0.0))
            t_lead = max((need - x + cfg.k_sigma * sig) / max(vl, 0.5), 0.0)
            for _ in range(3):  # the sigma grows with the time: fixed-point iterations
                sig = float(self._sigma(var0, var_v, np.array([t_lead]))[0])
                t_lead = max((need - x + cfg.k_sigma * sig) / max(vl, 0.5), 0.0)
            if t_lead > t_entry:  # delayed: enter at t_lead, at most at the delayed speed
                v_d = min(float(v[i_line]), cfg.delayed_entry_speed)
                vd, td = self._profile(self.i_line, v_d, accel, decel)
                x_ego = self._x[self.i_line:]
                if follower is None:
                    return math.inf, t_lead
                tt = t_lead + td
                keep = tt <= t_lead + cfg.merge_horizon
                j_in = self.i_in - self.i_line
                keep[:j_in] = False  # the follower gap counts once the ego is in the lane
                keep[j_in] = True
                return self._follower_slack(x_ego[keep], tt[keep], follower), t_lead
        if follower is None:
            return math.inf, t_entry
        x_ego = self._x[i0:]
        keep = t <= t_entry + cfg.merge_horizon
        j_in = max(self.i_in - i0, 0)
        keep[:j_in] = False
        keep[min(j_in, keep.size - 1)] = True
        return self._follower_slack(x_ego[keep], t[keep], follower), t_entry

    # ------------------------------------------------------------------ ranking

    def lane_targets(self, ids: np.ndarray, means: np.ndarray, covs: np.ndarray,
                     headings: np.ndarray) -> list[tuple]:
        """The targets on road gamma not yet past the conflict zone, in the order they reach
        it: tuples (id, x, speed, var_x, var_vx)."""
        out = []
        for j in range(len(ids)):
            if not target_in_gamma_lane(float(means[j, 1]), float(headings[j])):
                continue
            x, vx = float(means[j, 0]), max(float(means[j, 2]), 0.0)
            var_x, var_v = float(covs[j, 0, 0]), float(covs[j, 2, 2])
            if x - self.target_l - self.config.k_sigma * math.sqrt(max(var_x, 0.0)) > \
                    self._x[self.i_in] + self.ego_l:
                continue  # its rear is past the ego's footprint fully in the lane: a leader
            out.append((int(ids[j]), x, vx, var_x, var_v))
        out.sort(key=lambda t: -t[1])
        return out

    def rank(self, s0: float, v0: float, targets: list[tuple], committed: bool
             ) -> list[GapRank]:
        cfg = self.config
        self._memo = {}
        ranks = []
        for g in range(len(targets) + 1):
            leader = targets[g - 1] if g > 0 else None
            follower = targets[g] if g < len(targets) else None
            slack, t_in = self._test(s0, v0, leader, follower, self.accel, cfg.decel_max)
            cslack, _ = self._test(s0, v0, leader, follower, cfg.comfort_lon_accel,
                                   cfg.comfort_lon_decel)
            reach = slack >= 0.0
            clear = leader is None or self.leader_passed(leader)
            if follower is None and committed and not clear:
                reach = False  # it cannot wait any more: only gaps it reaches now
            ranks.append(GapRank(index=g, leader=None if leader is None else leader[0],
                                 follower=None if follower is None else follower[0],
                                 slack_m=slack, reachable=reach,
                                 comfortable=bool(reach and cslack >= 0.0),
                                 entry_time_s=t_in, leader_clear=bool(clear)))
        return ranks

    def leader_passed(self, leader: tuple) -> bool:
        """The leader's rear (mean - k sigma) is past the ego's footprint at the stop line."""
        _, x, _, var0, _ = leader
        rear = x - self.target_l - self.config.k_sigma * math.sqrt(max(var0, 0.0))
        return rear >= self.x_line_front + self.config.leader_gap

    # ------------------------------------------------------------------ choice

    def update(self, s0: float, v0: float, ids: np.ndarray, means: np.ndarray,
               covs: np.ndarray, headings: np.ndarray, committed: bool) -> Decision:
        cfg = self.config
        targets = self.lane_targets(ids, means, covs, headings)
        ranking = self.rank(s0, v0, targets, committed)
        by_follower = {r.follower: r for r in ranking}
        current = by_follower.get(self.choice_follower) if self.choice_follower != "none" \
            else None
        if current is None and self.choice_follower not in ("none", None):
            current = None  # its follower is gone (passed or lost): choose afresh
        locked = committed and current is not None
        choice = current
        if not locked:
            first = next((r for r in ranking if r.reachable), ranking[-1])
            if current is None or current.slack_m < -cfg.keep_margin:
                choice = first
            elif first.index < current.index and first.slack_m >= cfg.switch_margin:
                choice = first
        switched = current is None or choice.follower != current.follower
        self.choice_follower = choice.follower
        self.choice_leader = choice.leader
        self.last = Decision(gap=choice, ranking=ranking, committed=committed, locked=locked,
                             switched=bool(switched and self.last is not None))
        return self.last
