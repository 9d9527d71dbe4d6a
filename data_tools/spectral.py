"""Spectral geometry of triangle meshes and point clouds: the Laplace-Beltrami basis, heat and
wave kernel signatures, and ZoomOut, shared by the intrinsic symmetry
(:mod:`data_tools.symmetry.intrinsic`) and the test-time refinement (:mod:`canon.matching.refine`).

- :func:`laplace_beltrami`: the first k eigenpairs of the cotangent Laplacian (libigl
  cotmatrix / Voronoi massmatrix, scipy ``eigsh`` shift-invert); :func:`mesh_basis` wraps them
  as a :class:`SpectralBasis`.
- :func:`cloud_laplacian`: the Laplacian and lumped mass of a point cloud (no faces), by the
  ``robust_laplacian`` package (Sharp & Crane, "A Laplacian for nonmanifold triangle meshes",
  SGP 2020: the tufted intrinsic Delaunay Laplacian of a local triangulation of each point's
  k nearest neighbours), the same operator a mesh's cotangent Laplacian approximates and in
  the same convention (``L`` positive semi-definite, ``M`` diagonal areas, so eigenvalues
  agree with a mesh's of the same surface); :func:`cloud_basis` its first k eigenpairs.
  :func:`shape_basis` picks the mesh or the cloud basis.
- :func:`hks`, :func:`wks`: heat / wave kernel signatures from an eigenbasis, functions every
  intrinsic isometry preserves.
- :func:`zoomout`: ZoomOut between two shapes (Melzi et al. 2019): a pointwise map refined by
  spectral upsampling, the functional map re-estimated at each size.
  :func:`self_zoomout`: the same for a self-map whose functional map is kept a symmetric
  orthogonal involution (:func:`project_involution`), the intrinsic symmetry's upsampling.
- :func:`nearest_rows`: nearest rows in a spectral embedding (brute force, float32).

Map direction: ``map_xy`` (n_x,), x_i -> y_{map_xy[i]}; a functional map ``C`` (k, k) takes the
coefficients of a function on Y to those of its pull-back on X.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SpectralBasis", "laplace_beltrami", "mesh_basis", "cloud_laplacian", "cloud_basis",
           "shape_basis", "hks", "wks", "zoomout", "self_zoomout", "project_involution",
           "nearest_rows"]

#: neighbours of each point in :func:`cloud_laplacian`'s local triangulations (the package's
#: default; 30 is robust to uneven sampling on FAUST_r-like clouds of ~5000 points)
CLOUD_NEIGHBORS = 30


@dataclass(frozen=True)
class SpectralBasis:
    """The first k eigenpairs of one shape's Laplace–Beltrami operator (mesh or point cloud).

    evecs (n, k) float64, M-orthonormal (``evecs.T @ diag(mass) @ evecs = I``); evals (k,)
    ascending; mass (n,) float64, the diagonal mass matrix (a mesh's Voronoi areas, a
    cloud's lumped areas).
    """

    evals: np.ndarray
    evecs: np.ndarray
    mass: np.ndarray

    @property
    def n(self) -> int:
        return self.evecs.shape[0]

    @property
    def k(self) -> int:
        return self.evecs.shape[1]


def _eigenpairs(L, M, k: int):
    """First k eigenpairs of ``L phi = lambda M phi`` (L, M sparse (n, n), L positive
    semi-definite): ``(evals (k,) ascending, clipped at 0, evecs (n, k) M-orthonormal)``,
    shift-invert Lanczos just below 0."""
    from scipy.sparse.linalg import eigsh

    n = L.shape[0]
    k = min(k, n - 2)
    evals, evecs = eigsh(L, k, M, sigma=-1e-8, which="LM", v0=np.ones(n))
    order = np.argsort(evals)
    return np.maximum(evals[order], 0.0), evecs[:, order]


def laplace_beltrami(V: np.ndarray, F: np.ndarray, k: int):
    """First k eigenpairs of the cotangent Laplacian: ``L phi = lambda M phi``.

    V: (n, 3) float64, F: (m, 3) int64. Returns ``(evals (k,), evecs (n, k) M-orthonormal,
    M (n, n) sparse Voronoi mass matrix)``, eigenvalues ascending (shift-invert Lanczos).
    """
    import igl

    L = -igl.cotmatrix(V, F)
    M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
    evals, evecs = _eigenpairs(L, M, k)
    return evals, evecs, M


def mesh_basis(V: np.ndarray, F: np.ndarray, k: int) -> SpectralBasis:
    """:func:`laplace_beltrami` of a mesh as a :class:`SpectralBasis` (no input checks: see
    :func:`canon.matching.refine.spectral_basis` for the checked, user-facing version)."""
    evals, evecs, M = laplace_beltrami(V, F, k)
    return SpectralBasis(evals=evals, evecs=evecs, mass=np.asarray(M.diagonal(), np.float64))


def cloud_laplacian(P: np.ndarray, n_neighbors: int = CLOUD_NEIGHBORS):
    """Laplacian of a point cloud P (n, 3): ``(L (n, n) sparse, positive semi-definite,
    M (n, n) sparse diagonal lumped areas)``, computed by ``robust_laplacian``
    (``point_cloud_laplacian``, its default mollification) from each point's ``n_neighbors``
    nearest neighbours. Needs no faces and downloads nothing."""
    import robust_laplacian

    P = np.ascontiguousarray(P, dtype=np.float64)
    L, M = robust_laplacian.point_cloud_laplacian(P, n_neighbors=int(n_neighbors))
    return L.tocsc(), M.tocsc()


def cloud_basis(P: np.ndarray, k: int, n_neighbors: int = CLOUD_NEIGHBORS) -> SpectralBasis:
    """First k eigenpairs of :func:`cloud_laplacian` as a :class:`SpectralBasis` (no input
    checks: see :func:`canon.matching.refine.spectral_basis`)."""
    L, M = cloud_laplacian(P, n_neighbors)
    evals, evecs = _eigenpairs(L, M, k)
    return SpectralBasis(evals=evals, evecs=evecs, mass=np.asarray(M.diagonal(), np.float64))


def shape_basis(V: np.ndarray, F: np.ndarray | None, k: int) -> SpectralBasis:
    """The mesh basis (:func:`mesh_basis`) when there are faces, else the point-cloud basis
    (:func:`cloud_basis`)."""
    if F is None or len(F) == 0:
        return cloud_basis(V, k)
    return mesh_basis(V, F, k)


def hks(evals: np.ndarray, evecs: np.ndarray, n: int) -> np.ndarray:
    """(n_vertices, n) heat kernel signature at n log-spaced times (from the basis' first
    non-constant mode to its last; the constant mode 0 is skipped)."""
    lam = evals[1:]
    ts = np.geomspace(4 * np.log(10) / lam[-1], 4 * np.log(10) / lam[0], n)
    return (evecs[:, 1:] ** 2) @ np.exp(-np.outer(lam, ts))


def wks(evals: np.ndarray, evecs: np.ndarray, n: int) -> np.ndarray:
    """(n_vertices, n) wave kernel signature at n energies evenly spaced in log(lambda)
    (Gaussian bands of width 7x their spacing, each normalised; mode 0 skipped)."""
    lam = np.log(np.maximum(evals[1:], 1e-12))
    e = np.linspace(lam[0], lam[-1], n + 2)[1:-1]
    sig = 7 * (e[1] - e[0])
    W = np.exp(-(e[None, :] - lam[:, None]) ** 2 / (2 * sig ** 2))
    return (evecs[:, 1:] ** 2) @ W / W.sum(0)


def project_involution(C: np.ndarray) -> np.ndarray:
    """Nearest symmetric orthogonal involution (eigenvalues +-1) to a square matrix."""
    w, Q = np.linalg.eigh((C + C.T) / 2)
    return (Q * np.where(w >= 0, 1.0, -1.0)) @ Q.T


def self_zoomout(T, evecs, M, k_from, k_to, step):
    """Symmetric ZoomOut: spectral upsampling of a self-map, C kept an involution.

    T: (n,) the self-map; evecs (n, >= k_to), M (n, n) mass matrix; sizes k_from,
    k_from + step, ..., k_to. Returns ``(T, C)``: the final map and its (k_to, k_to)
    functional map (a symmetric orthogonal involution).
    """
    C = None
    for k in list(range(k_from, k_to, step)) + [k_to]:
        P = evecs[:, :k]
        C = project_involution(P.T @ (M @ P[T]))
        T = nearest_rows(P @ C, P)
    return T, C


def zoomout(map_xy: np.ndarray, basis_x: SpectralBasis, basis_y: SpectralBasis, sizes,
            nearest=None) -> np.ndarray:
    """ZoomOut from X to Y over the spectral sizes ``sizes`` (increasing ints).

    map_xy: (n_x,) int64, values in [0, n_y) (checked by the caller); at each k the functional
    map ``C = Phi_X[:, :k]^T M_X Phi_Y[map_xy, :k]`` (k, k; coefficients on Y -> X) and the
    map it induces as in the ZoomOut paper (its eq. for T from C): the Dirac of each y_j
    carried to X, ``Phi_Y[j, :k] C^T``, compared with X's Diracs,
    ``map_xy[i] = nearest(Phi_X[i, :k], Phi_Y[:, :k] C^T)``. (The pull-back form
    ``nearest(Phi_X C, Phi_Y)`` agrees for an orthogonal C but not for the shrunk C of a noisy
    map: on 20 FAUST_r test pairs from the faust_r_full.pt maps it refined 4.39 to 3.68, this
    form to 1.90.) nearest(A, B) -> (len(A),) int64, the nearest row of B for each row of A
    (default :func:`nearest_rows`; canon passes its exact
    :func:`canon.matching.neighbors.nearest_neighbors`). Returns the refined map_xy.
    """
    nn = nearest_rows if nearest is None else nearest
    m = np.asarray(map_xy, np.int64)
    weighted_x = basis_x.evecs * basis_x.mass[:, None]          # M_X Phi_X, (n_x, k1)
    for k in sizes:
        C = weighted_x[:, :k].T @ basis_y.evecs[m, :k]          # (k, k): Y coeffs -> X coeffs
        m = nn(basis_x.evecs[:, :k], basis_y.evecs[:, :k] @ C.T)
    return m


def nearest_rows(query: np.ndarray, base: np.ndarray, chunk: int = 2048) -> np.ndarray:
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
