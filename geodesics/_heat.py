"""Batched heat-method geodesics on libigl operators (the ``"batched"`` HeatSolver backend).

The heat method (Crane, Weischedel & Wardetzky 2013) for k sources at once:

1. heat step      ``(M + t K) U = B``        B (n, k): column r is the indicator of source r
2. direction      ``X_f = -grad U / |grad U|`` per face, per column
3. Poisson step   ``K Phi = G^T A X``          then ``Phi[:, r] -= Phi[source_r, r]``

with ``K = G^T A G`` the (positive semi-definite) cotan Laplacian, ``M`` the Voronoi lumped
mass matrix, ``G`` the per-face gradient and ``A`` the face areas. Both matrices are factored
once (SuperLU, symmetric mode, no pivoting); the solves then run in numba kernels over a
row-major (n, k) block, so every factor entry updates k contiguous values (vectorised) instead
of one. Batching is what makes it fast: on FAUST_r (both extrapolation levels) ~2 ms per
source at 64 per batch, ~3 ms at 8, ~15 ms one at a time (potpourri3d's Cholesky, ~1-2 ms per
source per level, is the better choice for a few single sources).

``robust=True`` builds the operators on the intrinsic Delaunay triangulation of the mesh
(libigl ``intrinsic_delaunay_triangulation``: same vertices, flipped edges, every cotan weight
non-negative, so ``M + t K`` is an M-matrix and the heat kernel stays positive) after an
intrinsic mollification of the edge lengths (Sharp & Crane 2020, "A Laplacian for nonmanifold
triangle meshes": every length grows by the smallest ``delta`` making each
triangle satisfy the triangle inequality by ``1e-6`` times the mean edge length). Gradients
are taken in each intrinsic triangle's own 2-D frame, so nothing needs the flipped edges to be
straight in space. Without it, obtuse triangles (TOSCA_r has many) give negative weights, a
sign-changing heat kernel and errors of 50 % far from the source.
"""

from __future__ import annotations

import igl
import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

_nb = numba.njit(cache=True, nogil=True, boundscheck=False)  # IEEE semantics: no fastmath


@_nb
def _supernodes(indptr, indices, max_width):
    """Start columns (+ n at the end) of the fundamental supernodes of a strictly-lower CSC
    factor with sorted rows: column j + 1 joins j's supernode when pattern(j) is exactly
    {j + 1} followed by pattern(j + 1)."""
    n = len(indptr) - 1
    starts = np.empty(n + 1, dtype=np.int64)
    ns = 0
    starts[0] = 0
    width = 1
    for j in range(n - 1):
        a, b = indptr[j], indptr[j + 1]
        c, d = indptr[j + 1], indptr[j + 2]
        same = width < max_width and b - a == d - c + 1 and indices[a] == j + 1
        if same:
            for q in range(d - c):
                if indices[a + 1 + q] != indices[c + q]:
                    same = False
                    break
        if same:
            width += 1
        else:
            ns += 1
            starts[ns] = j + 1
            width = 1
    ns += 1
    starts[ns] = n
    return starts[:ns + 1].copy()


@_nb
def _ldl_solve(starts, indptr, indices, data, inv_diag, X):
    """X (n, k) <- (L D L^T)^-1 X in place, supernode by supernode.

    L: unit lower triangular, CSC, strictly-lower entries with sorted rows; starts from
    :func:`_supernodes`. Inside a supernode of w columns every row below it is loaded once
    and updated by all w columns (forward), or updates all w rows (backward), so each block
    row of X moves through the cache once per supernode instead of once per column. The
    order of operations on every entry is the column-by-column one."""
    ns = len(starts) - 1
    k = X.shape[1]
    for s in range(ns):  # forward: L y = x
        j0, j1 = starts[s], starts[s + 1]
        w = j1 - j0
        for c in range(w):
            jc = j0 + c
            base = indptr[jc]
            for c2 in range(c + 1, w):
                v = data[base + c2 - c - 1]
                for r in range(k):
                    X[j0 + c2, r] -= v * X[jc, r]
        pl = indptr[j1 - 1]
        for q in range(indptr[j1] - pl):
            i = indices[pl + q]
            for c in range(w):
                v = data[indptr[j0 + c] + (w - 1 - c) + q]
                for r in range(k):
                    X[i, r] -= v * X[j0 + c, r]
    for j in range(X.shape[0]):  # D z = y
        d = inv_diag[j]
        for r in range(k):
            X[j, r] *= d
    for s in range(ns - 1, -1, -1):  # backward: L^T x = z
        j0, j1 = starts[s], starts[s + 1]
        w = j1 - j0
        pl = indptr[j1 - 1]
        for q in range(indptr[j1] - pl):
            i = indices[pl + q]
            for c in range(w):
                v = data[indptr[j0 + c] + (w - 1 - c) + q]
                for r in range(k):
                    X[j0 + c, r] -= v * X[i, r]
        for c in range(w - 1, -1, -1):
            jc = j0 + c
            base = indptr[jc]
            for c2 in range(c + 1, w):
                v = data[base + c2 - c - 1]
                for r in range(k):
                    X[jc, r] -= v * X[j0 + c2, r]


@_nb
def _normalized_divergence(F, Gf, area, U, out):
    """out (n, k) += G^T A X with X = -grad U / |grad U| per face (zero where grad U = 0).

    F (m, 3) int64, Gf (m, 3, 2) gradient of corner c's hat function in the face's 2-D frame,
    area (m,), U (n, k)."""
    m = F.shape[0]
    k = U.shape[1]
    for f in range(m):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        ax, ay = Gf[f, 0, 0], Gf[f, 0, 1]
        bx, by = Gf[f, 1, 0], Gf[f, 1, 1]
        cx, cy = Gf[f, 2, 0], Gf[f, 2, 1]
        w = area[f]
        for r in range(k):
            ua, ub, uc = U[a, r], U[b, r], U[c, r]
            gx = ax * ua + bx * ub + cx * uc
            gy = ay * ua + by * ub + cy * uc
            # branch-free (vectorises): a zero gradient stays zero, as 0 * finite
            s = -w / np.sqrt(max(gx * gx + gy * gy, 1e-300))
            gx *= s
            gy *= s
            out[a, r] += ax * gx + ay * gy
            out[b, r] += bx * gx + by * gy
            out[c, r] += cx * gx + cy * gy


class _Factor:
    """Sparse ``L D L^T`` of a symmetric positive-definite matrix, solved many columns at a
    time. SuperLU factors it (symmetric mode, diagonal pivots only; ``permc_spec`` the fill
    reducing ordering, minimum degree on A + A^T by default); only its L and the diagonal of
    U are kept, as ``U = D L^T``. ``perm`` (n,): row i of the system is row ``perm[i]`` of
    the factor; None when that is the identity. ``dtype``: precision of the stored factor
    and of the solve (the factorisation itself is float64)."""

    def __init__(self, A, permc_spec: str = "MMD_AT_PLUS_A", max_supernode: int = 128,
                 dtype=np.float64):
        lu = sla.splu(sp.csc_matrix(A), permc_spec=permc_spec, diag_pivot_thresh=0.0,
                      options=dict(SymmetricMode=True))
        if not np.array_equal(lu.perm_r, lu.perm_c):
            raise np.linalg.LinAlgError("SuperLU pivoted off the diagonal; matrix not SPD?")
        diag = lu.U.diagonal()
        if not np.all(np.isfinite(diag)) or np.any(diag <= 0):
            raise np.linalg.LinAlgError("heat-method matrix is not positive definite")
        n = len(diag)
        self.perm = None if np.array_equal(lu.perm_c, np.arange(n)) else lu.perm_c
        L = sp.tril(lu.L, k=-1, format="csc")
        L.sort_indices()
        self._indptr = L.indptr.astype(np.int64)
        self._indices = L.indices.astype(np.int64)
        self.dtype = np.dtype(dtype)
        self._data = np.ascontiguousarray(L.data, dtype=self.dtype)
        self._inv_diag = (1.0 / diag).astype(self.dtype)
        self._starts = _supernodes(self._indptr, self._indices, max_supernode)
        self.nnz = 2 * L.nnz + n

    def solve(self, X):
        """X (n, k) C-contiguous -> A^-1 X in ``dtype``; in place (X itself is returned) when
        ``perm`` is None and X already has ``dtype``."""
        if X.dtype != self.dtype:
            X = np.ascontiguousarray(X, dtype=self.dtype)
        if self.perm is not None:
            Y = np.empty_like(X)
            Y[self.perm] = X
            X = Y
        _ldl_solve(self._starts, self._indptr, self._indices, self._data, self._inv_diag, X)
        return X if self.perm is None else X[self.perm]


def _mollify(l: np.ndarray, eps_rel: float = 1e-6) -> np.ndarray:
    """Intrinsic mollification: add the smallest delta >= 0 to every length so that each
    triangle satisfies the strict triangle inequality by eps_rel * mean length."""
    eps = eps_rel * float(l.mean())
    slack = np.stack([l[:, 1] + l[:, 2] - l[:, 0], l[:, 2] + l[:, 0] - l[:, 1],
                      l[:, 0] + l[:, 1] - l[:, 2]], axis=1)
    delta = max(0.0, float((eps - slack).max()))
    return l + delta


def _hat_gradients(l: np.ndarray):
    """l (m, 3), l[:, c] the length of the edge opposite corner c -> (Gf (m, 3, 2), area (m,)).

    Corner 0 at the origin, corner 1 on the x axis; Gf[f, c] is the gradient of corner c's
    hat function in that frame."""
    l0, l1, l2 = l[:, 0], l[:, 1], l[:, 2]
    x = (l1 * l1 + l2 * l2 - l0 * l0) / (2 * l2)
    y = np.sqrt(np.maximum(l1 * l1 - x * x, 0.0))
    det = l2 * y  # twice the area
    Gf = np.empty((len(l), 3, 2))
    Gf[:, 1, 0], Gf[:, 1, 1] = y / det, -x / det
    Gf[:, 2, 0], Gf[:, 2, 1] = 0.0, l2 / det
    Gf[:, 0] = -Gf[:, 1] - Gf[:, 2]
    return Gf, 0.5 * det


class HeatLevel:
    """Batched heat-method operators of one mesh. V (n, 3) float64, F (m, 3) int64, one
    connected component. ``distances(src, n_out)`` -> (k, n_out) float64, for the first
    ``n_out`` vertices (the original ones when the mesh is a subdivision).

    Internally the vertices are relabelled in the heat matrix's elimination order, so both
    factors solve in place with no permutation of the (n, k) blocks and the face loop walks
    the vertices in a cache-friendly order."""

    def __init__(self, V, F, t_coef: float, robust: bool = True):
        self.n = n = V.shape[0]
        l = _mollify(igl.edge_lengths(V, F))
        Fi = F
        if robust and igl.is_edge_manifold(F)[0]:
            l, Fi = igl.intrinsic_delaunay_triangulation(l, F)[:2]
        K = -igl.cotmatrix_intrinsic(l, Fi)
        M = igl.massmatrix_intrinsic(l, Fi, igl.MASSMATRIX_TYPE_VORONOI)
        h = float(igl.avg_edge_length(V, F))
        self.t = t_coef * h * h
        self._heat = _Factor(M + self.t * K)
        # new label of vertex i: its position in the elimination order. The factor just
        # computed is exactly the (identity-ordered) factor of the relabelled matrix.
        self.new = np.arange(n) if self._heat.perm is None else self._heat.perm.copy()
        self._heat.perm = None
        old = np.argsort(self.new)
        Kn = K.tocsr()[old][:, old]
        # K is singular (constants); distances are defined up to a constant, so pin the last
        # vertex (new label) to 0: exact for a consistent right-hand side (every divergence
        # sums to 0), and it is eliminated last, so the pin adds no fill.
        keep = np.ones(n)
        keep[n - 1] = 0.0
        Dk = sp.diags(keep)
        # float32 is enough here (rows differ from float64 by ~1e-6 of the diameter on
        # FAUST_r) and halves the memory traffic of this solve. Not for the heat step: its
        # solution decays to ~1e-230 across a subdivided mesh, far below float32's range.
        self._poisson = _Factor((Dk @ Kn @ Dk + sp.diags(1.0 - keep)).tocsc(),
                                permc_spec="NATURAL", dtype=np.float32)
        self.F = np.ascontiguousarray(self.new[Fi], dtype=np.int64)
        self.Gf, self.area = _hat_gradients(l)

    def distances(self, src: np.ndarray, n_out: int) -> np.ndarray:
        k = len(src)
        cols = np.arange(k)
        s = self.new[src]
        U = np.zeros((self.n, k))
        U[s, cols] = 1.0
        U = self._heat.solve(U)
        div = np.zeros((self.n, k))
        _normalized_divergence(self.F, self.Gf, self.area, U, div)
        del U
        div[self.n - 1] = 0.0
        phi = self._poisson.solve(div)
        out = np.empty((k, n_out))
        np.subtract(phi[self.new[:n_out]].T, phi[s, cols][:, None], out=out,
                    dtype=np.float64)
        return out

    @property
    def nnz(self) -> int:
        return self._heat.nnz + self._poisson.nnz
