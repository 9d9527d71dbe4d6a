"""The mesh edge graph and graph (Dijkstra) geodesics between vertex pairs, shared by the
symmetry methods and their scores."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def _edge_graph(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    E = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = sp.csr_matrix((w, (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    return G.maximum(G.T).tocsr()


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
