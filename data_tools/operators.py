"""Per-shape operators of the DiffusionNet backbone (``canon.nets.diffusionnet``): mass,
Laplace-Beltrami eigenbasis, outward normals, tangent frames and the complex gradient.

Everything is computed on the shape centred and scaled to **unit total area**, so the
eigenvalues, the diffusion times a network learns and the descriptors (:func:`wks`,
:func:`hks`) do not depend on the shape's units. All of it is intrinsic except the normals'
orientation, which fixes the sign of the second tangent axis ``e2 = n × e1`` and so the
chirality of the gradient: the mirror image of a shape has the same mass, Laplacian and
eigenbasis and the complex-conjugate gradient (:meth:`ShapeOperators.mirrored`). Normals are
oriented **outward** per connected piece for meshes (their faces first oriented one way) and
point clouds alike (the sign of Σ m_i n_i·(x_i − c),
three times the enclosed volume on a closed surface), so a cloud sampled from a mesh gets
the mesh's orientation.

- Meshes: the cotangent Laplacian and Voronoi mass (libigl), or ``robust_laplacian``'s tufted
  Laplacian where the mesh is not edge-manifold or has zero-area faces
  (:func:`data_tools.spectral.mesh_laplacian`); area-weighted vertex normals; gradient
  stencils on the 1-ring.
- Point clouds (no faces): ``robust_laplacian.point_cloud_laplacian``; normals by local PCA
  of the k nearest neighbours, oriented consistently along a minimum spanning tree of the
  neighbour graph (weights 1 − |n_i·n_j|), then outward per connected piece; gradient
  stencils on the k nearest neighbours.

The gradient at vertex i is the weighted least-squares fit of a linear function on the
tangent plane to the differences f_j − f_i over its stencil j, written as one complex number
per vertex, ``(G f)_i = g_x + i g_y`` in the frame (e1, e2): ``grad_x`` and ``grad_y`` are
the real sparse (n, n) matrices of its two parts.

:class:`OperatorCache` stores one validated ``.npz`` per shape under a prepared folder,
keyed by the content hash of (points, faces, k, version): a changed mesh or k recomputes.
"""
from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .spectral import CLOUD_NEIGHBORS, _eigenpairs, hks as _hks, mesh_laplacian, wks as _wks

__all__ = ["ShapeOperators", "shape_operators", "outward_normals", "cloud_normals",
           "tangent_frames", "gradient_matrices", "operator_key", "OperatorCache",
           "wks_descriptor", "hks_descriptor", "input_features", "INPUTS", "N_DESCRIPTORS",
           "cached_operators", "OPERATOR_VERSION",
           "DEFAULT_K"]

#: bumped whenever the numbers an operator file holds would change (2: faces oriented one
#: way and normals outward per connected piece)
OPERATOR_VERSION = 2
#: eigenpairs per shape (the DiffusionNet paper's)
DEFAULT_K = 128
#: stencil size of a point cloud's gradient (its k nearest neighbours)
GRAD_NEIGHBORS = 12
#: neighbours of a point cloud's PCA normals and of their orientation graph (on FAUST_r
#: shapes, 8 agrees best with the meshes' normals among 8 / 12 / 16 / 30)
NORMAL_NEIGHBORS = 8
log = logging.getLogger("data_tools.operators")


class OperatorError(ValueError):
    """Operators cannot be computed for a shape (empty, NaN, too few points)."""


@dataclass(frozen=True)
class ShapeOperators:
    """The operators of one shape, on the shape scaled to unit area.

    mass (n,) float32 lumped vertex areas (sum 1); evals (k,) float32 ascending; evecs
    (n, k) float32 with evecsᵀ diag(mass) evecs = I; grad_x, grad_y (n, n) float32 CSR, the
    real and imaginary parts of the complex gradient; normals (n, 3) float32 outward unit
    normals in the input's frame; scale: the factor the input was multiplied by (1 /
    sqrt(area)); kind: "mesh" or "cloud".
    """

    mass: np.ndarray
    evals: np.ndarray
    evecs: np.ndarray
    grad_x: sp.csr_matrix
    grad_y: sp.csr_matrix
    normals: np.ndarray
    scale: float
    kind: str

    @property
    def n(self) -> int:
        return int(self.mass.shape[0])

    @property
    def k(self) -> int:
        return int(self.evals.shape[0])

    def mirrored(self) -> "ShapeOperators":
        """The operators of the shape reflected through a plane: everything equal but the
        gradient, whose imaginary part changes sign (e2 = n × e1 flips under a reflection of
        the frame with outward normals), and the normals (reflected: left to the caller's
        axis, so they are kept as they are here)."""
        return ShapeOperators(self.mass, self.evals, self.evecs, self.grad_x, -self.grad_y,
                              self.normals, self.scale, self.kind)


# ----------------------------------------------------------------------------- geometry

def _check_points(V: np.ndarray, faces) -> tuple[np.ndarray, np.ndarray | None]:
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise OperatorError(f"points must be (n, 3), got {V.shape}")
    if V.shape[0] < 16:
        raise OperatorError(f"{V.shape[0]} points: operators need at least 16")
    if not np.isfinite(V).all():
        raise OperatorError(f"{int((~np.isfinite(V)).any(1).sum())} points have NaN / inf "
                            "coordinates")
    F = None if faces is None or len(faces) == 0 else np.asarray(faces, dtype=np.int64)
    if F is not None and (F.ndim != 2 or F.shape[1] != 3 or F.min() < 0 or F.max() >= len(V)):
        raise OperatorError(f"faces must be (m, 3) indices in [0, {len(V)}), got {F.shape} "
                            f"in [{F.min()}, {F.max()}]")
    return V, F


def outward_normals(V: np.ndarray, normals: np.ndarray, mass: np.ndarray,
                    labels: np.ndarray | None = None) -> np.ndarray:
    """Flip ``normals`` (n, 3) per connected piece (``labels`` (n,), default one piece) so
    that Σ m_i n_i·(x_i − c) > 0 over the piece, c its centroid: outward on a closed surface
    (the sum is three times the enclosed volume)."""
    labels = np.zeros(len(V), np.int64) if labels is None else labels
    out = normals.copy()
    for lab in np.unique(labels):
        sel = labels == lab
        w = mass[sel]
        c = (V[sel] * w[:, None]).sum(0) / max(w.sum(), 1e-300)
        if (w * ((V[sel] - c) * normals[sel]).sum(1)).sum() < 0:
            out[sel] *= -1
    return out


def _oriented_faces(F: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """F (m, 3) -> (F with one orientation per connected piece (libigl ``bfs_orient``),
    labels (n,) of each vertex's piece, -1 for a vertex of no face). Scans may come with
    neighbouring faces that disagree (39 of SHREC'16's 207 shapes do); their vertex normals
    would cancel there."""
    import igl

    F, piece = igl.bfs_orient(F)               # piece (m,): each face's connected piece
    labels = np.full(n, -1, dtype=np.int64)
    labels[F] = piece[:, None]
    return np.ascontiguousarray(F, dtype=np.int64), labels


def _mesh_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals of a mesh (n, 3), unit (a vertex of no face: +z)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # length = 2 area
    N = np.zeros_like(V)
    for c in range(3):
        np.add.at(N, F[:, c], fn)
    return _unit(N)


def _unit(N: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    bad = norm[:, 0] < 1e-300
    N = N / np.where(bad[:, None], 1.0, norm)
    N[bad] = (0.0, 0.0, 1.0)
    return N


def _knn(P: np.ndarray, k: int) -> np.ndarray:
    """(n, k) indices of each point's k nearest other points."""
    from scipy.spatial import cKDTree

    k = min(k, len(P) - 1)
    _, idx = cKDTree(P).query(P, k + 1)
    return idx[:, 1:]


def cloud_normals(P: np.ndarray, mass: np.ndarray, k: int = NORMAL_NEIGHBORS) -> np.ndarray:
    """Unit normals of a point cloud (n, 3): the least-variance axis of each point's k
    nearest neighbours, oriented consistently along a minimum spanning tree of the
    neighbour graph (edge cost 1 − |n_i·n_j| + 1e-3, so the tree follows flat regions),
    then outward per connected piece (:func:`outward_normals`)."""
    from scipy.sparse.csgraph import breadth_first_order, connected_components, \
        minimum_spanning_tree

    nb = _knn(P, k)
    D = P[nb] - P[nb].mean(1, keepdims=True)                     # (n, k, 3)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", D, D))
    N = vecs[:, :, 0]
    n = len(P)
    rows, cols = np.repeat(np.arange(n), nb.shape[1]), nb.ravel()
    d = _unit(P[cols] - P[rows])
    cost = (1.0 - np.abs((N[rows] * N[cols]).sum(1)) + np.abs((d * N[rows]).sum(1))
            + np.abs((d * N[cols]).sum(1)) + 1e-3)
    W = sp.coo_matrix((cost, (rows, nb.ravel())), shape=(n, n)).tocsr()
    T = minimum_spanning_tree(W.maximum(W.T))
    T = T.maximum(T.T)
    n_comp, labels = connected_components(T, directed=False)
    for c in range(n_comp):
        root = int(np.flatnonzero(labels == c)[0])
        order, pred = breadth_first_order(T, root, directed=False)
        for v in order[1:]:
            if N[v] @ N[pred[v]] < 0:
                N[v] = -N[v]
    return outward_normals(P, N, mass, labels)


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangent axes per vertex, (e1, e2 = n × e1), each (n, 3): e1 is the x axis
    projected on the tangent plane (the y axis where x is within ~35° of the normal). The
    choice of e1 does not matter downstream: a gradient feature ⟨w, A w⟩ is invariant to a
    rotation of the tangent basis."""
    ref = np.zeros_like(normals)
    use_y = np.abs(normals[:, 0]) > 0.8
    ref[~use_y, 0] = 1.0
    ref[use_y, 1] = 1.0
    e1 = _unit(ref - (ref * normals).sum(1, keepdims=True) * normals)
    return e1, np.cross(normals, e1)


def gradient_matrices(V: np.ndarray, e1: np.ndarray, e2: np.ndarray, src: np.ndarray,
                      dst: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """The least-squares tangent gradient as two real sparse (n, n) matrices (x and y parts
    in the frame (e1, e2)). Stencil edges ``src[e] -> dst[e]``: vertex src's fit uses the
    difference f[dst] − f[src]. Per vertex i, with z_j the tangent coordinates of x_j − x_i,
    g_i = (Σ z zᵀ + ε I)⁻¹ Σ z_j (f_j − f_i), ε = 1e-8 · trace (a regulariser for
    degenerate stencils)."""
    n = len(V)
    d = V[dst] - V[src]
    z = np.stack([(d * e1[src]).sum(1), (d * e2[src]).sum(1)], 1)          # (E, 2)
    A = np.zeros((n, 2, 2))
    np.add.at(A, src, z[:, :, None] * z[:, None, :])
    tr = A[:, 0, 0] + A[:, 1, 1]
    eps = 1e-8 * np.maximum(tr, 1e-300)
    A[:, 0, 0] += eps
    A[:, 1, 1] += eps
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    det[det == 0] = np.inf    # a vertex of no edge (no face): no gradient, not NaN
    inv = np.stack([np.stack([A[:, 1, 1], -A[:, 0, 1]], 1),
                    np.stack([-A[:, 1, 0], A[:, 0, 0]], 1)], 1) / det[:, None, None]
    c = np.einsum("eij,ej->ei", inv[src], z)                               # (E, 2)
    mats = []
    for part in range(2):
        diag = np.zeros(n)
        np.add.at(diag, src, -c[:, part])
        M = sp.coo_matrix((np.concatenate([c[:, part], diag]),
                           (np.concatenate([src, np.arange(n)]),
                            np.concatenate([dst, np.arange(n)]))), shape=(n, n))
        mats.append(M.tocsr().astype(np.float32))
    return mats[0], mats[1]


def _mesh_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directed 1-ring edges of a mesh (both directions, each once)."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = np.unique(np.concatenate([e, e[:, ::-1]]), axis=0)
    return e[:, 0], e[:, 1]


def shape_operators(points: np.ndarray, faces: np.ndarray | None = None,
                    k: int = DEFAULT_K) -> ShapeOperators:
    """Every operator of one shape (mesh when ``faces`` is given and non-empty, else point
    cloud), computed on the shape centred and scaled to unit area; see the module docstring.
    ``points`` (n, 3), ``faces`` (m, 3) or None; raises :class:`OperatorError` on bad input."""
    import robust_laplacian

    V, F = _check_points(points, faces)
    V = V - V.mean(0)
    if F is not None:
        area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                                    axis=1).sum()
    else:
        _, M0 = robust_laplacian.point_cloud_laplacian(V, n_neighbors=CLOUD_NEIGHBORS)
        area = float(M0.diagonal().sum())
    if not area > 0:
        raise OperatorError("the shape has zero area")
    scale = 1.0 / np.sqrt(area)
    V = V * scale
    if F is not None:
        L, M = mesh_laplacian(V, F)
    else:
        L, M = robust_laplacian.point_cloud_laplacian(V, n_neighbors=CLOUD_NEIGHBORS)
        L, M = L.tocsc(), M.tocsc()
    mass = np.asarray(M.diagonal(), np.float64)
    evals, evecs = _eigenpairs(L, M, k)
    if F is not None:
        F, pieces = _oriented_faces(F, len(V))
        normals = outward_normals(V, _mesh_normals(V, F), mass, pieces)
        src, dst = _mesh_edges(F)
    else:
        normals = cloud_normals(V, mass)
        nb = _knn(V, GRAD_NEIGHBORS)
        src, dst = np.repeat(np.arange(len(V)), nb.shape[1]), nb.ravel()
    e1, e2 = tangent_frames(normals)
    gx, gy = gradient_matrices(V, e1, e2, src, dst)
    return ShapeOperators(mass=mass.astype(np.float32), evals=evals.astype(np.float32),
                          evecs=evecs.astype(np.float32), grad_x=gx, grad_y=gy,
                          normals=normals.astype(np.float32), scale=float(scale),
                          kind="mesh" if F is not None else "cloud")


# ----------------------------------------------------------------------------- descriptors

def wks_descriptor(ops: ShapeOperators, n: int = 128) -> np.ndarray:
    """(n_vertices, n) float32 wave kernel signature from the unit-area eigenbasis
    (:func:`data_tools.spectral.wks`), each column standardised over the shape's area
    (mass-weighted mean 0, variance 1): intrinsic, so invariant to rigid motion, and
    scale-free."""
    return _standardise(_wks(ops.evals.astype(np.float64), ops.evecs.astype(np.float64), n),
                        ops.mass)


def hks_descriptor(ops: ShapeOperators, n: int = 16) -> np.ndarray:
    """(n_vertices, n) float32 heat kernel signature at n log-spaced times
    (:func:`data_tools.spectral.hks`), standardised like :func:`wks_descriptor`."""
    return _standardise(_hks(ops.evals.astype(np.float64), ops.evecs.astype(np.float64), n),
                        ops.mass)


def _standardise(D: np.ndarray, mass: np.ndarray) -> np.ndarray:
    w = mass.astype(np.float64) / mass.sum()
    mu = w @ D
    sd = np.sqrt(w @ (D - mu) ** 2)
    return ((D - mu) / np.maximum(sd, 1e-12)).astype(np.float32)


#: the DiffusionNet backbone's inputs (canon.nets.diffusionnet) and their sizes
INPUTS = ("wks", "hks", "xyz")
N_DESCRIPTORS = {"wks": 128, "hks": 16, "xyz": 3}


def input_features(inputs: str, ops: ShapeOperators, points: np.ndarray | None = None
                   ) -> np.ndarray:
    """The DiffusionNet input of one shape: (n, N_DESCRIPTORS[inputs]) float32. ``"wks"`` /
    ``"hks"`` from the operators (:func:`wks_descriptor`, :func:`hks_descriptor`); ``"xyz"``
    is ``points`` (n, 3), already normalised as the model's config says."""
    if inputs == "wks":
        return wks_descriptor(ops, N_DESCRIPTORS["wks"])
    if inputs == "hks":
        return hks_descriptor(ops, N_DESCRIPTORS["hks"])
    if inputs == "xyz":
        if points is None:
            raise ValueError("inputs 'xyz' need the points")
        return np.ascontiguousarray(points, np.float32)
    raise ValueError(f"inputs must be one of {INPUTS}, got {inputs!r}")


# ----------------------------------------------------------------------------- cache

_ARRAYS = ("mass", "evals", "evecs", "normals")


def operator_key(points: np.ndarray, faces: np.ndarray | None, k: int) -> str:
    """sha256 hex of what the operators depend on: the points' and faces' bytes (float32 /
    int64), k and :data:`OPERATOR_VERSION`."""
    h = hashlib.sha256(f"canon-operators-v{OPERATOR_VERSION}-k{int(k)}".encode())
    h.update(np.ascontiguousarray(points, np.float32).tobytes())
    if faces is not None and len(faces):
        h.update(b"faces")
        h.update(np.ascontiguousarray(faces, np.int64).tobytes())
    return h.hexdigest()


def _to_arrays(ops: ShapeOperators, key: str) -> dict:
    out = {a: getattr(ops, a) for a in _ARRAYS}
    for part, M in (("x", ops.grad_x), ("y", ops.grad_y)):
        M = M.tocsr()
        out[f"grad_{part}_data"], out[f"grad_{part}_indices"] = M.data, M.indices
        out[f"grad_{part}_indptr"] = M.indptr
    out["scale"] = np.float64(ops.scale)
    out["kind"] = np.array(ops.kind)
    out["key"] = np.array(key)
    out["checksum"] = np.array(_checksum(out))
    return out


def _checksum(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        if name != "checksum":
            h.update(name.encode())
            h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


def _from_arrays(z: dict) -> ShapeOperators:
    n = int(z["mass"].shape[0])
    grads = [sp.csr_matrix((z[f"grad_{p}_data"], z[f"grad_{p}_indices"], z[f"grad_{p}_indptr"]),
                           shape=(n, n)) for p in ("x", "y")]
    return ShapeOperators(mass=z["mass"], evals=z["evals"], evecs=z["evecs"], grad_x=grads[0],
                          grad_y=grads[1], normals=z["normals"], scale=float(z["scale"]),
                          kind=str(z["kind"]))


class OperatorCache:
    """One validated operator file per shape: ``root/operators/k{K}/{name}.npz``.

    :meth:`get` returns the stored operators when the file's key (the content hash of
    points, faces, k, version) matches and its checksum (over every array) holds; otherwise
    it computes them, writes them atomically (temporary file + rename, so a killed job leaves
    either the old file or the new one) and returns them. A truncated, bit-flipped or stale
    file is rebuilt with a one-line warning naming it. Files are independent, so a killed
    fill resumes shape by shape. ``computed`` / ``reused`` count what the calls did.
    """

    def __init__(self, root, k: int = DEFAULT_K):
        self.dir = Path(root) / "operators" / f"k{int(k)}"
        self.k = int(k)
        self.computed = 0
        self.reused = 0
        self.removed_temporaries = self._remove_dead_temporaries()

    def _remove_dead_temporaries(self) -> int:
        """Delete the temporary files (``.NAME.npz.PID.tmp``) that writers killed while
        writing left behind: those whose PID is no running process. Returns how many."""
        removed = 0
        for tmp in self.dir.glob(".*.tmp") if self.dir.is_dir() else ():
            try:
                pid = int(tmp.name.rsplit(".", 2)[-2])
                os.kill(pid, 0)              # raises when no such process
                continue
            except ProcessLookupError:
                pass
            except (ValueError, PermissionError):
                continue                    # not ours, or another user's live process
            tmp.unlink(missing_ok=True)
            removed += 1
        return removed

    def path(self, name: str) -> Path:
        return self.dir / f"{name}.npz"

    def load(self, name: str, key: str) -> ShapeOperators | None:
        """The stored operators of ``name`` if its file exists, is whole and has ``key``;
        else None (a damaged or stale file is reported)."""
        path = self.path(name)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as f:
                z = {a: f[a] for a in f.files}
            ok = str(z["checksum"]) == _checksum(z)
        except Exception as e:  # a damaged zip directory raises anything from np.load
            log.warning("%s: unreadable operator file (%s: %s); rebuilding it", path,
                        type(e).__name__, e)
            return None
        if not ok:
            log.warning("%s: operator file fails its checksum (damaged); rebuilding it", path)
            return None
        if str(z["key"]) != key:
            log.info("%s: operators of another mesh or k (stale); rebuilding", path)
            return None
        return _from_arrays(z)

    def get(self, name: str, points: np.ndarray, faces: np.ndarray | None) -> ShapeOperators:
        """The operators of shape ``name`` (points (n, 3), faces (m, 3) or None), from the
        cache or computed and stored."""
        key = operator_key(points, faces, self.k)
        ops = self.load(name, key)
        if ops is not None:
            self.reused += 1
            return ops
        try:
            ops = shape_operators(points, faces, self.k)
        except OperatorError as e:
            raise OperatorError(f"shape {name!r}: {e}") from e
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self.path(name)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.savez(f, **_to_arrays(ops, key))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        self.computed += 1
        return ops


_MEMO: "dict[str, ShapeOperators]" = {}
#: shapes whose operators :func:`cached_operators` keeps in memory
MEMO_SIZE = 64


def cached_operators(points: np.ndarray, faces: np.ndarray | None,
                     k: int = DEFAULT_K) -> ShapeOperators:
    """:func:`shape_operators`, memoised in memory by :func:`operator_key` (the last
    :data:`MEMO_SIZE` shapes): matching or validating the same shape again costs a hash."""
    key = operator_key(points, faces, k)
    ops = _MEMO.pop(key, None)
    if ops is None:
        ops = shape_operators(points, faces, k)
    _MEMO[key] = ops
    while len(_MEMO) > MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    return ops
