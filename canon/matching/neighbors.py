"""Exact Euclidean nearest neighbours between two point sets (any dimension).

``nearest_neighbors(A, B)[i]`` is the row of B closest to row i of A: used as
map_xy = nearest_neighbors(Phi_X, Phi_Y) (x_i -> y_{map_xy[i]}, docs/conventions.md, "Test").
Blocked brute force: a float32 BLAS product ranks the candidates, a float64 re-check on the
original coordinates picks the winner (see :mod:`canon._kernels.neighbors`), so the result
is the float64 argmin — what ``scipy.spatial.cKDTree(B).query(A)[1]`` returns, except that
exact ties (equal float64 distances, e.g. duplicate rows of B) go to the lowest index here,
while cKDTree picks any of them. :func:`nearest_neighbors_numpy` is the same search by NumPy
alone (no numba import: the command line's small runs).

:func:`csls_neighbors` is the same search with hubs penalised (the test-time option
``search="csls"``): a row of B that lies near many rows of A attracts fewer of them.
:func:`search` picks one of the two by name (:data:`SEARCHES`).
"""
from __future__ import annotations

import operator
import sys

import numpy as np

#: the map searches by name: ``"nn"`` :func:`nearest_neighbors`, ``"csls"`` :func:`csls_neighbors`
SEARCHES = ("nn", "csls")
#: neighbours in A whose mean squared distance is a row of B's hub score (chosen on FAUST_r
#: val with three models that never saw it; docs/matching.md, "Hub-corrected search")
CSLS_K = 30
# float32 entries of one distance block of hub_scores (16 MiB)
_CSLS_BLOCK = 1 << 22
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
    # numba, with its import and kernel-cache load, only once the search runs (canon match's
    # small runs use nearest_neighbors_numpy and never load it)
    import numba

    from .._kernels._blas import single_threaded_blas
    from .._kernels.neighbors import CHUNK, nearest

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


def nearest_neighbors_numpy(A, B, block_elements: int = 1 << 22) -> np.ndarray:
    """Index of the nearest row of B for every row of A: exactly
    :func:`nearest_neighbors` (the float64 argmin, ties to the lowest index
    of B), by NumPy alone, so that a command-line run does not pay numba's import and
    kernel-cache load (~1.5-4 s, more than the search itself; benchmarks/test_bench_match.py).

    The same method: both sets centred on B's mean, scaled by a power of two and rounded to
    float32; a float32 BLAS product ranks the candidates of row i (v_j = |b_j|^2 - 2 a.b_j
    within the rounding bound 2 E_i of the smallest), which are re-ranked by their float64
    squared distance on the original coordinates, summed in index order (most rows have
    one candidate: those whose runner-up is within the bound are searched in full). A (n, k), B (m, k)
    numpy arrays or torch tensors -> (n,) int64. Scratch: about ``block_elements`` float32
    values (16 MiB) plus the candidates.
    """
    A = _as_points(A, "A")
    B = _as_points(B, "B")
    if A.shape[1] != B.shape[1]:
        raise ValueError(f"nearest_neighbors: A {A.shape} and B {B.shape} differ in dimension")
    n, m, k = A.shape[0], B.shape[0], A.shape[1]
    A32, B32, b2, tol = _float32_ranking(A, B)
    A64, B64 = A.astype(np.float64, copy=False), B.astype(np.float64, copy=False)
    BT = np.ascontiguousarray(B32.T)
    r = max(64, block_elements // m)
    rows, cols = [], []
    for s in range(0, n, r):
        v = A32[s:s + r] @ BT
        v *= -2.0                      # exact; v = |b|^2 - 2 a.b (= b2 - (P + P) bit for bit)
        v += b2
        ii = np.arange(v.shape[0])
        jmin = v.argmin(axis=1)
        vmin = v[ii, jmin]
        thr = vmin + tol[s:s + r]
        v[ii, jmin] = np.inf           # the runner-up decides whether a row has other candidates
        multi = np.flatnonzero(v.min(axis=1) <= thr)
        v[ii, jmin] = vmin
        single = np.ones(v.shape[0], bool)
        single[multi] = False
        rows.append(ii[single] + s)
        cols.append(jmin[single])
        if multi.size:
            i, j = np.nonzero(v[multi] <= thr[multi, None])
            rows.append(multi[i] + s)
            cols.append(j)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    d = np.zeros(rows.size)
    for j in range(k):                 # |a - b|^2 in float64, summed in index order
        t = A64[rows, j] - B64[cols, j]
        d += t * t
    order = np.lexsort((cols, d, rows))
    rows, cols = rows[order], cols[order]
    first = np.ones(rows.size, bool)
    first[1:] = rows[1:] != rows[:-1]
    out = np.empty(n, np.int64)
    out[rows[first]] = cols[first]
    return out


def _centred_scaled(A, B):
    """(Ac, Bc, e): A (n, d) and B (m, d) centred on B's mean and multiplied by e, the power
    of two that brings the largest |coordinate| into [0.5, 1) (1 for all-equal points), as
    float64 arrays; nearest-neighbour and CSLS maps do not change under either, and float32
    copies of them neither lose digits to a common offset nor over/underflow."""
    c = B.mean(axis=0, dtype=np.float64)
    Ac, Bc = A - c, B - c
    e = 1.0
    scale = max(float(np.abs(Ac).max()), float(np.abs(Bc).max()))
    if scale > 0:
        e = float(np.ldexp(1.0, -int(np.frexp(scale)[1])))
        Ac, Bc = Ac * e, Bc * e
    return Ac, Bc, e


def _float32_ranking(A, B):
    """The float32 inputs of the candidate ranking shared by :func:`nearest_neighbors` and
    :func:`nearest_neighbors_numpy`. A (n, k), B (m, k) float arrays ->
    (A32 (n, k), B32 (m, k), b2 (m,) = |B32_j|^2, tol (n,) float32): both sets centred on B's
    mean and scaled by a power of two (neither changes the ranking, and the float64 re-check
    uses the original coordinates), so the float32 products neither lose digits to a common
    offset nor over/underflow; ``tol`` = 2 E_i, where |v_j - (|a - b_j|^2 - |a|^2)| <= E_i =
    u (k/2 + 4)(|a| + max|b|)^2 covers rounding the inputs, the BLAS dot product and the final
    subtraction, doubled for safety."""
    k = A.shape[1]
    Ac, Bc, _ = _centred_scaled(A, B)
    A32 = np.ascontiguousarray(Ac, dtype=np.float32)
    B32 = np.ascontiguousarray(Bc, dtype=np.float32)
    b2 = np.einsum("ij,ij->i", B32, B32, dtype=np.float64).astype(np.float32)
    an = np.sqrt(np.einsum("ij,ij->i", A32, A32, dtype=np.float64))
    bmax = float(np.sqrt(b2.max(initial=0.0)))
    tol = (4.0 * _U32 * (k + 8) * (an + bmax) ** 2).astype(np.float32)
    return A32, B32, b2, tol


def _as_points(X, name, fn: str = "nearest_neighbors"):
    """X as a C-contiguous float32 / float64 (n, d) array, n, d >= 1, finite; ValueErrors
    start with ``fn``, the public function that was called."""
    torch = sys.modules.get("torch")  # no torch import for numpy callers
    if torch is not None and isinstance(X, torch.Tensor):
        X = X.detach().cpu().numpy()
    X = np.asarray(X)
    if X.dtype.kind not in "fiub":
        raise ValueError(f"{fn}: {name} must be real numbers, got dtype {X.dtype}")
    if X.dtype not in (np.float32, np.float64):
        X = X.astype(np.float64)
    if X.ndim != 2:
        raise ValueError(f"{fn}: {name} must be 2-D (points, dim), got shape {X.shape}")
    if X.shape[0] == 0 or X.shape[1] == 0:
        raise ValueError(f"{fn}: {name} is empty, shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError(f"{fn}: {name} has NaN or infinite entries")
    return np.ascontiguousarray(X)


def _csls_inputs(A, B, k, fn: str):
    """The checked inputs of :func:`hub_scores` / :func:`csls_neighbors` (``fn``, named in
    every ValueError): (Ac, Bc, e) of :func:`_centred_scaled` and k as an int >= 1."""
    A = _as_points(A, "A", fn)
    B = _as_points(B, "B", fn)
    if A.shape[1] != B.shape[1]:
        raise ValueError(f"{fn}: A {A.shape} and B {B.shape} differ in dimension")
    try:
        if isinstance(k, (bool, np.bool_)):
            raise TypeError
        k = operator.index(k)
    except TypeError:
        raise ValueError(f"{fn}: k must be an integer >= 1, got {k!r}") from None
    if k < 1:
        raise ValueError(f"{fn}: k must be an integer >= 1, got {k}")
    return (*_centred_scaled(A, B), k)


def _hub_scores_scaled(Ac, Bc, k: int) -> np.ndarray:
    """:func:`hub_scores` of prepared float64 sets (:func:`_centred_scaled`): the k nearest
    rows of Ac of each row of Bc chosen by float32 distances in blocks, their mean squared
    distance recomputed in float64."""
    n, d = Ac.shape
    k = min(k, n)
    A32 = np.ascontiguousarray(Ac, dtype=np.float32)
    B32 = np.ascontiguousarray(Bc, dtype=np.float32)
    a2 = np.einsum("ij,ij->i", A32, A32, dtype=np.float64).astype(np.float32)
    b2 = np.einsum("ij,ij->i", B32, B32, dtype=np.float64).astype(np.float32)
    AT = np.ascontiguousarray(A32.T)
    rows = max(1, min(_CSLS_BLOCK // n, _CSLS_BLOCK // (k * d)))
    r = np.empty(Bc.shape[0])
    for s in range(0, Bc.shape[0], rows):
        D = B32[s:s + rows] @ AT
        D *= -2.0
        D += a2[None]
        D += b2[s:s + rows, None]
        near = np.argpartition(D, k - 1, axis=1)[:, :k]          # (rows, k) indices into A
        diff = Bc[s:s + rows, None, :] - Ac[near]                  # (rows, k, d) float64
        r[s:s + rows] = np.einsum("rkd,rkd->r", diff, diff) / k
    return r


def hub_scores(A, B, k: int = CSLS_K) -> np.ndarray:
    """r (m,) float64: the mean squared Euclidean distance from each row of B (m, d) to its
    min(k, n) nearest rows of A (n, d). A row of B with a small r lies near many rows of A
    (a hub of the A -> B search). The neighbours are chosen by float32 distances (on both
    sets centred and scaled by a power of two, :func:`_centred_scaled`; a near tie may pick
    the other of two almost equally near rows), their distances are float64."""
    Ac, Bc, e, k = _csls_inputs(A, B, k, "hub_scores")
    return _hub_scores_scaled(Ac, Bc, k) / (e * e)


def csls_neighbors(A, B, k: int = CSLS_K, nearest=None) -> np.ndarray:
    """For every row a_i of A (n, d), the row of B (m, d) that minimises

        2 |a_i - b_j|^2 - r_j,   r = :func:`hub_scores` (A, B, k),

    i.e. nearest neighbours with hubs penalised: cross-domain similarity local scaling
    (CSLS, Conneau et al. 2018, "Word translation without parallel data") on squared
    Euclidean distances (the term of a_i's own neighbourhood is constant over j and left
    out). Used as map_xy = csls_neighbors(Phi_X, Phi_Y): x_i -> y_{map_xy[i]}, like
    :func:`nearest_neighbors`. -> (n,) int64.

    Given r, the minimisation is an exact nearest-neighbour search, ``nearest`` (default
    :func:`nearest_neighbors`; any function with its contract), in d + 1 dimensions:
    |(a, 0) - (b_j, sqrt(P - r_j / 2))|^2 = |a - b_j|^2 - r_j / 2 + P with P = max r / 2,
    on both sets centred and scaled by a power of two first (which moves no argmin), so ties
    go to the lowest index of B and no coordinate range over- or underflows. Cost: two
    dense searches. Raises ValueError for wrong shapes, mismatched d, k not an integer
    >= 1, empty or non-finite input.
    """
    Ac, Bc, _, k = _csls_inputs(A, B, k, "csls_neighbors")
    half = 0.5 * _hub_scores_scaled(Ac, Bc, k)
    lift = np.sqrt(half.max() - half)
    A1 = np.hstack([Ac, np.zeros((Ac.shape[0], 1))])
    B1 = np.hstack([Bc, lift[:, None]])
    return (nearest or nearest_neighbors)(A1, B1)


def search(A, B, method: str = "nn", k: int = CSLS_K) -> np.ndarray:
    """map (n,) int64 from the rows of A (n, d) to those of B (m, d) by the search
    ``method`` (:data:`SEARCHES`): ``"nn"`` :func:`nearest_neighbors`, ``"csls"``
    :func:`csls_neighbors` with ``k``."""
    if method == "nn":
        return nearest_neighbors(A, B)
    if method == "csls":
        return csls_neighbors(A, B, k)
    raise ValueError(f"search: method must be one of {', '.join(SEARCHES)}, got {method!r}")


def describe_search(method: str = "nn", k: int = CSLS_K) -> str:
    """One line for a report's map method: how the map is read from the two embeddings."""
    if method == "nn":
        return "map_xy[i] = argmin_j |Phi_X[i] - Phi_Y[j]|"
    if method == "csls":
        return (f"map_xy[i] = argmin_j 2|Phi_X[i] - Phi_Y[j]|^2 - r_j, r_j the mean squared "
                f"distance of Phi_Y[j] to its {k} nearest Phi_X rows (CSLS, hub-corrected)")
    raise ValueError(f"describe_search: method must be one of {', '.join(SEARCHES)}, "
                     f"got {method!r}")
