"""Numba kernels for soft maps S(A, B) @ F, one block of rows of A at a time.

S(A, B)_ij = exp(-d_ij) / sum_l exp(-d_il), d_ij = |A_i - B_j|_2.

Each of numba's threads takes a contiguous share of the rows of A and walks it in blocks of
r rows: P = A_blk @ B.T by BLAS (``np.dot``, single-threaded inside the thread), then the
rows of P are turned into distances, soft-max weights and the row-wise products, so only
r x m scratch per thread ever exists and a whole pass is one parallel region (the BLAS
products of the backward pass, W B and W^T A, are formed per block the same way; column
sums go to per-thread slabs, so no two threads write one place).

d_ij^2 = |a|^2 + |b|^2 - 2 a.b loses digits when d_ij is small against |a| + |b|; pairs with d^2 < tau (|a|^2 + |b|^2) ("near
pairs") are therefore recomputed from coordinate differences, and in the backward pass their
gradient terms are kept out of the BLAS products (whose cancellation error would be
multiplied by 1 / d_ij) and summed exactly instead.

Gradients, with logit_ij = -d_ij, G = dL/dOut and W_ij = -dL/dlogit_ij / d_ij:
    dL/dlogit_ij = S_ij (G_i . F_j - G_i . Out_i)
    dA_i = sum_j W_ij (A_i - B_j) = (sum_j W_ij) A_i - (W B)_i
    dB_j = sum_i W_ij (B_j - A_i) = (sum_i W_ij) B_j - (W^T A)_j
    dF   = S^T G
W_ij = 0 where d_ij < eps (|.| is not differentiable at 0; this picks the zero subgradient).

exp is evaluated by :func:`exp_nonpos`, a vectorisable exp for arguments <= 0 (numba's
math.exp is a scalar libm call here, which would cost more than the rest of the kernel).
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange, types
from numba.extending import overload

from ._config import FASTMATH, fast_helper, fast_inline, parallel_kernel
from ._intrinsics import fmax, fmin, pow2

# Relative threshold on d^2 / (|a|^2 + |b|^2) below which d^2 is recomputed from differences:
# sqrt(unit roundoff), so that the error of d for the other pairs is O(u^(3/4) |a|).
TAU = {np.dtype(np.float32): 2.5e-4, np.dtype(np.float64): 1e-8}

# exp(x), x <= 0: x = n ln2 + r with |r| <= ln2 / 2 (ln2 split in a hi part exact in a few
# bits and a lo part, Cody & Waite), exp(r) by its Taylor polynomial (degree 7 / 13: error
# below one unit in the last place), 2^n built from its bits. Below _MIN the result would be
# subnormal (slow on x86, and negligible in a soft-max whose largest term is 1): it is
# flushed to 0.
_LOG2E_F32 = np.float32(1.4426950408889634)
_LN2_HI_F32 = np.float32(0.693359375)
_LN2_LO_F32 = np.float32(-2.12194440e-4)
_MIN_F32 = np.float32(-86.0)
_HALF_F32 = np.float32(0.5)
_ZERO_F32 = np.float32(0.0)
_TAYLOR_F32 = tuple(np.float32(1.0 / math.factorial(i)) for i in range(8))

_LOG2E_F64 = 1.4426950408889634
_LN2_HI_F64 = 6.93147180369123816490e-01
_LN2_LO_F64 = 1.90821492927058770002e-10
_MIN_F64 = -707.0
_TAYLOR_F64 = tuple(1.0 / math.factorial(i) for i in range(14))


def exp_nonpos(x):
    """exp(x) for x <= 0 (x > 0 is clamped to 0); 0 below about -86 (float32) / -707."""
    return math.exp(min(x, 0.0)) if x >= _MIN_F64 else 0.0


# No "reassoc": it would fold (x - n hi) - n lo into x - n (hi + lo) and lose the split.
_EXP_FLAGS = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"} if FASTMATH else False


@overload(exp_nonpos, jit_options={"fastmath": _EXP_FLAGS})
def _exp_nonpos_jit(x):
    if isinstance(x, types.Float) and x.bitwidth == 32:
        c0, c1, c2, c3, c4, c5, c6, c7 = _TAYLOR_F32

        def impl32(x):
            xc = fmin(fmax(x, _MIN_F32), _ZERO_F32)
            fn = np.floor(xc * _LOG2E_F32 + _HALF_F32)
            r = (xc - fn * _LN2_HI_F32) - fn * _LN2_LO_F32
            p = c0 + r * (c1 + r * (c2 + r * (c3 + r * (c4 + r * (c5 + r * (c6 + r * c7))))))
            v = p * pow2(fn)
            return v if x >= _MIN_F32 else _ZERO_F32

        return impl32
    if isinstance(x, types.Float) and x.bitwidth == 64:
        c = _TAYLOR_F64

        def impl64(x):
            xc = fmin(fmax(x, _MIN_F64), 0.0)
            fn = np.floor(xc * _LOG2E_F64 + 0.5)
            r = (xc - fn * _LN2_HI_F64) - fn * _LN2_LO_F64
            p = c[13]
            p = c[12] + r * p
            p = c[11] + r * p
            p = c[10] + r * p
            p = c[9] + r * p
            p = c[8] + r * p
            p = c[7] + r * p
            p = c[6] + r * p
            p = c[5] + r * p
            p = c[4] + r * p
            p = c[3] + r * p
            p = c[2] + r * p
            p = c[1] + r * p
            p = c[0] + r * p
            v = p * pow2(fn)
            return v if x >= _MIN_F64 else 0.0

        return impl64
    return None


@parallel_kernel
def exp_nonpos_array(x, out):
    """out[i] = exp_nonpos(x[i]) (for tests)."""
    for i in prange(x.shape[0]):
        out[i] = exp_nonpos(x[i])


@fast_helper
def _sqdist(A, i, B, j):
    """|A_i - B_j|^2 from differences."""
    t = A[i, 0] - B[j, 0]
    acc = t * t
    for l in range(1, A.shape[1]):
        t = A[i, l] - B[j, l]
        acc += t * t
    return acc


@fast_helper
def _row_d2(Prow, ai2, b2, tau):
    """Prow (m,) = a . b_j on entry -> |a - b_j|^2 (clamped at 0); returns the largest
    tau (|a|^2 + |b_j|^2) - d^2, positive when the row has near pairs."""
    zero = Prow.dtype.type(0.0)
    s0 = ai2 + b2[0]
    margin = tau * s0 - fmax(s0 - (Prow[0] + Prow[0]), zero)
    for j in range(Prow.shape[0]):
        s = ai2 + b2[j]
        p = Prow[j]
        d2 = fmax(s - (p + p), zero)
        Prow[j] = d2
        margin = fmax(margin, tau * s - d2)
    return margin


@fast_inline
def _forward_row(Prow, A, i, B, a2, b2, FT, tau, out, lse):
    m = Prow.shape[0]
    d = FT.shape[0]
    zero = Prow.dtype.type(0.0)
    one = Prow.dtype.type(1.0)
    ai2 = a2[i]
    if _row_d2(Prow, ai2, b2, tau) > zero:
        for j in range(m):
            if Prow[j] < tau * (ai2 + b2[j]):
                Prow[j] = _sqdist(A, i, B, j)
    dmin2 = Prow[0]
    for j in range(m):
        dmin2 = fmin(dmin2, Prow[j])
    dmin = math.sqrt(dmin2)
    total = zero
    for j in range(m):
        e = exp_nonpos(dmin - math.sqrt(Prow[j]))
        Prow[j] = e
        total += e
    inv = one / total
    for c in range(d):
        acc = zero
        for j in range(m):
            acc += Prow[j] * FT[c, j]
        out[i, c] = acc * inv
    lse[i] = math.log(total) - dmin


@parallel_kernel
def forward(A, B, BT, a2, b2, FT, tau, Pbuf, out, lse):
    """Forward pass: out = S(A, B) @ F and lse_i = log sum_j exp(-d_ij).

    A: (n, k), B: (m, k) and BT: (k, m) its transpose (both centred), a2: (n,) |A_i|^2,
    b2: (m,) |B_j|^2, FT: (d, m) F transposed, tau: near-pair threshold, Pbuf: (T, r, m)
    scratch, one slab per thread. Writes out: (n, d), lse: (n,).
    """
    n = A.shape[0]
    nt, r, m = Pbuf.shape
    for t in prange(nt):
        hi = (t + 1) * n // nt
        for s in range(t * n // nt, hi, r):
            e = min(s + r, hi)
            P = Pbuf[t, : e - s]
            np.dot(A[s:e], BT, P)
            for ii in range(e - s):
                _forward_row(P[ii], A, s + ii, B, a2, b2, FT, tau, out, lse)


@fast_inline
def _backward_row(Prow, Wrow, Srow, A, i, B, a2, b2, FT, G, go, lse, tau, eps2, dA, acc, dB):
    """One row of the backward pass; see :func:`backward`."""
    m = Prow.shape[0]
    d = FT.shape[0]
    k = A.shape[1]
    zero = Prow.dtype.type(0.0)
    one = Prow.dtype.type(1.0)
    ai2 = a2[i]
    for j in range(m):
        Srow[j] = Prow[j]
    has_near = _row_d2(Srow, ai2, b2, tau) > zero
    if has_near:
        # Prow becomes the near-pair mask (1 / 0) so that the loops below agree on exactly
        # which pairs are near.
        for j in range(m):
            if Srow[j] < tau * (ai2 + b2[j]):
                Srow[j] = _sqdist(A, i, B, j)
                Prow[j] = one
            else:
                Prow[j] = zero
    gi = go[i]
    for j in range(m):
        Wrow[j] = -gi
    for c in range(d):
        g = G[i, c]
        for j in range(m):
            Wrow[j] += g * FT[c, j]
    li = lse[i]
    for j in range(m):
        d2 = Srow[j]
        d2c = fmax(d2, eps2)
        inv = one / math.sqrt(d2c)
        sij = exp_nonpos(-(d2c * inv) - li)
        Srow[j] = sij
        w = -(sij * Wrow[j]) * inv
        Wrow[j] = w if d2 >= eps2 else zero
    for c in range(d):
        g = G[i, c]
        for j in range(m):
            acc[c, j] += Srow[j] * g
    for l in range(k):
        dA[i, l] = zero
    if has_near:
        # Near pairs leave the BLAS products (their W_ij can be ~1 / d_ij, and the products'
        # cancellation error would be multiplied by it) and are summed exactly here.
        for j in range(m):
            if Prow[j] != zero:
                w = Wrow[j]
                Wrow[j] = zero
                for l in range(k):
                    t = w * (A[i, l] - B[j, l])
                    dA[i, l] += t
                    dB[j, l] -= t
    total = zero
    for j in range(m):
        w = Wrow[j]
        total += w
        acc[d, j] += w
    for l in range(k):
        dA[i, l] += total * A[i, l]


@parallel_kernel
def backward(A, B, BT, a2, b2, FT, G, go, lse, tau, eps2, need_a, need_b, Pbuf, Wbuf, Sbuf,
             tmp_a, tmp_b, dA, acc, dB):
    """Backward pass (formulas in the module docstring), one parallel region.

    A, B, BT, a2, b2, FT, tau as in :func:`forward`; G: (n, d) dL/dOut, go: (n,) G_i . Out_i,
    lse: (n,) from the forward pass, eps2: squared distance below which W_ij = 0; need_a,
    need_b: whether to form the BLAS products for dA / dB. Scratch, one slab per thread t:
    Pbuf, Wbuf: (T, r, m), Sbuf: (T, m), tmp_a: (T, r, k), tmp_b: (T, m, k).
    Writes dA: (n, k) (complete when need_a); adds into acc: (T, d + 1, m), acc[t, :d] the
    thread's part of dF^T = (S^T G)^T and acc[t, d] of sum_i W_ij, and into dB: (T, m, k)
    the thread's part of -W^T A plus the near pairs' exact terms, so that
    dB = sum_t dB[t] + (sum_t acc[t, d]) B and dF = (sum_t acc[t, :d])^T.
    """
    n = A.shape[0]
    nt, r, m = Pbuf.shape
    for t in prange(nt):
        hi = (t + 1) * n // nt
        for s in range(t * n // nt, hi, r):
            e = min(s + r, hi)
            q = e - s
            P = Pbuf[t, :q]
            W = Wbuf[t, :q]
            np.dot(A[s:e], BT, P)
            for ii in range(q):
                _backward_row(P[ii], W[ii], Sbuf[t], A, s + ii, B, a2, b2, FT, G, go, lse,
                              tau, eps2, dA, acc[t], dB[t])
            if need_a:
                ta = tmp_a[t, :q]
                np.dot(W, B, ta)
                for ii in range(q):
                    for l in range(A.shape[1]):
                        dA[s + ii, l] -= ta[ii, l]
            if need_b:
                tb = tmp_b[t]
                np.dot(W.T, A[s:e], tb)
                dBt = dB[t]
                for j in range(m):
                    for l in range(A.shape[1]):
                        dBt[j, l] -= tb[j, l]
