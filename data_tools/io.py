"""Reading and writing shapes and correspondence files, with validation.

dtype policy at this edge (as libigl's): vertices / points come back as ``(n, 3) float64``,
faces as ``(m, 3) int64``, index arrays as ``(s,) int64`` and **0-based**. Every problem with
a file raises :class:`ShapeFileError` naming the file and the problem; nothing is dropped
silently. Meshes that load but are non-manifold or have several connected components load
with a :class:`MeshWarning` that says so.

Formats: triangle meshes OFF, PLY (ASCII and binary) and OBJ, and point clouds PLY and
XYZ/TXT (one point per line, extra columns ignored). The readers are our own small ones: they
check every count against the header, so a truncated file is an error (libigl's PLY reader
aborts the process on one); writers keep full float64 precision; ``.vts`` index lists (1-based on disk); SHREC'16
``.baryc_gt`` / ``.baryc_gt_sym`` (per row: 1-based triangle index and three barycentric
weights).
"""
from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

MESH_FORMATS = (".off", ".ply", ".obj")
CLOUD_FORMATS = (".ply", ".xyz", ".txt", ".pts")


class ShapeFileError(ValueError):
    """A shape or correspondence file that cannot be used; the message names file and problem."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


class MeshWarning(UserWarning):
    """A mesh that loads but is unusual (non-manifold edges, several components)."""


# ----------------------------------------------------------------------------- validation

def validate_mesh(path, V: np.ndarray, F: np.ndarray, *, check_topology: bool = True):
    """Check a mesh; return ``(V float64 (n,3), F int64 (m,3))`` or raise ShapeFileError.

    Errors: no vertices, no faces, wrong array shapes, NaN/inf coordinates, face indices out
    of range, degenerate faces (a repeated vertex index or zero area), duplicate faces (the
    same three vertices in any order). Warnings (MeshWarning): non-manifold edges, several
    connected components, unreferenced vertices.
    """
    V = np.asarray(V)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[0] == 0:
        raise ShapeFileError(path, "no vertices")
    if V.shape[1] != 3:
        raise ShapeFileError(path, f"vertices have {V.shape[1]} coordinates, expected 3")
    if F.ndim != 2 or F.shape[0] == 0:
        raise ShapeFileError(path, "no faces (use read_points for a point cloud)")
    if F.shape[1] != 3:
        raise ShapeFileError(path, f"faces have {F.shape[1]} corners; only triangles are supported")
    V = V.astype(np.float64)
    F = F.astype(np.int64)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ShapeFileError(path, f"{int(bad.sum())} vertices with NaN/inf coordinates "
                                   f"(first: vertex {i})")
    out = (F < 0) | (F >= len(V))
    if out.any():
        r = int(np.flatnonzero(out.any(axis=1))[0])
        raise ShapeFileError(path, f"face {r} has vertex index {F[r].tolist()} out of range "
                                   f"[0, {len(V)})")
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if rep.any():
        r = int(np.flatnonzero(rep)[0])
        raise ShapeFileError(path, f"{int(rep.sum())} degenerate faces with a repeated vertex "
                                   f"(first: face {r} = {F[r].tolist()})")
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    dbl_area = np.linalg.norm(np.cross(e1, e2), axis=1)
    scale = max(float(np.ptp(V, axis=0).max()), 1e-300)
    zero = dbl_area <= 1e-14 * scale * scale
    if zero.any():
        r = int(np.flatnonzero(zero)[0])
        raise ShapeFileError(path, f"{int(zero.sum())} degenerate faces of zero area "
                                   f"(first: face {r} = {F[r].tolist()})")
    key = np.sort(F, axis=1)
    _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    if (counts > 1).any():
        r = int(first[np.flatnonzero(counts > 1)[0]])
        raise ShapeFileError(path, f"{int((counts - 1).sum())} duplicate faces "
                                   f"(first: face {r} = {F[r].tolist()})")
    if check_topology:
        _warn_topology(path, len(V), F)
    return V, F


def _warn_topology(path, n: int, F: np.ndarray) -> None:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    nonmanifold = int((counts > 2).sum())
    if nonmanifold:
        warnings.warn(f"{path}: {nonmanifold} non-manifold edges (shared by > 2 faces)",
                      MeshWarning, stacklevel=3)
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    if not used.all():
        warnings.warn(f"{path}: {int((~used).sum())} vertices are not used by any face",
                      MeshWarning, stacklevel=3)
    A = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    ncomp, labels = connected_components(A, directed=False)
    ncomp_used = len(np.unique(labels[used]))
    if ncomp_used > 1:
        warnings.warn(f"{path}: the mesh has {ncomp_used} connected components",
                      MeshWarning, stacklevel=3)


def validate_points(path, P: np.ndarray) -> np.ndarray:
    """Check a point cloud; return ``(n, 3) float64`` or raise ShapeFileError."""
    P = np.asarray(P)
    if P.ndim != 2 or P.shape[0] == 0:
        raise ShapeFileError(path, "empty point cloud")
    if P.shape[1] != 3:
        raise ShapeFileError(path, f"points have {P.shape[1]} coordinates, expected 3")
    P = P.astype(np.float64)
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        raise ShapeFileError(path, f"{int(bad.sum())} points with NaN/inf coordinates "
                                   f"(first: point {int(np.flatnonzero(bad)[0])})")
    return P


# ----------------------------------------------------------------------------- meshes

def _check_file(path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise ShapeFileError(path, "no such file")
    if path.stat().st_size == 0:
        raise ShapeFileError(path, "empty file")
    return path


def _read_off(path: Path):
    text = path.read_text(errors="replace")
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    tokens = " ".join(ln for ln in lines if ln).split()
    if not tokens:
        raise ShapeFileError(path, "empty file")
    head = tokens[0]
    pos = 1
    if head.upper() == "OFF":
        pass
    elif head.upper().endswith("OFF") and len(head) > 3:
        raise ShapeFileError(path, f"unsupported OFF variant {head!r} (plain OFF only)")
    elif head[:1].isdigit() or head[:1] == "-":
        pos = 0  # header line missing "OFF": tolerate, counts come first
    else:
        raise ShapeFileError(path, f"not an OFF file (starts with {head!r})")
    try:
        nv, nf = int(tokens[pos]), int(tokens[pos + 1])
        int(tokens[pos + 2])
    except (IndexError, ValueError):
        raise ShapeFileError(path, "bad OFF header: expected 'nvertices nfaces nedges'") from None
    if nv < 0 or nf < 0:
        raise ShapeFileError(path, f"bad OFF header counts {nv} {nf}")
    pos += 3
    body = tokens[pos:]
    if len(body) < 3 * nv:
        raise ShapeFileError(path, f"truncated: header says {nv} vertices, file has "
                                   f"{len(body) // 3}")
    try:
        V = np.array(body[: 3 * nv], dtype=np.float64).reshape(nv, 3)
    except ValueError:
        raise ShapeFileError(path, "non-numeric vertex coordinates") from None
    rest = body[3 * nv:]
    if len(rest) < 4 * nf:
        raise ShapeFileError(path, f"truncated: header says {nf} faces, file has about "
                                   f"{len(rest) // 4}")
    if len(rest) > 4 * nf:
        raise ShapeFileError(path, f"{len(rest) - 4 * nf} unexpected values after the faces "
                                   "(polygons and per-face colours are not supported)")
    try:
        rows = np.array(rest, dtype=np.int64).reshape(nf, 4)
    except ValueError:
        raise ShapeFileError(path, "non-integer value in the face list") from None
    if nf and (rows[:, 0] != 3).any():
        f = int(np.flatnonzero(rows[:, 0] != 3)[0])
        raise ShapeFileError(path, f"face {f} has {rows[f, 0]} corners; only triangles are supported")
    F = rows[:, 1:]
    return V, F


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def _ply_header(path: Path, f):
    """Parse a PLY header from open binary file ``f``: (format, [(element, count, props)])."""
    if f.readline().strip() != b"ply":
        raise ShapeFileError(path, "not a PLY file (no 'ply' magic)")
    fmt, elements = None, []
    while True:
        line = f.readline()
        if not line:
            raise ShapeFileError(path, "truncated PLY header (no end_header)")
        parts = line.decode("ascii", "replace").split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property":
            if not elements:
                raise ShapeFileError(path, "PLY property before any element")
            if parts[1] == "list":
                elements[-1][2].append((parts[4], "list", parts[2], parts[3]))
            else:
                elements[-1][2].append((parts[2], parts[1]))
        elif parts[0] == "end_header":
            break
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ShapeFileError(path, f"unsupported PLY format {fmt!r}")
    return fmt, elements


def _read_ply(path: Path, need_faces: bool):
    """Own PLY reader (ASCII and binary): V (n, 3) float64, F (m, 3) int64 or None."""
    with open(path, "rb") as f:
        fmt, elements = _ply_header(path, f)
        data = f.read()
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise ShapeFileError(path, "no vertex element")
    if need_faces and ("face" not in names or dict((e[0], e[1]) for e in elements)["face"] == 0):
        raise ShapeFileError(path, "no faces (use read_points for a point cloud)")
    V = F = None
    if fmt == "ascii":
        tokens = data.split()
        pos = 0
        for name, count, props in elements:
            if any(p[1] == "list" for p in props):
                if props != [p for p in props if p[1] == "list"] or len(props) != 1:
                    raise ShapeFileError(path, f"unsupported PLY element {name!r}")
                rows = []
                for r in range(count):
                    if pos >= len(tokens):
                        raise ShapeFileError(path, f"truncated: {name} {r} of {count} missing")
                    k = int(tokens[pos])
                    if pos + 1 + k > len(tokens):
                        raise ShapeFileError(path, f"truncated: {name} {r} of {count} missing")
                    rows.append(tokens[pos + 1: pos + 1 + k])
                    pos += 1 + k
                if name == "face":
                    F = _triangles(path, rows)
            else:
                w = len(props)
                if pos + w * count > len(tokens):
                    raise ShapeFileError(path, f"truncated: header says {count} {name} rows, "
                                               f"file has {(len(tokens) - pos) // max(w, 1)}")
                block = np.array(tokens[pos: pos + w * count], dtype=np.float64).reshape(count, w)
                pos += w * count
                if name == "vertex":
                    V = _xyz(path, block, [p[0] for p in props])
        return V, F
    end = "<" if fmt == "binary_little_endian" else ">"
    pos = 0
    for name, count, props in elements:
        if any(p[1] == "list" for p in props):
            if len(props) != 1:
                raise ShapeFileError(path, f"unsupported PLY element {name!r}")
            _, _, ctype, itype = props[0]
            cdt, idt = np.dtype(end + _PLY_TYPES[ctype]), np.dtype(end + _PLY_TYPES[itype])
            if name == "face" and count:
                # fast path: all triangles
                rec = np.dtype([("k", cdt), ("i", idt, (3,))])
                if pos + rec.itemsize * count <= len(data):
                    arr = np.frombuffer(data, rec, count, pos)
                    if (arr["k"] == 3).all():
                        F = arr["i"].astype(np.int64)
                        pos += rec.itemsize * count
                        continue
                raise ShapeFileError(path, "truncated face list, or faces that are not triangles")
            for r in range(count):  # other list elements: skip
                if pos + cdt.itemsize > len(data):
                    raise ShapeFileError(path, f"truncated: {name} {r} of {count} missing")
                k = int(np.frombuffer(data, cdt, 1, pos)[0])
                pos += cdt.itemsize + k * idt.itemsize
        else:
            rec = np.dtype([(p[0], end + _PLY_TYPES[p[1]]) for p in props])
            if pos + rec.itemsize * count > len(data):
                raise ShapeFileError(path, f"truncated: header says {count} {name} rows, file "
                                           f"has {(len(data) - pos) // rec.itemsize}")
            arr = np.frombuffer(data, rec, count, pos)
            pos += rec.itemsize * count
            if name == "vertex":
                block = np.stack([arr[p[0]].astype(np.float64) for p in props], axis=1)
                V = _xyz(path, block, [p[0] for p in props])
    if pos > len(data):
        raise ShapeFileError(path, "truncated binary PLY")
    return V, F


def _xyz(path, block, names):
    try:
        return block[:, [names.index("x"), names.index("y"), names.index("z")]]
    except ValueError:
        raise ShapeFileError(path, "vertex element lacks x, y, z") from None


def _triangles(path, rows) -> np.ndarray:
    if any(len(r) != 3 for r in rows):
        f = next(i for i, r in enumerate(rows) if len(r) != 3)
        raise ShapeFileError(path, f"face {f} has {len(rows[f])} corners; only triangles are supported")
    try:
        return np.array(rows, dtype=np.int64).reshape(-1, 3)
    except ValueError:
        raise ShapeFileError(path, "non-integer index in the face list") from None


def _read_obj(path: Path):
    """Own OBJ reader: ``v`` and ``f`` lines (``i``, ``i/t``, ``i/t/n``, negative indices)."""
    V, F = [], []
    with open(path, errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            s = line.split()
            if not s:
                continue
            try:
                if s[0] == "v":
                    V.append([float(t) for t in s[1:4]])
                    if len(s) < 4:
                        raise ValueError
                elif s[0] == "f":
                    idx = [int(t.split("/")[0]) for t in s[1:]]
                    idx = [i - 1 if i > 0 else len(V) + i for i in idx]
                    if len(idx) < 3:
                        raise ValueError
                    F += [[idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1)]
            except ValueError:
                raise ShapeFileError(path, f"line {lineno}: malformed {s[0]!r} line") from None
    return np.array(V, np.float64).reshape(-1, 3), np.array(F, np.int64).reshape(-1, 3)


def read_mesh(path, *, check_topology: bool = True):
    """Read a triangle mesh. Returns ``V: (n, 3) float64, F: (m, 3) int64``.

    OFF, PLY (ASCII or binary) and OBJ, with readers of our own that check every count (so a
    truncated file is an error, never a crash). Raises ShapeFileError on any problem (see
    :func:`validate_mesh`).
    """
    path = _check_file(path)
    ext = path.suffix.lower()
    if ext == ".off":
        V, F = _read_off(path)
    elif ext == ".ply":
        V, F = _read_ply(path, need_faces=True)
    elif ext == ".obj":
        V, F = _read_obj(path)
    else:
        raise ShapeFileError(path, f"unknown mesh format {ext!r}; use one of {MESH_FORMATS}")
    return validate_mesh(path, V, F, check_topology=check_topology)


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def temporary_sibling(path, suffix: str | None = None) -> str:
    """A new empty file in ``path``'s folder for an atomic write (write it, then
    ``os.replace`` it onto ``path``); creates the folder. The file gets the permissions a
    plain ``open`` would give (0o666 less the umask), not ``mkstemp``'s owner-only 0o600, so
    the renamed result is as readable as any other output. suffix: default ``path``'s."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.",
                               suffix=path.suffix if suffix is None else suffix)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
    finally:
        os.close(fd)
    return tmp


def write_mesh(path, V: np.ndarray, F: np.ndarray) -> None:
    """Write a triangle mesh (OFF, PLY or OBJ by extension) atomically.

    V: (n, 3) float, F: (m, 3) int (0-based).
    """
    path = Path(path)
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    ext = path.suffix.lower()
    if ext not in MESH_FORMATS:
        raise ShapeFileError(path, f"unknown mesh format {ext!r}; use one of {MESH_FORMATS}")
    tmp = temporary_sibling(path)
    try:
        if ext == ".off":
            with open(tmp, "w") as f:
                f.write(f"OFF\n{len(V)} {len(F)} 0\n")
                np.savetxt(f, V, fmt="%.17g")
                np.savetxt(f, np.column_stack([np.full(len(F), 3), F]), fmt="%d")
        elif ext == ".ply":  # ASCII, full float64 precision (libigl's writer keeps 6 digits)
            with open(tmp, "w") as f:
                f.write(f"ply\nformat ascii 1.0\nelement vertex {len(V)}\n"
                        "property double x\nproperty double y\nproperty double z\n"
                        f"element face {len(F)}\nproperty list uchar int vertex_indices\n"
                        "end_header\n")
                np.savetxt(f, V, fmt="%.17g")
                np.savetxt(f, np.column_stack([np.full(len(F), 3), F]), fmt="%d")
        else:
            with open(tmp, "w") as f:
                np.savetxt(f, V, fmt="v %.17g %.17g %.17g")
                np.savetxt(f, F + 1, fmt="f %d %d %d")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ----------------------------------------------------------------------------- point clouds

def read_points(path) -> np.ndarray:
    """Read a point cloud: PLY (vertices; faces ignored) or XYZ/TXT/PTS. Returns (n, 3) float64."""
    path = _check_file(path)
    ext = path.suffix.lower()
    if ext == ".ply":
        P, _ = _read_ply(path, need_faces=False)
    elif ext in (".xyz", ".txt", ".pts"):
        rows = []
        with open(path) as f:
            for lineno, line in enumerate(f, 1):
                s = line.split("#", 1)[0].replace(",", " ").split()
                if not s:
                    continue
                if len(s) < 3:
                    raise ShapeFileError(path, f"line {lineno}: {len(s)} values, expected x y z")
                try:
                    rows.append([float(t) for t in s[:3]])
                except ValueError:
                    raise ShapeFileError(path, f"line {lineno}: non-numeric coordinates") from None
        P = np.array(rows, np.float64).reshape(-1, 3)
    else:
        raise ShapeFileError(path, f"unknown point-cloud format {ext!r}; use one of {CLOUD_FORMATS}")
    return validate_points(path, P)


def write_points(path, P: np.ndarray) -> None:
    """Write a point cloud ``P: (n, 3)`` as XYZ/TXT (text) or PLY (ASCII), atomically."""
    path = Path(path)
    P = validate_points(path, P)
    ext = path.suffix.lower()
    if ext not in CLOUD_FORMATS:
        raise ShapeFileError(path, f"unknown point-cloud format {ext!r}; use one of {CLOUD_FORMATS}")
    tmp = temporary_sibling(path)
    try:
        with open(tmp, "w") as f:
            if ext == ".ply":
                f.write(f"ply\nformat ascii 1.0\nelement vertex {len(P)}\n"
                        "property double x\nproperty double y\nproperty double z\nend_header\n")
            np.savetxt(f, P, fmt="%.17g")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ----------------------------------------------------------------------------- correspondences

def _read_ints(path: Path) -> np.ndarray:
    vals = []
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            for t in line.split():
                try:
                    x = float(t)
                except ValueError:
                    raise ShapeFileError(path, f"line {lineno}: {t!r} is not an index") from None
                if not np.isfinite(x) or x != int(x):
                    raise ShapeFileError(path, f"line {lineno}: {t!r} is not an integer index")
                vals.append(int(x))
    return np.array(vals, np.int64)


def read_vts(path, n_vertices: int | None = None, length: int | None = None) -> np.ndarray:
    """Read a ``.vts`` index list (1-based on disk). Returns (s,) int64, 0-based.

    n_vertices: if given, every index must be a vertex of a mesh of that size. length: if
    given, the file must hold exactly that many indices (e.g. the reference sampling's size).
    """
    path = _check_file(path)
    idx = _read_ints(path)
    if idx.size == 0:
        raise ShapeFileError(path, "no indices")
    if length is not None and idx.size != length:
        raise ShapeFileError(path, f"{idx.size} indices, expected {length}")
    if idx.min() < 1:
        raise ShapeFileError(path, f"index {int(idx.min())} < 1 (.vts indices are 1-based)")
    if n_vertices is not None and idx.max() > n_vertices:
        raise ShapeFileError(path, f"index {int(idx.max())} > {n_vertices}, the mesh's vertex count")
    return idx - 1


def write_vts(path, idx: np.ndarray) -> None:
    """Write 0-based indices ``idx: (s,)`` as a 1-based ``.vts`` file, atomically."""
    path = Path(path)
    idx = np.asarray(idx, np.int64)
    if idx.size and idx.min() < 0:
        raise ValueError(f"{path}: negative index cannot be written to .vts")
    tmp = temporary_sibling(path)
    try:
        np.savetxt(tmp, idx + 1, fmt="%d")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_baryc(path, faces: np.ndarray | None = None, tol: float = 1e-3):
    """Read a SHREC'16 ``.baryc_gt`` / ``.baryc_gt_sym`` file.

    Each row: 1-based triangle index into the *full* shape's faces, then three barycentric
    weights. Returns ``(tri: (s,) int64 0-based, weights: (s, 3) float64)``. With ``faces``
    given, indices must be in range. Weights must be finite, >= -tol and sum to 1 within tol.
    A row whose triangle index is 0 (no counterpart) is returned with tri = -1.
    """
    path = _check_file(path)
    rows = []
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            s = line.split()
            if not s:
                continue
            if len(s) != 4:
                raise ShapeFileError(path, f"line {lineno}: {len(s)} values, expected "
                                           "'triangle w1 w2 w3'")
            try:
                rows.append([float(t) for t in s])
            except ValueError:
                raise ShapeFileError(path, f"line {lineno}: non-numeric value") from None
    if not rows:
        raise ShapeFileError(path, "no rows")
    a = np.array(rows)
    if not np.isfinite(a).all():
        raise ShapeFileError(path, "NaN/inf values")
    t = a[:, 0]
    if (t != np.round(t)).any():
        raise ShapeFileError(path, "non-integer triangle index")
    tri = t.astype(np.int64) - 1
    w = a[:, 1:]
    if (tri < -1).any():
        raise ShapeFileError(path, f"negative triangle index {int(t.min())}")
    if faces is not None and tri.max() >= len(faces):
        raise ShapeFileError(path, f"triangle index {int(tri.max()) + 1} > {len(faces)} faces")
    ok = tri >= 0
    if (w[ok] < -tol).any() or (np.abs(w[ok].sum(axis=1) - 1) > tol).any():
        r = int(np.flatnonzero(ok & ((w < -tol).any(1) | (np.abs(w.sum(1) - 1) > tol)))[0])
        raise ShapeFileError(path, f"row {r + 1}: weights {w[r].tolist()} are not barycentric")
    return tri, w


def write_baryc(path, tri: np.ndarray, weights: np.ndarray) -> None:
    """Write a ``.baryc_gt`` file from 0-based ``tri: (s,)`` and ``weights: (s, 3)``, atomically."""
    path = Path(path)
    tmp = temporary_sibling(path)
    try:
        with open(tmp, "w") as f:
            for t, w in zip(np.asarray(tri, np.int64), np.asarray(weights, np.float64)):
                f.write(f"{t + 1} {w[0]:.9g} {w[1]:.9g} {w[2]:.9g}\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
