"""The flat observation: its layout, bounds, compiled builder and a decoder to named fields.

One ``float32`` vector of ``6 + 8 + 8 * n_slots`` entries (see :data:`EGO_FIELDS`,
:data:`ROUTE_FIELDS`, :data:`TARGET_FIELDS` and RightTurnEnv's docstring). It carries everything
the MPC needs: the ego's full state, and for every sensed target its position, velocity and
heading. Values are clipped into the documented bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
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
N_EGO, N_ROUTE, N_TARGET = len(EGO_FIELDS), len(ROUTE_FIELDS), len(TARGET_FIELDS)
# Named indices, the one owner of the layout: EGO_INDEX["v_l"] and ROUTE_INDEX["dist_to_c1"]
# index the observation; TARGET_INDEX["x"] is the offset inside a target slot, and slot k
# starts at TARGETS_START + N_TARGET * k.
EGO_INDEX = {f[0]: i for i, f in enumerate(EGO_FIELDS)}
ROUTE_INDEX = {f[0]: N_EGO + i for i, f in enumerate(ROUTE_FIELDS)}
TARGET_INDEX = {f[0]: i for i, f in enumerate(TARGET_FIELDS)}
TARGETS_START = N_EGO + N_ROUTE
CURVATURE_LOOKAHEAD = 5.0  # [m] along the route, for "curvature_ahead"


def field_name(index: int) -> str:
    """``ego.v_l``, ``route.dist_to_c1`` or ``target[k].x`` for an observation index."""
    if not 0 <= index:
        raise ValueError(f"index must be >= 0, got {index}")
    if index < N_EGO:
        return f"ego.{EGO_FIELDS[index][0]}"
    if index < TARGETS_START:
        return f"route.{ROUTE_FIELDS[index - N_EGO][0]}"
    k, j = divmod(index - TARGETS_START, N_TARGET)
    return f"target[{k}].{TARGET_FIELDS[j][0]}"


def non_finite_fields(obs: np.ndarray) -> list[str]:
    """Names of the observation's NaN/inf entries (empty if it is all finite)."""
    bad = np.flatnonzero(~np.isfinite(np.asarray(obs, dtype=np.float64).reshape(-1)))
    return [field_name(int(i)) for i in bad]


def observation_size(n_slots: int) -> int:
    return N_EGO + N_ROUTE + N_TARGET * n_slots


def observation_bounds(n_slots: int) -> tuple[np.ndarray, np.ndarray]:
    fields = EGO_FIELDS + ROUTE_FIELDS + TARGET_FIELDS * n_slots
    low = np.array([f[2] for f in fields], dtype=np.float32)
    high = np.array([f[3] for f in fields], dtype=np.float32)
    return low, high


@nb.njit(cache=True)
def build_observation(
    ego: np.ndarray, targets: np.ndarray, n_slots: int, sensing_radius: float, s_goal: float,
    low: np.ndarray, high: np.ndarray, route: tuple[float, float, float, float, float, int],
) -> np.ndarray:
    """The observation vector; ``route`` is ``geometry.route_features`` of the ego position,
    which the env has already computed for its metrics (not recomputed on the hot path)."""
    out = np.zeros(N_EGO + N_ROUTE + N_TARGET * n_slots, dtype=np.float32)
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
    return out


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


@dataclass(frozen=True)
class DecodedObservation:
    """Named view of one observation vector."""

    ego: dict[str, float]
    route: dict[str, float]
    targets: list[dict[str, float]]  # only the present slots, nearest first

    @property
    def ego_state(self) -> np.ndarray:
        """[v_l, v_c, omega, x, y, theta] as the dynamics functions take it."""
        return np.array([self.ego[f[0]] for f in EGO_FIELDS], dtype=np.float64)


def decode_observation(obs: np.ndarray, n_slots: int | None = None) -> DecodedObservation:
    """Turn an observation vector back into named fields."""
    obs = np.asarray(obs, dtype=np.float64).reshape(-1)
    if n_slots is None:
        n_slots, rem = divmod(obs.size - N_EGO - N_ROUTE, N_TARGET)
        if rem or n_slots < 0:
            raise ValueError(f"observation of size {obs.size} does not match any slot count")
    elif obs.size != observation_size(n_slots):
        raise ValueError(
            f"observation size {obs.size} != {observation_size(n_slots)} for {n_slots} slots")
    ego = {f[0]: float(obs[i]) for i, f in enumerate(EGO_FIELDS)}
    route = {f[0]: float(obs[N_EGO + i]) for i, f in enumerate(ROUTE_FIELDS)}
    targets = []
    for k in range(n_slots):
        base = N_EGO + N_ROUTE + N_TARGET * k
        if obs[base] > 0.5:
            targets.append({f[0]: float(obs[base + i]) for i, f in enumerate(TARGET_FIELDS)})
    return DecodedObservation(ego=ego, route=route, targets=targets)


def observation_table(n_slots: int) -> str:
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
    rows.append(f"(k = 0 … {n_slots - 1}, nearest first)")
    return "\n".join(rows)
