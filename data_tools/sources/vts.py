"""Folders laid out as ``off/*.off`` + ``corres/*.vts`` (FAUST_r, TOSCA_r, and alike).

Layout (``../shared/datasets/README.md``): ``off/NAME.off``; ``corres/NAME.vts``, the
1-based vertex of NAME that is reference sample i (line i); optionally
``corres/NAME.sym.vts``, the 1-based vertex that is the left-right counterpart of sample i;
``corres/sampleID.vts`` or ``corres/CLASS_sampleID.vts`` name the reference sampling.

Sources:

- ``vts``: any such folder. With no ``--split-file`` every shape goes into one split ``test``.
  ``--classes prefix`` groups shapes by their name without trailing digits, and pairs are then
  evaluated within a class only.
- ``faust_r``: 000-079 train (the last 8 of them carved out as ``val``), 080-099 test;
  ``--split-file`` replaces the preset (e.g. all 80 in ``train`` for a final fit).
- ``tosca_r``: classes from the name prefix, correspondences only within a class; every shape
  in ``test`` (TOSCA_r has no learning split of its own).

The symmetry (``--symmetry``): ``given`` is the ``*.sym.vts`` on samples, extended to every
vertex through :func:`data_tools.symmetry.symmetry_from_samples` and made an exact
involution (one minimum-cost assignment on graph geodesics: each sample vertex paired near
its samples' given counterparts, every other vertex near its nearest sample's counterpart);
``intrinsic`` computes it from each mesh alone (:func:`data_tools.symmetry.intrinsic_symmetry`,
about 15 s per 5000-vertex mesh); ``none`` stores none; ``auto`` (default) takes ``given``
when every shape has a ``*.sym.vts`` and ``intrinsic`` when none has.
"""
from __future__ import annotations

import json
import re
from functools import partial
from pathlib import Path

import numpy as np

from ..cache import input_key
from ..io import ShapeFileError, read_mesh, read_vts
from ..shape import Shape, mesh_area, nearest_sample_map
from . import Plan, ShapeTask

# how the given sample symmetry becomes a per-vertex involution; part of every shape's input
# key, so a change here rebuilds the shapes (their geodesic matrices stay: same meshes)
# (v2: the default step became "fast", fixed_weight 0.75; the dense maps of v1 differ)
SYM_EXTENSION = "nearest-sample, geodesic assignment involution v2 (fast step, fixed_weight 0.75)"
GIVEN_METHODS = ("dense", "fast", "exact", "sparse")
# fast: measured on every FAUST_r / TOSCA_r shape, as good as dense against the given
# *.sym.vts, ~1.5 CPU s a shape instead of 10-140 s (docs/symmetry.md); dense: --given-method dense
DEFAULT_GIVEN_METHOD = "fast"
# the intrinsic method's version, part of the input key of the shapes whose symmetry it computes:
# bump it whenever intrinsic_symmetry's result changes
SYM_INTRINSIC = "intrinsic v5: sign/mixed-mode candidates, orientation-aware ZoomOut, assignment"
SYMMETRY_CHOICES = ("auto", "given", "intrinsic", "none")

HELP = "a folder of off/*.off + corres/*.vts (presets: faust_r, tosca_r)"
HELPS = {
    "vts": HELP,
    "faust_r": "FAUST_r: 000-071 train, 072-079 val, 080-099 test",
    "tosca_r": "TOSCA_r: 76 shapes, 8 classes from the name prefix, all in test",
}

PRESETS = {
    "vts": {"classes": "none", "val_count": 0},
    "faust_r": {"classes": "none", "val_count": 8,
                "frame": {"up": "y", "facing": "+z", "units": "FAUST_r's (about 1 unit tall)"}},
    "tosca_r": {"classes": "prefix", "val_count": 0},
}


def add_arguments(parser) -> None:
    """Options of the vts sources."""
    parser.add_argument("--root", required=True, type=Path,
                        help="the raw folder holding off/ and corres/")
    parser.add_argument("--split-file", type=Path, default=None,
                        help="JSON {split: [names]} in place of the preset split (vts: all "
                             "shapes in 'test'; faust_r: 000-071 train, 072-079 val, "
                             "080-099 test)")
    parser.add_argument("--classes", choices=["none", "prefix"], default=None,
                        help="group shapes into classes by name prefix (default per preset)")
    parser.add_argument("--symmetry", choices=SYMMETRY_CHOICES, default="auto",
                        help="self-symmetry maps: the given corres/*.sym.vts, computed from each "
                             "mesh (intrinsic, ~15 s a shape), or none; auto: given when every "
                             "shape has a .sym.vts, intrinsic when none has")
    parser.add_argument("--given-method", choices=GIVEN_METHODS, default=DEFAULT_GIVEN_METHOD,
                        help="how the given symmetry is made an exact involution "
                             "(data_tools.symmetry.symmetry_from_samples): fast (default; "
                             "candidates within 8 edges + auction, the fixed points re-paired "
                             "densely; ~1.5 CPU s a shape, docs/symmetry.md), dense assignment "
                             "(~10-140 s a shape; as accurate), exact (same optimum value, sparse "
                             "with a dual check), sparse (candidates within 6 edges, 3-6 s a "
                             "shape, errs ~2-6%% more against the given .sym.vts)")


def class_of(name: str) -> str:
    """Class of a shape from its name: the name without trailing digits (``cat10`` -> ``cat``)."""
    return re.sub(r"\d+$", "", name)


def _shape_names(root: Path) -> list[str]:
    off = root / "off"
    if not off.is_dir():
        raise ShapeFileError(root, "no off/ folder (expected off/*.off + corres/*.vts)")
    names = sorted(p.stem for p in off.glob("*.off"))
    if not names:
        raise ShapeFileError(off, "no .off files")
    return names


def _splits(source: str, names: list[str], split_file: Path | None) -> dict[str, list[str]]:
    if split_file is not None:
        try:
            splits = json.loads(Path(split_file).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ShapeFileError(split_file, f"unreadable split file ({e})") from e
        unknown = sorted({n for v in splits.values() for n in v} - set(names))
        if unknown:
            raise ShapeFileError(split_file, f"names not in off/: {unknown[:5]}")
        return {k: list(v) for k, v in splits.items()}
    if source == "faust_r":
        ids = {n: int(n.rsplit("_", 1)[-1]) for n in names}
        train = [n for n in names if ids[n] < 80]
        test = [n for n in names if ids[n] >= 80]
        k = PRESETS["faust_r"]["val_count"]
        return {"train": train[:-k], "val": train[-k:], "test": test}
    return {"test": list(names)}


def _sample_file(root: Path, cls: str) -> Path | None:
    for p in (root / "corres" / f"{cls}_sampleID.vts", root / "corres" / "sampleID.vts"):
        if p.is_file():
            return p
    return None


def build_shape(name: str, root: str, cls: str, symmetry: str = "given",
                given_method: str = DEFAULT_GIVEN_METHOD) -> Shape:
    """Read one shape of a vts folder (mesh, samples, symmetry) into a :class:`Shape`.

    symmetry: ``"given"`` (the ``*.sym.vts`` when present), ``"intrinsic"`` or ``"none"``;
    given_method: the involution step of the given symmetry (:data:`GIVEN_METHODS`).
    """
    from ..symmetry import intrinsic_symmetry, symmetry_from_samples

    root = Path(root)
    V, F = read_mesh(root / "off" / f"{name}.off")
    n = len(V)
    corr = read_vts(root / "corres" / f"{name}.vts", n_vertices=n)
    sample_file = _sample_file(root, cls)
    if sample_file is not None:
        ref_len = len(read_vts(sample_file))
        if ref_len != len(corr):
            raise ShapeFileError(root / "corres" / f"{name}.vts",
                                 f"{len(corr)} samples, but {sample_file.name} has {ref_len}")
    ref_map = nearest_sample_map(V, corr)
    sym = None
    sym_path = root / "corres" / f"{name}.sym.vts"
    if symmetry == "given" and sym_path.is_file():
        sym_samples = read_vts(sym_path, n_vertices=n, length=len(corr))
        sym = symmetry_from_samples(n, corr, sym_samples, ref_map, points=V, faces=F,
                                    method=given_method)
    elif symmetry == "intrinsic":
        try:
            sym = intrinsic_symmetry(V, F)
        except ValueError as e:  # e.g. a mesh in several pieces
            raise ShapeFileError(root / "off" / f"{name}.off",
                                 f"no intrinsic symmetry ({e}); prepare with --symmetry none "
                                 "or give corres/*.sym.vts") from e
    return Shape(name=name, points=V.astype(np.float32), faces=F, corr=corr, ref_map=ref_map,
                 sym=sym, area=mesh_area(V, F), cls=cls)


def _symmetry_method(root: Path, names: list[str], choice: str) -> str:
    """``--symmetry`` resolved for a folder: auto is given when every shape in ``names`` has
    a ``corres/NAME.sym.vts``, intrinsic when none has; a given choice needs every file."""
    missing = [n for n in names if not (root / "corres" / f"{n}.sym.vts").is_file()]
    if choice == "auto":
        if missing and len(missing) < len(names):
            raise ShapeFileError(root / "corres" / f"{missing[0]}.sym.vts",
                                 f"missing, while {len(names) - len(missing)} of the "
                                 f"{len(names)} shapes have a .sym.vts; add it, or choose "
                                 "--symmetry intrinsic (computed for every shape) or "
                                 "--symmetry none")
        return "intrinsic" if missing else "given"
    if choice == "given" and missing:
        raise ShapeFileError(root / "corres" / f"{missing[0]}.sym.vts",
                             f"missing ({len(missing)} of the {len(names)} shapes lack "
                             "one); --symmetry given needs a .sym.vts for every shape")
    return choice


def _file_bytes(*paths: Path) -> list[bytes]:
    return [p.read_bytes() if p.is_file() else b"" for p in paths]


def plan(args) -> Plan:
    """Plan a vts-folder source: one task per ``off/*.off``."""
    source = args.source
    preset = PRESETS[source]
    root = Path(args.root).resolve()
    classes = args.classes or preset["classes"]
    names = _shape_names(root)
    splits = _splits(source, names, getattr(args, "split_file", None))
    split_of = {n: s for s, ns in splits.items() for n in ns}
    params = {"root": str(root), "classes": classes, "splits": "preset" if args.split_file is None
              else str(args.split_file)}
    method = _symmetry_method(root, [n for n in names if n in split_of],
                              getattr(args, "symmetry", "auto"))
    params["symmetry"] = method
    given_method = getattr(args, "given_method", DEFAULT_GIVEN_METHOD)
    if given_method not in GIVEN_METHODS:
        raise ValueError(f"--given-method {given_method!r}: one of {GIVEN_METHODS}")
    how = {"given": SYM_EXTENSION, "intrinsic": SYM_INTRINSIC, "none": "none"}[method]
    if method == "given" and given_method != DEFAULT_GIVEN_METHOD:
        how += f" ({given_method})"           # other maps: another input key
        params["given_method"] = given_method
    tasks = []
    for name in names:
        if name not in split_of:
            continue
        cls = class_of(name) if classes == "prefix" else ""
        c = root / "corres"
        inputs = [root / "off" / f"{name}.off", c / f"{name}.vts"]
        files = _file_bytes(*inputs, *([c / f"{name}.sym.vts"] if method == "given" else []))
        key = input_key(source, name, cls, how, *files)
        tasks.append(ShapeTask(name=name, split=split_of[name], key=key, cls=cls,
                               build=partial(build_shape, name, str(root), cls, method,
                                             given_method)))
    symmetry = {
        "given": {"method": "given", "from": "corres/*.sym.vts",
                  "extension": "each vertex takes the counterpart of its nearest sample; then "
                               "one minimum-cost assignment on graph geodesics pairs the "
                               "vertices into an exact involution, sample vertices near "
                               "their samples' given counterparts, the others near that "
                               "extended counterpart",
                  "assignment": given_method},
        "intrinsic": {"method": "intrinsic", "version": SYM_INTRINSIC,
                      "how": "data_tools.symmetry.intrinsic_symmetry on each mesh alone: an "
                             "orientation-reversing functional map refined to an exact "
                             "vertex involution"},
        "none": {"method": "none"},
    }[method]
    return Plan(tasks=tasks, splits=splits, pairing="class" if classes == "prefix" else "all",
                params=params, symmetry=symmetry,
                eval_splits=tuple(s for s in ("val", "test") if s in splits),
                frame=dict(PRESETS[source].get("frame", {})))
