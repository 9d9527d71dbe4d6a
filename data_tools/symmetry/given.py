"""Method 2, ``"given"``: the symmetry given on reference samples (FAUST_r, TOSCA_r
``*.sym.vts``), extended to every vertex and made an exact involution."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .graph import _edge_graph
from .involution import DENSE_MAX, _pair_by_assignment, make_involution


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
