"""Numba kernel of :class:`skydock.rng.EpisodeStreams`: one step's noise of many rows in one call.

Per row ``i`` and word column ``j``: SplitMix64 of ``key[i, stream[j]] + (step[i] * width[j]
+ local[j] + 1) * GAMMA`` (as :func:`skydock.rng.counter_words`), split into two 24-bit
halves; the first ``n_normal`` columns become two standard normals (Box-Muller), the others
two uniforms in [0, 1), in float32 arithmetic (a float64 world gets the same values). Value ``v = 2 j + h`` of row ``i`` goes to ``out[base[v] + i *
stride[v]]`` (the flat buffer holding every block in its final C layout; ``base < 0``: a
padding value, dropped). ``nogil``: it runs on the prefetch worker thread beside the
simulator. ``cache=True``: compiled once per machine (``__pycache__``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@numba.njit(cache=True, nogil=True)
def fill_noise(
    rows: np.ndarray,
    keys: np.ndarray,
    step: np.ndarray,
    col_stream: np.ndarray,
    col_local: np.ndarray,
    col_width: np.ndarray,
    n_normal: int,
    base: np.ndarray,
    stride: np.ndarray,
    out: np.ndarray,
) -> None:
    one = np.uint64(1)
    s30, s27, s31 = np.uint64(30), np.uint64(27), np.uint64(31)
    s40, s8 = np.uint64(40), np.uint64(8)
    lo24 = np.uint64(0xFFFFFF)
    # float32 arithmetic (the values have 24-bit resolution anyway): ~1.7x faster than float64
    scale = np.float32(2.0**-24)
    half, minus_two = np.float32(0.5), np.float32(-2.0)
    angle = np.float32(2.0 * math.pi * 2.0**-24)
    for k in range(rows.shape[0]):
        i = rows[k]
        for j in range(col_stream.shape[0]):
            c = np.uint64(step[i] * col_width[j] + col_local[j]) + one
            x = keys[i, col_stream[j]] + c * _GAMMA
            x ^= x >> s30
            x *= _M1
            x ^= x >> s27
            x *= _M2
            x ^= x >> s31
            hi = np.float32(x >> s40)  # top 24 bits
            lo = np.float32((x >> s8) & lo24)  # bits 8..31
            if j < n_normal:
                r = math.sqrt(minus_two * math.log((hi + half) * scale))  # (0, 1): the log is finite
                a = lo * angle
                v0, v1 = r * math.cos(a), r * math.sin(a)
            else:
                v0, v1 = hi * scale, lo * scale  # type: ignore[assignment]
            b0 = base[2 * j]
            if b0 >= 0:
                out[b0 + i * stride[2 * j]] = v0
            b1 = base[2 * j + 1]
            if b1 >= 0:
                out[b1 + i * stride[2 * j + 1]] = v1
