"""Spectral geometry of triangle meshes and point clouds: the Laplace-Beltrami basis, heat and
wave kernel signatures, and ZoomOut, shared by the intrinsic symmetry
(:mod:`data_tools.symmetry.intrinsic`) and the test-time refinement (:mod:`canon.matching.refine`).

- :func:`mesh_laplacian`: a mesh's Laplacian and mass (libigl cotmatrix / Voronoi
  massmatrix; ``robust_laplacian``'s tufted Laplacian where those fail: non-manifold edges,
  zero-area faces); :func:`laplace_beltrami` its first k eigenpairs (scipy ``eigsh``
  shift-invert); :func:`mesh_basis` wraps them as a :class:`SpectralBasis`.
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
  spectral upsampling, the functional map re-estimated at each size; square (k, k) for two
  full shapes, rectangular (k_x, k_y) for a part X of a whole Y, its sizes from
  :func:`partial_sizes` (the rank of Rodola et al. 2017, :func:`partial_rank`).
  :func:`scale_basis` rescales a basis as its shape would be (both shapes of a partial pair
  by the whole's area, so that their spectra stay comparable).
  :func:`self_zoomout`: the same for a self-map whose functional map is kept a symmetric
  orthogonal involution (:func:`project_involution`), the intrinsic symmetry's upsampling.
- :func:`nearest_rows`: nearest rows in a spectral embedding (brute force, float32).

Map direction: ``map_xy`` (n_x,), x_i -> y_{map_xy[i]}; a functional map ``C`` (k_x, k_y) takes the
coefficients of a function on Y to those of its pull-back on X.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SpectralBasis", "mesh_laplacian", "laplace_beltrami", "mesh_basis", "cloud_laplacian", "cloud_basis",
           "shape_basis", "scale_basis", "hks", "wks", "zoomout", "partial_rank", "partial_sizes",
           "self_zoomout", "project_involution", "nearest_rows"]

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

    @property
    def area(self) -> float:
        """The shape's area, the sum of the mass matrix (a cloud's: of its lumped areas)."""
        return float(self.mass.sum())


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


def mesh_laplacian(V: np.ndarray, F: np.ndarray):
    """``(L, M)`` of a mesh, both (n, n) sparse CSC, L positive semi-definite, M diagonal:
    libigl's cotangent Laplacian and Voronoi mass where the mesh is edge-manifold and both
    are finite with positive mass, else ``robust_laplacian.mesh_laplacian``'s tufted
    intrinsic Delaunay Laplacian and mass (Sharp & Crane 2020), which also takes
    non-manifold edges and zero-area faces (whose cotangents are NaN).

    V: (n, 3) float64, F: (m, 3) int64."""
    import igl

    manifold = igl.is_edge_manifold(F)
    if isinstance(manifold, tuple):      # libigl >= 2.6 also returns the offending edges
        manifold = manifold[0]
    if bool(manifold):
        L = -igl.cotmatrix(V, F)
        M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
        if np.isfinite(L.data).all() and np.isfinite(M.data).all() and (M.diagonal() > 0).all():
            return L.tocsc(), M.tocsc()
    import robust_laplacian

    L, M = robust_laplacian.mesh_laplacian(np.asarray(V, np.float64), np.asarray(F))
    return L.tocsc(), M.tocsc()


def laplace_beltrami(V: np.ndarray, F: np.ndarray, k: int):
    """First k eigenpairs of the mesh's Laplace-Beltrami operator (:func:`mesh_laplacian`):
    ``L phi = lambda M phi``.

    V: (n, 3) float64, F: (m, 3) int64. Returns ``(evals (k,), evecs (n, k) M-orthonormal,
    M (n, n) sparse diagonal mass matrix)``, eigenvalues ascending (shift-invert Lanczos).
    """
    L, M = mesh_laplacian(V, F)
    evals, evecs = _eigenpairs(L, M, k)
    return evals, evecs, M


def mesh_basis(V: np.ndarray, F: np.ndarray, k: int) -> SpectralBasis:
    """:func:`laplace_beltrami` of a mesh as a :class:`SpectralBasis` (no input checks: see
    :func:`canon.matching.refine.spectral_basis` for the checked, user-facing version).

    Vertices no face uses (SHREC'16's null cat keeps 12) would make the mass matrix singular:
    the basis is solved on the used ones, and an unused vertex gets the rows of its nearest
    used vertex and mass 0 (:func:`zoomout` never maps onto a vertex of mass 0)."""
    used = np.unique(np.asarray(F))
    if len(used) == len(V):
        evals, evecs, M = laplace_beltrami(V, F, k)
        return SpectralBasis(evals=evals, evecs=evecs, mass=np.asarray(M.diagonal(), np.float64))
    from scipy.spatial import cKDTree

    new = np.full(len(V), -1, np.int64)
    new[used] = np.arange(len(used))
    inner = mesh_basis(np.asarray(V)[used], new[F], k)
    unused = np.flatnonzero(new < 0)
    new[unused] = cKDTree(np.asarray(V)[used]).query(np.asarray(V)[unused])[1]
    mass = np.zeros(len(V))
    mass[used] = inner.mass
    return SpectralBasis(evals=inner.evals, evecs=inner.evecs[new], mass=mass)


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


def scale_basis(basis: SpectralBasis, s: float) -> SpectralBasis:
    """The basis of the same shape with its points multiplied by ``s`` > 0: eigenvalues / s^2,
    eigenvectors / s (still M-orthonormal), masses * s^2. Exact for the cotangent Laplacian
    and Voronoi masses, which scale so, without a new eigenproblem."""
    s = float(s)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"scale must be a positive number, got {s}")
    return SpectralBasis(evals=basis.evals / s ** 2, evecs=basis.evecs / s,
                         mass=basis.mass * s ** 2)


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
    """ZoomOut from X to Y over the spectral sizes ``sizes``: increasing ints k (a square
    (k, k) map, two full shapes) or pairs (k_x, k_y) (a rectangular one, a part X of a whole
    Y: :func:`partial_sizes`).

    map_xy: (n_x,) int64, values in [0, n_y) (checked by the caller); at each size the functional
    map ``C = Phi_X[:, :k_x]^T M_X Phi_Y[map_xy, :k_y]`` (k_x, k_y; coefficients on Y -> X) and
    the map it induces as in the ZoomOut paper (its eq. for T from C): the Dirac of each y_j
    carried to X, ``Phi_Y[j, :k_y] C^T``, compared with X's Diracs,
    ``map_xy[i] = nearest(Phi_X[i, :k_x], Phi_Y[:, :k_y] C^T)``. (The pull-back form
    ``nearest(Phi_X C, Phi_Y)`` agrees for an orthogonal C but not for the shrunk C of a noisy
    map: on 20 FAUST_r test pairs from the faust_r_full.pt maps it refined 4.39 to 3.68, this
    form to 1.90.) On a part the carried Diracs are the right comparison too: X's low
    eigenfunctions are, to first order, combinations of Y's restricted to the part,
    ``Phi_X[i] ~ Phi_Y[pi(i)] C^T``. nearest(A, B) -> (len(A),) int64, the nearest row of B
    for each row of A (default :func:`nearest_rows`; canon passes its exact
    :func:`canon.matching.neighbors.nearest_neighbors`). Returns the refined map_xy.
    """
    nn = nearest_rows if nearest is None else nearest
    m = np.asarray(map_xy, np.int64)
    weighted_x = basis_x.evecs * basis_x.mass[:, None]          # M_X Phi_X, (n_x, k1)
    targets = np.flatnonzero(basis_y.mass > 0)                   # not a vertex no face uses
    for size in sizes:
        kx, ky = (int(size), int(size)) if np.ndim(size) == 0 else (int(size[0]), int(size[1]))
        C = weighted_x[:, :kx].T @ basis_y.evecs[m, :ky]        # (kx, ky): Y coeffs -> X coeffs
        m = targets[nn(basis_x.evecs[:, :kx], basis_y.evecs[targets, :ky] @ C.T)]
    return m


def partial_rank(evals_part: np.ndarray, evals_whole: np.ndarray, k: int) -> int:
    """Rank of the functional map between a part and its whole at the whole's size k
    (Rodola, Cosmo, Bronstein, Torsello, Cremers 2017, "Partial functional correspondence"):
    ``r = #{i : evals_part[i] < evals_whole[k - 1]}``, at most k.

    evals_part (k_x,), evals_whole (>= k,), ascending, of the two shapes *in the same units*
    (a uniform scale of both leaves r unchanged; a scale of one alone does not, so never
    normalise each shape to its own area). By Weyl's law (``N(lambda) ~ area lambda / 4 pi``)
    r / k tends to area(part) / area(whole): the slope of the slanted diagonal of C. The
    part's spectrum must reach the whole's k-th eigenvalue (``k_x >= k`` suffices for a part).
    """
    k = int(k)
    if not 1 <= k <= len(evals_whole):
        raise ValueError(f"k = {k} outside [1, {len(evals_whole)}] (the whole's eigenvalues)")
    return int(min(k, np.count_nonzero(np.asarray(evals_part) < evals_whole[k - 1])))


def partial_sizes(evals_part: np.ndarray, evals_whole: np.ndarray, sizes_whole) -> list:
    """[(k_x, k_y)] for partial ZoomOut: for each size k_y of the whole, the part's size
    ``k_x = max(1, partial_rank(evals_part, evals_whole, k_y))``, so that each step adds one
    function on the part and about area(whole) / area(part) on the whole (the slope of the
    ZoomOut paper's partial variant, here read off the two spectra)."""
    return [(max(1, partial_rank(evals_part, evals_whole, k)), int(k)) for k in sizes_whole]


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
