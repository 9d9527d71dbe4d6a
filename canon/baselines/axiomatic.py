"""The axiomatic baseline: hand-crafted descriptors + functional map + orientation term + ZoomOut.

The classical, training-free pipeline canon is compared with (issue 19, item 2), written on
the project's own spectral tools (:mod:`data_tools.spectral`, :mod:`canon.matching.refine`):

1. **Basis and descriptors** per shape: the first ``k_basis`` Laplace-Beltrami eigenpairs
   (cotangent Laplacian, Voronoi mass; :func:`canon.matching.refine.spectral_basis`) and the wave (or
   heat) kernel signature from the first ``k_descr`` of them
   (:func:`data_tools.spectral.wks` / :func:`~data_tools.spectral.hks`), every ``descr_step``-th
   energy kept, each descriptor scaled to unit L2(M) norm on its shape (:func:`descriptors`).
2. **The functional map** ``C`` (k, k), in the project's direction (docs/conventions.md): it
   takes the coefficients of a function on Y to those of its pull-back on X,
   ``Pi_XY Phi_Y ~ Phi_X C``, the matrix ZoomOut uses. It minimises the quadratic energy

       E(C) = w_descr ||C A_Y - A_X||^2                                (descriptors kept)
            + w_lap   sum_ij C_ij^2 (lam^X_i - lam^Y_j)^2 / ||Lam||_F  (commutes with Laplacians)
            + w_orient / d  sum_f ||O^X_f C - C O^Y_f||^2             (keeps the orientation)
            + w_dcomm  / d  sum_f ||D^X_f C - C D^Y_f||^2             (descriptor commutativity)

   with ``A = Phi^T M G`` (k, d) the descriptors' coefficients, ``Lam_ij = (lam^X_i -
   lam^Y_j)^2`` and, for each descriptor f, ``O_f`` the orientation operator of Ren, Poulenard,
   Wonka and Ovsjanikov ("Continuous and orientation-preserving correspondences via
   functional maps", SIGGRAPH Asia 2018): the operator ``h -> <n, grad f x grad h>`` in the
   basis (:func:`orientation_operators`). For an orientation-preserving isometry T with
   ``f_X = f_Y o T`` one has ``<n, grad(f o T) x grad(h o T)> = <n, grad f x grad h> o T``,
   i.e. ``O^X C = C O^Y``; an orientation-reversing one (a left-right flip) gives
   ``O^X C = -C O^Y`` instead, so the term penalises the flip that descriptors and
   Laplacian, both blind to orientation, cannot tell from the truth. ``D_f = Phi^T M diag(f)
   Phi`` is the multiplicative operator (Nogneng & Ovsjanikov 2017), off by default.
   The orientation term couples C's rows, so E is minimised over all k^2 entries at once,
   exactly, through its normal equations (:func:`solve_fmap`: a k^2 x k^2 positive-definite
   system, Cholesky; per row when only the descriptor and Laplacian terms are on).
3. **Pointwise map**: ``map_xy[i] = argmin_j |Phi_X[i, :k] C - Phi_Y[j, :k]|`` (exact
   nearest neighbours, :func:`canon.matching.neighbors.nearest_neighbors`), the "fmap" map.
4. **ZoomOut** from it (:func:`canon.matching.refine.zoomout`), the "zoomout" map.

Faces are oriented outward first (:func:`outward_faces`): the orientation term compares
``<n, .>`` on both shapes, so both need the same convention.

CLI: ``python -m canon.axiomatic --data DIR --split SPLIT --out OUT`` (:mod:`canon.cli.axiomatic`)
writes the maps of every pair; ``python -m canon.evaluate --maps OUT/fmap.npz --data DIR --split
SPLIT --out REPORT`` scores them on the evaluation harness (``--score`` runs that for both files).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from data_tools.shape import mesh_area
from data_tools.spectral import SpectralBasis, hks, wks

from ..matching.neighbors import nearest_neighbors
from ..matching.refine import spectral_basis, zoomout

__all__ = ["AxiomaticParams", "ShapeFeatures", "AxiomaticMatcher", "outward_faces",
           "face_geometry", "face_gradients", "orientation_matrix", "orientation_operators",
           "multiplication_operators", "descriptors", "shape_features", "fmap_energy",
           "solve_fmap", "fmap_to_map", "main"]


# ----------------------------------------------------------------------------- parameters

@dataclass(frozen=True)
class AxiomaticParams:
    """Every choice of the pipeline; the defaults were chosen on FAUST_r val (072-079, 56
    pairs; docs/results.md, "The axiomatic baseline"), never on test.

    k: size of the functional map C (k x k); k_basis: eigenpairs computed per shape (at least
    k, k_descr and ZoomOut's last size); descriptor: ``"wks"`` or ``"hks"``; n_descr: the
    signature's energies (times) before subsampling; descr_step: keep every descr_step-th of
    them (d = ceil(n_descr / descr_step) descriptors); k_descr: eigenpairs the signature is
    built from; w_*: the energy's weights (module docstring); zoomout: ``(k0, k1, step)`` or
    None for no refinement; unit_area: scale every mesh to total area 1 first (FAUST_r's
    shapes differ in area by up to 30%, which shifts their spectra and descriptors; the
    maps themselves do not depend on the scale).
    """

    k: int = 30
    k_basis: int = 100
    descriptor: str = "wks"
    n_descr: int = 100
    descr_step: int = 5
    k_descr: int = 100
    w_descr: float = 1.0
    w_lap: float = 50.0
    w_orient: float = 3e-4
    w_dcomm: float = 0.1
    zoomout: tuple | None = (30, 100, 10)
    unit_area: bool = True

    def __post_init__(self):
        if self.descriptor not in ("wks", "hks"):
            raise ValueError(f"descriptor must be 'wks' or 'hks', got {self.descriptor!r}")
        if not (1 <= self.k <= self.k_basis and 2 <= self.k_descr <= self.k_basis):
            raise ValueError(f"need 1 <= k ({self.k}) <= k_basis ({self.k_basis}) and "
                             f"2 <= k_descr ({self.k_descr}) <= k_basis")
        if self.n_descr < 2 or self.descr_step < 1:
            raise ValueError("need n_descr >= 2 and descr_step >= 1")
        if min(self.w_descr, self.w_lap, self.w_orient, self.w_dcomm) < 0 or self.w_descr == 0:
            raise ValueError("weights must be >= 0, w_descr > 0")
        if self.zoomout is not None:
            k0, k1, step = (int(v) for v in self.zoomout)
            if not (1 <= k0 <= k1 <= self.k_basis and step >= 1):
                raise ValueError(f"ZoomOut schedule {self.zoomout}: need 1 <= K0 <= K1 <= "
                                 f"k_basis ({self.k_basis}), STEP >= 1")
            object.__setattr__(self, "zoomout", (k0, k1, step))

    def describe(self) -> str:
        zo = ("no refinement" if self.zoomout is None else
              "then ZoomOut k = %d..%d step %d" % self.zoomout)
        d = -(-self.n_descr // self.descr_step)
        unit = "meshes scaled to unit area, " if self.unit_area else ""
        return (f"axiomatic functional map (canon.axiomatic): {unit}{d} {self.descriptor.upper()} "
                f"descriptors (every {self.descr_step}th of {self.n_descr}, from "
                f"{self.k_descr} eigenpairs), C {self.k}x{self.k} minimising w_descr="
                f"{self.w_descr:g} descriptors + w_lap={self.w_lap:g} Laplacian commutativity"
                f" + w_orient={self.w_orient:g} orientation (Ren et al. 2018) + w_dcomm="
                f"{self.w_dcomm:g} descriptor commutativity, exact least squares; nearest "
                f"neighbours of Phi_X C in Phi_Y; {zo}")


# ----------------------------------------------------------------------------- mesh calculus

def outward_faces(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, bool]:
    """F with its winding reversed when the mesh's signed volume is negative (normals
    inward). V (n, 3), F (m, 3) -> (F' (m, 3) int64, flipped: bool). On an open mesh the
    signed volume is taken about the centroid; it is a heuristic there."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    P = V - V.mean(0)
    vol = np.einsum("ij,ij->", P[F[:, 0]], np.cross(P[F[:, 1]], P[F[:, 2]])) / 6.0
    if vol < 0:
        return np.ascontiguousarray(F[:, ::-1]), True
    return F, False


def face_geometry(V: np.ndarray, F: np.ndarray):
    """Per-face unit normals N (m, 3), areas A (m,) and hat-function gradients G (m, 3, 3).

    ``G[t, l]`` is the (constant) gradient on face t of the piecewise-linear hat function of
    its l-th corner: ``N x e_l / (2 A)`` with e_l the edge opposite corner l, oriented along
    the face's winding (so a function f has gradient ``sum_l f[F[t, l]] G[t, l]`` on face t).
    Raises ValueError on a degenerate (zero-area) face.
    """
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    p0, p1, p2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(p1 - p0, p2 - p0)
    dbl = np.linalg.norm(cr, axis=1)                 # twice the area
    if not (dbl > 0).all():
        raise ValueError(f"{int((dbl <= 0).sum())} degenerate (zero-area) faces")
    N = cr / dbl[:, None]
    edges = np.stack([p2 - p1, p0 - p2, p1 - p0], axis=1)          # (m, 3 corners, 3 xyz)
    G = np.cross(N[:, None, :], edges) / dbl[:, None, None]
    return N, dbl / 2.0, G


def face_gradients(G: np.ndarray, F: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Per-face gradients of vertex functions. G (m, 3, 3) from :func:`face_geometry`,
    F (m, 3), f (n,) or (n, d) -> (m, 3) or (m, 3, d)."""
    f = np.asarray(f, np.float64)
    if f.ndim == 1:
        return np.einsum("tlc,tl->tc", G, f[F])
    return np.einsum("tlc,tld->tcd", G, f[F])


def orientation_matrix(V: np.ndarray, F: np.ndarray, f: np.ndarray):
    """The orientation operator of one function f, in the hat-function (vertex) basis.

    Returns the sparse (n, n) Galerkin matrix ``K[a, b] = integral of phi_a <n, grad f x
    grad phi_b>`` (phi: hat functions; the integrand is constant per face, and the integral
    of phi_a over a face is a third of its area), so that for a function h,
    ``M^-1 K h`` is ``<n, grad f x grad h>`` read back on the vertices. On a closed mesh K is
    exactly antisymmetric (``n x grad f`` is divergence-free); reversing the faces' winding
    (the mirror image's outward normals) negates it. Reference for the spectral
    :func:`orientation_operators` (``Phi^T K Phi``).
    """
    import scipy.sparse as sp

    F = np.asarray(F, np.int64)
    N, A, G = face_geometry(V, F)
    R = np.cross(N, face_gradients(G, F, f))                # n x grad f, (m, 3)
    S = np.einsum("tc,tlc->tl", R, G)                       # <R, grad phi_{F[t, l]}>, (m, 3)
    w = np.repeat((A / 3.0)[:, None, None] * S[:, None, :], 3, axis=1)   # (m, 3 a, 3 b)
    rows = np.repeat(F, 3, axis=1).ravel()
    cols = np.tile(F, (1, 3)).ravel()
    n = len(V)
    return sp.csr_matrix((w.ravel(), (rows, cols)), shape=(n, n))


def orientation_operators(V: np.ndarray, F: np.ndarray, evecs: np.ndarray,
                          descr: np.ndarray) -> np.ndarray:
    """Orientation operators of d descriptors in a spectral basis: (d, k, k).

    V (n, 3), F (m, 3) (outward winding), evecs (n, k) M-orthonormal, descr (n, d).
    ``O[i] = Phi^T K_{f_i} Phi`` with K from :func:`orientation_matrix`: the matrix of
    ``h -> <n, grad f_i x grad h>`` on the span of Phi (coefficients in, coefficients out,
    as Phi is M-orthonormal).
    """
    F = np.asarray(F, np.int64)
    Phi = np.asarray(evecs, np.float64)
    N, A, G = face_geometry(V, F)
    grad_phi = face_gradients(G, F, Phi)                        # (m, 3, k)
    phi_int = (A / 3.0)[:, None] * Phi[F].sum(axis=1)           # integral of phi_i per face
    R = np.cross(N[:, :, None], face_gradients(G, F, descr), axis=1)   # (m, 3, d)
    out = np.empty((R.shape[2], Phi.shape[1], Phi.shape[1]))
    for i in range(R.shape[2]):
        S = np.einsum("tc,tcj->tj", R[:, :, i], grad_phi)       # (m, k)
        out[i] = phi_int.T @ S
    return out


def multiplication_operators(evecs: np.ndarray, mass: np.ndarray,
                             descr: np.ndarray) -> np.ndarray:
    """(d, k, k): ``Phi^T M diag(f_i) Phi`` for each descriptor column f_i (evecs (n, k),
    mass (n,), descr (n, d)), the pointwise product with f_i on the span of Phi."""
    MPhi = np.asarray(evecs, np.float64) * np.asarray(mass)[:, None]
    return np.einsum("ni,nd,nj->dij", MPhi, np.asarray(descr, np.float64), evecs)


# ----------------------------------------------------------------------------- per shape

def descriptors(basis: SpectralBasis, params: AxiomaticParams) -> np.ndarray:
    """(n, d) descriptors of one shape: the WKS (or HKS) at ``n_descr`` energies (times)
    from the first ``k_descr`` eigenpairs, every ``descr_step``-th kept, each column scaled
    to unit L2(M) norm (``sum_v mass_v g_v^2 = 1``), d = ceil(n_descr / descr_step)."""
    kd = min(params.k_descr, basis.k)
    sig = wks if params.descriptor == "wks" else hks
    G = sig(basis.evals[:kd], basis.evecs[:, :kd], params.n_descr)[:, ::params.descr_step]
    norms = np.sqrt(np.einsum("n,nd->d", basis.mass, G * G))
    return G / np.maximum(norms, 1e-300)


@dataclass
class ShapeFeatures:
    """What the pipeline needs of one shape.

    basis: k_basis eigenpairs; descr (n, d); coeffs (k, d) = Phi_k^T M descr; orient
    (d, k, k) orientation operators; mult (d, k, k) multiplication operators or None (when
    w_dcomm = 0); faces_flipped: whether the winding was reversed to face outward; seconds:
    wall time of building them.
    """

    name: str
    basis: SpectralBasis
    descr: np.ndarray
    coeffs: np.ndarray
    orient: np.ndarray
    mult: np.ndarray | None
    faces_flipped: bool = False
    seconds: float = 0.0


def shape_features(points, faces, params: AxiomaticParams, name: str = "",
                   basis: SpectralBasis | None = None) -> ShapeFeatures:
    """:class:`ShapeFeatures` of a mesh (points (n, 3), faces (m, 3)); ``basis`` may pass an
    already computed :class:`SpectralBasis` of at least k_basis functions (of the mesh scaled
    to unit area when ``params.unit_area``)."""
    t0 = time.perf_counter()
    V = np.asarray(points, np.float64)
    if params.unit_area:
        V = V / np.sqrt(mesh_area(V, np.asarray(faces, np.int64)))
    F, flipped = outward_faces(V, faces)
    if basis is None:
        basis = spectral_basis(V, F, params.k_basis)
    G = descriptors(basis, params)
    Phi = basis.evecs[:, :params.k]
    coeffs = (Phi * basis.mass[:, None]).T @ G
    orient = (orientation_operators(V, F, Phi, G) if params.w_orient > 0
              else np.zeros((G.shape[1], params.k, params.k)))
    mult = multiplication_operators(Phi, basis.mass, G) if params.w_dcomm > 0 else None
    return ShapeFeatures(name=name, basis=basis, descr=G, coeffs=coeffs, orient=orient,
                         mult=mult, faces_flipped=flipped, seconds=time.perf_counter() - t0)


# ----------------------------------------------------------------------------- the fmap

def _lap_weights(fx: ShapeFeatures, fy: ShapeFeatures, k: int) -> np.ndarray:
    """(k, k) ``(lam^X_i - lam^Y_j)^2`` divided by its Frobenius norm."""
    d = (fx.basis.evals[:k, None] - fy.basis.evals[None, :k]) ** 2
    return d / max(np.linalg.norm(d), 1e-300)


def fmap_energy(C: np.ndarray, fx: ShapeFeatures, fy: ShapeFeatures,
                params: AxiomaticParams) -> dict:
    """The terms of E(C) (module docstring), weighted, and their sum ``"total"``; C (k, k)
    maps coefficients on Y to coefficients on X."""
    k = C.shape[0]
    d = fx.coeffs.shape[1]
    out = {"descr": params.w_descr * float(np.sum((C @ fy.coeffs[:k] - fx.coeffs[:k]) ** 2)),
           "lap": params.w_lap * float(np.sum(C ** 2 * _lap_weights(fx, fy, k)))}
    ox, oy = fx.orient[:, :k, :k], fy.orient[:, :k, :k]
    out["orient"] = params.w_orient / d * float(np.sum((ox @ C - C @ oy) ** 2))
    if params.w_dcomm > 0:
        mx, my = fx.mult[:, :k, :k], fy.mult[:, :k, :k]
        out["dcomm"] = params.w_dcomm / d * float(np.sum((mx @ C - C @ my) ** 2))
    out["total"] = float(sum(out.values()))
    return out


def _commutator_sum(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """sum_i L_i^T L_i (k^2, k^2) for L_i c = vec_r(X_i C - C Y_i), row-major vec of C.

    With vec_r(A C B) = (A kron B^T) vec_r(C): L_i = X_i kron I - I kron Y_i^T and
    L^T L = (X^T X) kron I + I kron (Y Y^T) - X^T kron Y^T - X kron Y; the sum of the last
    two over i is one (k^2, d) x (d, k^2) product, its axes reordered.
    """
    d, k, _ = X.shape
    eye = np.eye(k)
    H = np.kron(np.einsum("dji,djl->il", X, X), eye)
    H += np.kron(eye, np.einsum("dij,dlj->il", Y, Y))
    # sum_i kron(X_i, Y_i)[(a, c), (b, e)] = sum_i X_i[a, b] Y_i[c, e]
    cross = (X.reshape(d, -1).T @ Y.reshape(d, -1)).reshape(k, k, k, k)
    cross = cross.transpose(0, 2, 1, 3).reshape(k * k, k * k)
    H -= cross + cross.T              # kron(X^T, Y^T) = kron(X, Y)^T
    return H


class _FmapProblem:
    """E(C) of one pair at size k as a quadratic: ``E = <C, H(C)> - 2 <B, C> + const``.

    ``H`` is formed by :meth:`dense` (k^2 x k^2, for the direct solve) or applied to a C
    without forming it (:meth:`apply`, O(d k^3), used by the tests and :func:`fmap_energy`'s
    checks).
    """

    def __init__(self, fx: ShapeFeatures, fy: ShapeFeatures, params: AxiomaticParams, k: int):
        self.k, self.p = k, params
        A_x, A_y = fx.coeffs[:k], fy.coeffs[:k]
        self.d = A_x.shape[1]
        self.AAt = A_y @ A_y.T                                  # (k, k)
        self.B = params.w_descr * (A_x @ A_y.T)                 # (k, k), the linear term
        self.lap = params.w_lap * _lap_weights(fx, fy, k)       # (k, k), elementwise
        self.terms = []                                         # (weight, X (d,k,k), Y)
        if params.w_orient > 0:
            self.terms.append((params.w_orient / self.d, fx.orient[:, :k, :k],
                               fy.orient[:, :k, :k]))
        if params.w_dcomm > 0:
            self.terms.append((params.w_dcomm / self.d, fx.mult[:, :k, :k],
                               fy.mult[:, :k, :k]))

    def apply(self, C: np.ndarray) -> np.ndarray:
        """H(C): the gradient of E at C is 2 (H(C) - B)."""
        out = self.p.w_descr * (C @ self.AAt) + self.lap * C
        for w, X, Y in self.terms:
            R = X @ C - C @ Y                                   # (d, k, k)
            out += w * (np.einsum("dji,djl->il", X, R) - np.einsum("dij,dlj->il", R, Y))
        return out

    def dense(self) -> np.ndarray:
        """H as a (k^2, k^2) matrix acting on vec_r(C)."""
        k = self.k
        H = self.p.w_descr * np.kron(np.eye(k), self.AAt)
        H[np.diag_indices_from(H)] += self.lap.ravel()
        for w, X, Y in self.terms:
            H += w * _commutator_sum(X, Y)
        return H

    def rowwise(self) -> np.ndarray:
        """The minimiser without the coupling terms: row i solves (w_descr A_y A_y^T +
        diag(lap_i)) c_i = b_i exactly (k solves of k x k)."""
        C = np.empty((self.k, self.k))
        base = self.p.w_descr * self.AAt
        for i in range(self.k):
            C[i] = np.linalg.solve(base + np.diag(self.lap[i] + 1e-12), self.B[i])
        return C


def solve_fmap(fx: ShapeFeatures, fy: ShapeFeatures, params: AxiomaticParams,
               k: int | None = None) -> np.ndarray:
    """The functional map C (k, k) minimising E(C) (module docstring), exactly.

    C takes the coefficients of a function on Y to those of its pull-back on X
    (``Pi_XY Phi_Y ~ Phi_X C``; docs/conventions.md). E is a convex quadratic in C's k^2
    entries; its minimiser solves the normal equations ``H vec_r(C) = vec_r(B)``. Without
    the coupling terms (w_orient = w_dcomm = 0) they split per row, solved exactly
    (:meth:`_FmapProblem.rowwise`); with them, H is formed (k^2 x k^2) and Cholesky-factored
    (O(k^6): about a second at k = 30 on a loaded 2-core machine; conjugate gradients were
    tried and needed 300-900 block-Jacobi-preconditioned steps, slower). A ridge of
    1e-12 x H's mean diagonal keeps H positive definite where the terms leave a direction
    free.
    """
    from scipy.linalg import cho_factor, cho_solve

    k = params.k if k is None else k
    prob = _FmapProblem(fx, fy, params, k)
    if not prob.terms:
        return prob.rowwise()
    H = prob.dense()
    H[np.diag_indices_from(H)] += 1e-12 * max(np.trace(H) / len(H), 1e-300)
    return cho_solve(cho_factor(H, check_finite=False), prob.B.ravel(),
                     check_finite=False).reshape(k, k)


def fmap_to_map(C: np.ndarray, basis_x: SpectralBasis, basis_y: SpectralBasis) -> np.ndarray:
    """Pointwise map of a functional map: (n_x,) int64,
    ``map_xy[i] = argmin_j |Phi_X[i, :k] C - Phi_Y[j, :k]|`` (k = C's size)."""
    k = C.shape[0]
    return nearest_neighbors(basis_x.evecs[:, :k] @ C, basis_y.evecs[:, :k])


# ----------------------------------------------------------------------------- matcher

class AxiomaticMatcher:
    """The pipeline over prepared shapes, each shape's features computed once.

    ``matcher(x, y) -> map_xy`` (the fmap map, before ZoomOut: an ``evaluate(map_fn=...)``);
    ``matcher.match(x, y) -> {"fmap": map_xy, "zoomout": map_xy or None, "C": C,
    "seconds_fmap": s, "seconds_zoomout": s}``. x, y: :class:`data_tools.shape.Shape` meshes.
    """

    def __init__(self, params: AxiomaticParams | None = None):
        self.params = params or AxiomaticParams()
        self._features: dict[str, ShapeFeatures] = {}

    def describe(self) -> str:
        return self.params.describe()

    def features(self, shape) -> ShapeFeatures:
        if shape.name not in self._features:
            if shape.faces is None or len(shape.faces) == 0:
                raise ValueError(f"shape {shape.name}: the axiomatic pipeline needs a mesh")
            try:
                self._features[shape.name] = shape_features(shape.points, shape.faces,
                                                            self.params, name=shape.name)
            except ValueError as e:
                raise ValueError(f"shape {shape.name}: {e}") from e
        return self._features[shape.name]

    def match(self, x, y) -> dict:
        fx, fy = self.features(x), self.features(y)
        t0 = time.perf_counter()
        C = solve_fmap(fx, fy, self.params)
        m = fmap_to_map(C, fx.basis, fy.basis)
        t1 = time.perf_counter()
        zo = None
        if self.params.zoomout is not None:
            zo = zoomout(m, fx.basis, fy.basis, self.params.zoomout)
        return {"fmap": m, "zoomout": zo, "C": C, "seconds_fmap": t1 - t0,
                "seconds_zoomout": time.perf_counter() - t1}

    def __call__(self, x, y) -> np.ndarray:
        fx, fy = self.features(x), self.features(y)
        return fmap_to_map(solve_fmap(fx, fy, self.params), fx.basis, fy.basis)


