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


@pytest.fixture(scope="module")
def blob_intrinsic(blob):
    """``intrinsic_symmetry(V, F, k=40, return_info=True)`` on the blob, computed once for
    the tests that read its result (the map, its info, and the raw map before the
    involution step, ``info["map_raw"]``)."""
    V, F, _ = blob
    return intrinsic_symmetry(V, F, k=40, return_info=True)


@pytest.fixture(scope="module")
def small_blob():
    """The blob's shape on a coarser icosphere (162 vertices), for the CLI's file and
    output format: V, F."""
    from data_tools.sources.toy import icosphere

    V, F = icosphere(2)
    P = V * [1.0, 1.7, 0.8]
    P[:, 1] += 0.8 * np.exp(-((V - [0, 1, 0]) ** 2).sum(1) / 0.15)
    P[:, 2] += 0.5 * np.exp(-((V - [0, 0.3, 1]) ** 2).sum(1) / 0.25)
    P[:, 0] *= 1 + 0.3 * V[:, 1]
    return P, F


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


def test_given_involution_keeps_the_given_counterparts(blob):
    """Made an exact involution with the mesh's faces (one geodesic assignment), the given
    symmetry keeps more of the given counterparts than the greedy pairing on positions
    (measured: 86% vs 75% of the samples, mean error 0.0048 vs 0.0090), and vertices whose
    nearest sample has no counterpart stay -1."""
    from data_tools.shape import nearest_sample_map

    V, F, sym_true = blob
    n = len(V)
    rng = np.random.default_rng(0)
    corr = rng.choice(n, size=n // 2, replace=True)  # samples with repeats, as on FAUST_r
    given = sym_true[corr]
    ref_map = nearest_sample_map(V, corr)
    dense = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F)
    greedy = symmetry_from_samples(n, corr, given, ref_map, points=V)
    assert np.array_equal(dense[dense], np.arange(n))
    assert np.mean(dense[corr] == given) > 0.8 > np.mean(greedy[corr] == given)
    assert _mean_error(V, F, dense[corr], given) < 0.7 * _mean_error(V, F, greedy[corr], given)
    # a mesh above dense_max falls back to the greedy pairing
    assert np.array_equal(symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F,
                                                dense_max=n - 1), greedy)
    missing = given.copy()
    missing[:20] = -1
    part = symmetry_from_samples(n, corr, missing, ref_map, points=V, faces=F)
    ext = symmetry_from_samples(n, corr, missing, ref_map)
    assert (part < 0).any() and np.array_equal(part < 0, ext < 0)
    have = np.flatnonzero(part >= 0)
    assert np.array_equal(part[part[have]], have)


def test_given_stats_scores_the_stored_involution(blob, tmp_path):
    """--given-stats on a folder whose sym.vts is the exact mirror: the extension is an
    involution on the sampled vertices, and the stored involution errs little."""
    import io

    from data_tools.io import write_mesh, write_vts
    from data_tools.symmetry import given_stats

    V, F, sym_true = blob
    (tmp_path / "off").mkdir()
    (tmp_path / "corres").mkdir()
    samples = np.arange(0, len(V), 2)
    for i in range(2):
        write_mesh(tmp_path / "off" / f"pear{i}.off", V * (1 + 0.1 * i), F)
        write_vts(tmp_path / "corres" / f"pear{i}.vts", samples)
        write_vts(tmp_path / "corres" / f"pear{i}.sym.vts", sym_true[samples])
    buf = io.StringIO()
    res = given_stats(tmp_path, out=buf)
    assert res["shapes"] == 2 and 0.2 < res["fraction"] < 1.0  # measured 0.35
    # measured 0.68 and 2.99 (x100): the extension off the samples is off by about an edge
    assert res["involution_error_samples"] < 1.0 and res["involution_error_others"] < 5.0
    assert res["worst"] in ("pear0", "pear1")
    assert "pear1: involution error" in buf.getvalue() and "on the two sides" in buf.getvalue()


def test_side_counts_see_an_asymmetric_sampling(blob):
    """The pear's vertex set is mirror-symmetric: equal counts on both sides. Drop every
    fourth vertex of its far right (x > 0.3, their faces with them; the mesh stays
    connected) and the counts part by about as many vertices as were dropped (measured:
    53 dropped, 305 / 252)."""
    import igl
    from scipy.spatial import cKDTree

    from data_tools.symmetry import _side_counts

    V, F, sym = blob
    G = _edge_graph(V / np.sqrt(igl.doublearea(V, F).sum() / 2), F)
    left, right = _side_counts(G, np.arange(len(V)), sym)
    assert left == right and left > 0.4 * len(V)
    drop = (V[:, 0] > 0.3) & (np.arange(len(V)) % 4 == 0)
    F2 = F[~drop[F].any(1)]
    used = np.unique(F2)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    V2, F2 = V[used], remap[F2]
    sym2 = cKDTree(V2).query(V2 * [-1.0, 1.0, 1.0])[1]  # nearest vertex to each mirror image
    G2 = _edge_graph(V2 / np.sqrt(igl.doublearea(V2, F2).sum() / 2), F2)
    l2, r2 = _side_counts(G2, np.arange(len(V2)), sym2)
    assert abs(l2 - r2) > 0.5 * (len(V) - len(V2))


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
    inv = symmetry_from_samples(len(V), corr, symv, ref_map, points=V, faces=F)
    assert np.array_equal(inv[inv], np.arange(len(V)))
    # measured 0.0158 (graph geodesics); the greedy pairing on positions errs by 0.031
    assert _mean_error(V, F, inv[corr], symv) < 0.02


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

def test_intrinsic_recovers_the_known_symmetry(blob, blob_intrinsic):
    V, F, sym_true = blob
    sym, info = blob_intrinsic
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


def test_intrinsic_takes_the_candidate_choose_candidate_picks(blob_intrinsic):
    """The map returned comes from the candidate :func:`choose_candidate` picks among the
    scored ones, and that candidate reverses orientation."""
    from data_tools.symmetry import choose_candidate

    sym, info = blob_intrinsic
    cands = info["candidates"]
    assert all(c["displacement"] >= 0 for c in cands)
    chosen = choose_candidate(cands)
    assert (chosen["flipped"], chosen.get("mixed"), chosen.get("angle")) == \
        (info["flipped"], info["mixed"], info["angle"])
    assert chosen["orientation"] < 0


def test_intrinsic_rejects_bad_meshes(blob):
    V, F, _ = blob
    with pytest.raises(ValueError, match="components"):
        intrinsic_symmetry(np.vstack([V, V + 5]), np.vstack([F, F + len(V)]))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        intrinsic_symmetry(V[:, :2], F)


def test_cli_writes_one_index_per_line(small_blob, tmp_path, capsys):
    from data_tools.io import write_mesh

    V, F = small_blob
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


def test_choose_candidate_rejects_the_near_identity_and_partial_symmetries():
    """Scores as measured on FAUST_r / TOSCA_r candidates (distortion, displacement,
    orientation): each wrong kind wins on one score, the true symmetry on none alone."""
    from data_tools.symmetry import choose_candidate

    def cand(name, dist, disp, ori):
        return {"name": name, "distortion": dist, "displacement": disp, "orientation": ori}

    # outstretched-arm pose: the partial symmetry is the most isometric
    partial = cand("partial", 0.028, 0.20, -0.7)
    true = cand("true", 0.034, 0.42, -0.7)
    bent = cand("far but not isometric", 0.2, 0.5, -0.2)
    assert choose_candidate([partial, true, bent])["name"] == "true"
    assert choose_candidate([partial, bent])["name"] == "partial"
    # centaur1: the near-identity is the most isometric of all and preserves orientation
    near_id = cand("near-identity", 0.013, 0.016, 0.8)
    true = cand("true", 0.022, 0.286, -0.76)
    half = cand("half", 0.024, 0.133, -0.34)
    assert choose_candidate([near_id, half, true])["name"] == "true"
    # of two nearly true candidates, the less distorted; orientation-reversing first
    a, b = cand("a", 0.034, 0.42, -0.7), cand("b", 0.040, 0.44, -0.6)
    assert choose_candidate([b, a])["name"] == "a"
    rot = cand("rotation", 0.030, 0.48, 0.7)
    assert choose_candidate([rot, b])["name"] == "b"
    # only orientation-preserving candidates: still one of them; no orientation: reversing
    assert choose_candidate([rot])["name"] == "rotation"
    assert choose_candidate([{"distortion": 0.03, "displacement": 0.4}])["distortion"] == 0.03
    with pytest.raises(ValueError, match="no candidates"):
        choose_candidate([])


def test_candidate_patterns_mix_near_degenerate_modes():
    """Sign patterns never include the identity; near-degenerate adjacent modes also get
    2x2 reflection blocks; every initial map is an orthogonal involution."""
    from data_tools.symmetry import _candidate_patterns

    even = np.array([True, False, True, True, False, True, False])  # modes 1..7
    margin = np.array([5.0, 4.0, 0.1, 3.0, 0.2, 2.0, 0.3])
    separated = np.array([0.0, 1, 2, 4, 8, 16, 32, 64, 128])
    pats = _candidate_patterns(separated, even, margin, n_candidates=8)
    assert len(pats) == 8  # the evidence, then single and double flips of the weakest modes
    assert all("mixed" not in d for d, _ in pats)
    assert pats[0][0]["flipped"] == [] and pats[1][0]["flipped"] == [3]  # least certain first
    evals = separated.copy()
    evals[6] = 60.0  # modes 6 and 7 nearly degenerate (64 / 60 < 1.15)
    pats = _candidate_patterns(evals, even, margin, n_candidates=8)
    mixed = [(d, C0) for d, C0 in pats if "mixed" in d]
    assert len(mixed) == 14 and all(d["mixed"] == [6, 7] for d, _ in mixed)
    for d, C0 in pats:
        assert C0.shape == (8, 8)
        assert np.allclose(C0, C0.T) and np.allclose(C0 @ C0, np.eye(8))
        assert not np.allclose(C0, np.eye(8))
    angles = sorted(d["angle"] for d, _ in mixed)
    assert np.pi not in angles and len(set(np.round(angles, 6))) == 14


def test_a_reflection_anticommutes_with_the_orientation_operators(blob):
    """On a mirror-symmetric mesh the exact reflection's functional map C satisfies
    C A = -A C for every orientation operator A (n x grad f . grad); the identity does not."""
    from data_tools.symmetry import _Geometry, _orientation_operators

    V, F, sym = blob
    geo = _Geometry(V, F, 24)
    P = geo.evecs[:, :20]
    C = P.T @ (geo.M @ P[sym])
    ops = _orientation_operators(geo, 20)
    assert len(ops) == 16 and all(A.shape == (20, 20) for A in ops)
    anti = [np.linalg.norm(C @ A + A @ C) for A in ops]  # each A has unit norm
    assert max(anti) < 0.1
    assert min(np.linalg.norm(2 * A) for A in ops) == pytest.approx(2.0)


def test_reversing_fit_solves_its_least_squares_problem():
    """_ReversingFit returns the minimiser of ||C - Z||^2 + w sum ||CA + AC||^2 (zero
    gradient), pulls C towards anticommuting as w grows, and is the identity map at w = 0."""
    from data_tools.symmetry import _ReversingFit

    rng = np.random.default_rng(0)
    ops = [a / np.linalg.norm(a) for a in rng.standard_normal((3, 6, 6))]
    Z = rng.standard_normal((6, 6))
    assert np.array_equal(_ReversingFit(ops, 0.0)(Z), Z)
    w = 3.0
    C = _ReversingFit(ops, w)(Z)
    grad = (C - Z) + w * sum((C @ A + A @ C) @ A.T + A.T @ (C @ A + A @ C) for A in ops)
    assert np.abs(grad).max() < 1e-10
    viol = [sum(np.linalg.norm(c @ A + A @ c) for A in ops)
            for c in (Z, C, _ReversingFit(ops, 100.0)(Z))]
    assert viol[0] > viol[1] > viol[2]
    fit = _ReversingFit(ops, w)
    assert np.allclose(fit(Z[:4, :4]), _ReversingFit([A[:4, :4] for A in ops], w)(Z[:4, :4]))
    assert sorted(fit._lu) == [4]  # one factorisation per size


def test_intrinsic_works_without_the_orientation_term(blob):
    V, F, sym_true = blob
    sym = intrinsic_symmetry(V, F, k=40, orientation_weight=0.0)
    assert np.array_equal(sym[sym], np.arange(len(V)))
    assert _mean_error(V, F, sym, sym_true) < 0.05


def test_cli_raw_writes_the_map_before_the_involution_step(blob, blob_intrinsic, tmp_path,
                                                          capsys):
    from data_tools.io import write_mesh

    V, F, sym_true = blob
    mesh = tmp_path / "blob.off"
    write_mesh(mesh, V, F)
    out = tmp_path / "raw.txt"
    assert main([str(mesh), "-o", str(out), "--k", "40", "--raw"]) == 0
    raw = np.loadtxt(out, dtype=np.int64)
    assert raw.shape == (len(V),) and raw.min() >= 0 and raw.max() < len(V)
    # the map intrinsic_symmetry(V, F, k=40) refined before its involution step (what
    # involution=False returns), from the shared in-process run
    expected = blob_intrinsic[1]["map_raw"]
    assert np.array_equal(raw, expected)
    assert _mean_error(V, F, raw, sym_true) < 0.05
    assert "involution" in capsys.readouterr().out


def test_sparse_given_involution_matches_the_dense_one_on_the_pear(blob):
    """method="sparse" (candidates within 6 edges, an auction): an exact involution, -1 kept,
    within 25% of the dense assignment's error against the given counterparts and well below
    the greedy pairing's (measured on the pear: sparse 0.0057, dense 0.0048, greedy 0.0090)."""
    from data_tools.shape import nearest_sample_map

    V, F, sym_true = blob
    n = len(V)
    rng = np.random.default_rng(0)
    corr = rng.choice(n, size=n // 2, replace=True)
    given = sym_true[corr]
    ref_map = nearest_sample_map(V, corr)
    dense = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F)
    sparse = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F, method="sparse")
    greedy = symmetry_from_samples(n, corr, given, ref_map, points=V)
    assert sparse.dtype == np.int64 and np.array_equal(sparse[sparse], np.arange(n))
    e_dense, e_sparse = (_mean_error(V, F, s[corr], given) for s in (dense, sparse))
    assert e_sparse < 1.25 * e_dense and e_sparse < 0.7 * _mean_error(V, F, greedy[corr], given)
    missing = given.copy()
    missing[:20] = -1
    part = symmetry_from_samples(n, corr, missing, ref_map, points=V, faces=F, method="sparse")
    assert np.array_equal(part < 0, symmetry_from_samples(n, corr, missing, ref_map) < 0)
    have = np.flatnonzero(part >= 0)
    assert np.array_equal(part[part[have]], have)
    with pytest.raises(ValueError, match="method must be one of"):
        symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F, method="bogus")


def test_exact_given_involution_reaches_the_dense_optimum(blob):
    """method="exact" (candidates within a few edges, priced over all pairs by the duals):
    its permutation's total cost equals the dense minimum (linear_sum_assignment on every
    pair's cost, built here from full Dijkstra rows), also with a candidate radius too small
    to hold the optimum (so the pricing must add pairs); the result is an exact involution
    scoring like the dense step against the given counterparts (within 5%), -1 kept."""
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse.csgraph import dijkstra

    from data_tools.shape import nearest_sample_map
    from data_tools.symmetry.exact import exact_given_involution
    from data_tools.symmetry.given import _directed_targets

    V, F, sym_true = blob
    n = len(V)
    rng = np.random.default_rng(1)
    corr = rng.choice(n, size=n // 2, replace=True)
    given = sym_true[corr]
    ref_map = nearest_sample_map(V, corr)
    ext = symmetry_from_samples(n, corr, given, ref_map)
    ok = np.flatnonzero(ext >= 0)
    graph = _edge_graph(V, F)
    rows, tv = _directed_targets(n, ok, corr, given, ext)
    D = dijkstra(graph)
    a = np.zeros((len(ok), len(ok)))
    np.add.at(a, rows, D[tv][:, ok])  # a[r, b] = sum over r's targets t of g(t, ok[b])
    cost = a + a.T
    r, c = linear_sum_assignment(cost)
    best = cost[r, c].sum()
    for radius in (6.0, 1.5):
        st = {}
        perm, row_cost = exact_given_involution(graph, V, ok, rows, tv, radius=radius, stats=st)
        assert np.array_equal(np.sort(perm), np.arange(len(ok)))
        assert np.allclose(row_cost, cost[np.arange(len(ok)), perm])
        assert abs(cost[np.arange(len(ok)), perm].sum() - best) <= 1e-9 * best
    assert st["rounds"] > 1  # radius 1.5: the pricing had to add pairs
    dense = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F)
    exact = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F, method="exact")
    assert np.array_equal(exact[exact], np.arange(n))
    e_dense, e_exact = (_mean_error(V, F, s[corr], given) for s in (dense, exact))
    # equal-cost permutations (a cycle and its reverse) cut into pairs differently, and which
    # of the tied optima the dense step returns depends on the CPU's floating-point paths:
    # measured exact 0.00307, dense 0.00313 (AVX512-BF16 EPYC); exact 0.00317, dense 0.00346
    # (an EPYC without it). So exact must score no worse than the dense step, not the same.
    assert e_exact <= 1.05 * e_dense
    missing = given.copy()
    missing[:20] = -1
    part = symmetry_from_samples(n, corr, missing, ref_map, points=V, faces=F, method="exact")
    assert np.array_equal(part < 0, symmetry_from_samples(n, corr, missing, ref_map) < 0)
    have = np.flatnonzero(part >= 0)
    assert np.array_equal(part[part[have]], have)


def _lopsided_blob(blob):
    """The blob with every fourth vertex of one side (x > 0.3) removed: sampled
    asymmetrically, like FAUST_r tr_reg_028, so an exact involution must pair some
    vertices within one side. Returns V, F and the given map (each vertex's nearest vertex
    to its mirror image: not an involution)."""
    from scipy.spatial import cKDTree

    V, F, _ = blob
    drop = (V[:, 0] > 0.3) & (np.arange(len(V)) % 4 == 0)
    F2 = F[~drop[F].any(1)]
    used = np.unique(F2)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    V2, F2 = V[used], remap[F2]
    return V2, F2, cKDTree(V2).query(V2 * [-1.0, 1.0, 1.0])[1].astype(np.int64)


def _given_problem(V, F, corr, given):
    """The given symmetry's involution problem on a small mesh, with the dense (m, m)
    directed costs a from full Dijkstra rows: (ok, rows, tv, graph, a, ext, ref_map)."""
    from scipy.sparse.csgraph import dijkstra

    from data_tools.shape import nearest_sample_map
    from data_tools.symmetry.given import _directed_targets

    n = len(V)
    ref_map = nearest_sample_map(V, corr)
    ext = symmetry_from_samples(n, corr, given, ref_map)
    ok = np.flatnonzero(ext >= 0)
    graph = _edge_graph(V, F)
    rows, tv = _directed_targets(n, ok, corr, given, ext)
    a = np.zeros((len(ok), len(ok)))
    np.add.at(a, rows, dijkstra(graph)[tv][:, ok])  # a[r, b] = sum_t g(t, ok[b])
    return ok, rows, tv, graph, a, ext, ref_map


def test_given_involution_cost_is_the_assignment_objective(blob):
    """given_involution_cost (what tests/test_prepare.py compares against the true symmetry's)
    is the involution step's objective: on any map, the directed costs a[a, map[a]] summed,
    a built here from full Dijkstra rows; the dense step's result is never above the true
    symmetry's, and a map with a -1 where a counterpart exists costs inf."""
    from data_tools.symmetry.given import given_involution_cost

    V, F, sym_true = blob
    n = len(V)
    rng = np.random.default_rng(3)
    corr = rng.choice(n, size=n // 2, replace=True)
    given = sym_true[corr]
    ok, rows, tv, graph, a, ext, ref_map = _given_problem(V, F, corr, given)
    assert len(ok) == n
    dense = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F)
    for inv in (dense, sym_true, np.arange(n), rng.permutation(n)):
        want = a[np.arange(n), inv].sum()
        assert abs(given_involution_cost(V, F, corr, given, ref_map, inv) - want) <= 1e-9 * want
    assert given_involution_cost(V, F, corr, given, ref_map, dense) <= \
        given_involution_cost(V, F, corr, given, ref_map, sym_true) * (1 + 1e-12)
    assert given_involution_cost(V, F, corr, given, ref_map, np.arange(n)) > \
        10 * given_involution_cost(V, F, corr, given, ref_map, sym_true)
    broken = dense.copy()
    broken[5] = -1
    assert given_involution_cost(V, F, corr, given, ref_map, broken) == np.inf


@pytest.mark.parametrize("case", ["random samples", "lopsided"])
def test_fast_given_involution_against_the_dense_assignment(blob, case):
    """method="fast" (candidates within a few edges + auction, the fixed points re-paired
    densely): an exact involution whose total cost is within 2% of the dense
    linear_sum_assignment step's (built here from full Dijkstra rows), also with a radius
    too small to hold the pairs the mesh needs, and on an asymmetrically sampled mesh where
    some vertices must pair within one side."""
    from data_tools.symmetry.fast import fast_given_involution
    from data_tools.symmetry.involution import _pair_by_assignment

    rng = np.random.default_rng(1)
    if case == "lopsided":
        V, F, T = _lopsided_blob(blob)
        corr = np.arange(len(V))
        given = T
    else:
        V, F, sym_true = blob
        corr = rng.choice(len(V), size=len(V) // 2, replace=True)
        given = sym_true[corr]
    ok, rows, tv, graph, a, _, _ = _given_problem(V, F, corr, given)
    m = len(ok)

    def total(inv):
        assert inv.dtype == np.int64 and np.array_equal(inv[inv], np.arange(m))
        return a[np.arange(m), inv].sum()

    dense = total(_pair_by_assignment(a))
    for radius in (8.0, 2.0):
        st = {}
        fast = total(fast_given_involution(graph, V, ok, rows, tv, radius=radius, stats=st))
        assert fast <= 1.02 * dense, (radius, fast, dense)
    if case == "lopsided":
        # the surplus side's vertices: the auction leaves some fixed, the dense re-pairing
        # pairs most of them (a fixed point costs about twice a pair within one side)
        assert st["fixed"] < st["fixed_before"]


def test_fast_given_symmetry_keeps_missing_counterparts_and_checks_input(blob):
    """symmetry_from_samples(method="fast"): -1 where the given counterpart is missing (as
    the dense step), an exact involution elsewhere, scoring like the dense step against the
    given counterparts; bad targets are refused."""
    from data_tools.symmetry.fast import fast_given_involution

    V, F, sym_true = blob
    n = len(V)
    rng = np.random.default_rng(2)
    corr = rng.choice(n, size=n // 2, replace=True)
    given = sym_true[corr].copy()
    given[:25] = -1
    ref_map = __import__("data_tools.shape", fromlist=["x"]).nearest_sample_map(V, corr)
    dense = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F)
    fast = symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F, method="fast")
    np.testing.assert_array_equal(fast < 0, dense < 0)
    assert (fast < 0).any()
    ok = np.flatnonzero(fast >= 0)
    np.testing.assert_array_equal(fast[fast[ok]], ok)
    have = given >= 0
    e_dense, e_fast = (_mean_error(V, F, s[corr[have]], given[have]) for s in (dense, fast))
    assert e_fast <= 1.05 * e_dense
    graph = _edge_graph(V, F)
    with pytest.raises(ValueError, match="rows must name every vertex"):
        fast_given_involution(graph, V, np.arange(n), np.arange(n - 1), np.arange(n - 1))
    with pytest.raises(ValueError, match="method must be one of"):
        symmetry_from_samples(n, corr, given, ref_map, points=V, faces=F, method="quick")
