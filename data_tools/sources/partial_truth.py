"""What the real SHREC'16 partial shapes (:mod:`.shrec16`) and the generated TOSCA ones
(:mod:`.tosca_partial`) share: the null shape as read (:func:`read_null_mesh`, cached per path),
the vertex of a partial shape that stands for each null vertex (:func:`representatives`), and
a partial shape's symmetry from its ground truth (:func:`partial_symmetry`)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..io import _check_file, _read_off, validate_mesh


def read_null_mesh(path):
    """A null shape: ``(V (n, 3), F_raw (m, 3), F (m', 3))``: the faces as in the file (what
    the ``.baryc_gt`` triangle indices refer to) and as stored: every face whose three
    vertices another face repeats is dropped, both copies (cat.off has 12 such pairs, each
    the same triangle in both orientations, a two-sided sliver; keeping one copy leaves 12
    non-manifold edges, on which the heat geodesics crashed; dropping both leaves a manifold
    mesh with the file's 60 boundary edges). The stored mesh passes the mesh validation."""
    path = _check_file(path)
    V, F_raw = _read_off(path)
    _, inv, cnt = np.unique(np.sort(F_raw, axis=1), axis=0, return_inverse=True,
                            return_counts=True)
    F = F_raw[cnt[inv.ravel()] == 1]
    V, F = validate_mesh(path, V, F)
    return V, F_raw.astype(np.int64), F


@lru_cache(maxsize=2)
def _null_cached(path: str):
    return read_null_mesh(path)


def representatives(gt: np.ndarray, priority: np.ndarray, n_null: int) -> np.ndarray:
    """corr (n_null,): for each null vertex j, the row i with ``gt[i] == j`` of highest
    ``priority[i]`` (ties: the lowest row), -1 where no row has ``gt == j``."""
    n = len(gt)
    order = np.lexsort((np.arange(n), -priority, gt))  # by gt, then priority down, row up
    g = gt[order]
    first = np.ones(n, bool)
    first[1:] = g[1:] != g[:-1]
    corr = np.full(n_null, -1, np.int64)
    corr[g[first]] = order[first]
    return corr


def partial_symmetry(G: np.ndarray, S: np.ndarray, faces: np.ndarray, threshold: float):
    """The partial shape's symmetry from its ground-truth points G (n, 3) and their symmetric
    points S (n, 3) on the null shape (NaN rows: no counterpart given); see the module
    docstring.

    Returns ``(sym (n,) int64, info)``: an involution with -1 where the counterpart is
    missing: the nearest G to S_i farther than ``threshold`` x the median edge length of
    ``faces`` measured on G, or no partner left by the pairing. info: ``edge``, ``radius`` (the distance bound), ``raw_missing``
    (the fraction beyond it before the involution step).
    """
    from scipy.spatial import cKDTree

    n = len(G)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edge = float(np.median(np.linalg.norm(G[e[:, 0]] - G[e[:, 1]], axis=1)))
    radius = threshold * edge
    given = np.flatnonzero(np.isfinite(S).all(axis=1))
    tree = cKDTree(G)
    d = np.full(n, np.inf)
    d[given] = tree.query(S[given])[0]
    sym = np.full(n, -1, np.int64)
    cand = given[d[given] <= radius]
    if len(cand):
        # candidate pairs {i, j}: j among the k nearest G to S_i; cost |S_i - G_j|^2 +
        # |S_j - G_i|^2, both distances within the radius; taken cheapest first while both
        # ends are free (mutual nearest pairs cost least and come first)
        k = min(8, n)
        J = tree.query(S[cand], k=k)[1].reshape(len(cand), k)
        I = np.repeat(cand, k)
        J = J.ravel()
        Sj = np.where(np.isfinite(S[J]), S[J], np.inf)
        dij = np.linalg.norm(S[I] - G[J], axis=1)
        dji = np.linalg.norm(Sj - G[I], axis=1)
        ok = (dij <= radius) & (dji <= radius)
        I, J, cost = I[ok], J[ok], dij[ok] ** 2 + dji[ok] ** 2
        for t in np.argsort(cost, kind="stable"):
            i, j = I[t], J[t]
            if sym[i] < 0 and sym[j] < 0:
                sym[i] = j
                sym[j] = i
    info = {"edge": edge, "radius": radius, "raw_missing": float((d > radius).mean())}
    return sym, info
