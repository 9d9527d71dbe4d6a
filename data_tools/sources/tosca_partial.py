"""Extra SHREC'16 training shapes: partial shapes cut from TOSCA_r poses (``prepare shrec16
--extra-tosca TOSCA_R``).

SHREC'16's partial shapes were cut from TOSCA's poses, and TOSCA_r holds those poses (and a
few more) remeshed at ~5000 vertices, in the same frame and units: TOSCA_r's ``CLASS0`` is the
null shape's pose (median distance from its vertices to ``null/CLASS.off`` 0.2-0.4 units
against null edges of 1.4-2.9; wolf0 is the null mesh itself). So a TOSCA_r pose gives
partial shapes with an exact ground truth on the null shape:

- pose vertex v -> its nearest reference sample i (``ref_map`` of the vts reader) -> vertex
  ``corr_CLASS0[i]`` of the class's pose 0 -> the nearest null vertex (k-d tree). The
  distance of that last step is checked: a class whose pose 0 is not the null shape's pose
  (median distance above one null median edge) is an error;
- the partial shape's samples are null vertices, as for the real partial shapes
  (``ref_map`` = that null vertex; ``corr[j]`` = the partial vertex on null vertex j that is
  itself a sample vertex when one is, else the lowest; ``-1`` where none);
- its symmetry is built like a real partial shape's (:func:`.partial_truth.partial_symmetry`):
  G = each partial vertex's null vertex, S = the null vertex of the counterpart that the
  pose's ``.sym.vts`` gives its nearest sample; paired within ``--sym-threshold`` median
  edges into an involution, ``-1`` where the counterpart was cut away. (The vts reader's
  extended per-vertex symmetry was measured worse here: on michael9, through the null shape,
  its 90th-percentile mirror error at the samples is 9.9 units against 3.3 for the
  ``.sym.vts`` itself.)

**No test pose is used.** A TOSCA_r pose is *a test pose* when the median distance from a
test shape's vertices to it is below one median edge length of the class's null shape (the
shape was cut from it: on the real data the pose a partial shape came from is at 0-1.3
units, every other pose at 1.2 units or more, 2-15 typically); every test pose is left out,
31 of TOSCA_r's 76 by the nearest pose, 32 by this rule (michael0 too; all 3 wolf poses).
The poses kept and left out are in the manifest's ``params["extra"]``.

Kinds (:data:`data_tools.partial.KINDS`): ``cuts`` and ``holes`` as SHREC'16, ``view`` a
single depth-camera view (z up: the camera circles the vertical axis). Each generated shape is
``gen_KIND_POSE_K`` in split ``train``, with the pose's class; its draw is seeded by
``(seed, crc32(name))``.
"""
from __future__ import annotations

import re
import zlib
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..io import ShapeFileError, read_mesh, read_vts
from ..partial import KINDS, make_partial, median_edge, restrict
from ..shape import Shape, mesh_area
from .partial_truth import _null_cached, partial_symmetry, representatives
from .vts import build_shape

#: part of every generated shape's key: bump when the construction changes
GEN_VERSION = "tosca_partial v2"
UP_AXIS = 2   # TOSCA / SHREC'16: z up
_POSE = re.compile(r"^([a-z]+)(\d+)$")


def parse_kinds(text: str) -> dict[str, int]:
    """``"cuts=2,holes=2,view=1"`` -> ``{"cuts": 2, "holes": 2, "view": 1}`` (per pose)."""
    out = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        kind, _, count = part.partition("=")
        if kind not in KINDS or not count.isdigit():
            raise ValueError(f"--extra-per-pose {text!r}: expected KIND=COUNT,... with KIND "
                             f"in {KINDS}")
        out[kind] = int(count)
    return out


def tosca_poses(tosca_root: Path, classes) -> dict[str, list[str]]:
    """``{class: [pose names]}`` of ``TOSCA_R/off/*.off`` for the given classes (natural
    order); a class without a pose 0 is an error."""
    by: dict[str, list[str]] = {c: [] for c in classes}
    for p in sorted(Path(tosca_root, "off").glob("*.off")):
        m = _POSE.match(p.stem)
        if m and m.group(1) in by:
            by[m.group(1)].append(p.stem)
    for c, poses in by.items():
        poses.sort(key=lambda n: int(_POSE.match(n).group(2)))
        if f"{c}0" not in poses:
            raise ShapeFileError(Path(tosca_root, "off", f"{c}0.off"),
                                 f"missing: pose 0 of class {c!r} (the null shape's pose)")
    return by


def test_poses(tosca_root: Path, poses: dict, test_meshes: dict, null_edge: dict) -> dict:
    """``{pose: [test shapes]}`` for every pose some test shape was cut from: the median
    distance from the test shape's vertices (``test_meshes[name] = (cls, V)``) to the pose's
    vertices is below ``null_edge[cls]``."""
    trees = {}
    hits: dict[str, list[str]] = {}
    for name, (cls, V) in sorted(test_meshes.items()):
        for pose in poses.get(cls, []):
            if pose not in trees:
                trees[pose] = cKDTree(read_mesh(Path(tosca_root, "off", f"{pose}.off"),
                                                check_topology=False)[0])
            if float(np.median(trees[pose].query(V)[0])) < null_edge[cls]:
                hits.setdefault(pose, []).append(name)
    return hits


@lru_cache(maxsize=4)
def _pose_shape(tosca_root: str, pose: str, cls: str) -> Shape:
    return build_shape(pose, tosca_root, cls, "none")


@lru_cache(maxsize=8)
def _zero_to_null(tosca_root: str, cls: str, null_path: str) -> np.ndarray:
    """(n_zero,) int64: the nearest null vertex of each vertex of the class's pose 0 (once
    per class and process); ShapeFileError when pose 0 is not the null shape's pose."""
    Vn, _, Fn = _null_cached(null_path)
    edge = median_edge(Vn, Fn)
    zero = _pose_shape(tosca_root, f"{cls}0", cls)
    d, near = cKDTree(Vn).query(zero.points)
    if np.median(d) > edge:
        raise ShapeFileError(Path(tosca_root, "off", f"{cls}0.off"),
                             f"not the null shape's pose: median distance {np.median(d):.3g} "
                             f"to null/{cls}.off, above one null edge ({edge:.3g})")
    return near.astype(np.int64)


def null_vertex_map(tosca_root: str, pose: str, cls: str, null_path: str) -> np.ndarray:
    """(n_pose,) int64: the null vertex each vertex of TOSCA_r ``pose`` corresponds to
    (through the class's pose 0, see the module docstring)."""
    zero = _pose_shape(tosca_root, f"{cls}0", cls)
    shape = _pose_shape(tosca_root, pose, cls)
    sample_vertex = zero.corr[shape.ref_map]
    if (sample_vertex < 0).any():
        raise ShapeFileError(Path(tosca_root, "corres", f"{cls}0.vts"),
                             "a sample is missing on pose 0")
    return _zero_to_null(tosca_root, cls, null_path)[sample_vertex]


def build_generated(name: str, tosca_root: str, pose: str, cls: str, kind: str, seed: int,
                    null_path: str, threshold: float = 1.0) -> Shape:
    """One generated partial shape ``name`` (see the module docstring); ``threshold``: the
    symmetry's pairing radius in median edge lengths, as for the real partial shapes."""
    Vn = _null_cached(null_path)[0]
    full = _pose_shape(tosca_root, pose, cls)
    to_null = null_vertex_map(tosca_root, pose, cls, null_path)
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    V = full.points.astype(np.float64)
    keep = make_partial(V, full.faces, kind, rng, up_axis=UP_AXIS)
    P, PF, kept = restrict(V, full.faces, keep)
    gt = to_null[kept]
    is_sample = full.corr[full.ref_map[kept]] == kept      # the vertex is its sample's vertex
    corr = representatives(gt, is_sample.astype(np.float64), len(Vn))
    sym_path = Path(tosca_root, "corres", f"{pose}.sym.vts")
    sym = None
    if sym_path.is_file():
        counterpart = read_vts(sym_path, n_vertices=full.n, length=len(full.corr))
        G = Vn[gt].astype(np.float64)
        S = Vn[to_null[counterpart[full.ref_map[kept]]]].astype(np.float64)
        sym, _ = partial_symmetry(G, S, PF, threshold)
    return Shape(name=name, points=P.astype(np.float32), faces=PF, corr=corr, ref_map=gt,
                 sym=sym, area=mesh_area(P, PF), cls=cls)
