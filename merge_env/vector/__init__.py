"""The batched RightTurn env (issue 37): n worlds of v0, v1 or v2 stepped in one parallel
compiled call, Gymnasium 1.x ``VectorEnv`` API, episodes identical to ``gym.make(id)``'s
(docs/benchmarks.md, "the batched env and its roofline").

* :mod:`merge_env.vector.rng`: numpy's PCG64 + SeedSequence + ``random``/``standard_normal``,
  compiled, one state per world.
* :mod:`merge_env.vector.kernel`: the prange kernel over merge_env.world's per-world kernels.
* :mod:`merge_env.vector.env`: :class:`RightTurnVectorEnv`.

Its numba cache is kept honest by merge_env's own (merge_env/numba_cache.py counts
subpackages as sources and purges their caches).
"""

from merge_env.vector.env import RightTurnVectorEnv

__all__ = ["RightTurnVectorEnv"]
