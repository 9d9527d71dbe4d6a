"""The prepared dataset: the one format that crosses from ``data_tools`` to ``canon``.

Layout of a prepared folder ``DIR`` (format version :data:`FORMAT_VERSION`)::

    DIR/manifest.json          format_version, source, params, command, splits, pairing,
                               symmetry method, per-shape entries, geodesics
    DIR/shapes/NAME.npz        per-shape arrays (uncompressed, see below)
    DIR/geodesics/NAME.npy     (n, n) float32 all-pairs geodesic matrix, memory-mappable

``manifest.json``::

    {"format_version": 1, "source": "faust_r", "params": {...every option used...},
     "command": "python -m data_tools.prepare faust_r --root ... --out ...",
     "splits": {"train": [names], "val": [...], "test": [...]},
     "pairing": "all" | "class" | "target",  # evaluated pairs: all ordered pairs of distinct
                                       # shapes of a split, only those within one class, or
                                       # each shape with its class's shape in split "target"
     "symmetry": {"method": "template-reflection" | "given" | "intrinsic" | "none", ...},
     "shapes": {NAME: {"key": str, "hash": str, "mesh": str, "n": int, "s": int,
                       "class": str, "split": str}},
     "geodesics": {"method": "exact" | "heat" | "graph", "solver_version": int (absent: 1),
                   "splits": [...], "keyed_by": "mesh", "shapes": {NAME: mesh hash}} or absent}

Each ``shapes/NAME.npz`` holds ``points`` (n, 3) float32, ``faces`` (m, 3) int64 (m = 0 for
a point cloud), ``corr`` (s,) int64, ``ref_map`` (n,) int64, ``sym`` (n,) int64 (all ``-2``
when unknown), ``area`` () float64, and ``key`` / ``hash`` as 0-d strings. The meaning of the
arrays is in :mod:`data_tools.shape`. ``key`` identifies the *inputs* (raw file bytes and
every parameter), so a rerun of prepare skips a shape whose key is unchanged; ``hash`` is the
sha256 of the stored arrays' bytes and is checked on every load; ``mesh`` (:func:`mesh_hash`)
is the sha256 of the stored points and faces only.

A geodesic matrix depends on the mesh alone, so it is valid while the shape's ``mesh`` hash
equals the one recorded for it under ``geodesics.shapes``: re-preparing a dataset after a
change to the symmetry, the samples or the class (which changes ``hash``) keeps the matrices.
Manifests written before the ``mesh`` key recorded the shape's content ``hash`` there (no
``keyed_by``); :meth:`PreparedDataset.has_geodesics` accepts that too while the shape is
unchanged, and the next ``python -m data_tools.prepare`` run rewrites the record with mesh
hashes (:func:`migrate_geodesic_record`) before it touches any shape file.

All writes are atomic: to a temporary file in the same folder, then ``os.replace``.
:class:`PreparedDataset` is the only reader.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
from pathlib import Path

import numpy as np

from .io import temporary_sibling
from .shape import Shape

FORMAT_VERSION = 1
_ARRAYS = ("points", "faces", "corr", "ref_map", "sym", "area")
_NO_SYM = -2


class CacheError(RuntimeError):
    """A prepared dataset is missing, of another version, or corrupt; says how to rebuild."""


# ----------------------------------------------------------------------------- hashing

def array_hash(arrays: dict) -> str:
    """sha256 over the dtype, shape and bytes of each named array, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def mesh_hash(points: np.ndarray, faces: np.ndarray | None) -> str:
    """sha256 of a mesh as stored: points (n, 3) float32 and faces (m, 3) int64 (m = 0 for a
    point cloud). The validity key of geodesic matrices."""
    faces = np.zeros((0, 3), np.int64) if faces is None else faces
    return array_hash({"points": np.ascontiguousarray(points, np.float32),
                       "faces": np.ascontiguousarray(faces, np.int64)})


def stored_mesh_hash(path: Path, expect_hash: str | None = None) -> str | None:
    """:func:`mesh_hash` of a stored shape file, or ``None`` if it is unreadable or (with
    ``expect_hash``) its content hash is not ``expect_hash``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in _ARRAYS}
            digest = str(z["hash"])
    except Exception:
        return None
    if expect_hash is not None and (digest != expect_hash or array_hash(arrays) != digest):
        return None
    return mesh_hash(arrays["points"], arrays["faces"])


def migrate_geodesic_record(root: Path, manifest: dict) -> dict | None:
    """The manifest's ``geodesics`` record, keyed by mesh hash.

    Entries already keyed by mesh hash are kept as they are; an entry of an older manifest (the
    shape's content hash) is turned into the mesh hash of the stored shape file, provided that
    file still has that content hash; others are dropped (their matrix is recomputed). Call it
    before any shape file is rewritten. Returns ``None`` when there is no record.
    """
    g = manifest.get("geodesics")
    if not g:
        return None
    shapes = manifest.get("shapes", {})
    out = {}
    for name, h in g.get("shapes", {}).items():
        entry = shapes.get(name, {})
        if g.get("keyed_by") == "mesh" or h == entry.get("mesh"):
            out[name] = h
        elif h == entry.get("hash"):
            m = stored_mesh_hash(Path(root) / "shapes" / f"{name}.npz", expect_hash=h)
            if m is not None:
                out[name] = m
    return {**{k: v for k, v in g.items() if k != "shapes"}, "keyed_by": "mesh", "shapes": out}


def input_key(*parts) -> str:
    """A key for a shape's inputs: sha256 of bytes / strings / JSON-able parameters / arrays."""
    h = hashlib.sha256(f"format{FORMAT_VERSION}".encode())
    for p in parts:
        if isinstance(p, bytes):
            h.update(p)
        elif isinstance(p, np.ndarray):
            h.update(array_hash({"a": p}).encode())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
    return h.hexdigest()


# ----------------------------------------------------------------------------- atomic writes

def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    tmp = temporary_sibling(path, suffix=".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path: Path, obj) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1, sort_keys=False) + "\n").encode())


def _shape_arrays(shape: Shape) -> dict:
    n = shape.points.shape[0]
    sym = shape.sym if shape.sym is not None else np.full(n, _NO_SYM, np.int64)
    faces = shape.faces if shape.faces is not None else np.zeros((0, 3), np.int64)
    return {
        "points": np.ascontiguousarray(shape.points, np.float32),
        "faces": np.ascontiguousarray(faces, np.int64),
        "corr": np.ascontiguousarray(shape.corr, np.int64),
        "ref_map": np.ascontiguousarray(shape.ref_map, np.int64),
        "sym": np.ascontiguousarray(sym, np.int64),
        "area": np.asarray(shape.area, np.float64),
    }


def write_shape(path: Path, shape: Shape, key: str) -> str:
    """Store ``shape`` at ``path`` (an ``.npz``) atomically; returns its content hash."""
    arrays = _shape_arrays(shape)
    digest = array_hash(arrays)
    path = Path(path)
    tmp = temporary_sibling(path, suffix=".npz")
    try:
        np.savez(tmp, key=np.asarray(key), hash=np.asarray(digest), **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return digest


def stored_key(path: Path) -> str | None:
    """The input key stored in a shape file, or ``None`` if absent or unreadable (truncated)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["key"])
    except Exception:
        return None


# ----------------------------------------------------------------------------- the reader

class PreparedDataset:
    """Read-only access to a prepared folder; the only reader of the format.

    >>> ds = PreparedDataset("prepared/faust_r")
    >>> ds.names("test")[:2], ds.pairs("test")[:1]
    >>> x = ds.shape("tr_reg_080"); D = ds.geodesics("tr_reg_080")  # (n, n) float32 memmap
    """

    def __init__(self, root, verify: bool = True):
        self.root = Path(root)
        self.verify = verify
        mpath = self.root / "manifest.json"
        if not mpath.is_file():
            raise CacheError(f"{self.root}: no manifest.json: not a prepared dataset "
                             "(build one with `python -m data_tools.prepare SOURCE --out DIR`)")
        try:
            self.manifest = json.loads(mpath.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise CacheError(f"{mpath}: corrupt manifest ({e}); {self._rebuild_hint()}") from e
        version = self.manifest.get("format_version")
        if version != FORMAT_VERSION:
            raise CacheError(f"{mpath}: format version {version}, this canon reads "
                             f"{FORMAT_VERSION}; {self._rebuild_hint()}")
        self._cache: dict[str, Shape] = {}

    def _rebuild_hint(self) -> str:
        cmd = getattr(self, "manifest", {}).get("command") if hasattr(self, "manifest") else None
        return f"rebuild it with `{cmd}`" if cmd else "rebuild it with `python -m data_tools.prepare`"

    # -- listing
    @property
    def source(self) -> str:
        return self.manifest.get("source", "")

    @property
    def splits(self) -> dict:
        return self.manifest["splits"]

    def names(self, split: str | None = None) -> list[str]:
        """Shape names of a split (all shapes, in manifest order, when ``split`` is None)."""
        if split is None:
            return list(self.manifest["shapes"])
        if split not in self.splits:
            raise KeyError(f"{self.root}: no split {split!r}; splits are {sorted(self.splits)}")
        return list(self.splits[split])

    def shape_class(self, name: str) -> str:
        return self.manifest["shapes"][name].get("class", "")

    def pairs(self, split: str) -> list[tuple[str, str]]:
        """Evaluated ordered pairs (x, y), x != y, of a split; within a class when pairing
        is ``"class"``; with ``"target"``, each shape x of the split with the shape of its
        class in split ``"target"`` (which need not be in ``split``). Deterministic order."""
        names = self.names(split)
        if self.manifest.get("pairing") == "target":  # partial -> full (SHREC'16)
            return self._target_pairs(names)
        by_class = self.manifest.get("pairing", "all") == "class"
        return [(x, y) for x, y in itertools.permutations(names, 2)
                if not by_class or self.shape_class(x) == self.shape_class(y)]

    def _target_pairs(self, names: list[str]) -> list[tuple[str, str]]:
        """Pairing ``"target"``: (x, t) for each x of ``names`` not itself in split
        ``"target"``, t the shape of x's class in that split."""
        targets = self.splits.get("target", [])
        by_class = {self.shape_class(t): t for t in targets}
        out = []
        for x in names:
            if x in by_class.values():
                continue
            t = by_class.get(self.shape_class(x))
            if t is None:
                raise CacheError(f"{self.root}: shape {x!r} (class {self.shape_class(x)!r}) "
                                 "has no target shape of its class in split 'target'")
            out.append((x, t))
        return out

    # -- loading
    def shape(self, name: str) -> Shape:
        """Load one shape, checking its hash against the manifest (cached in memory)."""
        if name in self._cache:
            return self._cache[name]
        entry = self.manifest["shapes"].get(name)
        if entry is None:
            raise KeyError(f"{self.root}: no shape {name!r}")
        path = self.root / "shapes" / f"{name}.npz"
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in _ARRAYS}
                digest = str(z["hash"])
        except FileNotFoundError as e:
            raise CacheError(f"{path}: missing; {self._rebuild_hint()}") from e
        except Exception as e:  # truncated zip, bad pickle, missing member
            raise CacheError(f"{path}: unreadable ({type(e).__name__}: {e}); "
                             f"{self._rebuild_hint()}") from e
        if self.verify:
            actual = array_hash(arrays)
            if actual != digest or digest != entry["hash"]:
                raise CacheError(f"{path}: content hash mismatch (stored {entry['hash'][:12]}, "
                                 f"found {actual[:12]}); {self._rebuild_hint()}")
        sym = arrays["sym"]
        shape = Shape(
            name=name,
            points=arrays["points"],
            faces=arrays["faces"] if len(arrays["faces"]) else None,
            corr=arrays["corr"],
            ref_map=arrays["ref_map"],
            sym=None if (sym.size and sym[0] == _NO_SYM) else sym,
            area=float(arrays["area"]),
            cls=entry.get("class", ""),
        )
        self._cache[name] = shape
        return shape

    @property
    def geodesics_method(self) -> str | None:
        """The method that made the stored matrices, as reports print it: ``"exact"``,
        ``"graph"``, ``"heat"`` (solver version 1: potpourri3d) or ``"heat v2"`` (etc.)."""
        g = self.manifest.get("geodesics")
        if not g:
            return None
        version = int(g.get("solver_version", 1))
        return g.get("method") + (f" v{version}" if version > 1 else "")

    def has_geodesics(self, name: str) -> bool:
        """Whether a geodesic matrix of the shape's current mesh is stored: the record equals
        the shape's ``mesh`` hash (or, in a manifest written before mesh hashes, its content
        ``hash``: then the shape, and so its mesh, is the one the matrix was computed for)."""
        g = self.manifest.get("geodesics") or {}
        entry = self.manifest["shapes"].get(name, {})
        rec = g.get("shapes", {}).get(name)
        return (rec is not None and rec in (entry.get("mesh"), entry.get("hash"))
                and (self.root / "geodesics" / f"{name}.npy").is_file())

    def _geodesics_command(self, name: str) -> str:
        """The prepare command that adds exact geodesics for ``name``'s split."""
        import shlex

        words = shlex.split(self.manifest.get("command", "python -m data_tools.prepare ..."))
        keep, skip = [], False
        for w in words:  # drop any earlier --geodesics / --geodesic-splits choice
            if skip:
                skip = False
                continue
            if w in ("--geodesics", "--geodesic-splits"):
                skip = True
                continue
            if w.startswith(("--geodesics=", "--geodesic-splits=")):
                continue
            keep.append(w)
        split = self.manifest.get("shapes", {}).get(name, {}).get("split", "test")
        return shlex.join(keep + ["--geodesics", "exact", "--geodesic-splits", split])

    def geodesics(self, name: str) -> np.ndarray:
        """(n, n) float32 memory-mapped geodesic matrix of a shape; ``D[i, j]`` = d(v_i, v_j)."""
        path = self.root / "geodesics" / f"{name}.npy"
        if not self.has_geodesics(name):
            raise CacheError(f"{path}: no geodesic matrix for {name!r}; compute them with "
                             f"`{self._geodesics_command(name)}` (or --geodesics heat)")
        try:
            D = np.load(path, mmap_mode="r")
        except Exception as e:
            raise CacheError(f"{path}: unreadable geodesic matrix ({e}); {self._rebuild_hint()}") from e
        entry = self.manifest["shapes"][name]
        rec = self.manifest["geodesics"]["shapes"][name]
        if self.verify and rec != entry.get("hash"):
            x = self.shape(name)  # checks the content hash; the mesh hash is derived from it
            if mesh_hash(x.points, x.faces) != rec:
                raise CacheError(f"{path}: computed for another mesh (mesh hash "
                                 f"{rec[:12]}); compute them with "
                                 f"`{self._geodesics_command(name)}`")
        n = entry["n"]
        if D.shape != (n, n):
            raise CacheError(f"{path}: shape {D.shape}, expected ({n}, {n}); {self._rebuild_hint()}")
        return D
