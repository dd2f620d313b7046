"""Imported once by the evaluation's forkserver process, so that every worker forked from it
starts with the simulator imported and its numba kernels loaded from the on-disk cache.

Without it each worker pays ~1-3 s of imports and cache loads (numpy, numba, gymnasium,
highway-env, scipy), which on a short evaluation is most of the evaluation overhead. Importing
this module has that warm-up as its (only) side effect; failures are harmless (the worker then
just loads lazily), and multiprocessing ignores a preload that raises ImportError.
"""

from __future__ import annotations


def _warm_up() -> None:
    import gymnasium as gym
    import numpy as np

    import merge_env  # noqa: F401
    import merge_eval.evaluation.episode  # noqa: F401
    from merge_env.registration import RIGHT_TURN_V0

    env = gym.make(RIGHT_TURN_V0, scenario="random")
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))  # first call loads every compiled kernel
    env.close()


try:
    _warm_up()
except Exception:  # noqa: BLE001  (a failed warm-up only costs the workers their head start)
    pass

# The policies' modules, each on its own: multiprocessing's preload only forgives ImportError,
# and a policy module that fails otherwise (say, mid-edit) must not take the forkserver down
# with it; the worker then reports the real error when it builds that policy.
for _name in ("merge_eval.evaluation.runner", "merge_eval.evaluation.backends.local",
              "merge_agents.rule", "merge_agents.mpc"):
    try:
        __import__(_name)
    except Exception:  # noqa: BLE001
        pass
