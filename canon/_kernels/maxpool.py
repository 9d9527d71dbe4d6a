"""Numba kernels for the arg-max over the points of per-point features.

``h`` (b, n, c) holds c features of each of n points of b clouds; the kernels write, for
every (cloud, channel), the first point index j at which h[:, j, channel] is largest. Both
loops over points keep a running maximum per channel and update it without branches, so
LLVM vectorises them across the channels (the contiguous axis).

16-bit floats (bfloat16, float16) have no numpy dtype here: their bits come in as int16.
Both formats are sign-magnitude, so key = bits for bits >= 0 and bits ^ 0x7FFF for
negative ones orders the keys as the values (−0 just below +0): the arg-max of the keys is
the arg-max of the values. NaN is not expected (the network's inputs are checked).
"""
from __future__ import annotations

import numpy as np
from numba import prange

from ._config import parallel_kernel


@parallel_kernel
def argmax_points_float(h, arg):
    """h (b, n, c) float32 / float64 contiguous -> arg (b, c) int64, the first arg-max over n."""
    b, n, c = h.shape
    for i in prange(b):
        best = h[i, 0].copy()
        a = np.zeros(c, np.int32)
        for j in range(1, n):
            jj = np.int32(j)
            for q in range(c):
                v = h[i, j, q]
                up = v > best[q]
                best[q] = v if up else best[q]
                a[q] = jj if up else a[q]
        for q in range(c):
            arg[i, q] = a[q]


@parallel_kernel
def argmax_points_bits16(h, arg):
    """h (b, n, c) int16, the bits of bfloat16 / float16 values -> arg (b, c) int64 as above."""
    b, n, c = h.shape
    for i in prange(b):
        best = np.empty(c, np.int32)
        a = np.zeros(c, np.int32)
        for q in range(c):
            v = np.int32(h[i, 0, q])
            best[q] = v ^ ((v >> 15) & 0x7FFF)
        for j in range(1, n):
            jj = np.int32(j)
            for q in range(c):
                v = np.int32(h[i, j, q])
                key = v ^ ((v >> 15) & 0x7FFF)
                up = key > best[q]
                best[q] = key if up else best[q]
                a[q] = jj if up else a[q]
        for q in range(c):
            arg[i, q] = a[q]
