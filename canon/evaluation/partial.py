"""The SHREC'16 Partial Correspondence measure: partial shape -> the null shape of its class.

For a partial shape X and its class's null (full) shape N, with a map ``map_xn`` (n_x,)
int64 (partial vertex i -> null vertex ``map_xn[i]``, the direction the contest scores),
the error of partial vertex i is the geodesic distance on N between the predicted null
vertex and the *exact* ground-truth point (the barycentric point of ``.baryc_gt`` row i),
divided by sqrt(area(N)) and multiplied by 100. Every partial vertex is scored (the
ground truth covers them all). A shape's score is the mean over its vertices; a kind's
(cuts, holes) score is the mean of its shapes' scores, so a large shape does not outweigh a
small one (the point-pooled mean is reported beside it).

Geodesics. No all-pairs matrix is built (a 10000-vertex null shape would need 400 MB and
~10-20 min). For each pair the distinct predicted vertices are the sources: a solver
prefactored once per null shape gives, in chunks of :data:`SOURCE_CHUNK` sources, the
distance field of each source over N's vertices, and only the needed entries are kept.
The distance from a predicted vertex p to a ground-truth point g = sum_k w_k v_k (a point of
triangle (v_1, v_2, v_3)) is taken as the same weights combined over the triangle's corners,
``d(p, g) ~= sum_k w_k d(p, v_k)`` (linear interpolation of the field d(p, .) inside the
triangle, which is how a per-vertex distance field is read at a surface point). It is exact
at a corner and, by the triangle inequality, never further from the exact distance than the
triangle's size. The default solver is canon's heat method, one level (``geodesics.HeatSolver(V, F,
extrapolate=False)``, t = 0.5 h^2, intrinsic Delaunay), prefactored once per null shape:
~3 ms a source on a 10000-vertex null shape, 1.4-2.6 % mean relative error against exact
MMP on the SHREC'16 null shapes (docs/partial.md). Not the two-level "heat v2": on null_david
its subdivided level crashed (segfault) or returned NaN. Sources are shared between the
pairs of a null shape. ``--geodesics exact`` uses libigl's exact MMP from the same sources
(5-12 s a source at 10000 vertices under load: for checks), ``graph`` Dijkstra.
A corner no face uses (null_cat's 12 dropped sliver tips) is unreachable: its weight goes
to the triangle's other corners; an unreachable predicted vertex counts as N's largest
finite distance from the other sources, as in :mod:`canon.evaluation.evaluate`.

Flip: a shape is flipped when its map is closer, on average over the vertices that have a
symmetric ground truth (``.baryc_gt_sym``), to the symmetric points than to the true ones.

Area removed: ``1 - area(X) / area(N)``, clipped to [0, 1] (the partial shapes are cut from
posed copies of N, whose area is close to N's).

Usage (``python -m canon.evaluate`` dispatches here for a dataset with pairing "target" and
side arrays, e.g. ``prepare shrec16``)::

    python -m canon.partial_eval --checkpoint CKPT --data DIR --out REPORT [--split test]
        [--geodesics heat|exact|graph] [--save-maps FILE.npz] [--render]
        [--refine none|partial|zoomout|auto [--zoomout K0:K1:STEP]]
    python -m canon.partial_eval --maps FILE.npz --data DIR --out REPORT
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from data_tools.cache import (CacheError, PreparedDataset, atomic_write_bytes, atomic_write_json,
                              file_sha256)
from data_tools.sources.shrec16 import load_baryc

from ..checkpoint import CheckpointError, resolve_model
from ..matching.neighbors import CSLS_K, SEARCHES, describe_search, search as search_map
from ..matching.refine import REFINES, make_refiner
from ..pictures import plots
from ..pictures.plots import _figure, _finish
from .metrics import pck_curve
from .protocol import (canon_version, check_map, embedder, json_clean, matcher_args, pair_key,
                       save_maps, select_pairs)

#: PCK thresholds, fractions of sqrt(area(N)) (errors / 100), as canon.evaluation.evaluate
PCK_THRESHOLDS = np.linspace(0.0, 0.25, 51)
#: bins of the fraction of area removed
AREA_BINS = (0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)
#: sources per batched solve
SOURCE_CHUNK = 256
GEODESICS = ("heat", "exact", "graph")

ERROR_UNIT = ("geodesic distance on the null shape between the predicted null vertex and the "
              "exact ground-truth (barycentric) point / sqrt(area of the null shape) x 100")
POINT_RULE = ("d(p, g) for g = sum_k w_k v_k in triangle (v_1, v_2, v_3): sum_k w_k d(p, v_k), "
              "the distance field of the predicted vertex p interpolated linearly in the "
              "ground-truth triangle")
FLIP_RULE = ("a shape is flipped when the mean error of its map against the symmetric "
             "ground truth (.baryc_gt_sym) is below its mean error against the ground truth, "
             "over the vertices that have a symmetric ground truth")


# ----------------------------------------------------------------------------- geodesics

def make_solver(V, F, method: str = "heat"):
    """A geodesic solver of the null mesh with ``distances(sources) -> (k, n)`` (prefactored
    once)."""
    # libigl / potpourri3d, only when distances on the null mesh are computed here
    from geodesics.solvers import ExactSolver, GraphSolver, HeatSolver

    if method == "heat":
        return HeatSolver(V, F, extrapolate=False)
    if method == "exact":
        return ExactSolver(V, F)
    if method == "graph":
        return GraphSolver(V, F)
    raise ValueError(f"unknown geodesics {method!r} ({', '.join(GEODESICS)})")


def point_distances(solver, pred: np.ndarray, tri_vertices: np.ndarray, weights: np.ndarray,
                    chunk: int = SOURCE_CHUNK) -> tuple[np.ndarray, int]:
    """Geodesic distance from null vertex ``pred[i]`` to the surface point
    ``sum_k weights[i, k] * V[tri_vertices[i, k]]`` (see :data:`POINT_RULE`).

    pred: (n,) int; tri_vertices: (n, 3) int; weights: (n, 3) float (rows sum to 1).
    Returns ((n,) float64 distances, nan where the predicted vertex reaches no corner;
    the number of such rows). Sources: the distinct values of ``pred``, ``chunk`` per solve.
    """
    pred = np.asarray(pred, np.int64)
    tv = np.asarray(tri_vertices, np.int64)
    w = np.asarray(weights, np.float64)
    out = np.full(pred.shape[0], np.nan)
    if pred.size == 0:
        return out, 0
    uniq, inv = np.unique(pred, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    bounds = np.searchsorted(inv[order], np.arange(len(uniq) + 1))
    for a in range(0, len(uniq), chunk):
        b = min(a + chunk, len(uniq))
        D = np.asarray(solver.distances(uniq[a:b]), dtype=np.float64)  # (c, n_null)
        rows = order[bounds[a]:bounds[b]]
        d = D[inv[rows, None] - a, tv[rows]]                           # (r, 3)
        ok = np.isfinite(d)
        wr = np.where(ok, w[rows], 0.0)
        s = wr.sum(axis=1)
        good = s > 0
        val = np.full(len(rows), np.nan)
        val[good] = (wr[good] * np.where(ok[good], d[good], 0.0)).sum(axis=1) / s[good]
        out[rows] = val
    return out, int(np.isnan(out).sum())


# ----------------------------------------------------------------------------- results

@dataclass
class ShapeResult:
    """Scores of one partial shape -> its null shape; errors in :data:`ERROR_UNIT`."""

    source: str
    target: str
    cls: str
    kind: str
    area_removed: float
    mean: float
    median: float
    n_points: int
    sym_mean: float
    direct_mean: float
    flipped: bool | None
    n_unreachable: int


def _kind(name: str) -> str:
    head = name.split("_", 1)[0]
    return head if head in ("cuts", "holes") else "other"


def _summary_of(results: list[ShapeResult], errors: list[np.ndarray]) -> dict:
    if not results:
        return {"n_shapes": 0}
    e = np.concatenate(errors)
    flips = [r.flipped for r in results if r.flipped is not None]
    return {
        "n_shapes": len(results),
        "mean": float(np.mean([r.mean for r in results])),
        "mean_points_pooled": float(e.mean()) if e.size else float("nan"),
        "median_points": float(np.median(e)) if e.size else float("nan"),
        "flip_rate": float(np.mean(flips)) if flips else float("nan"),
        "n_flipped": int(sum(flips)),
        "n_points": int(e.size),
    }


@dataclass
class PartialReport:
    split: str
    results: list[ShapeResult]
    errors: list[np.ndarray]
    geodesics: str
    data: str
    map_method: str
    wall_time_s: float
    maps: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def groups(self, key: Callable[[ShapeResult], object]) -> dict:
        out: dict = {}
        for r, e in zip(self.results, self.errors):
            out.setdefault(key(r), ([], []))
            out[key(r)][0].append(r)
            out[key(r)][1].append(e)
        return {k: _summary_of(*v) for k, v in sorted(out.items(), key=lambda kv: str(kv[0]))}

    def by_kind(self) -> dict:
        return self.groups(lambda r: r.kind)

    def pck(self, errors=None) -> np.ndarray:
        e = np.concatenate(self.errors if errors is None else errors)
        return pck_curve(e / 100.0, PCK_THRESHOLDS)

    def area_bins(self) -> dict:
        """``{kind: {"[lo, hi)": summary}}`` over :data:`AREA_BINS`."""
        edges = np.asarray(AREA_BINS)

        def label(r):
            k = int(np.clip(np.searchsorted(edges, r.area_removed, side="right") - 1,
                            0, len(edges) - 2))
            return f"{r.kind} [{edges[k]:.1f}, {edges[k + 1]:.1f})"

        out: dict = {}
        for lab, s in self.groups(label).items():
            kind, rng = lab.split(" ", 1)
            out.setdefault(kind, {})[rng] = s
        return out

    def summary(self) -> dict:
        kinds = self.by_kind()
        pck = {"thresholds_fraction_of_sqrt_area": [round(float(t), 6) for t in PCK_THRESHOLDS],
               "all": [float(v) for v in self.pck()]}
        for kind in kinds:
            pck[kind] = [float(v) for v in self.pck(
                [e for r, e in zip(self.results, self.errors) if r.kind == kind])]
        pck["auc"] = {k: float(np.trapezoid(v, PCK_THRESHOLDS) / PCK_THRESHOLDS[-1])
                      for k, v in pck.items() if k != "thresholds_fraction_of_sqrt_area"}
        s = {
            "protocol": "SHREC'16 partial: every vertex of each partial shape against the "
                        "exact barycentric ground truth on its class's null shape",
            "all": _summary_of(self.results, self.errors),
            "by_kind": kinds,
            "by_kind_and_class": self.groups(lambda r: f"{r.kind} {r.cls}"),
            "by_area_removed": self.area_bins(),
            "pck": pck,
            "split": self.split,
            "error_unit": ERROR_UNIT,
            "shape_score": "mean over the shape's vertices; a group's mean is the mean of its "
                           "shapes' means (mean_points_pooled: over all their vertices)",
            "point_distance": POINT_RULE,
            "geodesics_method": self.geodesics,
            "flip_definition": FLIP_RULE,
            "area_removed": "1 - area(partial) / area(null), clipped to [0, 1]",
            "map": self.map_method,
            "data": self.data,
            "wall_time_s": self.wall_time_s,
            **self.meta,
        }
        return json_clean(s)

    def table(self) -> str:
        lines = [f"split {self.split!r} of {self.data}, {len(self.results)} partial shapes; "
                 f"geodesics: {self.geodesics}",
                 f"{'group':<20}{'shapes':>7}{'mean':>9}{'pooled':>9}{'flip rate':>11}"]

        def row(name, s):
            fr = s.get("flip_rate", float("nan"))
            lines.append(f"{name:<20}{s['n_shapes']:>7}{s['mean']:>9.2f}"
                         f"{s['mean_points_pooled']:>9.2f}"
                         f"{'n/a' if not np.isfinite(fr) else f'{fr:.3f}':>11}")

        for kind, s in self.by_kind().items():
            row(kind, s)
        for g, s in self.groups(lambda r: f"{r.kind} {r.cls}").items():
            row("  " + g, s)
        row("all", _summary_of(self.results, self.errors))
        lines.append(f"errors: {ERROR_UNIT} (a group: mean of its shapes' means)")
        return "\n".join(lines)


# ----------------------------------------------------------------------------- scoring

def evaluate_partial(dataset, split: str = "test", embed_fn: Callable | None = None, *,
                     map_fn: Callable | None = None, geodesics: str = "heat",
                     max_pairs: int | None = None, keep_maps: bool | int = False,
                     progress: bool = True, map_method: str | None = None,
                     solver_factory: Callable | None = None, search: str = "nn",
                     csls_k: int = CSLS_K, refine: Callable | None = None) -> PartialReport:
    """Score partial -> null maps of a split with the contest's measure (module docstring).

    dataset: a prepared dataset (or its folder) with pairing ``"target"`` and side arrays
    (``OUT/baryc``, :func:`data_tools.sources.shrec16.load_baryc`). Give ``embed_fn(points)
    -> (n, k)`` (maps by nearest neighbours in the embedding, or by
    :func:`canon.matching.neighbors.csls_neighbors` with ``search="csls"``) or ``map_fn(shape_x,
    shape_n) -> map_xn``. solver_factory(V, F) overrides the ``geodesics`` method (tests).
    refine: ``refine(shape_x, shape_n, map_xn) -> map_xn`` applied to every map before it is
    scored (e.g. ``canon.matching.refine.ZoomOutRefiner(None, how="partial")``).
    """
    if (embed_fn is None) == (map_fn is None):
        raise ValueError("give exactly one of embed_fn and map_fn")
    ds = dataset if isinstance(dataset, PreparedDataset) else PreparedDataset(dataset)
    if ds.manifest.get("pairing") != "target":
        raise ValueError(f"{ds.root}: pairing {ds.manifest.get('pairing')!r}; the partial "
                         "measure needs pairing 'target' (partial -> null)")
    if not (ds.root / "baryc").is_dir():
        raise CacheError(f"{ds.root}: no baryc/ side arrays (exact ground-truth points); "
                         "prepare it with `python -m data_tools.prepare shrec16 ...`")
    chosen, selection = select_pairs(ds.pairs(split), max_pairs)
    if not chosen:
        raise ValueError(f"split {split!r} of {ds.root} has no pairs")
    if keep_maps is True:
        keep = set(chosen)
    elif keep_maps:
        keep = set(select_pairs(chosen, int(keep_maps))[0])
    else:
        keep = set()
    if embed_fn is not None:
        embedding = embedder(embed_fn)
        map_method = map_method or ("nearest neighbours in the learned embedding, full "
                                    "resolution: " + describe_search(search, csls_k))

        def map_fn(x, y):
            return search_map(embedding(x), embedding(y), search, csls_k)
    elif search != "nn":
        raise ValueError(f"search {search!r} reads maps from embeddings: it needs embed_fn "
                         "(a map_fn makes its own maps)")
    map_method = map_method or "maps given by the caller"
    if refine is not None:
        map_method += "; then " + (refine.describe() if hasattr(refine, "describe")
                                   else "refined by the caller")
        plain = map_fn

        def map_fn(x, y):
            return refine(x, y, check_map(plain(x, y), x, y))
    factory = solver_factory or (lambda V, F: make_solver(V, F, geodesics))

    results, errors, maps = [], [], {}
    t0 = time.perf_counter()
    # 1. every map and its queries; 2. per null shape, one solver and one pass over the
    # distinct predicted vertices of all its pairs (sources shared between pairs)
    items = [(x, y, b, check_map(map_fn(x, y), x, y))
             for x, y, b in _checked_pairs(ds, chosen, split, progress)]
    dist = _null_distances(items, factory)
    for k, (x, y, b, map_xy) in enumerate(items):
        result, err = _shape_result(x, y, b, *dist[k])
        results.append(result)
        errors.append(err)
        if (x.name, y.name) in keep:
            maps[(x.name, y.name)] = map_xy
    name = {"heat": "heat, single level (geodesics.HeatSolver(extrapolate=False), from the "
                    "predicted vertices)",
            "exact": "exact MMP (libigl, from the predicted vertices)",
            "graph": "graph (Dijkstra on edges, from the predicted vertices)"}.get(geodesics)
    return PartialReport(split=split, results=results, errors=errors,
                         geodesics=name if solver_factory is None else "given solver",
                         data=str(ds.root), map_method=map_method + f"; {selection}",
                         wall_time_s=time.perf_counter() - t0, maps=maps)



def _checked_pairs(ds: PreparedDataset, chosen, split: str, progress: bool):
    """Yield (x, y, baryc) for every pair (partial X, null Y) of ``chosen``, its side arrays
    checked against the shapes (ValueError naming the file otherwise)."""
    for xn, yn in tqdm(chosen, desc=f"maps {split}", unit="shape", disable=not progress,
                       dynamic_ncols=True):
        x, y = ds.shape(xn), ds.shape(yn)
        b = load_baryc(ds.root, xn)
        if str(b["null"]) != yn:
            raise ValueError(f"{ds.root}/baryc/{xn}.npz: ground truth on {b['null']}, the "
                             f"pair's target is {yn}")
        if b["tri_vertices"].shape[0] != x.n:
            raise ValueError(f"{ds.root}/baryc/{xn}.npz: {b['tri_vertices'].shape[0]} rows, "
                             f"{xn} has {x.n} vertices; rebuild the dataset")
        if y.faces is None:
            raise ValueError(f"{yn}: a point cloud; the measure needs the null mesh")
        yield x, y, b


def _null_distances(items: list, factory) -> dict[int, tuple]:
    """{item index: (d (n_x,), d_sym (number of rows with a symmetric truth,))}: distances on
    the null mesh from each predicted vertex to its true and its symmetric point; per null
    shape, one solver and one pass over the distinct predicted vertices of all its pairs."""
    dist: dict[int, tuple] = {}
    for yn in dict.fromkeys(y.name for _, y, _, _ in items):
        idx = [k for k, it in enumerate(items) if it[1].name == yn]
        y = items[idx[0]][1]
        solver = factory(y.points.astype(np.float64), y.faces)
        pred, tv, w, seg = [], [], [], [0]
        for k in idx:
            x, _, b, m = items[k]
            hs = b["tri_sym"] >= 0
            pred += [m, m[hs]]
            tv += [b["tri_vertices"], b["tri_vertices_sym"][hs]]
            w += [b["weights"], b["weights_sym"][hs]]
            seg += [seg[-1] + x.n, seg[-1] + x.n + int(hs.sum())]
        d_all, _ = point_distances(solver, np.concatenate(pred), np.concatenate(tv),
                                   np.concatenate(w))
        for j, k in enumerate(idx):
            dist[k] = (d_all[seg[2 * j]:seg[2 * j + 1]], d_all[seg[2 * j + 1]:seg[2 * j + 2]])
        del solver
    return dist


def _shape_result(x, y, b: dict, d: np.ndarray, d_s: np.ndarray):
    """(:class:`ShapeResult`, errors (n_x,) x100 / sqrt(area of N)) of partial shape X from
    its distances to the true (``d``) and symmetric (``d_s``) points; an unreachable one
    (NaN) counts as the largest finite distance."""
    has_sym = b["tri_sym"] >= 0
    d_sym = np.full(x.n, np.nan)
    d_sym[has_sym] = d_s
    n_bad = int(np.isnan(d).sum())
    if n_bad or np.isnan(d_s).any():
        finite = np.concatenate([d[np.isfinite(d)], d_s[np.isfinite(d_s)]])
        fill = float(finite.max()) if finite.size else 0.0
        d = np.where(np.isnan(d), fill, d)
        d_sym = np.where(has_sym & np.isnan(d_sym), fill, d_sym)
    scale = 100.0 / math.sqrt(y.area)
    err, err_sym = d * scale, d_sym * scale
    both = has_sym
    direct_m = float(err[both].mean()) if both.any() else float("nan")
    sym_m = float(err_sym[both].mean()) if both.any() else float("nan")
    result = ShapeResult(
        source=x.name, target=y.name, cls=x.cls, kind=_kind(x.name),
        area_removed=float(np.clip(1.0 - x.area / y.area, 0.0, 1.0)),
        mean=float(err.mean()), median=float(np.median(err)), n_points=int(err.size),
        sym_mean=sym_m, direct_mean=direct_m,
        flipped=bool(sym_m < direct_m) if both.any() else None, n_unreachable=n_bad)
    return result, err

# ----------------------------------------------------------------------------- report files

def write_partial_report(report: PartialReport, out, dataset=None, render: int = 0,
                         up: str = "z") -> dict:
    """``shapes.csv`` (one row per partial shape), ``summary.json``, ``pck.png`` (all, cuts,
    holes), ``area.png`` (mean error against the area removed) and, with ``render``,
    ``render.png`` (the partial shapes coloured through the map from the null shape)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["source", "target", "class", "kind", "area_removed", "mean", "median",
                "n_points", "sym_mean", "direct_mean", "flipped", "n_unreachable"])

    def num(v):
        return "" if v is None or not np.isfinite(v) else f"{v:.6g}"

    for r in report.results:
        w.writerow([r.source, r.target, r.cls, r.kind, num(r.area_removed), num(r.mean),
                    num(r.median), r.n_points, num(r.sym_mean), num(r.direct_mean),
                    "" if r.flipped is None else int(r.flipped), r.n_unreachable])
    files["csv"] = out / "shapes.csv"
    atomic_write_bytes(files["csv"], buf.getvalue().encode())
    files["json"] = out / "summary.json"
    atomic_write_json(files["json"], report.summary())

    kinds = report.by_kind()
    curves = {f"all, mean {report.summary()['all']['mean']:.2f}": (PCK_THRESHOLDS, report.pck())}
    for kind, s in kinds.items():
        curves[f"{kind}, mean {s['mean']:.2f}"] = (PCK_THRESHOLDS, report.pck(
            [e for r, e in zip(report.results, report.errors) if r.kind == kind]))
    files["pck"] = plots.plot_pck(curves, out / "pck.png",
                                  title=f"PCK, SHREC'16 partial, split {report.split}")
    files["area"] = _plot_area(report, out / "area.png")

    if render > 0 and report.maps:
        if dataset is None:
            raise ValueError("rendering needs the dataset")
        ds = dataset if isinstance(dataset, PreparedDataset) else PreparedDataset(dataset)
        means = {(r.source, r.target): r.mean for r in report.results}
        shown, _ = select_pairs(list(report.maps), render)
        items = [(ds.shape(x), ds.shape(y), report.maps[(x, y)],
                  f"{x}: mean error {means[(x, y)]:.2f}") for x, y in shown]
        files["render"] = plots.render_pairs(
            items, out / "render.png", up=up,
            title="null shape coloured by its coordinates, partial shape by the colours "
                  "pulled back through the map")
    return files


def _plot_area(report: PartialReport, path) -> Path:
    fig = _figure(5.2, 4.0)
    ax = fig.add_subplot()
    for kind, marker in (("cuts", "o"), ("holes", "s"), ("other", "^")):
        rs = [r for r in report.results if r.kind == kind]
        if rs:
            ax.scatter([r.area_removed for r in rs], [r.mean for r in rs], marker=marker,
                       s=18, label=kind)
    ax.set_xlabel("fraction of the null shape's area removed")
    ax.set_ylabel("mean error (x100 / sqrt(area))")
    ax.set_xlim(0.0, 1.0)
    return _finish(fig, ax, path, f"per-shape error vs area removed, split {report.split}",
                   legend="upper left")


# ----------------------------------------------------------------------------- CLI

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m canon.partial_eval",
        description="SHREC'16 partial measure (partial -> null, exact barycentric ground "
                    "truth): cuts and holes, per class, against the area removed, PCK, flips.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, help="trained model (canon.matching.api.load_model)")
    src.add_argument("--maps", type=Path, help="re-score maps saved with --save-maps")
    p.add_argument("--data", type=Path, required=True, help="prepared dataset (prepare shrec16)")
    p.add_argument("--out", type=Path, default=Path("runs/eval_partial"), help="report folder")
    p.add_argument("--split", default="test")
    p.add_argument("--max-pairs", type=int, default=None)
    p.add_argument("--geodesics", choices=GEODESICS, default="heat",
                   help="solver on the null shapes, from the predicted vertices (default heat)")
    p.add_argument("--save-maps", type=Path, default=None, metavar="FILE.npz")
    p.add_argument("--render", action="store_true")
    p.add_argument("--render-pairs", type=int, default=4)
    p.add_argument("--up", choices=("auto", "x", "y", "z"), default="auto")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--search", choices=SEARCHES, default="nn",
                   help="how maps are read from the embeddings (canon.evaluate --search)")
    p.add_argument("--csls-k", type=int, default=CSLS_K, metavar="K")
    p.add_argument("--refine", choices=REFINES, default="none",
                   help="refine every map before scoring (canon.evaluate --refine; partial: "
                        "partial ZoomOut, part -> whole)")
    p.add_argument("--zoomout", default=None, metavar="K0:K1:STEP",
                   help="spectral sizes of --refine (default: the model's own for the method "
                        "where it records one, else the library's)")
    return p


def main(argv=None, command: str | None = None) -> int:
    """The CLI; ``command``: the command line to record in the report (default: this
    module's, from ``argv``; ``canon.evaluation.evaluate`` passes its own when it dispatches here)."""
    from ..matching.api import load_model  # torch: not for re-scoring saved maps

    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    keep = True if args.save_maps else (args.render_pairs if args.render else False)
    errors: tuple = (CacheError, ValueError, FileNotFoundError, KeyError)
    up = "z" if args.up == "auto" else args.up
    try:
        if args.maps is not None and args.search != "nn":
            raise ValueError("--search reads maps from a model's embeddings; --maps re-scores "
                             "maps already made")
        if args.csls_k < 1:
            raise ValueError(f"--csls-k must be >= 1, got {args.csls_k}")
        ds = PreparedDataset(args.data)
        refine = make_refiner(args.refine, args.zoomout)
        if args.maps is not None:
            with np.load(args.maps, allow_pickle=False) as z:
                stored = {k: z[k] for k in z.files}
            def map_fn(x, y):
                key = pair_key(x.name, y.name)
                if key not in stored:
                    raise KeyError(f"{args.maps}: no map {key}")
                return stored[key]

            report = evaluate_partial(ds, args.split, map_fn=map_fn, geodesics=args.geodesics,
                                      max_pairs=args.max_pairs, keep_maps=keep,
                                      progress=not args.no_progress, refine=refine,
                                      map_method=f"maps saved in {args.maps}")
            meta = {"maps_file": str(args.maps.resolve()), "maps_sha256": file_sha256(args.maps)}
        else:
            errors += (CheckpointError,)
            args.checkpoint = Path(resolve_model(str(args.checkpoint)))  # a name: its file
            model = load_model(args.checkpoint, device=args.device)
            refine = make_refiner(args.refine, args.zoomout, model)
            if args.up == "auto" and getattr(model, "config", None) is not None:
                up = "xyz"[model.config.up_axis]
            report = evaluate_partial(ds, args.split,
                                      **matcher_args(model, args.search, args.csls_k),
                                      geodesics=args.geodesics, max_pairs=args.max_pairs,
                                      keep_maps=keep, progress=not args.no_progress,
                                      refine=refine)
            meta = {"checkpoint": str(args.checkpoint.resolve()),
                    "checkpoint_sha256": file_sha256(args.checkpoint), "device": args.device}
        report.meta.update(meta, data_source=ds.source, canon_version=canon_version(),
                           command=command or "python -m canon.partial_eval " + " ".join(
                               sys.argv[1:] if argv is None else map(str, argv)))
        if args.save_maps:
            save_maps(report.maps, args.save_maps)
            report.meta["saved_maps"] = str(args.save_maps.resolve())
        report.meta["wall_time_with_loading_s"] = time.perf_counter() - t0
        files = write_partial_report(report, args.out, dataset=ds,
                                     render=args.render_pairs if args.render else 0, up=up)
    except errors as e:
        raise SystemExit(f"python -m canon.partial_eval: error: {e}") from e
    print(report.table())
    print("report: " + ", ".join(str(p) for p in files.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
