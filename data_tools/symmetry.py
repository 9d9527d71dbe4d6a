"""Left-right self-symmetry maps, as vertex involutions.

A symmetry map ``sym``: (n,) int64 over a shape's vertices, ``sym[v]`` the vertex that is the
left-right counterpart of ``v``; an involution (``sym[sym[v]] == v``) wherever both ends exist,
``-1`` where the counterpart is missing (partial shapes). Every prepared shape carries one,
computed in one of three ways, recorded in the manifest's ``symmetry`` dict:

1. ``"template-reflection"`` (synthetic humans): :func:`template_reflection` reflects a
   mirror-symmetric rest template through its sagittal plane and matches vertices. On anny's
   template it is an exact permutation involution (largest mismatch 0.0); the same permutation
   holds for every posed and reshaped body, since they share the template's connectivity.
2. ``"given"`` (FAUST_r, TOSCA_r ``*.sym.vts``): :func:`symmetry_from_samples` extends the
   symmetry given on the reference samples to every vertex through the vertex's nearest sample.
   Not an involution in general; :func:`involution_stats` measures how far from one it is.
3. ``"intrinsic"`` (no ground truth): :func:`intrinsic_symmetry` computes it from the mesh
   alone, in the Laplace-Beltrami eigenbasis (see its docstring).

Command line::

    python -m data_tools.symmetry MESH -o sym.txt          # one 0-based index per line
    python -m data_tools.symmetry --benchmark /path/FAUST_r /path/TOSCA_r

The second scores the intrinsic method against the ``*.sym.vts`` ground truth (mean geodesic
error x100 on the samples, normalised by sqrt(area); graph (Dijkstra) geodesics).
"""
from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

__all__ = [
    "template_reflection", "symmetry_from_samples", "intrinsic_symmetry", "make_involution",
    "involution_stats", "symmetry_quality", "laplace_beltrami", "main",
]

#: the largest mesh (vertices) on which the dense (n, n) assignments run (a few (n, n)
#: float64 arrays: 512 MB each at 8000); above it both methods pair locally instead
DENSE_MAX = 8000


# ----------------------------------------------------------------------------- 1. template

def template_reflection(points: np.ndarray, axis: int = 0, center: float | None = None,
                        tol: float | None = None) -> tuple[np.ndarray, float]:
    """Symmetry of a mirror-symmetric template by reflection and vertex matching.

    points: (n, 3) rest template; axis: the coordinate that the reflection negates (0 = x,
    anny's left-right axis); center: the plane's position on that axis (default: the mean of
    the coordinate's min and max). Returns ``(sym, mismatch)``: sym (n,) int64 with
    ``points[sym[v]]`` the vertex nearest to the mirror image of ``v``, and the largest distance
    between a mirrored vertex and its match. Raises ``ValueError`` when ``sym`` is not an
    involution or, with ``tol``, when the mismatch exceeds it (the template is not symmetric).
    """
    from scipy.spatial import cKDTree

    P = np.asarray(points, np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"points must be (n, 3), got {P.shape}")
    c = 0.5 * (P[:, axis].min() + P[:, axis].max()) if center is None else float(center)
    Q = P.copy()
    Q[:, axis] = 2 * c - Q[:, axis]
    dist, sym = cKDTree(P).query(Q)
    sym = sym.astype(np.int64)
    mismatch = float(dist.max())
    if not np.array_equal(sym[sym], np.arange(len(P))):
        bad = int((sym[sym] != np.arange(len(P))).sum())
        raise ValueError(f"reflection matching is not an involution ({bad} vertices): the "
                         f"template is not mirror-symmetric about axis {axis}")
    if tol is not None and mismatch > tol:
        raise ValueError(f"template is not mirror-symmetric: largest mismatch {mismatch:.3g} "
                         f"> tol {tol:.3g}")
    return sym, mismatch


# ----------------------------------------------------------------------------- 2. given

def symmetry_from_samples(n: int, corr: np.ndarray, sym_samples: np.ndarray,
                          ref_map: np.ndarray, points: np.ndarray | None = None,
                          faces: np.ndarray | None = None, dense_max: int = DENSE_MAX) -> np.ndarray:
    """Extend a symmetry given on reference samples to every vertex.

    n: number of vertices; corr: (s,) vertex of each sample (``-1`` = missing); sym_samples:
    (s,) vertex that is the counterpart of sample i (FAUST_r ``*.sym.vts`` minus one; ``-1`` =
    missing); ref_map: (n,) sample of each vertex (:func:`data_tools.shape.nearest_sample_map`).
    Returns sym: (n,) int64, ``sym[v] = sym_samples[ref_map[v]]``: the counterpart of the
    vertex's nearest sample, ``-1`` where that is missing.

    This is exact on the sample vertices and off by about the sample spacing elsewhere. It
    is *not* an involution: the samples map to vertices with repeats (5000 samples on ~5000
    vertices), so on FAUST_r ``sym[sym[v]] == v`` holds for only 33% of the vertices (worst
    shape 29%), though ``sym[sym[v]]`` is within 1.2e-2 sqrt(area) of ``v`` on average (about
    half an edge); on TOSCA_r 54% and 5.9e-3 (``python -m data_tools.symmetry --given-stats
    DIR`` measures it).

    With ``points`` (n, 3) and ``faces`` (m, 3), the result is made an exact involution
    instead (``-1`` entries stay ``-1``), by one minimum-cost assignment over the vertices
    that have a counterpart (:func:`_given_assignment_involution`): sending a sample vertex
    to j costs the graph geodesic distances from j to its samples' given counterparts, any
    other vertex to j the distance from j to its extended counterpart. An exact involution
    cannot keep every given counterpart where a mesh is not sampled symmetrically (FAUST_r
    tr_reg_028 has ~440 more vertices on one side than on the other), so some vertices
    must be paired within one side; the assignment puts that where it costs least. Against
    the given ``*.sym.vts`` it errs on the samples by 1.86 (x100, / sqrt(area), graph
    geodesics) on FAUST_r on average, worst tr_reg_028 3.31, and by 1.13 on TOSCA_r, worst
    michael9 4.19 (the greedy pairing on positions used before: 3.42, worst 7.74; 1.60, worst
    4.95), and on FAUST_r's other vertices, against their extended counterpart, by 4.62
    (greedy 7.93). Dense: (n, n) float64 costs, 5-20 s on a 5000-vertex mesh; above
    ``dense_max`` vertices (or without ``faces``) the vertices are paired greedily on
    positions instead (:func:`make_involution`, ``method="greedy"``).
    """
    corr = np.asarray(corr, np.int64)
    sym_samples = np.asarray(sym_samples, np.int64)
    ref_map = np.asarray(ref_map, np.int64)
    if sym_samples.shape != corr.shape:
        raise ValueError(f"sym_samples has {sym_samples.shape[0]} entries, corr {corr.shape[0]}")
    if ref_map.shape != (n,):
        raise ValueError(f"ref_map has shape {ref_map.shape}, expected ({n},)")
    if ref_map.size and (ref_map.min() < 0 or ref_map.max() >= len(corr)):
        raise ValueError("ref_map holds sample indices out of range")
    if sym_samples.size and sym_samples.max() >= n:
        raise ValueError(f"sym_samples holds vertex {sym_samples.max()} >= n = {n}")
    sym = sym_samples[ref_map].astype(np.int64)
    if points is None:
        return sym
    P = np.asarray(points, np.float64)
    if P.shape != (n, 3):
        raise ValueError(f"points has shape {P.shape}, expected ({n}, 3)")
    ok = np.flatnonzero(sym >= 0)  # pair only among vertices whose counterpart exists
    out = np.full(n, -1, np.int64)
    if len(ok) == 0:
        return out
    if faces is not None and len(ok) <= dense_max:
        graph = _edge_graph(P, np.asarray(faces, np.int64))
        out[ok] = ok[_given_assignment_involution(graph, ok, corr, sym_samples, sym)]
    else:
        out[ok] = ok[make_involution(P[sym[ok]], P[ok], k=8, method="greedy")]
    return out


def _given_assignment_involution(graph: sp.csr_matrix, ok: np.ndarray, corr: np.ndarray,
                                 sym_samples: np.ndarray, sym: np.ndarray) -> np.ndarray:
    """Pair the vertices ``ok`` (m,) into an involution that keeps given counterparts.

    graph: (n, n) mesh edge graph; corr, sym_samples: (s,) each sample's vertex and its given
    counterpart (``-1`` = missing); sym: (n,) the extension (counterpart of the nearest
    sample). Sending vertex ok[a] to ok[b] costs ``sum_s g(ok[b], sym_samples[s])`` over the
    samples s on ok[a] with a counterpart, or, for a vertex carrying none, ``g(ok[b],
    sym[ok[a]])`` (g the graph geodesic distance); :func:`_pair_by_assignment` pairs them.
    Returns (m,) int64, indices into ``ok``: an involution.
    """
    from scipy.sparse.csgraph import dijkstra

    n = graph.shape[0]
    has = (corr >= 0) & (sym_samples >= 0)
    targets, inv = np.unique(np.concatenate([sym_samples[has], sym[ok]]), return_inverse=True)
    D = dijkstra(graph, indices=targets)[:, ok]  # (u, m): g(target, ok[b])
    row = np.full(n, -1, np.int64)
    row[ok] = np.arange(len(ok))
    a = np.zeros((len(ok), len(ok)))
    carried = np.zeros(len(ok), bool)
    s_rows = row[corr[has]]
    s_keep = s_rows >= 0  # samples whose vertex is itself in ok
    np.add.at(a, s_rows[s_keep], D[inv[:has.sum()][s_keep]])
    carried[s_rows[s_keep]] = True
    rest = np.flatnonzero(~carried)
    a[rest] = D[inv[has.sum():][rest]]
    del D
    return _pair_by_assignment(a)


# ----------------------------------------------------------------------------- helpers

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


def _edge_graph(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    E = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = sp.csr_matrix((w, (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    return G.maximum(G.T).tocsr()


def _nn(query: np.ndarray, base: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Index of the nearest row of ``base`` for each row of ``query`` (brute force, float32)."""
    q = np.ascontiguousarray(query, np.float32)
    b = np.ascontiguousarray(base, np.float32)
    if b.shape[1] <= 6:
        from scipy.spatial import cKDTree
        return cKDTree(b).query(q)[1].astype(np.int64)
    bb = (b * b).sum(1)
    out = np.empty(len(q), np.int64)
    for s in range(0, len(q), chunk):
        out[s:s + chunk] = np.argmin(bb[None, :] - 2.0 * (q[s:s + chunk] @ b.T), axis=1)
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


def laplace_beltrami(V: np.ndarray, F: np.ndarray, k: int):
    """First k eigenpairs of the cotangent Laplacian: ``L phi = lambda M phi``.

    V: (n, 3) float64, F: (m, 3) int64. Returns ``(evals (k,), evecs (n, k) M-orthonormal,
    M (n, n) sparse Voronoi mass matrix)``, eigenvalues ascending (shift-invert Lanczos).
    """
    import igl
    from scipy.sparse.linalg import eigsh

    L = -igl.cotmatrix(V, F)
    M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
    k = min(k, len(V) - 2)
    evals, evecs = eigsh(L, k, M, sigma=-1e-8, which="LM", v0=np.ones(len(V)))
    order = np.argsort(evals)
    return np.maximum(evals[order], 0.0), evecs[:, order], M


def _hks(evals, evecs, n):
    lam = evals[1:]
    ts = np.geomspace(4 * np.log(10) / lam[-1], 4 * np.log(10) / lam[0], n)
    return (evecs[:, 1:] ** 2) @ np.exp(-np.outer(lam, ts))


def _wks(evals, evecs, n):
    lam = np.log(np.maximum(evals[1:], 1e-12))
    e = np.linspace(lam[0], lam[-1], n + 2)[1:-1]
    sig = 7 * (e[1] - e[0])
    W = np.exp(-(e[None, :] - lam[:, None]) ** 2 / (2 * sig ** 2))
    return (evecs[:, 1:] ** 2) @ W / W.sum(0)


def _project_involution(C: np.ndarray) -> np.ndarray:
    """Nearest symmetric orthogonal involution (eigenvalues +-1) to a square matrix."""
    w, Q = np.linalg.eigh((C + C.T) / 2)
    return (Q * np.where(w >= 0, 1.0, -1.0)) @ Q.T


def _zoomout(T, evecs, M, k_from, k_to, step):
    """Symmetric ZoomOut: spectral upsampling of a self-map, C kept an involution."""
    C = None
    for k in list(range(k_from, k_to, step)) + [k_to]:
        P = evecs[:, :k]
        C = _project_involution(P.T @ (M @ P[T]))
        T = _nn(P @ C, P)
    return T, C


def _two_class_threshold(x, y):
    """Split points (x, y) by a line: two linear trends fitted alternately, threshold midway."""
    thr = np.polyval(np.polyfit(x, y, 1), x)
    for _ in range(20):
        lab = y > thr
        if lab.all() or not lab.any():
            break
        pe = np.polyfit(x[lab], y[lab], 1) if lab.sum() > 2 else [0.0, y[lab].mean()]
        po = np.polyfit(x[~lab], y[~lab], 1) if (~lab).sum() > 2 else [0.0, y[~lab].mean()]
        new = (np.polyval(pe, x) + np.polyval(po, x)) / 2
        if np.allclose(new, thr):
            break
        thr = new
    return y > thr, np.abs(y - thr)


class _Geometry:
    """Per-mesh quantities the intrinsic method reuses (mesh scaled to unit area)."""

    def __init__(self, V, F, k):
        import igl

        self.area = float(igl.doublearea(V, F).sum() / 2)
        if not self.area > 0:
            raise ValueError("mesh has zero area")
        self.V = V / np.sqrt(self.area)
        self.F = F
        self.evals, self.evecs, self.M = laplace_beltrami(self.V, F, k)
        self.mass = self.M.diagonal()
        self.G = igl.grad(self.V, F)
        self.N = igl.per_face_normals(self.V, F, np.array([0.0, 0.0, 1.0]))
        self.VN = igl.per_vertex_normals(self.V, F)
        self.dA = igl.doublearea(self.V, F) / 2
        self.graph = _edge_graph(self.V, F)

    def grad(self, X):
        m = len(self.F)
        return (self.G @ X).reshape(3, m, -1).transpose(1, 0, 2)  # (m, 3, d)


def _descriptors(geo: _Geometry, n_desc: int = 8) -> np.ndarray:
    """(n, 2 n_desc) HKS and WKS, each centred and of unit L2 norm (mass matrix): functions
    any intrinsic symmetry preserves."""
    D = np.hstack([_hks(geo.evals, geo.evecs, n_desc), _wks(geo.evals, geo.evecs, n_desc)])
    D = D - (geo.M @ D).sum(0) / geo.mass.sum()
    return D / np.sqrt((geo.M @ D ** 2).sum(0))


def _orientation_operators(geo: _Geometry, k: int, n_desc: int = 8) -> list[np.ndarray]:
    """For each descriptor f of :func:`_descriptors`, the (k, k) matrix of the operator
    g -> <n x grad f, grad g> in the first k eigenfunctions (A_ij = integral of
    phi_i <n x grad f, grad phi_j>, per face), scaled to unit Frobenius norm.

    An orientation-reversing symmetry T preserves f and negates n x grad f, so its
    functional map C anticommutes with every such operator: C A = -A C (the orientation term
    of Ren, Poulenard, Wonka and Ovsjanikov, "Continuous and orientation-preserving
    correspondences via functional maps", 2018, with the sign for a reversing map).
    """
    D = _descriptors(geo, n_desc)
    H = np.cross(geo.N[:, :, None], geo.grad(D), axisa=1, axisb=1, axisc=1)  # (m, 3, d)
    P = geo.evecs[:, :k]
    Gp = geo.grad(P)                                     # (m, 3, k)
    Pf = P[geo.F].mean(1) * geo.dA[:, None]              # (m, k): face value x face area
    ops = []
    for j in range(D.shape[1]):
        A = Pf.T @ np.einsum("mc,mck->mk", H[:, :, j], Gp)
        ops.append(A / max(np.linalg.norm(A), 1e-30))
    return ops


class _ReversingFit:
    """C = argmin ||C - Z||^2 + w sum_f ||C A_f + A_f C||^2 for (kk, kk) Z: the functional map
    nearest a ZoomOut step's that anticommutes with the orientation operators (a linear
    system in vec(C), factored once per size kk)."""

    def __init__(self, ops: list[np.ndarray], weight: float):
        self.ops, self.weight, self._lu = ops, weight, {}

    def __call__(self, Z: np.ndarray) -> np.ndarray:
        from scipy.linalg import lu_factor, lu_solve

        if self.weight <= 0:
            return Z
        kk = len(Z)
        if kk not in self._lu:
            eye = np.eye(kk)
            system = np.eye(kk * kk)
            for A in self.ops:
                A = A[:kk, :kk]
                # (half) the Hessian of ||CA + AC||^2 in column-major vec(C)
                system += self.weight * (np.kron(A @ A.T, eye) + np.kron(A, A)
                                         + np.kron(A.T, A.T) + np.kron(eye, A.T @ A))
            self._lu[kk] = lu_factor(system)
        c = lu_solve(self._lu[kk], Z.reshape(-1, order="F"))
        return c.reshape(kk, kk, order="F")


def _parity_evidence(geo: _Geometry, k0: int, n_desc: int = 8):
    """Evidence per mode 1..k0-1 that the eigenfunction is even under the symmetry.

    An intrinsic symmetry T commutes with the Laplacian, so each (non-repeated) eigenfunction
    is even or odd: phi o T = s phi. Descriptors that T preserves (HKS, WKS) have no component
    on odd modes; the triple products w = n . (grad f x grad g) of two of them change sign
    under an orientation-reversing T, so they have no component on even modes. The log-ratio
    of the two energies, against a trend in log(lambda), says even or odd. Returns
    ``(even (k0-1,) bool, margin (k0-1,))``.
    """
    evals, evecs, M = geo.evals, geo.evecs, geo.M
    D = _descriptors(geo, n_desc)
    Gd = geo.grad(D)
    H = np.cross(geo.N[:, :, None], Gd, axisa=1, axisb=1, axisc=1)
    iu = np.triu_indices(D.shape[1], 1)
    Wf = np.einsum("mci,mcj->mij", H, Gd)[:, iu[0], iu[1]]  # per face
    # faces -> vertices, area-weighted
    m = len(geo.F)
    A = sp.csr_matrix((np.repeat(geo.dA, 3), (geo.F.ravel(), np.repeat(np.arange(m), 3))),
                      shape=(len(geo.V), m))
    A = sp.diags(1 / np.maximum(np.asarray(A.sum(1)).ravel(), 1e-30)) @ A
    W = A @ Wf
    W = W / np.sqrt(np.maximum((M @ W ** 2).sum(0), 1e-30))
    e = ((evecs[:, :k0].T @ (M @ D)) ** 2).sum(1)
    o = ((evecs[:, :k0].T @ (M @ W)) ** 2).sum(1)
    z = np.log10(np.maximum(e, 1e-300)) - np.log10(np.maximum(o, 1e-300))
    return _two_class_threshold(np.log(np.maximum(evals[1:k0], 1e-12)), z[1:k0])


def _orientation_score(geo: _Geometry, T: np.ndarray, k: int = 30) -> float:
    """Area-weighted mean sign of how T maps triangles: -1 orientation-reversing, +1 preserving.

    The image positions are low-pass filtered (first k eigenfunctions) so a noisy vertex map
    still has well-defined image triangles.
    """
    P = geo.evecs[:, :k]
    Y = P @ (P.T @ (geo.M @ geo.V[T]))
    F = geo.F
    n_img = np.cross(Y[F[:, 1]] - Y[F[:, 0]], Y[F[:, 2]] - Y[F[:, 0]])
    n_at = geo.VN[T[F]].sum(1)
    return float((np.sign((n_img * n_at).sum(1)) * geo.dA).sum() / geo.dA.sum())


def _distortion(geo: _Geometry, T: np.ndarray, sources: np.ndarray,
                D1: np.ndarray | None = None) -> tuple[float, float]:
    """``(distortion, displacement)`` of a self-map T over the sources s (graph geodesics):
    mean |d(s, v) - d(T s, T v)| over all vertices v, and mean d(s, T s). D1: the distances
    from the sources, if already computed."""
    from scipy.sparse.csgraph import dijkstra

    if D1 is None:
        D1 = dijkstra(geo.graph, indices=sources)
    D2 = dijkstra(geo.graph, indices=T[sources])[:, T]
    ok = np.isfinite(D1) & np.isfinite(D2)
    disp = D1[np.arange(len(sources)), T[sources]]
    return float(np.abs(D1 - D2)[ok].mean()), float(disp[np.isfinite(disp)].mean())


# ----------------------------------------------------------------------------- 3. intrinsic

def choose_candidate(cands: list[dict], distortion_slack: float = 2.0,
                     displacement_share: float = 0.85, near_identity_share: float = 0.5) -> dict:
    """The candidate self-map taken as the symmetry; each has "distortion", "displacement"
    (mean geodesic d(s, T s)) and "orientation" (-1 reversing .. +1 preserving).

    Three kinds of wrong candidates look good on one score each: the near-identity (a few
    modes flipped, most points left in place) is the most isometric of all; partial
    symmetries (legs swapped, an outstretched arm mapped onto itself) are nearly as isometric
    as the true one and as orientation-reversing, but move points less; and mixtures that
    move points far but tear the surface are not isometric. So, in order:

    1. orientation-preserving candidates that move points less than ``near_identity_share``
       of the farthest-moving one are dropped (the near-identity; a left-right symmetry
       reverses orientation and moves every limb to the other side);
    2. of the rest, those within ``distortion_slack`` times the least distortion;
    3. of those, the ones moving points at least ``displacement_share`` of the farthest
       (partial symmetries fall out here);
    4. of those, the orientation-reversing ones if any;
    5. the least distorted of what is left.

    The three shares were chosen on FAUST_r 000-079 and every other TOSCA_r shape
    (alphabetically) from the coarse candidates' errors against ``*.sym.vts``; the earlier
    rule (the farthest-moving within 1.5x the least distortion) let the near-identity win on
    8 TOSCA_r shapes. Candidates without "orientation" count as reversing.
    """
    if not cands:
        raise ValueError("no candidates to choose from")

    def orientation(c):
        return c.get("orientation", -1.0)

    far = max(c["displacement"] for c in cands)
    keep = [c for c in cands if not (orientation(c) > 0 and
                                     c["displacement"] < near_identity_share * far)] or list(cands)
    d_min = min(c["distortion"] for c in keep)
    pool = [c for c in keep if c["distortion"] <= distortion_slack * d_min]
    far = max(c["displacement"] for c in pool)
    pool = [c for c in pool if c["displacement"] >= displacement_share * far]
    pool = [c for c in pool if orientation(c) < 0] or pool
    return min(pool, key=lambda c: c["distortion"])


def _candidate_patterns(evals: np.ndarray, even: np.ndarray, margin: np.ndarray,
                        n_candidates: int = 8, degenerate_ratio: float = 1.15,
                        n_angles: int = 16) -> list[tuple[dict, np.ndarray]]:
    """Initial functional maps of the candidate symmetries on the first k0 modes.

    evals: (k,) ascending; even, margin: (k0-1,) the parity evidence of modes 1..k0-1.
    Returns ``[(description, C0 (k0, k0))]``: first up to ``n_candidates`` sign patterns
    (diagonal C0: the evidence, then its least certain modes flipped, one or two at a time;
    never the identity), described by {"flipped": [modes]}; then, for every adjacent pair of
    modes (i, i+1) with lambda_{i+1} / lambda_i < ``degenerate_ratio``, the evidence's signs
    with that 2x2 block replaced by a reflection [[cos t, sin t], [sin t, -cos t]] for
    t = 2 pi j / n_angles (j = 1 .. n_angles-1, t != pi), described by {"mixed": [i, i+1],
    "angle": t}. Near-degenerate eigenfunctions need not be even or odd one by one: the
    symmetry may map one into a mix of both (on FAUST_r's outstretched-arm pose the ground
    truth mixes modes 6 and 7, and no sign pattern got below an error of 7 there).
    """
    k0 = len(even) + 1
    base = np.where(even, 1.0, -1.0)
    order = np.argsort(margin)
    flips = [()]
    weak = order[:4]
    for r in (1, 2):
        flips += sorted(itertools.combinations(weak, r), key=lambda c: margin[list(c)].sum())
    out = []
    for fl in flips:
        s = base.copy()
        s[list(fl)] *= -1
        if (s > 0).all():
            continue  # the identity is never a candidate
        out.append(({"flipped": [int(i) + 1 for i in fl]}, np.diag(np.concatenate([[1.0], s]))))
        if len(out) >= n_candidates:
            break
    for i in range(1, k0 - 1):
        if not evals[i] > 0 or evals[i + 1] / evals[i] >= degenerate_ratio:
            continue
        for j in range(1, n_angles):
            t = 2 * np.pi * j / n_angles
            if 2 * j == n_angles:
                continue  # t = pi is the sign pattern diag(-1, 1)
            C0 = np.diag(np.concatenate([[1.0], base]))
            C0[i:i + 2, i:i + 2] = [[np.cos(t), np.sin(t)], [np.sin(t), -np.cos(t)]]
            out.append(({"flipped": [], "mixed": [i, i + 1], "angle": float(t)}, C0))
    return out


def intrinsic_symmetry(V: np.ndarray, F: np.ndarray, *, k: int = 100, k0: int = 8,
                       k_coarse: int = 30, n_candidates: int = 8, n_sub: int = 1500,
                       involution: bool = True, distortion_slack: float = 2.0,
                       degenerate_ratio: float = 1.15, orientation_weight: float = 10.0,
                       final_steps: tuple = (4, 10), dense_max: int = DENSE_MAX, seed: int = 0,
                       return_info: bool = False):
    """Left-right (orientation-reversing) intrinsic self-symmetry of a connected mesh.

    V: (n, 3) float64, F: (m, 3) int64, a connected triangle mesh (orientation consistent).
    Returns sym: (n,) int64, an involution when ``involution`` (default); with
    ``return_info``, ``(sym, info)`` where info holds the chosen sign pattern, the scores and
    the timings.

    Method (functional maps in the Laplace-Beltrami basis, mesh scaled to unit area):

    1. the first ``k`` eigenpairs of the cotangent Laplacian (libigl cotmatrix / Voronoi
       massmatrix, scipy eigsh shift-invert);
    2. an intrinsic symmetry commutes with the Laplacian, so on the first ``k0`` modes its
       functional map is (nearly) diagonal with entries +-1: even or odd eigenfunctions. The
       sign of each mode is read from descriptors: HKS/WKS (invariant under the symmetry) have
       energy only on even modes, their triple products ``n . (grad f x grad g)`` (which an
       orientation-reversing map negates) only on odd modes (:func:`_parity_evidence`);
    3. candidates (:func:`_candidate_patterns`): the least certain signs flipped, up to
       ``n_candidates`` sign patterns (never the identity), and, for each pair of adjacent
       modes whose eigenvalues lie within ``degenerate_ratio`` of each other, the evidence
       with that 2x2 block replaced by reflections at 15 angles (the symmetry may mix
       near-degenerate modes); each is upsampled by a symmetric, orientation-aware ZoomOut
       to ``k_coarse`` modes: at every step the functional map is pulled towards
       anticommuting with the operators ``g -> <n x grad f, grad g>`` of the HKS/WKS
       descriptors f (weight ``orientation_weight``, :class:`_ReversingFit`; without it,
       from even the ground truth's first 8-12 modes the upsampling drifts to an
       orientation-preserving map on FAUST's outstretched-arm pose), then projected onto the
       nearest orthogonal involution; each is scored by isometric distortion, displacement
       (graph geodesics from 32 sources) and orientation; :func:`choose_candidate` drops the
       near-identity, keeps those within ``distortion_slack`` times the least distortion that
       move points nearly as far as the farthest (partial symmetries — legs swapped, an outstretched arm mapped onto itself —
       are about as isometric as the true one but move points less), prefers the
       orientation-reversing ones, and takes the least distorted;
    4. the best candidate is upsampled to ``k`` modes by a plain symmetric ZoomOut, once per
       step size in ``final_steps``, keeping the least distorted result (the raw map T), and
       turned into an involution by one minimum-cost assignment over all vertices, pairing
       each vertex with one near its image both on the surface and in the spectral embedding
       (:func:`_assignment_involution`); on meshes above ``dense_max`` vertices, where the
       dense (n, n) costs do not fit, by :func:`make_involution` (``method="local"``) in the
       spectral embedding instead.

    Runs in about 15 s (11-44 s on FAUST_r, TOSCA_r, two at a time on 2 cores) on a
    5000-vertex mesh with single-threaded BLAS (set ``OPENBLAS_NUM_THREADS=1`` on a loaded
    machine: multi-threaded OpenBLAS can be 10-100x slower on these small problems when the
    cores are busy).

    Known limits (measured on FAUST_r, TOSCA_r): a few shapes still get a wrong,
    orientation-reversing symmetry (cat9, cat5); the head and forearms
    (near-cylindrical, little spectral detail) carry most of the residual error. An exact
    vertex involution costs accuracy where the mesh is not sampled symmetrically (FAUST_r
    tr_reg_028 has ~440 more vertices on one side than on the other): built from the ground
    truth itself (:func:`symmetry_from_samples` with faces), it errs by 1.86 (x100) on the
    FAUST_r samples on average, 3.31 on tr_reg_028. The assignment step costs on average
    0.50 (x100) over the raw map on FAUST_r and 0.61 on TOSCA_r, up to 2-4.7 on the least
    symmetrically sampled shapes (the vertices it pairs far from their image lie on the side
    with more vertices), and takes most of the run time.
    """
    import time as _time

    t0 = _time.time()
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"V must be (n, 3) and F (m, 3), got {V.shape} and {F.shape}")
    from scipy.sparse.csgraph import connected_components

    n_comp, _ = connected_components(_edge_graph(V, F), directed=False)
    if n_comp != 1:
        raise ValueError(f"mesh has {n_comp} connected components; intrinsic symmetry needs a "
                         "connected mesh")
    if len(V) < 3 * k:
        k = max(10, len(V) // 3)
    k0 = min(k0, k // 2)
    k_coarse = min(k_coarse, k)
    geo = _Geometry(V, F, k)
    t1 = _time.time()
    even, margin = _parity_evidence(geo, k0)
    base = np.where(even, 1.0, -1.0)
    patterns = _candidate_patterns(geo.evals, even, margin, n_candidates, degenerate_ratio)
    rng = np.random.default_rng(seed)
    sources = rng.choice(len(V), size=min(32, len(V)), replace=False)
    sub = np.sort(rng.choice(len(V), size=min(n_sub, len(V)), replace=False))
    from scipy.sparse.csgraph import dijkstra

    D1 = dijkstra(geo.graph, indices=sources)
    evecs = geo.evecs
    Ps = evecs[sub]
    fit = _ReversingFit(_orientation_operators(geo, k_coarse) if orientation_weight > 0 else [],
                        orientation_weight)
    cands = []
    for desc, C0 in patterns:
        # coarse symmetric ZoomOut on a vertex subsample, then extended to every vertex
        Ts = _nn(Ps[:, :k0] @ C0, Ps[:, :k0])
        C = None
        for kk in list(range(k0 + 4, k_coarse, 4)) + [k_coarse]:
            A = Ps[:, :kk]
            C = _project_involution(fit(np.linalg.solve(A.T @ A, A.T @ A[Ts])))
            Ts = _nn(A @ C, A)
        T = sub[_nn(evecs[:, :k_coarse] @ C, Ps[:, :k_coarse])]
        ori = _orientation_score(geo, T)
        dist, disp = _distortion(geo, T, sources, D1)
        cands.append({**desc, "orientation": ori, "distortion": dist, "displacement": disp,
                      "T": T})
    best = choose_candidate(cands, distortion_slack)
    t2 = _time.time()
    # the last upsampling can drift (tr_reg_061: coarse 3.4 -> 7.1 with steps of 4, 2.4 with
    # steps of 10); the schedules' results are compared by distortion, as the candidates are
    finals = [_zoomout(best["T"], evecs, geo.M, k_coarse, k, step) for step in final_steps]
    T, C = min(finals, key=lambda TC: _distortion(geo, TC[0], sources, D1)[0])
    T_raw = T
    if involution:
        P = evecs[:, :k]
        if len(V) <= dense_max:
            T = _assignment_involution(geo.graph, P @ C, P, T)
        else:
            T = make_involution(P @ C, P, k=8, method="local", k_repair=8)
    t3 = _time.time()
    if not return_info:
        return T
    info = {
        "signs": [1] + [int(x) for x in base],
        "flipped": best["flipped"],
        "mixed": best.get("mixed"), "angle": best.get("angle"),
        "candidates": [{k_: v for k_, v in c.items() if k_ != "T"} for c in cands],
        "orientation": _orientation_score(geo, T),
        "time": {"eigen": t1 - t0, "candidates": t2 - t1, "refine": t3 - t2},
        "k": k, "k0": k0,
        "map_raw": T_raw,
    }
    return T, info


# ----------------------------------------------------------------------------- quality

def symmetry_quality(V: np.ndarray, F: np.ndarray, sym: np.ndarray, n_sources: int = 32,
                     seed: int = 0) -> dict:
    """How good a symmetry map is, from the mesh alone (graph geodesics, unit-area scale).

    Returns ``{"involution": fraction with sym[sym[v]] == v, "involution_dist": mean
    |P[sym[sym[v]]] - P[v]| / sqrt(area), "distortion": mean |d(s, v) - d(sym s, sym v)| /
    sqrt(area) over n_sources random s and all v, "displacement": mean |P[sym v] - P[v]| /
    sqrt(area) (near 0 for the identity), "fixed": fraction of fixed points}``.
    """
    import igl

    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    sym = np.asarray(sym, np.int64)
    Vn = V / np.sqrt(igl.doublearea(V, F).sum() / 2)
    inv = involution_stats(sym, Vn)
    ok = np.flatnonzero(sym >= 0)
    rng = np.random.default_rng(seed)
    src = rng.choice(ok, size=min(n_sources, len(ok)), replace=False)
    from scipy.sparse.csgraph import dijkstra

    G = _edge_graph(Vn, F)
    D1 = dijkstra(G, indices=src)[:, ok]
    D2 = dijkstra(G, indices=sym[src])[:, sym[ok]]
    fin = np.isfinite(D1) & np.isfinite(D2)
    return {
        "involution": inv["fraction"],
        "involution_dist": inv.get("mean_dist", 0.0),
        "distortion": float(np.abs(D1 - D2)[fin].mean()),
        "displacement": float(np.linalg.norm(Vn[sym[ok]] - Vn[ok], axis=1).mean()),
        "fixed": float((sym[ok] == ok).mean()),
    }


# ----------------------------------------------------------------------------- benchmark

def _geodesic_pairs(G: sp.csr_matrix, a: np.ndarray, b: np.ndarray, limit: float) -> np.ndarray:
    """d(a_i, b_i) on graph G: Dijkstra from the distinct a's, bounded by ``limit`` first and
    rerun unbounded for the pairs farther than that."""
    from scipy.sparse.csgraph import dijkstra

    out = np.zeros(len(a))
    diff = a != b
    ua, inv = np.unique(a[diff], return_inverse=True)
    if len(ua) == 0:
        return out
    D = dijkstra(G, indices=ua, limit=limit)
    d = D[inv, b[diff]]
    far = ~np.isfinite(d)
    if far.any():
        ua2, inv2 = np.unique(a[diff][far], return_inverse=True)
        D2 = dijkstra(G, indices=ua2)
        d[far] = D2[inv2, b[diff][far]]
    out[diff] = d
    return out


def benchmark_shape(off_path: Path, vts_path: Path, sym_vts_path: Path, **kw) -> dict:
    """Score :func:`intrinsic_symmetry` on one shape against its ``*.sym.vts``.

    Returns {"name", "n", "error" (mean geodesic error x100 over the samples, normalised by
    sqrt(area)), "median", "near_identity" (bool), "orientation", "time"}.
    """
    from .io import read_mesh, read_vts

    V, F = read_mesh(off_path)
    corr = read_vts(vts_path, n_vertices=len(V))
    sym_gt = read_vts(sym_vts_path, n_vertices=len(V), length=len(corr))
    t = time.time()
    sym, info = intrinsic_symmetry(V, F, return_info=True, **kw)
    elapsed = time.time() - t
    import igl

    Vn = V / np.sqrt(igl.doublearea(V, F).sum() / 2)
    G = _edge_graph(Vn, F)
    err = _geodesic_pairs(G, sym[corr], sym_gt, limit=0.15)
    err_raw = _geodesic_pairs(G, info["map_raw"][corr], sym_gt, limit=0.15)
    # near-identity: the predicted counterparts are much closer to the points themselves than
    # the true counterparts are
    d_pred = np.linalg.norm(Vn[sym[corr]] - Vn[corr], axis=1).mean()
    d_true = np.linalg.norm(Vn[sym_gt] - Vn[corr], axis=1).mean()
    return {"name": Path(off_path).stem, "n": len(V), "error": 100 * float(err.mean()),
            "error_raw": 100 * float(err_raw.mean()),
            "median": 100 * float(np.median(err)), "near_identity": bool(d_pred < 0.5 * d_true),
            "orientation": info["orientation"], "time": elapsed}


def _dataset_shapes(root: Path):
    root = Path(root)
    offs = sorted((root / "off").glob("*.off"))
    if not offs:
        raise FileNotFoundError(f"{root}: no off/*.off meshes")
    for off in offs:
        vts = root / "corres" / f"{off.stem}.vts"
        sym = root / "corres" / f"{off.stem}.sym.vts"
        if vts.is_file() and sym.is_file():
            yield off, vts, sym


def _benchmark_task(paths):
    return benchmark_shape(*paths)


def run_benchmark(roots, limit: int | None = None, jobs: int = 1, out=sys.stdout) -> list[dict]:
    """Benchmark the intrinsic method on dataset folders (``off/``, ``corres/*.sym.vts``);
    prints one line per shape and a table; returns the table rows. ``jobs`` > 1 runs shapes
    in that many processes (each with single-threaded BLAS)."""
    import os

    rows = []
    pool = None
    if jobs > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        os.environ["OPENBLAS_NUM_THREADS"] = "1"  # inherited by the spawned workers
        os.environ["OMP_NUM_THREADS"] = "1"
        pool = ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"))
    for root in roots:
        root = Path(root)
        res = []
        tasks = list(_dataset_shapes(root))[:limit]
        results = pool.map(_benchmark_task, tasks) if pool else map(_benchmark_task, tasks)
        for r in results:
            res.append(r)
            print(f"  {root.name}/{r['name']}: error {r['error']:.2f} (before involution "
                  f"{r['error_raw']:.2f}) median {r['median']:.2f} "
                  f"orientation {r['orientation']:+.2f}{' NEAR-IDENTITY' if r['near_identity'] else ''} "
                  f"({r['time']:.1f} s)", file=out, flush=True)
        errs = np.array([r["error"] for r in res])
        worst = max(res, key=lambda r: r["error"])
        rows.append({"dataset": root.name, "shapes": len(res), "mean": float(errs.mean()),
                     "mean_raw": float(np.mean([r["error_raw"] for r in res])),
                     "median": float(np.median(errs)), "worst": worst["name"],
                     "worst_error": worst["error"],
                     "near_identity": int(sum(r["near_identity"] for r in res)),
                     "time": float(sum(r["time"] for r in res))})
    print("", file=out)
    print("intrinsic symmetry vs *.sym.vts: mean geodesic error x100 on the samples "
          "(graph geodesics, / sqrt(area))", file=out)
    print(f"{'dataset':<10} {'shapes':>6} {'mean':>6} {'median':>7} {'worst shape':>22} "
          f"{'#near-identity':>15} {'time':>8} {'mean before involution':>23}", file=out)
    for r in rows:
        worst = "{} ({:.1f})".format(r["worst"], r["worst_error"])
        print(f"{r['dataset']:<10} {r['shapes']:>6} {r['mean']:>6.2f} {r['median']:>7.2f} "
              f"{worst:>22} {r['near_identity']:>15} {r['time']:>7.0f}s {r['mean_raw']:>23.2f}",
              file=out, flush=True)
    if pool:
        pool.shutdown()
    return rows


def _side_counts(graph: sp.csr_matrix, anchors: np.ndarray, sym: np.ndarray,
                 n_anchors: int = 200, margin: float = 0.02) -> tuple[int, int]:
    """How many vertices lie on each side of a symmetry (an exact one has equal counts on a
    symmetrically sampled mesh). graph: (n, n) edge graph, unit-area scale; anchors: vertices
    with a counterpart; sym: (n,) the counterpart of each vertex (-1: none).

    Side function h(v) = mean over anchors a of g(v, a) - g(sym v, a) (each anchor's term
    signed so they all agree with the first), g graph geodesics: antisymmetric under the
    symmetry; vertices with h < -margin and h > margin are counted. Returns (left, right).
    """
    from scipy.sparse.csgraph import dijkstra

    ok = np.flatnonzero(sym >= 0)
    idx = np.linspace(0, len(anchors) - 1, min(n_anchors, len(anchors))).astype(np.int64)
    D = dijkstra(graph, indices=np.unique(anchors[idx]))[:, ok]
    col = np.full(len(sym), -1, np.int64)
    col[ok] = np.arange(len(ok))
    inside = col[sym[ok]] >= 0
    with np.errstate(invalid="ignore"):  # inf - inf: another connected component
        H = D[:, inside] - D[:, col[sym[ok][inside]]]  # (a, m): g(v, a) - g(sym v, a)
    H = np.where(np.isfinite(H), H, 0.0)  # no evidence across components
    H = H[np.abs(H).max(1) > 0.5 * np.abs(H).max()]  # anchors far enough from the midline
    if len(H) == 0:
        return 0, 0
    h = (H * np.sign(H @ H[0])[:, None]).mean(0)
    return int((h < -margin).sum()), int((h > margin).sum())


def given_stats(root: Path, out=sys.stdout) -> dict:
    """How far the given-symmetry extension (:func:`symmetry_from_samples`) is from an
    involution on a dataset folder; prints and returns the averages."""
    import igl

    from .io import read_mesh, read_vts
    from .shape import nearest_sample_map

    fr, md, es, eo, names = [], [], [], [], []
    for off, vts, symf in _dataset_shapes(root):
        names.append(off.stem)
        V, F = read_mesh(off)
        corr = read_vts(vts, n_vertices=len(V))
        symv = read_vts(symf, n_vertices=len(V), length=len(corr))
        ref_map = nearest_sample_map(V, corr)
        sym = symmetry_from_samples(len(V), corr, symv, ref_map)
        Vn = V / np.sqrt(igl.doublearea(V, F).sum() / 2)
        st = involution_stats(sym, Vn)
        fr.append(st["fraction"])
        md.append(st["mean_dist"])
        # the exact involution prepared datasets store, against the given counterparts on
        # the samples and against the extension on the other vertices
        inv = symmetry_from_samples(len(V), corr, symv, ref_map, points=V, faces=F)
        G = _edge_graph(Vn, F)
        ok = (corr >= 0) & (symv >= 0)
        es.append(100 * _geodesic_pairs(G, inv[corr[ok]], symv[ok], limit=0.15).mean())
        other = np.setdiff1d(np.flatnonzero(sym >= 0), corr[corr >= 0])
        line = f"  {off.stem}: involution error {es[-1]:.2f} on the samples"
        if len(other):  # on some TOSCA_r shapes every vertex is a sample
            eo.append(100 * _geodesic_pairs(G, inv[other], sym[other], limit=0.15).mean())
            line += f", {eo[-1]:.2f} on the other vertices"
        sides = _side_counts(G, corr[ok], sym)
        print(line + f"; vertices on the two sides {sides[0]} / {sides[1]}", file=out, flush=True)
    res = {"shapes": len(fr), "fraction": float(np.mean(fr)), "min_fraction": float(np.min(fr)),
           "mean_dist": float(np.mean(md)), "involution_error_samples": float(np.mean(es)),
           "involution_error_others": float(np.mean(eo)) if eo else None,
           "worst": names[int(np.argmax(es))], "worst_error": float(np.max(es))}
    print(f"{Path(root).name}: given symmetry extended to all vertices: sym[sym[v]] == v for "
          f"{100 * res['fraction']:.1f}% of vertices on average (worst shape "
          f"{100 * res['min_fraction']:.1f}%), mean |P[sym[sym[v]]] - P[v]| = "
          f"{res['mean_dist']:.2e} sqrt(area); made an exact involution it errs by "
          f"{res['involution_error_samples']:.2f} (x100, / sqrt(area), graph geodesics) on "
          f"the samples (worst {res['worst']} {res['worst_error']:.2f})"
          + (f" and by {res['involution_error_others']:.2f} on the other vertices (against "
             "their extended counterpart)" if eo else ""), file=out)
    return res


# ----------------------------------------------------------------------------- CLI

def _write_indices(path: Path, sym: np.ndarray) -> None:
    from .cache import atomic_write_bytes

    atomic_write_bytes(Path(path), ("\n".join(str(int(i)) for i in sym) + "\n").encode())


def _read_any_mesh(path: Path):
    try:
        from .io import read_mesh
    except ImportError:  # pragma: no cover - io is part of data_tools
        read_mesh = None
    if read_mesh is not None:
        return read_mesh(path)
    import igl
    V, F = igl.read_triangle_mesh(str(path))
    return np.asarray(V, np.float64), np.asarray(F, np.int64)


def main(argv=None) -> int:
    """``python -m data_tools.symmetry MESH -o sym.txt`` / ``--benchmark DIR [DIR ...]``."""
    p = argparse.ArgumentParser(
        prog="python -m data_tools.symmetry",
        description="Intrinsic left-right self-symmetry of a mesh (OFF/PLY/OBJ): writes one "
                    "0-based vertex index per line (line i: the counterpart of vertex i) and "
                    "prints how good it is. --benchmark scores the method against the "
                    "*.sym.vts ground truth of FAUST_r / TOSCA_r style folders.")
    p.add_argument("mesh", nargs="?", type=Path, help="the mesh")
    p.add_argument("-o", "--out", type=Path, help="output file (default: MESH.sym.txt)")
    p.add_argument("--benchmark", nargs="+", type=Path, metavar="DIR",
                   help="dataset folders with off/*.off and corres/*.vts, *.sym.vts")
    p.add_argument("--limit", type=int, default=None, help="benchmark: first N shapes each")
    p.add_argument("--jobs", type=int, default=1, help="benchmark: processes")
    p.add_argument("--given-stats", nargs="+", type=Path, metavar="DIR",
                   help="how far the given symmetry, extended to every vertex, is from an "
                        "involution")
    p.add_argument("--k", type=int, default=100, help="eigenfunctions (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--raw", action="store_true",
                   help="write the refined map as computed, without the step that makes it an "
                        "exact involution (closer to the true symmetry on meshes that are not "
                        "sampled symmetrically; the printed involution share says how far)")
    args = p.parse_args(argv)
    if args.benchmark:
        for d in args.benchmark:
            if not d.is_dir():
                p.error(f"{d}: not a folder")
        run_benchmark(args.benchmark, limit=args.limit, jobs=args.jobs)
        return 0
    if args.given_stats:
        for d in args.given_stats:
            given_stats(d)
        return 0
    if args.mesh is None:
        p.error("give a MESH, --benchmark DIR or --given-stats DIR")
    if not args.mesh.is_file():
        p.error(f"{args.mesh}: no such file")
    V, F = _read_any_mesh(args.mesh)
    t = time.time()
    try:
        sym, info = intrinsic_symmetry(V, F, k=args.k, seed=args.seed, return_info=True,
                                       involution=not args.raw)
    except ValueError as e:
        raise SystemExit(f"error: {args.mesh}: {e}")
    out = args.out or args.mesh.with_suffix(".sym.txt")
    _write_indices(out, sym)
    q = symmetry_quality(V, F, sym)
    print(f"{args.mesh}: {len(V)} vertices, symmetry in {time.time() - t:.1f} s -> {out}")
    print(f"  involution: sym[sym[v]] == v for {100 * q['involution']:.1f}% of vertices; "
          f"fixed points {100 * q['fixed']:.1f}%")
    print(f"  isometric distortion (graph geodesics, / sqrt(area)): {q['distortion']:.4f}")
    print(f"  mean displacement |P[sym v] - P[v]| / sqrt(area): {q['displacement']:.3f} "
          f"(near 0 = identity)")
    print(f"  orientation score {info['orientation']:+.2f} (-1 = reverses every triangle)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
