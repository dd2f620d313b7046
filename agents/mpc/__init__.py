"""The paper's move-blocking nonlinear MPC (Huang & Panagou, ACC 2017, Sec. III)."""

from pathlib import Path

import merge_env
from merge_env.numba_cache import purge_stale_cache

# The objective inlines merge_env's dynamics, geometry and safety kernels (see numba_cache).
purge_stale_cache(Path(__file__).parent, [Path(merge_env.__file__).parent])

from merge_agents.mpc.config import MPCConfig, load_mpc_config  # noqa: E402
from merge_agents.mpc.policy import LastSolve, MPCPolicy  # noqa: E402

__all__ = ["LastSolve", "MPCConfig", "MPCPolicy", "load_mpc_config"]
