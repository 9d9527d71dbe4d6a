"""Isotropic remeshing, and moving per-vertex data between a mesh and its remeshing.

Used to give evaluation shapes their own connectivity (synthetic val/test humans are each
remeshed independently, as FAUST_r and TOSCA_r were), so no test connectivity is ever seen in
training. Plain arrays in and out: ``V`` (n, 3) float64, ``F`` (m, 3) int64.
"""
from __future__ import annotations

import numpy as np

__all__ = ["isotropic_remesh", "closest_points", "target_edge_length"]


def target_edge_length(area: float, n_vertices: int) -> float:
    """Edge length of an equilateral triangulation of a closed surface of ``area`` with about
    ``n_vertices`` vertices (F ~ 2V triangles)."""
    if n_vertices < 4:
        raise ValueError(f"n_vertices must be >= 4, got {n_vertices}")
    return float(np.sqrt(4.0 / np.sqrt(3.0) * area / (2.0 * n_vertices)))


def _remesh_once(V, F, length, iterations):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F.astype(np.int32)))
    ms.meshing_isotropic_explicit_remeshing(
        iterations=iterations, adaptive=False, targetlen=pymeshlab.PureValue(length),
        featuredeg=60.0, checksurfdist=True, maxsurfdist=pymeshlab.PureValue(0.5 * length),
        reprojectflag=True)
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return (np.asarray(m.vertex_matrix(), np.float64).copy(),
            np.asarray(m.face_matrix(), np.int64).copy())


def isotropic_remesh(V: np.ndarray, F: np.ndarray, target_vertices: int = 5000,
                     iterations: int = 10, tol: float = 0.08, max_passes: int = 3):
    """Remesh a triangle mesh isotropically to about ``target_vertices`` vertices.

    V: (n, 3), F: (m, 3). pymeshlab's explicit isotropic remeshing (split / collapse / flip /
    smooth, reprojected onto the input surface) at the edge length that gives the target count
    on an equilateral triangulation; rerun with a corrected length (up to ``max_passes`` runs)
    while the count is off by more than ``tol``. Returns ``(V2 (n2, 3) float64, F2 (m2, 3)
    int64)``; deterministic for the same input.
    """
    import igl

    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ValueError(f"V must be (n, 3) and F (m, 3) non-empty, got {V.shape}, {F.shape}")
    area = float(igl.doublearea(V, F).sum() / 2)
    length = target_edge_length(area, target_vertices)
    best = None
    for _ in range(max_passes):
        V2, F2 = _remesh_once(V, F, length, iterations)
        if best is None or abs(len(V2) - target_vertices) < abs(len(best[0]) - target_vertices):
            best = (V2, F2)
        ratio = len(V2) / target_vertices
        if abs(ratio - 1) <= tol:
            break
        length *= np.sqrt(ratio)
    return best


def closest_points(V: np.ndarray, F: np.ndarray, P: np.ndarray):
    """Closest points of ``P`` (k, 3) on the mesh (V, F), as triangles and barycentrics.

    Returns ``(face (k,) int64, bary (k, 3) float64, dist (k,) float64)``: the closest point
    of ``P[i]`` is ``bary[i] @ V[F[face[i]]]``, at Euclidean distance ``dist[i]``.
    """
    import igl

    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    P = np.asarray(P, np.float64)
    d2, face, C = igl.point_mesh_squared_distance(P, V, F)
    face = np.asarray(face, np.int64)
    T = V[F[face]]
    bary = igl.barycentric_coordinates(np.ascontiguousarray(C), np.ascontiguousarray(T[:, 0]),
                                       np.ascontiguousarray(T[:, 1]),
                                       np.ascontiguousarray(T[:, 2]))
    bary = np.clip(np.asarray(bary, np.float64), 0.0, 1.0)
    bary /= np.maximum(bary.sum(1, keepdims=True), 1e-30)
    return face, bary, np.sqrt(np.maximum(np.asarray(d2, np.float64), 0.0))
