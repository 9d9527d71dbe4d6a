"""Partial shapes made from full meshes: cuts by planes, geodesic-disk holes, single views.

Each maker returns a face mask of the full mesh (which faces the partial shape keeps);
:func:`restrict` turns a mask into the partial mesh and the index of each kept vertex on the
full one, and :func:`partial_symmetry_of` carries a full shape's self-symmetry over (``-1``
where the counterpart was removed, the partial symmetry of METHOD.md). Only the largest
connected piece (by area) of a cut or of a shape with holes is kept, as in SHREC'16, where
each partial shape is one piece; a view keeps its larger pieces. Every maker is deterministic for its ``rng``.

Arrays: ``V`` (n, 3) float, ``F`` (m, 3) int64, masks (m,) bool, kept vertices (n',) int64
(partial vertex i is full vertex ``kept[i]``).

What each one models:

- :func:`plane_cut` (SHREC'16 "cuts"): 1-2 random planes; each removes the faces on one side,
  the plane placed so that the part removed has about the drawn fraction of the area;
- :func:`geodesic_holes` (SHREC'16 "holes"): disks around random vertices, of graph-geodesic
  radius (Dijkstra along edges, a slight overestimate of the surface distance) sized so the
  disks remove about the drawn fraction of the area;
- :func:`single_view` (a depth camera): the faces seen by an orthographic camera from a
  direction, by a z-buffer of points sampled on every face.
"""
from __future__ import annotations

import numpy as np

__all__ = ["KINDS", "face_areas", "median_edge", "largest_piece", "restrict", "partial_symmetry_of",
           "plane_cut", "geodesic_holes", "single_view", "make_partial"]

KINDS = ("cuts", "holes", "view")


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,) area of each triangle."""
    V = np.asarray(V, np.float64)
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                                axis=1)


def median_edge(V: np.ndarray, F: np.ndarray) -> float:
    """The median length of each face's first edge (a mesh's resolution)."""
    V = np.asarray(V, np.float64)
    return float(np.median(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1)))


def largest_piece(V: np.ndarray, F: np.ndarray, keep: np.ndarray,
                  min_fraction: float = 1.0) -> np.ndarray:
    """(m,) bool: the faces of ``keep`` in its connected piece of largest area (faces that
    share a vertex are connected); with ``min_fraction`` < 1, every piece of at least that
    fraction of the largest piece's area."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    keep = np.asarray(keep, bool)
    if not keep.any():
        return keep.copy()
    Fk = F[keep]
    n = len(V)
    rows = np.concatenate([Fk[:, 0], Fk[:, 1], Fk[:, 2]])
    cols = np.concatenate([Fk[:, 1], Fk[:, 2], Fk[:, 0]])
    graph = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    face_label = label[Fk[:, 0]]
    area = np.bincount(face_label, weights=face_areas(V, Fk))
    big = area >= min_fraction * area.max() * (1 - 1e-12)
    out = np.zeros(len(F), bool)
    out[np.flatnonzero(keep)[big[face_label]]] = True
    return out


def restrict(V: np.ndarray, F: np.ndarray, keep: np.ndarray):
    """The partial mesh of the faces ``keep`` (m,) bool.

    Returns ``(V' (n', 3), F' (m', 3) int64, kept (n',) int64)``: partial vertex i is full
    vertex ``kept[i]`` (ascending), so data on the full mesh moves over as ``x[kept]``.
    """
    F = np.asarray(F, np.int64)
    Fk = F[np.asarray(keep, bool)]
    kept = np.unique(Fk)
    where = np.full(len(V), -1, np.int64)
    where[kept] = np.arange(kept.size)
    return np.asarray(V)[kept], where[Fk], kept


def partial_symmetry_of(sym: np.ndarray, kept: np.ndarray, n_full: int) -> np.ndarray:
    """The full shape's symmetry ``sym`` (n_full,) restricted to the partial vertices
    ``kept`` (n',): (n',) int64, ``-1`` where the counterpart is not kept (or was ``-1``)."""
    where = np.full(n_full, -1, np.int64)
    where[kept] = np.arange(kept.size)
    s = np.asarray(sym, np.int64)[kept]
    return np.where(s >= 0, where[np.maximum(s, 0)], -1)


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _side_cut(V, F, area, normal, fraction):
    """(m,) bool: keep the faces whose centroid height along ``normal`` is below the level
    that leaves about ``fraction`` of the area above it (removed)."""
    h = (np.asarray(V, np.float64)[F].mean(axis=1)) @ normal
    order = np.argsort(h)
    cum = np.cumsum(area[order]) / area.sum()
    k = int(np.searchsorted(cum, 1.0 - fraction))
    keep = np.zeros(len(F), bool)
    keep[order[:k + 1]] = True
    return keep


def plane_cut(V, F, rng, fraction=(0.3, 0.7), planes=(1, 2)) -> np.ndarray:
    """(m,) bool: SHREC'16-like cuts. ``planes[0]``-``planes[1]`` random planes (uniform
    normals); together they remove about a fraction drawn uniformly from ``fraction`` of the
    area (split evenly between the planes' own draws), then the largest piece is kept."""
    area = face_areas(V, F)
    k = int(rng.integers(planes[0], planes[1] + 1))
    total = rng.uniform(*fraction)
    each = 1.0 - (1.0 - total) ** (1.0 / k)     # k cuts of `each` leave ~(1-each)^k
    keep = np.ones(len(F), bool)
    for _ in range(k):
        keep &= _side_cut(V, F, area, _unit(rng), each)
    return largest_piece(V, F, keep)


def _edge_graph(V, F):
    from scipy.sparse import coo_matrix

    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(np.asarray(V, np.float64)[E[:, 0]] - np.asarray(V, np.float64)[E[:, 1]],
                       axis=1)
    n = len(V)
    return coo_matrix((w, (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()


def geodesic_holes(V, F, rng, fraction=(0.1, 0.4), holes=(2, 8)) -> np.ndarray:
    """(m,) bool: SHREC'16-like holes. ``holes[0]``-``holes[1]`` disks around random
    vertices; each disk's radius is that of a flat disk of area ``fraction * area / k``
    (``fraction`` drawn uniformly), in graph-geodesic distance; a face is removed when any
    of its vertices is inside a disk. Then the largest piece is kept."""
    from scipy.sparse.csgraph import dijkstra

    area = face_areas(V, F)
    k = int(rng.integers(holes[0], holes[1] + 1))
    total = rng.uniform(*fraction)
    radius = np.sqrt(total * area.sum() / k / np.pi)
    centres = rng.choice(len(V), size=k, replace=False)
    d = dijkstra(_edge_graph(V, F), directed=False, indices=centres, limit=radius)
    inside = (d <= radius).any(axis=0)
    keep = ~inside[F].any(axis=1)
    return largest_piece(V, F, keep)


def _face_samples(V, F, per_edge: int = 3):
    """(m*s, 3) points on every face: a barycentric grid with ``per_edge`` steps."""
    ab = [(i / per_edge, j / per_edge) for i in range(per_edge + 1)
          for j in range(per_edge + 1 - i)]
    W = np.array([(a, b, 1 - a - b) for a, b in ab])           # (s, 3)
    T = np.asarray(V, np.float64)[F]                           # (m, 3, 3)
    return np.einsum("sk,mkd->msd", W, T).reshape(-1, 3)


def single_view(V, F, direction, pixel: float | None = None, tol: float = 3.0,
                min_piece: float = 0.05) -> np.ndarray:
    """(m,) bool: the faces an orthographic depth camera looking along ``direction`` (3,)
    sees. A z-buffer of points sampled on every face (:func:`_face_samples`) at ``pixel``
    (default: the median edge length) holds the nearest depth per pixel; a face is seen when
    it faces the camera (outward normals: the mesh's orientation is read from its signed
    volume) and its centroid is within ``tol`` pixels of its pixel's nearest depth (faces
    steeper than ~45 degrees to the image plane may be dropped, as a depth camera drops
    grazing surfaces). A view falls apart where nearer parts hide what joins the rest (a
    cat's head before its body), so, unlike cuts and holes, every piece of at least
    ``min_piece`` of the largest one's area is kept (a depth scan is a point cloud in
    several pieces)."""
    V = np.asarray(V, np.float64)
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    u = np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(d, u)
    if pixel is None:
        pixel = median_edge(V, F)
    P = _face_samples(V, F)
    lo = np.floor(np.array([(P @ u).min(), (P @ w).min()]) / pixel).astype(np.int64)

    def pixel_of(X):
        return np.floor(np.stack([X @ u, X @ w], 1) / pixel).astype(np.int64) - lo

    ij = pixel_of(P)
    height = int(ij[:, 1].max()) + 1
    zbuf = np.full((int(ij[:, 0].max()) + 1) * height, np.inf)
    np.minimum.at(zbuf, ij[:, 0] * height + ij[:, 1], P @ d)
    T = V[F]
    C = T.mean(axis=1)
    N = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    outward = 1.0 if (np.einsum("ij,ij->i", C, N).sum() >= 0) else -1.0   # 6 x signed volume
    cij = pixel_of(C)
    front = outward * (N @ d) < 0
    seen = front & (C @ d <= zbuf[cij[:, 0] * height + cij[:, 1]] + tol * pixel)
    return largest_piece(V, F, seen, min_piece)


def make_partial(V, F, kind: str, rng, up_axis: int = 2, min_area: float = 0.1,
                 tries: int = 10) -> np.ndarray:
    """(m,) bool: one partial shape of ``kind`` (:data:`KINDS`) of the mesh (V, F).

    ``view`` looks from a direction at a uniform angle about ``up_axis`` and an elevation
    uniform in [-20, 45] degrees. A draw that keeps less than ``min_area`` of the area (a
    cut through a thin part, say) is redrawn, up to ``tries`` times (then ValueError).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    F = np.asarray(F, np.int64)
    area = face_areas(V, F)
    for _ in range(tries):
        if kind == "cuts":
            keep = plane_cut(V, F, rng)
        elif kind == "holes":
            keep = geodesic_holes(V, F, rng)
        else:
            a = rng.uniform(0, 2 * np.pi)
            e = np.radians(rng.uniform(-20, 45))
            h = [i for i in range(3) if i != up_axis]
            d = np.zeros(3)
            d[h[0]], d[h[1]], d[up_axis] = np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), -np.sin(e)
            keep = single_view(V, F, d)
        if area[keep].sum() >= min_area * area.sum():
            return keep
    raise ValueError(f"no {kind} partial shape keeping >= {min_area:.0%} of the area in "
                     f"{tries} draws")
