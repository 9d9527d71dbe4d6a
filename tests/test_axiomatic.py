"""The axiomatic baseline (canon.baselines.axiomatic): mesh calculus against closed forms and libigl,
descriptors' invariances, the least-squares solve against an explicitly stacked system, exact
recovery of a permuted and turned copy, the orientation term against a mirror symmetry, and
the CLI's maps through canon.evaluation.evaluate."""
import json

import numpy as np
import pytest

from canon.baselines.axiomatic import (AxiomaticMatcher, AxiomaticParams, ShapeFeatures,
                                       _FmapProblem, descriptors, face_geometry, face_gradients,
                                       fmap_energy, fmap_to_map, orientation_matrix,
                                       orientation_operators, outward_faces, shape_features,
                                       solve_fmap)
from canon.cli.axiomatic import main
from canon.matching.refine import spectral_basis, zoomout
from data_tools.spectral import SpectralBasis


def _bump(V, c, a, s):
    return a * np.exp(-s * np.sum((V - np.asarray(c)) ** 2, axis=1))


def _blob():
    """A lumpy ellipsoid with no symmetry (642 vertices, closed, outward winding)."""
    from data_tools.sources.toy import icosphere

    V, F = icosphere(3)
    V = V * np.array([1.0, 0.7, 0.5])
    V = V * (1 + _bump(V, [0.6, 0.3, 0.2], 0.25, 8) + _bump(V, [-0.3, -0.5, 0.3], 0.15, 10))[:, None]
    return V, F


def _mirror_body():
    """A body with exactly one mirror symmetry, x -> -x (head, nose, two arms, a tail on a
    flattened icosphere): V (642, 3), F, sym (642,) the vertex involution."""
    from data_tools.sources.toy import icosphere, reflection_symmetry

    U, F = icosphere(3)
    r = (1 + _bump(U, [0, 1, 0], 0.3, 6) + _bump(U, [0, 0.55, 0.8], 0.25, 10)
         + _bump(U, [0.7, 0.1, 0.1], 0.3, 8) + _bump(U, [-0.7, 0.1, 0.1], 0.3, 8)
         + _bump(U, [0, -0.6, -0.7], 0.2, 8))
    V = U * r[:, None] * np.array([0.7, 1.0, 0.5])
    return V, F, reflection_symmetry(V)


def _moved_copy(V, F, seed):
    """The same mesh turned by a random rotation and renumbered: (V', F', truth) with
    truth (n,) the index in the copy of each original vertex."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))                  # copy vertex j is original vertex perm[j]
    inv = np.argsort(perm)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    return V[perm] @ R.T, inv[F], inv


SMALL = dict(k=20, k_basis=60, k_descr=60, zoomout=(20, 60, 5))


# ----------------------------------------------------------------------------- calculus

def test_gradients_of_linear_functions_and_libigl():
    import igl

    V, F = _blob()
    N, A, G = face_geometry(V, F)
    assert np.allclose(np.linalg.norm(N, axis=1), 1) and (A > 0).all()
    assert A.sum() == pytest.approx(igl.doublearea(V, F).sum() / 2, rel=1e-12)
    a = np.array([0.3, -1.2, 0.7])
    g = face_gradients(G, F, V @ a)                 # the tangential part of a, per face
    assert np.allclose(g, a - (N @ a)[:, None] * N, atol=1e-12)
    f = np.random.default_rng(0).normal(size=(len(V), 2))
    ref = np.stack([(igl.grad(V, F) @ f[:, i]).reshape(3, -1).T for i in range(2)], axis=2)
    assert np.allclose(face_gradients(G, F, f), ref, atol=1e-10)


def test_orientation_matrix_is_the_cross_product_on_a_plane():
    """On the plane z = 0 (normal +z) <n, grad x x grad y> = 1, so K y = the integral of
    each hat function (a third of its faces' areas) at every vertex, boundary included."""
    xs = np.linspace(0, 1, 6)
    V = np.array([[x, y, 0.0] for y in xs for x in xs])
    F = []
    for r in range(5):
        for c in range(5):
            i = r * 6 + c
            F += [[i, i + 1, i + 7], [i, i + 7, i + 6]]
    F = np.array(F)
    _, A, _ = face_geometry(V, F)
    hat = np.zeros(len(V))
    np.add.at(hat, F.ravel(), np.repeat(A / 3, 3))
    K = orientation_matrix(V, F, V[:, 0])
    assert np.allclose(K @ V[:, 1], hat, atol=1e-14)
    assert np.allclose(K @ V[:, 0], 0, atol=1e-14)      # grad x x grad x = 0
    assert np.allclose(orientation_matrix(V, F[:, ::-1], V[:, 0]) @ V[:, 1], -hat)


def test_orientation_matrix_antisymmetric_and_negated_by_the_mirror():
    V, F = _blob()
    f = np.random.default_rng(1).normal(size=len(V))
    K = orientation_matrix(V, F, f).toarray()
    assert abs(K).max() > 0.1
    assert np.allclose(K, -K.T, atol=1e-12 * abs(K).max())      # closed mesh
    # the mirror image with outward normals (reflected, winding reversed): -K
    Km = orientation_matrix(V * [-1, 1, 1], F[:, ::-1], f).toarray()
    assert np.allclose(Km, -K, atol=1e-12 * abs(K).max())
    assert outward_faces(V * [-1, 1, 1], F)[1] is True          # the inward one is detected
    assert outward_faces(V, F)[1] is False
    # in a basis: Phi^T K Phi
    b = spectral_basis(V, F, 15)
    O = orientation_operators(V, F, b.evecs, np.stack([f, 2 * f], axis=1))
    assert O.shape == (2, 15, 15)
    assert np.allclose(O[0], b.evecs.T @ K @ b.evecs, atol=1e-10)
    assert np.allclose(O[1], 2 * O[0])


# ----------------------------------------------------------------------------- descriptors

@pytest.mark.parametrize("kind", ["wks", "hks"])
def test_descriptors_shape_norm_and_isometry_invariance(kind):
    V, F = _blob()
    p = AxiomaticParams(descriptor=kind, n_descr=50, descr_step=5, **SMALL)
    b = spectral_basis(V, F, 60)
    D = descriptors(b, p)
    assert D.shape == (len(V), 10)
    assert np.allclose(np.einsum("n,nd->d", b.mass, D * D), 1.0)
    assert (D > 0).all()
    VY, FY, truth = _moved_copy(V, F, 0)
    DY = descriptors(spectral_basis(VY, FY, 60), p)
    assert np.allclose(DY[truth], D, rtol=1e-6, atol=1e-9)
    # not trivially invariant: a stretched copy changes them
    DS = descriptors(spectral_basis(V * [1.0, 1.3, 1.0], F, 60), p)
    assert np.abs(DS - D).max() > 1e-2 * np.abs(D).max()
    # a scaled copy changes them too, unless the meshes are scaled to unit area first
    D2 = descriptors(spectral_basis(2.5 * V, F, 60), p)
    assert np.abs(D2 - D).max() > 1e-2 * np.abs(D).max()
    f1 = shape_features(V, F, p)
    f2 = shape_features(2.5 * VY, FY, p)
    assert np.allclose(f2.descr[truth], f1.descr, rtol=1e-6, atol=1e-9)
    assert np.allclose(f2.basis.evals, f1.basis.evals, rtol=1e-7)


# ----------------------------------------------------------------------------- the solve

def _random_features(rng, k, d, name):
    evals = np.sort(rng.uniform(0, 50, k))
    evals[0] = 0.0
    basis = SpectralBasis(evals=evals, evecs=np.zeros((1, k)), mass=np.ones(1))
    return ShapeFeatures(name=name, basis=basis, descr=np.zeros((1, d)),
                         coeffs=rng.normal(size=(k, d)), orient=rng.normal(size=(d, k, k)),
                         mult=rng.normal(size=(d, k, k)))


def test_solve_matches_an_explicitly_stacked_least_squares():
    """E(C) written as one tall linear system, column by column from the residuals of the
    unit matrices (no vec/kron identities), solved by numpy's lstsq."""
    rng = np.random.default_rng(0)
    k, d = 5, 3
    fx, fy = _random_features(rng, k, d, "x"), _random_features(rng, k, d, "y")
    p = AxiomaticParams(k=k, k_basis=10, k_descr=10, w_descr=1.0, w_lap=0.3, w_orient=0.2,
                        w_dcomm=0.05, zoomout=None)
    lam = (fx.basis.evals[:, None] - fy.basis.evals[None, :]) ** 2
    lam /= np.linalg.norm(lam)

    def residual(C, affine):
        r = [np.sqrt(p.w_descr) * (C @ fy.coeffs - (fx.coeffs if affine else 0)),
             np.sqrt(p.w_lap * lam) * C]
        for w, X, Y in ((p.w_orient, fx.orient, fy.orient), (p.w_dcomm, fx.mult, fy.mult)):
            r += [np.sqrt(w / d) * (X[i] @ C - C @ Y[i]) for i in range(d)]
        return np.concatenate([a.ravel() for a in r])

    b = -residual(np.zeros((k, k)), True)
    cols = []
    for a in range(k * k):
        E = np.zeros(k * k)
        E[a] = 1
        cols.append(residual(E.reshape(k, k), False))
    ref = np.linalg.lstsq(np.stack(cols, axis=1), b, rcond=None)[0].reshape(k, k)
    C = solve_fmap(fx, fy, p)
    assert np.allclose(C, ref, atol=1e-8)
    assert fmap_energy(C, fx, fy, p)["total"] == pytest.approx(float(np.sum((residual(C, True)) ** 2)))
    prob = _FmapProblem(fx, fy, p, k)                   # the dense H and its matrix-free twin
    Z = rng.normal(size=(k, k))
    assert np.allclose(prob.dense() @ Z.ravel(), prob.apply(Z).ravel())
    # without coupling terms the per-row solve is the same least squares
    p0 = AxiomaticParams(k=k, k_basis=10, k_descr=10, w_lap=0.3, w_orient=0.0, w_dcomm=0.0,
                         zoomout=None)
    A = np.kron(fy.coeffs.T, np.eye(k))                  # vec_c(C A) = (A^T kron I) vec_c(C)
    A = np.vstack([A, np.diag(np.sqrt(p0.w_lap * lam).ravel(order="F"))])
    bb = np.concatenate([fx.coeffs.ravel(order="F"), np.zeros(k * k)])
    ref0 = np.linalg.lstsq(A, bb, rcond=None)[0].reshape(k, k, order="F")
    assert np.allclose(solve_fmap(fx, fy, p0), ref0, atol=1e-8)


def test_recovers_a_turned_renumbered_copy_exactly():
    V, F = _blob()
    VY, FY, truth = _moved_copy(V, F, 1)
    p = AxiomaticParams(w_orient=1e-2, w_dcomm=0.1, **SMALL)
    fx, fy = shape_features(V, F, p), shape_features(VY, FY, p)
    C = solve_fmap(fx, fy, p)
    m = fmap_to_map(C, fx.basis, fy.basis)
    assert m.dtype == np.int64 and m.shape == (len(V),)
    assert np.array_equal(m, truth)
    assert np.array_equal(zoomout(m, fx.basis, fy.basis, p.zoomout), truth)
    # C is the truth's functional map (Phi_X^T M_X Phi_Y[truth]) to the solver's precision
    C_true = (fx.basis.evecs[:, :20] * fx.basis.mass[:, None]).T @ fy.basis.evecs[truth, :20]
    assert np.abs(C - C_true).max() < 1e-3


def test_orientation_term_breaks_the_mirror_symmetry():
    """Descriptors and Laplacian cannot tell a mirror-symmetric body's direct map from its
    flip; the orientation term can, and the map comes out exact."""
    V, F, sym = _mirror_body()
    VY, FY, truth = _moved_copy(V, F, 3)
    flipped = truth[sym]
    assert (flipped == truth).mean() < 0.06          # only the vertices on the mirror plane
    got = {}
    for wo in (0.0, 1e-3):
        p = AxiomaticParams(w_orient=wo, **SMALL)
        fx, fy = shape_features(V, F, p), shape_features(VY, FY, p)
        m = fmap_to_map(solve_fmap(fx, fy, p), fx.basis, fy.basis)
        got[wo] = (m == truth).mean(), (zoomout(m, fx.basis, fy.basis, p.zoomout) == truth).mean()
    assert got[1e-3] == (1.0, 1.0)
    # Blind to the flip: the solver's first map is not the direct one. Where ZoomOut then
    # lands is rounding's choice between two maps of equal energy (it depends on the BLAS
    # thread count), so only the first map is asserted; the energies below say why.
    assert got[0.0][0] < 0.5, got
    # the energies of the two isometries' functional maps
    p = AxiomaticParams(w_orient=1.0, **SMALL)
    fx, fy = shape_features(V, F, p), shape_features(VY, FY, p)
    MPx = (fx.basis.evecs[:, :20] * fx.basis.mass[:, None]).T
    e_true = fmap_energy(MPx @ fy.basis.evecs[truth, :20], fx, fy, p)
    e_flip = fmap_energy(MPx @ fy.basis.evecs[flipped, :20], fx, fy, p)
    assert e_true["descr"] < 1e-12 and e_flip["descr"] < 1e-12          # both keep them
    assert e_true["orient"] < 1e-12 < 1.0 < e_flip["orient"]


def test_params_are_checked():
    with pytest.raises(ValueError, match="descriptor"):
        AxiomaticParams(descriptor="sihks")
    with pytest.raises(ValueError, match="k_basis"):
        AxiomaticParams(k=120, k_basis=100)
    with pytest.raises(ValueError, match="ZoomOut"):
        AxiomaticParams(zoomout=(30, 200, 5))
    with pytest.raises(ValueError, match="w_descr"):
        AxiomaticParams(w_descr=0.0)


# ----------------------------------------------------------------------------- CLI

def test_cli_maps_are_scored_by_evaluate(tiny_dataset, tmp_path):
    from canon.evaluation.evaluate import evaluate, rescore_maps
    from canon.evaluation.protocol import pair_key
    from data_tools.cache import PreparedDataset

    out = tmp_path / "ax"
    args = ["--data", str(tiny_dataset), "--split", "test", "--out", str(out), "--k", "12",
            "--k-basis", "40", "--k-descr", "40", "--zoomout", "12:40:4", "--w-orient",
            "1e-3", "--score", "--no-progress"]
    assert main(args) == 0
    ds = PreparedDataset(tiny_dataset)
    rec = json.loads((out / "axiomatic.json").read_text())
    assert rec["n_pairs"] == 6 and rec["params"]["k"] == 12
    assert rec["seconds"]["per_pair_fmap_mean"] > 0 and len(rec["loadavg_1_5_15"]["start"]) == 3
    with np.load(out / "fmap.npz") as z:
        assert sorted(z.files) == sorted(pair_key(x, y) for x, y in ds.pairs("test"))
        for x, y in ds.pairs("test"):
            m = z[pair_key(x, y)]
            assert m.dtype == np.int64 and m.shape == (ds.shape(x).n,)
            assert 0 <= m.min() and m.max() < ds.shape(y).n
    # the CLI's reports are canon.evaluation.evaluate's, and equal scoring the matcher in process
    summary = json.loads((out / "report_fmap" / "summary.json").read_text())
    assert summary["n_pairs"] == 6 and summary["command"].startswith("python -m canon.evaluate --maps")
    matcher = AxiomaticMatcher(AxiomaticParams(k=12, k_basis=40, k_descr=40, zoomout=(12, 40, 4),
                                               w_orient=1e-3))
    direct = evaluate(ds, "test", map_fn=matcher, progress=False)
    assert summary["mean"] == pytest.approx(direct.mean, rel=1e-12)
    zo = rescore_maps(ds, out / "zoomout.npz", "test", progress=False)
    assert json.loads((out / "report_zoomout" / "summary.json").read_text())["mean"] == \
        pytest.approx(zo.mean, rel=1e-12)
    with pytest.raises(SystemExit, match="ZoomOut"):
        main(args[:-2] + ["--zoomout", "12:400:4"])
