"""The batched step: n worlds in one compiled call, parallel over the worlds (numba prange).

Each world is the single env's: merge_env.world's reset and step kernels on its rows of the
batch's arrays (:class:`merge_env.vector.state.BatchState`), its random numbers from its own
compiled copy of the single env's generator (merge_env.vector.rng), drawn in the single env's
order: the start's uniform draws at reset, then every step one standard normal pair per
target. Worlds share nothing, so a world's episode does not depend on the batch size, on the
other worlds or on the number of threads.

Autoreset is Gymnasium's next-step mode: a world that ended is reset by the following step
call (its action is ignored, its reward 0, its flags False), from the seed queued for it
(``seed_len`` > 0) or else from its generator's continuing stream, as ``env.reset()`` without
a seed continues ``np_random``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from merge_env.dynamics import P_MU
from merge_env.observation import build_observation_into
from merge_env.vector.rng import N_RNG, next_double, seed_into, standard_normal
from merge_env.world import (
    O_KAPPA,
    O_OFFSET,
    O_REF_HEADING,
    O_REGION,
    O_REWARD,
    O_ROUTE_DIST,
    O_ROUTE_S,
    O_TERMINATED,
    O_TRUNCATED,
    RT_COUNT,
    WP_DT,
    WP_MU_FACTOR,
    WP_N_SLOTS,
    WP_S_GOAL,
    WP_SENSING_RADIUS,
    world_reset,
    world_step,
)

# How a world's mu is set at reset (the single env's _episode_mu).
MU_CAR, MU_SCENARIO, MU_RANGE = 0, 1, 2


@nb.njit(cache=True)
def _observe(i: int, ego: np.ndarray, applied: np.ndarray, params: np.ndarray,
             targets: np.ndarray, nt: np.ndarray, out: np.ndarray, wp: np.ndarray,
             tail: np.ndarray, obs_low: np.ndarray, obs_high: np.ndarray,
             obs: np.ndarray) -> None:
    o = out[i]
    route = (o[O_OFFSET], o[O_ROUTE_DIST], o[O_REF_HEADING], o[O_KAPPA], o[O_ROUTE_S],
             int(o[O_REGION]))
    if tail.shape[1]:  # v1: the applied actuator state, then mu_hat = mu (1 + bias)
        tail[i, 0], tail[i, 1] = applied[i, 0], applied[i, 1]
        tail[i, 2] = params[i, P_MU] * wp[i, WP_MU_FACTOR]
    build_observation_into(obs[i], ego[i], targets[i, :nt[i]], int(wp[i, WP_N_SLOTS]),
                           wp[i, WP_SENSING_RADIUS], wp[i, WP_S_GOAL], obs_low, obs_high,
                           route, tail[i])


@nb.njit(cache=True)
def _reset_world(
    i: int, seed_next: np.ndarray, seed_len: np.ndarray, entropy: np.ndarray,
    ent_len: np.ndarray, spawned: np.ndarray, rng: np.ndarray, draws: np.ndarray,
    n_draws: int, start: np.ndarray, fixed: np.ndarray, stream: np.ndarray,
    base_params: np.ndarray, mu_mode: int, mu: np.ndarray, spawn_on_reset: bool,
    wp0: np.ndarray, mp0: np.ndarray, idm0: np.ndarray, wp: np.ndarray, mp: np.ndarray,
    idm: np.ndarray, ego: np.ndarray, applied: np.ndarray, params: np.ndarray,
    targets: np.ndarray, nt: np.ndarray, etas: np.ndarray, out: np.ndarray,
    steps: np.ndarray, time: np.ndarray,
) -> None:
    if seed_len[i] > 0:  # reset(seed=s): a fresh generator (gymnasium's seeding.np_random)
        ent_len[i] = seed_len[i]
        entropy[i, :] = seed_next[i, :]
        seed_len[i] = 0
        seed_into(rng[i], entropy[i], ent_len[i], -1)
        spawned[i] = 0
    wp[i, :], mp[i, :], idm[i, :] = wp0, mp0, idm0
    n_t = fixed.shape[0] + int(stream[RT_COUNT])
    nt[i] = n_t
    for k in range(n_draws):
        draws[i, k] = next_double(rng[i])
    params[i, :] = base_params
    if spawn_on_reset:
        # The single env's option generator: the next child of the seed's SeedSequence
        # (its own stream; the traffic's is not consumed). mu_range draws from it.
        child = np.empty(N_RNG, dtype=np.uint64)
        seed_into(child, entropy[i], ent_len[i], spawned[i])
        spawned[i] += 1
        if mu_mode == MU_RANGE:
            params[i, P_MU] = mu[0] + (mu[1] - mu[0]) * next_double(child)
    if mu_mode == MU_SCENARIO:
        params[i, P_MU] = mu[0]
    steps[i], time[i] = 0, 0.0
    world_reset(start, fixed, stream, draws[i, :n_draws], ego[i], applied[i], params[i],
                targets[i, :n_t], mp[i], wp[i], idm[i], etas[i, :n_t], out[i])


@nb.njit(cache=True, parallel=True)
def batch_step(
    actions: np.ndarray, act_low: np.ndarray, act_high: np.ndarray, rw: np.ndarray,
    seed_next: np.ndarray, seed_len: np.ndarray, entropy: np.ndarray, ent_len: np.ndarray,
    spawned: np.ndarray, rng: np.ndarray, draws: np.ndarray, n_draws: int,
    start: np.ndarray, fixed: np.ndarray, stream: np.ndarray, base_params: np.ndarray,
    mu_mode: int, mu: np.ndarray, spawn_on_reset: bool, wp0: np.ndarray, mp0: np.ndarray,
    idm0: np.ndarray, wp: np.ndarray, mp: np.ndarray, idm: np.ndarray, ego: np.ndarray,
    applied: np.ndarray, params: np.ndarray, targets: np.ndarray, nt: np.ndarray,
    etas: np.ndarray, noise: np.ndarray, command: np.ndarray, work: np.ndarray,
    out: np.ndarray, steps: np.ndarray, time: np.ndarray, pending: np.ndarray,
    tail: np.ndarray, obs_low: np.ndarray, obs_high: np.ndarray, obs: np.ndarray,
    reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
    input_clipped: np.ndarray, was_reset: np.ndarray, resets_only: bool,
) -> None:
    """One VectorEnv step of every world (next-step autoreset: the ``pending`` worlds are
    reset); ``actions`` (n, 2) finite where not pending. With ``resets_only`` only the pending
    worlds are touched (VectorEnv.reset: one kernel for both, one compilation)."""
    for i in nb.prange(actions.shape[0]):
        if resets_only and not pending[i]:
            continue
        if pending[i]:
            _reset_world(i, seed_next, seed_len, entropy, ent_len, spawned, rng, draws,
                         n_draws, start, fixed, stream, base_params, mu_mode, mu,
                         spawn_on_reset, wp0, mp0, idm0, wp, mp, idm, ego, applied, params,
                         targets, nt, etas, out, steps, time)
            pending[i] = False
            was_reset[i] = True
            input_clipped[i] = False
            reward[i], terminated[i], truncated[i] = 0.0, False, False
        else:
            was_reset[i] = False
            # The single env's step: clip, merge_env.actions' affine map, the effort term's
            # squared norm, then the world kernel with this step's noise.
            a0, a1 = np.float64(actions[i, 0]), np.float64(actions[i, 1])
            c0, c1 = min(max(a0, -1.0), 1.0), min(max(a1, -1.0), 1.0)
            input_clipped[i] = c0 != a0 or c1 != a1
            command[i, 0] = act_low[0] + 0.5 * (c0 + 1.0) * (act_high[0] - act_low[0])
            command[i, 1] = act_low[1] + 0.5 * (c1 + 1.0) * (act_high[1] - act_low[1])
            n_t = nt[i]
            for j in range(n_t):
                noise[i, j, 0] = standard_normal(rng[i])
                noise[i, j, 1] = standard_normal(rng[i])
            steps[i] += 1
            world_step(ego[i], applied[i], command[i], c0 * c0 + c1 * c1, params[i],
                       targets[i, :n_t], noise[i, :n_t], steps[i], wp[i], mp[i], idm[i], rw,
                       work[i], etas[i, :n_t], out[i])
            time[i] += wp[i, WP_DT]
            reward[i] = out[i, O_REWARD]
            terminated[i] = out[i, O_TERMINATED] != 0.0
            truncated[i] = out[i, O_TRUNCATED] != 0.0
            pending[i] = terminated[i] or truncated[i]
        _observe(i, ego, applied, params, targets, nt, out, wp, tail, obs_low, obs_high, obs)
