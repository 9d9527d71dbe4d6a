"""Tests for the geodesics package: closed-form distances, metric properties, the heat and
point-cloud approximations against their measured bounds, resumable matrices, components,
input validation and the command line."""

import json
import os
import subprocess
import sys

import igl
import numpy as np
import pytest

import geodesics as g
from geodesics.matrix import _Interrupted

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# --------------------------------------------------------------------------- fixtures


def grid(nx, ny=None, bump=0.0, size=1.0):
    """(nx*ny, 3) float64 flat (or bumpy) square grid over [0, size]^2 and its triangles."""
    ny = ny or nx
    V2, F = igl.triangulated_grid(nx, ny)
    V2 = V2 * size
    z = bump * np.sin(3 * V2[:, 0]) * np.cos(2 * V2[:, 1])
    return np.c_[V2, z], F.astype(np.int64)


def cylinder(n_theta=24, n_z=8, r=1.0, height=2.0):
    """Closed-around prism approximating a cylinder; vertex (j, i) at angle 2*pi*j/n_theta."""
    theta = 2 * np.pi * np.arange(n_theta) / n_theta
    z = np.linspace(0, height, n_z)
    T, Z = np.meshgrid(theta, z, indexing="ij")  # vertex index j * n_z + i
    V = np.c_[r * np.cos(T.ravel()), r * np.sin(T.ravel()), Z.ravel()]
    F = []
    for j in range(n_theta):
        j2 = (j + 1) % n_theta
        for i in range(n_z - 1):
            a, b, c, d = j * n_z + i, j2 * n_z + i, j2 * n_z + i + 1, j * n_z + i + 1
            F += [[a, b, c], [a, c, d]]
    return V, np.array(F, dtype=np.int64), theta, z


def rel_err(D, E):
    m = E > 0
    return float(np.mean(np.abs(D - E)[m] / E[m]))


@pytest.fixture(scope="module")
def bumpy():
    V, F = grid(14, bump=0.2)
    return V, F, g.exact_geodesic(V, F, np.arange(len(V)))


# --------------------------------------------------------------------------- closed forms


def test_exact_flat_grid_is_euclidean():
    V, F = grid(9, size=2.0)
    src = np.array([0, 40, 80, 13])
    D = g.exact_geodesic(V, F, src)
    assert D.shape == (4, len(V)) and D.dtype == np.float64
    np.testing.assert_allclose(D, np.linalg.norm(V[src][:, None] - V[None], axis=-1),
                               atol=1e-9)


def test_exact_cylinder_matches_unrolled_strip():
    n_theta, n_z, r = 24, 8, 1.0
    V, F, theta, z = cylinder(n_theta, n_z, r)
    src = np.array([0, 5 * n_z + 3, 17 * n_z + 7])
    D = g.exact_geodesic(V, F, src)
    j, i = np.divmod(np.arange(len(V)), n_z)
    chord = 2 * r * np.sin(np.pi / n_theta)  # the prism unrolls to a strip of these
    for row, s in enumerate(src):
        dj = np.abs(j - j[s])
        dj = np.minimum(dj, n_theta - dj)  # shorter way around
        dz = z[i] - z[i[s]]
        np.testing.assert_allclose(D[row], np.hypot(dj * chord, dz), atol=1e-9)
        # ... and the smooth cylinder's sqrt((r dtheta)^2 + dz^2) for points not far around
        near = dj <= n_theta // 4
        smooth = np.hypot(r * dj[near] * 2 * np.pi / n_theta, dz[near])
        np.testing.assert_allclose(D[row, near], smooth, rtol=0.01, atol=1e-9)


# --------------------------------------------------------------------------- metric properties


def test_exact_symmetric(bumpy):
    _, _, D = bumpy
    np.testing.assert_allclose(D, D.T, rtol=1e-5, atol=1e-9)
    assert np.all(np.diag(D) == 0)


def test_exact_triangle_inequality(bumpy):
    _, _, D = bumpy
    rng = np.random.default_rng(0)
    i, j, k = rng.integers(0, len(D), size=(3, 2000))
    assert np.all(D[i, k] <= D[i, j] + D[j, k] + 1e-9)


@pytest.mark.parametrize("solver", [g.ExactSolver, g.HeatSolver, g.GraphSolver])
def test_solver_matches_function_and_is_reusable(solver):
    V, F = grid(8, bump=0.1)
    s = solver(V, F)
    fn = {g.ExactSolver: g.exact_geodesic, g.HeatSolver: g.heat_geodesic,
          g.GraphSolver: g.graph_geodesic}[solver]
    np.testing.assert_allclose(s.distances([3, 7]), fn(V, F, [3, 7]))
    np.testing.assert_allclose(s.distances(5), s.distances([5]))
    assert s.distances([]).shape == (0, len(V))


def test_graph_dominates_exact(bumpy):
    V, F, D = bumpy
    G = g.graph_geodesic(V, F, np.arange(len(V)))
    assert np.all(G >= D - 1e-9)


# --------------------------------------------------------------------------- approximations


def test_heat_within_measured_bound(bumpy):
    V, F, D = bumpy
    src = np.arange(0, len(V), 5)
    # measured on this grid: extrapolated (default) 1.8 %, refine=1 0.95 %; single level
    # 3.5 % (batched and potpourri3d alike), single level refine=1 2.3 %
    assert rel_err(g.heat_geodesic(V, F, src), D[src]) < 0.025
    assert rel_err(g.heat_geodesic(V, F, src, refine=1), D[src]) < 0.015
    assert rel_err(g.heat_geodesic(V, F, src, use_robust=False), D[src]) < 0.025
    assert rel_err(g.heat_geodesic(V, F, src, extrapolate=False), D[src]) < 0.045
    assert rel_err(g.heat_geodesic(V, F, src, refine=1, extrapolate=False), D[src]) < 0.03
    assert rel_err(g.heat_geodesic(V, F, src, extrapolate=False, backend="pp3d"),
                   D[src]) < 0.045


def test_heat_extrapolation_beats_single_level(bumpy):
    V, F, D = bumpy
    src = np.arange(0, len(V), 3)
    two = rel_err(g.heat_geodesic(V, F, src), D[src])
    for kw in ({}, {"refine": 1}):  # both levels of the extrapolation, alone
        one = rel_err(g.heat_geodesic(V, F, src, extrapolate=False, **kw), D[src])
        assert two < 0.8 * one


def test_heat_batched_matches_potpourri3d(bumpy):
    """Own single-level heat method vs potpourri3d's: same discretisation up to the mass
    matrix (Voronoi vs barycentric) and the mollification, so close but not equal."""
    V, F, D = bumpy
    src = np.arange(0, len(V), 7)
    a = g.heat_geodesic(V, F, src, extrapolate=False)
    b = g.heat_geodesic(V, F, src, extrapolate=False, backend="pp3d")
    assert rel_err(a, b) < 0.01
    # and the extrapolation works on top of either backend
    e = g.heat_geodesic(V, F, src, backend="pp3d")
    assert rel_err(e, D[src]) < 0.03


def test_heat_rows_independent_of_batching():
    """A source's row is the same whichever batch it is solved in (columns never mix)."""
    V, F = grid(12, bump=0.1)
    src = np.array([5, 17, 80, 143, 2, 99, 64])
    full = g.HeatSolver(V, F).distances(src)
    small = g.HeatSolver(V, F, batch_size=3).distances(src)
    one = np.stack([g.HeatSolver(V, F).distances(int(s))[0] for s in src])
    np.testing.assert_array_equal(full, small)
    np.testing.assert_array_equal(full, one)
    assert np.all(full >= 0) and np.all(full[np.arange(len(src)), src] == 0)


def test_heat_robust_on_obtuse_mesh():
    """A sheared flat grid: every triangle obtuse, geodesics Euclidean. The plain cotan
    Laplacian has negative weights there (heat kernel changes sign, ~50 % error); the
    intrinsic Delaunay one does not."""
    V, F = grid(15)
    V[:, 0] += 1.5 * V[:, 1]
    assert np.all(igl.internal_angles(V, F).max(axis=1) > np.pi / 2)
    src = np.arange(0, len(V), 7)
    E = np.linalg.norm(V[src][:, None] - V[None], axis=-1)
    assert rel_err(g.heat_geodesic(V, F, src), E) < 0.035  # measured 2.4 %
    assert rel_err(g.heat_geodesic(V, F, src, extrapolate=False), E) < 0.04  # 2.9 %
    assert rel_err(g.heat_geodesic(V, F, src, use_robust=False), E) > 0.2  # 57 %


@pytest.mark.parametrize("kind", ["nonmanifold", "degenerate"])
def test_heat_finite_on_bad_meshes(kind):
    """A fin on an interior edge (not edge-manifold: no intrinsic Delaunay, plain mollified
    cotan) or a zero-length edge plus a zero-area sliver: finite, >= 0, 0 at the source.
    (libigl's exact MMP itself fails on the zero-length edge: std::bad_alloc.)"""
    V, F = grid(8)
    if kind == "nonmanifold":
        e = F[20][:2]
        V = np.r_[V, [[*V[e].mean(axis=0)[:2], 0.3]]]
        F = np.r_[F, [[e[0], e[1], len(V) - 1]]]
        assert not igl.is_edge_manifold(F)[0]
    else:
        V[9] = V[10]
        V[27] = (V[26] + V[28]) / 2
    src = [0, 10, 30]
    # the grid stays flat (the fin stands on an edge, the sliver lies in the plane): its
    # geodesics are Euclidean distances
    E = np.linalg.norm(V[src][:, None] - V[None, :64], axis=-1)
    for kw in ({}, {"extrapolate": False}, {"use_robust": False}):
        D = g.heat_geodesic(V, F, src, **kw)
        assert np.all(np.isfinite(D)) and np.all(D[np.arange(3), src] == 0)
        assert rel_err(D[:, :64], E) < 0.1, kw                # measured 3-7 %


def test_heat_ignores_face_orientation(bumpy):
    """Faces of a patch turned the other way (as in SHREC'16's null david): the same rows as
    the consistently oriented mesh. libigl's upsample, which the fine level needs, tears the
    mesh along such a seam (28 extra vertices here; corrupt memory on david) unless the
    solver orients the faces first."""
    V, F, _ = bumpy
    Fb = F.copy()
    Fb[40:90] = Fb[40:90][:, [0, 2, 1]]
    src = [0, 77, 150]
    D, Db = g.heat_geodesic(V, F, src), g.heat_geodesic(V, Fb, src)
    assert np.all(np.isfinite(Db))
    np.testing.assert_allclose(Db, D, rtol=1e-5, atol=1e-6)  # float32 Poisson solve


def test_nan_rows_are_refused_not_stored(tmp_path, monkeypatch):
    """A solver that returns NaN rows stops the matrix with an error; no file is left that
    a later run would take for finished."""
    from geodesics import solvers

    V, F = grid(6)
    real = solvers.HeatSolver.distances

    def nan_rows(self, sources):
        D = real(self, sources)
        D[0, 3] = np.nan
        return D

    monkeypatch.setattr(solvers.HeatSolver, "distances", nan_rows)
    out = tmp_path / "D.npy"
    with pytest.raises(FloatingPointError, match="NaN distances"):
        g.distance_matrix(V, F, method="heat", out=str(out), n_jobs=1)
    assert not out.exists() or os.path.exists(g.sidecar_path(str(out)))


def test_heat_factor_solves_spd_system():
    from geodesics._heat import _Factor

    V, F = grid(10, bump=0.3)
    K = -igl.cotmatrix(V, F)
    A = (igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI) + 0.01 * K).tocsc()
    B = np.random.default_rng(0).random((len(V), 5))
    for spec in ("MMD_AT_PLUS_A", "NATURAL"):
        fac = _Factor(A, permc_spec=spec, max_supernode=4)
        np.testing.assert_allclose(A @ fac.solve(B.copy()), B, atol=1e-12)
    x32 = _Factor(A, dtype=np.float32).solve(B)
    assert x32.dtype == np.float32
    np.testing.assert_allclose(A @ x32, B, atol=1e-4)
    with pytest.raises(np.linalg.LinAlgError):
        _Factor(-A)


def test_pointcloud_heat_roughly_euclidean_on_grid():
    V2, _ = igl.triangulated_grid(20, 20)
    P = np.c_[V2, np.zeros(len(V2))]
    src = [0, 210, 399]
    D = g.pointcloud_geodesic(P, src)
    E = np.linalg.norm(P[src][:, None] - P[None], axis=-1)
    assert D.shape == (3, 400)
    assert rel_err(D, E) < 0.06  # measured 2.4 %
    assert np.abs(D - E).max() < 0.1


# --------------------------------------------------------------------------- components


def two_pieces():
    V1, F1 = grid(6)
    V2, F2 = grid(5)
    V = np.r_[V1, V2 + [5.0, 0, 0], [[9.0, 9.0, 9.0]]]  # last vertex: used by no face
    F = np.r_[F1, F2 + len(V1)]
    return V, F, len(V1), len(V2)


@pytest.mark.parametrize("method", ["exact", "heat", "graph"])
def test_disconnected_mesh_inf_across_components(method):
    V, F, n1, n2 = two_pieces()
    n, k = len(V), g.mesh_components(V, F)[0]
    assert k == 3
    fn = {"exact": g.exact_geodesic, "heat": g.heat_geodesic, "graph": g.graph_geodesic}
    D = fn[method](V, F, [0, n1 + 3, n - 1])
    assert np.all(np.isinf(D[0, n1:])) and np.all(np.isfinite(D[0, :n1]))
    assert np.all(np.isinf(D[1, :n1])) and np.all(np.isinf(D[1, n - 1:]))
    assert np.all(np.isfinite(D[1, n1:n1 + n2]))
    assert D[2, n - 1] == 0 and np.all(np.isinf(D[2, :n - 1]))
    # distances inside a component are those of the component alone
    V1, F1 = grid(6)
    np.testing.assert_allclose(D[0, :n1], fn[method](V1, F1, [0])[0], atol=1e-9)


def test_distance_matrix_disconnected_then_finite_fill():
    V, F, n1, _ = two_pieces()
    D = g.distance_matrix(V, F, "exact", progress=False, n_jobs=1)
    assert np.isinf(D).any()
    filled = g.finite_fill(D)
    assert np.isfinite(filled).all() and filled.dtype == D.dtype
    np.testing.assert_array_equal(filled[np.isinf(D)], D[np.isfinite(D)].max())
    np.testing.assert_array_equal(filled[np.isfinite(D)], D[np.isfinite(D)])


def test_finite_fill_modes():
    D = np.array([[0.0, 1.0, np.inf], [2.0, 0.0, np.inf], [np.inf, np.inf, np.inf]])
    np.testing.assert_array_equal(g.finite_fill(D), [[0, 1, 2], [2, 0, 2], [2, 2, 2]])
    np.testing.assert_array_equal(g.finite_fill(D, per="row"), [[0, 1, 1], [2, 0, 2], [2, 2, 2]])
    assert np.isinf(D).any()  # not in place by default
    g.finite_fill(D, inplace=True)
    assert np.isfinite(D).all()
    with pytest.raises(ValueError, match="per"):
        g.finite_fill(D, per="column")


# --------------------------------------------------------------------------- distance_matrix


@pytest.mark.parametrize("method", ["exact", "heat", "graph"])
def test_distance_matrix_matches_solver(method):
    V, F = grid(7, bump=0.1)
    D = g.distance_matrix(V, F, method, progress=False, n_jobs=1, chunk_size=10)
    assert D.shape == (len(V), len(V)) and D.dtype == np.float32
    ref = g.SOLVERS[method](V, F).distances(np.arange(len(V)))
    np.testing.assert_allclose(D, ref, rtol=1e-6, atol=1e-6)
    S = g.distance_matrix(V, F, method, sources=[4, 2], progress=False, dtype=np.float64)
    assert S.shape == (2, len(V)) and S.dtype == np.float64
    np.testing.assert_allclose(S, ref[[4, 2]], rtol=1e-12)


def test_distance_matrix_parallel_exact_resume(tmp_path):
    V, F = grid(8, bump=0.2)
    out = tmp_path / "D.npy"
    ref = g.exact_geodesic(V, F, np.arange(len(V)))
    with pytest.raises(_Interrupted):
        g.distance_matrix(V, F, "exact", out=out, n_jobs=2, chunk_size=8, progress=False,
                          _stop_after_chunks=3)
    state = json.loads(open(g.sidecar_path(out)).read())
    assert len(state["done"]) == 3
    D = g.distance_matrix(V, F, "exact", out=out, n_jobs=2, chunk_size=8, progress=False)
    assert isinstance(D, np.memmap) and not os.path.exists(g.sidecar_path(out))
    np.testing.assert_allclose(np.load(out), ref, rtol=1e-6)


@pytest.mark.parametrize("n", [1, 2, 7, 10])
def test_once_targets_cover_every_pair_once(n):
    from geodesics.matrix import once_targets

    count = np.zeros((n, n), dtype=int)
    sizes = []
    for i in range(n):
        t = once_targets(i, n)
        assert t.dtype == np.int64 and i not in t
        sizes.append(len(t))
        count[i, t] += 1
        count[t, i] += 1
    assert np.all(count + np.eye(n, dtype=int) == 1)  # each pair {i, j} once, i != j
    assert max(sizes) - min(sizes) <= 1


def test_exact_distances_to_is_the_row_subset():
    V, F, n1, n2 = two_pieces()
    solver = g.ExactSolver(V, F)
    full = solver.distances([3, n1 + 2, len(V) - 1])
    for r, s in enumerate([3, n1 + 2, len(V) - 1]):
        t = np.array([0, 5, n1 + 4, len(V) - 1, s])
        np.testing.assert_array_equal(solver.distances_to(s, t), full[r, t])
        assert solver.distances_to(s, []).shape == (0,)
    with pytest.raises(ValueError, match="targets index"):
        solver.distances_to(0, [len(V)])
    with pytest.raises(ValueError, match="source index"):
        solver.distances_to(-1, [0])


def test_exact_all_pairs_computes_each_pair_once(tmp_path):
    """The all-pairs exact matrix is exactly symmetric and equals the full rows to MMP's own
    asymmetry (~1e-6), serially, in parallel and after an interrupted run."""
    V, F = grid(9, bump=0.3)
    ref = g.exact_geodesic(V, F, np.arange(len(V)))
    D1 = g.distance_matrix(V, F, "exact", progress=False, n_jobs=1, dtype=np.float64)
    np.testing.assert_array_equal(D1, D1.T)
    np.testing.assert_allclose(D1, ref, rtol=1e-6, atol=1e-9)
    out = tmp_path / "D.npy"
    with pytest.raises(_Interrupted):
        g.distance_matrix(V, F, "exact", out=out, n_jobs=2, chunk_size=5, progress=False,
                          dtype=np.float64, _stop_after_chunks=4)
    D2 = g.distance_matrix(V, F, "exact", out=out, n_jobs=2, chunk_size=5, progress=False,
                           dtype=np.float64)
    np.testing.assert_array_equal(np.asarray(D2), D1)


def test_resume_skips_finished_chunks_and_restarts_on_new_input(tmp_path):
    V, F = grid(7, bump=0.1)
    n, out, cs = len(V), tmp_path / "D.npy", 5
    with pytest.raises(_Interrupted):
        g.distance_matrix(V, F, "heat", out=out, chunk_size=cs, progress=False,
                          _stop_after_chunks=2)
    done = json.loads(open(g.sidecar_path(out)).read())["done"]
    assert sorted(done) == [0, 1]
    # Mark a finished chunk: a true resume must keep it, not recompute it.
    mm = np.lib.format.open_memmap(out, mode="r+")
    mm[:cs] = -1.0
    mm.flush()
    del mm
    D = g.distance_matrix(V, F, "heat", out=out, chunk_size=cs, progress=False)
    assert np.all(D[:cs] == -1.0)
    ref = g.heat_geodesic(V, F, np.arange(n)).astype(np.float32)
    np.testing.assert_allclose(D[cs:], ref[cs:], rtol=1e-6)
    del D
    # Interrupt again, then resume with different vertices: the sidecar key differs, so the
    # partial file is discarded and every row is recomputed for the new input.
    with pytest.raises(_Interrupted):
        g.distance_matrix(V, F, "heat", out=out, chunk_size=cs, progress=False,
                          _stop_after_chunks=1)
    mm = np.lib.format.open_memmap(out, mode="r+")
    mm[:cs] = -1.0
    mm.flush()
    del mm
    V2 = V * 2.0
    D2 = g.distance_matrix(V2, F, "heat", out=out, chunk_size=cs, progress=False)
    np.testing.assert_allclose(D2, 2 * ref, rtol=1e-5, atol=1e-6)


def test_resume_key_tracks_solver_version(monkeypatch):
    """A heat matrix started by older code (other VERSION) is not resumed with new rows; the
    exact/graph keys carry no version, so their unfinished runs still resume."""
    from geodesics.matrix import _job_key

    V, F = grid(4)
    src = np.arange(len(V))

    def key(method):
        return _job_key(V, F, method, src, np.dtype(np.float32), 8, False, {})

    before = {m: key(m) for m in ("heat", "exact", "graph")}
    assert not hasattr(g.ExactSolver, "VERSION") and not hasattr(g.GraphSolver, "VERSION")
    monkeypatch.setattr(g.HeatSolver, "VERSION", g.HeatSolver.VERSION + 1)
    assert key("heat") != before["heat"]
    assert key("exact") == before["exact"] and key("graph") == before["graph"]


def test_symmetrize(tmp_path):
    V, F = grid(7, bump=0.2)
    D = g.distance_matrix(V, F, "heat", progress=False, dtype=np.float64)
    S = g.distance_matrix(V, F, "heat", progress=False, dtype=np.float64, symmetrize=True,
                          out=tmp_path / "S.npy")
    np.testing.assert_allclose(S, (D + D.T) / 2, rtol=1e-12)
    assert not os.path.exists(g.sidecar_path(tmp_path / "S.npy"))
    T = D.copy()
    g.symmetrize_inplace(T, block=3)  # tiles smaller than the matrix
    np.testing.assert_allclose(T, (D + D.T) / 2, rtol=1e-12)
    with pytest.raises(ValueError, match="all-pairs"):
        g.distance_matrix(V, F, "heat", sources=[0, 1], symmetrize=True, progress=False)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("V, F, match", [
    (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), "empty mesh"),
    (np.eye(3), np.zeros((0, 3), dtype=np.int64), "empty mesh"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]]), [[0, 1, 2]], "non-finite"),
    (np.eye(3), [[0, 1, 3]], "outside"),
    (np.eye(3), [[0, 1, -1]], "outside"),
    (np.eye(3), [[0.0, 1.0, 2.0]], "integer"),
    (np.eye(3), [[0, 1, 1]], "repeat"),
    (np.eye(3)[:, :2], [[0, 1, 2]], "shape"),
    (np.eye(3), [[0, 1, 2, 0]], "shape"),
])
@pytest.mark.parametrize("solver", [g.ExactSolver, g.HeatSolver, g.GraphSolver])
def test_bad_mesh_raises(V, F, match, solver):
    with pytest.raises(ValueError, match=match):
        solver(V, F)


@pytest.mark.parametrize("fn", [g.exact_geodesic, g.heat_geodesic, g.graph_geodesic])
@pytest.mark.parametrize("src, match", [([9], "out of range"), ([-1], "out of range"),
                                        ([0.5], "integer"), ([[0, 1]], "1-D")])
def test_bad_sources_raise(fn, src, match):
    V, F = grid(3)
    with pytest.raises(ValueError, match=match):
        fn(V, F, src)


def test_bad_arguments_raise():
    V, F = grid(3)
    with pytest.raises(ValueError, match="method"):
        g.distance_matrix(V, F, "fast", progress=False)
    with pytest.raises(ValueError, match="out of range"):
        g.distance_matrix(V, F, "graph", sources=[100], progress=False)
    with pytest.raises(ValueError, match="dtype"):
        g.distance_matrix(V, F, "graph", dtype=np.int32, progress=False)
    with pytest.raises(ValueError, match="t_coef"):
        g.HeatSolver(V, F, t_coef=-1.0)
    with pytest.raises(ValueError, match="backend"):
        g.HeatSolver(V, F, backend="cuda")
    with pytest.raises(ValueError, match="batch_size"):
        g.HeatSolver(V, F, batch_size=0)
    with pytest.raises(ValueError, match="alpha"):
        g.HeatSolver(V, F, alpha=np.nan)
    with pytest.raises(ValueError, match="at least 31"):
        g.PointCloudHeatSolver(V)
    with pytest.raises(ValueError, match="non-finite"):
        g.pointcloud_geodesic(np.full((40, 3), np.nan), [0])


# --------------------------------------------------------------------------- command line


def test_cli_main(tmp_path, capsys):
    from geodesics.__main__ import main

    V, F = grid(6, bump=0.1)
    mesh, out = tmp_path / "tiny.off", tmp_path / "D.npy"
    igl.write_triangle_mesh(str(mesh), V, F)
    assert main([str(mesh), "--method", "graph", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "36 vertices" in printed and "36 x 36 float32" in printed
    np.testing.assert_allclose(np.load(out), g.graph_geodesic(V, F, np.arange(36)), rtol=1e-6)
    assert not os.path.exists(g.sidecar_path(out))
    with pytest.raises(SystemExit):
        main([str(tmp_path / "missing.off")])


@pytest.mark.parametrize("flags, kw", [([], {}), (["--no-extrapolate"], {"extrapolate": False}),
                                       (["--backend", "pp3d", "--t-coef", "0.4"],
                                        {"backend": "pp3d", "t_coef": 0.4})])
def test_cli_heat_options(tmp_path, flags, kw):
    from geodesics.__main__ import main

    V, F = grid(7, bump=0.1)
    mesh, out = tmp_path / "tiny.off", tmp_path / "H.npy"
    igl.write_triangle_mesh(str(mesh), V, F)
    assert main([str(mesh), "--method", "heat", "--out", str(out), "--no-progress"] + flags) == 0
    np.testing.assert_allclose(np.load(out), g.heat_geodesic(V, F, np.arange(49), **kw),
                               rtol=1e-5, atol=1e-6)
    # the CLI options map onto the same solver kwargs as a distance_matrix call
    D = g.distance_matrix(V, F, "heat", out=out, progress=False, solver_kwargs=kw)
    np.testing.assert_array_equal(np.asarray(D), np.load(out))
    with pytest.raises(SystemExit):
        main([str(mesh), "--method", "graph", "--no-extrapolate"])


def test_cli_module_runs(tmp_path):
    V, F = grid(5)
    mesh, out = tmp_path / "tiny.ply", tmp_path / "E.npy"
    igl.write_triangle_mesh(str(mesh), V, F)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-m", "geodesics", str(mesh), "--method", "exact",
                          "--out", str(out), "--jobs", "1", "--sources", "0:10"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "10 x 25 float32" in res.stdout
    np.testing.assert_allclose(np.load(out), g.exact_geodesic(V, F, np.arange(10)), rtol=1e-6)
