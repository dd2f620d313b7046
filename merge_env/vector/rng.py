"""numpy's default generator, compiled: ``np.random.Generator(np.random.PCG64(SeedSequence(s)))``
(what ``gymnasium.utils.seeding.np_random(s)`` builds for ``reset(seed=s)``), one state per
world, so the batched env draws the single env's numbers inside its parallel loop.

Bit for bit numpy's (tests/test_vector_rng.py): SeedSequence's entropy mixing and
``generate_state`` (numpy/random/bit_generator.pyx), PCG64's XSL-RR 128/64 output and its
seeding (numpy/random/src/pcg64), ``random()`` (53-bit doubles) and ``standard_normal()``
(numpy's 256-layer ziggurat, numpy/random/src/distributions; its tables are the ones numba
ships for its own Generator support). A state is four uint64: the 128-bit LCG state and
increment, high word first.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.np.random._constants import fi_double, ki_double, wi_double

N_RNG = 4  # uint64 words of one generator state
(R_STATE_HI, R_STATE_LO, R_INC_HI, R_INC_LO) = range(N_RNG)
MAX_ENTROPY_WORDS = 4  # a seed < 2**128 (SeedSequence() draws 128 bits)

_U = nb.uint64
_M32 = np.uint64(0xFFFFFFFF)
_MULT_HI = np.uint64(0x2360ED051FC65DA4)  # PCG's default 128-bit multiplier
_MULT_LO = np.uint64(0x4385DF649FCCF645)
# SeedSequence's hash constants (numpy/random/bit_generator.pyx)
_INIT_A = np.uint64(0x43B0D7E5)
_MULT_A = np.uint64(0x931E8875)
_INIT_B = np.uint64(0x8B51F9DD)
_MULT_B = np.uint64(0x58F38DED)
_MIX_MULT_L = np.uint64(0xCA01F9DD)
_MIX_MULT_R = np.uint64(0x4973F715)
_POOL = 4
_NOR_R = 3.6541528853610087963519472518
_NOR_INV_R = 0.27366123732975827203338247596
_KI = ki_double.copy()
_WI = wi_double.copy()
_FI = fi_double.copy()


@nb.njit(cache=True, inline="always")
def _mulhi64(a: np.uint64, b: np.uint64) -> np.uint64:
    """High 64 bits of the 128-bit product a * b."""
    a_lo, a_hi = a & _M32, a >> _U(32)
    b_lo, b_hi = b & _M32, b >> _U(32)
    lo_lo = a_lo * b_lo
    hi_lo = a_hi * b_lo
    lo_hi = a_lo * b_hi
    hi_hi = a_hi * b_hi
    cross = (lo_lo >> _U(32)) + (hi_lo & _M32) + lo_hi
    return (hi_hi + (hi_lo >> _U(32))) + (cross >> _U(32))


@nb.njit(cache=True, inline="always")
def _step(r: np.ndarray) -> None:
    """state = state * MULT + inc (mod 2**128)."""
    s_hi, s_lo = r[R_STATE_HI], r[R_STATE_LO]
    p_lo = s_lo * _MULT_LO
    p_hi = _mulhi64(s_lo, _MULT_LO) + s_lo * _MULT_HI + s_hi * _MULT_LO
    lo = p_lo + r[R_INC_LO]
    carry = _U(1) if lo < p_lo else _U(0)
    r[R_STATE_LO] = lo
    r[R_STATE_HI] = p_hi + r[R_INC_HI] + carry


@nb.njit(cache=True)
def next_uint64(r: np.ndarray) -> np.uint64:
    """PCG64's next output: advance, then XSL-RR of the new state."""
    _step(r)
    hi, lo = r[R_STATE_HI], r[R_STATE_LO]
    v = hi ^ lo
    rot = hi >> _U(58)
    return (v >> rot) | (v << ((_U(64) - rot) & _U(63)))


@nb.njit(cache=True)
def next_double(r: np.ndarray) -> float:
    """``Generator.random()``: 53 random bits in [0, 1)."""
    return float(next_uint64(r) >> _U(11)) * (1.0 / 9007199254740992.0)


@nb.njit(cache=True)
def standard_normal(r: np.ndarray) -> float:
    """``Generator.standard_normal()`` (float64): numpy's ziggurat."""
    while True:
        b = next_uint64(r)
        idx = b & _U(0xFF)
        b >>= _U(8)
        sign = b & _U(1)
        rabs = (b >> _U(1)) & _U(0x000FFFFFFFFFFFFF)
        x = float(rabs) * _WI[idx]
        if sign & _U(1):
            x = -x
        if rabs < _KI[idx]:
            return x  # 99.3 % of draws
        if idx == 0:
            while True:
                xx = -_NOR_INV_R * np.log1p(-next_double(r))
                yy = -np.log1p(-next_double(r))
                if yy + yy > xx * xx:
                    if (rabs >> _U(8)) & _U(1):
                        return -(_NOR_R + xx)
                    return _NOR_R + xx
        elif (_FI[idx - 1] - _FI[idx]) * next_double(r) + _FI[idx] < np.exp(-0.5 * x * x):
            return x


@nb.njit(cache=True, inline="always")
def _hashmix(value: np.uint64, hash_const: np.ndarray) -> np.uint64:
    value = (value ^ hash_const[0]) & _M32
    hash_const[0] = (hash_const[0] * _MULT_A) & _M32
    value = (value * hash_const[0]) & _M32
    return value ^ (value >> _U(16))


@nb.njit(cache=True, inline="always")
def _mix(x: np.uint64, y: np.uint64) -> np.uint64:
    result = ((_MIX_MULT_L * x) - (_MIX_MULT_R * y)) & _M32
    return result ^ (result >> _U(16))


@nb.njit(cache=True)
def seed_into(r: np.ndarray, entropy: np.ndarray, n_entropy: int, spawn: int) -> None:
    """``r`` := the state of ``PCG64(SeedSequence(e))`` for the entropy words ``entropy[:n]``
    (the seed as little-endian uint32 words, :func:`entropy_words`), or with ``spawn`` >= 0 of
    that sequence's child number ``spawn`` (``SeedSequence.spawn``: spawn key ``(spawn,)``)."""
    words = np.zeros(MAX_ENTROPY_WORDS + _POOL + 1, dtype=np.uint64)
    n = n_entropy
    for i in range(n):
        words[i] = _U(entropy[i])
    if spawn >= 0:
        if n < _POOL:  # numpy pads the run entropy to the pool size before a spawn key
            n = _POOL
        words[n] = _U(spawn)
        n += 1
    hc = np.empty(1, dtype=np.uint64)
    hc[0] = _INIT_A
    pool = np.zeros(_POOL, dtype=np.uint64)
    for i in range(_POOL):
        pool[i] = _hashmix(words[i] if i < n else _U(0), hc)
    for i_src in range(_POOL):
        for i_dst in range(_POOL):
            if i_src != i_dst:
                pool[i_dst] = _mix(pool[i_dst], _hashmix(pool[i_src], hc))
    for i_src in range(_POOL, n):
        for i_dst in range(_POOL):
            pool[i_dst] = _mix(pool[i_dst], _hashmix(words[i_src], hc))
    # generate_state(4, uint64): 8 uint32 words, read as little-endian uint64 pairs
    state = np.zeros(8, dtype=np.uint64)
    h = _INIT_B
    for i in range(8):
        v = (pool[i % _POOL] ^ h) & _M32
        h = (h * _MULT_B) & _M32
        v = (v * h) & _M32
        state[i] = v ^ (v >> _U(16))
    seed_hi = state[0] | (state[1] << _U(32))
    seed_lo = state[2] | (state[3] << _U(32))
    inc_hi = state[4] | (state[5] << _U(32))
    inc_lo = state[6] | (state[7] << _U(32))
    # pcg_setseq_128_srandom_r: inc = (initseq << 1) | 1; step; state += initstate; step
    r[R_INC_HI] = (inc_hi << _U(1)) | (inc_lo >> _U(63))
    r[R_INC_LO] = (inc_lo << _U(1)) | _U(1)
    r[R_STATE_HI], r[R_STATE_LO] = _U(0), _U(0)
    _step(r)
    lo = r[R_STATE_LO] + seed_lo
    carry = _U(1) if lo < seed_lo else _U(0)
    r[R_STATE_LO] = lo
    r[R_STATE_HI] = r[R_STATE_HI] + seed_hi + carry
    _step(r)


def entropy_words(seed: int) -> np.ndarray:
    """A seed as SeedSequence reads an int: little-endian uint32 words (0 is one word)."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    if seed >= 2 ** (32 * MAX_ENTROPY_WORDS):
        raise ValueError(f"seed must be < 2**{32 * MAX_ENTROPY_WORDS}, got {seed}")
    words = []
    while True:
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
        if not seed:
            break
    return np.array(words, dtype=np.uint32)


def pcg64_state(r: np.ndarray) -> dict:
    """A compiled state as ``np.random.PCG64().state`` writes it (for tests and tools)."""
    state = (int(r[R_STATE_HI]) << 64) | int(r[R_STATE_LO])
    inc = (int(r[R_INC_HI]) << 64) | int(r[R_INC_LO])
    return {"bit_generator": "PCG64", "state": {"state": state, "inc": inc},
            "has_uint32": 0, "uinteger": 0}
