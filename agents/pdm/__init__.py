"""``pdm``: a PDM-Closed-style proposal planner (Dauner et al., CoRL 2023) for the merge."""

from pathlib import Path

import merge_env
from merge_env.numba_cache import purge_stale_cache

# The kernels inline merge_env's dynamics, geometry and safety kernels (see numba_cache).
purge_stale_cache(Path(__file__).parent, [Path(merge_env.__file__).parent])

from merge_agents.pdm.config import PDMConfig, load_pdm_config  # noqa: E402
from merge_agents.pdm.policy import PDMPlan, PDMPolicy  # noqa: E402

__all__ = ["PDMConfig", "PDMPlan", "PDMPolicy", "load_pdm_config"]
