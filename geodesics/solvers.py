"""Geodesic distance solvers on triangle meshes and point clouds.

Every solver takes plain arrays (``V`` (n, 3) float64, ``F`` (m, 3) int64; other real/integer
dtypes are converted), validates them once in ``__init__``, does its precompute, and answers
``distances(sources) -> (k, n) float64``: row ``r`` holds the distance from vertex
``sources[r]`` to every vertex. The one-shot functions beside them build a solver and call it.

Disconnected meshes: each connected component (vertices joined by face edges; a vertex that
no face uses is a component of its own) is solved separately, and distances between vertices
of different components are ``np.inf`` for every mesh method. The backends would otherwise
return zeros (libigl's MMP) or finite garbage (the heat method) across components.

Accuracy and cost, measured on FAUST_r ``tr_reg_080`` (5000 vertices), one thread, on a
shared, heavily loaded 2-core machine (exact measured at 0.28-0.65 s per source there, 0.19 s
when idle; the speed-up is taken in the same run), mean relative error against exact over all
(source, vertex) pairs with nonzero distance (see ``benchmarks/test_bench_geodesics.py``);
heat methods batched 64 sources per solve, as :func:`geodesics.distance_matrix` runs them:

==========================  ==========  ========  ==========================================
method                      per source  vs exact  mean relative error vs exact
==========================  ==========  ========  ==========================================
exact                       ~0.2 s      1x        0 (MMP, libigl ``exact_geodesic``)
heat (default)              ~1.5 ms     ~330x     0.77 % all 25M pairs of tr_reg_080;
                                                  0.66-0.81 % on 4 FAUST_r, 0.86-1.27 % on
                                                  4 TOSCA_r shapes (two-level extrapolated)
heat, ``refine=1``          ~7-12 ms    ~40x      0.73 % (levels 1 + 2 extrapolated)
heat, ``extrapolate=False`` ~0.15-0.3   >1000x    1.74 % (one level, ``t_coef=0.5``)
heat, single, ``refine=1``  ~1 ms       ~460x     1.26 %
heat, ``backend="pp3d"``    ~1-2 ms     ~240x     1.71 % (potpourri3d, one source at a time)
graph                       ~0.5 ms     ~1000x    ~5 % (Dijkstra on edge lengths; too long)
==========================  ==========  ========  ==========================================

The heat method's relative error is largest next to the source (4 % within 1.5 mean edge
lengths h) but those pairs are few: pairs closer than 5 h are 2.4 % of all pairs and carry
7 % of the mean error; most of it sits at 20-50 h.
"""

from __future__ import annotations

import igl
import numpy as np
import potpourri3d as pp3d
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from ._heat import HeatLevel
from ._validate import check_mesh, check_points, check_sources

#: ``t_coef`` picked for the heat method: the diffusion time is ``t_coef * h**2`` with ``h``
#: the mean edge length. A sweep over 0.15-1.0 on six FAUST_r shapes (10 random sources each)
#: gave mean relative errors 3.0, 2.5, 2.0, 1.8, 1.73, 1.74, 1.9 % at t_coef
#: 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8; potpourri3d's default of 1.0 gives ~2.1 %.
HEAT_T_COEF = 0.5
#: ``t_coef`` for ``refine=1`` (the mesh is split 1 -> 4 first, so h halves); best on FAUST_r.
HEAT_T_COEF_REFINED = 1.0
#: Coarse-level ``t_coef`` of the default two-level extrapolation (the fine level, split
#: 1 -> 4, uses twice it in its own halved edge length: half the absolute time).
HEAT_EXTRAP_T_COEF = 0.25
#: Weight of the extrapolation ``D_fine + alpha * (D_fine - D_coarse)``.
HEAT_EXTRAP_ALPHA = 1.5

_EMPTY = np.zeros(0, dtype=np.int64)


def mesh_components(V, F) -> tuple[int, np.ndarray]:
    """Connected components of a triangle mesh.

    V: (n, 3) float, F: (m, 3) int. Returns (n_components, labels (n,) int64); a vertex that
    no face uses forms a component of its own.
    """
    V, F = check_mesh(V, F)
    return _components(V.shape[0], F)


def _components(n: int, F: np.ndarray) -> tuple[int, np.ndarray]:
    E = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    A = sp.coo_matrix((np.ones(len(E), dtype=np.int8), (E[:, 0], E[:, 1])), shape=(n, n))
    k, labels = connected_components(A, directed=False)
    return int(k), labels.astype(np.int64)


class _Part:
    """One connected component: global vertex ids, its sub-mesh and a lazily built backend."""

    __slots__ = ("verts", "V", "F", "backend")

    def __init__(self, verts, V, F):
        self.verts, self.V, self.F, self.backend = verts, V, F, None


class _MeshSolver:
    """Shared part of the mesh solvers: validation, component split, row assembly."""

    def __init__(self, V, F):
        self.V, self.F = check_mesh(V, F)
        self.n = self.V.shape[0]
        self.n_components, self.labels = _components(self.n, self.F)
        # Position of each vertex inside its component's sub-mesh.
        self._local = np.zeros(self.n, dtype=np.int64)
        self._parts: list[_Part] = []
        if self.n_components == 1:
            self._local[:] = np.arange(self.n)
            self._parts.append(_Part(np.arange(self.n), self.V, self.F))
            return
        order = np.argsort(self.labels, kind="stable")
        bounds = np.searchsorted(self.labels[order], np.arange(self.n_components + 1))
        face_label = self.labels[self.F[:, 0]]
        face_order = np.argsort(face_label, kind="stable")
        face_bounds = np.searchsorted(face_label[face_order],
                                      np.arange(self.n_components + 1))
        for c in range(self.n_components):
            verts = order[bounds[c]:bounds[c + 1]]
            self._local[verts] = np.arange(len(verts))
            Fc = self._local[self.F[face_order[face_bounds[c]:face_bounds[c + 1]]]]
            self._parts.append(_Part(verts, self.V[verts], np.ascontiguousarray(Fc)))

    def distances(self, sources) -> np.ndarray:
        """sources: int or (k,) int -> (k, n) float64 distances; np.inf across components."""
        src = check_sources(sources, self.n)
        out = np.full((len(src), self.n), np.inf)
        for r, s in enumerate(src):
            part = self._parts[self.labels[s]]
            if len(part.F) == 0:  # isolated vertex
                out[r, s] = 0.0
                continue
            if part.backend is None:
                part.backend = self._build(part.V, part.F)
            out[r, part.verts] = self._solve(part, int(self._local[s]))
        return out

    def _build(self, V, F):
        raise NotImplementedError

    def _solve(self, part: _Part, s: int) -> np.ndarray:
        raise NotImplementedError


class ExactSolver(_MeshSolver):
    """Exact polyhedral geodesics (MMP, libigl ``exact_geodesic``).

    V: (n, 3) float64, F: (m, 3) int64. ``distances(sources)`` -> (k, n) float64, about
    0.25 s per source on a 5000-vertex mesh and linear-to-quadratic in n. No precompute; the
    class exists for a uniform interface and the component split. MMP results are not exactly
    symmetric (d(i, j) and d(j, i) differ by ~1e-6 relative). ``distances_to(source,
    targets)`` answers a subset of a row for less (it is how all-pairs matrices compute each
    pair once).
    """

    def _build(self, V, F):
        return np.arange(V.shape[0], dtype=np.int64)  # all targets

    def _solve(self, part, s):
        return igl.exact_geodesic(part.V, part.F, np.array([s], dtype=np.int64), _EMPTY,
                                  part.backend, _EMPTY)

    def distances_to(self, source: int, targets) -> np.ndarray:
        """Distances from vertex ``source`` to the vertices ``targets`` ((t,) int) -> (t,) float64.

        Cheaper than a full row when the targets are a part of the mesh: libigl propagates
        over the whole component either way (~0.07 s on a 5000-vertex FAUST_r mesh), then
        traces the geodesic path back from every target, which is ~3/4 of the cost of a full
        row (~0.2 s of ~0.27 s). :func:`geodesics.distance_matrix` uses it to compute every
        pair of an all-pairs matrix once. np.inf across components.
        """
        s = int(check_sources(source, self.n, "source")[0])
        t = check_sources(targets, self.n, "targets")
        out = np.full(len(t), np.inf)
        part = self._parts[self.labels[s]]
        same = self.labels[t] == self.labels[s]
        if len(part.F) == 0:
            out[t == s] = 0.0
            return out
        if same.any():
            local = np.ascontiguousarray(self._local[t[same]], dtype=np.int64)
            out[same] = igl.exact_geodesic(part.V, part.F,
                                           np.array([self._local[s]], dtype=np.int64),
                                           _EMPTY, local, _EMPTY)
        return out


class HeatSolver(_MeshSolver):
    """Heat-method geodesics, by default two-level extrapolated to under 1 % mean error.

    V: (n, 3) float64, F: (m, 3) int64. ``distances(sources)`` -> (k, n) float64.

    Default (``extrapolate=True``): the heat method is solved on the mesh (``t_coef`` 0.25)
    and on its 1 -> 4 midpoint subdivision (same surface, half the edge length, ``t`` halved),
    and the two are combined as ``D = D_fine + alpha * (D_fine - D_coarse)`` (``alpha`` 1.5),
    a Richardson-style extrapolation that cancels most of the heat method's smoothing and
    discretisation error, which shrink together as h and t go down. ~0.8 % mean relative
    error on FAUST_r, ~1 % on TOSCA_r, at ~1.5 ms per source (batched: 64 sources per solve);
    without extrapolation the single solve is ~1.7 % at ~0.3 ms. See the module table.

    t_coef: diffusion time as a multiple of the squared mean edge length of the (coarse)
        level; ``None`` picks :data:`HEAT_EXTRAP_T_COEF` (0.25) when extrapolating, else
        :data:`HEAT_T_COEF` (0.5); :data:`HEAT_T_COEF_REFINED` (1.0) whenever ``refine > 0``
        (subdivided meshes want a larger coefficient: at 0.25-0.5 a single level 1 or 2 is
        2.5-3.5 % off on FAUST_r, and extrapolating levels 1 + 2 with 0.25 gives 5 %).
        The fine level of the extrapolation uses ``2 * t_coef`` in its own (halved) edge
        length, i.e. half the absolute time.
    use_robust: intrinsic Delaunay triangulation + intrinsic mollification (non-negative
        cotan weights, a positive heat kernel); needed on meshes with obtuse triangles (TOSCA_r:
        ~50 % error without it). Skipped for meshes that are not edge-manifold.
    refine: number of 1 -> 4 midpoint subdivisions (libigl ``upsample``) applied before the
        solve (the coarse level when extrapolating). The surface is unchanged, so exact
        distances are too, but the heat method's discretisation error shrinks. Each level
        costs ~4x the previous. Distances are reported on the original vertices only.
    extrapolate: combine levels ``refine`` and ``refine + 1`` as above (default), or solve
        level ``refine`` only.
    alpha: extrapolation weight; ``None`` picks :data:`HEAT_EXTRAP_ALPHA` (1.5).
    backend: ``"batched"`` (default: own heat method on libigl operators, one factorisation
        per level, ``batch_size`` sources per triangular solve) or ``"pp3d"`` (potpourri3d's
        ``MeshHeatMethodDistanceSolver``, one source at a time; ~1 ms per source per level).
    batch_size: sources per batched solve (memory ~ 4 * batch_size * 8 bytes per vertex of
        the finest level). The batched backend needs batches to be fast: one source at a time
        it costs ~15 ms per source on FAUST_r, 8 at a time ~3 ms, 64 ~1.5-2 ms; for a few
        single sources ``backend="pp3d"`` is quicker.
    """

    #: Bumped when the rows change for the same arguments (part of the resume key of
    #: :func:`geodesics.distance_matrix`): 2 = batched backend + extrapolation by default.
    VERSION = 2

    def __init__(self, V, F, t_coef: float | None = None, use_robust: bool = True,
                 refine: int = 0, extrapolate: bool = True, alpha: float | None = None,
                 backend: str = "batched", batch_size: int = 64):
        if int(refine) != refine or refine < 0:
            raise ValueError(f"refine must be a non-negative integer, got {refine!r}")
        if backend not in ("batched", "pp3d"):
            raise ValueError(f"backend must be 'batched' or 'pp3d', got {backend!r}")
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        extrapolate = bool(extrapolate)
        if t_coef is None:
            t_coef = (HEAT_T_COEF_REFINED if refine
                      else HEAT_EXTRAP_T_COEF if extrapolate else HEAT_T_COEF)
        if not np.isfinite(t_coef) or t_coef <= 0:
            raise ValueError(f"t_coef must be a positive number, got {t_coef!r}")
        if alpha is None:
            alpha = HEAT_EXTRAP_ALPHA
        if not np.isfinite(alpha):
            raise ValueError(f"alpha must be a finite number, got {alpha!r}")
        self.t_coef, self.use_robust, self.refine = float(t_coef), bool(use_robust), int(refine)
        self.extrapolate, self.alpha = extrapolate, float(alpha)
        self.backend, self.batch_size = backend, int(batch_size)
        #: (subdivisions, t_coef) of each level: one, or coarse then fine.
        self.levels = [(self.refine, self.t_coef)]
        if extrapolate:
            self.levels.append((self.refine + 1, 2.0 * self.t_coef))
        super().__init__(V, F)
        # Factor eagerly for the usual single-component mesh, so timing a solve excludes it.
        if self.n_components == 1:
            self._parts[0].backend = self._build(self.V, self.F)

    def _build(self, V, F):
        # One orientation for every face of the component: the heat method itself does not
        # depend on it, but libigl's upsample reads corrupt memory (NaN rows or a segfault)
        # on a mesh whose neighbouring faces disagree (SHREC'16's null david and michael).
        F = np.ascontiguousarray(igl.bfs_orient(F)[0], dtype=np.int64)
        out = []
        for r, tc in self.levels:
            VL, FL = V, F
            if r:
                VU, FU = igl.upsample(V, F, r)
                # upsample keeps the original vertices first; rows are read at [:n].
                if not np.array_equal(VU[:V.shape[0]], V):
                    raise RuntimeError("igl.upsample reordered vertices; cannot refine")
                VL, FL = np.ascontiguousarray(VU), np.ascontiguousarray(FU, dtype=np.int64)
            if self.backend == "pp3d":
                out.append(pp3d.MeshHeatMethodDistanceSolver(VL, FL, t_coef=tc,
                                                             use_robust=self.use_robust))
            else:
                out.append(HeatLevel(VL, FL, tc, robust=self.use_robust))
        return out

    def distances(self, sources) -> np.ndarray:
        """sources: int or (k,) int -> (k, n) float64 distances; np.inf across components.

        Sources are solved ``batch_size`` at a time per connected component."""
        src = check_sources(sources, self.n)
        out = np.full((len(src), self.n), np.inf)
        lab = self.labels[src]
        for c in np.unique(lab):
            rows = np.flatnonzero(lab == c)
            part = self._parts[c]
            if len(part.F) == 0:  # isolated vertex
                out[rows, src[rows]] = 0.0
                continue
            if part.backend is None:
                part.backend = self._build(part.V, part.F)
            for a in range(0, len(rows), self.batch_size):
                rb = rows[a:a + self.batch_size]
                D = self._solve_batch(part, self._local[src[rb]])
                if len(part.verts) == self.n:  # the usual single-component mesh
                    out[rb] = D
                else:
                    out[np.ix_(rb, part.verts)] = D
        return out

    def _solve_batch(self, part, s: np.ndarray) -> np.ndarray:
        """s: (k,) local source ids -> (k, n_part) distances on the part's own vertices."""
        n = part.V.shape[0]
        Ds = []
        for lv in part.backend:
            if self.backend == "pp3d":
                Ds.append(np.stack([lv.compute_distance(int(i))[:n] for i in s]))
            else:
                Ds.append(lv.distances(s, n))
        D = Ds[0] if len(Ds) == 1 else Ds[1] + self.alpha * (Ds[1] - Ds[0])
        np.maximum(D, 0.0, out=D)
        D[np.arange(len(s)), s] = 0.0
        return D

    def _solve(self, part, s):
        return self._solve_batch(part, np.array([s], dtype=np.int64))[0]


class GraphSolver(_MeshSolver):
    """Graph geodesics: Dijkstra on the mesh edges weighted by their Euclidean length.

    V: (n, 3) float64, F: (m, 3) int64. ``distances(sources)`` -> (k, n) float64. The cheap
    reference: always >= the exact distance (paths are restricted to edges), ~4-5 % too long
    on FAUST_r; unreachable vertices are np.inf natively. Symmetric up to rounding.
    """

    def __init__(self, V, F):
        super().__init__(V, F)
        E = np.sort(self.F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        E = np.unique(E, axis=0)
        w = np.linalg.norm(self.V[E[:, 0]] - self.V[E[:, 1]], axis=1)
        # Coincident vertices give zero-length edges, which csgraph would drop as "no edge".
        w = np.maximum(w, np.finfo(np.float64).tiny)
        self._graph = sp.csr_matrix((w, (E[:, 0], E[:, 1])), shape=(self.n, self.n))

    def distances(self, sources) -> np.ndarray:
        """sources: int or (k,) int -> (k, n) float64 distances; np.inf across components."""
        src = check_sources(sources, self.n)
        if len(src) == 0:
            return np.zeros((0, self.n))
        return np.atleast_2d(dijkstra(self._graph, directed=False, indices=src))


class PointCloudHeatSolver:
    """Heat-method geodesics on a point cloud (potpourri3d ``PointCloudHeatSolver``).

    P: (n, 3) float64 with n >= 31 (potpourri3d builds a 30-nearest-neighbour Laplacian).
    ``distances(sources)`` -> (k, n) float64. For shapes with no mesh; a few % error on
    well-sampled surfaces. Unlike the mesh solvers there is no component split: clusters
    far apart are not detected, so distances between them are unreliable rather than inf.
    """

    def __init__(self, P, t_coef: float = 1.0):
        self.P = check_points(P, "P")
        self.n = self.P.shape[0]
        if self.n < 31:
            raise ValueError(f"P has {self.n} points; the point-cloud heat method needs "
                             f"at least 31 (it uses 30 nearest neighbours)")
        if not np.isfinite(t_coef) or t_coef <= 0:
            raise ValueError(f"t_coef must be a positive number, got {t_coef!r}")
        self.t_coef = float(t_coef)
        self._solver = pp3d.PointCloudHeatSolver(self.P, t_coef=self.t_coef)

    def distances(self, sources) -> np.ndarray:
        """sources: int or (k,) int -> (k, n) float64 distances."""
        src = check_sources(sources, self.n)
        out = np.empty((len(src), self.n))
        for r, s in enumerate(src):
            out[r] = self._solver.compute_distance(int(s))
        return out


def exact_geodesic(V, F, sources) -> np.ndarray:
    """V: (n, 3) float64, F: (m, 3) int64, sources: int or (k,) int -> (k, n) float64.

    Exact polyhedral distances (MMP); np.inf across components. See :class:`ExactSolver`.
    """
    return ExactSolver(V, F).distances(sources)


def heat_geodesic(V, F, sources, t_coef: float | None = None, use_robust: bool = True,
                  refine: int = 0, extrapolate: bool = True, alpha: float | None = None,
                  backend: str = "batched") -> np.ndarray:
    """V: (n, 3) float64, F: (m, 3) int64, sources: int or (k,) int -> (k, n) float64.

    Heat-method distances (two-level extrapolated by default); np.inf across components.
    See :class:`HeatSolver`.
    """
    return HeatSolver(V, F, t_coef=t_coef, use_robust=use_robust, refine=refine,
                      extrapolate=extrapolate, alpha=alpha, backend=backend).distances(sources)


def graph_geodesic(V, F, sources) -> np.ndarray:
    """V: (n, 3) float64, F: (m, 3) int64, sources: int or (k,) int -> (k, n) float64.

    Dijkstra distances along mesh edges; np.inf across components. See :class:`GraphSolver`.
    """
    return GraphSolver(V, F).distances(sources)


def pointcloud_geodesic(P, sources, t_coef: float = 1.0) -> np.ndarray:
    """P: (n, 3) float64, sources: int or (k,) int -> (k, n) float64.

    Point-cloud heat-method distances. See :class:`PointCloudHeatSolver`.
    """
    return PointCloudHeatSolver(P, t_coef=t_coef).distances(sources)


#: Mesh methods accepted by :func:`geodesics.distance_matrix` and the CLI.
SOLVERS = {"exact": ExactSolver, "heat": HeatSolver, "graph": GraphSolver}
