"""The data of one MPC solve, as one named, numba-friendly record.

Built once per control step by :meth:`merge_agents.mpc.policy.MPCPolicy.problem` and handed as it is
to every compiled kernel (numba types a NamedTuple of arrays and scalars by field, so the
kernels read ``prob.x0``, ``prob.t_means`` ... instead of a long positional argument list).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class MPCProblem(NamedTuple):
    """One receding-horizon problem: min_z J(z), eq (14), over z in [-1, 1]^(2M)."""

    x0: np.ndarray  # (6,) observed ego state [v_l, v_c, omega, x, y, theta]
    params: np.ndarray  # vehicle parameters, merge_env.dynamics.VehicleParams.as_array()
    u_low: np.ndarray  # (2,) physical input bounds [N, rad]: z = -1 ...
    u_high: np.ndarray  # (2,) ... and z = +1
    dt: float  # [s] Euler step T
    n_steps: int  # N
    block_len: int  # r = N / M
    every: int  # N / K steps between cost samples
    t_means: np.ndarray  # (n_targets, K+1, 2) predicted target means, eq (19)
    t_heading: np.ndarray  # (n_targets,) target headings [rad]
    t_speed: np.ndarray  # (n_targets,) target speeds along their lane [m/s]
    t_pll: np.ndarray  # (n_targets, K+1) position variance along the target's axis [m^2]
    t_pcc: np.ndarray  # (n_targets, K+1) position variance across it [m^2]
    col_w: np.ndarray  # (K,) w_n of eq (23)
    cost_params: np.ndarray  # (1,) read-only record: merge_agents.mpc.params.CostParams.record()
    prev_delta: float  # [rad] steering applied over the last period
    prev_force: float  # [N] force command of the last period
    states: np.ndarray  # (N+1, 6) work buffer: every evaluation writes its trajectory here

    def copy(self) -> MPCProblem:
        """A detached copy (arrays copied; the work buffer too), e.g. to replay the solve.

        Read-only arrays stay read-only: numba types a read-only array apart from a writable
        one, so a writable copy would compile every kernel a second time (7 s)."""
        return MPCProblem(*(_copy_array(v) if isinstance(v, np.ndarray) else v for v in self))


def _copy_array(a: np.ndarray) -> np.ndarray:
    out = a.copy()
    out.flags.writeable = a.flags.writeable
    return out
