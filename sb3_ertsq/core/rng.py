"""A small counter-free PRNG (xoshiro256**) whose whole state is one int64 array.

The learning kernels draw every random number from such a state array, so a model's randomness is saved
and restored with its other arrays (bit-exact save/load and seeded determinism), and two models never share
a hidden global generator (numba's ``np.random`` state is per-thread and cannot be saved).

State layout: ``int64[4]``; the kernels reinterpret it as ``uint64`` bits.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from sb3_ertsq.core.validation import check_seed

RNG_STATE_SIZE = 4

_DOUBLE_UNIT = 1.0 / 9007199254740992.0  # 2**-53


@nb.njit(cache=True, error_model="numpy")
def _rotl(x: np.uint64, k: int) -> np.uint64:
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@nb.njit(cache=True, error_model="numpy")
def next_uint64(state: np.ndarray) -> np.uint64:
    """Advance the xoshiro256** state in place and return 64 random bits."""
    # Words are loaded one by one: a ``state.view(np.uint64)`` is not optimized away behind nested njit calls
    # and made each draw ~30x slower. int64 <-> uint64 casts keep the bits.
    s0, s1, s2, s3 = np.uint64(state[0]), np.uint64(state[1]), np.uint64(state[2]), np.uint64(state[3])
    result = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    state[0], state[1], state[2], state[3] = np.int64(s0), np.int64(s1), np.int64(s2), np.int64(s3)
    return result


@nb.njit(cache=True, error_model="numpy")
def uniform(state: np.ndarray) -> float:
    """A float in [0, 1) with 53 random bits."""
    return float(next_uint64(state) >> np.uint64(11)) * _DOUBLE_UNIT


@nb.njit(cache=True, error_model="numpy")
def randint(state: np.ndarray, n: int) -> int:
    """An integer uniformly drawn from [0, n), n >= 1."""
    # Multiply-shift on 53 bits: bias below 2**-40 for the sizes used here.
    return min(int(uniform(state) * n), n - 1)


def seed_state(seed: int | None) -> np.ndarray:
    """A fresh state from ``seed`` (SplitMix64 expansion, as the xoshiro authors recommend).

    ``None`` draws the seed from the operating system's entropy.
    """
    seed = check_seed(seed)
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % (1 << 64))  # type: ignore[operator]
    mask = (1 << 64) - 1
    x = int(seed) & mask
    words = []
    for _ in range(RNG_STATE_SIZE):
        x = (x + 0x9E3779B97F4A7C15) & mask
        z = x
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        words.append(z ^ (z >> 31))
    return np.array(words, dtype=np.uint64).view(np.int64).copy()
