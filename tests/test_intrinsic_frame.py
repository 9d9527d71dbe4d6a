"""The intrinsic 3D frame (canon.nets.intrinsic_frame): the robust rigid fit against known
rotations, the choice of the nearest reference pose, the bank's format and errors, and, on
FAUST_r when present, the shipped models on randomly rotated shapes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from canon.geometry import random_rotation
from canon.nets.intrinsic_frame import (FrameBank, build_bank, estimate_frame,
                                        robust_rotation)
from canon.training.intrinsic_bank import rotation_error


def _angle(R):
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def _body(arm_deg=0.0, n_arm=300):
    """A crude body (n, 3): an elongated ellipsoid trunk (y up) and one arm, a segment from
    the right shoulder turned ``arm_deg`` degrees up from hanging down. The points keep
    their order for every ``arm_deg`` (index i is the same body point)."""
    rng = np.random.default_rng(5)
    u = rng.normal(size=(1200, 3))
    trunk = u / np.linalg.norm(u, axis=1, keepdims=True) * [0.25, 0.9, 0.15]
    t = np.linspace(0.05, 0.7, n_arm)[:, None]
    a = np.radians(arm_deg)
    arm = np.array([0.3, 0.6, 0.0]) + t * np.array([np.sin(a), -np.cos(a), 0.0])
    return np.concatenate([trunk, arm + rng.normal(scale=0.01, size=arm.shape)])


def test_robust_rotation_recovers_a_similarity_despite_outliers():
    """Guards the IRLS Kabsch fit: q = 2.5 R0 (p - c) + t with 30% of q replaced by random
    points gives R0 back within 1 degree, a proper rotation, and a small median residual;
    the plain least-squares fit (one step, uniform weights) is off by more."""
    rng = np.random.default_rng(0)
    P = rng.normal(size=(1000, 3)) * [0.3, 1.0, 0.2]
    R0 = random_rotation(rng, "so3").astype(np.float64)
    Q = 2.5 * (P - P.mean(0)) @ R0.T + [3.0, -1.0, 0.5]
    bad = rng.choice(len(P), 300, replace=False)
    Q[bad] = rng.normal(size=(300, 3)) * 2.0
    R, res = robust_rotation(P, Q)
    assert np.isclose(np.linalg.det(R), 1.0)
    assert _angle(R.T @ R0) < 1.0
    assert res < 0.05
    R1, _ = robust_rotation(P, Q, steps=1)
    assert _angle(R1.T @ R0) > 2 * _angle(R.T @ R0)


def test_robust_rotation_never_returns_a_mirror():
    """A mirrored copy (x -> -x) cannot be fitted by a reflection: det R = +1 always, and
    the residual says the fit is poor."""
    rng = np.random.default_rng(1)
    P = rng.normal(size=(500, 3)) * [1.0, 0.5, 0.2]
    R, res = robust_rotation(P, P * [-1, 1, 1])
    assert np.isclose(np.linalg.det(R), 1.0) and res > 0.1


def test_estimate_frame_picks_the_nearest_pose_and_undoes_the_rotation():
    """Guards estimate_frame with perfect correspondences (each body point's embedding is
    a fixed random code, the same in every pose and rotation): a body with its arm raised
    (80 degrees) and rotated at random is matched to the raised-arm reference of a bank of
    two poses, not the hanging-arm one, and the rotation found undoes R0 within 2 degrees;
    the hanging-arm reference alone gives a larger residual."""
    rng = np.random.default_rng(2)
    down, up = _body(0.0), _body(80.0)
    codes = rng.normal(size=(len(down), 16)).astype(np.float32)
    bank = build_bank(lambda P, F: codes, [("down", down, None), ("up", up, None)],
                      m=800, seed=0)
    for trial in range(3):
        R0 = random_rotation(rng, "so3").astype(np.float64)
        moved = 1.7 * up @ R0.T + rng.normal(size=3)
        est = estimate_frame(codes, moved, bank)
        assert est.reference == "up"
        assert _angle(est.rotation @ R0) < 2.0
        # the turned points are the reference's pose up to scale and translation
        back = est.apply(moved)
        assert np.allclose((back - back.mean(0)) / 1.7, up - up.mean(0), atol=1e-3)
    only_down = FrameBank(["down"], bank.points[:1], bank.embedding[:1])
    assert estimate_frame(codes, moved, only_down).residual > 2 * est.residual


def test_rotation_error_separates_the_up_axis_from_the_heading():
    """A turn about y by 30 degrees is all heading; a tilt about x by 20 degrees is all up."""
    total, up, heading = rotation_error(_rot(1, 30))
    assert np.allclose([total, up, heading], [30, 0, 30], atol=1e-4)
    total, up, heading = rotation_error(_rot(0, 20))
    assert np.allclose([total, up], [20, 20], atol=1e-4) and heading < 1e-4


def _rot(axis, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    a, b = [i for i in range(3) if i != axis]
    R = np.eye(3)
    R[a, a], R[a, b], R[b, a], R[b, b] = c, -s, s, c
    return R


@pytest.mark.parametrize("damage, match", [
    (lambda p: {k: v for k, v in p.items() if k != "embedding"}, "damaged frame bank"),
    (lambda p: {**p, "format": "other"}, "no frame bank"),
    (lambda p: {**p, "points": p["points"][:, :5]}, "damaged frame bank"),
    (lambda p: {**p, "embedding": np.full_like(p["embedding"], np.nan)}, "damaged frame bank"),
])
def test_a_damaged_bank_is_refused_with_the_source_named(damage, match):
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(2, 50, 3)).astype(np.float32)
    good = FrameBank(["a", "b"], pts, rng.normal(size=(2, 50, 8))).payload()
    assert FrameBank.from_payload(good, "x.pt").names == ["a", "b"]
    with pytest.raises(ValueError, match=f"x.pt.*{match}|{match}"):
        FrameBank.from_payload(damage(good), "x.pt")


# ----------------------------------------------------------------------------- FAUST_r

def _faust(root, name):
    from data_tools.io import read_mesh

    V, F = read_mesh(root / "off" / f"{name}.off", check_topology=False)
    corr = np.loadtxt(root / "corres" / f"{name}.vts", dtype=np.int64) - 1
    return V, F, corr


def _error(V_y, F_y, map_xy, corr_x, corr_y):
    """Mean Euclidean error x100 / sqrt(area) of map_xy on the corresponding samples."""
    from data_tools.shape import mesh_area

    d = np.linalg.norm(V_y[map_xy[corr_x]] - V_y[corr_y], axis=1)
    return 100 * d.mean() / np.sqrt(mesh_area(V_y, F_y))


@pytest.fixture(scope="module")
def faust_pair(faust_r_root):
    return _faust(faust_r_root, "tr_reg_081"), _faust(faust_r_root, "tr_reg_093")


def test_shipped_faust_r_matches_rotated_shapes_as_upright(faust_pair, tmp_path):
    """Guards the 3D frame attached to the shipped PointNet model: two FAUST_r test shapes,
    each under its own random rotation, map as well as upright (within 15% + 0.3 of the
    upright pair's Euclidean error), while the same model without its frame fails on
    them (over twice the error); the frame's estimate undoes each rotation within 15
    degrees."""
    import canon
    from canon.matching.api import read_checkpoint, save_checkpoint

    (Vx, Fx, cx), (Vy, Fy, cy) = faust_pair
    model = canon.load_model("faust_r")
    assert model.intrinsic_frame is not None
    rng = np.random.default_rng(4)
    Rx, Ry = (random_rotation(rng, "so3").astype(np.float64) for _ in range(2))
    up = _error(Vy, Fy, canon.match(Vx, Vy, model, faces_x=Fx, faces_y=Fy), cx, cy)
    Vxr, Vyr = Vx @ Rx.T, Vy @ Ry.T
    turned = _error(Vy, Fy, canon.match(Vxr, Vyr, model, faces_x=Fx, faces_y=Fy), cx, cy)
    assert up < 8 and turned < 1.15 * up + 0.3, (up, turned)
    for V, F, R in ((Vxr, Fx, Rx), (Vyr, Fy, Ry)):
        assert _angle(model.intrinsic_frame.estimate(V, F).rotation @ R) < 15
    ckpt = read_checkpoint(canon.models.model_path("faust_r"))
    for key in ("config_obj", "format", "version", "intrinsic_frame"):
        ckpt.pop(key, None)
    save_checkpoint(tmp_path / "free.pt", ckpt)
    free = canon.load_model(tmp_path / "free.pt")
    assert free.intrinsic_frame is None
    lost = _error(Vy, Fy, canon.match(Vxr, Vyr, free, faces_x=Fx, faces_y=Fy), cx, cy)
    assert lost > 2 * up, (up, lost)


def test_canon_match_records_the_frame_and_warns_without_one(faust_pair, tmp_path, capsys):
    """Guards what ``canon match`` says about frames: with the shipped faust_r (3D frame)
    on a shape turned 90 degrees about x, shapes.json records a rotation of about 90
    degrees (within 15) and nothing warns; a frame-free copy of the model warns on that
    shape, naming the file, the up axis and the remedy, and not on an upright one; so does
    faust_r with --no-intrinsic-frame, whose map is the frame-free copy's."""
    import canon
    from canon.cli.match import main
    from canon.matching.api import read_checkpoint, save_checkpoint
    from data_tools.io import write_mesh

    (Vx, Fx, _), (Vy, Fy, _) = faust_pair
    write_mesh(tmp_path / "x.off", Vx, Fx)
    write_mesh(tmp_path / "y.off", Vy @ _rot(0, 90).T, Fy)
    assert main([str(tmp_path / "x.off"), str(tmp_path / "y.off"), "--model", "faust_r",
                 "--out", str(tmp_path / "m"), "--no-picture"]) == 0
    err = capsys.readouterr().err
    assert "warning" not in err
    rec = json.loads((tmp_path / "m" / "shapes.json").read_text())
    frame_y = rec[str(tmp_path / "y.off")]["frame"]
    assert abs(frame_y["angle_deg"] - 90) < 15 and not frame_y["unsure"]
    assert rec[str(tmp_path / "x.off")]["frame"]["angle_deg"] < 15
    ckpt = read_checkpoint(canon.models.model_path("faust_r"))
    for key in ("config_obj", "format", "version", "intrinsic_frame"):
        ckpt.pop(key, None)
    save_checkpoint(tmp_path / "free.pt", ckpt)
    assert main([str(tmp_path / "x.off"), str(tmp_path / "y.off"), "--model",
                 str(tmp_path / "free.pt"), "--out", str(tmp_path / "f"), "--no-picture"]) == 0
    err = capsys.readouterr().err
    assert f"warning: {tmp_path / 'y.off'}" in err and "up axis y" in err and "--up z" in err
    assert f"warning: {tmp_path / 'x.off'}" not in err
    assert "frame" not in json.loads((tmp_path / "f" / "shapes.json").read_text())[
        str(tmp_path / "y.off")]
    # the shipped model told to leave its frame out behaves as the frame-free copy
    assert main([str(tmp_path / "x.off"), str(tmp_path / "y.off"), "--model", "faust_r",
                 "--no-intrinsic-frame", "--out", str(tmp_path / "n"), "--no-picture"]) == 0
    assert f"warning: {tmp_path / 'y.off'}" in capsys.readouterr().err
    np.testing.assert_array_equal(np.load(tmp_path / "n" / "map.npy"),
                                  np.load(tmp_path / "f" / "map.npy"))


def test_a_part_is_left_unturned_and_canon_match_says_so(faust_pair, tmp_path, capsys):
    """Guards the rules of what the frame leaves alone: a FAUST_r shape cut by a plane (keeping 60-80% of its area: an
    open boundary over PART_BOUNDARY sqrt(area)) gets the identity with the reason, not a
    fit (on such parts the fit turned half the maps wrong), as is the whole shape's point
    cloud, while the whole mesh is turned;
    ``canon match`` notes it, records it in shapes.json, and still gives the frame-free
    up-axis warning for a part lying on its side."""
    import canon
    from canon.cli.match import main
    from canon.geometry import PART_BOUNDARY, boundary_ratio
    from data_tools.io import write_mesh
    from data_tools.partial import face_areas, plane_cut, restrict

    (Vx, Fx, _), _ = faust_pair
    rng = np.random.default_rng(0)
    for _ in range(20):
        keep = plane_cut(Vx, Fx, rng, fraction=(0.2, 0.4), planes=(1, 1))
        kept_area = face_areas(Vx, Fx)[keep].sum() / face_areas(Vx, Fx).sum()
        if 0.6 <= kept_area <= 0.8:
            break
    Vp, Fp, _ = restrict(Vx, Fx, keep)
    assert boundary_ratio(Vp, Fp) > PART_BOUNDARY and boundary_ratio(Vx, Fx) == 0
    frame = canon.load_model("faust_r").intrinsic_frame
    R = _rot(2, 90)                                  # lying on its side: y up -> -x
    est = frame.estimate(Vp @ R.T, Fp)
    assert est.skipped.startswith("a part") and np.array_equal(est.rotation, np.eye(3))
    assert not frame.estimate(Vx @ R.T, Fx).skipped
    # a point cloud is left as it is too (its frame is measured by frame.fit, not applied)
    cloud = frame.estimate(Vx @ R.T, None)
    assert cloud.skipped.startswith("a point cloud") and np.array_equal(cloud.rotation, np.eye(3))
    assert _angle(frame.fit(Vx @ R.T, Fx).rotation @ R) < 15
    write_mesh(tmp_path / "part.off", Vp @ R.T, Fp)
    write_mesh(tmp_path / "whole.off", Vx, Fx)
    assert main([str(tmp_path / "part.off"), str(tmp_path / "whole.off"), "--model", "faust_r",
                 "--out", str(tmp_path / "m"), "--no-picture"]) == 0
    out = capsys.readouterr()
    assert "3D frame left out: a part" in out.out
    assert f"warning: {tmp_path / 'part.off'}" in out.err and "--up x" in out.err
    rec = json.loads((tmp_path / "m" / "shapes.json").read_text())
    assert rec[str(tmp_path / "part.off")]["frame"]["skipped"].startswith("a part")


def test_the_3d_frame_reads_its_frozen_network_not_the_shipped_model_of_that_name():
    """The PointNet models' frame record names ``faust_r_dn``; the network and bank it was
    measured with are the frozen ``canon/models/frames/faust_r_dn.pt``, not the shipped
    matching model of that name (retrained with another recipe: other weights, no bank)."""
    import hashlib

    from canon.models import MODELS_DIR, frame_network, model_path
    from canon.nets.numpy_forward import load_model

    frozen = MODELS_DIR / "frames" / "faust_r_dn.pt"
    assert frame_network("faust_r_dn") == frozen
    assert frame_network("no_such_model") is None
    assert frame_network(str(frozen)) is None and frame_network("faust_r_dn.pt") is None
    digest = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
    assert digest(frozen) != digest(model_path("faust_r_dn"))
    for name in ("faust_r", "synthetic", "faust_r_euc", "faust_r_partial"):
        frame = load_model(name).intrinsic_frame
        assert frame is not None and frame.backbone.path == frozen, name
