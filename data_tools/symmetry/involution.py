"""The involution step: pairing a shape's vertices into an exact involution near a given map.

A self-map (each vertex's intended counterpart) is rarely an involution: images repeat and
some vertices are never hit. These functions pair the vertices so that ``sym[sym] == arange``
while each partner stays near the intended image:

- :func:`make_involution`: from a map given as embeddings (nearest rows), by sparse bipartite
  matching, a greedy pass, or a greedy pass with a local dense repair (``method``);
- :func:`_assignment_involution`: one dense minimum-cost assignment over all vertices on graph
  geodesics plus spectral distances (the intrinsic method's last step);
- :func:`_pair_by_assignment`, :func:`_cut_cycles`: a permutation under symmetric pair costs,
  cut into pairs;
- :func:`involution_stats`: how far a map is from an involution.

The given symmetry's own pairing step is :func:`data_tools.symmetry.given._given_assignment_involution`.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..spectral import nearest_rows as _nn

#: the largest mesh (vertices) on which the dense (n, n) assignments run (a few (n, n)
#: float64 arrays: 512 MB each at 8000); above it both methods pair locally instead
DENSE_MAX = 8000


def involution_stats(sym: np.ndarray, points: np.ndarray | None = None) -> dict:
    """How far ``sym`` (n,) is from an involution.

    Returns ``{"fraction": share of vertices v (with sym[v] >= 0 and sym[sym[v]] >= 0) where
    sym[sym[v]] == v, "mean_dist", "max_dist": Euclidean |P[sym[sym[v]]] - P[v]| over those
    vertices, divided by sqrt(area) if the caller passes normalised points}`` (the distances
    only when ``points`` is given).
    """
    sym = np.asarray(sym, np.int64)
    ok = sym >= 0
    ok[ok] = sym[sym[ok]] >= 0
    v = np.flatnonzero(ok)
    back = sym[sym[v]]
    out = {"fraction": float((back == v).mean()) if len(v) else 1.0}
    if points is not None and len(v):
        d = np.linalg.norm(np.asarray(points)[back] - np.asarray(points)[v], axis=1)
        out.update(mean_dist=float(d.mean()), max_dist=float(d.max()))
    return out


def _knn(query: np.ndarray, base: np.ndarray, k: int, chunk: int = 1024) -> np.ndarray:
    """(n, k) indices of the k nearest rows of ``base`` for each row of ``query``."""
    q = np.ascontiguousarray(query, np.float32)
    b = np.ascontiguousarray(base, np.float32)
    k = min(k, len(b))
    bb = (b * b).sum(1)
    out = np.empty((len(q), k), np.int64)
    for s in range(0, len(q), chunk):
        d = bb[None, :] - 2.0 * (q[s:s + chunk] @ b.T)
        out[s:s + chunk] = np.argpartition(d, k - 1, axis=1)[:, :k]
    return out


def _greedy_pairs(q, b, k):
    n = len(q)
    sym = np.full(n, -1, np.int64)
    free = np.arange(n)
    kk = k
    while len(free):
        m = len(free)
        J = free[_knn(q[free], b[free], min(kk, m))]
        kq = J.shape[1]
        I = np.repeat(free, kq)
        J = J.ravel()
        cost = ((q[I] - b[J]) ** 2).sum(1) + ((q[J] - b[I]) ** 2).sum(1)
        for t in np.argsort(cost, kind="stable"):
            i, j = I[t], J[t]
            if sym[i] < 0 and sym[j] < 0:
                sym[i] = j
                sym[j] = i
        left = free[sym[free] < 0]
        if len(left) == len(free) or kq == m:
            sym[left] = left
            break
        free = left
        kk *= 2
    return sym


def _cut_cycles(perm: np.ndarray, pair_cost) -> np.ndarray:
    """Involution from a permutation: 2-cycles kept, each longer cycle cut into consecutive
    pairs (the cheaper of the two ways under ``pair_cost(a, b)``), an odd one leaving one
    fixed point."""
    m = len(perm)
    out = np.full(m, -1, np.int64)
    seen = np.zeros(m, bool)
    for s0 in range(m):
        if seen[s0]:
            continue
        cyc = [s0]
        seen[s0] = True
        j = perm[s0]
        while j != s0:
            cyc.append(j)
            seen[j] = True
            j = perm[j]
        cyc = np.asarray(cyc)
        L = len(cyc)
        if L == 1:
            out[s0] = s0
            continue
        best = None
        for off in ((0,) if L == 2 else (0, 1)):
            c2 = np.roll(cyc, -off)
            a_, b_ = c2[0:L - 1:2], c2[1:L:2]
            tot = pair_cost(a_, b_).sum()
            if best is None or tot < best[0]:
                best = (tot, a_, b_, c2[-1] if L % 2 else None)
        _, a_, b_, odd = best
        out[a_] = b_
        out[b_] = a_
        if odd is not None:
            out[odd] = odd
    return out


def _sq_dists(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) squared Euclidean distances between the rows of a and b."""
    return np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T, 0.0)


def _local_pairs(q: np.ndarray, b: np.ndarray, k: int, k_repair: int) -> np.ndarray:
    """``method="local"`` of :func:`make_involution`: mutual pairs of the map kept, the rest
    paired greedily among each vertex's k candidates nearest its image, and what that leaves
    unpaired repaired by a dense minimum-cost assignment over the leftovers, the
    ``k_repair`` vertices nearest each leftover's image and its own position, and the
    partners of all those (so the pairs it breaks are re-made within the same set)."""
    from scipy.optimize import linear_sum_assignment

    n = len(q)
    ar = np.arange(n)
    sym = np.full(n, -1, np.int64)
    T = _nn(q, b)
    mutual = T[T] == ar
    sym[mutual] = T[mutual]
    if b.shape[1] <= 6:
        from scipy.spatial import cKDTree

        tree = cKDTree(b)

        def knn(x, kk):
            kk = min(kk, n)
            return tree.query(x, k=kk)[1].reshape(len(x), kk).astype(np.int64)
    else:
        def knn(x, kk):
            return _knn(x, b, kk)

    def pair_cost(i, j):
        return ((q[i] - b[j]) ** 2).sum(-1) + ((q[j] - b[i]) ** 2).sum(-1)

    free = np.flatnonzero(sym < 0)
    if len(free):
        J = knn(q[free], k)
        I = np.repeat(free, J.shape[1])
        J = J.ravel()
        for t in np.argsort(pair_cost(I, J), kind="stable"):
            i, j = I[t], J[t]
            if i != j and sym[i] < 0 and sym[j] < 0:
                sym[i] = j
                sym[j] = i
    left = np.flatnonzero(sym < 0)
    if len(left):
        U = np.unique(np.concatenate([left, knn(q[left], k_repair).ravel(),
                                      knn(b[left], k_repair).ravel()]))
        Up = sym[U]
        U = np.unique(np.concatenate([U, Up[Up >= 0]]))  # closed under the current pairing
        qU, bU = q[U], b[U]
        D = _sq_dists(qU, bU)
        C = D + D.T  # C[a, b] = pair_cost(U[a], U[b]); symmetric, the diagonal = fixed points
        r, c = linear_sum_assignment(C)
        perm = np.empty(len(U), np.int64)
        perm[r] = c
        sym[U] = U[_cut_cycles(perm, lambda a_, b_: pair_cost(U[a_], U[b_]))]
    return sym


def make_involution(query: np.ndarray, base: np.ndarray, k: int = 16,
                    keep_mutual: bool = True, method: str = "matching",
                    k_repair: int = 8) -> np.ndarray:
    """An involution (a permutation with sym[sym] == arange) from a map given as embeddings.

    query, base: (n, d); the map sends v to the vertex whose ``base`` row is nearest to
    ``query[v]``. Mutual pairs of that map (i -> j and j -> i) are kept. The other vertices
    are matched among themselves: the pair {i, j} costs ``c_ij = |query_i - base_j|^2 +
    |query_j - base_i|^2`` (symmetric; a fixed point i costs ``c_ii``); over each vertex's k
    nearest candidates (both ways) and the fixed points, a minimum-cost permutation is found
    (``scipy.sparse.csgraph.min_weight_full_bipartite_matching``); as the costs are symmetric
    its 2-cycles are pairs, and each longer cycle is cut into consecutive pairs (the cheaper of
    the two ways), an odd one leaving one fixed point. Returns sym: (n,) int64.

    ``method="greedy"``: the pairs {i, j} over each vertex's k nearest candidates are taken
    in order of cost while both ends are free, the candidates of what is left widened (k
    doubled) until every vertex is paired; fast, but the last vertices can be paired with
    far ones. ``method="local"``: mutual pairs kept, the greedy pass once (k candidates), then
    the leftovers repaired by a dense minimum-cost assignment (``linear_sum_assignment``) over
    a neighbourhood of them (:func:`_local_pairs`, ``k_repair``); no long jumps; 1-20 s on a
    5000-vertex mesh (the dense assignment grows with what the greedy pass leaves unpaired).
    ``method="matching"`` (sparse bipartite matching) can take many minutes on a mesh.
    """
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    q = np.asarray(query, np.float64)
    b = np.asarray(base, np.float64)
    n = len(q)
    sym = np.full(n, -1, np.int64)
    if n == 0:
        return sym
    if method == "greedy":
        return _greedy_pairs(q, b, k)
    if method == "local":
        return _local_pairs(q, b, min(k, n), k_repair)
    T = _nn(q, b)
    mutual = (T[T] == np.arange(n)) & keep_mutual
    sym[mutual] = T[mutual]
    rest = np.flatnonzero(~mutual)
    m = len(rest)
    if m == 0:
        return sym
    qr, br = q[rest], b[rest]
    J = _knn(qr, br, k)
    kk = J.shape[1]
    I = np.repeat(np.arange(m), kk)
    J = J.ravel()
    ar = np.arange(m)
    key = np.unique(np.concatenate([I * m + J, J * m + I, ar * m + ar]))
    I, J = key // m, key % m

    def pair_cost(i, j):
        return ((qr[i] - br[j]) ** 2).sum(-1) + ((qr[j] - br[i]) ** 2).sum(-1)

    w = pair_cost(I, J)
    w = w + 1e-9 * max(float(w.max()), 1e-30) + 1e-300  # explicit zeros would drop edges
    r, c = min_weight_full_bipartite_matching(sp.csr_matrix((w, (I, J)), shape=(m, m)))
    perm = np.empty(m, np.int64)
    perm[r] = c
    out = _cut_cycles(perm, pair_cost)
    sym[rest] = rest[out]
    return sym


def _assignment_involution(graph: sp.csr_matrix, query: np.ndarray, base: np.ndarray,
                           T: np.ndarray) -> np.ndarray:
    """An involution near a self-map, by one dense minimum-cost assignment over all vertices.

    graph: (n, n) mesh edge graph (edge lengths); query, base: (n, d) spectral embeddings,
    the map sending v to the vertex whose ``base`` row is nearest ``query[v]``; T: (n,) that
    map (v -> T[v]). Sending v to j costs ``a[v, j] = g(T v, j) / mean(g) + |query_v -
    base_j|^2 / mean(|.|^2)``, g the graph geodesic distance: the geodesic term keeps the
    partner near the map's image on the surface (squared spectral distances saturate a short
    way off, so alone they let the pairing jump across the shape), the spectral term keeps
    the map's local confidence. Pairing {v, j} costs ``a[v, j] + a[j, v]`` (symmetric); the
    minimum-cost permutation under it (``linear_sum_assignment``) is made an involution by
    :func:`_cut_cycles`. Returns sym: (n,) int64. Dense: a few (n, n) float64 arrays, for
    meshes up to a few thousand vertices (5000 vertices: 200 MB each, 2-20 s).

    An exact involution cannot follow a map whose images crowd some regions and miss others
    (on FAUST_r the raw map leaves a quarter of the vertices unhit, and the meshes are not
    sampled symmetrically); the assignment spreads that mismatch at the least cost instead
    of leaving it to the last vertices, which a local repair pairs far away.
    """
    from scipy.sparse.csgraph import dijkstra

    geod = dijkstra(graph)[np.asarray(T, np.int64)]  # geod[v, j] = g(T v, j)
    geod /= max(float(geod.mean()), 1e-30)
    spec = _sq_dists(np.asarray(query, np.float64), np.asarray(base, np.float64))
    a = geod + spec / max(float(spec.mean()), 1e-30)
    del geod, spec
    return _pair_by_assignment(a)


def _pair_by_assignment(a: np.ndarray) -> np.ndarray:
    """Involution from directed costs a: (m, m), a[i, j] the cost of sending i to j.

    Pairing {i, j} costs ``a[i, j] + a[j, i]`` (a fixed point i: ``2 a[i, i]``); the
    minimum-cost permutation under that symmetric cost (``linear_sum_assignment``) is cut
    into pairs by :func:`_cut_cycles`. Returns (m,) int64; holds one more (m, m) float64.
    """
    from scipy.optimize import linear_sum_assignment

    cost = a + a.T
    r, c = linear_sum_assignment(cost)
    perm = np.empty(len(cost), np.int64)
    perm[r] = c
    return _cut_cycles(perm, lambda i, j: cost[i, j])


def _auction_kernel():
    """The compiled auction (numba, cached on disk next to this module)."""
    global _AUCTION
    if _AUCTION is None:
        import numba

        @numba.njit(cache=True, nogil=True)
        def auction(indptr, indices, cost, price, eps_start, eps_end, factor, cap):
            """Minimum-cost permutation over a sparse cost (csr rows, every row holding an
            entry, a perfect matching among them): epsilon-scaling Gauss-Seidel auction
            from ``price`` (n,) float64, updated in place. The total is within n * eps_end
            of the optimum. Returns assign (row -> col), (n,) int64."""
            n = len(indptr) - 1
            owner = np.full(n, -1, np.int64)
            assign = np.full(n, -1, np.int64)
            stack = np.empty(n, np.int64)
            eps = eps_start
            while True:
                owner[:] = -1
                assign[:] = -1
                top = n
                for i in range(n):
                    stack[i] = n - 1 - i
                while top > 0:
                    top -= 1
                    i = stack[top]
                    best = np.inf
                    second = np.inf
                    bj = -1
                    for e in range(indptr[i], indptr[i + 1]):
                        v = cost[e] + price[indices[e]]
                        if v < best:
                            second = best
                            best = v
                            bj = indices[e]
                        elif v < second:
                            second = v
                    if second == np.inf:
                        second = best + cap
                    price[bj] += second - best + eps
                    old = owner[bj]
                    owner[bj] = i
                    assign[i] = bj
                    if old >= 0:
                        assign[old] = -1
                        stack[top] = old
                        top += 1
                if eps <= eps_end:
                    break
                eps = max(eps / factor, eps_end)
            return assign

        _AUCTION = auction
    return _AUCTION


_AUCTION = None


def _sparse_pair_by_assignment(C: sp.csr_matrix, eps_end: float) -> np.ndarray:
    """:func:`_pair_by_assignment` for sparse symmetric pair costs C: (m, m) csr, every row
    with at least one entry and a perfect matching among the entries (e.g. the diagonal
    present). The minimum-cost permutation over the entries is found by an epsilon-scaling
    auction (Bertsekas; Gauss-Seidel bids, eps divided by 6 a phase down to ``eps_end``: the
    total cost is within ``m * eps_end`` of the optimum over these entries), then cut into
    pairs by :func:`_cut_cycles`. Returns (m,) int64."""
    C = sp.csr_matrix(C)
    C.sort_indices()
    cap = max(float(C.data.max()), 1e-30)
    perm = _auction_kernel()(C.indptr.astype(np.int64), C.indices.astype(np.int64),
                             C.data.astype(np.float64), np.zeros(C.shape[0]), cap / 4,
                             max(eps_end, 1e-12 * cap), 6.0, cap)
    m = len(perm)
    row_cost = np.asarray(C[np.arange(m), perm]).ravel()  # pairs cut from a cycle are its edges

    def pair_cost(i, j):
        return row_cost[i]

    return _cut_cycles(perm, pair_cost)
