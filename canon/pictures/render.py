"""``canon match``'s pictures without matplotlib: a z-buffer rasteriser of shaded triangles and
splatted points (:func:`render_panel`), a PNG encoder (:func:`_png_bytes`, zlib), and the
two-panel picture of a map (:func:`write_picture`: the target coloured by its coordinates, the
source by the colours pulled back through ``map_xy`` (n_x,), x_i -> y_{map_xy[i]}).
NumPy only."""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from data_tools.cache import atomic_write_bytes

from ..matching.inputs import Input
from .plots import _display, coordinate_colors

#: pictures (PNG and HTML) draw at most this many points / faces of a shape
PICTURE_MAX = 60_000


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
    atomic_write_bytes(path, _png_bytes(np.concatenate([panels[0], gap, panels[1]], axis=1)),
                       sync=False)  # whole or not at all
    return path
