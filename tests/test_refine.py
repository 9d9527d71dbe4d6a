"""ZoomOut refinement (canon.matching.refine): fixes local errors, keeps a correct map, checks input."""
import numpy as np
import pytest

from canon.matching.refine import ZoomOutRefiner, parse_schedule, spectral_basis, zoomout
from data_tools.spectral import cloud_basis, mesh_basis, shape_basis


def _blob(deform: float = 0.0):
    """A lumpy ellipsoid with no symmetry (642 vertices); ``deform`` bends it a little."""
    from data_tools.sources.toy import icosphere

    V, F = icosphere(3)
    V = V * np.array([1.0, 0.7, 0.5])
    V = V + 0.25 * np.exp(-8 * np.sum((V - [0.6, 0.3, 0.2]) ** 2, axis=1))[:, None] * V
    V[:, 2] += deform * np.sin(2.0 * V[:, 0])
    return V, F


def _noisy_map(V, rng, k=6):
    """Each vertex sent to a random one of its k nearest vertices (itself included)."""
    d = np.linalg.norm(V[:, None] - V[None], axis=2)
    near = np.argsort(d, axis=1)[:, :k]
    return near[np.arange(len(V)), rng.integers(0, k, len(V))]


def test_identity_is_kept():
    V, F = _blob()
    b = spectral_basis(V, F, 40)
    ident = np.arange(len(V))
    out = zoomout(ident, b, b, (10, 40, 5))
    assert out.dtype == np.int64 and out.shape == ident.shape
    assert np.mean(out == ident) > 0.99


@pytest.mark.parametrize("deform", [0.0, 0.1])
def test_local_errors_are_fixed(deform):
    VX, F = _blob()
    VY, _ = _blob(deform)
    rng = np.random.default_rng(0)
    init = _noisy_map(VY, rng)                     # ground truth is the identity
    bx, by = spectral_basis(VX, F, 40), spectral_basis(VY, F, 40)
    out = zoomout(init, bx, by, (10, 40, 2))
    err0 = np.linalg.norm(VY[init] - VY, axis=1).mean()
    err1 = np.linalg.norm(VY[out] - VY, axis=1).mean()
    assert err1 < 0.5 * err0, (err0, err1)


def test_refiner_caches_bases_and_names_shapes(shape_pair):
    x, y = shape_pair
    ref = ZoomOutRefiner((10, 30, 10))
    out = ref(x, y, np.arange(x.n))
    assert out.shape == (x.n,) and out.min() >= 0 and out.max() < y.n
    assert set(ref._bases) == {x.name, y.name}
    assert "ZoomOut" in ref.describe()


def test_bad_input():
    V, F = _blob()
    b = spectral_basis(V, F, 20)
    with pytest.raises(ValueError, match="outside"):
        zoomout(np.full(len(V), len(V)), b, b, (10, 20, 5))
    with pytest.raises(ValueError, match="integers"):
        zoomout(np.zeros(len(V) - 1, np.int64), b, b, (10, 20, 5))
    with pytest.raises(ValueError, match="at least 30"):
        zoomout(np.arange(len(V)), b, b, (10, 30, 5))
    with pytest.raises(ValueError, match="too few points"):
        spectral_basis(V[:25], None, 20)        # a cloud: more than 30 neighbours needed
    with pytest.raises(ValueError, match="too few vertices"):
        spectral_basis(V[:4], F[:2], 20)
    with pytest.raises(ValueError, match="K0:K1:STEP"):
        parse_schedule("20-100")
    with pytest.raises(ValueError, match="K0 <= K1"):
        parse_schedule("50:20:5")
    assert parse_schedule("20:100:5") == (20, 100, 5)


def test_match_with_zoomout_uses_the_mesh_or_the_cloud_basis(shape_pair):
    import torch

    from canon.matching.api import match
    from canon.nets.pointnet import PointNetSeg

    torch.manual_seed(0)
    model = PointNetSeg(k=8, width=0.25).eval()
    x, y = shape_pair
    plain = match(x.points, y.points, model)
    refined = match(x.points, y.points, model, refine="zoomout", faces_x=x.faces,
                    faces_y=y.faces, schedule=(5, 15, 5))
    assert plain.shape == refined.shape == (x.n,)
    assert refined.min() >= 0 and refined.max() < y.n
    np.testing.assert_array_equal(refined, zoomout(plain, spectral_basis(x.points, x.faces, 15),
                                                   spectral_basis(y.points, y.faces, 15),
                                                   (5, 15, 5)))
    clouds = match(x.points, y.points, model, refine="zoomout", schedule=(5, 15, 5))
    np.testing.assert_array_equal(clouds, zoomout(plain, spectral_basis(x.points, None, 15),
                                                  spectral_basis(y.points, None, 15), (5, 15, 5)))
    with pytest.raises(ValueError, match="none, zoomout, partial, auto"):
        match(x.points, y.points, model, refine="icp")


# ----------------------------------------------------------------------------- point clouds

def _sphere_cloud(n, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.standard_normal((n, 3))
    return P / np.linalg.norm(P, axis=1, keepdims=True)


def test_cloud_basis_of_a_random_sphere_has_the_closed_form_spectrum():
    b = cloud_basis(_sphere_cloud(2000), 16)
    exact = np.array([l * (l + 1) for l in range(4) for _ in range(2 * l + 1)], float)
    assert b.evals[0] < 1e-6
    rel = b.evals[1:] / exact[1:] - 1
    assert np.abs(rel).max() < 0.08, rel              # 2, 6, 12 (x3, x5, x7) within 8%
    # the multiplicities: a gap between the eigenvalue groups l = 1, 2, 3
    assert b.evals[4] > 2.5 * b.evals[3] and b.evals[9] > 1.7 * b.evals[8]
    assert abs(b.mass.sum() / (4 * np.pi) - 1) < 0.02  # lumped areas sum to the area
    G = b.evecs.T @ (b.mass[:, None] * b.evecs)        # M-orthonormal
    np.testing.assert_allclose(G, np.eye(16), atol=1e-8)


def test_cloud_basis_agrees_with_the_mesh_basis_on_an_ellipsoid():
    from data_tools.sources.toy import icosphere

    V, F = icosphere(4)
    V = V * np.array([1.0, 0.7, 0.5])                   # no closed form: compare with the mesh
    mesh = mesh_basis(V, F, 20)
    same = cloud_basis(V, 20)                           # the mesh's own vertices, no faces
    assert np.abs(same.evals[1:] / mesh.evals[1:] - 1).max() < 0.01
    idx = np.random.default_rng(1).choice(len(V), 1500, replace=False)
    sub = cloud_basis(V[idx], 20)                       # an uneven subsample
    assert np.abs(sub.evals[1:] / mesh.evals[1:] - 1).max() < 0.07
    # the same functions: the first non-constant mode of the cloud is a mesh mode restricted
    # to the cloud's points (|cosine| in the M inner product, mode 1 is simple here)
    f, g = mesh.evecs[idx, 1], sub.evecs[:, 1]
    cos = abs((f * sub.mass) @ g) / np.sqrt(((f * f) @ sub.mass) * ((g * g) @ sub.mass))
    assert cos > 0.98, cos
    assert shape_basis(V, None, 5).evals.shape == (5,)
    np.testing.assert_allclose(shape_basis(V, F, 5).evals, mesh.evals[:5])


@pytest.mark.parametrize("deform", [0.0, 0.1])
def test_zoomout_on_point_clouds_fixes_local_errors(deform):
    VX, _ = _blob()
    VY, _ = _blob(deform)
    rng = np.random.default_rng(0)
    init = _noisy_map(VY, rng)                         # ground truth is the identity
    bx, by = spectral_basis(VX, None, 40), spectral_basis(VY, None, 40)   # clouds: no faces
    out = zoomout(init, bx, by, (10, 40, 2))
    err0 = np.linalg.norm(VY[init] - VY, axis=1).mean()
    err1 = np.linalg.norm(VY[out] - VY, axis=1).mean()
    assert err1 < 0.5 * err0, (err0, err1)


def test_refiner_uses_the_cloud_basis_for_a_shape_without_faces(shape_pair):
    from dataclasses import replace

    x, y = shape_pair
    cx = replace(x, faces=None)
    ref = ZoomOutRefiner((10, 30, 10))
    out = ref(cx, y, np.arange(x.n) % y.n)
    assert out.shape == (x.n,) and out.min() >= 0 and out.max() < y.n
    np.testing.assert_allclose(ref._bases[cx.name].evals, cloud_basis(x.points, 30).evals)
    assert "point clouds" in ref.describe()


def test_each_step_compares_diracs_carried_by_the_map_as_in_the_zoomout_paper():
    """One ZoomOut step from a many-to-one map, against a dense evaluation of its definition:
    C = Phi_X^T M_X Phi_Y[map] (Y -> X coefficients), then map[i] = argmin_j
    |Phi_X[i] - Phi_Y[j] C^T|. The pull-back form argmin_j |Phi_X[i] C - Phi_Y[j]| gives a
    different map here (C is far from orthogonal), so the test tells the two apart."""
    VX, F = _blob()
    VY, _ = _blob(0.1)
    rng = np.random.default_rng(3)
    init = _noisy_map(VY, rng, k=12)
    init[rng.random(len(init)) < 0.4] = init[0]          # collapse 40% onto one vertex
    bx, by = spectral_basis(VX, F, 30), spectral_basis(VY, F, 30)
    k = 20
    out = zoomout(init, bx, by, (k, k, 1))
    C = (bx.evecs[:, :k] * bx.mass[:, None]).T @ by.evecs[init, :k]
    carried = by.evecs[:, :k] @ C.T
    d = ((bx.evecs[:, None, :k] - carried[None]) ** 2).sum(-1)
    assert np.array_equal(out, d.argmin(1))
    pullback = ((bx.evecs[:, :k] @ C)[:, None] - by.evecs[None, :, :k]) ** 2
    assert np.mean(pullback.sum(-1).argmin(1) != out) > 0.05


class _ModelWithSchedule:
    """Stands in for a loaded model that records its own ZoomOut sizes."""
    zoomout_schedule = (10, 30, 10)


def test_a_models_own_schedule_is_the_default_for_full_shapes_only(shape_pair):
    """make_refiner: the model's schedule where the caller gives none (the map equals
    ZoomOut's with those sizes, computed directly), the caller's where given; partial
    ZoomOut keeps its own default; "none" is no refiner."""
    from canon.matching.refine import PARTIAL_SCHEDULE, default_schedule, make_refiner

    x, y = shape_pair
    init = (np.arange(x.n) * 7) % y.n
    ref = make_refiner("zoomout", None, _ModelWithSchedule())
    assert ref.k == 30 and "k = 10..30 step 10" in ref.describe()
    want = zoomout(init, spectral_basis(x.points, x.faces, 30),
                   spectral_basis(y.points, y.faces, 30), (10, 30, 10))
    np.testing.assert_array_equal(ref(x, y, init), want)
    given = make_refiner("zoomout", "12:24:6", _ModelWithSchedule())
    assert given.k == 24 and "k = 12..24 step 6" in given.describe()
    assert make_refiner("zoomout", None, None).describe() == ZoomOutRefiner(None).describe()
    assert default_schedule("partial", {"zoomout": (10, 30, 10)}) == PARTIAL_SCHEDULE
    auto = make_refiner("auto", None, _ModelWithSchedule())
    assert auto.k == PARTIAL_SCHEDULE[1] and "10..30 step 10" in auto.describe()
    assert make_refiner("none", "12:24:6", _ModelWithSchedule()) is None
    with pytest.raises(ValueError, match="K0:K1:STEP"):
        make_refiner("zoomout", "30", None)


# ----------------------------------------------------------------------------- degenerate faces

def _with_zero_area_faces(V, F):
    """The mesh with a copy m of vertex a spliced into the edge a-b, as a remesher left it in a
    generated body: the edge's two triangles (a, b, c) and (b, a, d) become (m, b, c),
    (a, m, c), (b, m, d), (m, a, d). Still edge-manifold and consistently oriented, with
    two faces of area exactly 0 (a and m coincide)."""
    a, b, c = F[0]
    other = np.flatnonzero(((F == b) | (F == a)).sum(1) == 2)
    j = next(int(i) for i in other if i != 0)
    d = int(next(v for v in F[j] if v not in (a, b)))
    m = len(V)
    V = np.vstack([V, V[a]])
    keep = np.ones(len(F), bool)
    keep[[0, j]] = False
    F = np.vstack([F[keep], [[m, b, c], [a, m, c], [b, m, d], [m, a, d]]])
    return V, F


def test_a_zero_area_face_falls_back_to_the_tufted_laplacian():
    """libigl's cotangents of a zero-area face are not finite, so eigsh failed ("Factor is
    exactly singular", seen on a remeshed generated body); the basis now comes from the
    tufted Laplacian and keeps the unit sphere's spectrum l(l+1)."""
    import igl
    from data_tools.sources.toy import icosphere
    from data_tools.spectral import mesh_laplacian

    V, F = icosphere(4)
    V = V / np.linalg.norm(V, axis=1, keepdims=True)
    Vd, Fd = _with_zero_area_faces(V, F)
    assert igl.is_edge_manifold(Fd)[0] and (igl.doublearea(Vd, Fd) == 0).sum() == 2
    assert not np.isfinite((-igl.cotmatrix(Vd, Fd)).data).all()   # what failed before
    L, M = mesh_laplacian(Vd, Fd)
    assert np.isfinite(L.data).all() and (M.diagonal() > 0).all()
    b = mesh_basis(Vd, Fd, 16)
    exact = np.array([l * (l + 1) for l in range(4) for _ in range(2 * l + 1)], float)
    assert b.evals[0] < 1e-8
    np.testing.assert_allclose(b.evals[1:], exact[1:], rtol=0.02)
    np.testing.assert_allclose(b.evals, mesh_basis(V, F, 16).evals, rtol=2e-3, atol=1e-8)
    np.testing.assert_allclose(b.evecs[-1], b.evecs[Fd[-1, 1]], atol=1e-4)  # m moves with a
