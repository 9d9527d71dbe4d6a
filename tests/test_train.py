"""Training, resuming, DDP, configs, checkpoints and the public API on the tiny dataset."""
import csv
import os
import socket

import numpy as np
import pytest
import torch
import yaml

from canon.matching.api import CheckpointError, embed, load_model, match, read_checkpoint
from canon.config import Config, ConfigError, config_from_dict, load_config, presets
from canon.training.data import PairSampler
from canon.nets.pointnet import PointNetSeg
from canon.training.loop import main, train, val_pairs, validation_error
from data_tools.cache import PreparedDataset

# Small enough for a CPU test: every run below takes seconds.
QUICK = {"n_points": 96, "batch_size": 2, "width": 0.25, "k": 16, "lr": 1e-3,
         "rotation": "none", "log_every": 1, "val_every": 100, "val_pairs": 3, "ckpt_every": 2}
# Measured: validation error 7.2 (initial network) -> 6.8, 6.5, 6.2, 6.3, 6.1 every 10 steps.
TINY_RUN = {"k": 50, "n_points": 128, "steps": 50, "val_every": 10, "ckpt_every": 50}


def write_config(tmp_path, name="quick", **kw):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"name": name, **QUICK, **kw}))
    return str(path)


def read_log(run):
    with open(run / "log.csv", newline="") as f:
        return list(csv.DictReader(f))


def weights(path):
    return torch.load(path, weights_only=True)["model"]


# ----------------------------------------------------------------------------- configs

def test_presets_load_and_match_the_paper():
    assert {"paper_full", "partial", "euc", "euc_comm", "cpu_small"} <= set(presets())
    full, part = load_config("paper_full"), load_config("partial")
    assert (full.lam, full.gam, full.n_points, full.batch_size, full.lr, full.k) == \
        (5.0, 5.0, 3000, 20, 1e-4, 50)
    assert (part.lam, part.gam) == (1.0, 0.1)
    assert not load_config("euc").uses_symmetry
    assert (load_config("euc_comm").lam, load_config("euc_comm").gam) == (0.0, 5.0)
    for name in presets():
        assert config_from_dict(load_config(name).to_dict()) == load_config(name)


def test_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(write_config(tmp_path, learning_rate=1e-3))
    with pytest.raises(ConfigError, match="lr must be float"):
        load_config(write_config(tmp_path, lr="fast"))
    with pytest.raises(ConfigError, match="norm must be one of"):
        config_from_dict({"norm": "group"})
    with pytest.raises(ConfigError, match="no preset"):
        load_config("paper_ful")
    with pytest.raises(Exception):
        Config().lr = 1.0                                   # frozen


def test_lr_schedule():
    const = Config(lr=1e-3)
    assert const.lr_at(1) == const.lr_at(10_000) == 1e-3
    cos = Config(lr=1e-3, lr_schedule="cosine", lr_min=1e-5, lr_decay_steps=100)
    assert cos.lr_at(0) == pytest.approx(1e-3)
    assert cos.lr_at(50) == pytest.approx((1e-3 + 1e-5) / 2)
    assert cos.lr_at(100) == pytest.approx(1e-5) and cos.lr_at(5000) == pytest.approx(1e-5)
    rates = [cos.lr_at(t) for t in range(0, 101)]
    assert all(a >= b for a, b in zip(rates, rates[1:]))          # never goes back up
    with pytest.raises(ConfigError, match="lr_decay_steps"):
        Config(lr_schedule="cosine")
    with pytest.raises(ConfigError, match="lr_schedule must be one of"):
        Config(lr_schedule="step")
    with pytest.raises(ConfigError, match="lr_min"):
        Config(lr=1e-3, lr_min=1e-2)
    # a linear warm-up multiplies the schedule's rate by step / N over the first N steps
    warm = Config(lr=1e-3, lr_warmup_steps=10)
    assert [warm.lr_at(t) for t in (1, 5, 10, 11, 10_000)] == pytest.approx(
        [1e-4, 5e-4, 1e-3, 1e-3, 1e-3])
    wcos = Config(lr=1e-3, lr_schedule="cosine", lr_min=1e-5, lr_decay_steps=100,
                  lr_warmup_steps=20)
    assert wcos.lr_at(5) == pytest.approx(cos.lr_at(5) * 5 / 20)
    assert wcos.lr_at(20) == pytest.approx(cos.lr_at(20)) and wcos.lr_at(60) == cos.lr_at(60)
    with pytest.raises(ConfigError, match="lr_warmup_steps"):
        Config(lr_warmup_steps=-1)
    # a checkpoint written before the schedule existed still loads, at a constant rate
    old = Config().to_dict()
    for key in ("lr_schedule", "lr_min", "lr_decay_steps"):
        old.pop(key)
    assert config_from_dict(old).lr_schedule == "constant"


# ----------------------------------------------------------------------------- sampler

def test_sampler_targets_are_exact(tiny_dataset):
    cfg = config_from_dict({**QUICK, "rotation": "up"})
    ds = PreparedDataset(tiny_dataset)
    s = PairSampler(ds, cfg)
    b1, b2 = s.batch(5), s.batch(5)
    assert b1["names"] == b2["names"] and torch.equal(b1["p_x"], b2["p_x"])  # (seed, step)
    assert b1["p_x"].shape == (2, 96, 3) and b1["sym_x"].dtype == torch.int64
    # the toy shapes share a topology: in the subsample, sym within it maps X to X_f's mirror
    for i in range(2):
        sym = b1["sym_x"][i]
        ok = sym >= 0
        assert ok.sum() >= 95
        mirror = b1["p_xf"][i][sym[ok]]
        assert torch.allclose(mirror, b1["lin_target_x"][i][ok])
        # X_f is X reflected through its centroid along x
        c = b1["p_x"][i].mean(0)
        assert torch.allclose(b1["p_xf"][i][:, 0], -(b1["p_x"][i][:, 0] - c[0]), atol=1e-5)
    assert b1["euc_mask"].all()


# ----------------------------------------------------------------------------- training

def test_tiny_run_learns(tiny_dataset, tmp_path):
    """A few dozen steps lower the training loss and the validation error."""
    cfg_path = write_config(tmp_path, **TINY_RUN)
    run = tmp_path / "run"
    ds = PreparedDataset(tiny_dataset)
    torch.manual_seed(0)
    cfg = load_config(cfg_path)
    init = PointNetSeg(k=cfg.k, width=cfg.width, norm=cfg.norm)
    init.config = cfg
    pairs = val_pairs(ds, cfg.val_pairs)
    err0 = validation_error(init, ds, pairs)
    assert main(["--config", cfg_path, "--data", str(tiny_dataset), "--out", str(run),
                 "--no-progress"]) == 0
    rows = read_log(run)
    losses = [float(r["loss"]) for r in rows]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    best = load_model(run / "best.pt")
    err = validation_error(best, ds, pairs)
    assert err < 0.9 * err0, (err0, err)
    assert (run / "last.pt").is_file() and (run / "train.log").is_file()
    assert best.data_frame == {}            # the toy data record no frame


def _edited_copy(dataset, dst, edit):
    """A copy of a prepared folder at ``dst`` whose manifest dict ``edit`` changes in place."""
    import json
    import shutil

    from data_tools.cache import atomic_write_json

    shutil.copytree(dataset, dst)
    man = json.loads((dst / "manifest.json").read_text())
    edit(man)
    atomic_write_json(dst / "manifest.json", man)
    return dst


def test_checkpoints_record_the_training_data_frame(tiny_dataset, tmp_path):
    """The manifest's "frame" (up axis, units) goes into every checkpoint of the run."""
    data = _edited_copy(tiny_dataset, tmp_path / "framed",
                        lambda m: m.update(frame={"up": "y", "units": "metres"}))
    cfg_path = write_config(tmp_path, **{**TINY_RUN, "steps": 2, "val_every": 1})
    assert main(["--config", cfg_path, "--data", str(data), "--out", str(tmp_path / "r"),
                 "--no-progress"]) == 0
    for name in ("last.pt", "best.pt"):
        assert load_model(tmp_path / "r" / name).data_frame == {"up": "y", "units": "metres"}


def test_best_of_says_what_best_val_measures(tiny_dataset, tmp_path):
    """With val pairs, best_val is the lowest logged validation error ("val"); without any
    (a final fit on every shape), it is the lowest logged training loss ("train_loss")."""
    for n_val, kind, column in ((3, "val", "val_err"), (0, "train_loss", "loss")):
        cfg = write_config(tmp_path, **{**TINY_RUN, "steps": 4, "val_every": 1,
                                        "val_pairs": n_val})
        out = tmp_path / f"r{n_val}"
        assert main(["--config", cfg, "--data", str(tiny_dataset), "--out", str(out),
                     "--no-progress"]) == 0
        rows = list(csv.DictReader(open(out / "log.csv")))
        ck = read_checkpoint(out / "last.pt")
        assert ck["best_of"] == kind
        assert ck["best_val"] == pytest.approx(min(float(r[column]) for r in rows), rel=1e-4)
        assert read_checkpoint(out / "best.pt")["best_of"] == kind


def test_resume_onto_data_with_val_starts_best_over(tiny_dataset, tmp_path):
    """A run begun without a val split (best_val: a training loss, ~1.3) and resumed on data
    with one compares val errors only: without the restart no val error (~7) would ever
    beat the loss, and best.pt would never be written again."""
    bare = _edited_copy(tiny_dataset, tmp_path / "no_val", lambda m: m["splits"].pop("val"))
    cfg = write_config(tmp_path, **{**TINY_RUN, "steps": 2, "val_every": 1, "ckpt_every": 1})
    out = tmp_path / "r"
    assert main(["--config", cfg, "--data", str(bare), "--out", str(out), "--no-progress"]) == 0
    first = read_checkpoint(out / "last.pt")
    assert first["best_of"] == "train_loss"
    assert main(["--data", str(tiny_dataset), "--out", str(out), "--resume", "--steps", "4",
                 "--no-progress"]) == 0
    rows = {int(r["step"]): r for r in csv.DictReader(open(out / "log.csv"))}
    val_errs = [float(rows[k]["val_err"]) for k in (3, 4)]
    assert first["best_val"] < min(val_errs)       # the premise: the two scales differ
    for name in ("last.pt", "best.pt"):
        ck = read_checkpoint(out / name)
        assert ck["best_of"] == "val"
        assert ck["best_val"] == pytest.approx(min(val_errs), rel=1e-4)


def straight_and_resumed(cfg, data, tmp_path):
    """Run ``cfg`` (4 steps) once straight through into a/, once as 2 steps + a resume to 4
    into b/; returns (a, b)."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["--config", cfg, "--data", data, "--out", str(a), "--no-progress"]) == 0
    assert main(["--config", cfg, "--data", data, "--out", str(b), "--steps", "2",
                 "--no-progress"]) == 0
    assert main(["--data", data, "--out", str(b), "--resume", "--steps", "4",
                 "--no-progress"]) == 0
    return a, b


def test_resume_is_exact(tiny_dataset, tmp_path):
    cfg = write_config(tmp_path, steps=4)
    a, b = straight_and_resumed(cfg, str(tiny_dataset), tmp_path)
    wa, wb = weights(a / "last.pt"), weights(b / "last.pt")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    oa = torch.load(a / "last.pt", weights_only=True)["optimizer"]["state"]
    ob = torch.load(b / "last.pt", weights_only=True)["optimizer"]["state"]
    assert all(torch.equal(oa[i]["exp_avg_sq"], ob[i]["exp_avg_sq"]) for i in oa)
    assert [int(r["step"]) for r in read_log(b)] == [1, 2, 3, 4]
    assert [r["loss"] for r in read_log(a)] == [r["loss"] for r in read_log(b)]


def test_cosine_run_logs_its_rate_and_resumes_exactly(tiny_dataset, tmp_path):
    cfg = write_config(tmp_path, steps=4, lr_schedule="cosine", lr_min=1e-5, lr_decay_steps=4)
    a, b = straight_and_resumed(cfg, str(tiny_dataset), tmp_path)
    wa, wb = weights(a / "last.pt"), weights(b / "last.pt")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    rates = [float(r["lr"]) for r in read_log(a)]
    c = load_config(cfg)
    assert rates == pytest.approx([c.lr_at(t) for t in (1, 2, 3, 4)], rel=1e-3)
    assert rates[-1] == pytest.approx(1e-5)


def test_snapshots_hold_the_weights_of_their_step(tiny_dataset, tmp_path):
    data = str(tiny_dataset)
    short = write_config(tmp_path, name="short", steps=2, ckpt_every=100)
    snaps = write_config(tmp_path, name="snaps", steps=4, ckpt_every=100, snapshot_every=2)
    assert main(["--config", short, "--data", data, "--out", str(tmp_path / "a"),
                 "--no-progress"]) == 0
    assert main(["--config", snaps, "--data", data, "--out", str(tmp_path / "b"),
                 "--no-progress"]) == 0
    b = tmp_path / "b"
    assert sorted(p.name for p in b.glob("step*.pt")) == ["step2.pt", "step4.pt"]
    assert read_checkpoint(b / "step2.pt")["step"] == 2
    w2, wa, w4, wl = (weights(b / "step2.pt"), weights(tmp_path / "a" / "last.pt"),
                      weights(b / "step4.pt"), weights(b / "last.pt"))
    assert all(torch.equal(w2[k], wa[k]) for k in w2)      # the same run, stopped at step 2
    assert all(torch.equal(w4[k], wl[k]) for k in w4)
    assert not all(torch.equal(w2[k], w4[k]) for k in w2)
    with pytest.raises(ConfigError, match="snapshot_every"):
        config_from_dict({"name": "bad", "snapshot_every": -1})


def test_init_starts_a_new_run_from_weights(tiny_dataset, tmp_path):
    cfg = write_config(tmp_path, steps=2)
    data = str(tiny_dataset)
    src, ft = tmp_path / "src", tmp_path / "ft"
    assert main(["--config", cfg, "--data", data, "--out", str(src), "--no-progress"]) == 0
    # the fine-tune at lr -> 0 (1e-12 stays a valid config) must start from src's weights
    frozen = write_config(tmp_path, name="frozen", steps=2, lr=1e-12)
    assert main(["--config", frozen, "--data", data, "--out", str(ft), "--init",
                 str(src / "last.pt"), "--no-progress"]) == 0
    w0, w1 = weights(src / "last.pt"), weights(ft / "last.pt")
    assert all(torch.allclose(w0[k].float(), w1[k].float(), atol=1e-6) for k in w0)
    ck = read_checkpoint(ft / "last.pt")
    assert ck["step"] == 2 and ck["init"] == {"path": str(src / "last.pt"), "step": 2,
                                              "config_name": "quick"}
    # provenance survives a resume; another architecture is refused, naming the file
    assert main(["--data", data, "--out", str(ft), "--resume", "--steps", "3",
                 "--no-progress"]) == 0
    assert read_checkpoint(ft / "last.pt")["init"]["step"] == 2
    odd = write_config(tmp_path, name="odd", steps=1, width=0.6)  # 2.4x: not a widening
    assert main(["--config", odd, "--data", data, "--out", str(tmp_path / "w"), "--init",
                 str(src / "last.pt"), "--no-progress"]) == 2
    with pytest.raises(CheckpointError, match="same architecture"):
        train(odd, data, tmp_path / "w2", init=src / "last.pt", progress=False)
    untiled = write_config(tmp_path, name="untiled", steps=1, width=0.3)
    src3 = tmp_path / "src3"          # 0.15 -> 0.3 is x2, but 64 channels round to 10 and 19
    assert main(["--config", write_config(tmp_path, name="narrow", steps=1, width=0.15),
                 "--data", data, "--out", str(src3), "--no-progress"]) == 0
    with pytest.raises(CheckpointError, match="src3.*does not tile"):
        train(untiled, data, tmp_path / "w4", init=src3 / "last.pt", progress=False)
    other_k = write_config(tmp_path, name="other_k", steps=1, k=8)
    with pytest.raises(CheckpointError, match="same architecture"):
        train(other_k, data, tmp_path / "w3", init=src / "last.pt", progress=False)


def test_init_widens_a_narrower_checkpoint(tiny_dataset, tmp_path):
    """--init from a model half as wide: the new run starts from the same function."""
    from canon.matching.api import embed, load_model

    data = str(tiny_dataset)
    src = tmp_path / "src"
    assert main(["--config", write_config(tmp_path, steps=2), "--data", data, "--out",
                 str(src), "--no-progress"]) == 0
    wide = write_config(tmp_path, name="wide", steps=1, width=0.5, lr=1e-12,
                        precision="float32")
    assert main(["--config", wide, "--data", data, "--out", str(tmp_path / "w"), "--init",
                 str(src / "last.pt"), "--no-progress"]) == 0
    ck = read_checkpoint(tmp_path / "w" / "last.pt")
    assert ck["arch"]["width"] == 0.5 and ck["init"]["widened_from"] == 0.25
    pts = np.random.default_rng(3).normal(size=(200, 3)).astype(np.float32)
    narrow, widened = load_model(src / "last.pt"), load_model(tmp_path / "w" / "last.pt")
    np.testing.assert_allclose(embed(widened, pts), embed(narrow, pts), atol=1e-4, rtol=1e-4)


def test_run_folder_guards(tiny_dataset, tmp_path):
    cfg = write_config(tmp_path, steps=1)
    run, data = str(tmp_path / "r"), str(tiny_dataset)
    assert main(["--config", cfg, "--data", data, "--out", run, "--no-progress"]) == 0
    assert main(["--config", cfg, "--data", data, "--out", run, "--no-progress"]) == 2
    other = write_config(tmp_path, name="other", lr=0.5, steps=1)
    assert main(["--config", other, "--data", data, "--out", run, "--resume"]) == 2
    assert main(["--config", "no_such_preset", "--data", data, "--out", str(tmp_path / "s")]) == 2
    assert main(["--data", data, "--out", run, "--resume", "--seed", "7"]) == 2
    seeded = str(tmp_path / "seeded")
    assert main(["--config", cfg, "--data", data, "--out", seeded, "--seed", "7",
                 "--no-progress"]) == 0
    assert read_checkpoint(os.path.join(seeded, "last.pt"))["config"]["seed"] == 7


def _ddp_worker(rank, world, port, cfg, data, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    try:
        model = train(cfg, data, out, device="cpu", progress=False)
        torch.save(model.state_dict(), os.path.join(out, f"rank{rank}.pt"))
    finally:
        torch.distributed.destroy_process_group()


def test_ddp_ranks_stay_in_sync(tiny_dataset, tmp_path):
    """Two gloo ranks, each drawing its own pairs, end with identical weights."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = write_config(tmp_path, steps=2, n_points=64)
    out = tmp_path / "ddp"
    out.mkdir()
    torch.multiprocessing.spawn(_ddp_worker, args=(2, port, cfg, str(tiny_dataset), str(out)),
                                nprocs=2, join=True)
    w0, w1 = (torch.load(out / f"rank{r}.pt", weights_only=True) for r in range(2))
    assert all(torch.equal(w0[k], w1[k]) for k in w0)
    assert all(torch.equal(w0[k], v) for k, v in weights(out / "last.pt").items())
    init = PointNetSeg(k=16, width=0.25)
    assert not torch.equal(init.state_dict()["out.weight"], w0["out.weight"])
    # the ranks drew different pairs
    ds = PreparedDataset(tiny_dataset)
    c = load_config(cfg)
    assert PairSampler(ds, c, 0, 2).batch(1)["names"] != PairSampler(ds, c, 1, 2).batch(1)["names"]


# ----------------------------------------------------------------------------- checkpoints, API

@pytest.fixture(scope="module")
def checkpoint(tiny_dataset, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ckpt")
    cfg = write_config(tmp, steps=1)
    assert main(["--config", cfg, "--data", str(tiny_dataset), "--out", str(tmp / "run"),
                 "--no-progress"]) == 0
    return tmp / "run" / "last.pt"


def test_checkpoint_errors_name_the_file(checkpoint, tmp_path):
    good = checkpoint.read_bytes()
    cases = {}
    cases["truncated.pt"] = good[: len(good) // 2]
    cases["garbage.pt"] = b"not a checkpoint at all" * 10
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    torch.save(PointNetSeg(k=16, width=0.25).state_dict(), tmp_path / "bare.pt")
    ckpt = torch.load(checkpoint, weights_only=True)
    torch.save({**ckpt, "arch": {"k": 16, "width": 0.5, "norm": "none"}}, tmp_path / "arch.pt")
    torch.save({**ckpt, "arch": {"k": 16, "depth": 3}}, tmp_path / "unknown.pt")
    expect = {"truncated.pt": "corrupt or truncated", "garbage.pt": "corrupt or truncated",
              "bare.pt": "not a canon checkpoint", "arch.pt": "different architecture",
              "unknown.pt": "unknown architecture", "missing.pt": "no such checkpoint"}
    for name, msg in expect.items():
        with pytest.raises(CheckpointError, match=msg) as e:
            load_model(tmp_path / name)
        assert name in str(e.value)


def test_checkpoint_loads_weights_only(checkpoint):
    ckpt = read_checkpoint(checkpoint)
    assert ckpt["step"] == 1 and ckpt["config"]["k"] == 16
    model = load_model(checkpoint)
    assert not model.training and model.config.normalize == "center"


def test_embed_and_match(checkpoint, tiny_dataset):
    model = load_model(checkpoint)
    ds = PreparedDataset(tiny_dataset)
    x, y = (ds.shape(n) for n in ds.names("test")[:2])
    phi = embed(model, x.points)
    assert phi.shape == (x.n, 16) and phi.dtype == np.float32
    # centring: translating the input does not change the embedding
    assert np.allclose(embed(model, x.points + [3.0, -1.0, 2.0]), phi, atol=1e-4)
    assert np.allclose(embed(model, torch.from_numpy(x.points)), phi)
    map_xy = match(x.points, y.points, model)
    assert map_xy.shape == (x.n,) and map_xy.dtype == np.int64
    d = np.linalg.norm(phi[:, None] - embed(model, y.points)[None], axis=-1)
    assert np.array_equal(map_xy, d.argmin(1))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        embed(model, x.points[:, :2])


def test_validation_falls_back_to_euclidean_with_a_warning(checkpoint, tiny_dataset, caplog):
    model = load_model(checkpoint)
    ds = PreparedDataset(tiny_dataset)
    train_pairs = ds.pairs("train")[:2]                     # train shapes have no geodesics
    assert not ds.has_geodesics(train_pairs[0][1])
    with caplog.at_level("WARNING", logger="canon.train"):
        err = validation_error(model, ds, train_pairs)
    assert np.isfinite(err) and "EUCLIDEAN" in caplog.text
    assert np.isfinite(validation_error(model, ds, val_pairs(ds, 2)))


def test_config_overrides():
    from canon.config import ConfigError, apply_overrides, load_config

    cfg = apply_overrides(load_config("cpu_small"), ["lam=0", "gam=0.5", "name=abl"])
    assert (cfg.lam, cfg.gam, cfg.name) == (0.0, 0.5, "abl")
    # exponents without a dot are strings to YAML 1.1; a number field takes them as numbers
    cfg = apply_overrides(cfg, ["lr_min=1e-5", "steps=2e3", "name=1e3"])
    assert (cfg.lr_min, cfg.steps, cfg.name) == (1e-5, 2000, "1e3")
    with pytest.raises(ConfigError, match="steps must be int"):
        apply_overrides(cfg, ["steps=1.5e0"])
    with pytest.raises(ConfigError, match="unknown key"):
        apply_overrides(cfg, ["lamda=1"])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        apply_overrides(cfg, ["lam"])


def test_weight_averaging_validates_saves_and_resumes_the_average(tiny_dataset, tmp_path):
    """ema_decay > 0: "model" is the running average of the training weights ("train_model"),
    validation scores it, and a resumed run continues both bit for bit."""
    decay = 0.5
    cfg = write_config(tmp_path, steps=4, ema_decay=decay, snapshot_every=1)
    a, b = straight_and_resumed(cfg, str(tiny_dataset), tmp_path)
    ca, cb = read_checkpoint(a / "last.pt"), read_checkpoint(b / "last.pt")
    for key in ("model", "train_model"):
        assert all(torch.equal(ca[key][k], cb[key][k]) for k in ca[key])
    assert any(not torch.equal(ca["model"][k], ca["train_model"][k]) for k in ca["model"])
    # the average by hand: from the initial weights, over the 4 steps' training weights, as
    # the straight run's snapshot of each step holds them ("train_model" of stepN.pt; a
    # snapshot holds the weights of its step: test_snapshots_hold_the_weights_of_their_step)
    steps = [read_checkpoint(a / f"step{n}.pt")["train_model"] for n in (1, 2, 3, 4)]
    assert all(torch.equal(steps[-1][k], ca["train_model"][k]) for k in ca["train_model"])
    c = load_config(cfg)
    torch.manual_seed(c.seed)
    avg = PointNetSeg(k=c.k, width=c.width, norm=c.norm).state_dict()
    for w in steps:
        avg = {k: decay * avg[k] + (1 - decay) * w[k] for k in avg}
    assert all(torch.allclose(avg[k], ca["model"][k], atol=1e-6) for k in avg)
    # best.pt holds the average that scored best; evaluation loads it like any checkpoint
    assert isinstance(load_model(a / "best.pt"), PointNetSeg)
    with pytest.raises(ConfigError, match="ema_decay"):
        load_config(write_config(tmp_path, name="bad", ema_decay=1.0))


# ----------------------------------------------------------------------------- speed options

def test_bfloat16_step_matches_float32(tiny_dataset, tmp_path):
    """One step's loss and gradients under bfloat16 autocast agree with float32 within the
    format's precision (8 bits of mantissa: ~1 % on the loss, ~5 % on the gradient as a
    whole), and the losses themselves stay float32."""
    from canon.training.steps import forward_losses

    cfg = load_config(write_config(tmp_path, n_points=128, k=16))
    batch = PairSampler(PreparedDataset(tiny_dataset), cfg).batch(1)
    grads, losses = {}, {}
    for dtype in (torch.float32, torch.bfloat16):
        torch.manual_seed(0)
        model = PointNetSeg(k=cfg.k, width=cfg.width, norm=cfg.norm)
        terms = forward_losses(model, batch, cfg, "cpu", dtype)
        assert terms["loss"].dtype == torch.float32
        terms["loss"].backward()
        losses[dtype] = float(terms["loss"].detach())
        grads[dtype] = torch.cat([p.grad.reshape(-1) for p in model.parameters()])
    assert abs(losses[torch.bfloat16] - losses[torch.float32]) < 0.01 * losses[torch.float32]
    g32, g16 = grads[torch.float32], grads[torch.bfloat16]
    assert torch.linalg.norm(g16 - g32) < 0.05 * torch.linalg.norm(g32)
    cos = torch.dot(g16, g32) / (torch.linalg.norm(g16) * torch.linalg.norm(g32))
    assert cos > 0.995


def test_grad_clip_rescales_the_step_gradient_to_the_set_norm(tiny_dataset, tmp_path):
    """With grad_clip c below the gradient's global norm g, the step's gradients are the
    unclipped ones times c / g (same direction, norm c); with c above g they are untouched."""
    from canon.training.steps import train_step

    base = load_config(write_config(tmp_path, n_points=128, k=16))
    batch = PairSampler(PreparedDataset(tiny_dataset), base).batch(1)

    def step_grads(clip):
        cfg = config_from_dict({**base.to_dict(), "grad_clip": clip})
        torch.manual_seed(0)
        model = PointNetSeg(k=cfg.k, width=cfg.width, norm=cfg.norm)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        train_step(model, opt, batch, cfg, "cpu", torch.float32, cfg.lr)
        return torch.cat([p.grad.reshape(-1) for p in model.parameters()])

    free = step_grads(0.0)
    g = float(torch.linalg.norm(free))
    clipped = step_grads(g / 4)
    assert float(torch.linalg.norm(clipped)) == pytest.approx(g / 4, rel=1e-4)
    assert torch.allclose(clipped, free / 4, rtol=1e-4, atol=1e-9)
    assert torch.equal(step_grads(10 * g), free)


def test_precision_auto_follows_the_cpu(monkeypatch):
    import canon.training.steps as tr

    cpu = torch.device("cpu")
    assert tr.resolve_precision("float32", cpu) == torch.float32
    assert tr.resolve_precision("bfloat16", cpu) == torch.bfloat16
    monkeypatch.setattr(tr, "cpu_has_native_bf16", lambda: False)
    assert tr.resolve_precision("auto", cpu) == torch.float32
    monkeypatch.setattr(tr, "cpu_has_native_bf16", lambda: True)
    assert tr.resolve_precision("auto", cpu) == torch.bfloat16
    with pytest.raises(ConfigError, match="precision"):
        config_from_dict({"precision": "half"})


def test_prefetcher_hands_out_exactly_the_serial_batches(tiny_dataset, tmp_path):
    """The background thread builds, in order, the very batches sampler.batch(step) builds."""
    from canon.training.steps import BatchPrefetcher

    cfg = load_config(write_config(tmp_path, n_points=64))
    sampler = PairSampler(PreparedDataset(tiny_dataset), cfg)
    with BatchPrefetcher(sampler, 3, 9, depth=3) as pre:
        got = [pre.get(step) for step in range(3, 10)]
    for step, batch in zip(range(3, 10), got):
        ref = sampler.batch(step)
        assert batch["names"] == ref["names"]
        assert all(torch.equal(batch[k], ref[k]) for k in ref if k != "names")
    assert got[0]["names"] != got[1]["names"] or not torch.equal(got[0]["p_x"], got[1]["p_x"])
    with BatchPrefetcher(sampler, 1, 5, depth=2) as pre:
        pre.get(1)
        with pytest.raises(RuntimeError, match="out of order"):
            pre.get(3)


def test_prefetcher_raises_the_samplers_error_in_the_training_thread(tiny_dataset, tmp_path):
    from canon.training.steps import BatchPrefetcher

    cfg = load_config(write_config(tmp_path, n_points=64))
    sampler = PairSampler(PreparedDataset(tiny_dataset), cfg)

    def broken(step):
        if step == 2:
            raise ValueError("shape foo: truncated")
        return {"step": step}

    sampler.batch = broken
    with BatchPrefetcher(sampler, 1, 4, depth=2) as pre:
        assert pre.get(1) == {"step": 1}
        with pytest.raises(ValueError, match="truncated"):
            pre.get(2)


def test_run_without_prefetch_is_the_same_run(tiny_dataset, tmp_path):
    """prefetch changes no number: the same config with prefetch 0 and 3 gives equal weights."""
    runs = []
    for depth in (0, 3):
        cfg = write_config(tmp_path, name=f"p{depth}", steps=3, prefetch=depth)
        out = tmp_path / f"run{depth}"
        assert main(["--config", cfg, "--data", str(tiny_dataset), "--out", str(out),
                     "--no-progress"]) == 0
        runs.append(weights(out / "last.pt"))
    assert all(torch.equal(runs[0][k], runs[1][k]) for k in runs[0])


def test_sigterm_stops_after_the_step_saves_last_and_resumes_exactly(tiny_dataset, tmp_path,
                                                                      monkeypatch):
    """A SIGTERM during step 3 ends the run after that step with last.pt at step 3; resumed to
    6 steps it ends with the weights of a straight 6-step run."""
    import signal

    import canon.training.loop as tr

    cfg = write_config(tmp_path, steps=6, ckpt_every=100)
    straight = tmp_path / "straight"
    assert main(["--config", cfg, "--data", str(tiny_dataset), "--out", str(straight),
                 "--no-progress"]) == 0
    real, calls = tr.train_step, {"n": 0}

    def step(*args, **kw):
        out = real(*args, **kw)
        calls["n"] += 1
        if calls["n"] == 3:
            os.kill(os.getpid(), signal.SIGTERM)
        return out

    monkeypatch.setattr(tr, "train_step", step)
    run = tmp_path / "stopped"
    assert main(["--config", cfg, "--data", str(tiny_dataset), "--out", str(run),
                 "--no-progress"]) == 0
    assert torch.load(run / "last.pt", weights_only=True)["step"] == 3
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL    # handler removed
    monkeypatch.setattr(tr, "train_step", real)
    assert main(["--data", str(tiny_dataset), "--out", str(run), "--resume",
                 "--no-progress"]) == 0
    wa, wb = weights(straight / "last.pt"), weights(run / "last.pt")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
