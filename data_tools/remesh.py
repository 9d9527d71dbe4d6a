"""Remeshing, so test shapes share no connectivity with training shapes."""
from __future__ import annotations

import numpy as np


def isotropic_remesh(V: np.ndarray, F: np.ndarray, target_vertices: int = 5000,
                     iterations: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Isotropic explicit remeshing (pymeshlab) to about ``target_vertices`` vertices.

    V: (n, 3) float, F: (m, 3) int -> (V' (n', 3) float64, F' (m', 3) int64). The target
    edge length comes from the area: a mesh of equilateral triangles of edge L has about
    2 A / (sqrt(3) L^2) vertices. Unreferenced vertices are removed.
    """
    import pymeshlab

    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                                axis=1).sum()
    # isotropic remeshing lands about 25% above the equilateral estimate: correct for it
    L = np.sqrt(2 * area / (np.sqrt(3) * target_vertices)) * 1.12
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F))
    ms.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(L),
                                            iterations=iterations)
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
