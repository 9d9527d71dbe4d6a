"""The in-memory shape every package agrees on, and ground-truth maps between shapes.

Conventions (``docs/conventions.md``):

- ``points``: (n, 3) float32, the vertices (or cloud points) of the shape.
- ``faces``: (m, 3) int64 into ``points``, or ``None`` for a point cloud.
- ``corr``: (s,) int64, the dataset's *reference sampling*: ``corr[i]`` is the vertex of this
  shape that is reference sample ``i`` (FAUST_r's ``tr_reg_XXX.vts`` minus one; the template
  vertex ids for synthetic humans). ``-1`` where the sample is missing (partial shapes).
  Sample ``i`` of every shape of a class is the same point, so ``corr_x[i] <-> corr_y[i]``.
- ``ref_map``: (n,) int64, for every vertex the reference sample it corresponds to (the sample
  whose vertex is nearest to it on the same shape; ``ref_map[corr[i]] == i`` where samples are
  unique). It extends the sample correspondence to every vertex, for training targets.
- ``sym``: (n,) int64 or ``None``, the left-right self-symmetry, an involution over vertices,
  ``-1`` where the counterpart is missing.
- ``area``: total surface area (float); 1.0 is never assumed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Shape:
    """One prepared shape; see the module docstring for the meaning of each array."""

    name: str
    points: np.ndarray
    faces: np.ndarray | None
    corr: np.ndarray
    ref_map: np.ndarray
    sym: np.ndarray | None = None
    area: float = 1.0
    cls: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of points (vertices)."""
        return int(self.points.shape[0])


def ground_truth_map(shape_x: Shape, shape_y: Shape) -> np.ndarray:
    """Ground-truth pointwise map X -> Y over all of X's vertices.

    Returns ``map_xy``: (n_x,) int64 with values in [0, n_y) (``-1`` where the sample that
    vertex x_i corresponds to is missing on Y). Built through the reference sampling:
    ``map_xy[i] = corr_y[ref_map_x[i]]``.
    """
    if shape_x.corr.shape != shape_y.corr.shape:
        raise ValueError(
            f"{shape_x.name} and {shape_y.name} use different reference samplings "
            f"({shape_x.corr.shape[0]} vs {shape_y.corr.shape[0]} samples): no ground truth"
        )
    return shape_y.corr[shape_x.ref_map]


def sample_ground_truth(shape_x: Shape, shape_y: Shape) -> tuple[np.ndarray, np.ndarray]:
    """Evaluation points of the pair X -> Y and their true images.

    Returns ``(src, dst)``, both (s',) int64: vertex ``src[i]`` of X corresponds to vertex
    ``dst[i]`` of Y, for every reference sample present on both shapes.
    """
    if shape_x.corr.shape != shape_y.corr.shape:
        raise ValueError(f"{shape_x.name} and {shape_y.name} use different reference samplings")
    ok = (shape_x.corr >= 0) & (shape_y.corr >= 0)
    return shape_x.corr[ok], shape_y.corr[ok]


def nearest_sample_map(points: np.ndarray, corr: np.ndarray) -> np.ndarray:
    """``ref_map`` for a shape: (n,) int64, each vertex's nearest reference sample.

    points: (n, 3); corr: (s,) vertex index per sample (``-1`` = missing). A vertex that is a
    sample maps to (the first of) its own sample(s); every other vertex to the sample whose
    vertex is nearest in R^3 on the same shape.
    """
    from scipy.spatial import cKDTree

    present = np.flatnonzero(corr >= 0)
    if present.size == 0:
        raise ValueError("no reference sample is present on this shape")
    # Among duplicate sample vertices keep the first sample id, so the result is deterministic.
    verts, first = np.unique(corr[present], return_index=True)
    sample_of_vert = present[first]
    _, nearest = cKDTree(points[verts]).query(points)
    return sample_of_vert[nearest].astype(np.int64)


def mesh_area(points: np.ndarray, faces: np.ndarray | None) -> float:
    """Total surface area of a triangle mesh (float); 1.0 for a point cloud."""
    if faces is None or len(faces) == 0:
        return 1.0
    p = points.astype(np.float64)
    e1 = p[faces[:, 1]] - p[faces[:, 0]]
    e2 = p[faces[:, 2]] - p[faces[:, 0]]
    return float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())
