"""The files ``canon match`` reads and writes: the pairs a command line names (two files, one
or two folders, a ``--pairs`` list); for each run, a pair's map (``map.npy``,
``map.txt``), picture (``match.png``) and page (``--html``), ``pairs.csv`` (the pairs of a run
of several) and ``shapes.json``, what was done to each input shape before it was embedded.
Every file is written whole or not at all."""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from data_tools.cache import atomic_write_bytes

from ..matching.inputs import SHAPE_FORMATS, MatchError
from ..pictures.html_view import write_html
from ..pictures.render import write_picture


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



# ----------------------------------------------------------------------------- outputs

def write_output(path: Path, data: bytes) -> None:
    """Every output file is written whole or not at all (temporary file + rename): a run
    killed half-way leaves no truncated map or picture under its final name."""
    atomic_write_bytes(path, data, sync=False)


def write_map(out: Path, map_xy: np.ndarray) -> list[Path]:
    """map.npy and map.txt of one pair in the folder ``out`` (map_xy: (n_x,) int)."""
    out.mkdir(parents=True, exist_ok=True)
    npy, txt = io.BytesIO(), io.StringIO()
    np.save(npy, map_xy.astype(np.int64))
    np.savetxt(txt, map_xy, fmt="%d")
    write_output(out / "map.npy", npy.getvalue())
    write_output(out / "map.txt", txt.getvalue().encode())
    return [out / "map.txt", out / "map.npy"]


def write_shape_records(out: Path, shapes) -> Path:
    """``out/shapes.json``: for each input shape (by path) its vertex count, whether a mesh
    or a cloud, and what was done to it before embedding (:attr:`Input.record`: the up-axis
    rotation, the scale, the model's 3D frame: rotation, angle, reference, residual)."""
    rows = {str(s.path): {"name": s.name, "n": s.n, "mesh": s.F is not None, **s.record}
            for s in shapes}
    path = out / "shapes.json"
    out.mkdir(parents=True, exist_ok=True)
    write_output(path, json.dumps(rows, indent=1).encode())
    return path


def write_pairs_list(path: Path, rows: list[dict]) -> None:
    """``pairs.csv`` of a run of several pairs: one row per pair (source, target, their
    vertex counts, its folder), the columns those of the first row."""
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    write_output(path, buf.getvalue().encode())


def write_views(folder: Path, x, y, map_xy: np.ndarray, caption: str, up: str,
                picture: bool, html: str | None) -> list[Path]:
    """The pair's pictures in ``folder``: ``match.png`` when ``picture``, and the 3D page
    ``html`` (relative to the folder unless absolute) when given; map_xy (n_x,) int64, x_i ->
    y_{map_xy[i]}; ``up`` the up axis's letter. Returns the files written."""
    written = []
    if picture:
        written.append(write_picture(folder / "match.png", x, y, map_xy, caption, up))
    if html:
        html = Path(html)
        written.append(write_html(html if html.is_absolute() else folder / html,
                                  x, y, map_xy, f"{x.name} -> {y.name} ({caption})", up))
    return written


def unique_names(files: list[Path]) -> dict[Path, str]:
    """{file: the name of its shape in the outputs}: its stem, with its folder's name where
    two files share a stem, numbered (``0003_stem``) where even that repeats."""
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
