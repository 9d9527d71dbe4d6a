"""Parts of any prepared full dataset, each to be matched to the *other* whole shapes
(``python -m data_tools.prepare parts --from PREPARED --out DIR``).

From one split of a prepared folder with correspondences (FAUST_r, TOSCA_r, anny, toy), each
whole shape gives ``--per-shape`` seeded parts of every kind of ``--kinds``
(:data:`data_tools.partial.KINDS`: plane cuts, geodesic holes, one depth view), each keeping
a fraction of the whole's area drawn in ``--keep LO:HI`` (a draw outside the range is
redrawn). A part's vertices are a subset of its whole's (``kept`` (n',) int64, ascending:
part vertex i is whole vertex ``kept[i]``), so its ground truth is exact:

- ``corr`` (s,): the whole's sample vertices renumbered, ``-1`` where cut away;
- ``ref_map`` (n',): ``ref_map_whole[kept]``, so ``ground_truth_map(part, Y) ==
  ground_truth_map(whole, Y)[kept]`` for every shape Y of the dataset;
- ``sym`` (n',): the whole's symmetry restricted, ``-1`` where the counterpart is cut away.

The output holds the parts in the split's own name (``--split``, default ``test``; several
splits, ``train,val``, make training data with its validation split) and the whole shapes
of those splits, copied unchanged, in split ``whole`` (each one's source split in
``params["whole_origin"]``: a part is paired only with wholes of its own source split);
the wholes' geodesic files are symbolic links to the source folder's (with records of their
own in ``DIR/geodesics``), so ``--geodesics`` (default: the source's method) reuses them
instead of recomputing. The
manifest's pairing is ``"parts"`` (:meth:`data_tools.cache.PreparedDataset.pairs`): each part against every whole of
``whole`` except its own (within its class where the source pairs within classes);
split ``whole`` is paired as the source paired it, the same pairs whole. Each part's whole,
kind and kept-area fraction are in ``params["parts"]``.

The parts are drawn while planning (they are cheap next to geodesics; the manifest, written
from the plan, records each one's kept area): part ``WHOLE_KINDk`` from the seed
``(seed, crc32(name))``, so it does not depend on the other parts or on the split's order.
"""
from __future__ import annotations

import json
import os
import zlib
from functools import lru_cache, partial
from pathlib import Path

import numpy as np

from ..cache import (WHOLE_SPLIT, CacheError, PreparedDataset, atomic_write_json, input_key,
                     mesh_hash)
from ..geodesic_store import record_mesh
from ..partial import (KINDS, face_areas, geodesic_holes, make_partial, plane_cut, restrict,
                       partial_symmetry_of)
from ..shape import Shape, mesh_area
from . import Plan, ShapeTask

HELP = ("parts (plane cuts, holes, one depth view) of a prepared dataset's shapes, paired "
        "with the other whole shapes: a partial-view benchmark for any dataset")

#: part of every part's input key: bump when the construction changes
VERSION = "parts v1"
#: draws per part before giving up on the --keep range
TRIES = 200
_AXES = {"x": 0, "y": 1, "z": 2}


def add_arguments(parser) -> None:
    """Options of the parts source."""
    parser.add_argument("--from", dest="from_dir", required=True, type=Path,
                        help="the prepared full dataset to cut (read only)")
    parser.add_argument("--split", default="test",
                        help="the split whose shapes are cut; comma-separated for several "
                             "(train,val: training data with a validation split)")
    parser.add_argument("--kinds", default="cuts,holes",
                        help=f"comma-separated kinds of part, of {', '.join(KINDS)}")
    parser.add_argument("--keep", default="0.6:0.9", metavar="LO:HI",
                        help="fraction of the whole's area a part keeps, in (0, 1]")
    parser.add_argument("--per-shape", type=int, default=2,
                        help="parts of each kind per whole shape")
    parser.add_argument("--planes", type=int, default=1,
                        help="a cut is made by 1 to this many planes")
    parser.add_argument("--up", choices=("auto", "x", "y", "z"), default="auto",
                        help="vertical axis for the view kind's camera (auto: the source's "
                             "recorded frame, else z)")
    parser.add_argument("--seed", type=int, default=0)


def parse_kinds(text: str) -> list[str]:
    """``"cuts,holes"`` -> ``["cuts", "holes"]``; an unknown or repeated kind is an error."""
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds or len(set(kinds)) != len(kinds):
        raise ValueError(f"--kinds {text!r}: unknown kind {bad[0]!r}" if bad else
                         f"--kinds {text!r}: give each kind once, at least one")
    return kinds


def parse_keep(text: str) -> tuple[float, float]:
    """``"LO:HI"`` -> (lo, hi) with 0 < lo <= hi <= 1, else a ValueError naming the option."""
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--keep {text!r}: expected LO:HI, e.g. 0.6:0.8") from None
    if not (0 < lo <= hi <= 1):
        raise ValueError(f"--keep {text!r}: the kept fraction of the area must lie in "
                         "(0, 1], with LO <= HI")
    return lo, hi


def _draw_mask(V, F, kind: str, rng, target_removed: float, planes: int, up_axis: int):
    """(m,) bool, one draw of a part of ``kind`` removing about ``target_removed`` of the
    area (a view's area follows from its direction alone)."""
    r = float(np.clip(target_removed, 0.0, 0.95))
    if kind == "cuts":
        return plane_cut(V, F, rng, fraction=(r, r), planes=(1, planes))
    if kind == "holes":
        return geodesic_holes(V, F, rng, fraction=(r, r))
    return make_partial(V, F, "view", rng, up_axis=up_axis, min_area=0.0, tries=1)


def draw_part(V, F, kind: str, rng, keep: tuple, planes: int = 1, up_axis: int = 2,
              tries: int = TRIES):
    """One part of the mesh V (n, 3), F (m, 3) keeping a fraction of its area in ``keep``.

    Returns ``(mask (m,) bool, kept area fraction)``. Each draw aims at a fraction uniform
    in ``keep``; holes remove more or less than asked (graph radii, whole faces), so the
    aim is corrected by the last draw's ratio of removed to asked. ValueError after
    ``tries`` draws outside the range, naming the fractions met.
    """
    area = face_areas(V, F)
    total = area.sum()
    lo, hi = keep
    scale, met = 1.0, []
    for _ in range(tries):
        want = 1.0 - rng.uniform(lo, hi)
        mask = _draw_mask(V, F, kind, rng, want / scale, planes, up_axis)
        kept = float(area[mask].sum() / total)
        if lo <= kept <= hi:
            return mask, kept
        met.append(kept)
        if want / scale > 1e-6 and kept < 1.0:
            scale = float(np.clip((1.0 - kept) / (want / scale), 0.2, 5.0))
    raise ValueError(f"no {kind} part keeping {lo:.0%}-{hi:.0%} of the area in {tries} "
                     f"draws (they kept {min(met):.0%}-{max(met):.0%}); widen --keep")


def part_shape(whole: Shape, name: str, faces_kept: np.ndarray) -> Shape:
    """The part of ``whole`` made of its faces ``faces_kept`` (m',) int64, with the ground
    truth restricted (see the module docstring)."""
    mask = np.zeros(len(whole.faces), bool)
    mask[faces_kept] = True
    P, PF, kept = restrict(whole.points, whole.faces, mask)
    where = np.full(whole.n, -1, np.int64)
    where[kept] = np.arange(kept.size)
    c = np.asarray(whole.corr, np.int64)
    corr = np.where(c >= 0, where[np.maximum(c, 0)], -1)
    sym = None if whole.sym is None else partial_symmetry_of(whole.sym, kept, whole.n)
    return Shape(name=name, points=np.asarray(P, np.float32), faces=PF, corr=corr,
                 ref_map=np.asarray(whole.ref_map, np.int64)[kept], sym=sym,
                 area=mesh_area(P, PF), cls=whole.cls)


@lru_cache(maxsize=2)
def _source(root: str) -> PreparedDataset:
    # lock=False: the source is only read, and a reader mark would write into it
    return PreparedDataset(root, lock=False)


def build_part(src_root: str, whole: str, name: str, faces_kept: np.ndarray) -> Shape:
    """Task: the part ``name`` of the source's shape ``whole``."""
    return part_shape(_source(src_root).shape(whole), name, faces_kept)


def build_whole(src_root: str, name: str, out_root: str) -> Shape:
    """Task: the source's shape ``name`` unchanged; its geodesic file, where the source has
    one, is linked into ``out_root/geodesics`` with a record of the output's own, so that
    prepare's geodesic step finds it finished (a file that fails its check there is
    recomputed into the output, never into the source)."""
    src = _source(src_root)
    x = src.shape(name)
    g = src.manifest.get("geodesics") or {}
    if src.has_geodesics(name):
        rec = g["shapes"][name]
        own = {"mesh": mesh_hash(x.points, x.faces), "method": g["method"],
               "solver_version": int(g.get("solver_version", 1)),
               "store": "rows" if isinstance(rec, dict) else "full"}
        src_path = Path(src_root, "geodesics", f"{name}.npy")
        if isinstance(rec, dict):
            own.update(sources=rec["sources"], sha256=rec["sha256"])
        else:
            theirs = _read_json(src_path.with_suffix(".json"))
            if theirs.get("sha256") and theirs.get("mesh") == record_mesh(rec):
                own["sha256"] = theirs["sha256"]
        gdir = Path(out_root, "geodesics")
        gdir.mkdir(parents=True, exist_ok=True)
        link = gdir / f"{name}.npy"
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(src_path.resolve(), link)
        atomic_write_json(gdir / f"{name}.json", own)
    return Shape(name=name, points=x.points, faces=x.faces, corr=x.corr, ref_map=x.ref_map,
                 sym=x.sym, area=x.area, cls=x.cls)


def _read_json(path: Path) -> dict:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) else {}


def _open_source(args) -> PreparedDataset:
    """The source folder, checked: prepared, not the output, full shapes, the split there."""
    root = Path(args.from_dir)
    if not root.is_dir():
        raise ValueError(f"--from {root}: no such folder")
    try:
        src = PreparedDataset(root, lock=False)
    except CacheError as e:
        raise ValueError(f"--from {root}: {e}") from e
    if root.resolve() == Path(args.out).resolve():
        raise ValueError(f"--out {args.out}: the output folder is the source folder")
    if src.manifest.get("pairing") not in ("all", "class"):
        raise ValueError(f"--from {root}: pairing {src.manifest.get('pairing')!r}; parts are "
                         "cut from full shapes paired 'all' or 'class' (a 'target' folder "
                         "holds parts already)")
    for split in parse_splits(args.split):
        if split not in src.splits:
            raise ValueError(f"--split {split!r}: not a split of {root} (splits: "
                             f"{', '.join(sorted(src.splits))})")
        if any(src.shape(n).faces is None for n in src.names(split)):
            raise ValueError(f"--from {root}: split {split!r} holds point clouds; parts "
                             "need meshes")
    return src


def parse_splits(text: str) -> list[str]:
    """``"train,val"`` -> ``["train", "val"]``; a repeated split, none, or the output's own
    ``whole`` split is an error."""
    splits = [s.strip() for s in text.split(",") if s.strip()]
    if not splits or len(set(splits)) != len(splits) or WHOLE_SPLIT in splits:
        raise ValueError(f"--split {text!r}: give each split once, at least one, and not "
                         f"{WHOLE_SPLIT!r} (the output's split of whole shapes)")
    return splits


def _up_axis(args, src) -> int:
    up = args.up if args.up != "auto" else (src.manifest.get("frame") or {}).get("up", "z")
    return _AXES.get(up, 2)


def _part_tasks(args, src, root: str, w: str, split: str, kinds, keep, up: int):
    """The parts of the source's whole shape ``w`` (of ``split``): ``--per-shape`` of each
    kind, drawn here; yields ``(ShapeTask, manifest record)``."""
    x, h = src.shape(w), src.manifest["shapes"][w]["hash"]
    V = x.points.astype(np.float64)
    for kind in kinds:
        for k in range(args.per_shape):
            name = f"{w}_{kind}{k}"
            rng = np.random.default_rng([args.seed, zlib.crc32(name.encode())])
            try:
                mask, frac = draw_part(V, x.faces, kind, rng, keep, args.planes, up)
            except ValueError as e:
                raise ValueError(f"{name}: {e}") from None
            faces_kept = np.flatnonzero(mask).astype(np.int64)
            yield (ShapeTask(name=name, split=split, cls=x.cls,
                             key=input_key("parts", VERSION, h, faces_kept),
                             build=partial(build_part, root, w, name, faces_kept)),
                   {"whole": w, "kind": kind, "kept_area": frac})


def plan(args) -> Plan:
    """Plan the parts source: every whole shape of the split and its parts (drawn here)."""
    kinds, keep = parse_kinds(args.kinds), parse_keep(args.keep)
    if args.per_shape < 1 or args.planes < 1:
        raise ValueError(f"--per-shape and --planes must be >= 1, got {args.per_shape} "
                         f"and {args.planes}")
    src = _open_source(args)
    root, up = str(Path(args.from_dir).resolve()), _up_axis(args, src)
    g = src.manifest.get("geodesics") or {}
    if args.geodesics == "none" and g.get("method"):
        args.geodesics = g["method"]       # reuse the linked files rather than recompute
    tasks, splits, record, origin = [], {WHOLE_SPLIT: []}, {}, {}
    for split in parse_splits(args.split):
        splits[split] = []
        for w in src.names(split):
            tasks.append(ShapeTask(name=w, split=WHOLE_SPLIT, cls=src.shape_class(w),
                                   key=input_key("parts-whole", VERSION,
                                                 src.manifest["shapes"][w]["hash"]),
                                   build=partial(build_whole, root, w, str(Path(args.out)))))
            splits[WHOLE_SPLIT].append(w)
            origin[w] = split
            for task, rec in _part_tasks(args, src, root, w, split, kinds, keep, up):
                tasks.append(task)
                splits[split].append(task.name)
                record[task.name] = rec
    return Plan(tasks=tasks, splits=splits, pairing="parts",
                params={"from": root, "kinds": kinds, "keep_range": list(keep),
                        "whole_pairing": src.manifest.get("pairing"),
                        "whole_split": WHOLE_SPLIT, "source_command": src.manifest.get("command"),
                        "parts": record, "whole_origin": origin},
                symmetry=dict(src.manifest.get("symmetry") or {"method": "none"}),
                eval_splits=(WHOLE_SPLIT,), frame=dict(src.manifest.get("frame") or {}))


def kept_bin(fraction: float, width: float = 0.1) -> str:
    """The kept-area bin of a fraction in (0, 1]: ``"60-70%"`` (the upper end is open, 100%
    falls in the last bin)."""
    lo = min(int(np.floor(fraction / width + 1e-9)), int(round(1 / width)) - 1) * width
    return f"{round(lo * 100)}-{round((lo + width) * 100)}%"


def part_groupings(manifest: dict, sources) -> dict[str, list[str]]:
    """``{"kind": [...], "kept area": [...]}``: each pair's label, given its source shapes
    ``sources`` (one name per pair); empty when no source is a part."""
    parts = manifest.get("params", {}).get("parts", {})
    if not any(s in parts for s in sources):
        return {}
    return {"kind": [parts[s]["kind"] if s in parts else "whole" for s in sources],
            "kept area": [kept_bin(parts[s]["kept_area"]) if s in parts else "100%"
                          for s in sources]}
