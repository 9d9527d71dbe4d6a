"""Shape and correspondence files: round-trips and one test per bad-input case."""
import warnings

import numpy as np
import pytest

from data_tools.io import (MeshWarning, ShapeFileError, read_baryc, read_mesh, read_points,
                           read_vts, write_baryc, write_mesh, write_points, write_vts)


@pytest.mark.parametrize("ext", [".off", ".ply", ".obj"])
def test_mesh_round_trip(tmp_path, icosphere, ext):
    V, F = icosphere
    path = tmp_path / f"m{ext}"
    write_mesh(path, V, F)
    V2, F2 = read_mesh(path)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    assert V2.shape == V.shape and np.array_equal(F2, F)
    np.testing.assert_allclose(V2, V, atol=1e-6)


@pytest.mark.parametrize("ext", [".ply", ".xyz", ".txt"])
def test_points_round_trip(tmp_path, icosphere, ext):
    P = icosphere[0]
    path = tmp_path / f"p{ext}"
    write_points(path, P)
    np.testing.assert_allclose(read_points(path), P, atol=1e-6)


def test_vts_round_trip(tmp_path):
    idx = np.array([0, 5, 3, 3, 9])
    write_vts(tmp_path / "a.vts", idx)
    assert (tmp_path / "a.vts").read_text().split() == ["1", "6", "4", "4", "10"]
    np.testing.assert_array_equal(read_vts(tmp_path / "a.vts", n_vertices=10, length=5), idx)


def test_baryc_round_trip(tmp_path):
    tri = np.array([0, 3, -1])
    w = np.array([[0.2, 0.3, 0.5], [1, 0, 0], [0.5, 0.5, 0]])
    write_baryc(tmp_path / "a.baryc_gt", tri, w)
    tri2, w2 = read_baryc(tmp_path / "a.baryc_gt", faces=np.zeros((4, 3)))
    np.testing.assert_array_equal(tri2, tri)
    np.testing.assert_allclose(w2, w)


def _off(tmp_path, text, name="bad.off"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD_OFF = "OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n"


def test_good_off_reads(tmp_path):
    V, F = read_mesh(_off(tmp_path, GOOD_OFF))
    assert V.shape == (4, 3) and F.shape == (2, 3)


@pytest.mark.parametrize("text, message", [
    ("", "empty file"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n", "truncated: header says 4 vertices"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n", "truncated: header says 2 faces"),
    ("OFF\n4 2 0\n0 0 0\nnan 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n", "NaN/inf"),
    ("OFF\n4 2 0\n0 0 0\ninf 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n", "NaN/inf"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 7\n", "out of range"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 2\n", "repeated vertex"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n2 0 0\n0 1 0\n3 0 1 2\n3 0 2 3\n", "zero area"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 2 1 0\n", "duplicate faces"),
    ("OFF\n0 0 0\n", "no vertices"),
    ("COFF\n4 2 0\n", "unsupported OFF variant"),
    ("hello\n", "not an OFF file"),
    ("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n", "unexpected values"),
])
def test_bad_off(tmp_path, text, message):
    path = _off(tmp_path, text)
    with pytest.raises(ShapeFileError, match=message) as info:
        read_mesh(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ShapeFileError, match="no such file"):
        read_mesh(tmp_path / "nope.off")


def test_unknown_format(tmp_path):
    p = tmp_path / "a.stl"
    p.write_text("solid")
    with pytest.raises(ShapeFileError, match="unknown mesh format"):
        read_mesh(p)


def test_truncated_ply(tmp_path, icosphere):
    V, F = icosphere
    write_mesh(tmp_path / "a.ply", V, F)
    data = (tmp_path / "a.ply").read_bytes()
    (tmp_path / "b.ply").write_bytes(data[: len(data) // 2])
    with pytest.raises(ShapeFileError, match="b.ply"):
        read_mesh(tmp_path / "b.ply")


def test_point_cloud_ply_is_not_a_mesh(tmp_path, icosphere):
    write_points(tmp_path / "p.ply", icosphere[0])
    with pytest.raises(ShapeFileError, match="no faces"):
        read_mesh(tmp_path / "p.ply")


def test_empty_cloud(tmp_path):
    p = tmp_path / "e.xyz"
    p.write_text("# nothing\n")
    with pytest.raises(ShapeFileError, match="empty point cloud"):
        read_points(p)


def test_cloud_nan(tmp_path):
    p = tmp_path / "n.xyz"
    p.write_text("0 0 0\n1 nan 0\n")
    with pytest.raises(ShapeFileError, match="NaN/inf"):
        read_points(p)


def test_cloud_short_row(tmp_path):
    p = tmp_path / "s.txt"
    p.write_text("0 0 0\n1 2\n")
    with pytest.raises(ShapeFileError, match="line 2"):
        read_points(p)


def test_multi_component_warns(tmp_path):
    text = ("OFF\n6 2 0\n0 0 0\n1 0 0\n0 1 0\n5 0 0\n6 0 0\n5 1 0\n3 0 1 2\n3 3 4 5\n")
    with pytest.warns(MeshWarning, match="2 connected components"):
        read_mesh(_off(tmp_path, text))


def test_non_manifold_warns(tmp_path):
    text = ("OFF\n5 3 0\n0 0 0\n1 0 0\n0 1 0\n0 -1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 1 4\n")
    with pytest.warns(MeshWarning, match="non-manifold"):
        read_mesh(_off(tmp_path, text))


def test_clean_mesh_does_not_warn(tmp_path, icosphere):
    write_mesh(tmp_path / "a.off", *icosphere)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_mesh(tmp_path / "a.off")


@pytest.mark.parametrize("text, kwargs, message", [
    ("1\n2\n3\n", {"length": 4}, "3 indices, expected 4"),
    ("1\n2\n11\n", {"n_vertices": 10}, "11 > 10"),
    ("0\n2\n3\n", {}, "1-based"),
    ("1\n2.5\n", {}, "not an integer"),
    ("1\nabc\n", {}, "not an index"),
    ("", {}, "empty file"),
    ("\n\n", {}, "no indices"),
])
def test_bad_vts(tmp_path, text, kwargs, message):
    p = tmp_path / "x.vts"
    p.write_text(text)
    with pytest.raises(ShapeFileError, match=message) as info:
        read_vts(p, **kwargs)
    assert "x.vts" in str(info.value)


@pytest.mark.parametrize("text, message", [
    ("1 0.5 0.5\n", "expected 'triangle w1 w2 w3'"),
    ("9 0.2 0.3 0.5\n", "triangle index 9 > 4"),
    ("1 0.2 0.3 0.9\n", "not barycentric"),
    ("1 nan 0.5 0.5\n", "NaN/inf"),
])
def test_bad_baryc(tmp_path, text, message):
    p = tmp_path / "x.baryc_gt"
    p.write_text(text)
    with pytest.raises(ShapeFileError, match=message):
        read_baryc(p, faces=np.zeros((4, 3)))


def _binary_ply(path, V, F, truncate=0):
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
    rec = np.zeros(len(F), np.dtype([("k", "u1"), ("i", "<i4", (3,))]))
    rec["k"], rec["i"] = 3, F
    data = head.encode() + V.astype("<f4").tobytes() + rec.tobytes()
    path.write_bytes(data[: len(data) - truncate])


def test_binary_ply(tmp_path, icosphere):
    V, F = icosphere
    _binary_ply(tmp_path / "b.ply", V, F)
    V2, F2 = read_mesh(tmp_path / "b.ply")
    np.testing.assert_allclose(V2, V, atol=1e-6)
    np.testing.assert_array_equal(F2, F)


def test_truncated_binary_ply(tmp_path, icosphere):
    _binary_ply(tmp_path / "t.ply", *icosphere, truncate=7)
    with pytest.raises(ShapeFileError, match="t.ply: truncated"):
        read_mesh(tmp_path / "t.ply")


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    """Files written through a temporary sibling end up with 0o666 less the umask, as a
    plain open() gives, not mkstemp's 0o600 (reports on a shared machine stay readable)."""
    import os
    import stat

    from data_tools.cache import atomic_write_json
    from data_tools.io import write_mesh

    mask = os.umask(0o022)
    os.umask(mask)
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    want = stat.S_IMODE(plain.stat().st_mode)
    assert want == 0o666 & ~mask
    atomic_write_json(tmp_path / "a" / "summary.json", {"mean": 1.0})
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    write_mesh(tmp_path / "m.off", V, np.array([[0, 1, 2]]))
    for p in (tmp_path / "a" / "summary.json", tmp_path / "m.off"):
        assert stat.S_IMODE(p.stat().st_mode) == want, p
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]      # no temporary left
