"""python -m canon match: the NumPy paths that replaced numba in a command-line run, against
the numba paths they replaced, results asserted identical.

    PYTHONPATH=. pytest benchmarks/test_bench_match.py --benchmark-group-by=group \
        --benchmark-columns=min,mean,rounds

- nearest neighbours of two FAUST_r-sized embeddings (5000 x 5000, k = 50) in a *fresh
  process*, as one ``canon match`` run meets them: numba (import, kernel-cache load, search)
  vs :func:`canon.matching.neighbors.nearest_neighbors_numpy` (NumPy only); and the same searches
  warm, in this process, where numba's kernel is the faster one;
- match.png's rasteriser on a FAUST_r-like mesh (an ellipsoid, 10k faces) in a fresh process:
  the numba z-buffer (import, cache load, draw) vs the NumPy one;
- the embedding network: a whole ``python -m canon match`` of a FAUST_r pair (080 -> 081;
  two ellipsoids without the dataset) in a fresh process with ``--backend torch`` vs
  ``--backend numpy`` (:mod:`canon.nets.numpy_forward`, no torch import), maps asserted to agree
  on >= 99.9% of the vertices; and one 5000-point embedding warm (torch's forward vs the
  NumPy one, imports paid), asserted equal within 2e-5. The NumPy row's ``extra_info``
  holds ``ratio_vs_torch`` (its min over torch's, same run);
- the backbones: the same command with the PointNet ``faust_r`` (no 3D frame) and with the
  DiffusionNet ``faust_r_dn``, whose run computes both meshes' operators
  (``ratio_vs_pointnet``);
- partial ZoomOut: one SHREC'16 cut matched to its null shape with `--refine none` and
  `--refine partial` (``ratio_vs_nearest``; skipped without the dataset).
- test-time adaptation: the FAUST_r pair matched by ``synthetic_dn`` with ``--adapt 0`` and
  ``--adapt 60`` (``ratio_vs_nearest``).

``extra_info`` records ``loadavg_1min`` (the machine is shared); compare the two rows of a
group (the ratio), not absolute times.
"""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
N, M, K = 5000, 5001, 50
NN_GROUP = f"match: nearest neighbours {N}x{M} k={K}"


@pytest.fixture(scope="module")
def embeddings(tmp_path_factory):
    """Two FAUST_r-sized embeddings (random, seeded) saved for the fresh processes."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((N, K)).astype(np.float32)
    B = rng.standard_normal((M, K)).astype(np.float32)
    root = tmp_path_factory.mktemp("emb")
    np.save(root / "A.npy", A)
    np.save(root / "B.npy", B)
    return root, A, B


_NN_CODE = {
    "numba": "from canon.matching.neighbors import nearest_neighbors as nn",
    "numpy": "from canon.matching.neighbors import nearest_neighbors_numpy as nn",
}


def _fresh(code: str) -> None:
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO,
                   env={**os.environ, "PYTHONPATH": str(REPO)})


def _record(benchmark, group, fn, rounds):
    benchmark.group = group
    benchmark.extra_info["loadavg_1min"] = os.getloadavg()[0]
    return benchmark.pedantic(fn, rounds=rounds, iterations=1, warmup_rounds=1)


@pytest.mark.parametrize("path", ["numba", "numpy"])
def test_nn_in_a_fresh_process(benchmark, embeddings, path, tmp_path):
    """What one ``canon match`` run pays for its search: import, (cache load,) search."""
    root, A, B = embeddings
    out = tmp_path / "out.npy"
    code = (f"import numpy as np\n{_NN_CODE[path]}\n"
            f"np.save({str(out)!r}, nn(np.load({str(root / 'A.npy')!r}), "
            f"np.load({str(root / 'B.npy')!r})))")
    _record(benchmark, NN_GROUP + ", fresh process (python + numpy start included)",
            lambda: _fresh(code), rounds=3)
    from canon.matching.neighbors import nearest_neighbors

    np.testing.assert_array_equal(np.load(out), nearest_neighbors(A, B))


@pytest.mark.parametrize("path", ["numba", "numpy"])
def test_nn_warm(benchmark, embeddings, path):
    """The same searches in a process that has paid the imports (numba's kernel wins)."""
    from canon.matching.neighbors import nearest_neighbors_numpy
    from canon.matching.neighbors import nearest_neighbors

    _, A, B = embeddings
    fn = nearest_neighbors if path == "numba" else nearest_neighbors_numpy
    got = _record(benchmark, NN_GROUP + ", warm", lambda: fn(A, B), rounds=5)
    np.testing.assert_array_equal(got, nearest_neighbors(A, B))


def _ellipsoid_mesh(n_lat=70, n_lon=72):
    """A body-sized ellipsoid, about FAUST_r's size: 10k faces."""
    th = np.linspace(0, np.pi, n_lat + 2)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    V = np.stack([0.25 * np.sin(T) * np.cos(P), 0.85 * np.cos(T) + 0.9,
                  0.15 * np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    F = []
    for i in range(n_lat - 1):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            F += [[a, a + n_lon, b + n_lon], [a, b + n_lon, b]]
    return V, np.array(F, np.int64)


_RASTER_CODE = {
    "numba": ("from benchmarks.test_bench_match import numba_raster_kernels\n"
              "from canon.pictures import render\n"
              "tri, pts = numba_raster_kernels()\n"
              "render._raster_triangles, render._raster_points = tri, pts\n"),
    "numpy": "from canon.pictures import render\n",
}


@pytest.mark.parametrize("path", ["numba", "numpy"])
def test_picture_in_a_fresh_process(benchmark, path, tmp_path):
    """match.png's panel of a 10k-face mesh: the numba z-buffer (import, cache load, draw)
    against the NumPy one; the two images are asserted identical."""
    V, F = _ellipsoid_mesh()
    np.save(tmp_path / "V.npy", V)
    np.save(tmp_path / "F.npy", F)
    out = tmp_path / "img.npy"
    code = ("import numpy as np\n" + _RASTER_CODE[path]
            + f"V, F = np.load({str(tmp_path / 'V.npy')!r}), np.load({str(tmp_path / 'F.npy')!r})\n"
            + f"np.save({str(out)!r}, render.render_panel(V, F, (V - V.min(0)) / np.ptp(V, 0)))")
    _record(benchmark, "match: match.png panel, 10k faces, fresh process", lambda: _fresh(code),
            rounds=3)
    from canon.pictures import render

    img = np.load(out)
    np.testing.assert_array_equal(img, render.render_panel(V, F, (V - V.min(0)) / np.ptp(V, 0)))
    assert (img < 250).any(-1).mean() > 0.2


_RASTER = None


def numba_raster_kernels():
    """The numba z-buffer rasteriser canon.cli.match used before (kept here as the
    reference: same pictures, bit for bit)."""
    global _RASTER
    if _RASTER is None:
        import numba

        @numba.njit(cache=True)
        def triangles(xy, z, faces, col, shade, img, zbuf):
            h, w = zbuf.shape
            for t in range(faces.shape[0]):
                a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
                ax, ay, bx, by, cx, cy = xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1]
                area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
                if abs(area) < 1e-12:
                    continue
                x0 = max(int(min(ax, bx, cx)), 0)
                x1 = min(int(max(ax, bx, cx)) + 1, w - 1)
                y0 = max(int(min(ay, by, cy)), 0)
                y1 = min(int(max(ay, by, cy)) + 1, h - 1)
                for py in range(y0, y1 + 1):
                    for px in range(x0, x1 + 1):
                        fx, fy = px + 0.5, py + 0.5
                        w0 = ((bx - fx) * (cy - fy) - (by - fy) * (cx - fx)) / area
                        w1 = ((cx - fx) * (ay - fy) - (cy - fy) * (ax - fx)) / area
                        w2 = 1.0 - w0 - w1
                        if w0 < -1e-6 or w1 < -1e-6 or w2 < -1e-6:
                            continue
                        d = w0 * z[a] + w1 * z[b] + w2 * z[c]
                        if d > zbuf[py, px]:
                            zbuf[py, px] = d
                            for k in range(3):
                                v = shade[t] * (w0 * col[a, k] + w1 * col[b, k] + w2 * col[c, k])
                                img[py, px, k] = min(max(v, 0.0), 1.0)

        @numba.njit(cache=True)
        def points(xy, z, col, r, img, zbuf):
            h, w = zbuf.shape
            for i in range(xy.shape[0]):
                cx, cy = int(xy[i, 0]), int(xy[i, 1])
                for py in range(max(cy - r, 0), min(cy + r, h - 1) + 1):
                    for px in range(max(cx - r, 0), min(cx + r, w - 1) + 1):
                        if z[i] > zbuf[py, px]:
                            zbuf[py, px] = z[i]
                            for k in range(3):
                                img[py, px, k] = col[i, k]

        _RASTER = (triangles, points)
    return _RASTER


# ----------------------------------------------------------------------------- embedding

_MIN = {}


def _faust_pair(tmp_path):
    from conftest import dataset_path

    root = dataset_path("FAUST_r")
    if root is not None:
        a, b = root / "off" / "tr_reg_080.off", root / "off" / "tr_reg_081.off"
        return a, b
    from data_tools.io import write_mesh

    V, F = _ellipsoid_mesh()
    write_mesh(tmp_path / "a.off", V, F)
    write_mesh(tmp_path / "b.off", V * [1.1, 0.95, 1.0] + [0.0, 0.02, 0.0], F)
    return tmp_path / "a.off", tmp_path / "b.off"


def _ratio(benchmark, group, path):
    _MIN[(group, path)] = benchmark.stats.stats.min
    if path == "numpy" and (group, "torch") in _MIN:
        benchmark.extra_info["ratio_vs_torch"] = _MIN[(group, "numpy")] / _MIN[(group, "torch")]


def _time_command(benchmark, group, cmd, row, base, ratio_key):
    """Time ``cmd`` (a fresh ``python -m canon ...`` process) as row ``row`` of ``group``;
    once the ``base`` row has run, record ``ratio_key``: this row's min over base's."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    _record(benchmark, group, lambda: subprocess.run(cmd, check=True, cwd=REPO, env=env,
                                                     capture_output=True), rounds=2)
    _MIN[(group, row)] = benchmark.stats.stats.min
    if row != base and (group, base) in _MIN:
        benchmark.extra_info[ratio_key] = _MIN[(group, row)] / _MIN[(group, base)]


def _time_match(benchmark, group, a, b, out, options, row, base, ratio_key):
    """Time ``python -m canon match A B --out OUT --no-picture OPTIONS`` as row ``row`` of
    ``group`` (:func:`_time_command`), then check that it wrote one target index per
    source vertex."""
    from data_tools.io import read_mesh

    cmd = [sys.executable, "-m", "canon", "match", str(a), str(b), "--out", str(out),
           "--no-picture", *options]
    _time_command(benchmark, group, cmd, row, base, ratio_key)
    assert np.load(out / "map.npy").shape == (len(read_mesh(a)[0]),)


@pytest.fixture(scope="module")
def pair_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("pair")


@pytest.mark.parametrize("path", ["torch", "numpy"])
def test_match_command_in_a_fresh_process(benchmark, path, pair_dir):
    """One ``python -m canon match A B --no-picture`` run, whole (Python start, imports,
    model, read, embed, search, write), with each backend."""
    root = pair_dir
    a, b = _faust_pair(root)
    out = root / path
    cmd = [sys.executable, "-m", "canon", "match", str(a), str(b), "--out", str(out),
           "--no-picture", "--backend", path]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    group = "match: python -m canon match, one FAUST_r pair, --no-picture, fresh process"
    _record(benchmark, group, lambda: subprocess.run(cmd, check=True, cwd=REPO, env=env,
                                                     capture_output=True), rounds=2)
    _ratio(benchmark, group, path)
    other = root / ("torch" if path == "numpy" else "numpy")
    if (other / "map.npy").is_file():
        assert (np.load(out / "map.npy") == np.load(other / "map.npy")).mean() >= 0.999


@pytest.mark.parametrize("model", ["faust_r", "faust_r_dn"])
def test_match_command_by_backbone(benchmark, model, pair_dir):
    """One ``python -m canon match A B --model M --no-picture`` run, whole, with the PointNet
    ``faust_r`` (without its 3D frame, which would run ``faust_r_dn`` too) against the
    DiffusionNet ``faust_r_dn``, whose run includes both meshes' operators. The DiffusionNet
    row's ``extra_info`` holds ``ratio_vs_pointnet``."""
    a, b = _faust_pair(pair_dir)
    options = ["--model", model] + (["--no-intrinsic-frame"] if model == "faust_r" else [])
    group = "match: python -m canon match, one FAUST_r pair, PointNet vs DiffusionNet, fresh process"
    _time_match(benchmark, group, a, b, pair_dir / f"model_{model}", options, model, "faust_r",
                "ratio_vs_pointnet")


@pytest.mark.parametrize("path", ["torch", "numpy"])
def test_embed_warm(benchmark, path, tmp_path):
    """One 5000-point FAUST_r shape embedded by a loaded model (imports paid)."""
    import canon
    from canon.nets import numpy_forward
    from data_tools.io import read_mesh

    P = read_mesh(_faust_pair(tmp_path)[0])[0].astype(np.float32)
    ref = canon.matching.api.embed_chunked(canon.load_model("faust_r"), P)
    if path == "torch":
        model = canon.load_model("faust_r")
        fn = lambda: canon.matching.api.embed_chunked(model, P)  # noqa: E731
    else:
        model = numpy_forward.load_model("faust_r")
        fn = lambda: model.embed(P)  # noqa: E731
    group = "match: embed 5000 points (faust_r), warm"
    got = _record(benchmark, group, fn, rounds=5)
    _ratio(benchmark, group, path)
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-5)


@pytest.mark.parametrize("refine", ["none", "partial"])
def test_partial_refinement_of_a_shrec16_pair(benchmark, refine, pair_dir):
    """One ``python -m canon match PART WHOLE --model shrec16_partial --refine R`` run,
    whole, on a SHREC'16 cut (cuts_horse_shape_1) and its null shape (horse, 10000
    vertices; the null cat's duplicate faces are refused by the reader): nearest neighbour
    alone against partial ZoomOut, whose run adds both meshes' eigenbases and the
    refinement. The refined row's ``extra_info`` holds
    ``ratio_vs_nearest``. Skipped without the dataset."""
    from conftest import dataset_path

    root = dataset_path("SHREC16_partial")
    if root is None:
        pytest.skip("SHREC16_partial is not in ../shared/datasets")
    a, b = root / "cuts" / "cuts_horse_shape_1.off", root / "null" / "horse.off"
    group = "match: python -m canon match, one SHREC'16 cut -> null, --refine none vs partial"
    _time_match(benchmark, group, a, b, pair_dir / f"shrec16_{refine}",
                ["--model", "shrec16_partial", "--refine", refine], refine, "none",
                "ratio_vs_nearest")


@pytest.mark.parametrize("adapt", ["0", "60"])
def test_adapted_match_of_a_faust_r_pair(benchmark, adapt, pair_dir):
    """One ``python -m canon match A B --model synthetic_dn --adapt STEPS`` run, whole, on
    the FAUST_r pair: nearest neighbours of the shipped network (``0``) against 60 steps of
    test-time adaptation of its output layer on the pair (``canon.matching.adapt``, the
    default sizes). The adapted row's ``extra_info`` holds ``ratio_vs_nearest``."""
    a, b = _faust_pair(pair_dir)
    group = "match: python -m canon match, one FAUST_r pair, synthetic_dn, --adapt 0 vs 60"
    _time_match(benchmark, group, a, b, pair_dir / f"adapt_{adapt}",
                ["--model", "synthetic_dn", "--adapt", adapt], adapt, "0", "ratio_vs_nearest")
