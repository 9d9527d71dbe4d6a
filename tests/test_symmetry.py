"""Self-symmetry maps: template reflection, given samples, intrinsic (functional maps)."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from data_tools.symmetry import (_edge_graph, _geodesic_pairs, intrinsic_symmetry,
                                 involution_stats, main, make_involution, symmetry_from_samples,
                                 symmetry_quality, template_reflection)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def blob():
    """A mirror-symmetric (x -> -x) but otherwise asymmetric closed surface, 642 vertices:
    an ellipsoid with a bump on top (+y) and a bulge in front (+z), so the x-reflection is
    its only intrinsic symmetry. Returns V, F, and the true symmetry (exact: the vertex set is
    mirror-symmetric)."""
    from data_tools.sources.toy import icosphere

    V, F = icosphere(3)
    P = V * [1.0, 1.7, 0.8]
    P[:, 1] += 0.8 * np.exp(-((V - [0, 1, 0]) ** 2).sum(1) / 0.15)
    P[:, 2] += 0.5 * np.exp(-((V - [0, 0.3, 1]) ** 2).sum(1) / 0.25)
    P[:, 0] *= 1 + 0.3 * V[:, 1]  # wider at the top: a pear, not a cylinder
    sym, mismatch = template_reflection(P, axis=0, center=0.0)
    assert mismatch < 1e-9
    return P, F, sym


def _mean_error(V, F, pred, true):
    import igl

    Vn = V / np.sqrt(igl.doublearea(V, F).sum() / 2)
    d = _geodesic_pairs(_edge_graph(Vn, F), pred, true, limit=np.inf)
    return float(d.mean())


# ----------------------------------------------------------------------------- template

def test_template_reflection_is_an_exact_involution(blob):
    V, F, sym = blob
    n = len(V)
    assert np.array_equal(sym[sym], np.arange(n))
    assert 0 < (sym == np.arange(n)).sum() < 0.2 * n  # only the midline is fixed
    np.testing.assert_allclose(V[sym] * [-1, 1, 1], V, atol=1e-12)


def test_template_reflection_rejects_an_asymmetric_template(blob):
    V = blob[0].copy()
    V[:, 0] += 0.3 * np.maximum(V[:, 0], 0) ** 2  # left side fatter
    with pytest.raises(ValueError, match="not mirror-symmetric"):
        template_reflection(V, axis=0, center=0.0, tol=1e-6)


def test_symmetric_points_are_isometric(blob):
    V, F, sym = blob
    q = symmetry_quality(V, F, sym)
    assert q["involution"] == 1.0
    assert q["distortion"] < 1e-9  # |d(i, j) - d(sym i, sym j)| on the mesh graph
    assert q["displacement"] > 0.1  # far from the identity


# ----------------------------------------------------------------------------- given

def test_symmetry_from_samples_extends_through_the_nearest_sample():
    corr = np.array([0, 2, 4])
    sym_samples = np.array([4, 2, 0])
    ref_map = np.array([0, 0, 1, 1, 2])
    sym = symmetry_from_samples(5, corr, sym_samples, ref_map)
    np.testing.assert_array_equal(sym, [4, 4, 2, 2, 0])
    assert sym.dtype == np.int64
    with pytest.raises(ValueError, match="ref_map"):
        symmetry_from_samples(5, corr, sym_samples, ref_map[:4])
    with pytest.raises(ValueError, match="entries"):
        symmetry_from_samples(5, corr, sym_samples[:2], ref_map)


def test_given_symmetry_on_faust_r(faust_r_root):
    from data_tools.io import read_mesh, read_vts
    from data_tools.shape import nearest_sample_map

    V, F = read_mesh(faust_r_root / "off" / "tr_reg_000.off")
    corr = read_vts(faust_r_root / "corres" / "tr_reg_000.vts", n_vertices=len(V))
    symv = read_vts(faust_r_root / "corres" / "tr_reg_000.sym.vts", n_vertices=len(V))
    ref_map = nearest_sample_map(V, corr)
    sym = symmetry_from_samples(len(V), corr, symv, ref_map)
    # exact on the samples (but where several samples share a vertex: the first one wins)
    assert np.mean(sym[corr] == symv) > 0.75
    import igl

    st = involution_stats(sym, V / np.sqrt(igl.doublearea(V, F).sum() / 2))
    assert 0.2 < st["fraction"] < 1.0 and st["mean_dist"] < 0.03  # near, not exactly, one
    assert (sym == np.arange(len(V))).mean() < 0.1  # not the identity
    inv = symmetry_from_samples(len(V), corr, symv, ref_map, points=V)
    assert np.array_equal(inv[inv], np.arange(len(V)))
    assert _mean_error(V, F, inv[corr], symv) < 0.04


# ----------------------------------------------------------------------------- involution

def _noisy_map(V, F, sym_true, seed=1):
    """sym_true with a quarter of the vertices sent to a random neighbour of their image."""
    n = len(V)
    rng = np.random.default_rng(seed)
    G = _edge_graph(V, F)
    T = sym_true.copy()
    for v in rng.choice(n, n // 4, replace=False):
        T[v] = rng.choice(G.indices[G.indptr[T[v]]:G.indptr[T[v] + 1]])
    return T, G


def test_make_involution_recovers_a_permutation_and_always_is_one():
    rng = np.random.default_rng(0)
    n = 300
    X = rng.normal(size=(n, 4))
    perm = np.arange(n)
    half = rng.permutation(n)[: 2 * (n // 3)]
    perm[half[0::2]], perm[half[1::2]] = half[1::2], half[0::2]  # a random involution
    for method in ("greedy", "matching", "local"):
        sym = make_involution(X[perm], X, method=method)
        np.testing.assert_array_equal(sym, perm)
        noisy = make_involution(X[perm] + 0.3 * rng.normal(size=X.shape), X, method=method)
        assert np.array_equal(noisy[noisy], np.arange(n))


def test_local_involution_stays_close_to_a_noisy_map(blob):
    """method="local": a map that is not injective (a quarter of the vertices sent to a
    neighbour of their true image) becomes an involution whose partners stay near the map's
    images: no vertex paired with a far one, the error about that of the map."""
    V, F, sym_true = blob
    n = len(V)
    T, G = _noisy_map(V, F, sym_true)
    assert len(np.unique(T)) < 0.9 * n
    sym = make_involution(V[T], V, k=8, method="local")
    assert np.array_equal(sym[sym], np.arange(n))
    edge = G.data.mean()
    jump = np.linalg.norm(V[sym] - V[T], axis=1)
    assert jump.max() < 4 * edge  # no long jumps
    assert (sym == np.arange(n)).mean() < 0.1
    err_map, err_inv = _mean_error(V, F, T, sym_true), _mean_error(V, F, sym, sym_true)
    assert err_inv <= err_map  # x sqrt(area); here 0.006 against 0.011
    # the exact involution comes back unchanged
    np.testing.assert_array_equal(make_involution(V[sym_true], V, method="local"), sym_true)


def test_assignment_involution_stays_close_to_a_noisy_map(blob):
    """The dense assignment (the pairing step of intrinsic_symmetry) on a map that is not
    injective: an involution, partners near the map's images, as accurate as the local
    repair or better, and the exact involution comes back unchanged."""
    from data_tools.symmetry import _assignment_involution

    V, F, sym_true = blob
    n = len(V)
    T, G = _noisy_map(V, F, sym_true)
    sym = _assignment_involution(G, V[T], V, T)
    assert sym.dtype == np.int64 and np.array_equal(sym[sym], np.arange(n))
    assert np.linalg.norm(V[sym] - V[T], axis=1).max() < 4 * G.data.mean()  # no long jumps
    assert (sym == np.arange(n)).mean() < 0.1
    err_map, err_inv = _mean_error(V, F, T, sym_true), _mean_error(V, F, sym, sym_true)
    local = make_involution(V[T], V, k=8, method="local")
    assert err_inv <= err_map and err_inv <= _mean_error(V, F, local, sym_true)
    np.testing.assert_array_equal(_assignment_involution(G, V[sym_true], V, sym_true),
                                  sym_true)


def test_assignment_involution_spreads_a_crowded_map_on_faust_r(faust_r_root):
    """tr_reg_044 is not sampled symmetrically: the ground truth, extended to every vertex,
    leaves more than half the vertices unhit, so an exact involution must move some partners.
    The assignment spreads that at least cost (measured 0.039 x sqrt(area)); the local repair
    pairs its leftovers far away (0.045)."""
    import igl

    from data_tools.io import read_mesh, read_vts
    from data_tools.shape import nearest_sample_map
    from data_tools.symmetry import _assignment_involution

    V, F = read_mesh(faust_r_root / "off" / "tr_reg_044.off")
    corr = read_vts(faust_r_root / "corres" / "tr_reg_044.vts", n_vertices=len(V))
    symv = read_vts(faust_r_root / "corres" / "tr_reg_044.sym.vts", n_vertices=len(V))
    g = symmetry_from_samples(len(V), corr, symv, nearest_sample_map(V, corr))
    assert (np.bincount(g, minlength=len(V)) == 0).mean() > 0.5
    Vn = V / np.sqrt(igl.doublearea(V, F).sum() / 2)
    sym = _assignment_involution(_edge_graph(Vn, F), Vn[g], Vn, g)
    assert np.array_equal(sym[sym], np.arange(len(V)))
    err = _mean_error(V, F, sym[corr], symv)
    err_local = _mean_error(V, F, make_involution(Vn[g], Vn, k=8, method="local")[corr], symv)
    assert err < 0.041 and err < err_local - 0.004


# ----------------------------------------------------------------------------- intrinsic

def test_intrinsic_recovers_the_known_symmetry(blob):
    V, F, sym_true = blob
    sym, info = intrinsic_symmetry(V, F, k=40, return_info=True)
    n = len(V)
    assert np.array_equal(sym[sym], np.arange(n))  # an involution
    assert (sym == np.arange(n)).mean() < 0.25  # not the identity
    assert info["orientation"] < -0.5  # reverses orientation
    assert _mean_error(V, F, sym, sym_true) < 0.05  # x sqrt(area)
    q = symmetry_quality(V, F, sym)
    assert q["distortion"] < 0.05 and q["displacement"] > 0.1


def test_intrinsic_falls_back_to_the_local_repair_above_dense_max(blob):
    V, F, sym_true = blob
    sym = intrinsic_symmetry(V, F, k=40, dense_max=len(V) - 1)
    assert np.array_equal(sym[sym], np.arange(len(V)))
    assert _mean_error(V, F, sym, sym_true) < 0.05


def test_intrinsic_prefers_the_candidate_that_moves_points_farthest(blob):
    """A partial symmetry (one limb mapped onto itself) is about as isometric as the true one;
    among the nearly-least-distorted candidates the choice is the largest displacement."""
    V, F, _ = blob
    sym, info = intrinsic_symmetry(V, F, k=40, return_info=True)
    cands = info["candidates"]
    assert all(c["displacement"] >= 0 for c in cands)
    d_min = min(c["distortion"] for c in cands)
    pool = [c for c in cands if c["distortion"] <= 1.5 * d_min]
    chosen = next(c for c in cands if c["flipped"] == info["flipped"])
    assert chosen in pool and chosen["displacement"] == max(c["displacement"] for c in pool)


def test_intrinsic_rejects_bad_meshes(blob):
    V, F, _ = blob
    with pytest.raises(ValueError, match="components"):
        intrinsic_symmetry(np.vstack([V, V + 5]), np.vstack([F, F + len(V)]))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        intrinsic_symmetry(V[:, :2], F)


def test_cli_writes_one_index_per_line(blob, tmp_path, capsys):
    from data_tools.io import write_mesh

    V, F, sym_true = blob
    mesh = tmp_path / "blob.off"
    write_mesh(mesh, V, F)
    out = tmp_path / "sym.txt"
    assert main([str(mesh), "-o", str(out), "--k", "40"]) == 0
    sym = np.loadtxt(out, dtype=np.int64)
    assert sym.shape == (len(V),) and np.array_equal(sym[sym], np.arange(len(V)))
    text = capsys.readouterr().out
    assert "involution" in text and "distortion" in text
    with pytest.raises(SystemExit):
        main([str(tmp_path / "missing.off")])


def test_intrinsic_on_one_faust_r_shape(faust_r_root, tmp_path):
    """The CLI in a subprocess (single-threaded BLAS) on tr_reg_000, against its *.sym.vts."""
    from data_tools.io import read_mesh, read_vts

    mesh = faust_r_root / "off" / "tr_reg_000.off"
    out = tmp_path / "sym.txt"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    subprocess.run([sys.executable, "-m", "data_tools.symmetry", str(mesh), "-o", str(out)],
                   check=True, env=env, cwd=ROOT, capture_output=True, timeout=300)
    sym = np.loadtxt(out, dtype=np.int64)
    V, F = read_mesh(mesh)
    corr = read_vts(faust_r_root / "corres" / "tr_reg_000.vts", n_vertices=len(V))
    symv = read_vts(faust_r_root / "corres" / "tr_reg_000.sym.vts", n_vertices=len(V))
    assert np.array_equal(sym[sym], np.arange(len(V)))
    err = _mean_error(V, F, sym[corr], symv)
    ident = _mean_error(V, F, corr, symv)  # the error of the identity map
    assert err < 0.06 and ident > 0.2


def test_the_candidate_moving_points_farthest_among_the_isometric_wins():
    from data_tools.symmetry import choose_candidate

    partial = {"name": "partial", "distortion": 0.028, "displacement": 0.20}
    true = {"name": "true", "distortion": 0.034, "displacement": 0.42}
    bent = {"name": "far but not isometric", "distortion": 0.2, "displacement": 0.5}
    assert choose_candidate([partial, true, bent])["name"] == "true"
    assert choose_candidate([partial, bent])["name"] == "partial"
