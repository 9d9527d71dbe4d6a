"""canon.training.data.PairSampler: training targets checked against an independent dense computation.

The toy shapes store their vertices in orders of their own, so the ground-truth map between
two of them is a permutation that is not the identity: a target built from ``map_yx``
instead of ``map_xy``, or from the wrong shape's symmetry, does not pass.
"""
import numpy as np
import pytest
import torch

from canon.config import config_from_dict
from canon.training.data import PairSampler
from data_tools.cache import PreparedDataset

QUICK = {"n_points": 96, "batch_size": 4, "width": 0.25, "k": 16, "lr": 1e-3,
         "rotation": "none", "log_every": 1, "val_every": 100, "val_pairs": 3}


def dense_correspondence(x, y) -> np.ndarray:
    """(n_x, n_y) 0/1 matrix of the true correspondence, built from the reference samples
    alone: x_i <-> y_j when vertex i's reference sample is the sample that sits at y_j.
    (one-hot(ref_map_x) @ one-hot(corr_y)^T; ground_truth_map is not used)."""
    s = x.corr.shape[0]
    A = np.zeros((x.n, s))
    A[np.arange(x.n), x.ref_map] = 1
    B = np.zeros((y.n, s))
    ok = y.corr >= 0
    B[y.corr[ok], np.flatnonzero(ok)] = 1
    return A @ B.T


def rows_of(sub: np.ndarray, full: np.ndarray) -> np.ndarray:
    """Index in ``full`` of each row of ``sub`` (exact nearest row; asserts it is exact)."""
    d = ((sub[:, None, :] - full[None, :, :]) ** 2).sum(-1)
    idx = d.argmin(1)
    assert np.allclose(d[np.arange(len(sub)), idx], 0, atol=1e-10)
    return idx


@pytest.fixture(scope="module")
def ds(tiny_dataset):
    return PreparedDataset(tiny_dataset)


def test_dense_ground_truth_is_a_non_trivial_permutation(ds):
    """The fixture itself: truth is a permutation, neither the identity nor an involution,
    and it carries X's points onto Y's rest-shape points (same deformation aside)."""
    x, y = ds.shape("toy_000"), ds.shape("toy_001")
    G = dense_correspondence(x, y)
    assert (G.sum(0) == 1).all() and (G.sum(1) == 1).all()
    assert np.trace(G) < 0.05 * x.n                      # not the identity
    assert np.abs(G - G.T).sum() > x.n                   # map_yx is not map_xy


def test_euc_targets_are_the_true_images_on_y(ds):
    cfg = config_from_dict(QUICK)
    sampler = PairSampler(ds, cfg)
    b = sampler.batch(3)
    for i, (xn, yn) in enumerate(b["names"]):
        x, y = ds.shape(xn), ds.shape(yn)
        qx = x.points.astype(np.float64) - x.points.astype(np.float64).mean(0)
        qy = y.points.astype(np.float64) - y.points.astype(np.float64).mean(0)
        idx_x = rows_of(b["p_x"][i].numpy().astype(np.float64), qx)
        rows_of(b["p_y"][i].numpy().astype(np.float64), qy)          # P_Y: points of Y
        expect = dense_correspondence(x, y)[idx_x] @ qy               # P_Y[map_xy_gt[idx_x]]
        np.testing.assert_allclose(b["euc_target"][i].numpy(), expect, atol=1e-5)
        assert b["euc_mask"][i].all()
        # the map read the wrong way round gives other targets, far apart
        wrong = dense_correspondence(y, x)[idx_x] @ qy
        assert np.linalg.norm(wrong - expect, axis=1).mean() > 0.1


def test_lin_targets_are_the_mirror_counterparts(ds):
    """lin_target_x = P_Xf[sym_x[i]], X_f the full cloud mirrored along x through the
    subsample's centroid; sym_x within the subsample agrees with the full symmetry."""
    cfg = config_from_dict(QUICK)
    b = PairSampler(ds, cfg).batch(7)
    for i, (xn, yn) in enumerate(b["names"]):
        for key, name in (("x", xn), ("y", yn)):
            s = ds.shape(name)
            q = s.points.astype(np.float64) - s.points.astype(np.float64).mean(0)
            idx = rows_of(b[f"p_{key}"][i].numpy().astype(np.float64), q)
            c = q[idx].mean(0)
            qf = q - c
            qf[:, 0] *= -1
            S = np.zeros((s.n, s.n))
            S[np.arange(s.n), s.sym] = 1                             # dense symmetry
            np.testing.assert_allclose(b[f"lin_target_{key}"][i].numpy(), (S @ qf)[idx],
                                       atol=1e-5)
            np.testing.assert_allclose(b[f"p_{key}f"][i].numpy(), qf[idx], atol=1e-5)
            sub = b[f"sym_{key}"][i].numpy()
            ok = sub >= 0
            assert ok.sum() >= len(idx) - 1                           # closed subsample
            np.testing.assert_array_equal(idx[sub[ok]], s.sym[idx[ok]])


def test_class_pairing_keeps_pairs_within_a_class(tmp_path):
    """A manifest with pairing 'class' draws pairs of one class only (two classes of two)."""
    import json

    from data_tools.prepare import main

    out = tmp_path / "d"
    main(["toy", "--out", str(out), "--count", "4", "--val-count", "0", "--test-count", "0",
          "--subdivisions", "1", "--no-progress"])
    m = json.loads((out / "manifest.json").read_text())
    m["pairing"] = "class"
    for k, name in enumerate(sorted(m["shapes"])):
        m["shapes"][name]["class"] = "ab"[k // 2]
    (out / "manifest.json").write_text(json.dumps(m))
    ds = PreparedDataset(out)
    assert {ds.shape_class(n) for n in ds.names("train")} == {"a", "b"}
    sampler = PairSampler(ds, config_from_dict({**QUICK, "batch_size": 8}))
    rng = np.random.default_rng(0)
    for _ in range(20):
        for a, c in sampler.draw_pairs(rng):
            assert a != c and ds.shape_class(a) == ds.shape_class(c)


def test_batches_are_a_function_of_seed_and_step(ds):
    cfg = config_from_dict(QUICK)
    a, b = PairSampler(ds, cfg).batch(11), PairSampler(ds, cfg).batch(11)
    assert a["names"] == b["names"] and torch.equal(a["euc_target"], b["euc_target"])
    c = PairSampler(ds, cfg).batch(12)
    assert not torch.equal(a["p_x"], c["p_x"])


def test_train_shapes_keeps_the_first_shapes_of_the_split(ds):
    """``train_shapes`` (the data-size curves): every drawn pair uses only the split's first
    N shapes, all N of them are drawn over enough steps, and asking for more is an error."""
    names = ds.names("train")
    assert len(names) >= 3
    sampler = PairSampler(ds, config_from_dict({**QUICK, "train_shapes": 2}))
    assert sampler.names == names[:2]
    rng = np.random.default_rng(0)
    seen = {n for _ in range(30) for pair in sampler.draw_pairs(rng) for n in pair}
    assert seen == set(names[:2])
    with pytest.raises(ValueError, match=f"train_shapes {len(names) + 1} > the {len(names)}"):
        PairSampler(ds, config_from_dict({**QUICK, "train_shapes": len(names) + 1}))


def test_stretch_aug_scales_each_axis_of_a_shape_by_its_own_bounded_factor(ds):
    """``stretch_aug: a``: the network's cloud is the centred shape times diag(s), each
    s_j in [e^-a, e^a], drawn per shape and per axis (not one scale for all three), and the
    Euclidean targets are Y's stretched points at the true images."""
    a = 0.3
    n = ds.shape("toy_000").n
    cfg = config_from_dict({**QUICK, "n_points": n, "stretch_aug": a})
    b = PairSampler(ds, cfg).batch(5)
    factors = []
    for i, (xn, yn) in enumerate(b["names"]):
        for key, name in (("x", xn), ("y", yn)):
            q = ds.shape(name).points.astype(np.float64)
            q = q - q.mean(0)
            p = b[f"p_{key}"][i].numpy().astype(np.float64)     # every vertex once
            s = p.std(0) / q.std(0)                              # permutation-invariant
            idx = rows_of(p / s, q)                              # the rows are q's, stretched
            assert len(set(idx.tolist())) == n
            factors.append(s)
            if key == "x":
                gt = dense_correspondence(ds.shape(xn), ds.shape(yn))[idx]
        qy = ds.shape(yn).points.astype(np.float64)
        qy = (qy - qy.mean(0)) * factors[-1]
        np.testing.assert_allclose(b["euc_target"][i].numpy(), gt @ qy, atol=1e-4)
    f = np.array(factors)
    assert (f >= np.exp(-a) - 1e-6).all() and (f <= np.exp(a) + 1e-6).all()
    assert np.ptp(f, axis=1).min() > 1e-3                       # anisotropic, every shape
    assert np.ptp(f) > 0.2                                       # and not one draw for all
    with pytest.raises(Exception, match="stretch_aug"):
        config_from_dict({**QUICK, "stretch_aug": -0.1})
