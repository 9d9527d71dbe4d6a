"""Partial shapes made from full meshes (``data_tools.partial``) and the SHREC'16 extra
training shapes cut from TOSCA_r poses (``prepare shrec16 --extra-tosca``).

The makers are checked on spheres, where the answer is known in closed form (which side of
a plane, which faces a camera sees behind an occluder). The extra shapes are checked on the
SHREC'16 stand-in of ``test_shrec16`` plus a TOSCA_r-like folder whose poses are the null
shapes bent and with their vertices permuted, so every ground-truth index and every symmetric
counterpart is known exactly.
"""
from pathlib import Path

import numpy as np
import pytest

from data_tools import partial as dp
from data_tools import prepare
from data_tools.cache import PreparedDataset
from data_tools.io import ShapeFileError, write_mesh
from data_tools.sources import tosca_partial
from data_tools.sources.toy import icosphere, reflection_symmetry
from test_shrec16 import CLASSES, _null, make_standin

BEND = 1.5   # pose k of the TOSCA_r stand-in: the null bent, z += k (BEND x^2 + LIFT)
LIFT = 0.6


def _sphere(subdivisions=3, centre=(0.0, 0.0, 0.0)):
    V, F = icosphere(subdivisions)
    return V + np.asarray(centre), F


# ----------------------------------------------------------------------------- makers

def test_side_cut_keeps_the_side_below_the_level():
    V, F = _sphere()
    area = dp.face_areas(V, F)
    keep = dp._side_cut(V, F, area, np.array([0.0, 0.0, 1.0]), 0.3)
    h = V[F].mean(axis=1)[:, 2]
    assert h[keep].max() <= h[~keep].min()                    # a plane separates them
    removed = area[~keep].sum() / area.sum()
    assert abs(removed - 0.3) <= area.max() / area.sum() + 1e-12


def test_plane_cut_is_one_piece_of_the_drawn_size():
    V, F = _sphere()
    area = dp.face_areas(V, F)
    for seed in range(5):
        keep = dp.plane_cut(V, F, np.random.default_rng(seed), fraction=(0.4, 0.4),
                            planes=(1, 1))
        assert abs(area[keep].sum() / area.sum() - 0.6) < 0.03
        assert (dp.largest_piece(V, F, keep) == keep).all()   # already one piece


def test_largest_piece_and_min_fraction():
    A, FA = _sphere(2)
    B, FB = _sphere(1, centre=(5.0, 0, 0))                    # a smaller, separate sphere
    V = np.vstack([A, B])
    F = np.vstack([FA, FB + len(A)])
    keep = np.ones(len(F), bool)
    big = dp.largest_piece(V, F, keep)
    assert big[:len(FA)].all() and not big[len(FA):].any()
    assert dp.largest_piece(V, F, keep, min_fraction=0.1).all()


def test_geodesic_holes_remove_about_the_drawn_area():
    V, F = _sphere(4)
    area = dp.face_areas(V, F)
    kept = [area[dp.geodesic_holes(V, F, np.random.default_rng(s), fraction=(0.2, 0.2),
                                   holes=(3, 3))].sum() / area.sum() for s in range(6)]
    # flat disks of 20 % in all; graph distances overestimate (smaller disks), overlaps and
    # whole boundary faces go the other way
    assert 0.7 < np.mean(kept) < 0.88, kept


def test_single_view_sees_the_near_hemisphere_and_not_behind_an_occluder():
    front, Ff = _sphere(3)
    back, Fb = _sphere(3)
    back = 2.0 * back + [0.0, 0.0, 5.0]                      # twice as large, behind it
    V = np.vstack([front, back])
    F = np.vstack([Ff, Fb + len(front)])
    seen = dp.single_view(V, F, [0.0, 0.0, 1.0], min_piece=0.0)   # looking along +z
    C = V[F].mean(axis=1)
    n_f = len(Ff)
    # the near sphere: seen faces are on its near (z < 0) half, most of that half is seen
    assert (C[:n_f][seen[:n_f]][:, 2] < 0.05).all()
    near_half = C[:n_f, 2] < -0.3
    assert seen[:n_f][near_half].mean() > 0.95
    # the far sphere: hidden behind the near one within its silhouette (radius 1), seen
    # around it
    r = np.linalg.norm(C[n_f:, :2], axis=1)
    front_b = C[n_f:, 2] < 5.0
    assert not seen[n_f:][front_b & (r < 0.9)].any()
    assert seen[n_f:][front_b & (r > 1.15) & (r < 1.6)].mean() > 0.9
    assert not seen[n_f:][~front_b].any()


def test_restrict_and_partial_symmetry():
    V, F = _sphere(3)
    sym = reflection_symmetry(V)
    keep = V[F].mean(axis=1)[:, 0] < 0.3                     # the right cap (x > 0.3) cut away
    P, PF, kept = dp.restrict(V, F, keep)
    np.testing.assert_array_equal(P, V[kept])
    np.testing.assert_array_equal(kept[PF], F[keep])
    s = dp.partial_symmetry_of(sym, kept, len(V))
    ok = s >= 0
    np.testing.assert_array_equal(kept[s[ok]], sym[kept[ok]])  # the true counterpart
    np.testing.assert_array_equal(s[s[ok]], np.flatnonzero(ok))  # an involution
    assert not ok[P[:, 0] < -0.45].any()                     # their mirror images are gone
    assert ok[np.abs(P[:, 0]) < 0.1].all()


def test_make_partial_kinds_and_errors():
    V, F = _sphere(3)
    area = dp.face_areas(V, F)
    for kind in dp.KINDS:
        keep = dp.make_partial(V, F, kind, np.random.default_rng(0))
        assert 0.1 <= area[keep].sum() / area.sum() < 0.95
    with pytest.raises(ValueError, match="kind must be one of"):
        dp.make_partial(V, F, "slice", np.random.default_rng(0))
    with pytest.raises(ValueError, match="keeping >= 99%"):
        dp.make_partial(V, F, "cuts", np.random.default_rng(0), min_area=0.99, tries=2)


# ----------------------------------------------------------------------------- extra shapes

def _write_vts(path, idx):
    Path(path).write_text("".join(f"{i + 1}\n" for i in idx))


def make_tosca_standin(root: Path):
    """A TOSCA_r-like folder for the stand-in's classes: ``CLS0`` is the null mesh itself,
    ``CLS1`` and ``CLS2`` the null bent (still x-symmetric) with its vertices permuted.
    Sample i = null vertex i. Returns {pose: position of null vertex v in the pose's order}."""
    (root / "off").mkdir(parents=True)
    (root / "corres").mkdir()
    where = {}
    for c, (cls, scale) in enumerate(CLASSES.items()):
        V, F, sym = _null(scale)
        n = len(V)
        for k in range(3):
            pose = f"{cls}{k}"
            order = np.arange(n) if k == 0 else np.random.default_rng(10 * c + k).permutation(n)
            W = V.copy()
            W[:, 2] += k * (BEND * W[:, 0] ** 2 + LIFT)       # keeps x -> -x
            pos = np.empty(n, np.int64)
            pos[order] = np.arange(n)                         # null vertex v is vertex pos[v]
            write_mesh(root / "off" / f"{pose}.off", W[order], pos[F])
            _write_vts(root / "corres" / f"{pose}.vts", pos)
            _write_vts(root / "corres" / f"{pose}.sym.vts", pos[sym])
            where[pose] = pos
        _write_vts(root / "corres" / f"{cls}_sampleID.vts", np.arange(n))
    return where


@pytest.fixture(scope="module")
def extra(tmp_path_factory):
    base = tmp_path_factory.mktemp("extra")
    shrec = base / "SHREC16_partial"
    make_standin(shrec)
    tosca = base / "TOSCA_r"
    where = make_tosca_standin(tosca)
    out = base / "prepared"
    prepare.main(["shrec16", "--root", str(shrec), "--out", str(out), "--no-progress",
                  "--null-symmetry", "none", "--extra-tosca", str(tosca),
                  "--extra-per-pose", "cuts=2,holes=1,view=1"])
    return PreparedDataset(out), where


def test_test_poses_are_left_out(extra):
    ds, _ = extra
    rec = ds.manifest["params"]["extra"]
    # the stand-in's test shapes (cuts_cat_shape_1, holes_dog_shape_2) are cut from the null
    # pose, which is pose 0 of each class; the bent poses are kept
    assert rec["poses_left_out"] == {"cat0": ["cuts_cat_shape_1"], "dog0": ["holes_dog_shape_2"]}
    assert rec["poses_used"] == ["cat1", "cat2", "dog1", "dog2"]
    gen = [n for n in ds.names("train") if n.startswith("gen_")]
    assert len(gen) == rec["shapes"] == 4 * 4
    assert not any(n.startswith("gen_") for s in ("val", "test", "target") for n in ds.names(s))
    assert ("gen_cuts_cat1_0", "null_cat") in ds.pairs("train")


def test_generated_ground_truth_and_symmetry_are_exact(extra):
    ds, where = extra
    for cls, scale in CLASSES.items():
        V, F, sym = _null(scale)
        null = ds.shape(f"null_{cls}")
        for name in ds.names("train"):
            if not name.startswith(f"gen_") or f"_{cls}" not in name:
                continue
            x = ds.shape(name)
            pose = name.split("_")[2]
            pos = where[pose]
            inv = np.empty_like(pos)
            inv[pos] = np.arange(len(pos))
            # which pose vertex each partial vertex is: the bent coordinates identify it
            W = V.copy()
            W[:, 2] += int(pose[-1]) * (BEND * W[:, 0] ** 2 + LIFT)
            from scipy.spatial import cKDTree
            d, null_vertex = cKDTree(W).query(x.points)
            assert d.max() < 1e-5
            np.testing.assert_array_equal(x.ref_map, null_vertex)   # partial -> null, exact
            assert x.corr.shape == null.corr.shape
            ok = x.corr >= 0
            np.testing.assert_array_equal(x.ref_map[x.corr[ok]], np.flatnonzero(ok))
            assert set(np.flatnonzero(ok)) == set(null_vertex)
            # symmetry: the true counterpart wherever it survived; where it was cut away,
            # -1 or (the SHREC'16 rule) a vertex within one median edge of where it was
            s = x.sym
            has = s >= 0
            np.testing.assert_array_equal(s[s[has]], np.flatnonzero(has))   # an involution
            lost = ~np.isin(sym[null_vertex], null_vertex)
            assert has[~lost].all(), name
            np.testing.assert_array_equal(null_vertex[s[~lost]], sym[null_vertex[~lost]])
            e = np.concatenate([x.faces[:, [0, 1]], x.faces[:, [1, 2]]])
            edge = np.median(np.linalg.norm(V[null_vertex[e[:, 0]]] - V[null_vertex[e[:, 1]]],
                                            axis=1))
            near = has & lost
            miss = np.linalg.norm(V[null_vertex[s[near]]] - V[sym[null_vertex[near]]], axis=1)
            assert (miss <= 1.5 * edge).all(), name


def test_generated_shapes_are_reproducible_and_skipped_on_rerun(extra, tmp_path):
    ds, _ = extra
    root = Path(ds.manifest["params"]["root"])
    tosca = Path(ds.manifest["params"]["extra"]["tosca_root"])
    a = tosca_partial.build_generated("gen_holes_dog2_0", str(tosca), "dog2", "dog", "holes",
                                      0, str(root / "null" / "dog.off"))
    b = ds.shape("gen_holes_dog2_0")
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.ref_map, b.ref_map)
    c = tosca_partial.build_generated("gen_holes_dog2_0", str(tosca), "dog2", "dog", "holes",
                                      1, str(root / "null" / "dog.off"))
    assert c.n != a.n or not np.array_equal(c.points, a.points)   # another seed, another draw


def test_extra_errors(tmp_path):
    with pytest.raises(ValueError, match="KIND=COUNT"):
        tosca_partial.parse_kinds("cuts=2,slices=1")
    assert tosca_partial.parse_kinds("cuts=3, view=1") == {"cuts": 3, "view": 1}
    (tmp_path / "off").mkdir()
    write_mesh(tmp_path / "off" / "cat1.off", *icosphere(1))
    with pytest.raises(ShapeFileError, match=r"cat0\.off.*pose 0 of class 'cat'"):
        tosca_partial.tosca_poses(tmp_path, ["cat"])
