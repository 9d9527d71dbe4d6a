"""Numba kernels for exact nearest neighbours by blocked brute force.

The driver (:mod:`canon.matching.neighbors`) centres and scales both point sets and rounds them to
float32; each of numba's threads then takes a share of the rows of A and walks it in blocks,
P = A_blk @ B.T by BLAS (``np.dot``, single-threaded inside the thread). For row i, v_j = |b_j|^2 - 2 P_ij equals
|a_i - b_j|^2 - |a_i|^2 up to an error bounded by E_i (a dot-product error bound), so every
j with v_j <= min_l v_l + 2 E_i is a candidate; candidates are re-ranked by their float64
squared distance on the original coordinates, as scipy's cKDTree computes it. The winner is
the lowest index among candidates with the smallest float64 distance.
"""
from __future__ import annotations

import numpy as np
from numba import prange

from ._config import fast_inline, parallel_kernel, strict_helper
from ._intrinsics import fmin

CHUNK = 64


@strict_helper
def sqdist64(A, i, B, j):
    """|A_i - B_j|^2 in float64, summed in index order (IEEE semantics, no fast-math)."""
    acc = 0.0
    for l in range(A.shape[1]):
        t = np.float64(A[i, l]) - np.float64(B[j, l])
        acc += t * t
    return acc


@fast_inline
def _nearest_row(Prow, b2, tol, A, i, B, cm, nchunks):
    m = Prow.shape[0]
    # One pass keeps the minimum of v per chunk of columns; only the chunks that can hold a
    # candidate are read again.
    for c in range(nchunks):
        j0 = c * CHUNK
        j1 = min(j0 + CHUNK, m)
        v0 = b2[j0] - (Prow[j0] + Prow[j0])
        for j in range(j0, j1):
            p = Prow[j]
            v0 = fmin(v0, b2[j] - (p + p))
        cm[c] = v0
    vmin = cm[0]
    for c in range(nchunks):
        vmin = fmin(vmin, cm[c])
    thr = vmin + tol
    best = 0.0
    best_j = -1
    for c in range(nchunks):
        if cm[c] <= thr:
            for j in range(c * CHUNK, min(c * CHUNK + CHUNK, m)):
                p = Prow[j]
                if b2[j] - (p + p) <= thr:
                    d = sqdist64(A, i, B, j)
                    if best_j < 0 or d < best:
                        best = d
                        best_j = j
    return best_j


@parallel_kernel
def nearest(A32, BT32, b2, tol, A, B, Pbuf, cmin, out):
    """Nearest row of B for every row of A, one parallel region.

    A32: (n, k), BT32: (k, m) float32 centred, scaled, rounded copies of A and B.T; b2: (m,)
    float32 |B̃_j|^2; tol: (n,) float32 candidate margins 2 E_i; A: (n, k), B: (m, k) the
    original coordinates (float32 or float64). Scratch per thread t: Pbuf: (T, r, m) float32,
    cmin: (T, ceil(m / CHUNK)) float32. Writes out: (n,) int64.
    """
    n = A32.shape[0]
    nt, r, m = Pbuf.shape
    nchunks = cmin.shape[1]
    for t in prange(nt):
        cm = cmin[t]
        hi = (t + 1) * n // nt
        for s in range(t * n // nt, hi, r):
            e = min(s + r, hi)
            P = Pbuf[t, : e - s]
            np.dot(A32[s:e], BT32, P)
            for ii in range(e - s):
                out[s + ii] = _nearest_row(P[ii], b2, tol[s + ii], A, s + ii, B, cm, nchunks)
