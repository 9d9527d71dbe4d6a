"""``python -m data_tools.merge --out C A B [...]``: one prepared dataset made of several.

Training takes one prepared folder (``--data``); to train on the union of several (e.g. the
default synthetic humans and a set drawn from another pose mixture,
``prepare anny --families stand=1``), merge them. Nothing is copied: ``C/shapes/NAME.npz``
(and ``C/geodesics/NAME.npy``) are symbolic links to the inputs' files, so the merged folder
costs no disk and the inputs must stay where they are. The inputs' content hashes are kept
in the manifest, so :class:`~data_tools.cache.PreparedDataset` checks every shape as usual.

Rules:

- every input has the same ``source`` and ``pairing``, and, where the inputs record them,
  the same reference sampling (``params["topology"]`` and ``params["template_vertices"]`` for
  anny): correspondences across inputs must mean the same thing; a mismatch is an error;
- shape names get a per-input prefix (``--prefix``; default none for the first input and
  ``FOLDERNAME_`` for the others), and clashing names are an error;
- each split of C is the concatenation of the inputs' splits, in input order;
- geodesic matrices are linked where an input has them, if every input that has any used the
  same method; the manifest records the first such input's record.
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from .cache import FolderBusy, PreparedDataset, atomic_write_json, writer_lock

#: manifest params that must agree across inputs when present (the reference sampling)
SAMPLING_KEYS = ("topology", "template_vertices", "reference_sampling")


class MergeError(ValueError):
    """Inputs that cannot be merged (names the folder and the problem)."""


def _params(ds: PreparedDataset) -> dict:
    p = ds.manifest.get("params", {})
    if isinstance(p, str):  # older manifests store params as text
        return {}
    return p


def _check_compatible(sets: list[PreparedDataset]) -> None:
    first = sets[0]
    for ds in sets[1:]:
        for key in ("source", "pairing"):
            a, b = first.manifest.get(key), ds.manifest.get(key)
            if a != b:
                raise MergeError(f"{ds.root}: {key} {b!r} differs from {first.root}'s {a!r}")
        pa, pb = _params(first), _params(ds)
        for key in SAMPLING_KEYS:
            if key in pa and key in pb and pa[key] != pb[key]:
                raise MergeError(f"{ds.root}: params[{key!r}] {pb[key]!r} differs from "
                                 f"{first.root}'s {pa[key]!r} (correspondences would not agree)")


def _link(src: Path, dst: Path) -> None:
    if not src.is_file():
        raise MergeError(f"{src}: missing (the input folder is incomplete)")
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    os.symlink(src.resolve(), dst)


def merge(inputs, out, prefixes=None, command: str | None = None) -> PreparedDataset:
    """Write the merged prepared folder ``out`` from the folders ``inputs`` (see the module
    docstring for the rules); ``prefixes``: one name prefix per input (default: ``""`` for
    the first, ``FOLDERNAME_`` for the others). Returns the merged dataset."""
    inputs = [Path(p) for p in inputs]
    if len(inputs) < 2:
        raise MergeError("merge needs at least two input folders")
    sets = [PreparedDataset(p) for p in inputs]
    if prefixes is None:
        prefixes = [""] + [f"{p.resolve().name}_" for p in inputs[1:]]
    if len(prefixes) != len(inputs):
        raise MergeError(f"{len(prefixes)} prefixes for {len(inputs)} inputs")
    _check_compatible(sets)
    out = Path(out)
    if out.resolve() in [p.resolve() for p in inputs]:
        raise MergeError(f"{out}: the output folder is one of the inputs")
    with writer_lock(out, command or "python -m data_tools.merge"):
        _write_merged(sets, prefixes, out, command)
    return PreparedDataset(out)


def _write_merged(sets: list[PreparedDataset], prefixes, out: Path, command) -> None:
    """The links and the manifest of the merged folder ``out`` (under its writer lock)."""
    (out / "shapes").mkdir(parents=True, exist_ok=True)
    shapes, splits, geo_shapes, geo_record = {}, {}, {}, None
    for ds, prefix in zip(sets, prefixes):
        rename = {name: prefix + name for name in ds.names()}
        for name, new in rename.items():
            if new in shapes:
                raise MergeError(f"{ds.root}: shape name {new!r} is already taken by an earlier "
                                 "input (give --prefix)")
            shapes[new] = dict(ds.manifest["shapes"][name])
            _link(ds.root / "shapes" / f"{name}.npz", out / "shapes" / f"{new}.npz")
        for split, names in ds.splits.items():
            splits.setdefault(split, []).extend(rename[n] for n in names)
        g = ds.manifest.get("geodesics")
        if g:
            record = {k: v for k, v in g.items() if k != "shapes"}
            if geo_record is None:
                geo_record = record
            elif (record.get("method"), record.get("solver_version")) != (
                    geo_record.get("method"), geo_record.get("solver_version")):
                raise MergeError(f"{ds.root}: geodesics by {record.get('method')!r} differ from "
                                 f"the earlier inputs' {geo_record.get('method')!r}")
            (out / "geodesics").mkdir(exist_ok=True)
            for name, rec in g.get("shapes", {}).items():
                if ds.has_geodesics(name):
                    _link(ds.root / "geodesics" / f"{name}.npy",
                          out / "geodesics" / f"{rename[name]}.npy")
                    geo_shapes[rename[name]] = rec
    first = sets[0].manifest
    manifest = {k: first[k] for k in ("format_version", "source", "pairing") if k in first}
    manifest.update({
        "params": first.get("params", {}),
        "command": command or "python -m data_tools.merge",
        "merged_from": [{"root": str(ds.root.resolve()), "prefix": prefix,
                         "command": ds.manifest.get("command"), "params": ds.manifest.get("params"),
                         "symmetry": ds.manifest.get("symmetry"), "shapes": len(ds.names())}
                        for ds, prefix in zip(sets, prefixes)],
        "splits": splits,
        "symmetry": first.get("symmetry"),
        "shapes": shapes,
    })
    frames = [ds.manifest.get("frame") for ds in sets]
    if frames[0] and all(f == frames[0] for f in frames):
        manifest["frame"] = dict(frames[0])  # the inputs agree on up axis and units
    if geo_record is not None:
        manifest["geodesics"] = dict(geo_record, shapes=geo_shapes)
    atomic_write_json(out / "manifest.json", manifest)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m data_tools.merge",
                                description=__doc__.split("\n")[0].split(": ", 1)[-1])
    p.add_argument("inputs", nargs="+", type=Path, help="prepared folders (two or more)")
    p.add_argument("--out", required=True, type=Path, help="the merged folder to write")
    p.add_argument("--prefix", nargs="+", default=None,
                   help="one shape-name prefix per input ('' for none)")
    args = p.parse_args(argv)
    command = "python -m data_tools.merge " + shlex.join(sys.argv[1:] if argv is None else argv)
    try:
        ds = merge(args.inputs, args.out, args.prefix, command)
    except (ValueError, KeyError, OSError, FolderBusy) as e:
        print(f"python -m data_tools.merge: error: {e}", file=sys.stderr)
        return 2
    counts = ", ".join(f"{s} {len(n)}" for s, n in ds.splits.items())
    print(f"merged {len(ds.names())} shapes ({counts}) into {ds.root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
