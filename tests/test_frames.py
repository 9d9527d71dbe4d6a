"""Input frames and units: the "unit" normalisation, area sampling, and evaluation's
seeded perturbations (rotation about the up axis / on SO(3), scale)."""
import numpy as np
import pytest
import torch

from canon.training.data import (normalization, normalize_points, symmetric_subsample, vertex_areas,
                        voxel_thinning)
from canon.evaluation.evaluate import evaluate
from canon.evaluation.perturb import Perturbation
from canon.nets.pointnet import PointNetSeg
from data_tools.cache import PreparedDataset
from data_tools.sources.toy import icosphere


def _body(rng, n=4000):
    """An anisotropic cloud shaped like a standing body (tall in y)."""
    return rng.standard_normal((n, 3)) * [0.25, 0.8, 0.15] + [3.0, -1.0, 0.5]


def test_unit_normalisation_removes_units_and_position():
    rng = np.random.default_rng(0)
    p = _body(rng)
    q = normalize_points(p, "unit")
    # closed form on the reference: the voxel thinning's mean and RMS radius
    rep = voxel_thinning(p)
    c = rep.mean(0)
    r = np.sqrt(((rep - c) ** 2).sum(1).mean())
    np.testing.assert_allclose(q, (p - c) / r, rtol=1e-5, atol=1e-5)
    for s in (0.01, 3.7, 250.0):
        np.testing.assert_allclose(normalize_points(p * s + [5, 0, -2], "unit"), q, atol=2e-5)
    # "center" keeps units: scaled input, scaled output
    np.testing.assert_allclose(normalize_points(3 * p, "center"),
                               3 * normalize_points(p, "center"), rtol=1e-5, atol=1e-5)
    # a given scale (scale_from "target") replaces the RMS radius, not the centroid
    np.testing.assert_allclose(normalize_points(p, "unit", radius=2.0, scale=4.0),
                               (p - c) / 4.0 * 2.0, rtol=1e-5, atol=1e-5)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="scale must be a positive finite RMS radius"):
            normalize_points(p, "unit", scale=bad)


def test_unit_normalisation_barely_sees_sampling_density():
    """Sampling the top third 6x more densely moves the plain mean and RMS radius a lot,
    the voxel-thinned ones little."""
    rng = np.random.default_rng(1)
    p = _body(rng)
    top = p[p[:, 1] > p[:, 1].mean() + 0.3]
    dense = np.concatenate([p] + [top + rng.normal(0, 1e-3, top.shape) for _ in range(5)])
    c0, r0 = normalization(p, "unit")
    c1, r1 = normalization(dense, "unit")
    plain_shift = np.linalg.norm(dense.mean(0) - p.mean(0))
    assert np.linalg.norm(c1 - c0) < 0.2 * plain_shift
    plain_r = [np.sqrt(((x - x.mean(0)) ** 2).sum(1).mean()) for x in (p, dense)]
    assert abs(r1 / r0 - 1) < 0.25 * abs(plain_r[1] / plain_r[0] - 1)
    with pytest.raises(ValueError, match="span no volume"):
        normalization(np.ones((5, 3)), "unit")


def test_vertex_areas_sum_to_the_mesh_area_and_drive_the_sampling():
    V, F = icosphere(3)
    a = vertex_areas(V, F)
    tri = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    assert a.sum() == pytest.approx(tri.sum())
    # a weight 20x larger on one half is drawn ~20x as often per point in small subsamples
    n = V.shape[0]
    w = np.where(V[:, 0] > 0, 20.0, 1.0)
    rng = np.random.default_rng(0)
    counts = np.zeros(n)
    for _ in range(300):
        counts[symmetric_subsample(None, 40, rng, n=n, weights=w)] += 1
    ratio = counts[V[:, 0] > 0].mean() / counts[V[:, 0] < 0].mean()
    assert 10 < ratio < 30
    # with a symmetry, subsamples stay closed under it
    sym = np.arange(n)[::-1].copy()
    idx = symmetric_subsample(sym, 100, rng, weights=w)
    assert set(sym[idx]) == set(idx)


def test_perturbation_is_seeded_per_shape_and_rigid():
    rng = np.random.default_rng(2)
    p = _body(rng, 500).astype(np.float32)
    up = Perturbation("up", seed=3)
    q = up.apply("tr_reg_080", p)
    np.testing.assert_array_equal(q, up.apply("tr_reg_080", p))            # reproducible
    assert not np.allclose(q, up.apply("tr_reg_081", p))                   # per shape
    assert not np.allclose(q, Perturbation("up", seed=4).apply("tr_reg_080", p))
    # rigid about the mean, y (up) coordinates unchanged
    np.testing.assert_allclose(q[:, 1], p[:, 1], atol=1e-5)
    d0 = np.linalg.norm(p[:1] - p[1:], axis=1)
    np.testing.assert_allclose(np.linalg.norm(q[:1] - q[1:], axis=1), d0, rtol=1e-5)
    R, s = Perturbation("so3", seed=0).transform("a")
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
    assert np.linalg.det(R) == pytest.approx(1.0) and s == 1.0
    scales = [Perturbation(scale=(0.2, 5.0), seed=0).transform(f"s{i}")[1] for i in range(200)]
    assert 0.2 <= min(scales) < 0.3 and 4 < max(scales) <= 5.0
    with pytest.raises(ValueError, match="rotation"):
        Perturbation("z")
    with pytest.raises(ValueError, match="scale"):
        Perturbation(scale=(2.0, 1.0))


def test_evaluate_rotation_reaches_the_model_and_a_unit_model_ignores_scale(tiny_dataset):
    """A model whose embedding is the raw coordinates is hurt by --rotate; embedding with the
    "unit" normalisation makes --scale change nothing."""
    ds = PreparedDataset(tiny_dataset)
    coords = evaluate(ds, "test", lambda pts: pts, progress=False)
    turned = evaluate(ds, "test", lambda pts: pts, progress=False,
                      perturb=Perturbation("so3", seed=1))
    assert turned.mean > coords.mean + 1.0
    assert "random rotation" in turned.map_method
    unit = evaluate(ds, "test", lambda pts: normalize_points(pts, "unit"), progress=False)
    scaled = evaluate(ds, "test", lambda pts: normalize_points(pts, "unit"), progress=False,
                      perturb=Perturbation(scale=(0.2, 5.0), seed=2))
    assert scaled.mean == pytest.approx(unit.mean, abs=1e-6)
    with pytest.raises(ValueError, match="embed_fn"):
        evaluate(ds, "test", map_fn=lambda x, y: np.zeros(x.n, np.int64), progress=False,
                 perturb=Perturbation("up"))


def test_model_with_unit_normalisation_embeds_any_units_alike(tiny_dataset):
    from canon.matching.api import embed
    from canon.config import Config

    torch.manual_seed(0)
    model = PointNetSeg(k=8, width=0.25)
    model.config = Config(normalize="unit", k=8, width=0.25)
    pts = PreparedDataset(tiny_dataset).shape(PreparedDataset(tiny_dataset).names("test")[0]).points
    np.testing.assert_allclose(embed(model, pts), embed(model, pts * 41.0 - 7.0), atol=1e-4)


def test_unit_radius_sets_the_size_the_network_sees():
    from canon.config import Config
    from canon.training.data import model_input

    rng = np.random.default_rng(3)
    p = _body(rng)
    q = model_input(p * 0.01, Config(normalize="unit", unit_radius=0.37))
    np.testing.assert_allclose(q, 0.37 * normalize_points(p, "unit"), atol=1e-5)
    rep = voxel_thinning(q)
    assert np.sqrt(((rep - rep.mean(0)) ** 2).sum(1).mean()) == pytest.approx(0.37, rel=1e-4)
    np.testing.assert_allclose(model_input(p, Config(normalize="center", unit_radius=5.0)),
                               normalize_points(p, "center"), atol=1e-6)


def test_unit_free_copy_sees_every_input_at_the_training_size(tiny_dataset, tmp_path):
    """canon.units: the copy feeds the original's network a shape in any units centred on its
    voxel centroid and rescaled to the training shapes' mean RMS radius."""
    import dataclasses
    from canon.matching.api import embed, load_model
    from canon.training.loop import main
    from canon.matching.units import training_radius, unit_free

    cfg = tmp_path / "c.yaml"
    cfg.write_text("name: c\nk: 8\nwidth: 0.25\nn_points: 64\nbatch_size: 2\nsteps: 1\n"
                   "rotation: none\nval_pairs: 2\n")
    assert main(["--config", str(cfg), "--data", str(tiny_dataset), "--out", str(tmp_path / "r"),
                 "--no-progress"]) == 0
    r = unit_free(tmp_path / "r" / "last.pt", tiny_dataset, tmp_path / "u.pt")
    ds = PreparedDataset(tiny_dataset)
    radii = [normalization(ds.shape(n).points, "unit")[1] for n in ds.names("train")]
    assert r == pytest.approx(np.mean(radii)) and training_radius(ds)[0] == pytest.approx(r)
    orig, copy = load_model(tmp_path / "r" / "last.pt"), load_model(tmp_path / "u.pt")
    assert copy.config.normalize == "unit" and copy.config.unit_radius == pytest.approx(r)
    p = ds.shape(ds.names("test")[0]).points
    c, rad = normalization(p, "unit")
    orig.config = dataclasses.replace(orig.config, normalize="none")
    want = embed(orig, (p - c) / rad * r)
    for s in (0.2, 1.0, 5.0):
        np.testing.assert_allclose(embed(copy, p * s), want, atol=1e-4)
    with pytest.raises(ValueError, match="only a 'center' model"):
        unit_free(tmp_path / "u.pt", tiny_dataset, tmp_path / "u2.pt")
