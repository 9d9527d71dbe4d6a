"""Synthetic humans from anny: exact template symmetry, determinism, remeshed test shapes."""
import numpy as np
import pytest

pytest.importorskip("anny")

from data_tools import prepare  # noqa: E402
from data_tools.cache import PreparedDataset  # noqa: E402
from data_tools.sources import anny as source  # noqa: E402
from data_tools.sources.anny import build_shape, default_cache_dir, template  # noqa: E402


@pytest.fixture(scope="module")
def cache_dir():
    return str(default_cache_dir())


def test_template_symmetry_is_an_exact_involution(cache_dir):
    V, F, sym, mismatch = template(cache_dir)
    n = len(V)
    assert n == 13348 and mismatch == 0.0 and F.shape == (26692, 3)
    assert np.array_equal(sym[sym], np.arange(n))
    assert (sym != np.arange(n)).sum() > 0.9 * n  # only the midline maps to itself
    np.testing.assert_allclose(V[sym] * [-1, 1, 1], V, atol=1e-12)


def test_symmetry_is_isometric_on_a_posed_shape(cache_dir):
    s = build_shape(3, "a", "train", 0, 1.0, (), 0.002, 5000, cache_dir)
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, s.n, (2, 500))
    P = s.points.astype(np.float64)
    # edge-length preservation of the symmetry: mirrored edges have the same length
    E = np.concatenate([s.faces[:, [0, 1]], s.faces[:, [1, 2]]])
    d = np.linalg.norm(P[E[:, 0]] - P[E[:, 1]], axis=1)
    ds = np.linalg.norm(P[s.sym[E[:, 0]]] - P[s.sym[E[:, 1]]], axis=1)
    assert np.median(np.abs(d - ds) / d) < 0.05
    # and the pose is not mirror-symmetric: reflecting does not give the shape back
    assert np.abs(P[s.sym] * [-1, 1, 1] - P).max() > 0.05
    assert i.size == j.size


def test_generation_is_deterministic(cache_dir):
    a = build_shape(5, "a", "train", 7, 1.0, (), 0.002, 5000, cache_dir)
    b = build_shape(5, "a", "train", 7, 1.0, (), 0.002, 5000, cache_dir)
    c = build_shape(5, "a", "train", 8, 1.0, (), 0.002, 5000, cache_dir)
    np.testing.assert_array_equal(a.points, b.points)
    assert np.abs(a.points - c.points).max() > 1e-3
    assert a.points.shape == (13348, 3) and np.isfinite(a.points).all()


def test_same_shapes_with_one_or_two_processes(tmp_path, cache_dir):
    names = {}
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}"
        prepare.main(["anny", "--out", str(out), "--count", "2", "--val-count", "0",
                      "--test-count", "0", "--seed", "3", "--cache-dir", cache_dir,
                      "--jobs", str(jobs), "--no-progress"])
        ds = PreparedDataset(out)
        names[jobs] = {n: ds.manifest["shapes"][n]["hash"] for n in ds.names()}
    assert names[1] == names[2]


def test_unwritable_cache_dir(tmp_path):
    (tmp_path / "f").write_text("not a folder")
    with pytest.raises(SystemExit, match="cache-dir"):
        prepare.main(["anny", "--out", str(tmp_path / "d"), "--cache-dir",
                      str(tmp_path / "f" / "cache")])


def test_prepare_anny_with_a_remeshed_test_shape(tmp_path, cache_dir):
    prepare.main(["anny", "--out", str(tmp_path / "d"), "--count", "2", "--val-count", "0",
                  "--test-count", "1", "--remesh-vertices", "2000", "--cache-dir", cache_dir,
                  "--no-progress", "--preview", str(tmp_path / "p.png")])
    ds = PreparedDataset(tmp_path / "d")
    assert ds.splits == {"train": ["anny_00000", "anny_00001"], "val": [], "test": ["anny_00002"]}
    t = ds.shape("anny_00002")
    assert 1000 < t.n < 3400 and t.corr.shape == (13348,)  # "about" 2000: one remesh pass
    assert t.corr.max() < t.n and t.ref_map.max() < 13348
    x = ds.shape("anny_00000")
    np.testing.assert_array_equal(x.corr, np.arange(13348))
    # the remeshed symmetry is an involution, close to the template's carried over
    assert np.array_equal(t.sym[t.sym], np.arange(t.n))
    assert (t.sym == np.arange(t.n)).mean() < 0.1
    _, _, sym_t, _ = template(cache_dir)
    P = t.points.astype(np.float64)
    d = np.linalg.norm(P[t.sym] - P[t.corr[sym_t[t.ref_map]]], axis=1)
    edge = np.linalg.norm(P[t.faces[:, 0]] - P[t.faces[:, 1]], axis=1).mean()
    assert np.median(d) < 1.5 * edge
    assert (tmp_path / "p.png").stat().st_size > 10_000
    assert ds.manifest["symmetry"]["method"] == "template-reflection"


@pytest.mark.parametrize("argv, message", [
    (["--count", "0"], "--count must be positive"),
    (["--fix", "wingspan=0.5"], "unknown phenotype 'wingspan'"),
    (["--fix", "age=2"], "must be in \\[0, 1\\]"),
    (["--val-count", "-1"], "must be >= 0"),
    (["--fix", "age"], "expected NAME=VALUE"),
])
def test_bad_parameters(tmp_path, argv, message, capsys):
    with pytest.raises(SystemExit, match=message):
        prepare.main(["anny", "--out", str(tmp_path / "d"), *argv])


def test_unwritable_folder(tmp_path):
    (tmp_path / "f").write_text("not a folder")
    with pytest.raises(SystemExit, match="cannot write"):
        prepare.main(["anny", "--out", str(tmp_path / "f" / "d")])


def test_joint_names_exist_in_the_rig(cache_dir):
    rig = source.body_model(cache_dir).bone_labels
    assert set(source.JOINT_LIMITS) <= set(rig)
