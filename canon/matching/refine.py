"""Optional test-time refinement of a pointwise map between two full shapes: ZoomOut.

The paper's map is the nearest neighbour in the learned embedding (:func:`canon.matching.api.match`).
Users of learned matchers usually also want it refined; ZoomOut (Melzi, Ren, Rodolà, Sharma,
Wonka, Ovsjanikov, "ZoomOut: spectral upsampling for efficient shape correspondence",
SIGGRAPH Asia 2019) is the standard, training-free step. Starting from ``map_xy`` it
alternates, for a growing spectral size k:

1. the functional map of the current map in the first k Laplace–Beltrami eigenfunctions,
   ``C = Phi_X[:, :k]^T M_X Phi_Y[map_xy, :k]`` (k, k): it takes the coefficients of a
   function on Y to those of its pull-back ``f_Y[map_xy]`` on X;
2. the pointwise map it induces, ``map_xy[i] = argmin_j |Phi_X[i, :k] C - Phi_Y[j, :k]|``
   (exact nearest neighbours, :func:`canon.matching.neighbors.nearest_neighbors`).

Map direction throughout: ``map_xy`` (n_x,) int64, x_i -> y_{map_xy[i]} (docs/conventions.md).

Each shape needs a Laplace–Beltrami basis: a mesh's from its cotangent Laplacian and Voronoi
mass matrix (libigl, :func:`data_tools.spectral.laplace_beltrami`), a point cloud's from the
``robust_laplacian`` point-cloud Laplacian (:func:`data_tools.spectral.cloud_basis`); a mesh
may be matched to a cloud. The bases and the ZoomOut loop live in :mod:`data_tools.spectral`,
shared with the intrinsic symmetry; this module checks the user's input and caches bases. It
is meant for full shapes: on a partial
shape the Laplacian spectrum no longer corresponds to the full one's. It keeps a symmetric
flip a flip: it fixes local errors, not the global ambiguity the symmetry losses address.
Reports say when it was used ("map" in ``summary.json``).
"""
from __future__ import annotations

import numpy as np

from data_tools.spectral import (CLOUD_NEIGHBORS, SpectralBasis, cloud_basis, mesh_basis,
                                 zoomout as _spectral_zoomout)

from .neighbors import nearest_neighbors

__all__ = ["DEFAULT_SCHEDULE", "SpectralBasis", "spectral_basis", "parse_schedule", "zoomout",
           "ZoomOutRefiner"]

#: default schedule (k0, k1, step): k = 20, 30, ..., 100. ZoomOut's paper grows k one by
#: one; on FAUST_r val (56 pairs, an early FAUST_r model with lambda = gamma = 5) steps of
#: 10 and of 5 score the same (6.57 vs 6.59 mean, from 8.40 unrefined) and 10 costs half as
#: much.
DEFAULT_SCHEDULE = (20, 100, 10)


def spectral_basis(points: np.ndarray, faces: np.ndarray | None = None,
                   k: int = 100) -> SpectralBasis:
    """Laplace–Beltrami basis of a shape: points (n, 3), faces (m, 3) or None -> its first k
    eigenpairs. With faces: the mesh's cotangent basis; without (None or no rows): the point
    cloud's (:func:`data_tools.spectral.cloud_basis`).

    Raises ValueError for too few points (k + 2; a cloud also needs more than
    :data:`data_tools.spectral.CLOUD_NEIGHBORS`) or non-finite coordinates.
    """
    V = np.asarray(points, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or not np.isfinite(V).all():
        raise ValueError(f"points must be finite (n, 3), got shape {V.shape}")
    if faces is None or len(faces) == 0:
        if V.shape[0] < max(k + 2, CLOUD_NEIGHBORS + 1):
            raise ValueError(f"a {V.shape[0]}-point cloud has too few points for a "
                             f"{k}-function spectral basis (needs {max(k + 2, CLOUD_NEIGHBORS + 1)})")
        return cloud_basis(V, k)
    F = np.asarray(faces, dtype=np.int64)
    if V.shape[0] < k + 2:
        raise ValueError(f"a {V.shape[0]}-vertex mesh has too few vertices for a "
                         f"{k}-function spectral basis")
    return mesh_basis(V, F, k)


def _check_schedule(schedule) -> tuple[int, int, int]:
    """(k0, k1, step) as ints, or ValueError unless 1 <= k0 <= k1 and step >= 1."""
    k0, k1, step = (int(v) for v in schedule)
    if not (1 <= k0 <= k1 and step >= 1):
        raise ValueError(f"ZoomOut schedule {tuple(schedule)}: need 1 <= K0 <= K1 and STEP >= 1")
    return k0, k1, step


def parse_schedule(text: str) -> tuple[int, int, int]:
    """``"K0:K1:STEP"`` -> (k0, k1, step), checked: 1 <= k0 <= k1, step >= 1."""
    try:
        k0, k1, step = (int(t) for t in text.split(":"))
    except ValueError:
        raise ValueError(f"ZoomOut schedule {text!r}: expected K0:K1:STEP, e.g. 20:100:5") from None
    return _check_schedule((k0, k1, step))


def zoomout(map_xy, basis_x: SpectralBasis, basis_y: SpectralBasis,
            schedule: tuple[int, int, int] = DEFAULT_SCHEDULE) -> np.ndarray:
    """Refine a pointwise map X -> Y by spectral upsampling.

    map_xy: (n_x,) integer array, values in [0, n_y). basis_x, basis_y: the shapes'
    :class:`SpectralBasis`, each with at least ``schedule[1]`` functions. schedule:
    (k0, k1, step): sizes k0, k0 + step, ..., and k1 last. Returns the refined map_xy
    (n_x,) int64 (same direction: x_i -> y_{map_xy[i]}).
    """
    k0, k1, step = _check_schedule(schedule)
    if min(basis_x.k, basis_y.k) < k1:
        raise ValueError(f"ZoomOut up to k = {k1} needs bases of at least {k1} functions, "
                         f"got {basis_x.k} and {basis_y.k}")
    m = np.asarray(map_xy)
    if m.shape != (basis_x.n,) or not np.issubdtype(m.dtype, np.integer):
        raise ValueError(f"map_xy must be ({basis_x.n},) integers, got {m.shape} {m.dtype}")
    if m.size and (m.min() < 0 or m.max() >= basis_y.n):
        raise ValueError(f"map_xy has values outside [0, {basis_y.n})")
    sizes = list(range(k0, k1, step)) + [k1]
    return _spectral_zoomout(m.astype(np.int64), basis_x, basis_y, sizes, nearest=nearest_neighbors)


class ZoomOutRefiner:
    """ZoomOut with each shape's basis computed once: ``refiner(x, y, map_xy) -> map_xy``.

    x, y: :class:`data_tools.shape.Shape` (meshes, or point clouds with ``faces`` None: their
    basis is the point-cloud one); bases are cached by shape name, so an
    evaluation over all pairs of a split solves one eigenproblem per shape.
    """

    def __init__(self, schedule: tuple[int, int, int] = DEFAULT_SCHEDULE):
        self.schedule = _check_schedule(schedule)
        self._bases: dict[str, SpectralBasis] = {}

    def describe(self) -> str:
        k0, k1, step = self.schedule
        return (f"ZoomOut refinement, k = {k0}..{k1} step {step} (Laplace-Beltrami: cotangent "
                "on meshes, robust_laplacian on point clouds)")

    def basis(self, shape) -> SpectralBasis:
        if shape.name not in self._bases:
            try:
                self._bases[shape.name] = spectral_basis(shape.points, shape.faces,
                                                         self.schedule[1])
            except ValueError as e:
                raise ValueError(f"shape {shape.name}: {e}") from e
        return self._bases[shape.name]

    def __call__(self, x, y, map_xy) -> np.ndarray:
        return zoomout(map_xy, self.basis(x), self.basis(y), self.schedule)
