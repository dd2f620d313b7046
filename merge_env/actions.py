"""The one owner of the mapping between the normalised action in [-1, 1]^2 and the physical
command ``[F_l, delta_f]`` [N, rad]. The env, the rule baseline and the MPC all use it.

The map is affine per component, from the vehicle's input bounds:
``u = low + (a + 1) / 2 * (high - low)``. Each env version's car has its own bounds (the
paper's for v0, v1's transmittable forces and road-wheel steering range for v1), so the same
action means different commands on different worlds; :meth:`ActionMap.table` documents them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from merge_env.dynamics import VehicleParams


@dataclass(frozen=True)
class ActionMap:
    """Affine map between the action in [-1, 1]^2 and the command bounds of a car."""

    force_min: float  # [N] command at a[0] = -1
    force_max: float  # [N] command at a[0] = +1
    steer_max: float  # [rad] |delta_f| at a[1] = -+1

    def __post_init__(self) -> None:
        if not self.force_min < self.force_max:
            raise ValueError(f"force_min < force_max required, got {self.force_min!r}, "
                             f"{self.force_max!r}")
        if not self.steer_max > 0:
            raise ValueError(f"steer_max must be > 0, got {self.steer_max!r}")

    @classmethod
    def from_vehicle(cls, vehicle: VehicleParams) -> ActionMap:
        return cls(vehicle.force_min, vehicle.force_max, vehicle.steer_max)

    # Cached (read-only): the fail-safe verifier maps actions on its hot path.
    @cached_property
    def low(self) -> np.ndarray:
        low = np.array([self.force_min, -self.steer_max])
        low.flags.writeable = False
        return low

    @cached_property
    def high(self) -> np.ndarray:
        high = np.array([self.force_max, self.steer_max])
        high.flags.writeable = False
        return high

    def to_physical(self, action: np.ndarray) -> np.ndarray:
        """Physical command [N, rad] of an action in [-1, 1] (not clipped here)."""
        low, high = self.low, self.high
        return low + 0.5 * (np.asarray(action, dtype=np.float64) + 1.0) * (high - low)

    def to_normalised(self, command: np.ndarray) -> np.ndarray:
        """The action that gives ``command`` (outside [-1, 1] if the command is out of bounds);
        works on (..., 2) arrays."""
        low, high = self.low, self.high
        return 2.0 * (np.asarray(command, dtype=np.float64) - low) / (high - low) - 1.0

    def table(self) -> str:
        """Markdown table of the mapping (for docstrings and docs)."""
        mid = 0.5 * (self.force_min + self.force_max)
        return "\n".join([
            "| index | input | a = -1 | a = 0 | a = +1 |",
            "|---|---|---|---|---|",
            f"| 0 | F_l, longitudinal force per tyre-equivalent [N] | {self.force_min:g} | "
            f"{mid:g} | {self.force_max:g} |",
            f"| 1 | δ_f, front road-wheel steering angle [rad] | {-self.steer_max:.4g} | 0 | "
            f"{self.steer_max:.4g} |",
        ])
