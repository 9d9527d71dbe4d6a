"""The partial-view protocol of any prepared dataset (``prepare parts``, ``canon.evaluate``
on its folder): parts are vertex subsets of their wholes with the ground truth restricted,
kept areas in range, seeded, never paired with their own whole; scoring against a direct
computation; the breakdown by kind and kept area; bad input named."""
import json

import numpy as np
import pytest

from canon.evaluation.evaluate import evaluate, main as evaluate_main
from data_tools.cache import PreparedDataset
from data_tools.prepare import main as prepare
from data_tools.shape import ground_truth_map
from fake_maps import noisy_truth

KEEP = (0.6, 0.9)


def _parts(src, out, *extra):
    prepare(["parts", "--from", str(src), "--out", str(out), "--kinds", "cuts,holes",
             "--keep", f"{KEEP[0]}:{KEEP[1]}", "--per-shape", "2", "--no-progress", *extra])
    return PreparedDataset(out)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    out = tmp_path_factory.mktemp("toy")
    prepare(["toy", "--out", str(out), "--count", "6", "--val-count", "2", "--test-count", "3",
             "--geodesics", "graph", "--geodesic-splits", "test", "--no-progress"])
    return PreparedDataset(out)


@pytest.fixture(scope="module")
def parts(toy, tmp_path_factory):
    return _parts(toy.root, tmp_path_factory.mktemp("parts") / "p")


def _record(ds):
    return ds.manifest["params"]["parts"]


def _kept_vertices(part, whole) -> np.ndarray:
    """(n_part,) the whole's vertex at each part vertex, found by exact coordinates (not
    by the generator's own bookkeeping); fails when a part vertex is not a whole vertex."""
    index = {tuple(p): i for i, p in enumerate(whole.points.tolist())}
    kept = np.array([index.get(tuple(p), -1) for p in part.points.tolist()])
    assert (kept >= 0).all(), f"{part.name}: vertices that are not {whole.name}'s"
    return kept


def test_parts_are_vertex_subsets_with_the_ground_truth_restricted(toy, parts):
    rec = _record(parts)
    assert sorted(parts.names("test")) == sorted(rec) and len(rec) == 3 * 2 * 2
    assert parts.names("whole") == toy.names("test")
    for name, r in rec.items():
        part, whole = parts.shape(name), toy.shape(r["whole"])
        kept = _kept_vertices(part, whole)
        assert len(np.unique(kept)) == part.n < whole.n
        for other in toy.names("test"):            # every shape of the source, itself too
            y = toy.shape(other)
            np.testing.assert_array_equal(ground_truth_map(part, y),
                                          ground_truth_map(whole, y)[kept])
        # the symmetry: the whole's, restricted, -1 where the counterpart is cut away
        where = {v: i for i, v in enumerate(kept)}
        want = [where.get(int(whole.sym[v]), -1) for v in kept]
        np.testing.assert_array_equal(part.sym, want)
        assert (part.sym == -1).any() and (part.sym >= 0).any()
        # the faces are whole faces
        whole_faces = {tuple(sorted(f)) for f in whole.faces.tolist()}
        assert all(tuple(sorted(kept[f])) in whole_faces for f in part.faces.tolist())


def test_kept_area_is_in_range_and_recorded(toy, parts):
    for name, r in _record(parts).items():
        frac = parts.shape(name).area / toy.shape(r["whole"]).area
        assert KEEP[0] <= frac <= KEEP[1]
        assert frac == pytest.approx(r["kept_area"], rel=1e-6)
        assert r["kind"] == name.rsplit("_", 1)[1].rstrip("0123456789")


def test_no_part_is_paired_with_its_own_whole(parts):
    rec, wholes = _record(parts), parts.names("whole")
    pairs = parts.pairs("test")
    assert len(pairs) == len(rec) * (len(wholes) - 1)
    for p in rec:
        targets = [y for x, y in pairs if x == p]
        assert sorted(targets) == sorted(w for w in wholes if w != rec[p]["whole"])
    assert parts.pairs("whole") == PreparedDataset(
        parts.manifest["params"]["from"]).pairs("test")     # the same pairs, whole


def test_seeded_determinism(toy, parts, tmp_path):
    again = _parts(toy.root, tmp_path / "again")
    other = _parts(toy.root, tmp_path / "other", "--seed", "1")
    hashes = {n: e["hash"] for n, e in parts.manifest["shapes"].items()}
    assert {n: e["hash"] for n, e in again.manifest["shapes"].items()} == hashes
    assert _record(again) == _record(parts)
    changed = [n for n in _record(parts) if other.manifest["shapes"][n]["hash"] != hashes[n]]
    assert len(changed) == len(_record(parts))


def _direct_errors(parts, toy, part_name, y_name, map_xy):
    """(s',) errors at the part's surviving samples from the stored geodesic matrix of Y,
    found through the whole's samples and the exact-coordinate vertex match."""
    whole = toy.shape(_record(parts)[part_name]["whole"])
    part, y = parts.shape(part_name), toy.shape(y_name)
    kept = _kept_vertices(part, whole)
    pos = {v: i for i, v in enumerate(kept)}
    D = np.load(toy.root / "geodesics" / f"{y_name}.npy").astype(np.float64)
    err = [D[map_xy[pos[v]], y.corr[i]] for i, v in enumerate(whole.corr) if v in pos]
    return np.asarray(err) * 100 / np.sqrt(y.area)


def test_scoring_a_hand_made_pair(toy, parts):
    p = sorted(_record(parts))[0]
    y = next(t for x, t in parts.pairs("test") if x == p)
    exact = evaluate(parts, "test", map_fn=ground_truth_map, pairs=[(p, y)], progress=False)
    assert exact.mean == 0.0 and exact.flip_rate == 0.0
    rng = np.random.default_rng(3)

    def shifted(a, b):
        return (ground_truth_map(a, b) + rng.integers(1, b.n, a.n)) % b.n

    r = evaluate(parts, "test", map_fn=shifted, pairs=[(p, y)], keep_maps=True, progress=False)
    want = _direct_errors(parts, toy, p, y, r.maps[(p, y)])
    assert r.results[0].n_points == want.size == (parts.shape(p).corr >= 0).sum()
    np.testing.assert_allclose(r.pair_errors[0], want, rtol=1e-6)
    assert r.mean == pytest.approx(want.mean()) and r.mean > 10


def test_breakdown_averages_to_the_overall_mean(parts, tmp_path, capsys):
    r = evaluate(parts, "test", map_fn=noisy_truth(0.4), progress=False)
    b = r.breakdown()
    assert set(b) == {"kind", "kept area"} and set(b["kind"]) == {"cuts", "holes"}
    assert set(b["kept area"]) <= {"60-70%", "70-80%", "80-90%"}
    for groups in b.values():
        assert sum(g["n_pairs"] for g in groups.values()) == r.n_pairs
        assert sum(g["n_points"] for g in groups.values()) == r.errors.size
        pooled = sum(g["mean"] * g["n_points"] for g in groups.values()) / r.errors.size
        assert pooled == pytest.approx(r.mean, rel=1e-9)
    cuts = [i for i, res in enumerate(r.results) if _record(parts)[res.source]["kind"] == "cuts"]
    assert b["kind"]["cuts"]["mean"] == pytest.approx(
        np.concatenate([r.pair_errors[i] for i in cuts]).mean())
    assert "kind cuts" in r.table() and "kept area" in r.table()
    assert r.summary()["breakdown"]["kind"]["holes"]["n_pairs"] == r.n_pairs - len(cuts)


def test_bad_input_is_named(toy, tmp_path):
    cases = [(["--from", str(tmp_path / "nowhere")], "nowhere"),
             (["--from", str(toy.root), "--keep", "0:0.5"], "--keep"),
             (["--from", str(toy.root), "--keep", "0.5:1.2"], "--keep"),
             (["--from", str(toy.root), "--kinds", "cuts,slices"], "slices"),
             (["--from", str(toy.root), "--split", "nope"], "nope"),
             (["--from", str(toy.root), "--split", "train,whole"], "give each split once"),
             (["--from", str(toy.root), "--split", "val,val"], "give each split once")]
    for args, word in cases:
        with pytest.raises(SystemExit) as e:
            prepare(["parts", "--out", str(tmp_path / "o"), "--no-progress", *args])
        assert word in str(e.value) and "error" in str(e.value)


def test_cli_scores_a_parts_folder(parts, tmp_path):
    """canon.evaluate on a parts folder: the summary holds the breakdown (saved maps)."""
    from canon.evaluation.protocol import save_maps

    maps = {(x, y): ground_truth_map(parts.shape(x), parts.shape(y))
            for x, y in parts.pairs("test")[:5]}
    save_maps(maps, tmp_path / "m.npz")
    assert evaluate_main(["--maps", str(tmp_path / "m.npz"), "--data", str(parts.root),
                          "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["n_pairs"] == 5 and s["mean"] == 0.0
    assert sum(g["n_pairs"] for g in s["breakdown"]["kind"].values()) == 5


@pytest.fixture(scope="module")
def training_parts(toy, tmp_path_factory):
    """Parts of the toy's train and val splits (training data with its validation split)."""
    return _parts(toy.root, tmp_path_factory.mktemp("train_parts") / "p", "--split",
                  "train,val")


def test_parts_of_several_splits_pair_only_within_their_source_split(toy, training_parts):
    ds, origin = training_parts, training_parts.manifest["params"]["whole_origin"]
    assert sorted(ds.names("whole")) == sorted(toy.names("train") + toy.names("val"))
    assert origin == {**{w: "train" for w in toy.names("train")},
                      **{w: "val" for w in toy.names("val")}}
    rec = _record(ds)
    for split in ("train", "val"):
        assert len(ds.names(split)) == len(toy.names(split)) * 2 * 2
        pairs = ds.pairs(split)
        assert len(pairs) == len(ds.names(split)) * (len(toy.names(split)) - 1)
        for x, y in pairs:
            assert x in ds.names(split) and origin[y] == split and y != rec[x]["whole"]
    want_whole = {(a, b) for s in ("train", "val") for a, b in toy.pairs(s)}
    assert set(ds.pairs("whole")) == want_whole


def test_sampler_draws_parts_to_other_wholes_and_whole_pairs_at_their_rate(training_parts):
    from canon.config import config_from_dict
    from canon.training.data import PairSampler

    ds = training_parts
    rec, origin = _record(ds), ds.manifest["params"]["whole_origin"]
    base = {"n_points": 16, "batch_size": 8, "width": 0.25, "k": 8, "rotation": "none",
            "lam": 1.0, "gam": 1.0}
    drawn = []
    sampler = PairSampler(ds, config_from_dict({**base, "whole_pairs": 0.25}))
    for step in range(60):
        drawn += sampler.batch(step)["names"]
    wholes = [(x, y) for x, y in drawn if x in origin]
    for x, y in drawn:
        assert origin[y] == "train" and x != y
        assert (x in origin and origin[x] == "train") or (
            x in ds.names("train") and y != rec[x]["whole"])
    assert 0.15 < len(wholes) / len(drawn) < 0.35
    only_parts = PairSampler(ds, config_from_dict(base))
    assert set(only_parts.batch(3)["names"]) <= set(ds.pairs("train"))
    with pytest.raises(ValueError, match="needs pairing 'parts'"):
        PairSampler(PreparedDataset(ds.manifest["params"]["from"]),
                    config_from_dict({**base, "whole_pairs": 0.5}))
