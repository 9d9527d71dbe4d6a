"""Training pairs on a dataset with pairing "target" (SHREC'16: partial -> null of its class).

Runs on the generated SHREC16_partial stand-in of ``test_shrec16.py`` (two classes, cuts and
holes cut from a per-class ellipsoid), prepared with ``--null-symmetry given`` so the symmetry
losses' inputs exist too. No real data.
"""
import json

import numpy as np
import pytest
import torch

from canon.config import config_from_dict
from canon.training.data import PairSampler
from data_tools import prepare
from data_tools.cache import PreparedDataset
from data_tools.shape import ground_truth_map

from test_shrec16 import make_standin

QUICK = {"n_points": 64, "batch_size": 6, "width": 0.25, "k": 8, "lr": 1e-3,
         "rotation": "none", "lam": 1.0, "gam": 0.1}


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    root = tmp_path_factory.mktemp("shrec_pairs") / "SHREC16_partial"
    make_standin(root)
    out = root.parent / "prepared"
    prepare.main(["shrec16", "--root", str(root), "--out", str(out), "--no-progress",
                  "--null-symmetry", "given"])
    return out


def check_partial_to_null(ds, pairs, split="train"):
    """Every pair is (a shape of ``split``, the target shape of its class)."""
    targets = set(ds.names("target"))
    members = set(ds.names(split))
    for x, y in pairs:
        assert x in members, f"{x} is not a {split} shape"
        assert y in targets, f"{x} -> {y}: the target is not a null shape"
        assert ds.shape_class(x) == ds.shape_class(y), f"{x} -> {y}: across classes"


def test_target_pairing_draws_partial_to_null_of_the_same_class(prepared):
    ds = PreparedDataset(prepared)
    assert ds.manifest["pairing"] == "target"
    sampler = PairSampler(ds, config_from_dict(QUICK))
    drawn = []
    for step in range(1, 30):
        b = sampler.batch(step)
        check_partial_to_null(ds, b["names"])
        drawn += b["names"]
        # the targets are those of the true map partial -> null (no cross-sampling error)
        assert b["euc_mask"].any() and b["sym_y"].shape == (6, 64)
    # both classes and both kinds are drawn, and every train pair eventually
    assert {ds.shape_class(x) for x, _ in drawn} == {"cat", "dog"}
    assert {x.split("_")[0] for x, _ in drawn} == {"cuts", "holes"}
    assert set(drawn) == set(ds.pairs("train"))


def test_euc_targets_are_the_null_points_of_the_ground_truth(prepared):
    ds = PreparedDataset(prepared)
    sampler = PairSampler(ds, config_from_dict(QUICK))
    rng = np.random.default_rng(3)
    x, y = ds.shape("cuts_cat_shape_2"), ds.shape("null_cat")
    it = sampler.pair(x, y, rng)
    gt = ground_truth_map(x, y)
    # rotation none, normalize center: network input = points - mean; find rows back
    qx = x.points - x.points.astype(np.float64).mean(0)
    qy = y.points - y.points.astype(np.float64).mean(0)
    rows = np.argmin(np.linalg.norm(it["p_x"][:, None] - qx[None], axis=2), axis=1)
    np.testing.assert_allclose(it["euc_target"], qy[gt[rows]], atol=1e-4)


def test_target_pairs_are_a_function_of_seed_rank_step(prepared):
    ds = PreparedDataset(prepared)
    cfg = config_from_dict(QUICK)
    a, b = PairSampler(ds, cfg).batch(7), PairSampler(ds, cfg).batch(7)
    assert a["names"] == b["names"] and torch.equal(a["p_x"], b["p_x"])
    other_steps = [PairSampler(ds, cfg).batch(s)["names"] for s in (8, 9, 10)]
    assert any(n != a["names"] for n in other_steps)
    r0 = PairSampler(ds, config_from_dict({**QUICK, "batch_size": 6}), rank=0, world=2)
    r1 = PairSampler(ds, config_from_dict({**QUICK, "batch_size": 6}), rank=1, world=2)
    n0 = [r0.batch(s)["names"] for s in range(1, 6)]
    n1 = [r1.batch(s)["names"] for s in range(1, 6)]
    assert all(len(n) == 3 for n in n0) and n0 != n1
    for n in n0 + n1:
        check_partial_to_null(ds, n)


def test_the_check_fails_on_pairs_across_classes(prepared, tmp_path):
    """Control: the same dataset read with pairing "all" (the old behaviour) draws pairs the
    check rejects, so the tests above would fail if the sampler drew across classes."""
    import shutil

    copy = tmp_path / "all"
    shutil.copytree(prepared, copy)
    m = json.loads((copy / "manifest.json").read_text())
    m["pairing"] = "all"
    (copy / "manifest.json").write_text(json.dumps(m))
    ds = PreparedDataset(copy)
    sampler = PairSampler(ds, config_from_dict(QUICK))
    rng = np.random.default_rng(0)
    pairs = [p for _ in range(10) for p in sampler.draw_pairs(rng)]
    with pytest.raises(AssertionError, match="across classes|not a null shape"):
        check_partial_to_null(ds, pairs)
    with pytest.raises(AssertionError, match="across classes"):
        check_partial_to_null(PreparedDataset(prepared),
                              [("cuts_cat_shape_2", "null_dog")])


def test_scale_from_target_keeps_a_partial_shape_at_its_targets_size(prepared):
    """scale_from "target": X is divided by Y's RMS radius, not its own. The same draw under
    "self" and "target" (rotation none, so the same subsample) must differ by exactly the
    ratio of the two shapes' radii, and Y's input must not change."""
    from canon.training.data import rms_radius

    ds = PreparedDataset(prepared)
    x, y = ds.shape("cuts_cat_shape_2"), ds.shape("null_cat")
    ratio = rms_radius(x.points) / rms_radius(y.points)
    assert ratio < 0.95, "the stand-in's cut must be visibly smaller than its null shape"
    out = {}
    for mode in ("self", "target"):
        cfg = config_from_dict({**QUICK, "normalize": "unit", "scale_from": mode})
        out[mode] = PairSampler(ds, cfg).pair(x, y, np.random.default_rng(3))
    a, b = out["self"], out["target"]
    np.testing.assert_allclose(b["p_x"], a["p_x"] * ratio, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b["p_xf"], a["p_xf"] * ratio, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b["lin_target_x"], a["lin_target_x"] * ratio, rtol=1e-5,
                               atol=1e-6)
    for key in ("p_y", "euc_target", "p_yf"):
        np.testing.assert_array_equal(b[key], a[key])


def test_scale_from_target_is_refused_where_it_has_no_meaning(prepared, tmp_path):
    import shutil

    from canon.config import ConfigError

    with pytest.raises(ConfigError, match="scale_from 'target' needs normalize 'unit'"):
        config_from_dict({**QUICK, "normalize": "center", "scale_from": "target"})
    with pytest.raises(ConfigError, match="scale_from must be one of"):
        config_from_dict({**QUICK, "normalize": "unit", "scale_from": "null"})
    copy = tmp_path / "all"
    shutil.copytree(prepared, copy)
    m = json.loads((copy / "manifest.json").read_text())
    m["pairing"] = "all"
    (copy / "manifest.json").write_text(json.dumps(m))
    cfg = config_from_dict({**QUICK, "normalize": "unit", "scale_from": "target"})
    with pytest.raises(ValueError, match="needs pairing 'target'.*'all'"):
        PairSampler(PreparedDataset(copy), cfg)


def test_embed_pair_divides_x_by_ys_radius_in_any_units(prepared):
    """canon.embed_pair for a scale_from "target" model: X's embedding is that of X in Y's
    scale, the same whatever the units of the pair, and not X's embedding at its own size."""
    from canon.matching.api import embed, embed_pair, target_scale
    from canon.config import Config
    from canon.training.data import rms_radius
    from canon.nets.pointnet import PointNetSeg

    ds = PreparedDataset(prepared)
    x, y = ds.shape("cuts_cat_shape_2").points, ds.shape("null_cat").points
    torch.manual_seed(0)
    model = PointNetSeg(k=8, width=0.25)
    model.config = Config(k=8, width=0.25, normalize="unit", scale_from="target")
    assert target_scale(model, y) == pytest.approx(rms_radius(y))
    px, py = embed_pair(model, x, y)
    qx, qy = embed_pair(model, 37.0 * x, 37.0 * y)          # other units
    np.testing.assert_allclose(qx, px, atol=2e-2)
    np.testing.assert_allclose(qy, py, atol=2e-2)
    own = embed(model, x)
    assert np.abs(own - px).max() > 10 * np.abs(qx - px).max()
    np.testing.assert_array_equal(embed(model, x, scale=rms_radius(y)), px)
    model.config = Config(k=8, width=0.25, normalize="unit")          # scale_from "self"
    assert target_scale(model, y) is None
    np.testing.assert_array_equal(embed_pair(model, x, y)[0], embed(model, x))
