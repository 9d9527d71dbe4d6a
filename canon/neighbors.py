"""Exact Euclidean nearest neighbours between two point sets (any dimension).

``nearest_neighbors(A, B)[i]`` is the row of B closest to row i of A: used as
map_xy = nearest_neighbors(Phi_X, Phi_Y) (x_i -> y_{map_xy[i]}, docs/conventions.md, "Test").
Blocked brute force: a float32 BLAS product ranks the candidates, a float64 re-check on the
original coordinates picks the winner (see :mod:`canon._kernels.neighbors`), so the result
is the float64 argmin — what ``scipy.spatial.cKDTree(B).query(A)[1]`` returns, except that
exact ties (equal float64 distances, e.g. duplicate rows of B) go to the lowest index here,
while cKDTree picks any of them.
"""
from __future__ import annotations

import sys

import numpy as np

# Rows of A per block of each thread: about this many float32 elements of scratch (4 MiB).
_BLOCK_ELEMENTS = 1 << 20
_U32 = float(np.finfo(np.float32).eps) / 2


def nearest_neighbors(A, B):
    """Index of the nearest row of B for every row of A (Euclidean, exact).

    A: (n, k), B: (m, k) numpy arrays or torch tensors (any real dtype; CUDA tensors are
    copied to the host) -> (n,) int64 numpy array with values in [0, m). Ties (equal float64
    distances) go to the lowest index of B. Scratch: about 4 MiB per thread, plus float32
    copies of A and B.
    Raises ValueError for wrong shapes, mismatched k, empty or non-finite input.
    """
    A = _as_points(A, "A")
    B = _as_points(B, "B")
    if A.shape[1] != B.shape[1]:
        raise ValueError(f"nearest_neighbors: A {A.shape} and B {B.shape} differ in dimension")
    import numba

    from ._kernels._blas import single_threaded_blas
    from ._kernels.neighbors import CHUNK, nearest

    n, m = A.shape[0], B.shape[0]
    A32, B32, b2, tol = _float32_ranking(A, B)
    out = np.empty(n, dtype=np.int64)
    nt = max(1, min(numba.get_num_threads(), n))
    r = int(min(-(-n // nt), max(16, _BLOCK_ELEMENTS // m)))
    Pbuf = np.empty((nt, r, m), dtype=np.float32)
    cmin = np.empty((nt, -(-m // CHUNK)), dtype=np.float32)
    with single_threaded_blas():
        nearest(A32, np.ascontiguousarray(B32.T), b2, tol, A, B, Pbuf, cmin, out)
    return out


def _float32_ranking(A, B):
    """The float32 inputs of the candidate ranking shared by :func:`nearest_neighbors` and
    :func:`canon.match_cli.nearest_neighbors_numpy`. A (n, k), B (m, k) float arrays ->
    (A32 (n, k), B32 (m, k), b2 (m,) = |B32_j|^2, tol (n,) float32): both sets centred on B's
    mean and scaled by a power of two (neither changes the ranking, and the float64 re-check
    uses the original coordinates), so the float32 products neither lose digits to a common
    offset nor over/underflow; ``tol`` = 2 E_i, where |v_j - (|a - b_j|^2 - |a|^2)| <= E_i =
    u (k/2 + 4)(|a| + max|b|)^2 covers rounding the inputs, the BLAS dot product and the final
    subtraction, doubled for safety."""
    k = A.shape[1]
    c = B.mean(axis=0, dtype=np.float64)
    Ac, Bc = A - c, B - c
    scale = max(float(np.abs(Ac).max()), float(np.abs(Bc).max()))
    if scale > 0:
        e = np.ldexp(1.0, -int(np.frexp(scale)[1]))
        Ac, Bc = Ac * e, Bc * e
    A32 = np.ascontiguousarray(Ac, dtype=np.float32)
    B32 = np.ascontiguousarray(Bc, dtype=np.float32)
    b2 = np.einsum("ij,ij->i", B32, B32, dtype=np.float64).astype(np.float32)
    an = np.sqrt(np.einsum("ij,ij->i", A32, A32, dtype=np.float64))
    bmax = float(np.sqrt(b2.max(initial=0.0)))
    tol = (4.0 * _U32 * (k + 8) * (an + bmax) ** 2).astype(np.float32)
    return A32, B32, b2, tol


def _as_points(X, name):
    torch = sys.modules.get("torch")  # no torch import for numpy callers
    if torch is not None and isinstance(X, torch.Tensor):
        X = X.detach().cpu().numpy()
    X = np.asarray(X)
    if X.dtype.kind not in "fiub":
        raise ValueError(f"nearest_neighbors: {name} must be real numbers, got dtype {X.dtype}")
    if X.dtype not in (np.float32, np.float64):
        X = X.astype(np.float64)
    if X.ndim != 2:
        raise ValueError(f"nearest_neighbors: {name} must be 2-D (points, dim), got shape {X.shape}")
    if X.shape[0] == 0 or X.shape[1] == 0:
        raise ValueError(f"nearest_neighbors: {name} is empty, shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError(f"nearest_neighbors: {name} has NaN or infinite entries")
    return np.ascontiguousarray(X)
