"""Partial ZoomOut (canon.matching.refine.partial_zoomout): a part X mapped to its whole Y.

- the rank estimate (data_tools.spectral.partial_rank: the part's eigenvalues below the
  whole's k-th) against closed forms: an open tube cut shorter (Neumann spectra
  (m / R)^2 + (n pi / H)^2), and a spherical cap just short of the hemisphere against the
  sphere (the hemisphere's Neumann eigenvalues are l(l + 1) with multiplicity l + 1, the
  sphere's with 2l + 1, so at k = (L + 1)^2 the count is L(L + 1) / 2); meshes and clouds;
- a part cut from a generated body (data_tools.sources.toy), its map to another body made
  noisy, refined back near the truth: far below the noisy input and below full ZoomOut run
  on the same part;
- the whole's area sets the scale of both shapes (a common scale leaves the map unchanged),
  errors for bad input, ``refine="auto"`` and the three entry points (canon.match, the
  ``canon match`` command line, ``canon.evaluate``).
"""
import json

import numpy as np
import pytest

from canon.matching import refine as rf
from canon.matching.refine import (ZoomOutRefiner, is_part, partial_zoomout, refine_method,
                                   spectral_basis, zoomout)
from data_tools.shape import mesh_area
from data_tools.sources.toy import build_shape, icosphere, rest_body
from data_tools.spectral import cloud_basis, mesh_basis, partial_rank, scale_basis


def tube(R, H, n_theta=64):
    """Open tube of radius R and height H along z: V (n, 3), F (m, 3); ends are boundaries."""
    n_z = int(round(n_theta * H / (2 * np.pi * R)))
    t = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    T, Z = np.meshgrid(t, np.linspace(0, H, n_z), indexing="ij")
    V = np.stack([R * np.cos(T).ravel(), R * np.sin(T).ravel(), Z.ravel()], 1)
    F = []
    for i in range(n_theta):
        for j in range(n_z - 1):
            a, b = i * n_z + j, ((i + 1) % n_theta) * n_z + j
            F += [[a, b, b + 1], [a, b + 1, a + 1]]
    return V, np.array(F, np.int64)


def tube_spectrum(R, H, k):
    """First k Neumann eigenvalues of the open tube: (m / R)^2 + (n pi / H)^2, m != 0 twice."""
    ev = [(m / R) ** 2 + (n * np.pi / H) ** 2 for m in range(40) for n in range(80)
          for _ in range(1 if m == 0 else 2)]
    return np.sort(ev)[:k]


def submesh(V, F, keep_vertex):
    """The faces whose three vertices pass ``keep_vertex``: (V', F', index of each kept vertex)."""
    Fk = F[keep_vertex[F].all(axis=1)]
    used = np.unique(Fk)
    new = np.full(len(V), -1)
    new[used] = np.arange(len(used))
    return V[used], new[Fk], used


@pytest.mark.parametrize("kind", ["mesh", "cloud"])
def test_rank_of_a_cut_tube_is_the_closed_form_count(kind):
    R, H = 1.0, 2 * np.pi * 0.83
    h = 0.55 * H                                       # the part keeps 55 % of the tube
    V, F = tube(R, H)
    Vp, Fp = tube(R, h)
    basis = mesh_basis if kind == "mesh" else (lambda P, _F, k: cloud_basis(P, k))
    bw, bp = basis(V, F, 80), basis(Vp, Fp, 80)
    whole, part = tube_spectrum(R, H, 80), tube_spectrum(R, h, 400)
    clear = 0
    for k in range(10, 81, 5):
        lam = whole[k - 1]
        exact = int(np.sum(part < lam))
        r = partial_rank(bp.evals, bw.evals, k)
        assert abs(r - exact) <= 2, (k, r, exact)
        if np.min(np.abs(part / lam - 1)) > 0.04:      # no part eigenvalue near the threshold
            assert r == exact, (k, r, exact)
            clear += 1
    assert clear >= 3
    # Weyl's law: the slope r / k follows the length (= area) ratio
    assert abs(partial_rank(bp.evals, bw.evals, 80) / 80 - h / H) < 0.06


@pytest.mark.parametrize("kind", ["mesh", "cloud"])
def test_rank_of_a_spherical_cap_is_the_hemisphere_count(kind):
    V, F = icosphere(4)
    Vc, Fc, _ = submesh(V, F, V[:, 2] > 0.03)          # just short of the hemisphere
    basis = mesh_basis if kind == "mesh" else (lambda P, _F, k: cloud_basis(P, k))
    bs, bc = basis(V, F, 100), basis(Vc, Fc, 100)
    got = [partial_rank(bc.evals, bs.evals, (L + 1) ** 2) for L in range(2, 10)]
    assert got == [L * (L + 1) // 2 for L in range(2, 10)]
    # a common scale changes nothing; scaling each shape to its own area breaks the count
    s = 1 / np.sqrt(4 * np.pi)
    assert partial_rank(scale_basis(bc, s).evals, scale_basis(bs, s).evals, 100) == 45
    own = scale_basis(bc, 1 / np.sqrt(bc.area)).evals
    assert partial_rank(own, scale_basis(bs, s).evals, 100) > 80


def test_scale_basis_matches_a_basis_of_the_scaled_shape():
    V, F = icosphere(3)
    V = V * [1.0, 0.7, 0.5]
    b, b3 = mesh_basis(V, F, 12), mesh_basis(3.0 * V, F, 12)
    s = scale_basis(b, 3.0)
    np.testing.assert_allclose(s.evals[1:], b3.evals[1:], rtol=1e-6)
    np.testing.assert_allclose(s.mass, b3.mass, rtol=1e-9)
    np.testing.assert_allclose(np.abs(s.evecs[:, :2]), np.abs(b3.evecs[:, :2]), atol=1e-6)
    with pytest.raises(ValueError, match="positive"):
        scale_basis(b, 0.0)


# ----------------------------------------------------------------------------- a body part

def body_pair(keep_rest, cloud=False):
    """Whole Y = toy body 0; part X = the faces of toy body 1 (another pose) whose rest
    vertices pass ``keep_rest``, scaled to Y's size. Returns (PX, FX, PY, FY, truth (n_x,)
    X -> Y, its mirror image (n_x,))."""
    sub = 4
    Y, B = build_shape(0, 0, sub, "test"), build_shape(1, 0, sub, "test")
    _, _, sym = rest_body(sub)
    inv_y = np.empty(Y.n, np.int64)
    inv_y[Y.ref_map] = np.arange(Y.n)
    P = B.points.astype(np.float64) * np.sqrt(Y.area / B.area)
    PX, FX, used = submesh(P, B.faces, keep_rest[B.ref_map])
    rest = B.ref_map[used]
    return (PX, None if cloud else FX, Y.points.astype(np.float64),
            None if cloud else Y.faces, inv_y[rest], inv_y[sym[rest]])


def noisy(truth, PY, rng, outliers=0.3, near=10):
    """Every vertex sent to one of the ``near`` vertices nearest its true image, a share
    ``outliers`` anywhere on Y."""
    d = np.linalg.norm(PY[truth][:, None] - PY[None], axis=2)
    m = np.argsort(d, axis=1)[np.arange(len(truth)), rng.integers(0, near, len(truth))]
    bad = rng.random(len(truth)) < outliers
    m[bad] = rng.integers(0, len(PY), bad.sum())
    return m


@pytest.mark.parametrize("cut,cloud", [("oblique", False), ("lower", False), ("oblique", True)])
def test_a_body_part_is_refined_back_to_its_own_vertices(cut, cloud):
    V, _, _ = rest_body(4)
    keep = V[:, 1] + 0.8 * V[:, 0] > 0 if cut == "oblique" else V[:, 1] > -0.3
    PX, FX, PY, FY, truth, mirror = body_pair(keep, cloud)
    m0 = noisy(truth, PY, np.random.default_rng(0))
    bx, by = spectral_basis(PX, FX, 100), spectral_basis(PY, FY, 100)
    assert 0.5 < bx.area / by.area < 0.75
    scale = np.sqrt(by.area)

    def err(m):
        return np.linalg.norm(PY[m] - PY[truth], axis=1).mean() / scale

    part = partial_zoomout(m0, bx, by)
    full = zoomout(m0, bx, by, rf.PARTIAL_SCHEDULE)
    assert part.dtype == np.int64 and part.shape == truth.shape
    assert err(part) < 0.035, err(part)                      # the noisy input: ~0.15-0.17
    assert err(part) < 0.25 * err(m0), (err(part), err(m0))
    assert err(part) < 0.85 * err(full), (err(part), err(full))
    # the map is the true one, not its mirror image
    assert np.linalg.norm(PY[part] - PY[mirror], axis=1).mean() / scale > 5 * err(part)


def test_map_scale_reads_the_units_off_a_map():
    V, _, _ = rest_body(4)
    PX, FX, PY, FY, truth, _ = body_pair(V[:, 1] > -0.3)
    for units in (1.0, 1000.0, 0.01):
        got = rf.map_scale(units * PX, PY, truth)
        # another pose of the same body: far distances change little with the pose
        assert got * units == pytest.approx(1.0, rel=0.05), (units, got)
        # 30% of the matches anywhere, the rest among the 10 nearest vertices: still read
        m = noisy(truth, PY, np.random.default_rng(1))
        assert rf.map_scale(units * PX, PY, m) * units == pytest.approx(1.0, rel=0.08)
    with pytest.raises(ValueError, match="no distance"):
        rf.map_scale(np.zeros((50, 3)), PY, truth[:50])


def test_a_part_in_other_units_is_refined_as_in_the_same_units():
    """A part in millimetres of a whole in metres: with the points, partial ZoomOut reads the
    scale off the map and refines as well as in common units; without them the part looks
    a thousand times the whole and is refused."""
    V, _, _ = rest_body(4)
    PX, FX, PY, FY, truth, _ = body_pair(V[:, 1] + 0.8 * V[:, 0] > 0)
    m0 = noisy(truth, PY, np.random.default_rng(0))
    by = spectral_basis(PY, FY, 100)
    scale = np.sqrt(by.area)

    def err(m):
        return np.linalg.norm(PY[m] - PY[truth], axis=1).mean() / scale

    same = rf.refine(m0, spectral_basis(PX, FX, 100), by, "partial", points=(PX, PY))
    mm = rf.refine(m0, spectral_basis(1000 * PX, FX, 100), by, "partial",
                   points=(1000 * PX, PY))
    assert err(mm) < 0.035 and err(mm) < 1.15 * err(same) + 1e-3, (err(mm), err(same))
    with pytest.raises(ValueError, match="larger than the whole"):
        rf.refine(m0, spectral_basis(1000 * PX, FX, 100), by, "partial")


def test_sizes_follow_the_rank_with_both_shapes_scaled_by_the_whole(monkeypatch):
    R, H = 1.0, 2 * np.pi * 0.83
    V, F = tube(R, H)
    Vp, Fp = tube(R, 0.55 * H)
    seen = []

    def spy(m, bx, by, sizes, nearest):
        seen.append((bx.area, by.area, list(sizes)))
        return m

    monkeypatch.setattr(rf, "_spectral_zoomout", spy)
    m = np.zeros(len(Vp), np.int64)
    for s in (1.0, 7.0):                                     # a common scale: the same sizes
        partial_zoomout(m, spectral_basis(s * Vp, Fp, 60), spectral_basis(s * V, F, 60),
                        (20, 60, 20))
    (ax, ay, sizes), (ax7, ay7, sizes7) = seen
    assert ay == pytest.approx(1.0) and ax == pytest.approx(0.55, rel=0.02)   # whole's area
    assert ax7 == pytest.approx(ax) and sizes7 == sizes
    whole, part = tube_spectrum(R, H, 60), tube_spectrum(R, 0.55 * H, 200)
    assert [k for _, k in sizes] == [20, 40, 60]
    for kx, ky in sizes:
        assert abs(kx - int(np.sum(part < whole[ky - 1]))) <= 1


# ----------------------------------------------------------------------------- input and auto

def test_bad_input_is_named():
    V, F = tube(1.0, 4.0)
    Vp, Fp = tube(1.0, 2.0)
    big, small = spectral_basis(V, F, 30), spectral_basis(Vp, Fp, 30)
    with pytest.raises(ValueError, match="larger than the whole"):
        partial_zoomout(np.zeros(big.n, np.int64), big, small, (10, 30, 10))
    with pytest.raises(ValueError, match="too few points"):
        spectral_basis(Vp[:25], None, 20)
    with pytest.raises(ValueError, match="at least 40"):
        partial_zoomout(np.zeros(small.n, np.int64), small, big, (10, 40, 10))
    with pytest.raises(ValueError, match="outside"):
        partial_zoomout(np.full(small.n, big.n), small, big, (10, 30, 10))
    with pytest.raises(ValueError, match="zoomout, partial, auto"):
        refine_method("icp")


def test_auto_picks_partial_for_a_cut_mesh_only():
    V, F = icosphere(3)
    Vc, Fc, _ = submesh(V, F, V[:, 2] > -0.2)
    assert is_part(Vc, Fc, V, F) and refine_method("auto", Vc, Fc, V, F) == "partial"
    assert refine_method("auto", V, F, 1.1 * V, F) == "zoomout"          # two closed shapes
    assert refine_method("auto", Vc, None, V, F) == "zoomout"            # a cloud: no boundary
    assert not is_part(Vc, Fc, Vc, Fc)                                    # two equal parts
    assert refine_method("partial", V, F, V, F) == "partial"


def test_refiner_partial_and_auto_equal_the_function():
    from data_tools.shape import Shape

    V, _, _ = rest_body(4)
    PX, FX, PY, FY, truth, _ = body_pair(V[:, 1] + 0.8 * V[:, 0] > 0)
    x = Shape(name="part", points=PX.astype(np.float32), faces=FX, corr=None, ref_map=None)
    y = Shape(name="whole", points=PY.astype(np.float32), faces=FY, corr=None, ref_map=None)
    m0 = noisy(truth, PY, np.random.default_rng(1))
    want = partial_zoomout(m0, spectral_basis(x.points, FX, 60),
                           spectral_basis(y.points, FY, 60), (20, 60, 10),
                           1.0)        # same units: a map scale near 1 is taken for 1
    for how in ("partial", "auto"):
        ref = ZoomOutRefiner((20, 60, 10), how=how)
        np.testing.assert_array_equal(ref(x, y, m0), want)
        assert "partial ZoomOut" in ref.describe()
    assert "partial" not in ZoomOutRefiner(None).describe()


class _PartialModel:
    """Stands in for a loaded model that records its own sizes for both methods."""
    zoomout_schedule = (10, 30, 10)
    partial_schedule = (20, 60, 10)


def test_a_models_own_partial_sizes_are_the_default_for_a_part():
    """make_refiner and model_schedules: a model's partial_schedule is what "partial" and
    "auto" use for a part when the caller gives no sizes (the map equals partial ZoomOut
    with those sizes, computed directly; the library's 15:100:5 gives another), while two
    full shapes keep its zoomout_schedule; sizes the caller gives win."""
    from data_tools.shape import Shape

    from canon.matching.refine import make_refiner, model_schedules

    assert model_schedules(_PartialModel()) == {"zoomout": (10, 30, 10), "partial": (20, 60, 10)}
    assert model_schedules(None) == {}
    V, _, _ = rest_body(4)
    PX, FX, PY, FY, truth, _ = body_pair(V[:, 1] + 0.8 * V[:, 0] > 0)
    x = Shape(name="part", points=PX.astype(np.float32), faces=FX, corr=None, ref_map=None)
    y = Shape(name="whole", points=PY.astype(np.float32), faces=FY, corr=None, ref_map=None)
    m0 = noisy(truth, PY, np.random.default_rng(2))
    bx, by = spectral_basis(x.points, FX, 100), spectral_basis(y.points, FY, 100)
    want = partial_zoomout(m0, bx, by, (20, 60, 10), 1.0)
    library = partial_zoomout(m0, bx, by, rf.PARTIAL_SCHEDULE, 1.0)
    assert not np.array_equal(want, library)
    for how in ("partial", "auto"):
        ref = make_refiner(how, None, _PartialModel())
        np.testing.assert_array_equal(ref(x, y, m0), want)
        assert "partial ZoomOut refinement, k = 20..60 step 10" in ref.describe()
    assert make_refiner("auto", None, _PartialModel()).k == 60        # max(30, 60)
    given = make_refiner("partial", "15:100:5", _PartialModel())
    np.testing.assert_array_equal(given(x, y, m0), library)


# ----------------------------------------------------------------------------- entry points

def test_canon_match_and_the_command_line_refine_a_part(tmp_path, capsys):
    import canon
    from canon.cli.match import main
    from data_tools.io import write_mesh

    V, _, _ = rest_body(4)
    PX, FX, PY, FY, truth, _ = body_pair(V[:, 1] + 0.8 * V[:, 0] > 0)
    model = canon.load_model("faust_r")
    plain = canon.match(PX, PY, model, faces_x=FX, faces_y=FY)
    sched = (10, 40, 10)
    want = partial_zoomout(plain, spectral_basis(PX, FX, 40), spectral_basis(PY, FY, 40), sched,
                           1.0)
    got = canon.match(PX, PY, model, refine="partial", faces_x=FX, faces_y=FY, schedule=sched)
    np.testing.assert_array_equal(got, want)
    assert not np.array_equal(got, plain)
    auto = canon.match(PX, PY, model, refine="auto", faces_x=FX, faces_y=FY, schedule=sched)
    np.testing.assert_array_equal(auto, want)
    cloud = canon.match(PX, PY, model, refine="partial", schedule=sched)   # no faces: clouds
    plain_cloud = canon.match(PX, PY, model)
    np.testing.assert_array_equal(cloud, partial_zoomout(
        plain_cloud, spectral_basis(PX, None, 40), spectral_basis(PY, None, 40), sched,
        1.0))
    with pytest.raises(ValueError, match="none, zoomout, partial, auto"):
        canon.match(PX, PY, model, refine="icp")
    with pytest.raises(ValueError, match="looks like a part of the source"):
        canon.match(PY, PX, model, refine="partial", faces_x=FY, faces_y=FX, schedule=sched)

    write_mesh(tmp_path / "part.off", PX, FX)
    write_mesh(tmp_path / "whole.off", PY, FY)
    for how in ("partial", "auto"):
        argv = [tmp_path / "part.off", tmp_path / "whole.off", "--no-picture",
                "--schedule", "10:40:10", "--out", tmp_path / how, "--refine", how]
        assert main([str(a) for a in argv]) == 0
        out = capsys.readouterr().out
        assert "partial ZoomOut refinement, k = 10..40 step 10" in out
        np.testing.assert_array_equal(np.load(tmp_path / how / "map.npy"), want)
    argv = [tmp_path / "whole.off", tmp_path / "part.off", "--no-picture", "--schedule",
            "10:40:10", "--out", tmp_path / "x", "--refine", "partial"]
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert "whole.off -> " in err and "looks like a part of the source" in err


def test_evaluate_refines_partial_maps_on_a_shrec16_standin(tmp_path):
    from canon.evaluation.evaluate import main
    from canon.evaluation.protocol import save_maps
    from data_tools import prepare
    from data_tools.cache import PreparedDataset
    from data_tools.shape import ground_truth_map

    from test_shrec16 import make_standin

    root = tmp_path / "SHREC16_partial"
    make_standin(root, subdivisions=3)
    out = tmp_path / "prepared"
    prepare.main(["shrec16", "--root", str(root), "--out", str(out), "--no-progress"])
    ds = PreparedDataset(out)
    rng = np.random.default_rng(0)
    maps = {}
    for x, y in ds.pairs("test"):
        X, Y = ds.shape(x), ds.shape(y)
        maps[(x, y)] = noisy(ground_truth_map(X, Y), Y.points.astype(np.float64), rng, 0.2, 6)
    npz = save_maps(maps, tmp_path / "maps.npz")
    scores = {}
    for how in ("none", "partial"):
        rep = tmp_path / how
        assert main(["--maps", str(npz), "--data", str(out), "--out", str(rep), "--refine", how,
                     "--zoomout", "10:40:5", "--no-progress"]) == 0
        s = json.loads((rep / "summary.json").read_text())
        scores[how] = s["all"]["mean"]
        assert ("partial ZoomOut refinement, k = 10..40 step 5" in s["map"]) == (how == "partial")
    assert scores["partial"] < 0.5 * scores["none"], scores
