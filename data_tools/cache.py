"""The prepared dataset: the one format that crosses from ``data_tools`` to ``canon``.

Layout of a prepared folder ``DIR`` (format version :data:`FORMAT_VERSION`)::

    DIR/manifest.json          format_version, source, params, command, splits, pairing,
                               symmetry method, per-shape entries, geodesics
    DIR/shapes/NAME.npz        per-shape arrays (uncompressed, see below)
    DIR/geodesics/NAME.npy     float32 geodesics, memory-mappable: (k, n) rows from the
                               shape's samples and their mirrors (default), or the (n, n)
                               all-pairs matrix (:mod:`data_tools.geodesic_store`)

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
                   "store": "rows" | "full" (absent: full), "splits": [...],
                   "keyed_by": "mesh", "shapes": {NAME: mesh hash (all pairs) or
                   {"mesh": mesh hash, "sources": hash, "sha256": file's} (rows)}} or absent}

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
Rows depend on their source vertices too: they are recomputed when the samples or the
symmetry move a source.
Manifests written before the ``mesh`` key recorded the shape's content ``hash`` there (no
``keyed_by``); :meth:`PreparedDataset.has_geodesics` accepts that too while the shape is
unchanged, and the next ``python -m data_tools.prepare`` run rewrites the record with mesh
hashes (:func:`migrate_geodesic_record`) before it touches any shape file.

All writes are atomic: to a temporary file in the same folder, then ``os.replace``.
:class:`PreparedDataset` is the only reader.

Next to the format, this module holds what every per-shape cache uses:

- cache entries (:func:`write_entry`, :func:`read_entry`, :func:`load_or_build`): one
  ``.npz`` of named arrays plus their input ``key`` and content ``hash``, written atomically
  and checked on read; ``shapes/NAME.npz`` is one. A rerun reuses an entry whose own key and
  hash check out, with or without a manifest, and rebuilds a corrupt one (truncated,
  bit-flipped) after a one-line warning naming it;
- the folder lock (:func:`writer_lock`, :func:`register_reader`, in
  :mod:`data_tools.cache_lock`, re-exported here): one writer at a time, none while another
  process reads (``DIR/.lock``, ``DIR/.readers/``); refusals raise :class:`FolderBusy` naming
  the folder and the other process. The errors are :mod:`data_tools.cache_errors`'.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import logging
import os
import re
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .cache_errors import CacheEntryError, CacheError, FolderBusy  # noqa: F401  (re-exported)
from .cache_lock import (LOCK_FILE, READERS_DIR, ReaderMark,  # noqa: F401  (re-exported)
                         register_reader, writer_lock)
from .geodesic_store import geodesic_sources, open_geodesics, record_mesh
from .io import temporary_sibling
from .shape import Shape

FORMAT_VERSION = 1
_ARRAYS = ("points", "faces", "corr", "ref_map", "sym", "area")
_NO_SYM = -2
#: names a cache entry keeps for itself (:func:`write_entry`)
_ENTRY_META = ("key", "hash")
log = logging.getLogger("data_tools")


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

def atomic_write_bytes(path: Path, data: bytes, sync: bool = True) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename: a reader, or a
    process killed at any point, sees the old file or the new one, never a part. ``sync``:
    fsync before the rename (survives a power loss too; not needed against a killed process).
    """
    path = Path(path)
    tmp = temporary_sibling(path, suffix=".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            if sync:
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
    return write_entry(path, _shape_arrays(shape), key)


def stored_key(path: Path) -> str | None:
    """The input key stored in a shape file, or ``None`` if absent or unreadable (truncated)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["key"])
    except Exception:
        return None


# ----------------------------------------------------------------------------- cache entries
# One file per shape and per kind of precomputed data (shapes/NAME.npz; later operators,
# descriptors): named arrays plus the key of their inputs and the hash of their content.

def write_entry(path: Path, arrays: dict, key: str) -> str:
    """Store named arrays as one cache entry at ``path`` (an uncompressed ``.npz``),
    atomically (temporary file in the same folder, then ``os.replace``).

    arrays: {name: ndarray}, names other than ``"key"`` and ``"hash"``; object arrays are
    refused (entries load with ``allow_pickle=False``). key: identifies the inputs the
    arrays were computed from (:func:`input_key`); stored beside them, with the content hash
    :func:`array_hash` of ``arrays``. Returns that hash.
    """
    clash = set(arrays) & set(_ENTRY_META)
    if clash:
        raise ValueError(f"{path}: array names {sorted(clash)} are reserved for the entry")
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


def _load_entry(path: Path, verify: bool = True) -> tuple[dict, str, str]:
    """(arrays, stored key, stored hash) of an entry; raises :class:`CacheEntryError`
    ("missing" or "corrupt"; with ``verify``, also when the content hash does not match)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if not set(_ENTRY_META) <= set(z.files):
                raise CacheEntryError(path, "corrupt", "not a cache entry (no stored key "
                                                       "and hash)")
            arrays = {k: z[k] for k in z.files if k not in _ENTRY_META}
            key, digest = str(z["key"]), str(z["hash"])
    except FileNotFoundError as e:
        raise CacheEntryError(path, "missing", "missing") from e
    except CacheEntryError:
        raise
    except Exception as e:  # truncated zip, CRC error, garbage bytes, missing member
        raise CacheEntryError(path, "corrupt", f"unreadable ({type(e).__name__}: {e})") from e
    if verify:
        actual = array_hash(arrays)
        if actual != digest:
            raise CacheEntryError(path, "corrupt", f"content hash mismatch (stored "
                                                   f"{digest[:12]}, found {actual[:12]})")
    return arrays, key, digest


def read_entry(path: Path, key: str | None = None, with_hash: bool = False):
    """The arrays {name: ndarray} of the cache entry at ``path``, checked: its content hash
    must match and, with ``key``, its stored key must equal ``key``; with ``with_hash``, the
    pair (arrays, content hash). Raises :class:`CacheEntryError` (``reason`` "missing",
    "corrupt" or "stale")."""
    arrays, stored, digest = _load_entry(path)
    if key is not None and stored != key:
        raise CacheEntryError(path, "stale", "made from other inputs (its key differs)")
    return (arrays, digest) if with_hash else arrays


def load_or_build(path: Path, key: str, build: Callable[[], dict]) -> tuple[dict, str]:
    """The cache entry at ``path`` for inputs ``key``, built and stored when it is not there.

    A stored entry whose key is ``key`` and whose content hash checks out is returned as it
    is. Otherwise ``build()`` (-> {name: ndarray}) runs and its arrays are stored with
    :func:`write_entry`: silently when the file is missing or stale (made for other inputs),
    after a one-line warning naming the file when it is corrupt (truncated, bit-flipped).

    Returns (arrays, status), status ``"reused"``, ``"built"`` or ``"rebuilt"`` (was corrupt).
    Not locked: a folder with several writers takes :func:`writer_lock` around its writes.
    """
    try:
        return read_entry(path, key), "reused"
    except CacheEntryError as e:
        status = "rebuilt" if e.reason == "corrupt" else "built"
        if status == "rebuilt":
            log.warning("%s; rebuilding it", e)
    arrays = build()
    write_entry(path, arrays, key)
    return arrays, status


def file_sha256(path: Path, block: int = 1 << 24) -> str:
    """sha256 of a file's bytes, read in ``block``-byte pieces (bounded memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            h.update(chunk)
    return h.hexdigest()


#: what temporary_sibling and the geodesic progress file name their temporaries:
#: ``.STEM.XXXXXXXX.SUFFIX`` (mkstemp's 8 random characters) and ``FILE.PID.tmp``
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.(tmp|npz|npy|json)$|^.+\.progress\.json\.\d+\.tmp$")


def remove_stale_temporaries(folder: Path, subfolders=("shapes", "geodesics")) -> int:
    """Delete the temporary files an interrupted writer left in ``folder`` (and its
    ``subfolders``); call it only while holding :func:`writer_lock`. Returns how many."""
    n = 0
    for d in [Path(folder)] + [Path(folder) / s for s in subfolders]:
        if not d.is_dir():
            continue
        for p in d.iterdir():
            if _TEMPORARY.match(p.name) and p.is_file():
                p.unlink()
                n += 1
    if n:
        log.warning("%s: removed %d temporary file(s) left by an interrupted run", folder, n)
    return n



# ----------------------------------------------------------------------------- the reader

#: the split of a ``"parts"`` folder (``prepare parts``) that holds the whole shapes
WHOLE_SPLIT = "whole"


def part_pairs(manifest: dict, split: str) -> list[tuple[str, str]]:
    """The evaluated ordered pairs (source, target) of a split of a ``"parts"`` folder
    (``prepare parts``, :mod:`data_tools.sources.parts`): each part against every whole of
    split ``whole`` but its own that came from the same source split (within the part's
    class when the source paired within classes); split ``whole`` as the source paired it,
    within each source split."""
    params, shapes = manifest["params"], manifest["shapes"]
    wholes = manifest["splits"][WHOLE_SPLIT]
    by_class = params.get("whole_pairing") == "class"
    origin = params.get("whole_origin") or {}     # absent: the wholes of one split

    def paired(a, b):
        return (a != b and (not by_class or shapes[a].get("class", "") == shapes[b].get(
            "class", "")) and origin.get(a) == origin.get(b))

    if split == WHOLE_SPLIT:
        return [(a, b) for a in wholes for b in wholes if paired(a, b)]
    out = []
    for p in manifest["splits"][split]:
        w = params["parts"][p]["whole"]
        out += [(p, y) for y in wholes if paired(w, y)]
    return out


class PreparedDataset:
    """Read-only access to a prepared folder; the only reader of the format.

    >>> ds = PreparedDataset("prepared/faust_r")
    >>> ds.names("test")[:2], ds.pairs("test")[:1]
    >>> x = ds.shape("tr_reg_080"); D = ds.geodesics("tr_reg_080")  # D[a, b], D.shape (n, n)
    """

    def __init__(self, root, verify: bool = True, lock: bool = True):
        """root: the prepared folder. verify: check each shape's content hash on load.
        lock: register as a reader of the folder (and of the folders a merged one links
        into) for the object's lifetime, so that no prepare rewrites it meanwhile
        (:func:`register_reader`; raises :class:`FolderBusy` while one writes it); a writer
        reading its own folder passes ``False``."""
        self.root = Path(root)
        self.verify = verify
        self._marks: list[ReaderMark] = []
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
        self._checked: set[str] = set()  # geodesic rows whose bytes matched their record
        if lock:
            self._register()

    def _register(self) -> None:
        """Reader marks in this folder and in every input folder of a merged one."""
        folders = [self.root] + [Path(m["root"]) for m in self.manifest.get("merged_from", [])
                                 if isinstance(m, dict) and Path(m.get("root", "")).is_dir()]
        try:
            for folder in folders:
                mark = register_reader(folder)
                if mark is not None:
                    self._marks.append(mark)
        except FolderBusy:
            self.close()
            raise

    def close(self) -> None:
        """Stop being a reader of the folder (a writer may start); loaded shapes stay."""
        for mark in self._marks:
            mark.close()
        self._marks = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __getstate__(self):
        return {**self.__dict__, "_marks": []}  # a copy in another process is not a reader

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
        class in split ``"target"`` (which need not be in ``split``); with ``"parts"`` (a
        ``prepare parts`` folder), each part with every whole shape of its source split but
        its own (:func:`part_pairs`). Deterministic order."""
        names = self.names(split)
        if self.manifest.get("pairing") == "target":  # partial -> full (SHREC'16)
            return self._target_pairs(names)
        if self.manifest.get("pairing") == "parts":
            return part_pairs(self.manifest, split)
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
            arrays, _, digest = _load_entry(path, verify=self.verify)
        except CacheEntryError as e:
            raise CacheError(f"{e}; {self._rebuild_hint()}") from e
        missing = [k for k in _ARRAYS if k not in arrays]
        if missing:
            raise CacheError(f"{path}: not a shape file (no {', '.join(missing)}); "
                             f"{self._rebuild_hint()}")
        if self.verify and digest != entry["hash"]:
            raise CacheError(f"{path}: content hash mismatch (stored {entry['hash'][:12]}, "
                             f"found {digest[:12]}); {self._rebuild_hint()}")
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
        """Whether geodesics of the shape's current mesh are stored (rows at its samples or
        all pairs): the record names the shape's ``mesh`` hash (or, in a manifest written
        before mesh hashes, its content ``hash``: then the shape, and so its mesh, is the one
        the matrix was computed for)."""
        g = self.manifest.get("geodesics") or {}
        entry = self.manifest["shapes"].get(name, {})
        mesh = record_mesh(g.get("shapes", {}).get(name))
        return (mesh is not None and mesh in (entry.get("mesh"), entry.get("hash"))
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

    def geodesics(self, name: str):
        """The stored geodesics of a shape, indexed ``D[a, b]`` = d(v_a, v_b): a
        :class:`geodesics.SourceRows` over the (k, n) float32 rows at its samples and their
        mirrors (:mod:`data_tools.geodesic_store`; ``D[a, b]`` wherever ``a`` or ``b`` is one
        of them), or the (n, n) float32 memory-mapped all-pairs matrix of an older folder
        or of ``--geodesics-store full``. Both report ``shape == (n, n)``."""
        path = self.root / "geodesics" / f"{name}.npy"
        if not self.has_geodesics(name):
            raise CacheError(f"{path}: no geodesic matrix for {name!r}; compute them with "
                             f"`{self._geodesics_command(name)}` (or --geodesics heat)")
        entry = self.manifest["shapes"][name]
        rec = self.manifest["geodesics"]["shapes"][name]
        if self.verify and record_mesh(rec) != entry.get("hash"):
            x = self.shape(name)  # checks the content hash; the mesh hash is derived from it
            if mesh_hash(x.points, x.faces) != record_mesh(rec):
                raise CacheError(f"{path}: computed for another mesh (mesh hash "
                                 f"{record_mesh(rec)[:12]}); compute them with "
                                 f"`{self._geodesics_command(name)}`")

        def sources():
            x = self.shape(name)
            return geodesic_sources(x.corr, x.sym)

        D = open_geodesics(path, rec, entry["n"], sources, self._rebuild_hint())
        if (self.verify and isinstance(rec, dict) and rec.get("sha256")
                and name not in self._checked):  # rows: their bytes, once per reader
            if file_sha256(path) != rec["sha256"]:
                raise CacheError(f"{path}: content hash mismatch (its bytes changed since "
                                 f"the rows were computed); {self._rebuild_hint()}")
            self._checked.add(name)
        return D
