"""The flat observation: its layout, bounds, compiled builder and a decoder to named fields.

One ``float32`` vector (see RightTurnEnv's docstring): the ego's state (:data:`EGO_FIELDS`),
its route features (:data:`ROUTE_FIELDS`) and ``n_slots`` target slots (:data:`TARGET_FIELDS`),
``6 + 8 + 8 * n_slots`` entries. It carries everything the MPC needs: the ego's full state, and
for every sensed target its position, velocity and heading. RightTurn-v1 appends the groups of
:data:`TAIL_GROUPS` (the applied actuator state and a road-friction estimate, docs/model.md §8:
with rate limits the command is not the state, and on v1 friction limits the car), 3 more;
v0 keeps the paper's layout. Everything before the tail is the same in both versions, so an
index into the ego, route or target fields means the same on v0 and v1. Values are clipped
into the documented bounds. :class:`ObservationLayout` is the layout of one version and slot
count. RightTurn-v2 observes in v1's layout (:data:`WORLD_LAYOUT`), with 8 slots and a 150 m
sensing radius by default (merge_env.config.VERSION_DEFAULTS): 81 entries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.dynamics import wrap_angle
from merge_env.traffic import T_HEADING, T_VMEAN, T_X, T_Y

if TYPE_CHECKING:
    from merge_env.config import SensorConfig

# (name, unit, low, high)
EGO_FIELDS = (
    ("v_l", "m/s", -5.0, 40.0),
    ("v_c", "m/s", -20.0, 20.0),
    ("omega", "rad/s", -10.0, 10.0),
    ("x", "m", -1000.0, 1000.0),
    ("y", "m", -1000.0, 1000.0),
    ("theta", "rad", -math.pi, math.pi),
)
ROUTE_FIELDS = (
    ("lateral_offset", "m", -100.0, 100.0),
    ("heading_error", "rad", -math.pi, math.pi),
    ("curvature", "1/m", -1.0, 1.0),
    ("curvature_ahead", "1/m", -1.0, 1.0),
    ("region", "-", 1.0, 3.0),
    ("dist_to_c1", "m", -1000.0, 1000.0),
    ("dist_to_c2", "m", -1000.0, 1000.0),
    ("dist_to_goal", "m", -1000.0, 1000.0),
)
TARGET_FIELDS = (
    ("present", "-", 0.0, 1.0),
    ("rel_x", "m", -1000.0, 1000.0),
    ("rel_y", "m", -1000.0, 1000.0),
    ("x", "m", -1000.0, 1000.0),
    ("y", "m", -1000.0, 1000.0),
    ("vx", "m/s", -50.0, 50.0),
    ("vy", "m/s", -50.0, 50.0),
    ("heading", "rad", -math.pi, math.pi),
)
# RightTurn-v1's tail, after the target slots. The actuator state is what the env's
# ``info["input"]`` reports (merge_env.dynamics.integrate_actuated: the command moved within
# the rate limits); its bounds hold any valid car (VehicleParams: steer_max < pi/2; the env
# checks the force bounds against FORCE_FIELD_BOUND).
FORCE_FIELD_BOUND = 50000.0  # [N] |F_l| the "actuator.force" field covers (v1's car: 11 kN)
ACTUATOR_FIELDS = (
    ("force", "N", -FORCE_FIELD_BOUND, FORCE_FIELD_BOUND),  # applied F_l per tyre-equivalent
    ("steer", "rad", -0.5 * math.pi, 0.5 * math.pi),  # applied road-wheel angle delta_f
)
# mu_hat: the episode's friction coefficient as the ego estimates it (exact unless
# SensorConfig's mu_noise / mu_bias are set); the config allows mu in [0.05, 2].
FRICTION_FIELDS = (("mu_hat", "-", 0.0, 3.0),)
# Field groups after the target slots, per env version: (prefix, fields).
TAIL_GROUPS: dict[int, tuple[tuple[str, tuple], ...]] = {
    0: (),
    1: (("actuator", ACTUATOR_FIELDS), ("friction", FRICTION_FIELDS)),
}
# The observation layout of each world version (RightTurnEnv's ``version``): v2 is v1's physics
# seen further, so it keeps v1's fields and only its default slot count and radius differ.
WORLD_LAYOUT = {0: 0, 1: 1, 2: 1}
N_EGO, N_ROUTE, N_TARGET = len(EGO_FIELDS), len(ROUTE_FIELDS), len(TARGET_FIELDS)
N_TAIL = {v: sum(len(f) for _, f in groups) for v, groups in TAIL_GROUPS.items()}
# ObservationLayout.from_size tells the versions apart by the tail's length modulo a slot.
assert len({n % N_TARGET for n in N_TAIL.values()}) == len(N_TAIL)
# Named indices, the one owner of the layout: EGO_INDEX["v_l"] and ROUTE_INDEX["dist_to_c1"]
# index the observation; TARGET_INDEX["x"] is the offset inside a target slot, and slot k
# starts at TARGETS_START + N_TARGET * k.
EGO_INDEX = {f[0]: i for i, f in enumerate(EGO_FIELDS)}
ROUTE_INDEX = {f[0]: N_EGO + i for i, f in enumerate(ROUTE_FIELDS)}
TARGET_INDEX = {f[0]: i for i, f in enumerate(TARGET_FIELDS)}
TARGETS_START = N_EGO + N_ROUTE
CURVATURE_LOOKAHEAD = 5.0  # [m] along the route, for "curvature_ahead"


@dataclass(frozen=True)
class ObservationLayout:
    """The observation of RightTurn-v``version`` with ``n_slots`` target slots."""

    n_slots: int = 6
    version: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.n_slots, bool) or not isinstance(self.n_slots, int) \
                or self.n_slots < 0:
            raise ValueError(f"n_slots must be an integer >= 0, got {self.n_slots!r}")
        if self.version not in TAIL_GROUPS:
            raise ValueError(f"version must be one of {sorted(TAIL_GROUPS)}, "
                             f"got {self.version!r}")

    @classmethod
    def from_size(cls, size: int) -> ObservationLayout:
        """The layout of an observation of ``size`` entries (the versions' tails differ in
        length modulo a target slot, so the size decides)."""
        n_slots, rem = divmod(size - TARGETS_START, N_TARGET)
        for version, n_tail in N_TAIL.items():
            if n_slots >= 0 and rem == n_tail % N_TARGET and size >= TARGETS_START + n_tail:
                return cls((size - TARGETS_START - n_tail) // N_TARGET, version)
        sizes = ", ".join(f"v{v}: {TARGETS_START + n} + {N_TARGET} k" for v, n in N_TAIL.items())
        raise ValueError(f"observation of size {size} matches no layout ({sizes})")

    @property
    def tail_start(self) -> int:
        """Index of the first field after the target slots."""
        return TARGETS_START + N_TARGET * self.n_slots

    @property
    def size(self) -> int:
        return self.tail_start + N_TAIL[self.version]

    @property
    def base_size(self) -> int:
        """Entries before the tail: v0's layout, and v1's before it gained the tail."""
        return self.tail_start

    def tail_fields(self) -> list[tuple[str, str, float, float]]:
        """The tail's fields as (``group.name``, unit, low, high), in order."""
        return [(f"{prefix}.{f[0]}", *f[1:]) for prefix, fields in TAIL_GROUPS[self.version]
                for f in fields]

    def index(self, name: str) -> int:
        """Index of a tail field, e.g. ``layout.index("friction.mu_hat")``."""
        names = [f[0] for f in self.tail_fields()]
        if name not in names:
            raise ValueError(f"the v{self.version} observation has no field {name!r} after the "
                             f"target slots (it has {names})")
        return self.tail_start + names.index(name)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        fields = EGO_FIELDS + ROUTE_FIELDS + TARGET_FIELDS * self.n_slots + tuple(
            self.tail_fields())
        low = np.array([f[2] for f in fields], dtype=np.float32)
        high = np.array([f[3] for f in fields], dtype=np.float32)
        return low, high

    def field_name(self, index: int) -> str:
        """``ego.v_l``, ``route.dist_to_c1``, ``target[k].x`` or ``actuator.steer``."""
        if not 0 <= index < self.size:
            raise ValueError(f"index must be in [0, {self.size}), got {index}")
        if index < N_EGO:
            return f"ego.{EGO_FIELDS[index][0]}"
        if index < TARGETS_START:
            return f"route.{ROUTE_FIELDS[index - N_EGO][0]}"
        if index >= self.tail_start:
            return self.tail_fields()[index - self.tail_start][0]
        k, j = divmod(index - TARGETS_START, N_TARGET)
        return f"target[{k}].{TARGET_FIELDS[j][0]}"


# Offsets of the tail's fields inside the tail, per version (the env's per-step path).
_TAIL_OFFSETS = {v: {f[0]: i for i, f in enumerate(ObservationLayout(0, v).tail_fields())}
                 for v in TAIL_GROUPS}


def field_name(index: int, layout: ObservationLayout | None = None) -> str:
    """``ego.v_l``, ``route.dist_to_c1``, ``target[k].x`` (or, with a v1 ``layout``, a tail
    field such as ``friction.mu_hat``) for an observation index. Without a layout, indices past
    the route name target slots (v0's layout with as many slots as needed)."""
    if not 0 <= index:
        raise ValueError(f"index must be >= 0, got {index}")
    if layout is None:
        layout = ObservationLayout(max(0, index - TARGETS_START) // N_TARGET + 1, 0)
    return layout.field_name(index)


def non_finite_fields(obs: np.ndarray) -> list[str]:
    """Names of the observation's NaN/inf entries (empty if it is all finite)."""
    flat = np.asarray(obs, dtype=np.float64).reshape(-1)
    bad = np.flatnonzero(~np.isfinite(flat))
    if bad.size == 0:
        return []
    try:
        layout: ObservationLayout | None = ObservationLayout.from_size(flat.size)
    except ValueError:
        layout = None  # not an env's observation: name the entries by v0's layout
    return [field_name(int(i), layout) for i in bad]


def observation_size(n_slots: int, version: int = 0) -> int:
    return ObservationLayout(n_slots, version).size


def observation_bounds(n_slots: int, version: int = 0) -> tuple[np.ndarray, np.ndarray]:
    return ObservationLayout(n_slots, version).bounds()


def legacy_observation(obs: np.ndarray, n_obs: int, sensing_radius: float | None = None
                       ) -> np.ndarray:
    """``obs`` (one observation or a batch, the last axis the fields) as a consumer built for
    ``n_obs`` entries reads it:

    * unchanged if the sizes match;
    * a v1-layout observation without its tail (the actuator and friction fields) if
      ``n_obs`` is the layout before v1 gained them, as the v1 RL agents trained before
      issue 20 expect;
    * a v1-layout observation with more slots than the consumer (RightTurn-v2's 8 slots seen
      to 150 m, for an agent trained on v1's 6 slots at 35 m): the consumer's slots, holding
      only the targets within its ``sensing_radius`` (required then). The slots are nearest
      first, so this is the observation the consumer's own sensor would give of the same
      scene (up to float32 rounding of the distance at the edge).

    Anything else is a ValueError naming the change."""
    obs = np.asarray(obs)
    size = obs.shape[-1]
    if size == n_obs:
        return obs
    layout = ObservationLayout.from_size(size)
    if layout.version >= 1:
        n_tail = N_TAIL[layout.version]
        for tail in (0, n_tail):
            k, rem = divmod(n_obs - TARGETS_START - tail, N_TARGET)
            if rem or not 0 <= k <= layout.n_slots:
                continue
            if k == layout.n_slots:  # the same slots, the tail dropped
                return obs[..., :n_obs]
            if sensing_radius is None:
                break
            return _narrowed(obs, layout, k, sensing_radius, tail > 0)
    v1_tail = ", ".join(f[0] for f in ObservationLayout(0, 1).tail_fields())
    raise ValueError(
        f"observation of {size} entries ({layout.n_slots} target slots, layout "
        f"v{layout.version}) does not fit a consumer of {n_obs} entries: RightTurn-v1's "
        f"observation gained {N_TAIL[1]} fields after the target slots ({v1_tail}; "
        f"v1 is {TARGETS_START + N_TAIL[1]} + {N_TARGET} k entries, v0 {TARGETS_START} + "
        f"{N_TARGET} k), and RightTurn-v2's has 8 slots seen to 150 m (81 entries); only a "
        f"consumer of the layout before the tail ({layout.base_size}) or of fewer slots with a "
        "known sensing radius is adapted")


def _narrowed(obs: np.ndarray, layout: ObservationLayout, k: int, sensing_radius: float,
              keep_tail: bool) -> np.ndarray:
    """The first ``k`` slots of ``obs`` with the targets beyond ``sensing_radius`` emptied,
    and the tail if ``keep_tail`` (legacy_observation's narrower consumer)."""
    head = obs[..., :TARGETS_START + N_TARGET * k].copy()
    slots = head[..., TARGETS_START:].reshape(*head.shape[:-1], k, N_TARGET)
    dist = np.hypot(slots[..., TARGET_INDEX["rel_x"]].astype(np.float64),
                    slots[..., TARGET_INDEX["rel_y"]].astype(np.float64))
    slots[dist > sensing_radius] = 0.0
    head[..., TARGETS_START:] = slots.reshape(*head.shape[:-1], k * N_TARGET)
    if not keep_tail:
        return head
    return np.concatenate([head, obs[..., layout.tail_start:]], axis=-1)


@nb.njit(cache=True)
def build_observation(
    ego: np.ndarray, targets: np.ndarray, n_slots: int, sensing_radius: float, s_goal: float,
    low: np.ndarray, high: np.ndarray, route: tuple[float, float, float, float, float, int],
    tail: np.ndarray,
) -> np.ndarray:
    """The observation vector; ``route`` is ``geometry.route_features`` of the ego position,
    which the env has already computed for its metrics (not recomputed on the hot path);
    ``tail`` the values of the version's tail fields, in :meth:`ObservationLayout.tail_fields`
    order (empty on v0)."""
    out = np.empty(N_EGO + N_ROUTE + N_TARGET * n_slots + tail.shape[0], dtype=np.float32)
    build_observation_into(out, ego, targets, n_slots, sensing_radius, s_goal, low, high,
                           route, tail)
    return out


@nb.njit(cache=True)
def build_observation_into(
    out: np.ndarray, ego: np.ndarray, targets: np.ndarray, n_slots: int, sensing_radius: float,
    s_goal: float, low: np.ndarray, high: np.ndarray,
    route: tuple[float, float, float, float, float, int], tail: np.ndarray,
) -> None:
    """:func:`build_observation` written into ``out`` (float32, the layout's size): the
    batched env (merge_env.vector) fills its observation rows in place."""
    tail_start = N_EGO + N_ROUTE + N_TARGET * n_slots
    out[:] = 0.0
    for i in range(tail.shape[0]):
        out[tail_start + i] = tail[i]
    ex, ey = ego[3], ego[4]
    theta = wrap_angle(ego[5])
    out[0], out[1], out[2], out[3], out[4], out[5] = ego[0], ego[1], ego[2], ex, ey, theta
    offset, _, ref_heading, kappa, s, region = route
    out[6] = offset
    out[7] = wrap_angle(theta - ref_heading)
    out[8] = kappa
    out[9] = geo.curvature_at_s(s + CURVATURE_LOOKAHEAD)
    out[10] = region
    out[11] = -s
    out[12] = geo.ARC_LENGTH - s
    out[13] = s_goal - s
    n = targets.shape[0]
    if n > 0:
        dist = np.empty(n)
        for j in range(n):
            dist[j] = math.hypot(targets[j, T_X] - ex, targets[j, T_Y] - ey)
        order = np.argsort(dist)
        slot = 0
        for k in range(n):
            j = order[k]
            if dist[j] > sensing_radius or slot >= n_slots:
                break
            base = N_EGO + N_ROUTE + N_TARGET * slot
            h = targets[j, T_HEADING]
            v = targets[j, T_VMEAN]
            # Mean velocity W' = (v, -k e_y) is not needed laterally: the lane pull is part of the
            # target's noise model; the tracker reports the lane-aligned mean velocity.
            out[base + 0] = 1.0
            out[base + 1] = targets[j, T_X] - ex
            out[base + 2] = targets[j, T_Y] - ey
            out[base + 3] = targets[j, T_X]
            out[base + 4] = targets[j, T_Y]
            out[base + 5] = v * math.cos(h)
            out[base + 6] = v * math.sin(h)
            out[base + 7] = wrap_angle(h)
            slot += 1
    for i in range(out.shape[0]):
        out[i] = min(max(out[i], low[i]), high[i])


def sense_targets(targets: np.ndarray, sensors: SensorConfig, rng: np.random.Generator
                  ) -> np.ndarray:
    """What the ego's sensors report of ``targets`` (a noisy copy; the simulator state is not
    touched): each target is missed with probability ``dropout``; the others get white
    Gaussian noise on position (std ``position_noise`` [m]) and velocity (std
    ``velocity_noise`` [m/s], per world axis; the heading becomes that of the noisy velocity).
    The draws are the same in number every step, so the stream stays aligned."""
    n = targets.shape[0]
    noise = rng.standard_normal((n, 4))
    keep = rng.random(n) >= sensors.dropout
    out = targets[keep].copy()
    noise = noise[keep]
    out[:, T_X] += sensors.position_noise * noise[:, 0]
    out[:, T_Y] += sensors.position_noise * noise[:, 1]
    if sensors.velocity_noise > 0:
        vx = out[:, T_VMEAN] * np.cos(out[:, T_HEADING]) + sensors.velocity_noise * noise[:, 2]
        vy = out[:, T_VMEAN] * np.sin(out[:, T_HEADING]) + sensors.velocity_noise * noise[:, 3]
        out[:, T_VMEAN] = np.hypot(vx, vy)
        out[:, T_HEADING] = np.arctan2(vy, vx)
    return out


def sense_friction(mu: float, sensors: SensorConfig, rng: np.random.Generator | None
                   ) -> float:
    """The road-friction estimate mu_hat the ego reports (v1's ``friction.mu_hat``):
    ``mu (1 + mu_bias) + mu_noise n``, n ~ N(0, 1) drawn from ``rng`` every observation (white
    noise around a constant relative bias). Exactly ``mu`` with both options off (the
    default); ``rng`` is only drawn from (and may be None) when ``mu_noise`` > 0."""
    mu_hat = mu * (1.0 + sensors.mu_bias)
    if sensors.mu_noise > 0.0:
        mu_hat += sensors.mu_noise * float(rng.standard_normal())
    return mu_hat


def observation_tail(version: int, applied: np.ndarray, mu_hat: float,
                     out: np.ndarray | None = None) -> np.ndarray:
    """The values of RightTurn-v``version``'s tail fields in layout order (empty on v0):
    ``applied`` the actuator state [F_l, delta_f], ``mu_hat`` the friction estimate. Written
    into ``out`` if given (the env's per-step buffer)."""
    at = _TAIL_OFFSETS[version]
    if out is None:
        out = np.empty(len(at))
    for name, value in (("actuator.force", applied[0]), ("actuator.steer", applied[1]),
                        ("friction.mu_hat", mu_hat)):
        if name in at:
            out[at[name]] = value
    return out


@dataclass(frozen=True)
class DecodedObservation:
    """Named view of one observation vector."""

    ego: dict[str, float]
    route: dict[str, float]
    targets: list[dict[str, float]]  # only the present slots, nearest first
    # v1's tail (empty on v0): {"force", "steer"} applied actuator state, {"mu_hat"}.
    actuator: dict[str, float] = field(default_factory=dict)
    friction: dict[str, float] = field(default_factory=dict)
    version: int = 0  # the layout's env version

    @property
    def ego_state(self) -> np.ndarray:
        """[v_l, v_c, omega, x, y, theta] as the dynamics functions take it."""
        return np.array([self.ego[f[0]] for f in EGO_FIELDS], dtype=np.float64)

    @property
    def applied_input(self) -> np.ndarray | None:
        """[F_l, delta_f] applied (the env's ``info["input"]``) if observed (v1), else None."""
        if not self.actuator:
            return None
        return np.array([self.actuator["force"], self.actuator["steer"]], dtype=np.float64)

    @property
    def mu_hat(self) -> float | None:
        """The road-friction estimate if observed (v1), else None."""
        return self.friction.get("mu_hat")


def decode_observation(obs: np.ndarray, n_slots: int | None = None,
                       version: int | None = None) -> DecodedObservation:
    """Turn an observation vector back into named fields. The layout follows from the size;
    ``n_slots`` and ``version``, if given, must match it."""
    obs = np.asarray(obs, dtype=np.float64).reshape(-1)
    try:
        layout = ObservationLayout.from_size(obs.size)
    except ValueError:
        layout = None
    if layout is None or (n_slots is not None and layout.n_slots != n_slots) or (
            version is not None and layout.version != version):
        want = [f"{observation_size(n_slots, v)} (v{v})" for v in TAIL_GROUPS
                if version in (None, v)] if n_slots is not None else []
        raise ValueError(f"observation size {obs.size} does not match "
                         + (f"{n_slots} slots: expected {' or '.join(want)}" if want
                            else "any layout"))
    ego = {f[0]: float(obs[i]) for i, f in enumerate(EGO_FIELDS)}
    route = {f[0]: float(obs[N_EGO + i]) for i, f in enumerate(ROUTE_FIELDS)}
    targets = []
    for k in range(layout.n_slots):
        base = N_EGO + N_ROUTE + N_TARGET * k
        if obs[base] > 0.5:
            targets.append({f[0]: float(obs[base + i]) for i, f in enumerate(TARGET_FIELDS)})
    tail: dict[str, dict[str, float]] = {}
    i = layout.tail_start
    for prefix, fields in TAIL_GROUPS[layout.version]:
        tail[prefix] = {}
        for f in fields:
            tail[prefix][f[0]] = float(obs[i])
            i += 1
    return DecodedObservation(ego=ego, route=route, targets=targets,
                              actuator=tail.get("actuator", {}),
                              friction=tail.get("friction", {}), version=layout.version)


def observation_table(n_slots: int, version: int = 0) -> str:
    """Markdown table of the layout (used by the docs and the README)."""
    rows = ["| index | name | unit | range |", "|---|---|---|---|"]
    i = 0
    for prefix, fields in (("ego.", EGO_FIELDS), ("route.", ROUTE_FIELDS)):
        for name, unit, lo, hi in fields:
            rows.append(f"| {i} | {prefix}{name} | {unit} | [{lo:g}, {hi:g}] |")
            i += 1
    for name, unit, lo, hi in TARGET_FIELDS:
        rows.append(
            f"| {i}+8k | target[k].{name} | {unit} | [{lo:g}, {hi:g}] |")
        i += 1
    layout = ObservationLayout(n_slots, version)
    for j, (name, unit, lo, hi) in enumerate(layout.tail_fields()):
        rows.append(f"| {layout.tail_start + j} | {name} | {unit} | [{lo:g}, {hi:g}] |")
    rows.append(f"(k = 0 … {n_slots - 1}, nearest first"
                + (f"; the v{version} fields after the slots start at 14 + 8 · n_target_slots)"
                   if layout.tail_fields() else ")"))
    return "\n".join(rows)
