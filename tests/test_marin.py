"""The Marin et al. 2020 baseline (canon.baselines.marin): its solves against known answers and dense
NumPy references, its two training stages on the tiny dataset, checkpoints, evaluation."""
import csv
import json

import numpy as np
import pytest
import torch
import yaml

from canon.matching.api import CheckpointError, embed, load_model, read_checkpoint
from canon.config import ConfigError, config_from_dict, load_config
from canon.training.data import PairSampler
from canon.evaluation.evaluate import main as evaluate_main
from canon.baselines.marin import (desc_transform, gt_transform, match, matcher, softmap_sq,
                                   subsample_ground_truth, transfer_loss)
from canon.nets.marin import MarinNet
from canon.baselines.marin import forward_losses as marin_losses
from canon.matching.neighbors import nearest_neighbors
from canon.training.loop import main as train_main
from data_tools.cache import PreparedDataset
from data_tools.shape import ground_truth_map

# Seconds per run on 2 busy cores; the stage runs are long enough for the loss to fall.
QUICK = {"method": "marin", "lam": 0.0, "gam": 0.0, "k": 8, "marin_d": 12, "width": 0.25,
         "n_points": 96, "batch_size": 2, "lr": 1e-3, "rotation": "none", "log_every": 1,
         "val_every": 100, "val_pairs": 2, "ckpt_every": 100}
STEPS = 20


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The path of QUICK as a YAML config (runs pick their --steps / --set)."""
    path = tmp_path_factory.mktemp("marin_cfg") / "marin_quick.yaml"
    path.write_text(yaml.safe_dump({"name": "marin_quick", **QUICK}))
    return str(path)


def losses(run):
    with open(run / "log.csv", newline="") as f:
        return np.array([float(r["loss"]) for r in csv.DictReader(f)])


def linear_pair(rng, n=40, k=5, n_y=None):
    """Φ_X (n, k) and Φ_Y = P Φ_X M: Φ_Y[gt[i]] = Φ_X[i] M for a random permutation gt
    (not the identity) and an invertible M (k, k). Returns (phi_x, phi_y, gt, M), float64."""
    phi_x = rng.normal(size=(n, k))
    M = rng.normal(size=(k, k)) + 3 * np.eye(k)
    gt = rng.permutation(n)
    phi_y = np.empty_like(phi_x)
    phi_y[gt] = phi_x @ M
    return phi_x, phi_y, gt, M


def t(*arrays):
    return [torch.from_numpy(np.asarray(a))[None] for a in arrays]


# ----------------------------------------------------------------------------- the solves

def test_gt_transform_recovers_a_known_linear_map():
    rng = np.random.default_rng(0)
    phi_x, phi_y, gt, M = linear_pair(rng)
    assert not np.array_equal(gt, np.arange(gt.size))
    C = gt_transform(*t(phi_x, phi_y, gt), ridge=0.0)[0].numpy()
    # Φ_X Cᵀ = Φ_Y[gt] = Φ_X M, so C = Mᵀ (the direction the docstrings state)
    np.testing.assert_allclose(C, M.T, atol=1e-9)
    np.testing.assert_allclose(phi_x @ C.T, phi_y[gt], atol=1e-9)
    # rows without ground truth are left out: corrupt their targets, mask them, same C
    bad = rng.choice(gt.size, 8, replace=False)
    gt_bad = gt.copy()
    gt_bad[bad] = -1
    phi_y_bad = phi_y.copy()
    phi_y_bad[gt[bad]] += 5.0
    C_m = gt_transform(*t(phi_x, phi_y_bad, gt_bad, gt_bad >= 0), ridge=0.0)[0].numpy()
    np.testing.assert_allclose(C_m, M.T, atol=1e-9)
    # the default ridge (1e-6, relative) moves it by about that much
    C_r = gt_transform(*t(phi_x, phi_y, gt))[0].numpy()
    np.testing.assert_allclose(C_r, M.T, atol=1e-4)


def test_desc_transform_matches_a_dense_numpy_reference():
    rng = np.random.default_rng(1)
    k, d = 5, 9
    phi_x, phi_y = rng.normal(size=(50, k)), rng.normal(size=(60, k))
    g_x, g_y = rng.normal(size=(50, d)), rng.normal(size=(60, d))
    a_x, a_y = np.linalg.pinv(phi_x) @ g_x, np.linalg.pinv(phi_y) @ g_y
    ref = (a_x @ np.linalg.pinv(a_y)).T        # C_estᵀ A_Y = A_X (least squares)
    got = desc_transform(*t(phi_x, g_x, phi_y, g_y), ridge=0.0)[0].numpy()
    np.testing.assert_allclose(got, ref, atol=1e-9)


def test_preserved_descriptors_give_the_ground_truth_transform():
    """G_X = G_Y[gt] and Φ_Y[gt] = Φ_X M: the descriptors' C_est is C_gt = Mᵀ."""
    rng = np.random.default_rng(2)
    phi_x, phi_y, gt, M = linear_pair(rng, k=4)
    g_y = rng.normal(size=(phi_y.shape[0], 10))
    g_x = g_y[gt]
    C_est = desc_transform(*t(phi_x, g_x, phi_y, g_y), ridge=0.0)[0].numpy()
    C_gt = gt_transform(*t(phi_x, phi_y, gt), ridge=0.0)[0].numpy()
    np.testing.assert_allclose(C_est, M.T, atol=1e-8)
    np.testing.assert_allclose(C_est, C_gt, atol=1e-8)


def test_softmap_sq_is_the_squared_distance_softmax():
    rng = np.random.default_rng(3)
    A, B, F = rng.normal(size=(7, 4)), rng.normal(size=(9, 4)) + 1.0, rng.normal(size=(9, 3))
    D2 = ((A[:, None] - B[None]) ** 2).sum(-1)
    S = np.exp(-D2) / np.exp(-D2).sum(1, keepdims=True)
    np.testing.assert_allclose(softmap_sq(*t(A, B, F))[0].numpy(), S @ F, atol=1e-12)


def test_transfer_loss_is_zero_for_the_true_sharp_map():
    """Φ_Y[gt] = Φ_X M with well-separated rows: S² is (nearly) the true map, loss ~ 0."""
    rng = np.random.default_rng(4)
    phi_x, phi_y, gt, M = linear_pair(rng, n=30, k=30)
    phi_x, phi_y = 20 * phi_x, 20 * phi_y           # sharp
    p_y = rng.normal(size=(30, 3))
    target = p_y[gt]
    phi_x_t, phi_y_t, p_y_t, target_t = t(phi_x, phi_y, p_y, target)
    C = gt_transform(phi_x_t, phi_y_t, torch.from_numpy(gt)[None], ridge=0.0)
    assert float(transfer_loss(phi_x_t, phi_y_t, C, p_y_t, target_t, None)) < 1e-10
    wrong = torch.eye(30, dtype=torch.float64)[None]
    assert float(transfer_loss(phi_x_t, phi_y_t, wrong, p_y_t, target_t, None)) > 0.1


def test_subsample_ground_truth_finds_the_drawn_images(tiny_dataset):
    cfg = config_from_dict({**QUICK, "n_points": 200})
    batch = PairSampler(PreparedDataset(tiny_dataset), cfg).batch(1)
    gt = subsample_ground_truth(batch["euc_target"], batch["p_y"])
    assert gt.shape == batch["p_x"].shape[:2] and gt.dtype == torch.int64
    # where the true image was drawn into Y's subsample, it is found exactly
    d = torch.linalg.norm(batch["euc_target"][:, :, None] - batch["p_y"][:, None], dim=-1)
    exact = d.min(-1).values < 1e-6
    assert exact.any() and (d.argmin(-1)[exact] == gt[exact]).all()


# ----------------------------------------------------------------------------- the model

def test_match_with_descriptors_equal_to_the_basis_is_basis_nearest_neighbours(shape_pair):
    """G = Φ (the descriptor net a copy of the basis net): A_X = A_Y = I, C_est = I, so the
    map is nearest neighbours of Φ_X among Φ_Y; shapes in different vertex orders."""
    x, y = shape_pair
    torch.manual_seed(0)
    model = MarinNet(k=6, d=6, width=0.25)
    model.desc.load_state_dict(model.basis.state_dict())
    model.config = config_from_dict(QUICK)
    map_xy = match(x.points, y.points, model)
    phi_x, _ = model.embed(x.points)
    phi_y, _ = model.embed(y.points)
    assert map_xy.shape == (x.n,) and map_xy.dtype == np.int64
    assert map_xy.min() >= 0 and map_xy.max() < y.n
    assert np.mean(map_xy == nearest_neighbors(phi_x, phi_y)) > 0.99
    with pytest.raises(TypeError, match="canon.baselines.marin.match"):
        embed(model, x.points)


def test_oracle_matcher_uses_the_ground_truth_the_right_way_round(shape_pair):
    """With the oracle C (fitted to the true map) and bases that are linear images of one
    embedding of the rest body's vertices, Φ_S = E[ref_map_S] M_S, every vertex is mapped
    exactly, though X and Y store their vertices in different orders."""
    x, y = shape_pair
    gt = ground_truth_map(x, y)
    assert not np.array_equal(gt, np.arange(x.n))
    rng = np.random.default_rng(5)
    E = rng.normal(size=(x.n, 8))
    phi = {s.points.tobytes(): E[s.ref_map] @ (rng.normal(size=(8, 8)) + 3 * np.eye(8))
           for s in (x, y)}
    model = MarinNet(k=8, d=8, width=0.25, stage="basis")
    model.embed = lambda p: (phi[np.asarray(p).tobytes()],) * 2
    map_xy = matcher(model, oracle=True)(x, y)
    assert np.array_equal(map_xy, gt)


# ----------------------------------------------------------------------------- training

@pytest.fixture(scope="module")
def runs(quick, tiny_dataset, tmp_path_factory):
    """Stage 1 (basis) and stage 2 (desc, --init stage 1) runs of STEPS steps each."""
    tmp = tmp_path_factory.mktemp("marin")
    basis, desc = tmp / "basis", tmp / "desc"
    common = ["--config", quick, "--data", str(tiny_dataset), "--steps", str(STEPS),
              "--no-progress"]
    assert train_main(common + ["--out", str(basis)]) == 0
    assert train_main(common + ["--set", "marin_stage=desc", "--out", str(desc), "--init",
                                str(basis / "last.pt")]) == 0
    return {"cfg": quick, "basis": basis, "desc": desc}


def held_out_loss(model, cfg, data, stage):
    """Mean of a stage's loss over 6 fixed batches the runs never drew (float32)."""
    cfg = config_from_dict({**cfg.to_dict(), "marin_stage": stage, "seed": 123})
    sampler = PairSampler(PreparedDataset(data), cfg)
    model.stage = stage
    with torch.no_grad():
        return np.mean([float(marin_losses(model, sampler.batch(i), cfg, "cpu")["loss"])
                        for i in range(6)])


@pytest.mark.parametrize("stage", ["basis", "desc"])
def test_each_stage_lowers_its_loss(runs, tiny_dataset, stage):
    assert losses(runs[stage]).size == STEPS and np.isfinite(losses(runs[stage])).all()
    cfg = load_config(runs["cfg"])
    if stage == "basis":
        torch.manual_seed(cfg.seed)                 # the run's initial weights
        before = MarinNet.from_config(cfg)
        before.config = cfg
    else:
        before = load_model(runs["basis"] / "last.pt")   # stage 2 starts from it
    after = load_model(runs[stage] / "last.pt")
    l0, l1 = (held_out_loss(m, cfg, tiny_dataset, stage) for m in (before, after))
    assert l1 < 0.7 * l0, (l0, l1)


def test_stage_two_trains_only_the_descriptors(runs):
    w1 = torch.load(runs["basis"] / "last.pt", weights_only=True)["model"]
    w2 = torch.load(runs["desc"] / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(w1[n], w2[n]) for n in w1 if n.startswith("basis."))
    assert not all(torch.equal(w1[n], w2[n]) for n in w1 if n.startswith("desc."))
    # and stage 1 left the descriptor network at its initial weights
    torch.manual_seed(0)
    init = MarinNet(k=QUICK["k"], d=QUICK["marin_d"], width=QUICK["width"]).state_dict()
    assert all(torch.equal(init[n], w1[n]) for n in w1 if n.startswith("desc."))


def test_transfer_desc_loss_is_stage_ones_loss_with_the_estimated_transform(tiny_dataset):
    """marin_desc_loss=transfer: the loss is transfer_loss with C_est from the descriptors
    (checked against the solves done by hand), its gradient reaches the descriptor network
    only, and it differs from the Frobenius loss on the same batch."""
    import dataclasses

    cfg = config_from_dict({"name": "q", **QUICK, "marin_stage": "desc"})
    torch.manual_seed(0)
    net = MarinNet.from_config(cfg).train()
    batch = PairSampler(PreparedDataset(tiny_dataset), cfg).batch(1)
    tr = dataclasses.replace(cfg, marin_desc_loss="transfer")
    out = marin_losses(net, batch, tr, "cpu")
    out["loss"].backward()
    grads = {name: p.grad for name, p in net.named_parameters()}
    assert all(g is None or not g.any() for n, g in grads.items() if n.startswith("basis."))
    assert any(g is not None and g.abs().sum() > 0 for n, g in grads.items() if n.startswith("desc."))
    with torch.no_grad():
        b = batch["p_x"].shape[0]
        phi, g = net(torch.cat([batch["p_x"], batch["p_y"]]))
        (phi_x, phi_y), (g_x, g_y) = phi.float().split(b), g.float().split(b)
        C = desc_transform(phi_x, g_x, phi_y, g_y, cfg.ridge)
        ref = transfer_loss(phi_x, phi_y, C, batch["p_y"], batch["euc_target"], batch["euc_mask"])
        fro = marin_losses(net, batch, cfg, "cpu")["loss"]
    assert torch.isclose(out["loss"].detach(), ref, rtol=1e-5) and out["euc"] == out["loss"]
    assert not torch.isclose(fro, ref)
    with pytest.raises(ConfigError, match="marin_desc_loss"):
        config_from_dict({"name": "q", **QUICK, "marin_desc_loss": "l1"})


def test_checkpoint_round_trip(runs, tiny_dataset):
    path = runs["desc"] / "last.pt"
    ckpt = read_checkpoint(path)
    assert ckpt["arch"] == {"method": "marin", "k": QUICK["k"], "d": QUICK["marin_d"],
                            "width": QUICK["width"], "norm": "layer"}
    assert ckpt["config_obj"].marin_stage == "desc" and ckpt["init"]["step"] == STEPS
    model = load_model(path)
    assert isinstance(model, MarinNet) and model.stage == "desc" and not model.training
    w = torch.load(path, weights_only=True)["model"]
    assert all(torch.equal(w[n], v) for n, v in model.state_dict().items())
    again = load_model(path)
    ds = PreparedDataset(tiny_dataset)
    x, y = (ds.shape(n) for n in ds.pairs("test")[0])
    map_xy = match(x.points, y.points, model)
    assert np.array_equal(map_xy, match(x.points, y.points, again))
    assert map_xy.shape == (x.n,) and 0 <= map_xy.min() and map_xy.max() < y.n
    # canon's torch-free reader refuses it instead of running half of it
    from canon.nets.numpy_forward import NumpyPointNet
    with pytest.raises(CheckpointError, match="unknown architecture"):
        NumpyPointNet(ckpt["arch"], ckpt["model"], path)


def test_evaluate_dispatches_on_the_checkpoint(runs, tiny_dataset, tmp_path):
    path = runs["desc"] / "best.pt"
    out, maps = tmp_path / "report", tmp_path / "maps.npz"
    assert evaluate_main(["--checkpoint", str(path), "--data", str(tiny_dataset), "--out",
                          str(out), "--save-maps", str(maps), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "Marin" in json.dumps(summary)
    model, ds = load_model(path), PreparedDataset(tiny_dataset)
    saved = np.load(maps)
    assert len(saved.files) == len(ds.pairs("test"))
    for xn, yn in ds.pairs("test")[:2]:
        x, y = ds.shape(xn), ds.shape(yn)
        assert np.array_equal(saved[f"{xn}__{yn}"], match(x.points, y.points, model))


def test_resume_is_exact(quick, tiny_dataset, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    data = str(tiny_dataset)
    assert train_main(["--config", quick, "--data", data, "--out", str(a), "--steps", "4",
                       "--no-progress"]) == 0
    assert train_main(["--config", quick, "--data", data, "--out", str(b), "--steps", "2",
                       "--no-progress"]) == 0
    assert train_main(["--data", data, "--out", str(b), "--resume", "--steps", "4",
                       "--no-progress"]) == 0
    wa = torch.load(a / "last.pt", weights_only=True)["model"]
    wb = torch.load(b / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(wa[n], wb[n]) for n in wa)
    assert list(losses(a)) == list(losses(b))


def test_config_guards(quick, tiny_dataset, tmp_path):
    with pytest.raises(ConfigError, match="no symmetry terms"):
        config_from_dict({**QUICK, "lam": 5.0})
    with pytest.raises(ConfigError, match="marin_stage must be one of"):
        config_from_dict({**QUICK, "marin_stage": "both"})
    assert train_main(["--config", quick, "--set", "marin_stage=desc", "--data",
                       str(tiny_dataset), "--out", str(tmp_path / "r"), "--steps", "2",
                       "--no-progress"]) == 2                          # desc needs --init
    preset = load_config("marin_cpu")
    assert (preset.method, preset.marin_stage, preset.k, preset.marin_d, preset.n_points,
            preset.batch_size) == ("marin", "basis", 20, 40, 512, 4)
    with pytest.raises(ValueError, match="must be >= k"):
        MarinNet(k=20, d=10)
