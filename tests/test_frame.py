"""The learned canonical frame (canon.nets.frame, canon.training.frame): turns, the view-averaged angle, bundling."""
import math

import numpy as np
import pytest
import torch
from torch import nn

from canon.geometry import turn
from canon.nets.frame import FrameNet, canonicalize, facing_angle, load_frame, save_frame
from canon.training.frame import angle_loss, attach, train_frame


def _body_with_nose(rng, n=600):
    """A cloud that faces +z: an elongated body plus a 'nose' cluster in front of it."""
    body = np.clip(rng.standard_normal((n, 3)), -3, 3) * [0.25, 0.9, 0.15]
    nose = rng.standard_normal((60, 3)) * 0.03 + [0.0, 0.6, 1.4]
    return np.concatenate([body, nose])


class NoseFrame(nn.Module):
    """An exact, rotation-equivariant 'frame network': the horizontal direction of the
    point farthest from the vertical axis through the origin (the nose)."""

    up_axis = 1

    def __init__(self):
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(1))

    def forward(self, points):
        r = points[..., 0] ** 2 + points[..., 2] ** 2
        i = r.argmax(dim=1)
        tip = points[torch.arange(points.shape[0]), i]
        return torch.stack([tip[:, 0], tip[:, 2]], dim=1)


def test_turn_is_a_rotation_about_up_that_maps_plus_z_to_the_angle():
    p = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 0.0]])
    t = 0.7
    q = turn(p, t)
    np.testing.assert_allclose(q[0], [math.sin(t), 0.0, math.cos(t)], atol=1e-6)
    assert q[1, 1] == pytest.approx(2.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), np.linalg.norm(p, axis=1), rtol=1e-6)
    np.testing.assert_allclose(turn(q, -t), p, atol=1e-6)
    c = np.array([5.0, 0.0, -3.0])
    np.testing.assert_allclose(turn(p + c, t, center=c) - c, q, atol=1e-5)


def test_facing_angle_and_canonicalize_with_an_exact_frame():
    rng = np.random.default_rng(0)
    p = _body_with_nose(rng)
    frame = NoseFrame()
    assert facing_angle(frame, p) == pytest.approx(0.0, abs=0.05)
    for t in (-2.5, -0.4, 1.3, 3.0):
        q = turn(p, t) * 17.0                       # any units
        got = facing_angle(frame, q)
        assert math.cos(got - t) > math.cos(0.05)
        c = canonicalize(frame, q)
        # back in the canonical frame: same points up to the (centroid-preserving) turn
        np.testing.assert_allclose(c - c.mean(0), (p - p.mean(0)) * 17.0, atol=0.05 * 17)


def test_frame_training_resumes_exactly(tiny_dataset, tmp_path):
    """10 + 10 steps resumed equal 20 straight (weights), since batches and the rate depend on
    (seed, step) alone; the best validated network is kept beside the run."""
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    kw = dict(batch=16, n_points=64, pool_size=6, pool_points=128, progress=False,
              log_every=5, decay_steps=20)
    train_frame(tiny_dataset, a, steps=20, **kw)
    train_frame(tiny_dataset, b, steps=10, **kw)
    train_frame(tiny_dataset, b, steps=20, **kw)
    wa, wb = load_frame(a).state_dict(), load_frame(b).state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert torch.load(b, weights_only=True)["step"] == 20      # resumed on to step 20
    first = torch.load(a, weights_only=True)
    assert first["step"] == 20
    # the kept best network is a validated one: val error recorded, no optimizer
    best = torch.load(tmp_path / "a.best.pt", weights_only=True)
    assert best["optimizer"] is None
    from canon.training.frame import angle_errors
    from data_tools.cache import PreparedDataset

    again = angle_errors(load_frame(tmp_path / "a.best.pt"), PreparedDataset(tiny_dataset),
                         "val", turns=4, seed=0).mean()
    assert best["meta"]["val_deg"] == pytest.approx(float(again), abs=1e-6)


def test_angle_loss_is_one_minus_cosine():
    pred = torch.tensor([[0.0, 2.0], [1.0, 0.0], [-3.0, 0.0]])
    target = torch.tensor([[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    assert float(angle_loss(pred, target)) == pytest.approx((0 + 1 + 2) / 3)


def test_attached_frame_turns_inputs_before_embedding(checkpoint_path, tmp_path):
    from canon.matching.api import embed, load_model

    torch.manual_seed(1)
    frame = FrameNet(width=0.25)
    save_frame(tmp_path / "f.pt", frame)
    attach(checkpoint_path, tmp_path / "f.pt", tmp_path / "m.pt")
    model = load_model(tmp_path / "m.pt")
    assert model.frame is not None
    assert all(torch.equal(v, frame.state_dict()[k]) for k, v in model.frame.state_dict().items())
    plain = load_model(checkpoint_path)
    assert plain.frame is None
    rng = np.random.default_rng(2)
    p = _body_with_nose(rng).astype(np.float32)
    np.testing.assert_allclose(embed(model, p), embed(plain, canonicalize(frame, p)), atol=1e-5)
    with pytest.raises(ValueError, match="not a canon frame"):
        torch.save({"model": {}}, tmp_path / "bad.pt")
        load_frame(tmp_path / "bad.pt")


@pytest.fixture(scope="module")
def checkpoint_path(tiny_dataset, tmp_path_factory):
    from canon.training.loop import main

    tmp = tmp_path_factory.mktemp("frame_ckpt")
    cfg = tmp / "c.yaml"
    cfg.write_text("name: c\nk: 8\nwidth: 0.25\nn_points: 64\nbatch_size: 2\nsteps: 1\n"
                   "rotation: none\nval_pairs: 2\n")
    assert main(["--config", str(cfg), "--data", str(tiny_dataset), "--out", str(tmp / "run"),
                 "--no-progress"]) == 0
    return tmp / "run" / "last.pt"


def test_yaw_from_correspondence_recovers_a_known_turn():
    from canon.training.frame import yaw_from_correspondence
    from data_tools.shape import Shape

    rng = np.random.default_rng(5)
    p = _body_with_nose(rng).astype(np.float32)
    order = rng.permutation(len(p))               # the turned copy stores its points reordered
    q = (turn(p, 1.1) + [3.0, 1.0, -2.0])[order]
    inv = np.argsort(order)
    ref = Shape(name="r", points=p, faces=None, corr=np.arange(len(p)), ref_map=np.arange(len(p)))
    sh = Shape(name="s", points=q, faces=None, corr=inv, ref_map=inv)
    assert yaw_from_correspondence(sh, ref) == pytest.approx(1.1, abs=1e-5)


def test_augmented_batches_keep_the_facing_of_each_cloud():
    """Mirrored (x -> -x), scaled, noisy, tilted copies of a body with a nose in front still
    face the target direction: the exact nose frame reads the target back from every cloud,
    and about half the clouds are mirror images (the nose does not tell, a marked left arm
    does)."""
    from canon.training.frame import _training_batch

    rng = np.random.default_rng(3)
    body = _body_with_nose(rng, 900)
    left = rng.standard_normal((40, 3)) * 0.03 + [0.9, 0.3, 0.0]   # a marker on the left (+x)
    pool = np.concatenate([body, left])[None].astype(np.float32)
    clouds, targets = _training_batch(pool, step=5, seed=1, batch=64, n_points=pool.shape[1],
                                      up_axis=1, augment=True)
    frame = NoseFrame()
    mirrored = 0
    for x, y in zip(clouds.numpy(), targets.numpy()):
        got = facing_angle(frame, x, views=1)
        t = math.atan2(y[0], y[1])
        assert math.cos(got - t) > math.cos(math.radians(12)), (got, t)
        c = canonicalize(frame, x, views=1)
        marker = c[-40:].mean(0) - c.mean(0)
        mirrored += marker[0] < 0
    assert 16 <= mirrored <= 48


def test_frame_pool_takes_shapes_from_every_folder(tiny_dataset, tmp_path):
    """Two folders with pool sizes (2, 3): a resumable run over both, and a clear error for
    a pool-size list of the wrong length."""
    out = tmp_path / "two.pt"
    kw = dict(batch=8, n_points=64, pool_points=128, progress=False, log_every=10)
    train_frame([tiny_dataset, tiny_dataset], out, steps=10, pool_size=[2, 3], **kw)
    meta = torch.load(out, weights_only=True)["meta"]
    assert meta["pool"][0] == [2, 3] and len(meta["data"]) == 2
    with pytest.raises(ValueError, match="2 pool sizes for 3 datasets"):
        train_frame([tiny_dataset] * 3, tmp_path / "bad.pt", steps=10, pool_size=[2, 3], **kw)


def test_average_frames_is_the_mean_of_the_weights(tmp_path):
    torch.manual_seed(0)
    a, b = FrameNet(width=0.25), FrameNet(width=0.25)
    save_frame(tmp_path / "a.pt", a)
    save_frame(tmp_path / "b.pt", b)
    from canon.training.frame import average_frames, main

    assert main(["average", str(tmp_path / "a.pt"), str(tmp_path / "b.pt"),
                 "--out", str(tmp_path / "ab.pt")]) == 0
    ab = load_frame(tmp_path / "ab.pt").state_dict()
    for k, v in a.state_dict().items():
        torch.testing.assert_close(ab[k], (v + b.state_dict()[k]) / 2)
    save_frame(tmp_path / "c.pt", FrameNet(width=0.5))
    with pytest.raises(ValueError, match="differs"):
        average_frames([tmp_path / "a.pt", tmp_path / "c.pt"], tmp_path / "x.pt")
