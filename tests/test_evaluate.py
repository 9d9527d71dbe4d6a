"""canon.evaluate end to end on the tiny prepared dataset: oracle, mirrored and perturbed
maps, the report files, saved maps and their re-scoring, and the errors users meet."""
import csv
import hashlib
import json
import shutil

import numpy as np
import pytest

from canon.evaluation.evaluate import evaluate, main, rescore_maps
from canon.evaluation.protocol import pair_key, save_maps, select_pairs
from data_tools.cache import CacheError, PreparedDataset, atomic_write_json, write_shape
from data_tools.shape import ground_truth_map, sample_ground_truth
from fake_maps import noisy_truth

PNG = b"\x89PNG\r\n\x1a\n"


def by_hand(ds, x, y, map_xy=None, dst_of=None):
    """(s,) errors of a map at the reference samples, gathered directly: sample i sits at
    x.corr[i] and, truly, at y.corr[i]; ``dst_of`` replaces the true image (e.g. its mirror)."""
    D = np.asarray(ds.geodesics(y.name), dtype=np.float64)
    pred = y.corr if map_xy is None else map_xy[x.corr]
    dst = y.corr if dst_of is None else dst_of(y.corr)
    return D[pred, dst] * 100 / np.sqrt(y.area)


def mirrored(x, y):
    """The ground truth followed by the target's symmetry: a perfectly flipped map."""
    return y.sym[ground_truth_map(x, y)]


@pytest.fixture(scope="module")
def ds(tiny_dataset):
    return PreparedDataset(tiny_dataset)


@pytest.fixture(scope="module")
def saved(ds, tmp_path_factory):
    """A report with every map kept (nearest neighbours in R^3), and its maps saved."""
    report = evaluate(ds, "test", map_fn=noisy_truth(0.3), keep_maps=True, progress=False)
    path = tmp_path_factory.mktemp("maps") / "maps.npz"
    save_maps(report.maps, path)
    return report, path


def test_oracle_map_scores_zero_and_is_not_flipped(ds):
    r = evaluate(ds, "test", map_fn=ground_truth_map, progress=False)
    assert r.n_pairs == len(ds.pairs("test")) == 6
    assert r.mean == 0.0 and r.median == 0.0 and r.flip_rate == 0.0
    for res in r.results:
        x, y = ds.shape(res.source), ds.shape(res.target)
        assert res.mean == 0.0 and res.flipped is False
        # distance from the truth to its mirror on the target, by hand
        mirror = by_hand(ds, x, y, dst_of=lambda d: y.sym[d])
        assert res.flip_mean_sym_err == pytest.approx(mirror.mean(), rel=1e-9)
        assert mirror.mean() > 5.0
        assert res.n_points == len(sample_ground_truth(ds.shape(res.source),
                                                       ds.shape(res.target))[0])
    assert r.pck()[0] == 1.0


def true_images(x, y) -> np.ndarray:
    """The true map X -> Y of two toy shapes from the generator's vertex orders alone (not
    from the stored corr / ref_map): stored vertex k of toy shape i is rest vertex
    ``vertex_order(i, 0, n)[k]``."""
    from data_tools.sources.toy import vertex_order

    ox = vertex_order(int(x.name[4:]), 0, x.n)
    oy = vertex_order(int(y.name[4:]), 0, y.n)
    inv_y = np.empty_like(oy)
    inv_y[oy] = np.arange(y.n)
    return inv_y[ox]


def test_truth_is_not_the_identity_and_a_backwards_map_scores_badly(ds):
    """The fixture's vertex orders differ per shape, so the truth (checked against the
    generator) is no identity; the same maps read the wrong way round (map_yx as map_xy, or
    the identity a shared vertex order would make true) score large errors, equal to an
    independent gather D_Y[wrong[src], dst] through the real code path."""
    wrong_ways = {"backwards": lambda x, y: ground_truth_map(y, x),
                  "identity": lambda x, y: np.arange(x.n)}
    for xn, yn in ds.pairs("test"):
        x, y = ds.shape(xn), ds.shape(yn)
        truth = true_images(x, y)
        np.testing.assert_array_equal(ground_truth_map(x, y), truth)
        assert np.mean(truth == np.arange(x.n)) < 0.05
        assert np.mean(ground_truth_map(y, x) == truth) < 0.05
    assert evaluate(ds, "test", map_fn=lambda x, y: true_images(x, y), progress=False).mean == 0
    for name, fn in wrong_ways.items():
        r = evaluate(ds, "test", map_fn=fn, progress=False, keep_maps=True)
        assert r.mean > 20.0 and min(res.mean for res in r.results) > 10.0, name
        for res, err in zip(r.results, r.pair_errors):
            x, y = ds.shape(res.source), ds.shape(res.target)
            D = np.asarray(ds.geodesics(y.name), dtype=np.float64)
            # sample i sits at x.corr[i] on X; its true image is truth[x.corr[i]] on Y
            dst = true_images(x, y)[x.corr]
            expect = D[fn(x, y)[x.corr], dst] * 100 / np.sqrt(y.area)
            np.testing.assert_allclose(err, expect, rtol=1e-9)


def test_symmetry_map_is_always_flipped(ds):
    r = evaluate(ds, "test", map_fn=mirrored, progress=False)
    assert r.flip_rate == 1.0
    assert all(res.flip_mean_sym_err == 0.0 and res.flipped for res in r.results)
    expect = np.concatenate([by_hand(ds, ds.shape(a), ds.shape(b), mirrored(ds.shape(a), ds.shape(b)))
                             for a, b in ds.pairs("test")])
    assert r.mean == pytest.approx(expect.mean(), rel=1e-9) and expect.mean() > 5.0
    # T o sym_X is the same map (the symmetries commute with the truth); sym_X applied to
    # Y's vertex ids (the wrong shape's symmetry) is not, with per-shape vertex orders
    same = evaluate(ds, "test", map_fn=lambda x, y: ground_truth_map(x, y)[x.sym],
                    progress=False)
    assert same.flip_rate == 1.0 and same.mean == pytest.approx(r.mean)
    wrong = evaluate(ds, "test", map_fn=lambda x, y: x.sym[ground_truth_map(x, y)],
                     progress=False)
    assert wrong.flip_rate < 1.0 and all(res.flip_mean_sym_err > 10.0 for res in wrong.results)


def test_errors_match_a_direct_computation(ds, saved):
    report, _ = saved
    for res, err in zip(report.results, report.pair_errors):
        x, y = ds.shape(res.source), ds.shape(res.target)
        src, dst = sample_ground_truth(x, y)
        D = np.asarray(ds.geodesics(y.name))
        expect = D[report.maps[(x.name, y.name)][src], dst] / np.sqrt(y.area) * 100
        np.testing.assert_allclose(err, expect, rtol=1e-12)
        assert res.mean == pytest.approx(expect.mean())
    pooled = np.concatenate(report.pair_errors)
    assert report.mean == pytest.approx(pooled.mean()) and report.mean > 1.0


def test_embed_fn_path_embeds_each_shape_once(ds):
    calls = []

    def embed_fn(points):
        calls.append(len(points))
        return points * [1.0, 2.0, 0.5]

    r = evaluate(ds, "test", embed_fn, keep_maps=True, progress=False)
    assert len(calls) == len(ds.names("test"))
    (x, y), m = next(iter(r.maps.items()))
    a, b = ds.shape(x).points * [1.0, 2.0, 0.5], ds.shape(y).points * [1.0, 2.0, 0.5]
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    # each point goes to a nearest neighbour (ties and float32 rounding aside)
    np.testing.assert_allclose(d[np.arange(len(a)), m], d.min(axis=1), rtol=1e-5, atol=1e-6)


def test_cli_report_files_saved_maps_and_rescore(ds, saved, tmp_path, capsys):
    report, maps_path = saved
    out, resaved = tmp_path / "report", tmp_path / "again.npz"
    assert main(["--maps", str(maps_path), "--data", str(ds.root), "--out", str(out),
                 "--save-maps", str(resaved), "--render", "--render-pairs", "2",
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "mean" in printed and "flip rate" in printed and "all" in printed

    rows = list(csv.DictReader(open(out / "pairs.csv")))
    assert len(rows) == report.n_pairs
    assert list(rows[0])[:7] == ["source", "target", "class", "mean", "median",
                                 "flip_mean_sym_err", "flipped"]
    for row, res in zip(rows, report.results):
        assert (row["source"], row["target"]) == (res.source, res.target)
        assert float(row["mean"]) == pytest.approx(res.mean, rel=1e-5)
        assert row["flipped"] in ("0", "1")

    summary = json.loads((out / "summary.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert summary["mean"] == pytest.approx(report.mean)
    assert summary["median"] == pytest.approx(report.median)
    assert summary["n_pairs"] == report.n_pairs and summary["split"] == "test"
    assert summary["geodesics_method"] == ds.geodesics_method
    assert summary["maps_sha256"] == hashlib.sha256(maps_path.read_bytes()).hexdigest()
    for key in ("per_class", "flip_rate", "pairing", "pair_selection", "data", "wall_time_s",
                "canon_version", "unreachable", "pck"):
        assert key in summary
    f = np.array(summary["pck"]["fraction"])
    t = np.array(summary["pck"]["thresholds_fraction_of_sqrt_area"])
    e = report.errors / 100                 # every point's error, counted at each threshold
    np.testing.assert_allclose(f, (e[:, None] <= t[None, :]).mean(0), atol=1e-12)

    for png in ("pck.png", "pairs.png", "render.png"):
        assert (out / png).read_bytes()[:8] == PNG

    # The pair matrix: each evaluated pair's mean at (source row, target column), NaN elsewhere.
    names, m = report.pair_matrix()
    assert names == sorted({n for pair in ds.pairs("test") for n in pair})
    seen = np.zeros(m.shape, dtype=bool)
    for res in report.results:
        i, j = names.index(res.source), names.index(res.target)
        assert m[i, j] == res.mean
        seen[i, j] = True
    assert np.isnan(m[~seen]).all() and np.isnan(np.diag(m)).all()

    # Saved maps: one int64 array per pair, named SOURCE__TARGET, over all source vertices.
    with np.load(resaved) as z:
        assert sorted(z.files) == sorted(pair_key(x, y) for x, y in ds.pairs("test"))
        for x, y in ds.pairs("test"):
            m = z[pair_key(x, y)]
            assert m.dtype == np.int64 and m.shape == (ds.shape(x).n,)
            np.testing.assert_array_equal(m, report.maps[(x, y)])
    again = rescore_maps(ds, resaved, "test", progress=False)
    assert again.mean == report.mean and again.median == report.median
    assert [r.mean for r in again.results] == [r.mean for r in report.results]
    assert [r.flipped for r in again.results] == [r.flipped for r in report.results]


def test_max_pairs_is_deterministic_and_evenly_spaced(ds, saved, tmp_path):
    chosen, text = select_pairs(list(range(10)), 4)
    assert chosen == [0, 3, 6, 9] and "evenly spaced" in text
    assert select_pairs(list(range(10)), 4)[0] == chosen
    assert select_pairs(list(range(3)), 5)[0] == [0, 1, 2]
    with pytest.raises(ValueError):
        select_pairs(list(range(3)), 0)

    a = evaluate(ds, "test", map_fn=ground_truth_map, max_pairs=3, progress=False)
    b = evaluate(ds, "test", map_fn=ground_truth_map, max_pairs=3, progress=False)
    pairs = [(r.source, r.target) for r in a.results]
    assert pairs == [(r.source, r.target) for r in b.results]
    assert pairs == [ds.pairs("test")[i] for i in (0, 2, 5)] and a.n_pairs_split == 6

    _, maps_path = saved
    out = tmp_path / "sub"
    main(["--maps", str(maps_path), "--data", str(ds.root), "--out", str(out),
          "--max-pairs", "3", "--no-progress"])
    rows = list(csv.DictReader(open(out / "pairs.csv")))
    assert [(r["source"], r["target"]) for r in rows] == pairs
    assert "3 of 6" in json.loads((out / "summary.json").read_text())["pair_selection"]


def test_missing_geodesics_name_the_command(ds, tmp_path):
    assert not ds.has_geodesics(ds.names("train")[0])      # the toy data: val and test only
    with pytest.raises(CacheError, match=r"geodesic.*python -m data_tools\.prepare"):
        evaluate(ds, "train", map_fn=ground_truth_map, progress=False)
    x, y = ds.pairs("train")[0]
    maps = tmp_path / "train.npz"
    save_maps({(x, y): ground_truth_map(ds.shape(x), ds.shape(y))}, maps)
    with pytest.raises(SystemExit, match="python -m data_tools.prepare"):
        main(["--maps", str(maps), "--data", str(ds.root), "--out", str(tmp_path / "r"),
              "--split", "train", "--no-progress"])


def test_maps_that_do_not_fit_the_data_are_rejected(ds, saved, tmp_path):
    with pytest.raises(ValueError, match=r"map .* has shape"):
        evaluate(ds, "test", map_fn=lambda x, y: np.zeros(3, np.int64), progress=False)
    with pytest.raises(ValueError, match="outside"):
        evaluate(ds, "test", map_fn=lambda x, y: np.full(x.n, y.n), progress=False)
    with pytest.raises(ValueError, match="exactly one"):
        evaluate(ds, "test", progress=False)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, **{"toy_000__toy_001": np.zeros(4, np.int64)})
    with pytest.raises(ValueError, match="not pairs of split"):
        rescore_maps(ds, foreign, "test")
    with pytest.raises(SystemExit, match="no such checkpoint"):
        main(["--checkpoint", str(tmp_path / "nope.pt"), "--data", str(ds.root),
              "--out", str(tmp_path / "r"), "--no-progress"])


def test_targets_without_symmetry_report_flips_unavailable(ds, tmp_path):
    # A copy of the dataset whose shapes carry no symmetry.
    root = tmp_path / "nosym"
    manifest = json.loads((ds.root / "manifest.json").read_text())
    for name in ds.names("test"):
        s = ds.shape(name)
        plain = type(s)(s.name, s.points, s.faces, s.corr, s.ref_map, None, s.area, s.cls)
        digest = write_shape(root / "shapes" / f"{name}.npz", plain, "test-copy")
        # the geodesics still fit (same vertices and faces): record them for the new hash
        manifest["shapes"][name]["hash"] = manifest["geodesics"]["shapes"][name] = digest
    shutil.copytree(ds.root / "geodesics", root / "geodesics")
    atomic_write_json(root / "manifest.json", manifest)

    r = evaluate(root, "test", map_fn=ground_truth_map, keep_maps=True, progress=False)
    assert np.isnan(r.flip_rate) and r.mean == 0.0
    assert all(res.flipped is None and np.isnan(res.flip_mean_sym_err) for res in r.results)
    path = tmp_path / "m.npz"
    save_maps(r.maps, path)
    out = tmp_path / "rep"
    main(["--maps", str(path), "--data", str(root), "--out", str(out), "--no-progress"])
    assert json.loads((out / "summary.json").read_text())["flip_rate"] is None
    rows = list(csv.DictReader(open(out / "pairs.csv")))
    assert all(r["flipped"] == "" and r["flip_mean_sym_err"] == "" for r in rows)


def test_cli_with_a_checkpoint(ds, tmp_path):
    import torch

    from canon.matching import api
    from canon.config import Config
    from canon.nets.pointnet import PointNetSeg

    torch.manual_seed(0)
    cfg = Config(k=8, width=0.125)
    model = PointNetSeg(k=8, width=0.125)
    ckpt = tmp_path / "model.pt"
    api.save_checkpoint(ckpt, {"config": cfg.to_dict(), "arch": model.arch(),
                               "model": model.state_dict(), "optimizer": None, "step": 0,
                               "best_val": float("nan"), "rng": {}})
    out, maps = tmp_path / "report", tmp_path / "maps.npz"
    assert main(["--checkpoint", str(ckpt), "--data", str(ds.root), "--out", str(out),
                 "--save-maps", str(maps), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["checkpoint_sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert summary["n_pairs"] == 6
    loaded = api.load_model(ckpt)
    errs = []
    with np.load(maps) as z:
        for xn, yn in ds.pairs("test"):     # maps: dense nearest neighbours in the embedding
            x, y = ds.shape(xn), ds.shape(yn)
            px = api.embed(loaded, x.points).astype(np.float64)
            py = api.embed(loaded, y.points).astype(np.float64)
            m = ((px[:, None, :] - py[None, :, :]) ** 2).sum(-1).argmin(1)
            np.testing.assert_array_equal(z[pair_key(xn, yn)], m)
            errs.append(by_hand(ds, x, y, m))
    assert summary["mean"] == pytest.approx(np.concatenate(errs).mean(), rel=1e-6)
    assert rescore_maps(ds, maps, "test", progress=False).mean == pytest.approx(summary["mean"])
    # --points 15: the same model on 15-vertex clouds, scored at the 15 source samples
    low = tmp_path / "low"
    assert main(["--checkpoint", str(ckpt), "--data", str(ds.root), "--out", str(low),
                 "--points", "15", "--perturb-seed", "2", "--no-progress"]) == 0
    s15 = json.loads((low / "summary.json").read_text())
    assert s15["n_points"] == 15 * 6 and s15["sampling_floor_mean_of_pair_means"] > 0
    assert "15 of its vertices (farthest-point sampling, seed 2)" in s15["map"]
    with pytest.raises(SystemExit, match="--points chooses what a model sees"):
        main(["--maps", str(maps), "--data", str(ds.root), "--out", str(low), "--points", "15"])


def test_zoomout_refinement_improves_noisy_maps_and_is_reported(ds, saved, tmp_path):
    report, maps_path = saved
    out = tmp_path / "refined"
    assert main(["--maps", str(maps_path), "--data", str(ds.root), "--out", str(out),
                 "--refine", "zoomout", "--zoomout", "10:30:5", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "ZoomOut" in summary["map"] and summary["n_pairs"] == report.n_pairs
    assert summary["mean"] < report.mean        # a third of each map was sent anywhere
    with pytest.raises(SystemExit, match="K0:K1:STEP"):
        main(["--maps", str(maps_path), "--data", str(ds.root), "--out", str(out),
              "--refine", "zoomout", "--zoomout", "30", "--no-progress"])


def test_pair_matrix_plot_refuses_a_matrix_of_the_wrong_size(tmp_path):
    from canon.pictures import plots

    with pytest.raises(ValueError, match=r"\(3, 3\) for 3 names"):
        plots.plot_pair_matrix(["a", "b", "c"], np.zeros((2, 2)), tmp_path / "m.png")
    assert not (tmp_path / "m.png").exists()
    m = np.array([[np.nan, 1.0], [np.nan, np.nan]])       # one pair evaluated, the rest blank
    png = plots.plot_pair_matrix(["a", "b"], m, tmp_path / "m.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _framed_copy(ds, tmp_path, frame):
    """A copy of the tiny dataset whose manifest records ``frame``."""
    root = tmp_path / "framed"
    shutil.copytree(ds.root, root)
    man = json.loads((root / "manifest.json").read_text())
    man["frame"] = frame
    atomic_write_json(root / "manifest.json", man)
    return root


def _tiny_checkpoint(path, data_frame=None, **cfg_kw):
    import torch

    from canon.matching import api
    from canon.config import Config
    from canon.nets.pointnet import PointNetSeg

    torch.manual_seed(0)
    cfg = Config(k=8, width=0.125, **cfg_kw)
    model = PointNetSeg(k=8, width=0.125)
    extra = {} if data_frame is None else {"data_frame": data_frame}
    api.save_checkpoint(path, {"config": cfg.to_dict(), "arch": model.arch(),
                               "model": model.state_dict(), "optimizer": None, "step": 0,
                               "best_val": float("nan"), "rng": {}, **extra})
    return path


def test_a_dataset_in_another_up_axis_is_refused(ds, tmp_path, capsys):
    """A y-up model on a z-up dataset (manifest 'frame') fails with the reason, unless
    --allow-frame-mismatch, which scores it with a warning; units other than the training
    data's are a warning for a model that keeps units (normalize: center)."""
    from canon.matching.api import load_model
    from canon.evaluation.evaluate import check_frame

    ckpt = _tiny_checkpoint(tmp_path / "m.pt", data_frame={"up": "y", "units": "metres"})
    zup = _framed_copy(ds, tmp_path, {"up": "z", "units": "metres"})
    argv = ["--checkpoint", str(ckpt), "--data", str(zup), "--no-progress", "--max-pairs", "1"]
    with pytest.raises(SystemExit, match="z up .* trained y up"):
        main(argv + ["--out", str(tmp_path / "r1")])
    assert not (tmp_path / "r1").exists()
    assert main(argv + ["--out", str(tmp_path / "r2"), "--allow-frame-mismatch"]) == 0
    assert "warning" in capsys.readouterr().err
    model = load_model(ckpt)
    assert model.data_frame == {"up": "y", "units": "metres"}
    same = PreparedDataset(_framed_copy(ds, tmp_path / "b", {"up": "y", "units": "metres"}))
    assert check_frame(model, same) == []
    other = PreparedDataset(_framed_copy(ds, tmp_path / "c", {"up": "y", "units": "mm"}))
    (w,) = check_frame(model, other)
    assert "in mm" in w and "keeps units" in w
    assert check_frame(model, ds) == []                       # no record: nothing checked
    unit = load_model(_tiny_checkpoint(tmp_path / "u.pt", data_frame={"units": "metres"},
                                       normalize="unit"))
    assert check_frame(unit, other) == []                     # a unit-free model: no warning


def test_farthest_point_sampling_against_a_dense_reference():
    """Each chosen point is the one farthest from those chosen before it, checked on a full
    distance matrix; m >= n keeps every point."""
    from scipy.spatial.distance import cdist

    from canon.geometry import farthest_point_sampling

    p = np.random.default_rng(1).normal(size=(300, 3)) * [3.0, 1.0, 0.5]
    idx = farthest_point_sampling(p, 40, start=17)
    assert idx[0] == 17 and len(set(idx.tolist())) == 40
    D = cdist(p, p)
    for i in range(1, 40):
        d_to_chosen = D[:, idx[:i]].min(axis=1)
        assert d_to_chosen[idx[i]] == pytest.approx(d_to_chosen.max(), rel=1e-12)
    np.testing.assert_array_equal(farthest_point_sampling(p, 500), np.arange(300))


def test_resampled_maps_are_scored_at_the_cloud_against_their_floor(ds):
    """--points: the matcher sees clouds of m vertices; a map that sends each source sample
    to the target sample geodesically nearest its true image scores exactly the sampling
    floor (> 0), at the source samples; with m >= n the cloud is the whole shape, and the
    ground truth read on the clouds' re-indexed samples scores 0."""
    from canon.evaluation.perturb import Resampling

    res = Resampling(12, seed=3)

    def best_on_cloud(cx, cy):
        x, y = ds.shape(cx.name), ds.shape(cy.name)
        ix, iy = res.indices(x), res.indices(y)
        assert cx.n == cy.n == 12 and cx.faces is None
        np.testing.assert_array_equal(cx.points, x.points[ix])
        gt = ground_truth_map(x, y)[ix]
        D = np.asarray(ds.geodesics(y.name))
        return np.argmin(D[iy][:, gt], axis=0)

    r = evaluate(ds, "test", map_fn=best_on_cloud, resample=res, progress=False)
    assert len(r.floor) == r.n_pairs == 6
    for pair, floor, err in zip(r.results, r.floor, r.pair_errors):
        assert pair.n_points == 12 and floor > 0.5
        assert pair.mean == pytest.approx(floor, rel=1e-9)
    assert r.summary()["evaluation_points"].startswith("the source shape's 12 cloud vertices")
    whole = evaluate(ds, "test", map_fn=ground_truth_map, resample=Resampling(10 ** 6),
                     progress=False)
    assert whole.mean == 0.0 and max(whole.floor) == 0.0
    assert whole.results[0].n_points == ds.shape(whole.results[0].source).n


def test_resampled_maps_are_refined_on_the_clouds(ds):
    """--points with --refine: the refinement sees the two clouds the matcher saw (no
    faces, m points), never the original meshes, and its cloud map is the one lifted back
    and scored: a refine that turns every map into the clouds' ground truth scores the
    sampling floor."""
    from canon.evaluation.perturb import Resampling

    res = Resampling(12, seed=3)
    seen = []

    def refine(cx, cy, map_xy):
        seen.append((cx.n, cy.n, cx.faces, cy.faces, len(map_xy)))
        x, y = ds.shape(cx.name), ds.shape(cy.name)
        ix, iy = res.indices(x), res.indices(y)
        D = np.asarray(ds.geodesics(y.name))
        return np.argmin(D[iy][:, ground_truth_map(x, y)[ix]], axis=0)

    r = evaluate(ds, "test", map_fn=lambda cx, cy: np.zeros(cx.n, np.int64), resample=res,
                 refine=refine, progress=False)
    assert seen == [(12, 12, None, None, 12)] * r.n_pairs
    for pair, floor in zip(r.results, r.floor):
        assert pair.mean == pytest.approx(floor, rel=1e-9)


def test_resampled_embedding_sees_the_cloud_and_extends_by_nearest_sample(ds):
    """The embed_fn gets the m-point clouds only; source sample i goes to the nearest target
    sample in the embedding, every other vertex to its nearest source sample's image."""
    from scipy.spatial import cKDTree

    from canon.evaluation.perturb import Resampling

    calls = []

    def embed_fn(points):
        calls.append(len(points))
        return points * [1.0, 2.0, 0.5]

    res = Resampling(20, seed=0)
    r = evaluate(ds, "test", embed_fn, keep_maps=True, progress=False, resample=res)
    assert calls == [20] * len(ds.names("test"))
    for (xn, yn), m in r.maps.items():
        x, y = ds.shape(xn), ds.shape(yn)
        ix, iy = res.indices(x), res.indices(y)
        a, b = x.points[ix] * [1.0, 2.0, 0.5], y.points[iy] * [1.0, 2.0, 0.5]
        on_cloud = iy[np.linalg.norm(a[:, None] - b[None], axis=-1).argmin(axis=1)]
        nearest = cKDTree(x.points[ix]).query(x.points)[1]
        np.testing.assert_array_equal(m, on_cloud[nearest])


# ----------------------------------------------------------------------------- --remesh

@pytest.fixture(scope="module")
def remeshed(ds):
    """A Remeshing of the test shapes (642 -> ~1000 vertices) and each shape's view."""
    from canon.evaluation.perturb import Remeshing

    rm = Remeshing(1000, seed=1)
    return rm, {n: rm.view(ds.shape(n)) for n in ds.names("test")}


def test_remeshed_views_are_new_meshes_and_their_maps_are_composed_back(ds, remeshed):
    """Each view is a new mesh on the shape's surface in a shuffled order; ``near`` is each
    vertex's nearest view vertex (checked on a full distance matrix), ``back`` a corner of
    the original triangle holding each view vertex's closest point."""
    from scipy.spatial.distance import cdist

    from data_tools.remesh import closest_points

    rm, views = remeshed
    for name, v in views.items():
        s = ds.shape(name)
        assert 920 <= v.shape.n <= 1080 and v.shape.faces.max() == v.shape.n - 1
        assert v.shape.sym is None and v.shape.meta["remeshed_from_vertices"] == s.n
        np.testing.assert_array_equal(v.near, cdist(s.points, v.shape.points).argmin(axis=1))
        face, _, dist = closest_points(s.points, s.faces, v.shape.points)
        assert dist.max() < 1e-3 * np.ptp(s.points, axis=0).max()     # on the surface
        assert (s.faces[face] == v.back[:, None]).any(axis=1).all()
        np.testing.assert_array_equal(v.shape.corr, v.near[s.corr])
    assert rm.view(ds.shape(name)).shape.points.tobytes() == v.shape.points.tobytes()


def test_remeshed_truth_scores_the_floor_at_every_sample_its_source_keeps(ds, remeshed):
    """The ground truth on the remeshed views, composed back, scores the pair's floor exactly
    at each reference sample whose source round trip (sample -> nearest view vertex -> back)
    returns to it, most of them; the floor is the round trip of the true image, computed
    here from a dense nearest-vertex search; a deliberately wrong map (view indices read as
    if they matched) scores far higher. Errors stay at the reference samples."""
    from scipy.spatial.distance import cdist

    from canon.evaluation.perturb import Remeshing
    from canon.evaluation.report import EVAL_POINTS

    rm, views = remeshed
    r = evaluate(ds, "test", map_fn=ground_truth_map, remesh=rm, keep_maps=True,
                 progress=False)
    assert len(r.floor) == r.n_pairs == 6 and r.evaluation_points == EVAL_POINTS
    assert r.summary()["floor_definition"].startswith("remeshing floor")
    assert r.meta["view_vertices"]["n_shapes"] == 3
    kept = []
    for res, floor, err in zip(r.results, r.floor, r.pair_errors):
        x, y = ds.shape(res.source), ds.shape(res.target)
        vx, vy = views[x.name], views[y.name]
        np.testing.assert_array_equal(
            r.maps[(x.name, y.name)], vy.back[ground_truth_map(vx.shape, vy.shape)][vx.near])
        src, dst = sample_ground_truth(x, y)
        assert err.size == src.size
        D = np.asarray(ds.geodesics(y.name), dtype=np.float64)
        nearest = cdist(y.points[dst], vy.shape.points).argmin(axis=1)
        floor_i = D[vy.back[nearest], dst] * 100 / np.sqrt(y.area)
        assert floor == pytest.approx(floor_i.mean(), rel=1e-12) and floor > 0
        fixed = vx.back[vx.near[src]] == src
        np.testing.assert_allclose(err[fixed], floor_i[fixed], rtol=1e-12, atol=0)
        kept.append(fixed.mean())
        assert res.mean < 3 * floor + 0.5
    assert min(kept) > 0.6
    wrong = evaluate(ds, "test", map_fn=lambda a, b: np.arange(a.n) % b.n, remesh=rm,
                     progress=False)
    assert wrong.mean > 10 * max(r.floor) and wrong.mean > 5 * r.mean


def test_a_remeshing_that_keeps_the_vertices_has_floor_zero(ds, monkeypatch):
    """A 'remesher' that gives the mesh back unchanged: the view is the shape in another
    vertex order, its floor is 0 and the composed truth scores exactly 0; each shape is
    remeshed once however many pairs it is in."""
    from data_tools import remesh

    from canon.evaluation.perturb import Remeshing

    calls = []

    def same(V, F, target_vertices):
        calls.append(target_vertices)
        return V.copy(), F.copy()

    monkeypatch.setattr(remesh, "isotropic_remesh", same)
    r = evaluate(ds, "test", map_fn=ground_truth_map, remesh=Remeshing(50), progress=False)
    assert calls == [50] * 3
    assert r.mean == 0.0 and max(r.floor) == 0.0 and r.flip_rate == 0.0
    v = Remeshing(50).view(ds.shape("toy_015"))
    s = ds.shape("toy_015")
    np.testing.assert_array_equal(v.shape.points[v.near], s.points)
    np.testing.assert_array_equal(v.back[v.near], np.arange(s.n))
    assert not np.array_equal(v.near, np.arange(s.n))


def test_remeshed_embedding_sees_the_moved_remeshing_only(ds, remeshed):
    """embed_fn gets each remeshed shape once, after the shape's perturbation (the draw of
    its name), and the map is nearest neighbours there, composed back."""
    from canon.evaluation.perturb import Perturbation

    rm, views = remeshed
    perturb = Perturbation("up", (1.6, 1.8), seed=4)
    seen = []

    def embed_fn(points):
        seen.append(np.array(points))
        return points * [1.0, 2.0, 0.5]

    r = evaluate(ds, "test", embed_fn, keep_maps=True, progress=False, remesh=rm,
                 perturb=perturb)
    names = ds.names("test")
    assert [len(p) for p in seen] == [views[n].shape.n for n in names]
    for n, p in zip(names, seen):
        np.testing.assert_array_equal(p, perturb.apply(n, views[n].shape.points))
    assert "random scale in [1.6, 1.8]" in r.map_method
    assert "remeshing at about 1000" in r.map_method
    for (xn, yn), m in r.maps.items():
        vx, vy = views[xn], views[yn]
        a = perturb.apply(xn, vx.shape.points) * [1.0, 2.0, 0.5]
        b = perturb.apply(yn, vy.shape.points) * [1.0, 2.0, 0.5]
        on_view = np.linalg.norm(a[:, None] - b[None], axis=-1).argmin(axis=1)
        np.testing.assert_array_equal(m, vy.back[on_view][vx.near])


def test_cli_remesh_writes_the_floor_and_refuses_a_second_view(ds, tmp_path, capsys):
    from canon.evaluation.evaluate import _partial_argv, build_parser
    from canon.evaluation.perturb import Remeshing, Resampling
    from data_tools.shape import Shape

    ckpt = _tiny_checkpoint(tmp_path / "m.pt")
    out = tmp_path / "remesh"
    argv = ["--checkpoint", str(ckpt), "--data", str(ds.root), "--no-progress"]
    assert main(argv + ["--out", str(out), "--remesh", "1000", "--scale", "1.6:1.8",
                        "--max-pairs", "2"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["n_pairs"] == 2 and s["sampling_floor_mean_of_pair_means"] > 0
    assert s["floor_definition"].startswith("remeshing floor")
    assert "isotropic remeshing at about 1000 vertices" in s["map"]
    assert "random scale in [1.6, 1.8]" in s["map"] and "--remesh 1000" in s["command"]
    assert 920 <= s["view_vertices"]["min"] <= s["view_vertices"]["max"] <= 1080
    assert "floor (mean of pair means)" in capsys.readouterr().out
    for extra, match in [(["--remesh", "1000", "--points", "15"], "one at a time"),
                         (["--remesh", "3"], ">= 4 vertices")]:
        with pytest.raises(SystemExit, match=match):
            main(argv + ["--out", str(tmp_path / "no")] + extra)
    assert not (tmp_path / "no").exists()
    maps = tmp_path / "maps.npz"
    save_maps({p: ground_truth_map(ds.shape(p[0]), ds.shape(p[1])) for p in ds.pairs("test")},
              maps)
    with pytest.raises(SystemExit, match="--remesh chooses what a model sees"):
        main(["--maps", str(maps), "--data", str(ds.root), "--out", str(tmp_path / "no"),
              "--remesh", "1000"])
    args = build_parser().parse_args(argv + ["--remesh", "1000"])
    with pytest.raises(ValueError, match="no --points / --remesh views"):
        _partial_argv(args)
    with pytest.raises(ValueError, match="one at a time"):
        evaluate(ds, "test", map_fn=ground_truth_map, resample=Resampling(10),
                 remesh=Remeshing(100), progress=False)
    cloud = Shape("c", ds.shape("toy_015").points, None, np.zeros(1, np.int64),
                  np.zeros(642, np.int64))
    with pytest.raises(ValueError, match="point cloud"):
        Remeshing(100).view(cloud)


def test_csls_search_reads_the_maps_by_the_dense_definition(ds, tmp_path):
    """evaluate(search="csls") and --search csls: each map is argmin_j 2|a_i - b_j|^2 - r_j
    (r_j: mean squared distance of b_j to its k nearest source embeddings), computed densely
    here; it differs from the nearest-neighbour map, and the report says how it was read."""
    from canon.matching import api

    ckpt = _tiny_checkpoint(tmp_path / "model.pt")
    model = api.load_model(ckpt)
    out = tmp_path / "csls"
    assert main(["--checkpoint", str(ckpt), "--data", str(ds.root), "--out", str(out),
                 "--search", "csls", "--csls-k", "4", "--save-maps", str(tmp_path / "m.npz"),
                 "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "4 nearest Phi_X rows (CSLS" in summary["map"]
    changed = 0
    with np.load(tmp_path / "m.npz") as z:
        for xn, yn in ds.pairs("test"):
            px = api.embed(model, ds.shape(xn).points).astype(np.float64)
            py = api.embed(model, ds.shape(yn).points).astype(np.float64)
            D = ((px[:, None, :] - py[None, :, :]) ** 2).sum(-1)
            r = np.sort(D, axis=0)[:4].mean(axis=0)
            np.testing.assert_array_equal(z[pair_key(xn, yn)], np.argmin(2 * D - r, axis=1))
            changed += int((z[pair_key(xn, yn)] != D.argmin(1)).sum())
    assert changed > 0
    r = evaluate(ds, "test", lambda p: api.embed(model, p), search="csls", csls_k=4,
                 progress=False)
    assert r.mean == pytest.approx(summary["mean"], rel=1e-9)
    with pytest.raises(ValueError, match="needs embed_fn"):
        evaluate(ds, "test", map_fn=ground_truth_map, search="csls", progress=False)
    with pytest.raises(SystemExit, match="--search reads maps from a model"):
        main(["--maps", str(tmp_path / "m.npz"), "--data", str(ds.root), "--out", str(out),
              "--search", "csls"])
    with pytest.raises(SystemExit, match="--csls-k must be >= 1"):
        main(["--checkpoint", str(ckpt), "--data", str(ds.root), "--out", str(out),
              "--search", "csls", "--csls-k", "0"])


def test_csls_search_of_a_scale_from_target_model_and_the_marin_refusal(ds, tmp_path):
    """A ``scale_from: target`` model's maps need both shapes (X at Y's size): matcher_args
    gives shape_matcher with the search, so each map is csls_neighbors of embed_pair. A
    pairwise (Marin) model makes its own maps and refuses another search."""
    from canon.matching import api
    from canon.evaluation.protocol import matcher_args
    from canon.matching.neighbors import csls_neighbors

    model = api.load_model(_tiny_checkpoint(tmp_path / "t.pt", normalize="unit",
                                            scale_from="target"))
    args = matcher_args(model, "csls", 4)
    assert set(args) == {"map_fn", "map_method"} and "CSLS" in args["map_method"]
    for xn, yn in ds.pairs("test")[:2]:
        x, y = ds.shape(xn), ds.shape(yn)
        np.testing.assert_array_equal(args["map_fn"](x, y),
                                      csls_neighbors(*api.embed_pair(model, x.points, y.points), 4))

    class Pairwise:
        pairwise = True

    with pytest.raises(ValueError, match="the Marin baseline makes its own maps"):
        matcher_args(Pairwise(), "csls")


def test_evaluate_refines_with_the_models_own_schedule_unless_told(ds, tmp_path):
    """A checkpoint recording ``zoomout_schedule``: ``--refine zoomout`` uses those sizes (the
    report's map names them), ``--zoomout`` overrides them."""
    import torch

    from canon.matching import api

    path = _tiny_checkpoint(tmp_path / "m.pt")
    ckpt = torch.load(path, weights_only=True)
    api.save_checkpoint(path, {**ckpt, "zoomout_schedule": [10, 30, 10]})
    for extra, want in (([], "k = 10..30 step 10"), (["--zoomout", "12:24:6"], "k = 12..24 step 6")):
        out = tmp_path / f"r{len(extra)}"
        assert main(["--checkpoint", str(path), "--data", str(ds.root), "--out", str(out),
                     "--refine", "zoomout", "--max-pairs", "2", "--no-progress", *extra]) == 0
        assert want in json.loads((out / "summary.json").read_text())["map"]
