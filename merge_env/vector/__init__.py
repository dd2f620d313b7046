"""The batched RightTurn env (issue 37): n worlds of v0 or v1 stepped in one parallel compiled
call, Gymnasium 1.x ``VectorEnv`` API, episodes identical to ``gym.make(id)``'s
(docs/benchmarks.md, "Batched env").

* :mod:`merge_env.vector.rng`: numpy's PCG64 + SeedSequence + ``random``/``standard_normal``,
  compiled, one state per world.
* :mod:`merge_env.vector.kernel`: the prange kernels over merge_env.world's per-world kernels.
* :mod:`merge_env.vector.env`: :class:`RightTurnVectorEnv`.
"""

from pathlib import Path

from merge_env.numba_cache import purge_stale_cache

# The kernels here inline merge_env's: drop this package's cache when either's sources change.
purge_stale_cache(Path(__file__).parent, [Path(__file__).parent.parent])

from merge_env.vector.env import RightTurnVectorEnv  # noqa: E402

__all__ = ["RightTurnVectorEnv"]
