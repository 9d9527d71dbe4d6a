"""``python -m canon match``: shapes from files in, a correspondence and pictures out.

::

    python -m canon match SOURCE TARGET --out DIR [--model NAME|PATH] [--refine zoomout]
                          [--up x|y|z] [--rescale] [--html match.html] [--no-picture]
                          [--backend auto|numpy|torch]
    python -m canon match --pairs LIST.txt [--root DIR] --out DIR      # "SOURCE TARGET" lines
    python -m canon match FOLDER --out DIR                             # all ordered pairs
    python -m canon match FOLDER_A FOLDER_B --out DIR                  # A x B

Inputs: any mesh (OFF, PLY, OBJ) or point cloud (PLY without faces, XYZ/TXT/PTS) that
:mod:`data_tools.io` reads. The map is nearest neighbours in the model's embedding space
(:func:`canon.matching.api.embed` + the exact search of :func:`canon.matching.neighbors.nearest_neighbors`,
by :func:`canon.matching.neighbors.nearest_neighbors_numpy` for small runs so that numba is not imported), X -> Y
(docs/conventions.md), optionally refined by ZoomOut (meshes: cotangent Laplacian; point
clouds: :func:`data_tools.spectral.cloud_basis`). Written per pair: ``map.txt``
(one 0-based target vertex index per source vertex, line i = vertex i), ``map.npy`` (int64),
``match.png`` (the target coloured by its coordinates, the source by the colours pulled back
through the map) and, with ``--html``, a self-contained rotatable 3D page.

Runtime (``--backend``, or ``$CANON_BACKEND``; :func:`choose_backend`): a nearest-neighbour
run of up to :data:`NUMPY_MAX_SHAPES` shapes embeds them with
:mod:`canon.nets.numpy_forward` (the checkpoint read and the PointNet / frame network run in
NumPy; torch, ~5 s of CPU to import on 2 cores, is never imported), equal to torch's
embedding to float32 rounding; ZoomOut runs, larger batches, checkpoints the torch-free reader
cannot rebuild, and processes that have torch loaded already use torch. A checkpoint of the
Marin et al. 2020 baseline (:mod:`canon.baselines.marin`, whose maps need both shapes) runs on torch,
its map X -> Y :func:`canon.baselines.marin.match` of the prepared shapes (``--backend numpy``
refuses it).

What is done to the inputs before embedding (and undone on the map):

- vertices no face uses are dropped (they would enter the PointNet max-pool and change every
  embedding); the map is given back on the original indices: a dropped source vertex gets
  the map of its nearest kept vertex, and target indices are only ever kept vertices;
- ``--up AXIS``: the inputs' up axis, rotated (a proper 90-degree rotation, never a mirror)
  onto the model's (``config.up_axis``, y for every shipped model);
- ``--rescale``: for models with ``normalize: center`` (which keep the units they were
  trained in), each shape is scaled so that its size (RMS radius of a voxel thinning,
  :func:`canon.training.data.normalization`) matches the training shapes'; without it a size more
  than 1.5x off is reported. Models with ``normalize: unit`` need neither.

Very large inputs: the embedding runs in chunks of :data:`canon.matching.api.EMBED_CHUNK` points with
the exact max-pool (:func:`canon.matching.api.embed_chunked`), and the nearest-neighbour search keeps
tens of MiB of scratch, so memory stays O(n) (about 1.3 KB a point); time grows as n_x * n_y.
Nothing is subsampled for the map; pictures draw at most :data:`PICTURE_MAX` points.
See docs/matching.md.
"""
from __future__ import annotations

import argparse
import base64
import io
import json
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

if "numpy" not in sys.modules:
    # OpenBLAS's idle threads spin for 2^28 cycles by default; on the shared 2-core machine the
    # spinning thread starves its partner, and the NumPy forward (canon.nets.numpy_forward) took
    # 1.0-1.1 s a FAUST_r shape instead of 0.3-0.4 s (load 6). Only takes effect before
    # NumPy's first import (python -m canon match); a user's own setting wins.
    os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", "4")

import numpy as np

from data_tools.cache import atomic_write_bytes
from data_tools.io import CLOUD_FORMATS, MESH_FORMATS, ShapeFileError, read_mesh, read_points

from .command import run_command
from .matching.neighbors import CSLS_K, SEARCHES, nearest_neighbors_numpy

#: fewest points (vertices used by a face, for a mesh) a shape may have
MIN_POINTS = 16
#: pictures (PNG and HTML) draw at most this many points / faces of a shape
PICTURE_MAX = 60_000
#: a run's nearest-neighbour searches use NumPy up to this many distances in all (n_x * n_y
#: summed over pairs; ~8 FAUST_r pairs), numba's faster kernel beyond (it costs an import)
NUMPY_NN_WORK = 200_000_000
#: ``--backend`` / ``$CANON_BACKEND``: which runtime embeds the shapes (see :class:`Matcher`)
BACKENDS = ("auto", "numpy", "torch")
#: ``auto`` embeds with NumPy (no torch import) for runs of at most this many distinct shapes
NUMPY_MAX_SHAPES = 16
SHAPE_FORMATS = tuple(sorted(set(MESH_FORMATS) | set(CLOUD_FORMATS)))
AXES = "xyz"


class MatchError(ValueError):
    """An input that cannot be matched; the message names the file and the problem."""


# ----------------------------------------------------------------------------- inputs

def read_shape(path, check_topology: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Any shape data_tools reads: ``(V (n, 3) float64, F (m, 3) int64 or None)``.

    .off / .obj: meshes; .ply: a mesh if it has faces, else a point cloud; .xyz / .txt /
    .pts: point clouds. Raises :class:`data_tools.io.ShapeFileError` naming the file.
    ``check_topology``: also warn about non-manifold edges and several components
    (:func:`data_tools.io.validate_mesh`; ~0.2 s a 5000-vertex mesh, plus scipy's import).
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext in (".off", ".obj"):
        return read_mesh(path, check_topology=check_topology)
    if ext == ".ply":
        try:
            return read_mesh(path, check_topology=check_topology)
        except ShapeFileError as e:
            if "no faces" not in e.problem:
                raise
        return read_points(path), None
    if ext in CLOUD_FORMATS:
        return read_points(path), None
    raise ShapeFileError(path, f"unknown shape format {ext!r}; canon reads "
                               f"{', '.join(SHAPE_FORMATS)}")


def up_rotation(up_from: int, up_to: int) -> np.ndarray:
    """A rotation (det +1) by 90 degrees about the third axis taking axis ``up_from`` to
    ``up_to`` (identity when equal): ``points @ R.T`` puts the inputs' up axis where the
    model's is."""
    R = np.eye(3)
    if up_from != up_to:
        a, b = up_from, up_to
        R[a, a] = R[b, b] = 0.0
        R[b, a] = 1.0      # e_a -> e_b
        R[a, b] = -1.0     # e_b -> -e_a
    return R


@dataclass
class Input:
    """One shape as read and as the model sees it."""

    path: Path
    name: str
    V: np.ndarray                  # (n, 3) float64, as in the file
    F: np.ndarray | None           # (m, 3) int64 into V, or None (point cloud)
    keep: np.ndarray               # (n_k,) int64: the vertices that are embedded
    Fk: np.ndarray | None          # faces in the kept indexing
    P: np.ndarray                  # (n_k, 3) float32: kept vertices in the model's frame
    notes: list = field(default_factory=list)
    phi: np.ndarray | None = None  # (n_k, k) embedding, computed once
    basis: object = None           # spectral basis, computed once (ZoomOut)

    @property
    def n(self) -> int:
        return self.V.shape[0]

    def describe(self) -> str:
        kind = f"{self.n} vertices, {len(self.F)} faces" if self.F is not None else \
            f"{self.n} points (point cloud)"
        return f"{self.path} ({kind}{'; ' + '; '.join(self.notes) if self.notes else ''})"


def shape_input(name: str, V, F=None) -> Input:
    """An :class:`Input` of arrays as they are (all points kept, no rotation or scaling): for
    drawing a map between shapes that did not come through :func:`prepare_input`, e.g.
    :func:`write_html` for the shapes of a prepared dataset (:mod:`canon.evaluation.evaluate`)."""
    V = np.asarray(V, np.float64)
    F = None if F is None or len(F) == 0 else np.asarray(F, np.int64)
    return Input(Path(name), name, V, F, np.arange(V.shape[0]), F, V.astype(np.float32))


def prepare_input(path, *, name=None, up: int = 1, model_up: int = 1,
                  rescale_to: float | None = None, reference_radius: float | None = None,
                  shape=None, check_topology: bool = True) -> Input:
    """Read (or take ``shape = (V, F)``), check, drop unused vertices, rotate and scale."""
    from .nets.numpy_forward import normalization     # canon.training.data's, without its torch import

    path = Path(path)
    V, F = read_shape(path, check_topology) if shape is None else shape
    V = np.asarray(V, np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise MatchError(f"{path}: empty shape (no points)")
    if not np.isfinite(V).all():
        bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
        raise MatchError(f"{path}: {bad.size} points with NaN/inf coordinates (first: {bad[0]})")
    notes = []
    if F is not None:
        F = np.asarray(F, np.int64)
        used = np.zeros(V.shape[0], bool)
        used[F.ravel()] = True
        keep = np.flatnonzero(used)
        if keep.size < V.shape[0]:
            notes.append(f"{V.shape[0] - keep.size} vertices no face uses: not embedded, "
                         "mapped as their nearest kept vertex")
        remap = np.full(V.shape[0], -1, np.int64)
        remap[keep] = np.arange(keep.size)
        Fk = remap[F]
    else:
        keep, Fk = np.arange(V.shape[0]), None
    if keep.size < MIN_POINTS:
        what = "vertices used by faces" if F is not None else "points"
        raise MatchError(f"{path}: only {keep.size} {what}; matching needs at least {MIN_POINTS}")
    P = V[keep] @ up_rotation(up, model_up).T
    try:
        _, radius = normalization(P, "unit")
    except ValueError:
        raise MatchError(f"{path}: the points span no volume (all equal, or on a line)") from None
    if rescale_to is not None:
        P = P * (rescale_to / radius)
        notes.append(f"scaled x{rescale_to / radius:.3g} to the model's training size")
    elif reference_radius is not None:
        ratio = radius / reference_radius
        if not 1 / 1.5 <= ratio <= 1.5:
            notes.append(f"WARNING: {ratio:.3g}x the size of the model's training shapes; "
                         "--rescale scales it to them")
    if up != model_up:
        notes.append(f"rotated {AXES[up]}-up -> {AXES[model_up]}-up")
    return Input(path, name or path.stem, V, F, keep, Fk, P.astype(np.float32), notes)


def lift_map(map_kept: np.ndarray, x: Input, y: Input) -> np.ndarray:
    """A map between kept vertices -> the map on X's original vertices, into Y's original
    indices; dropped source vertices take the map of their nearest kept vertex."""
    out = np.empty(x.n, np.int64)
    out[x.keep] = y.keep[np.asarray(map_kept, np.int64)]
    if x.keep.size < x.n:
        dropped = np.setdiff1d(np.arange(x.n), x.keep)
        near = nearest_neighbors_numpy(x.V[dropped], x.V[x.keep])
        out[dropped] = out[x.keep[near]]
    return out


# ----------------------------------------------------------------------------- pairs

def _shape_files(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in SHAPE_FORMATS)
    if not files:
        raise MatchError(f"{folder}: no shape files ({', '.join(SHAPE_FORMATS)})")
    return files


def _find(name: str, root: Path, listfile: Path, lineno: int) -> Path:
    for cand in [Path(name), root / name] + [root / (name + ext) for ext in SHAPE_FORMATS]:
        if cand.is_file():
            return cand
    raise MatchError(f"{listfile}:{lineno}: no shape file {name!r} (looked in {root}, "
                     f"with the extensions {', '.join(SHAPE_FORMATS)})")


def read_pairs(listfile, root=None) -> list[tuple[Path, Path]]:
    """``SOURCE TARGET`` per line (``#`` comments, blank lines skipped); names are paths,
    relative ones against ``root`` (default: the list's folder), the extension optional."""
    listfile = Path(listfile)
    if not listfile.is_file():
        raise MatchError(f"{listfile}: no such pairs file")
    root = Path(root) if root else listfile.parent
    pairs = []
    for lineno, line in enumerate(listfile.read_text().splitlines(), 1):
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        if len(parts) != 2:
            raise MatchError(f"{listfile}:{lineno}: expected 'SOURCE TARGET', got {line.strip()!r}")
        pairs.append((_find(parts[0], root, listfile, lineno), _find(parts[1], root, listfile, lineno)))
    if not pairs:
        raise MatchError(f"{listfile}: no pairs")
    return pairs


def collect_pairs(paths, pairs_file=None, root=None) -> list[tuple[Path, Path]]:
    """The pairs a command line asks for (see the module docstring)."""
    paths = [Path(p) for p in paths]
    if pairs_file:
        if paths:
            raise MatchError("give either --pairs LIST or SOURCE TARGET, not both")
        return read_pairs(pairs_file, root)
    if len(paths) == 1 and paths[0].is_dir():
        files = _shape_files(paths[0])
        return [(a, b) for a in files for b in files if a != b]
    if len(paths) == 2 and paths[0].is_dir() and paths[1].is_dir():
        return [(a, b) for a in _shape_files(paths[0]) for b in _shape_files(paths[1])
                if a.resolve() != b.resolve()]
    if len(paths) == 2:
        for p in paths:
            if p.is_dir():
                raise MatchError(f"{p}: a folder; give two files, two folders, or one folder")
        return [(paths[0], paths[1])]
    raise MatchError("give SOURCE TARGET (files), one or two folders, or --pairs LIST.txt")


def _unique_names(files: list[Path]) -> dict[Path, str]:
    stems: dict[str, list[Path]] = {}
    for f in files:
        stems.setdefault(f.stem, []).append(f)
    out = {}
    for stem, fs in stems.items():
        for f in fs:
            out[f] = stem if len(fs) == 1 else f"{f.parent.name}_{stem}"
    if len(set(out.values())) < len(out):     # same folder name and stem: number them
        out = {f: f"{i:04d}_{f.stem}" for i, f in enumerate(files)}
    return out


# ----------------------------------------------------------------------------- pictures

def _picture_subset(s: Input, rng) -> tuple[np.ndarray, np.ndarray | None]:
    """(point indices, faces or None) to draw: all of a mesh up to PICTURE_MAX faces, else
    a random subset of points (drawn as dots)."""
    if s.F is not None and len(s.F) <= PICTURE_MAX:
        return np.arange(s.n), s.F
    pts = s.keep
    if pts.size > PICTURE_MAX:
        pts = np.sort(rng.choice(pts, PICTURE_MAX, replace=False))
    return pts, None


def _png_bytes(img: np.ndarray) -> bytes:
    """(h, w, 3) uint8 -> PNG file bytes (no filter, zlib), without matplotlib or PIL."""
    import struct
    import zlib

    h, w, _ = img.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), img.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(tag, data):
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def _zbuffer_write(pix, depth, owner, colour, img, zbuf, zown):
    """Draw fragments: pixel index ``pix`` into the flattened image, ``depth`` (larger is
    nearer), ``owner`` (the face / point it comes from), ``colour`` (n, 3). A pixel shows its
    nearest fragment, and among equally near ones that of the lowest owner, whatever the
    order fragments come in (what drawing the owners one by one with a strict depth test
    gives). zown (h, w) int64 keeps each pixel's owner."""
    if pix.size == 0:
        return
    order = np.lexsort((owner, -depth, pix))
    pix, depth, owner = pix[order], depth[order], owner[order]
    first = np.ones(pix.size, bool)
    first[1:] = pix[1:] != pix[:-1]
    pix, depth, owner, colour = pix[first], depth[first], owner[first], colour[order[first]]
    zf, of, imf = zbuf.reshape(-1), zown.reshape(-1), img.reshape(-1, 3)
    win = (depth > zf[pix]) | ((depth == zf[pix]) & (owner < of[pix]))
    zf[pix[win]] = depth[win]
    of[pix[win]] = owner[win]
    imf[pix[win]] = colour[win]


#: candidate pixels a rasterising step holds at once (~100 bytes each)
RASTER_BATCH = 1 << 19


def _boxes(lo_x, hi_x, lo_y, hi_y, w, h):
    """The pixels whose centres can lie in [lo_x, hi_x] x [lo_y, hi_y] (pixel p's centre is
    p + 0.5), clipped to the image: inclusive int bounds (x0, x1, y0, y1), x1 < x0 or
    y1 < y0 when none; with a margin of 0.01 pixel for the barycentric tolerance."""
    x0 = np.maximum(np.ceil(lo_x - 0.51), 0).astype(np.int64)
    x1 = np.minimum(np.floor(hi_x - 0.49), w - 1).astype(np.int64)
    y0 = np.maximum(np.ceil(lo_y - 0.51), 0).astype(np.int64)
    y1 = np.minimum(np.floor(hi_y - 0.49), h - 1).astype(np.int64)
    return x0, x1, y0, y1


def _box_batches(x0, x1, y0, y1):
    """Group boxes by size, width and height each exact up to 16 pixels and rounded up to a
    power of two above, in batches of about :data:`RASTER_BATCH` pixels: yields
    (indices, ox (1, 1, W), oy (1, H, 1)), the offsets of a W x H box."""
    live = np.flatnonzero((x1 >= x0) & (y1 >= y0))

    def rounded(n):
        return np.where(n <= 16, n, 1 << np.ceil(np.log2(np.maximum(n, 1))).astype(np.int64))

    bw, bh = rounded(x1[live] - x0[live] + 1), rounded(y1[live] - y0[live] + 1)
    key = bw * (1 << 32) + bh
    order = np.argsort(key, kind="stable")
    keys, starts = np.unique(key[order], return_index=True)
    for kv, s0, s1 in zip(keys, starts, np.r_[starts[1:], order.size]):
        W, H = int(kv >> 32), int(kv & 0xFFFFFFFF)
        idx = live[order[s0:s1]]
        step = max(1, RASTER_BATCH // (W * H))
        for s in range(0, idx.size, step):
            yield idx[s:s + step], np.arange(W)[None, None, :], np.arange(H)[None, :, None]


def _raster_triangles(xy, z, faces, col, shade, img, zbuf):
    """Z-buffered triangles with interpolated vertex colours times a per-face shade, in
    NumPy: the pixel centres of each face's bounding box are tested by their barycentric
    coordinates, faces grouped by box size. Writes img (h, w, 3) float64 in [0, 1] and zbuf
    (h, w); a pixel covered by several faces at the same depth shows the first face."""
    h, w = zbuf.shape
    zown = np.full((h, w), np.iinfo(np.int64).max)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    ax, ay, bx, by, cx, cy = xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1]
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    x0, x1, y0, y1 = _boxes(np.minimum(np.minimum(ax, bx), cx), np.maximum(np.maximum(ax, bx), cx),
                            np.minimum(np.minimum(ay, by), cy), np.maximum(np.maximum(ay, by), cy),
                            w, h)
    x1 = np.where(np.abs(area) < 1e-12, x0 - 1, x1)       # degenerate faces draw nothing
    for t, ox, oy in _box_batches(x0, x1, y0, y1):
        px = x0[t, None, None] + ox                         # (T, 1, S)
        py = y0[t, None, None] + oy                         # (T, S, 1)
        fx, fy = px + 0.5, py + 0.5
        A = area[t, None, None]
        tax, tay, tbx, tby, tcx, tcy = (v[t, None, None] for v in (ax, ay, bx, by, cx, cy))
        w0 = ((tbx - fx) * (tcy - fy) - (tby - fy) * (tcx - fx)) / A
        w1 = ((tcx - fx) * (tay - fy) - (tcy - fy) * (tax - fx)) / A
        w2 = 1.0 - w0 - w1
        ok = ((w0 >= -1e-6) & (w1 >= -1e-6) & (w2 >= -1e-6)
              & (px <= x1[t, None, None]) & (py <= y1[t, None, None]))
        ti, iy, ix = np.nonzero(ok)
        f = t[ti]
        w0, w1, w2 = w0[ti, iy, ix], w1[ti, iy, ix], w2[ti, iy, ix]
        fa, fb, fc = a[f], b[f], c[f]
        depth = w0 * z[fa] + w1 * z[fb] + w2 * z[fc]
        colour = np.clip(shade[f, None] * (w0[:, None] * col[fa] + w1[:, None] * col[fb]
                                           + w2[:, None] * col[fc]), 0.0, 1.0)
        pix = (y0[f] + iy) * w + x0[f] + ix
        _zbuffer_write(pix, depth, f, colour, img, zbuf, zown)


def _raster_points(xy, z, col, r, img, zbuf):
    """Z-buffered square dots of (2r + 1) pixels a side, one colour each (NumPy); a pixel
    covered by several dots at the same depth shows the first."""
    h, w = zbuf.shape
    zown = np.full((h, w), np.iinfo(np.int64).max)
    cx, cy = xy[:, 0].astype(np.int64), xy[:, 1].astype(np.int64)   # truncation, as int()
    side = 2 * r + 1
    off = np.arange(-r, r + 1)
    step = max(1, RASTER_BATCH // (side * side))
    for s in range(0, xy.shape[0], step):
        i = np.arange(s, min(s + step, xy.shape[0]))
        px = cx[i, None, None] + off[None, None, :]
        py = cy[i, None, None] + off[None, :, None]
        ii, iy, ix = np.nonzero((px >= 0) & (px < w) & (py >= 0) & (py < h))
        p = i[ii]
        _zbuffer_write((cy[p] + off[iy]) * w + cx[p] + off[ix], z[p], p, col[p], img, zbuf, zown)


def render_panel(points, faces, colors, up: str = "y", size=(420, 560), azim=None,
                 elev: float = 8.0) -> np.ndarray:
    """One shape as an (h, w, 3) uint8 image: orthographic view, z-buffered triangles with
    the vertex colours interpolated and Lambert shading from a light near the camera, or
    dots for a point cloud. The camera looks across the shape's thinner horizontal extent
    (``azim`` None) as :func:`canon.pictures.plots.render_pairs` does."""
    from .pictures.plots import _display

    q = _display(points, up)
    ext = q.max(0) - q.min(0)
    if azim is None:
        azim = -90.0 if ext[1] <= ext[0] else 0.0
    a, e = np.deg2rad(azim), np.deg2rad(elev)
    cam = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    upv = np.cross(cam, right)
    w, h = size
    u, v, z = q @ right, q @ upv, q @ cam
    scale = 0.92 * min(w / max(np.ptp(u), 1e-12), h / max(np.ptp(v), 1e-12))
    xy = np.stack([w / 2 + scale * (u - (u.max() + u.min()) / 2),
                   h / 2 - scale * (v - (v.max() + v.min()) / 2)], 1)
    img = np.ones((h, w, 3))
    zbuf = np.full((h, w), -np.inf)
    col = np.ascontiguousarray(colors, np.float64)
    if faces is not None and len(faces):
        f = np.ascontiguousarray(faces, np.int64)
        t = q[f]
        nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
        light = cam + 0.4 * right + 0.3 * upv
        light /= np.linalg.norm(light)
        shade = 0.45 + 0.55 * np.abs(nrm @ light)
        _raster_triangles(xy, z, f, col, shade, img, zbuf)
    else:
        r = max(1, int(round(0.6 * np.sqrt(w * h / max(len(q), 1)) / 4)))
        _raster_points(xy, z, col, min(r, 4), img, zbuf)
    return (img * 255 + 0.5).astype(np.uint8)


def write_picture(path, x: Input, y: Input, map_xy: np.ndarray, caption: str, up: str) -> Path:
    """match.png: the source (left) coloured by the colours pulled back through the map from
    the target (right), which is coloured by its coordinates
    (:func:`canon.pictures.plots.coordinate_colors`); a good map gives corresponding parts the same
    colour. At most :data:`PICTURE_MAX` faces / points a shape are drawn."""
    from .pictures.plots import coordinate_colors

    rng = np.random.default_rng(0)
    colors_y = coordinate_colors(y.V)
    colors_x = colors_y[map_xy]
    panels = []
    for s, colors in ((x, colors_x), (y, colors_y)):
        idx, faces = _picture_subset(s, rng)
        if faces is not None:
            panels.append(render_panel(s.V, faces, colors, up))
        else:
            panels.append(render_panel(s.V[idx], None, colors[idx], up))
    gap = np.full((panels[0].shape[0], 8, 3), 255, np.uint8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_output(path, _png_bytes(np.concatenate([panels[0], gap, panels[1]], axis=1)))
    return path


_HTML = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
html,body{margin:0;height:100%;overflow:hidden}
body{font:13px sans-serif;background:#fff;color:#222;display:flex;flex-direction:column}
#bar{padding:6px 10px;border-bottom:1px solid #ddd;flex:none}
#view{display:flex;flex:1;min-height:0}
canvas{flex:1;min-width:0;height:100%;display:block;touch-action:none}
</style></head><body>
<div id="bar">__TITLE__ &mdash; drag to rotate (both shapes together), wheel to zoom,
double-click to reset. Left: source, colours pulled back through the map; right: target.</div>
<div id="view"><canvas id="c0"></canvas><canvas id="c1"></canvas></div>
<script>
"use strict";
const DATA = __DATA__;
function dec(b64, T){const s=atob(b64);const u=new Uint8Array(s.length);
  for(let i=0;i<s.length;i++)u[i]=s.charCodeAt(i);return new T(u.buffer);}
const shapes = DATA.shapes.map(s => ({name:s.name, label:s.label, p:dec(s.points,Float32Array),
  f:s.faces?dec(s.faces,Uint32Array):null, c:dec(s.colors,Uint8Array)}));
let yaw=0, pitch=0, zoom=1;
function draw(ci){
  const cv=document.getElementById("c"+ci), s=shapes[ci];
  const w=cv.clientWidth, h=cv.clientHeight, dpr=window.devicePixelRatio||1;
  if(cv.width!==Math.round(w*dpr)||cv.height!==Math.round(h*dpr)){cv.width=Math.round(w*dpr);cv.height=Math.round(h*dpr);}
  const g=cv.getContext("2d"); g.setTransform(dpr,0,0,dpr,0,0);
  g.fillStyle="#fff"; g.fillRect(0,0,w,h);
  const cy=Math.cos(yaw), sy=Math.sin(yaw), cp=Math.cos(pitch), sp=Math.sin(pitch);
  const n=s.p.length/3, q=new Float32Array(3*n), r3=new Float32Array(3*n), sc=0.45*Math.min(w,h)*zoom;
  for(let i=0;i<n;i++){
    const x=s.p[3*i], y=s.p[3*i+1], z=s.p[3*i+2];
    const x1=cy*x+sy*z, z1=-sy*x+cy*z;           // yaw about the vertical (y)
    const y2=cp*y-sp*z1, z2=sp*y+cp*z1;          // pitch about the horizontal
    q[3*i]=w/2+sc*x1; q[3*i+1]=h/2-sc*y2; q[3*i+2]=z2; r3[3*i]=x1; r3[3*i+1]=y2; r3[3*i+2]=z2;
  }
  if(s.f){
    const m=s.f.length/3, depth=new Float32Array(m), order=new Uint32Array(m);
    for(let t=0;t<m;t++){order[t]=t;depth[t]=q[3*s.f[3*t]+2]+q[3*s.f[3*t+1]+2]+q[3*s.f[3*t+2]+2];}
    order.sort((a,b)=>depth[a]-depth[b]);       // far (negative z) first: painter's order
    for(let k=0;k<m;k++){
      const t=order[k], a=s.f[3*t], b=s.f[3*t+1], c=s.f[3*t+2];
      const ux=r3[3*b]-r3[3*a], uy=r3[3*b+1]-r3[3*a+1], uz=r3[3*b+2]-r3[3*a+2];
      const vx=r3[3*c]-r3[3*a], vy=r3[3*c+1]-r3[3*a+1], vz=r3[3*c+2]-r3[3*a+2];
      const nx=uy*vz-uz*vy, ny=uz*vx-ux*vz, nz=ux*vy-uy*vx;
      const len=Math.hypot(nx,ny,nz)+1e-30;          // light from the viewer, a little up-left
      const shade=0.4+0.6*Math.abs(-0.3*nx+0.3*ny+0.9*nz)/(len*1.0);
      const r=(s.c[3*a]+s.c[3*b]+s.c[3*c])/3*shade, gg=(s.c[3*a+1]+s.c[3*b+1]+s.c[3*c+1])/3*shade,
            bb=(s.c[3*a+2]+s.c[3*b+2]+s.c[3*c+2])/3*shade;
      const col="rgb("+(r|0)+","+(gg|0)+","+(bb|0)+")";
      g.fillStyle=col; g.strokeStyle=col; g.lineWidth=0.5;
      g.beginPath(); g.moveTo(q[3*a],q[3*a+1]); g.lineTo(q[3*b],q[3*b+1]); g.lineTo(q[3*c],q[3*c+1]);
      g.closePath(); g.fill(); g.stroke();
    }
  } else {
    const order=new Uint32Array(n); for(let i=0;i<n;i++)order[i]=i;
    order.sort((a,b)=>q[3*a+2]-q[3*b+2]);
    const r=Math.max(1.5, 2.5*zoom);
    for(let k=0;k<n;k++){const i=order[k];
      g.fillStyle="rgb("+s.c[3*i]+","+s.c[3*i+1]+","+s.c[3*i+2]+")";
      g.fillRect(q[3*i]-r/2,q[3*i+1]-r/2,r,r);}
  }
  g.fillStyle="#222"; g.fillText(s.label+": "+s.name, 8, 16);
}
function drawAll(){draw(0);draw(1);}
let drag=null;
for(const id of ["c0","c1"]){
  const cv=document.getElementById(id);
  cv.addEventListener("pointerdown",e=>{drag=[e.clientX,e.clientY];cv.setPointerCapture(e.pointerId);});
  cv.addEventListener("pointermove",e=>{if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;
    pitch=Math.max(-1.5,Math.min(1.5,pitch+(e.clientY-drag[1])*0.01));drag=[e.clientX,e.clientY];drawAll();});
  cv.addEventListener("pointerup",()=>{drag=null;});
  cv.addEventListener("wheel",e=>{e.preventDefault();zoom*=Math.exp(-e.deltaY*0.001);drawAll();},{passive:false});
  cv.addEventListener("dblclick",()=>{yaw=0;pitch=0;zoom=1;drawAll();});
}
window.addEventListener("resize",drawAll);
drawAll();
document.title=document.title+" (drawn)";
console.log("canon view drawn: "+shapes.map(s=>s.label+" "+s.p.length/3).join(", "));
</script></body></html>
"""


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def write_html(path, x: Input, y: Input, map_xy: np.ndarray, title: str, up: str) -> Path:
    """One self-contained HTML page (no network, no library): source and target side by
    side on two canvases, the target coloured by its coordinates and the source by the
    colours pulled back through ``map_xy``, rotated together by dragging, zoomed by the
    wheel. Meshes are drawn as shaded triangles (painter's order), point clouds as dots;
    at most :data:`PICTURE_MAX` faces / points a shape."""
    from .pictures.plots import _TO_DISPLAY, coordinate_colors

    # display frame: the page's vertical is its y; plots' display frame has z up, so turn
    # the world's up onto z and then z onto the page's y.
    to_page = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float) @ _TO_DISPLAY[up]
    rng = np.random.default_rng(0)
    colors_y = coordinate_colors(y.V)
    colors_x = colors_y[map_xy]
    shapes = []
    for s, colors, label in ((x, colors_x, "source"), (y, colors_y, "target")):
        idx, faces = _picture_subset(s, rng)
        q = s.V[idx] @ to_page.T
        q = q - (q.max(0) + q.min(0)) / 2
        q = q / max(float(np.abs(q).max()), 1e-12)
        shapes.append({"name": s.name, "label": label,
                       "points": _b64(q.astype("<f4")),
                       "faces": _b64(faces.astype("<u4")) if faces is not None else None,
                       "colors": _b64((np.clip(colors[idx], 0, 1) * 255).astype(np.uint8))})
    html = _HTML.replace("__TITLE__", _escape(title)).replace(
        "__DATA__", json.dumps({"shapes": shapes}))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_output(path, html.encode("utf-8"))
    return path


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


# ----------------------------------------------------------------------------- matching

def _requested_backend(backend: str | None) -> str:
    """``backend``, or ``$CANON_BACKEND`` when None (default ``auto``), checked."""
    if backend is None:
        backend = os.environ.get("CANON_BACKEND", "").strip().lower() or "auto"
        if backend not in BACKENDS:
            raise MatchError(f"CANON_BACKEND={backend!r}: expected one of {', '.join(BACKENDS)}")
    if backend not in BACKENDS:
        raise MatchError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


def choose_backend(backend: str | None, *, refine: str = "none", n_shapes: int | None = None) -> str:
    """``"numpy"`` or ``"torch"``: the runtime that embeds the shapes of a run.

    ``backend``: ``"numpy"`` / ``"torch"`` force it; ``"auto"`` or None (then
    ``$CANON_BACKEND``, default ``auto``) gives torch when the run refines with ZoomOut (its
    maps stay exactly those of ``canon.match(..., refine="zoomout")``; the eigenproblems
    dominate such a run anyway), when torch is imported already (nothing left to save), or
    for more than :data:`NUMPY_MAX_SHAPES` distinct shapes (where torch's forward, a little
    faster, pays for its import); NumPy (:mod:`canon.nets.numpy_forward`, no torch import)
    otherwise."""
    backend = _requested_backend(backend)
    if backend != "auto":
        return backend
    if refine != "none" or "torch" in sys.modules:
        return "torch"
    if n_shapes is not None and n_shapes > NUMPY_MAX_SHAPES:
        return "torch"
    return "numpy"


class Matcher:
    """A model plus per-shape caches: each shape is read, embedded (and given its spectral
    basis) once, however many pairs it is in.

    ``backend`` (:func:`choose_backend`): ``"numpy"`` embeds with
    :class:`canon.nets.numpy_forward.NumpyModel` (torch is never imported; the embedding equals
    torch's to float32 rounding), ``"torch"`` with :func:`canon.matching.api.embed_chunked`;
    ``"auto"`` / None picks one from the run (``n_shapes``: its distinct shapes). A
    checkpoint that the torch-free reader cannot rebuild is loaded with torch under
    ``auto`` (with a note, :attr:`notes`) and is an error under ``numpy``, as is a Marin
    baseline checkpoint (:attr:`pairwise`: :func:`canon.baselines.marin.match` maps each pair). The
    chosen one is :attr:`backend`."""

    def __init__(self, model_spec: str = "faust_r", *, up: str | None = None,
                 rescale: bool = False, refine: str = "none", schedule=None,
                 backend: str | None = None, n_shapes: int | None = None,
                 search: str = "nn"):
        from . import checkpoint
        from .nets import numpy_forward

        self.model_spec = model_spec
        self.model_path = checkpoint.resolve_model(model_spec)
        forced = _requested_backend(backend) == "numpy"
        self.backend = choose_backend(backend, refine=refine, n_shapes=n_shapes)
        self.notes = []
        self.model = None
        if self.backend == "numpy":
            try:
                ckpt = checkpoint.read_checkpoint(self.model_path)
            except checkpoint.TorchNeeded as e:
                if forced:
                    raise MatchError(f"--backend numpy: {e}") from None
                self.notes.append(f"{e}; embedding with torch instead")
                self.backend = "torch"
            else:
                arch = ckpt["arch"]
                if isinstance(arch, dict) and arch.get("method") == "marin":   # canon.baselines.marin
                    why = (f"{self.model_path}: a Marin et al. 2020 baseline checkpoint (its "
                           "maps need both shapes, canon.baselines.marin.match), which the NumPy forward "
                           "does not run")
                    if forced:
                        raise MatchError(f"--backend numpy: {why}; use --backend torch")
                    self.notes.append(f"{why}; matching with torch")
                    self.backend = "torch"
                else:
                    self.model = numpy_forward.NumpyModel(ckpt, self.model_path)
        if self.model is None:
            from .matching.api import load_model

            self.model = load_model(self.model_path)
        #: the Marin baseline (canon.nets.marin.MarinNet): no per-shape embedding, a map per pair
        self.pairwise = bool(getattr(self.model, "pairwise", False))
        if self.pairwise and self.model.stage == "basis":
            self.notes.append(f"{self.model_path}: a stage-'basis' Marin checkpoint: its "
                              "descriptor network is untrained, so its maps are meaningless")
        cfg = self.model.config
        self.model_up = int(cfg.up_axis)
        self.up = AXES.index(up) if up else self.model_up
        self.normalize = cfg.normalize
        self.reference_radius = None
        if cfg.normalize != "unit":
            self.reference_radius = self._reference_radius()
        if rescale and self.reference_radius is None and cfg.normalize != "unit":
            raise MatchError(f"--rescale: the training size of {model_spec} is not known "
                             "(only shipped models record it)")
        self.rescale = rescale and cfg.normalize != "unit"
        if refine not in ("none", "zoomout"):
            raise MatchError(f"--refine must be none or zoomout, got {refine!r}")
        self.refine = refine
        if search not in SEARCHES:
            raise MatchError(f"--search must be one of {', '.join(SEARCHES)}, got {search!r}")
        if search != "nn" and self.pairwise:
            raise MatchError(f"--search {search}: {self.model_path} is a Marin et al. 2020 "
                             "baseline, whose maps canon.baselines.marin.match makes")
        #: how a map is read from the two embeddings (canon.matching.neighbors.search)
        self.search = search
        self.schedule = None            # (k0, k1, step) of ZoomOut; canon.matching.refine only if used
        if refine == "zoomout" or schedule is not None:
            from .matching.refine import DEFAULT_SCHEDULE, _check_schedule

            self.schedule = _check_schedule(schedule or DEFAULT_SCHEDULE)
        self.shapes: dict[Path, Input] = {}
        self.times = {"read": 0.0, "embed": 0.0, "match": 0.0, "refine": 0.0}
        self._nn_work = 0
        self._towards: dict[tuple, np.ndarray] = {}     # scale_from "target": X's Φ per Y

    def _reference_radius(self):
        from . import models

        try:
            for name in models.names():
                if Path(models.model_path(name)).resolve() == Path(self.model_path).resolve():
                    return models.info(name).get("reference_radius")
        except (OSError, models.UnknownModel):
            pass
        return None

    def describe(self) -> str:
        cfg = self.model.config
        forward = "NumPy, torch-free" if self.backend == "numpy" else "torch"
        return (f"{self.model_spec} ({self.model_path}; k = {cfg.k}, normalize = {cfg.normalize},"
                f" up axis {AXES[self.model_up]}; forward: {forward})")

    def embed(self, points: np.ndarray, scale: float | None = None, faces=None) -> np.ndarray:
        """Φ (n, k) float32 of points (n, 3) in the model's frame, by the chosen backend (in
        chunks of :data:`canon.nets.numpy_forward.EMBED_CHUNK` / :data:`canon.matching.api.EMBED_CHUNK`
        points, the max-pool exact); ``scale`` as in :func:`canon.matching.api.embed`; ``faces``
        (m, 3) for the DiffusionNet backbone's operators (None: a point cloud)."""
        if self.backend == "numpy":
            return self.model.embed(points, scale=scale, faces=faces)
        from .matching.api import embed, embed_chunked, is_diffusionnet

        if is_diffusionnet(self.model):
            return embed(self.model, points, scale, faces)
        return embed_chunked(self.model, points, scale=scale)

    def _phi_towards(self, x: Input, y: Input) -> np.ndarray:
        """X's embedding for matching X -> Y: ``x.phi``, or for a model with ``scale_from:
        target`` X divided by Y's RMS radius (:func:`canon.matching.api.embed_pair`), computed per
        target."""
        if getattr(self.model.config, "scale_from", "self") != "target":
            return x.phi
        from .nets.numpy_forward import normalization

        key = (x.path, y.path)
        if key not in self._towards:
            t = time.perf_counter()
            self._towards[key] = self.embed(x.P, scale=normalization(y.P, "unit")[1],
                                            faces=x.Fk)
            self.times["embed"] += time.perf_counter() - t
        return self._towards[key]

    def shape(self, path, name=None) -> Input:
        key = Path(path).resolve()
        if key not in self.shapes:
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*not used by any face")
                s = prepare_input(path, check_topology=False, name=name, up=self.up, model_up=self.model_up,
                                  rescale_to=self.reference_radius if self.rescale else None,
                                  reference_radius=self.reference_radius)
            self.times["read"] += time.perf_counter() - t
            if not self.pairwise:       # the Marin baseline embeds inside match()
                t = time.perf_counter()
                s.phi = self.embed(s.P, faces=s.Fk)
                self.times["embed"] += time.perf_counter() - t
            self.shapes[key] = s
        return self.shapes[key]

    def _basis(self, s: Input):
        if s.basis is None:       # a mesh's cotangent basis, or a point cloud's (no faces)
            from .matching.refine import spectral_basis

            try:
                s.basis = spectral_basis(s.V[s.keep].astype(np.float32), s.Fk, self.schedule[1])
            except ValueError as e:
                raise MatchError(f"{s.path}: {e}") from None
        return s.basis

    def _nearest(self, A, B) -> np.ndarray:
        """Nearest neighbours, the same map either way: NumPy while this run's searches
        total at most :data:`NUMPY_NN_WORK` distance entries, numba's kernel after that
        (its import and cache load, ~1.5-4 s, then pay off) or if numba is loaded already."""
        self._nn_work += A.shape[0] * B.shape[0]
        if self._nn_work > NUMPY_NN_WORK or "numba" in sys.modules:
            from .matching.neighbors import nearest_neighbors

            return nearest_neighbors(A, B)
        return nearest_neighbors_numpy(A, B)

    def _search(self, A, B) -> np.ndarray:
        """map (n,) int64 from the rows of A to those of B by :attr:`search`: nearest
        neighbours (:meth:`_nearest`), or CSLS (:func:`canon.matching.neighbors.csls_neighbors`,
        whose inner search is :meth:`_nearest`)."""
        if self.search == "csls":
            from .matching.neighbors import csls_neighbors

            return csls_neighbors(A, B, nearest=self._nearest)
        return self._nearest(A, B)

    def match(self, x: Input, y: Input) -> np.ndarray:
        """map_xy (n_x,) int64 over X's original vertices, into Y's (kept) vertices."""
        t = time.perf_counter()
        if self.pairwise:
            # the Marin baseline: C_est is solved from both shapes' bases and descriptors, and
            # canon.baselines.marin.match embeds X and Y anew for every pair (the per-shape cache of
            # the embedding does not apply; its time counts as "match")
            from .baselines.marin import match as marin_match

            m = marin_match(x.P, y.P, self.model)
        else:
            m = self._search(self._phi_towards(x, y), y.phi)
        self.times["match"] += time.perf_counter() - t
        if self.refine == "zoomout":
            t = time.perf_counter()
            from .matching.refine import zoomout

            m = zoomout(m, self._basis(x), self._basis(y), self.schedule)
            self.times["refine"] += time.perf_counter() - t
        t = time.perf_counter()
        out = lift_map(m, x, y)
        self.times["match"] += time.perf_counter() - t
        return out


def _write_output(path: Path, data: bytes) -> None:
    """Every output file is written whole or not at all (temporary file + rename): a run
    killed half-way leaves no truncated map or picture under its final name."""
    atomic_write_bytes(path, data, sync=False)


def write_map(out: Path, map_xy: np.ndarray) -> list[Path]:
    """map.npy and map.txt of one pair in the folder ``out`` (map_xy: (n_x,) int)."""
    out.mkdir(parents=True, exist_ok=True)
    npy, txt = io.BytesIO(), io.StringIO()
    np.save(npy, map_xy.astype(np.int64))
    np.savetxt(txt, map_xy, fmt="%d")
    _write_output(out / "map.npy", npy.getvalue())
    _write_output(out / "map.txt", txt.getvalue().encode())
    return [out / "map.txt", out / "map.npy"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m canon match",
        description="Match shapes with a trained model: writes map.txt / map.npy (one 0-based "
                    "target index per source vertex), match.png and optionally an HTML view.")
    ap.add_argument("inputs", nargs="*", metavar="SHAPE",
                    help="SOURCE TARGET files; or one folder (all ordered pairs of its shapes); "
                         "or two folders (every shape of the first to every shape of the second)")
    ap.add_argument("--pairs", metavar="LIST", help="a file of 'SOURCE TARGET' lines")
    ap.add_argument("--root", help="folder the names in --pairs are relative to (default: the "
                                   "list's folder); extensions may be left out")
    ap.add_argument("--out", required=True, help="output folder (one sub-folder per pair when "
                                                 "there are several)")
    ap.add_argument("--model", default="faust_r",
                    help="a shipped model name (python -m canon models) or a checkpoint path "
                         "(default faust_r)")
    ap.add_argument("--refine", choices=("none", "zoomout"), default="none",
                    help="zoomout: ZoomOut refinement (a mesh's cotangent Laplace-Beltrami "
                         "basis, a point cloud's robust_laplacian one)")
    ap.add_argument("--schedule", help="ZoomOut K0:K1:STEP (default 20:100:10)")
    ap.add_argument("--search", choices=SEARCHES, default="nn",
                    help="how the map is read from the embeddings: nn, nearest neighbours "
                         "(default, the paper's); csls, nearest neighbours with hubs "
                         "penalised (canon.matching.neighbors.csls_neighbors; full shapes; "
                         "docs/matching.md)")
    ap.add_argument("--up", choices=tuple(AXES), default=None,
                    help="the inputs' up axis (default: the model's, y); rotated onto the model's")
    ap.add_argument("--rescale", action="store_true",
                    help="scale each shape to the model's training size (models with "
                         "normalize: center; unit-normalised models are scale-free)")
    ap.add_argument("--html", metavar="FILE", help="also write a self-contained rotatable 3D "
                                                   "view (a file name: per pair, in its folder)")
    ap.add_argument("--backend", choices=BACKENDS, default=None,
                    help="what embeds the shapes: numpy (torch is not imported; ~5 s less a run "
                         "on 2 cores), torch, or auto (default; or $CANON_BACKEND): numpy for "
                         f"nearest-neighbour runs of up to {NUMPY_MAX_SHAPES} shapes, torch for "
                         "ZoomOut runs, larger batches, or when torch is loaded already")
    pic = ap.add_mutually_exclusive_group()
    pic.add_argument("--picture", dest="picture", action="store_true", default=None,
                     help="write match.png (default for a single pair)")
    pic.add_argument("--no-picture", dest="picture", action="store_false",
                     help="no match.png (default when there are several pairs)")
    return ap


def run(args) -> dict:
    """Run a parsed command line; returns a summary dict (also printed)."""
    t0 = time.perf_counter()
    pairs = collect_pairs(args.inputs, args.pairs, args.root)
    schedule = None
    if args.schedule:
        from .matching.refine import parse_schedule

        try:
            schedule = parse_schedule(args.schedule)
        except ValueError as e:
            raise MatchError(str(e)) from None
    t = time.perf_counter()
    from .checkpoint import CheckpointError   # canon.matching.api's, without importing torch

    n_shapes = len({p.resolve() for pair in pairs for p in pair})
    try:
        matcher = Matcher(args.model, up=args.up, rescale=args.rescale, refine=args.refine,
                          schedule=schedule, backend=args.backend, n_shapes=n_shapes,
                          search=args.search)
    except CheckpointError as e:
        raise MatchError(str(e)) from None
    t_model = time.perf_counter() - t
    out = Path(args.out)
    single = len(pairs) == 1
    picture = single if args.picture is None else args.picture
    names = _unique_names(sorted({p for pair in pairs for p in pair}))
    up = AXES[matcher.up]
    for note in matcher.notes:
        print(f"note: {note}", file=sys.stderr)
    print(f"model: {matcher.describe()}")
    how = (matcher.model.describe() if matcher.pairwise else
           "nearest neighbours in embedding space" + (
               f", hubs penalised (CSLS, k = {CSLS_K})" if args.search == "csls" else ""))
    if args.refine == "zoomout":
        k0, k1, step = matcher.schedule
        print(f"map: {how} + ZoomOut k = {k0}..{k1} step {step}")
    else:
        print(f"map: {how}")
    progress = pairs
    if not single:                      # one pair: no bar, and no tqdm import
        from tqdm.auto import tqdm

        progress = tqdm(pairs, desc="match", unit="pair", file=sys.stderr)
    rows, t_pic = [], 0.0
    for src, tgt in progress:
        x, y = matcher.shape(src, names[src]), matcher.shape(tgt, names[tgt])
        map_xy = matcher.match(x, y)
        folder = out if single else out / f"{x.name}__{y.name}"
        written = write_map(folder, map_xy)
        t = time.perf_counter()
        caption = (f"{Path(matcher.model_spec).stem}" + (", CSLS" if args.search == "csls" else "")
                   + (" + ZoomOut" if args.refine == "zoomout" else ""))
        if picture:
            written.append(write_picture(folder / "match.png", x, y, map_xy, caption, up))
        if args.html:
            html = Path(args.html)
            written.append(write_html(html if html.is_absolute() else folder / html,
                                      x, y, map_xy, f"{x.name} -> {y.name} ({caption})", up))
        t_pic += time.perf_counter() - t
        rows.append({"source": str(src), "target": str(tgt), "n_source": x.n, "n_target": y.n,
                     "out": str(folder)})
        if single:
            print(f"source: {x.describe()}")
            print(f"target: {y.describe()}")
            print("wrote " + ", ".join(str(p) for p in written))
    if not single:
        for s in matcher.shapes.values():
            if s.notes:
                print(f"{s.path}: {'; '.join(s.notes)}")
        import csv

        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        _write_output(out / "pairs.csv", buf.getvalue().encode())
        once = "embedded per pair" if matcher.pairwise else "each embedded once"
        print(f"{len(pairs)} pairs of {len(matcher.shapes)} shapes ({once}); "
              f"maps in {out}/SOURCE__TARGET/, list in {out / 'pairs.csv'}")
    tm = matcher.times
    total = time.perf_counter() - t0
    print(f"time: model {t_model:.2f} s, read {tm['read']:.2f} s, embed {tm['embed']:.2f} s, "
          f"match {tm['match']:.2f} s" + (f", refine {tm['refine']:.2f} s" if args.refine != "none" else "")
          + (f", pictures {t_pic:.2f} s" if picture or args.html else "") + f"; total {total:.2f} s")
    return {"pairs": rows, "backend": matcher.backend,
            "times": {**tm, "model": t_model, "pictures": t_pic, "total": total}}


def main(argv=None) -> int:
    return run_command(build_parser(), lambda args: run(args) and 0, argv,
                       (MatchError, ShapeFileError))


if __name__ == "__main__":
    sys.exit(main())
