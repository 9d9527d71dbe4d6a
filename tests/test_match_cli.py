"""python -m canon match and the shipped models (canon.models): maps, inputs, outputs, cards."""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import canon
from canon.cli import match as match_cli
from canon import models as shipped
from canon.cli import models as models_cli
from canon import checkpoint
from canon.matching.inputs import up_rotation
from canon.matching.neighbors import nearest_neighbors_numpy
from canon.pictures import render
from data_tools.io import write_mesh, write_points

REPO = Path(__file__).resolve().parents[1]


def blob(seed=0, n_lat=14, n_lon=20, scale=1.0):
    """A closed, body-sized (height ~1) lumpy ellipsoid mesh: (V, F)."""
    rng = np.random.default_rng(seed)
    th = np.linspace(0, np.pi, n_lat + 2)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    r = 1 + 0.15 * np.sin(3 * T + seed) * np.cos(2 * P) + 0.02 * rng.standard_normal(T.shape)
    V = np.stack([0.25 * r * np.sin(T) * np.cos(P), 0.5 * r * np.cos(T) + 0.5,
                  0.15 * r * np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    V = np.vstack([V, [[0, 1.0, 0], [0, 0.0, 0]]])
    top, bot = len(V) - 2, len(V) - 1
    F = []
    idx = lambda i, j: i * n_lon + j % n_lon  # noqa: E731
    for i in range(n_lat - 1):
        for j in range(n_lon):
            F += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    for j in range(n_lon):
        F += [[top, idx(0, j), idx(0, j + 1)], [bot, idx(n_lat - 1, j + 1), idx(n_lat - 1, j)]]
    return V * scale, np.array(F, np.int64)


@pytest.fixture(scope="module")
def model():
    return canon.load_model("faust_r")


@pytest.fixture
def pair(tmp_path):
    (Vx, Fx), (Vy, Fy) = blob(0), blob(1)
    a, b = tmp_path / "a.off", tmp_path / "b.off"
    write_mesh(a, Vx, Fx)
    write_mesh(b, Vy, Fy)
    return a, b, (Vx, Fx), (Vy, Fy)


def run(argv, capsys):
    rc = match_cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


# ----------------------------------------------------------------------------- match

def test_single_pair_writes_map_and_picture_equal_to_api_match(pair, tmp_path, model, capsys):
    a, b, (Vx, Fx), (Vy, Fy) = pair
    rc, out, _ = run([a, b, "--out", tmp_path / "m", "--html", "view.html"], capsys)
    assert rc == 0
    m_txt = np.loadtxt(tmp_path / "m" / "map.txt", dtype=np.int64)
    m_npy = np.load(tmp_path / "m" / "map.npy")
    ref = canon.match(Vx, Vy, model, faces_x=Fx, faces_y=Fy)   # meshes: the frame's operators
    np.testing.assert_array_equal(m_txt, ref)
    np.testing.assert_array_equal(m_npy, ref)
    assert m_npy.dtype == np.int64 and m_npy.shape == (len(Vx),)
    assert (tmp_path / "m" / "match.png").stat().st_size > 1000
    html = (tmp_path / "m" / "view.html").read_text()
    assert "faust_r" in out and f"{len(Vx)} vertices" in out and "time:" in out
    # self-contained: no external scripts, styles or fetches
    assert "<script src" not in html and "http://" not in html and "https://" not in html
    assert html.count('"label": "source"') == 1 and html.count('"label": "target"') == 1


def test_unused_vertices_dropped_and_map_on_original_indices(pair, tmp_path, model, capsys):
    a, b, (Vx, Fx), (Vy, Fy) = pair
    # extra unused vertices: one near source vertex 7 (inserted first, shifting indices), one
    # far away on the target
    Vx2 = np.vstack([Vx[7] + 1e-3, Vx])
    Fx2 = Fx + 1
    Vy2 = np.vstack([Vy, [[5.0, 5.0, 5.0]]])
    write_mesh(tmp_path / "a2.off", Vx2, Fx2)
    write_mesh(tmp_path / "b2.off", Vy2, Fy)
    rc, out, _ = run([tmp_path / "a2.off", tmp_path / "b2.off", "--out", tmp_path / "m2",
                      "--no-picture"], capsys)
    assert rc == 0
    assert "1 vertices no face uses" in out
    m2 = np.load(tmp_path / "m2" / "map.npy")
    ref = canon.match(Vx, Vy, model, faces_x=Fx, faces_y=Fy)   # the clean shapes: the same embedding
    assert m2.shape == (len(Vx2),)
    np.testing.assert_array_equal(m2[1:], ref)
    assert m2[0] == ref[7]                      # dropped source vertex: its nearest kept one
    assert (m2 < len(Vy)).all()                 # the unused target vertex is never an image
    # with the unused vertex embedded the max-pool would change: check it matters at all
    assert not np.array_equal(canon.embed(model, Vy2)[:len(Vy)], canon.embed(model, Vy))


def test_point_cloud_input_and_zoomout(pair, tmp_path, model, capsys):
    a, b, (Vx, Fx), (Vy, Fy) = pair
    write_points(tmp_path / "b.xyz", Vy)
    rc, _, _ = run([a, tmp_path / "b.xyz", "--out", tmp_path / "pc", "--html", "v.html"], capsys)
    assert rc == 0
    np.testing.assert_array_equal(np.load(tmp_path / "pc" / "map.npy"),
                                  canon.match(Vx, Vy, model, faces_x=Fx))
    # a point cloud is refined in its own (robust_laplacian) basis, the mesh in its cotangent one
    rc, _, err = run([a, tmp_path / "b.xyz", "--out", tmp_path / "pcz", "--refine", "zoomout",
                      "--schedule", "5:30:5", "--no-picture"], capsys)
    assert rc == 0, err
    from canon.matching.refine import spectral_basis, zoomout

    ref = zoomout(canon.match(Vx, Vy, model, faces_x=Fx), spectral_basis(Vx, Fx, 30),
                  spectral_basis(Vy, None, 30), (5, 30, 5))
    np.testing.assert_array_equal(np.load(tmp_path / "pcz" / "map.npy"), ref)
    mesh_ref = canon.match(Vx, Vy, model, refine="zoomout", faces_x=Fx, faces_y=Fy,
                           schedule=(5, 30, 5))
    assert not np.array_equal(ref, mesh_ref)        # the cloud's basis is not the mesh's
    write_points(tmp_path / "small.xyz", Vy[:60])
    rc, _, err = run([tmp_path / "small.xyz", a, "--out", tmp_path / "pcz2", "--refine",
                      "zoomout", "--no-picture"], capsys)    # default k up to 100: too few points
    assert rc == 2 and "small.xyz" in err and "too few points" in err
    # meshes: ZoomOut as canon.match does it (small schedule for the small mesh)
    rc, out, _ = run([a, b, "--out", tmp_path / "z", "--refine", "zoomout", "--schedule", "5:30:5",
                      "--no-picture"], capsys)
    assert rc == 0 and "ZoomOut" in out
    ref = canon.match(Vx, Vy, model, refine="zoomout", faces_x=Fx, faces_y=Fy, schedule=(5, 30, 5))
    np.testing.assert_array_equal(np.load(tmp_path / "z" / "map.npy"), ref)


# ----------------------------------------------------------------------------- speed paths

def test_numpy_nearest_neighbors_is_canon_nearest_neighbors():
    import torch

    from canon.matching.neighbors import nearest_neighbors

    rng = np.random.default_rng(0)
    for n, m, k, dt in [(1500, 1200, 50, np.float32), (400, 700, 3, np.float64),
                        (900, 300, 8, np.float32)]:
        A = rng.standard_normal((n, k)).astype(dt)
        B = rng.standard_normal((m, k)).astype(dt)
        B[10] = B[3]                         # duplicate rows of B: ties go to the lower index
        A[:5] = B[3]
        A[5:10] = 1e6 + 1e-6 * A[5:10]       # far away, nearly equal distances
        got = nearest_neighbors_numpy(A, B, block_elements=1 << 16)  # several blocks
        np.testing.assert_array_equal(got, nearest_neighbors(A, B))
        assert (got[:5] == 3).all() and got.dtype == np.int64
    A = rng.integers(0, 3, (800, 4)).astype(np.float32)   # a grid: many exact ties
    B = rng.integers(0, 3, (600, 4)).astype(np.float32)
    np.testing.assert_array_equal(nearest_neighbors_numpy(A, B), nearest_neighbors(A, B))
    np.testing.assert_array_equal(nearest_neighbors_numpy(torch.from_numpy(A), B),
                                  nearest_neighbors(A, B))
    with pytest.raises(ValueError, match="differ in dimension"):
        nearest_neighbors_numpy(A, B[:, :3])


def test_rasteriser_depth_order_and_coverage():
    h, w = 20, 30
    corners = np.array([[0, 0], [30, 0], [0, 20], [30, 20]], float)
    xy = np.vstack([corners, corners[:3]])                # 4-6: copies of 0-2, in red
    col = np.array([[0, 0, 1]] * 4 + [[1, 0, 0]] * 3, float)
    z = np.array([0.0] * 4 + [1.0] * 3)                   # the red copy is nearer
    near, far = [[4, 5, 6]], [[0, 1, 2], [1, 3, 2]]
    py, px = np.mgrid[0:h, 0:w] + 0.5
    upper_left = px / 30 + py / 20 <= 1 - 1e-6

    def draw(faces, shade=None, depth=z):
        img, zbuf = np.ones((h, w, 3)), np.full((h, w), -np.inf)
        faces = np.array(faces, np.int64)
        render._raster_triangles(xy, depth, faces, col,
                                    np.ones(len(faces)) if shade is None else np.array(shade),
                                    img, zbuf)
        return img, zbuf

    img, zbuf = draw(far)
    assert np.isfinite(zbuf).all() and np.allclose(img, [0, 0, 1])   # two faces tile the image
    for faces in (near + far, far + near):                          # drawn first or last
        img, _ = draw(faces)
        assert np.allclose(img[upper_left], [1, 0, 0])                # the nearer face wins
        assert np.allclose(img[~upper_left], [0, 0, 1])
    img, _ = draw(near + near, shade=[0.5, 1.0])      # equal depth: the first face wins
    assert np.allclose(img[upper_left], [0.5, 0, 0])
    img, _ = draw(near + near, shade=[1.0, 0.5])
    assert np.allclose(img[upper_left], [1, 0, 0])
    # dots: 3 x 3 squares, the nearer on top, clipped at the image's edge
    img, zbuf = np.ones((h, w, 3)), np.full((h, w), -np.inf)
    render._raster_points(np.array([[5.0, 5.0], [6.0, 5.0], [29.5, 19.5]]),
                             np.array([0.0, 1.0, 0.0]),
                             np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], float), 1, img, zbuf)
    assert (img[4:7, 5:8] == [0, 1, 0]).all() and (img[4:7, 4] == [1, 0, 0]).all()
    assert (img[18:20, 28:30] == [0, 0, 1]).all()
    assert np.isfinite(zbuf).sum() == 9 + 3 + 4


def test_a_cli_run_imports_neither_numba_nor_scipy(pair, tmp_path):
    """The torch-free path stays light: a frame-free PointNet checkpoint imports none of
    numba, scipy, matplotlib, llvmlite, igl or torch; a model with the 3D frame (the
    shipped faust_r) needs its operators (scipy, igl) and still none of the others."""
    import canon
    from canon.matching.api import read_checkpoint, save_checkpoint

    a, b, _, _ = pair
    ckpt = read_checkpoint(canon.models.model_path("faust_r"))
    for key in ("config_obj", "format", "version", "intrinsic_frame"):
        ckpt.pop(key, None)
    save_checkpoint(tmp_path / "free.pt", ckpt)
    env = {k: v for k, v in os.environ.items() if k != "CANON_BACKEND"}
    for model, want in ((str(tmp_path / "free.pt"), "[]"), ("faust_r", "['igl', 'scipy']")):
        code = ("import sys\nfrom canon import match_cli\n"
                f"assert match_cli.main([{str(a)!r}, {str(b)!r}, '--out', {str(tmp_path / 'm')!r}, "
                f"'--html', 'v.html', '--model', {model!r}]) == 0\n"
                "print(sorted({m.split('.')[0] for m in sys.modules} & {'numba', 'scipy', "
                "'matplotlib', 'llvmlite', 'igl', 'torch'}))")
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             cwd=REPO, check=True, env=env)
        assert res.stdout.strip().splitlines()[-1] == want, res.stdout
    assert (tmp_path / "m" / "match.png").stat().st_size > 1000


def test_backends_give_the_same_map(pair, tmp_path, model, capsys):
    a, b, (Vx, Fx), (Vy, Fy) = pair
    ref = canon.match(Vx, Vy, model, faces_x=Fx, faces_y=Fy)
    rc, out, _ = run([a, b, "--out", tmp_path / "t", "--no-picture", "--backend", "torch"], capsys)
    assert rc == 0 and "forward: torch" in out
    np.testing.assert_array_equal(np.load(tmp_path / "t" / "map.npy"), ref)
    rc, out, _ = run([a, b, "--out", tmp_path / "n", "--no-picture", "--backend", "numpy"], capsys)
    assert rc == 0 and "forward: NumPy, torch-free" in out
    assert (np.load(tmp_path / "n" / "map.npy") == ref).mean() >= 0.999   # float32 rounding
    rc, _, err = run([a, b, "--out", tmp_path / "x", "--backend", "numpy", "--model",
                      tmp_path / "nope.pt"], capsys)
    assert rc == 2 and "nope.pt" in err and "no such checkpoint file" in err


def test_csls_search_is_canon_match_with_search_csls(pair, tmp_path, model, capsys):
    """--search csls: the map of canon.match(..., search="csls"), which is
    canon.matching.neighbors.csls_neighbors of the two embeddings, on both backends; not the plain
    nearest-neighbour map."""
    from canon.matching.neighbors import csls_neighbors

    a, b, (Vx, Fx), (Vy, Fy) = pair
    ref = canon.match(Vx, Vy, model, search="csls", faces_x=Fx, faces_y=Fy)
    np.testing.assert_array_equal(ref, csls_neighbors(canon.embed(model, Vx, faces=Fx),
                                                      canon.embed(model, Vy, faces=Fy)))
    assert (ref != canon.match(Vx, Vy, model, faces_x=Fx, faces_y=Fy)).any()
    for backend in ("torch", "numpy"):
        rc, out, _ = run([a, b, "--out", tmp_path / backend, "--no-picture", "--search", "csls",
                          "--backend", backend], capsys)
        assert rc == 0 and "hubs penalised (CSLS, k = 30)" in out
        got = np.load(tmp_path / backend / "map.npy")
        assert (got == ref).mean() >= (1.0 if backend == "torch" else 0.999)  # float32 rounding


@pytest.mark.parametrize("kind", ["empty", "nan", "small", "format", "missing", "flat"])
def test_clear_errors_name_the_file(kind, pair, tmp_path, capsys):
    a, _, _, _ = pair
    bad = tmp_path / "bad.xyz"
    if kind == "empty":
        bad.write_text("")
    elif kind == "nan":
        bad.write_text("0 0 0\n1 nan 0\n" + "".join(f"{i} {i} 1\n" for i in range(30)))
    elif kind == "small":
        bad.write_text("".join(f"{i} {i * i} {i % 3}\n" for i in range(5)))
    elif kind == "format":
        bad = tmp_path / "bad.stl"
        bad.write_text("solid x\n")
    elif kind == "missing":
        bad = tmp_path / "nope.off"
    elif kind == "flat":
        bad.write_text("".join("1 2 3\n" for _ in range(40)))
    rc, _, err = run([a, bad, "--out", tmp_path / "e"], capsys)
    assert rc == 2
    assert str(bad) in err
    words = {"empty": "empty", "nan": "NaN", "small": "at least", "format": "format",
             "missing": "no such file", "flat": "no volume"}
    assert words[kind] in err


def test_pairs_list_and_folders_embed_each_shape_once(tmp_path, model, capsys, monkeypatch):
    shapes = {}
    for i in range(3):
        V, F = blob(i)
        write_mesh(tmp_path / "in" / f"s{i}.off", V, F)
        shapes[f"s{i}"] = V, F
    (tmp_path / "pairs.txt").write_text("# source target\ns0 s1\ns1 s2\ns2 s0.off\n")
    calls = []
    real = canon.matching.api.embed_chunked
    monkeypatch.setattr(canon.matching.api, "embed_chunked", lambda m, p, *a, **k: calls.append(len(p)) or real(m, p, *a, **k))
    rc, out, _ = run(["--pairs", tmp_path / "pairs.txt", "--root", tmp_path / "in", "--out",
                      tmp_path / "L"], capsys)
    assert rc == 0 and len(calls) == 3          # 3 shapes, 3 pairs, each embedded once
    for s, t in (("s0", "s1"), ("s1", "s2"), ("s2", "s0")):
        np.testing.assert_array_equal(np.load(tmp_path / "L" / f"{s}__{t}" / "map.npy"),
                                      canon.match(shapes[s][0], shapes[t][0], model,
                                                  faces_x=shapes[s][1], faces_y=shapes[t][1]))
    assert len((tmp_path / "L" / "pairs.csv").read_text().splitlines()) == 4
    calls.clear()
    rc, out, _ = run([tmp_path / "in", "--out", tmp_path / "D"], capsys)
    assert rc == 0 and len(calls) == 3
    assert len([p for p in (tmp_path / "D").iterdir() if p.is_dir()]) == 6   # ordered pairs
    rc, _, err = run(["--pairs", tmp_path / "in" / "nope.txt", "--out", tmp_path / "x"], capsys)
    assert rc == 2 and "nope.txt" in err


def test_up_axis_rotation_gives_the_same_map(pair, tmp_path, model, capsys):
    a, b, (Vx, Fx), (Vy, Fy) = pair
    # the same shapes stored z-up: (x, y, z)_y-up = R (x, y, z)_z-up, R e_z = e_y
    R = up_rotation(2, 1)
    assert np.isclose(np.linalg.det(R), 1) and np.allclose(R @ [0, 0, 1], [0, 1, 0])
    write_mesh(tmp_path / "az.off", Vx @ R, Fx)           # rows: R^T v
    write_mesh(tmp_path / "bz.off", Vy @ R, Fy)
    rc, out, _ = run([tmp_path / "az.off", tmp_path / "bz.off", "--out", tmp_path / "u",
                      "--up", "z"], capsys)
    assert rc == 0 and "rotated z-up -> y-up" in out
    want = canon.match(Vx, Vy, model, faces_x=Fx, faces_y=Fy)
    assert (np.load(tmp_path / "u" / "map.npy") == want).mean() >= 0.99   # float32 rounding
    for up_from in range(3):
        for up_to in range(3):
            R = up_rotation(up_from, up_to)
            assert np.isclose(np.linalg.det(R), 1) and np.allclose(R @ np.eye(3)[up_from], np.eye(3)[up_to])


def test_units_warning_and_rescale(pair, tmp_path, capsys):
    a, b, (Vx, Fx), (Vy, Fy) = pair
    write_mesh(tmp_path / "amm.off", Vx * 1000, Fx)       # millimetres
    write_mesh(tmp_path / "bmm.off", Vy * 1000, Fy)
    center = ["--model", "faust_r_euc"]                  # normalize: center keeps units
    rc, out, _ = run([tmp_path / "amm.off", tmp_path / "bmm.off", "--out", tmp_path / "w",
                      "--no-picture"] + center, capsys)
    assert rc == 0 and "WARNING" in out and "--rescale" in out
    rc, out, _ = run([tmp_path / "amm.off", tmp_path / "bmm.off", "--out", tmp_path / "r1",
                      "--no-picture", "--rescale"] + center, capsys)
    rc2, _, _ = run([a, b, "--out", tmp_path / "r2", "--no-picture", "--rescale"] + center, capsys)
    assert rc == rc2 == 0 and "WARNING" not in out and "scaled x" in out
    m1, m2 = np.load(tmp_path / "r1" / "map.npy"), np.load(tmp_path / "r2" / "map.npy")
    assert (m1 == m2).mean() > 0.98                       # units no longer matter (rounding)


def test_embed_chunked_is_embed(model):
    p = np.random.default_rng(0).random((5000, 3))
    np.testing.assert_allclose(canon.matching.api.embed_chunked(model, p, chunk=700),
                               canon.embed(model, p), rtol=0, atol=1e-5)


# ----------------------------------------------------------------------------- Marin

@pytest.fixture(scope="module")
def marin_ckpt(tmp_path_factory):
    """A tiny untrained Marin et al. 2020 checkpoint (stage 'desc'), saved as canon.training.loop
    saves one (tests/test_marin.py trains such models; the weights do not matter here)."""
    import torch

    from canon.config import config_from_dict
    from canon.matching.api import save_checkpoint
    from canon.nets.marin import MarinNet

    cfg = config_from_dict({"method": "marin", "lam": 0.0, "gam": 0.0, "k": 8, "marin_d": 12,
                            "width": 0.25, "marin_stage": "desc"})
    torch.manual_seed(0)
    net = MarinNet.from_config(cfg)
    path = tmp_path_factory.mktemp("marin_ckpt") / "marin_tiny.pt"
    save_checkpoint(path, {"config": cfg.to_dict(), "arch": net.arch(),
                           "model": net.state_dict()})
    return path


def test_marin_checkpoint_maps_are_canon_marin_match(pair, tmp_path, marin_ckpt, capsys,
                                                     monkeypatch):
    from canon.baselines.marin import match as marin_match
    from canon.matching.neighbors import nearest_neighbors

    a, b, (Vx, Fx), (Vy, Fy) = pair              # no unreferenced vertices: P = V
    model = canon.load_model(str(marin_ckpt))
    ref = marin_match(Vx, Vy, model)
    # C_est is not the identity: the map is not nearest neighbours of the bases alone
    assert not np.array_equal(ref, nearest_neighbors(model.embed(Vx)[0], model.embed(Vy)[0]))
    monkeypatch.delenv("CANON_BACKEND", raising=False)
    # auto as a fresh process without torch sees it (NumPy for a nearest-neighbour pair):
    # the checkpoint is recognised and matched with torch
    monkeypatch.setattr(match_cli, "choose_backend", lambda *a, **k: "numpy")
    rc, out, err = run([a, b, "--out", tmp_path / "m", "--model", marin_ckpt, "--html",
                        "view.html"], capsys)
    assert rc == 0, err
    assert "Marin" in err and "matching with torch" in err and "forward: torch" in out
    assert "map: Marin et al. 2020 baseline" in out and "time:" in out
    assert f"{len(Vx)} vertices" in out
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "m" / "map.txt", dtype=np.int64), ref)
    m = np.load(tmp_path / "m" / "map.npy")
    assert m.dtype == np.int64 and m.shape == (len(Vx),)
    np.testing.assert_array_equal(m, ref)
    assert (tmp_path / "m" / "match.png").stat().st_size > 1000
    assert (tmp_path / "m" / "view.html").is_file()
    monkeypatch.undo()
    # --backend torch (a TypeError traceback before) and the backend a process with torch
    # loaded picks: the same map
    for backend in (["--backend", "torch"], []):
        rc, _, err = run([a, b, "--out", tmp_path / "t", "--model", marin_ckpt, "--no-picture"]
                         + backend, capsys)
        assert rc == 0, err
        np.testing.assert_array_equal(np.load(tmp_path / "t" / "map.npy"), ref)
    # ZoomOut refines the Marin map as any other
    from canon.matching.refine import spectral_basis, zoomout

    rc, out, err = run([a, b, "--out", tmp_path / "z", "--model", marin_ckpt, "--refine",
                        "zoomout", "--schedule", "5:30:5", "--no-picture"], capsys)
    assert rc == 0, err
    assert "+ ZoomOut" in out
    zref = zoomout(ref, spectral_basis(Vx, Fx, 30), spectral_basis(Vy, Fy, 30), (5, 30, 5))
    np.testing.assert_array_equal(np.load(tmp_path / "z" / "map.npy"), zref)


def test_marin_checkpoint_folder_of_pairs(tmp_path, marin_ckpt, capsys):
    from canon.baselines.marin import match as marin_match

    model = canon.load_model(str(marin_ckpt))
    shapes = {}
    for i in range(3):
        V, F = blob(i)
        write_mesh(tmp_path / "in" / f"s{i}.off", V, F)
        shapes[f"s{i}"] = V, F
    rc, out, err = run([tmp_path / "in", "--out", tmp_path / "D", "--model", marin_ckpt],
                       capsys)
    assert rc == 0, err
    assert "6 pairs of 3 shapes (embedded per pair)" in out
    for s in shapes:
        for t in shapes:
            if s != t:
                np.testing.assert_array_equal(np.load(tmp_path / "D" / f"{s}__{t}" / "map.npy"),
                                              marin_match(shapes[s][0], shapes[t][0], model))


def test_marin_checkpoint_with_numpy_backend_is_a_clear_error(pair, tmp_path, marin_ckpt,
                                                               capsys):
    a, b, _, _ = pair
    rc, out, err = run([a, b, "--out", tmp_path / "n", "--model", marin_ckpt, "--backend",
                        "numpy"], capsys)
    assert rc == 2 and "Traceback" not in err
    assert str(marin_ckpt) in err and "Marin" in err and "use --backend torch" in err
    assert not (tmp_path / "n").exists()


def test_marin_checkpoint_refuses_another_search(pair, tmp_path, marin_ckpt, capsys):
    a, b, _, _ = pair
    rc, _, err = run([a, b, "--out", tmp_path / "c", "--model", marin_ckpt, "--search", "csls"],
                     capsys)
    assert rc == 2 and "Traceback" not in err and "--search csls" in err and "Marin" in err
    assert not (tmp_path / "c").exists()


# ----------------------------------------------------------------------------- models

def test_shipped_models_load_by_name_and_path(model):
    assert {"faust_r", "faust_r_euc", "synthetic", "shrec16_partial"} <= set(shipped.names())
    ckpt = canon.load_model(str(shipped.model_path("faust_r")))           # by path
    for a, b in zip(model.state_dict().values(), ckpt.state_dict().values()):
        assert np.array_equal(a.numpy(), b.numpy())
    assert canon.load_model("faust_r_full").config == model.config       # by alias
    syn = canon.load_model("synthetic")
    assert syn.config.name == shipped.info("synthetic")["config"]["name"]
    with pytest.raises(canon.CheckpointError, match="not a shipped model"):
        canon.load_model("no_such_model")
    with pytest.raises(canon.CheckpointError, match="no such checkpoint file"):
        canon.load_model(str(REPO / "nope.pt"))


def test_each_model_is_in_the_repository_once_weights_only():
    """One copy of each shipped model's weights: canon/models/NAME.pt, no training state,
    and no other tracked .pt file but the frozen frame networks canon/models/frames/NAME.pt,
    each named by a shipped model's 3D-frame record."""
    import torch

    tracked = subprocess.run(["git", "ls-files", "*.pt"], cwd=REPO, capture_output=True,
                             text=True).stdout.split()
    shipped_files = {f"canon/models/{shipped.info(n)['file']}" for n in shipped.names()}
    checkpoints = {n: torch.load(shipped.model_path(n), weights_only=True)
                   for n in shipped.names()}
    frame_files = {f"canon/models/frames/{ck['intrinsic_frame']['model']}.pt"
                   for ck in checkpoints.values() if ck.get("intrinsic_frame")}
    tracked = {f for f in tracked if not f.startswith("checkpoints/resume/")}  # unfinished runs
    assert tracked == shipped_files | frame_files, "a .pt outside canon/models/ (resume " \
        "checkpoints: checkpoints/resume/, untracked), or a frame network no model names"
    frames = {f: torch.load(REPO / f, weights_only=True) for f in frame_files}
    for name, ck in {**checkpoints, **frames}.items():
        assert not {"optimizer", "rng", "train_model"} & set(ck), name


def test_cards_are_short_and_say_what_a_user_needs(capsys):
    for name in shipped.names():
        meta = shipped.info(name)
        text = meta["card_text"]
        assert len(text.splitlines()) <= 60, name
        assert meta["sha256"] == hashlib.sha256(Path(meta["path"]).read_bytes()).hexdigest()
        assert {"expects", "architecture", "training data", "losses", "steps"} <= set(meta["facts"])
        assert "up" in meta["facts"]["expects"] and "units" in meta["facts"]["expects"]
        assert "## Commands that made it" in text and f"--build {name} " in text
        assert meta["scores"], name                       # the card's Scores table was read
        # the card names the training file the reports were made from
        stated = re.search(r"sha256\s+`([0-9a-f]{8})…`", text).group(1)
        assert meta["source_sha256"].startswith(stated), name
        assert shipped.card(name).startswith(text.rstrip()) and meta["sha256"] in shipped.card(name)
    assert models_cli.main([]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) <= 2 * len(shipped.names())
    assert any(ln.startswith("faust_r (alias faust_r_full)") for ln in out)
    nn, zo = (json.loads((REPO / "docs/results" / r / "summary.json").read_text())["mean"]
              for r in ("faust_r_frame", "faust_r_frame_zoomout"))     # the card's first rows
    assert f"{nn:.2f} (nearest neighbour), {zo:.2f} (+ ZoomOut)" in "\n".join(out)
    assert "SHREC'16 test: cuts 18.65, holes 17.65" in "\n".join(out)
    assert models_cli.main(["partial"]) == 0
    assert capsys.readouterr().out.startswith("# shrec16_partial:")
    assert models_cli.main(["no_such_model"]) == 2


def test_build_strips_a_training_checkpoint_deterministically(tmp_path):
    """``--build NAME CKPT``: the weights-only file of a training checkpoint (optimiser and RNG
    state added back here) is byte for byte the shipped one, the record names the source's
    sha256, and a build without a card is refused."""
    import torch

    from canon.matching.api import CheckpointError, save_checkpoint

    src = torch.load(shipped.model_path("synthetic"), weights_only=True)
    train_state = {**src, "optimizer": {"state": {}, "param_groups": []}, "rng": {"seed": 0},
                   "best_of": "train_loss"}
    save_checkpoint(tmp_path / "run.pt", train_state)
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(CheckpointError, match="no card"):
        models_cli.build_one("syn2", tmp_path / "run.pt", out_dir=out)
    shutil.copy(shipped.MODELS_DIR / "synthetic.md", out / "syn2.md")
    meta = models_cli.build_one("syn2", tmp_path / "run.pt", aliases=["s2"], out_dir=out)
    built = torch.load(out / "syn2.pt", weights_only=True)
    assert "optimizer" not in built and "rng" not in built and built["best_of"] == "train_loss"
    assert meta["source_sha256"] == hashlib.sha256((tmp_path / "run.pt").read_bytes()).hexdigest()
    assert json.loads((out / "syn2.json").read_text())["aliases"] == ["s2"]
    save_checkpoint(tmp_path / "plain.pt", {k: v for k, v in train_state.items() if k != "best_of"})
    shutil.copy(shipped.MODELS_DIR / "synthetic.md", out / "syn3.md")
    models_cli.build_one("syn3", tmp_path / "plain.pt", out_dir=out)
    assert (out / "syn3.pt").read_bytes() == (shipped.MODELS_DIR / "synthetic.pt").read_bytes()


@pytest.mark.parametrize("key", ["zoomout_schedule", "partial_schedule"])
def test_build_records_the_models_own_schedule(tmp_path, key):
    """``--build ... --zoomout K0:K1:STEP`` / ``--partial K0:K1:STEP``: the shipped file and
    its record carry the sizes, both inference paths load them, a rebuild without the option
    keeps them, and a damaged record is refused naming the file and the key."""
    import torch

    from canon.matching.api import CheckpointError, load_model, save_checkpoint
    from canon.nets.numpy_forward import NumpyModel

    src = torch.load(shipped.model_path("synthetic"), weights_only=True)
    save_checkpoint(tmp_path / "run.pt", src)
    out = tmp_path / "out"
    out.mkdir()
    shutil.copy(shipped.MODELS_DIR / "synthetic.md", out / "syn2.md")
    meta = models_cli.build_one("syn2", tmp_path / "run.pt", out_dir=out,
                                **{key: (60, 150, 10)})
    assert meta[key] == [60, 150, 10]
    other = ({"zoomout_schedule", "partial_schedule"} - {key}).pop()
    assert meta[other] is None
    assert getattr(load_model(out / "syn2.pt"), key) == (60, 150, 10)
    assert getattr(NumpyModel(checkpoint.read_checkpoint(out / "syn2.pt"), out / "syn2.pt"),
                   key) == (60, 150, 10)
    models_cli.build_one("syn2", tmp_path / "run.pt", out_dir=out)          # kept
    assert json.loads((out / "syn2.json").read_text())[key] == [60, 150, 10]
    assert getattr(load_model(tmp_path / "run.pt"), key) is None
    save_checkpoint(tmp_path / "bad.pt", {**src, key: [60, 10, 10]})
    with pytest.raises(CheckpointError, match=f"bad.pt: {key}"):
        load_model(tmp_path / "bad.pt")


def test_setup_ships_the_models():
    text = (REPO / "setup.py").read_text()
    assert '"models/*.pt"' in text and '"models/*.json"' in text


def test_cli_registered():
    from canon.__main__ import main

    assert main(["models"]) == 0


# ----------------------------------------------------------------------------- FAUST_r

def test_faust_pair_matches_api_and_is_fast(tmp_path, faust_r_root):
    FAUST = faust_r_root
    a, b = FAUST / "off" / "tr_reg_080.off", FAUST / "off" / "tr_reg_081.off"
    t = time.perf_counter()
    env = {k: v for k, v in os.environ.items() if k != "CANON_BACKEND"}
    res = subprocess.run([sys.executable, "-m", "canon", "match", str(a), str(b), "--out",
                          str(tmp_path / "m")], check=True, cwd=REPO, capture_output=True,
                         text=True, env=env)
    wall = time.perf_counter() - t
    assert "forward: NumPy, torch-free" in res.stdout      # the torch-free path (no import)
    from data_tools.io import read_mesh

    Vx, Fx = read_mesh(a)
    Vy, Fy = read_mesh(b)
    got = np.load(tmp_path / "m" / "map.npy")
    ref = canon.match(Vx, Vy, canon.load_model("faust_r"), faces_x=Fx, faces_y=Fy)
    assert (got == ref).mean() >= 0.999        # NumPy vs torch forward: float32 rounding
    # <= 5 s is the target on an idle 2-core machine; not asserted (shared CI load)
    print(f"python -m canon match on a FAUST_r pair: {wall:.1f} s wall")


# ----------------------------------------------------------------------------- browser

def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.mark.skipif(_chromium() is None, reason="no Chromium installed")
def test_html_view_draws_both_shapes_in_headless_chromium(pair, tmp_path, capsys):
    a, b, _, _ = pair
    rc, _, _ = run([a, b, "--out", tmp_path / "h", "--html", "view.html", "--no-picture"], capsys)
    assert rc == 0
    shot = tmp_path / "shot.png"
    subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                    "--window-size=800,500", f"--screenshot={shot}",
                    (tmp_path / "h" / "view.html").as_uri()], check=True, capture_output=True,
                   timeout=120)
    dom = subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom",
                          (tmp_path / "h" / "view.html").as_uri()], check=True,
                         capture_output=True, text=True, timeout=120).stdout
    assert "(drawn)" in dom                    # the script ran to its end without an error
    import matplotlib.image

    img = matplotlib.image.imread(shot)[..., :3]
    h, w = img.shape[:2]
    body = img[60:]
    for half in (body[:, : w // 2], body[:, w // 2:]):
        coloured = (np.abs(half - half.mean(-1, keepdims=True)).max(-1) > 0.05).mean()
        assert coloured > 0.01                 # the shape's colours, not a blank canvas


def test_models_build_without_checkpoints_is_a_clear_error(tmp_path, capsys):
    before = shipped.model_path("faust_r").read_bytes()
    assert models_cli.main(["--build", "faust_r", str(tmp_path / "none.pt")]) == 2
    assert "no such checkpoint file" in capsys.readouterr().err
    assert shipped.model_path("faust_r").read_bytes() == before


def test_a_scale_from_target_model_embeds_the_source_at_the_targets_size(pair, tmp_path,
                                                                        capsys):
    """A checkpoint with ``scale_from: target`` (a part matched to its whole): both backends
    give canon.match's map, which divides X by Y's RMS radius, and that map is not the one
    of the same weights with X at its own size."""
    import torch

    from canon.matching.api import load_model, save_checkpoint

    _, b, (Vx, Fx), (Vy, Fy) = pair
    upper = Vx[:, 1] > 0.5                                   # the top half of X, as a cloud
    part = tmp_path / "part.xyz"
    write_points(part, Vx[upper])
    ckpt = torch.load(shipped.model_path("faust_r"), map_location="cpu", weights_only=False)
    ckpt["config"] = {**ckpt["config"], "scale_from": "target"}
    path = tmp_path / "target_scale.pt"
    save_checkpoint(path, ckpt)
    model = load_model(path)
    ref = canon.match(Vx[upper], Vy, model, faces_y=Fy)
    own = canon.match(Vx[upper], Vy, canon.load_model("faust_r"), faces_y=Fy)
    assert (ref != own).mean() > 0.2
    for backend in ("torch", "numpy"):
        rc, _, err = run([part, b, "--out", tmp_path / backend, "--no-picture", "--model", path,
                          "--backend", backend], capsys)
        assert rc == 0, err
        assert (np.load(tmp_path / backend / "map.npy") == ref).mean() >= 0.999
