"""Evaluate maps on a prepared dataset: geodesic errors, PCK, symmetric flips, a report.

Score a trained model (each shape embedded once, maps by nearest neighbours in the
embedding at full resolution), or re-score maps saved earlier::

    python -m canon.evaluate --checkpoint CKPT --data DIR --out REPORT [--split test]
        [--max-pairs N] [--save-maps FILE.npz] [--render] [--html N]
        [--rotate up|so3] [--scale LO:HI] [--points N | --remesh N]
    python -m canon.evaluate --maps FILE.npz --data DIR --out REPORT

``--points`` / ``--remesh`` show the matcher another view of every test shape (a cloud of N
of its vertices, :class:`Resampling`; its own isotropic remeshing at N vertices,
:class:`Remeshing`); the map is brought back to the original shapes and scored there, with
the floor a perfect map in that view would score (``Report.floor``).

A dataset with pairing ``"target"`` and exact ground-truth side arrays (``prepare shrec16``)
is scored with the SHREC'16 partial measure instead (:mod:`canon.partial_eval`;
``--protocol samples`` keeps the reference-sample measure below).

From Python, :func:`evaluate` takes either an ``embed_fn`` (points (n, 3) -> (n, k)) or a
``map_fn`` (shape_x, shape_y -> map_xy) and returns a :class:`Report`;
:func:`rescore_maps` scores a saved ``.npz`` through the same code path.

Conventions (``docs/conventions.md``): a map ``map_xy`` is (n_x,) int64, x_i |-> y_j with
``j = map_xy[i]``, over *every* vertex of the source. The evaluation points of a pair are the
dataset's reference samples (:func:`data_tools.shape.sample_ground_truth`): vertex ``src[i]``
of X truly maps to ``dst[i]`` of Y, and ``err_i = D_Y[map_xy[src_i], dst_i] / sqrt(area_Y)
* 100`` with ``D_Y`` the target's cached geodesic matrix. Saved maps are one array per pair,
named ``SOURCE__TARGET``.
"""
from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, NamedTuple

import numpy as np

from data_tools.cache import (CacheError, PreparedDataset, atomic_write_bytes, atomic_write_json,
                              file_sha256)
from data_tools.shape import Shape, sample_ground_truth

from .matching.refine import DEFAULT_SCHEDULE, ZoomOutRefiner, parse_schedule
from .matching.neighbors import CSLS_K, SEARCHES
from .metrics import flip_rate, flip_score, geodesic_errors, largest_finite, pck_curve
from .pair_matrix import group_matrix

#: PCK thresholds, as fractions of sqrt(target area) (errors / 100).
PCK_THRESHOLDS = np.linspace(0.0, 0.25, 51)
#: largest number of shapes whose pair matrix (pairs.png) a report draws
MATRIX_MAX_SHAPES = 150

ERROR_UNIT = "geodesic distance on the target / sqrt(total surface area of the target) x 100"
UNREACHABLE = ("an unreachable (inf) geodesic distance counts as the target shape's largest "
               "finite geodesic distance")
EVAL_POINTS = ("the dataset's reference samples present on both shapes "
               "(FAUST_r / TOSCA_r: the corres/*.vts samples)")
FLIP_RULE = ("a pair is flipped when its map is closer, on average over the evaluation points, "
             "to the left-right symmetric ground truth sym_Y[dst] than to the ground truth dst "
             "(points whose symmetric counterpart is missing are skipped; pairs whose target "
             "has no symmetry are not tested)")
PAIRING = {
    "all": "all ordered pairs (X, Y) of distinct shapes of the split, both directions",
    "class": "ordered pairs (X, Y) of distinct shapes of the split within the same class, "
             "both directions",
}


def pair_key(source: str, target: str) -> str:
    """The name of a pair's map in a saved ``.npz``: ``SOURCE__TARGET``."""
    return f"{source}__{target}"


def select_pairs(pairs: list, max_pairs: int | None) -> tuple[list, str]:
    """A deterministic subset of ``pairs`` and a sentence that says how it was drawn.

    With P pairs and ``max_pairs = N < P``, keeps pairs ``round(i * (P - 1) / (N - 1))``,
    i = 0..N-1 (``numpy.linspace``, first and last included; the rule of
    :func:`canon.training.loop.val_pairs`): evenly spaced through the pair order, which lists pairs
    by source, so every part of the split is represented and the same N gives the same pairs.
    """
    P = len(pairs)
    if max_pairs is None or max_pairs >= P:
        return list(pairs), f"all {P} pairs"
    if max_pairs < 1:
        raise ValueError(f"max_pairs must be at least 1, got {max_pairs}")
    idx = np.linspace(0, P - 1, max_pairs).round().astype(int)
    return ([pairs[i] for i in idx],
            f"{max_pairs} of {P} pairs, evenly spaced in the pair order "
            f"(indices numpy.linspace(0, {P - 1}, {max_pairs}).round())")


# ----------------------------------------------------------------------------- results

@dataclass
class PairResult:
    """Scores of one ordered pair X -> Y; errors in :data:`ERROR_UNIT`.

    ``flip_mean_sym_err`` / ``flip_mean_direct_err``: mean error against the symmetric and
    the true ground truth over the points that have a symmetric counterpart (NaN, and
    ``flipped`` None, when the target has no symmetry).
    """

    source: str
    target: str
    cls: str
    mean: float
    median: float
    n_points: int
    flip_mean_sym_err: float
    flip_mean_direct_err: float
    flipped: bool | None
    n_unreachable: int = 0


@dataclass
class Report:
    """The outcome of :func:`evaluate`: per-pair results, every point's error, kept maps."""

    split: str
    pairing: str
    selection: str
    n_pairs_split: int
    results: list[PairResult]
    pair_errors: list[np.ndarray]
    geodesics_method: str | None
    data: str
    map_method: str
    wall_time_s: float
    maps: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    evaluation_points: str = ""
    floor: list = field(default_factory=list)   # per pair, with a Resampling / Remeshing
    floor_definition: str = ""                  # what ``floor`` measures (the view's words)

    @property
    def n_pairs(self) -> int:
        return len(self.results)

    @property
    def errors(self) -> np.ndarray:
        """(total points,) float64: every evaluated point's error, pairs in order."""
        return np.concatenate(self.pair_errors) if self.pair_errors else np.zeros(0)

    @property
    def mean(self) -> float:
        """Mean error over all evaluated points of all pairs."""
        e = self.errors
        return float(e.mean()) if e.size else float("nan")

    @property
    def median(self) -> float:
        e = self.errors
        return float(np.median(e)) if e.size else float("nan")

    @property
    def flip_rate(self) -> float:
        return flip_rate([r.flipped for r in self.results])

    def pck(self, thresholds=PCK_THRESHOLDS) -> np.ndarray:
        """(t,) fraction of points with error / 100 at or below each threshold."""
        return pck_curve(self.errors / 100.0, thresholds)

    def per_class(self) -> dict:
        """``{class: {n_pairs, mean, median, flip_rate}}``; pairs across two classes are
        grouped as ``"cross-class"``, shapes without a class as ``"(no class)"``."""
        groups: dict[str, list[int]] = {}
        for i, r in enumerate(self.results):
            groups.setdefault(r.cls, []).append(i)
        out = {}
        for cls, idx in groups.items():
            e = np.concatenate([self.pair_errors[i] for i in idx])
            out[cls] = {
                "n_pairs": len(idx),
                "mean": float(e.mean()) if e.size else float("nan"),
                "median": float(np.median(e)) if e.size else float("nan"),
                "flip_rate": flip_rate([self.results[i].flipped for i in idx]),
            }
        return out

    def pair_matrix(self) -> tuple[list, np.ndarray]:
        """Per-pair mean errors as a matrix: ``(names, M)``, names the sorted shapes met as
        source or target, M (n, n) float64 with ``M[i, j]`` the mean error of the pair
        names[i] -> names[j] and NaN where that pair was not evaluated."""
        return group_matrix((r.source, r.target, r.mean) for r in self.results)

    def summary(self) -> dict:
        """A JSON-able summary (NaN written as null)."""
        frac = self.pck()
        tested = sum(r.flipped is not None for r in self.results)
        s = {
            "mean": self.mean,
            "median": self.median,
            "mean_of_pair_means": float(np.nanmean([r.mean for r in self.results]))
            if self.results else float("nan"),
            "flip_rate": self.flip_rate,
            "n_pairs_flip_tested": tested,
            "n_pairs": self.n_pairs,
            "n_points": int(sum(r.n_points for r in self.results)),
            "per_class": self.per_class(),
            "split": self.split,
            "pairing": self.pairing,
            "pair_selection": self.selection,
            "n_pairs_in_split": self.n_pairs_split,
            "error_unit": ERROR_UNIT,
            "evaluation_points": self.evaluation_points or EVAL_POINTS,
            **({"sampling_floor_mean_of_pair_means": float(np.nanmean(self.floor)),
                "floor_definition": self.floor_definition} if self.floor else {}),
            "geodesics_method": self.geodesics_method,
            "unreachable": UNREACHABLE,
            "n_unreachable_points": int(sum(r.n_unreachable for r in self.results)),
            "flip_definition": FLIP_RULE,
            "map": self.map_method,
            "data": self.data,
            "pck": {"thresholds_fraction_of_sqrt_area": [round(float(t), 6) for t in
                                                         PCK_THRESHOLDS],
                    "fraction": [float(f) for f in frac],
                    "auc": float(np.trapezoid(frac, PCK_THRESHOLDS) / PCK_THRESHOLDS[-1])},
            "wall_time_s": self.wall_time_s,
            **self.meta,
        }
        return _json_clean(s)

    def table(self) -> str:
        """A plain-text table: one row per class and one for all pairs."""
        head = (f"split {self.split!r} of {self.data}: {self.selection}; "
                f"geodesics: {self.geodesics_method or 'unknown'}")
        lines = [head, f"{'class':<16}{'pairs':>7}{'mean':>9}{'median':>9}{'flip rate':>11}"]

        def row(name, n, mean, median, flip):
            flip_s = "n/a" if np.isnan(flip) else f"{flip:.3f}"
            lines.append(f"{name:<16}{n:>7}{mean:>9.2f}{median:>9.2f}{flip_s:>11}")

        classes = self.per_class()
        if len(classes) > 1:
            for cls, c in sorted(classes.items()):
                row(cls, c["n_pairs"], c["mean"], c["median"], c["flip_rate"])
        row("all", self.n_pairs, self.mean, self.median, self.flip_rate)
        if self.floor:
            lines.append(f"floor (mean of pair means): {np.nanmean(self.floor):.2f}, "
                         f"{self.floor_definition}")
        lines.append(f"errors: {ERROR_UNIT}, over {self.errors.size} points")
        return "\n".join(lines)


def _json_clean(obj):
    if isinstance(obj, float):
        return None if not np.isfinite(obj) else obj
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _json_clean(obj.item())
    return obj


# ----------------------------------------------------------------------------- evaluation

def _pair_class(x: Shape, y: Shape) -> str:
    if x.cls != y.cls:
        return "cross-class"
    return x.cls or "(no class)"


def _check_geodesics(ds: PreparedDataset, split: str, targets: Iterable[str]) -> None:
    """Fail before any work when a target shape has no cached geodesic matrix."""
    targets = sorted(set(targets))
    missing = [t for t in targets if not ds.has_geodesics(t)]
    if not missing:
        return
    context = (f"evaluating split {split!r} of {ds.root} needs the geodesic matrix of every "
               f"target shape; {len(missing)} of {len(targets)} are missing "
               f"({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''})")
    try:
        ds.geodesics(missing[0])
    except CacheError as e:
        raise CacheError(f"{context}: {e}") from e
    raise CacheError(f"{context}; compute them with `python -m data_tools.prepare ... "
                     "--geodesics exact`")


def _check_map(map_xy, x: Shape, y: Shape) -> np.ndarray:
    """map_xy as (n_x,) int64 in [0, n_y), or a ValueError naming the pair."""
    m = np.asarray(map_xy)
    hint = "was it made for another prepared dataset or split?"
    if m.shape != (x.n,):
        raise ValueError(f"map {x.name} -> {y.name} has shape {m.shape}, expected ({x.n},): "
                         f"one target vertex per source vertex; {hint}")
    if not np.issubdtype(m.dtype, np.integer):
        raise ValueError(f"map {x.name} -> {y.name} has dtype {m.dtype}, expected integers")
    if m.size and (m.min() < 0 or m.max() >= y.n):
        raise ValueError(f"map {x.name} -> {y.name} has values in [{m.min()}, {m.max()}], "
                         f"outside [0, {y.n}); {hint}")
    return m.astype(np.int64, copy=False)


PERTURB_ROTATIONS = ("none", "up", "so3")


@dataclass(frozen=True)
class Perturbation:
    """A seeded rigid motion and scaling of every test shape before it is embedded.

    rotation: ``"none"``, ``"up"`` (uniform about the axis ``up_axis``) or ``"so3"``
    (uniform on all rotations); scale: (lo, hi) with lo <= hi, a factor drawn log-uniformly
    (``(1, 1)``: none). Each shape gets its own draw from ``(seed, crc32(name))``, so a
    shape is moved the same way in every pair and every run; maps, geodesics and errors
    are those of the unmoved shape (indices do not change). The points are turned about
    their mean and scaled about it, so only the frame and the units change.
    """

    rotation: str = "none"
    scale: tuple = (1.0, 1.0)
    seed: int = 0
    up_axis: int = 1

    def __post_init__(self):
        if self.rotation not in PERTURB_ROTATIONS:
            raise ValueError(f"rotation must be one of {PERTURB_ROTATIONS}, got {self.rotation!r}")
        lo, hi = self.scale
        if not (0 < lo <= hi):
            raise ValueError(f"scale range must satisfy 0 < lo <= hi, got {self.scale}")

    @property
    def active(self) -> bool:
        return self.rotation != "none" or tuple(self.scale) != (1.0, 1.0)

    def transform(self, name: str) -> tuple[np.ndarray, float]:
        """(R (3, 3), s) of shape ``name``: it is embedded as s (P - c) Rᵀ + c."""
        import zlib

        from .geometry import random_rotation

        rng = np.random.default_rng([self.seed, zlib.crc32(name.encode())])
        R = random_rotation(rng, self.rotation, self.up_axis).astype(np.float64)
        lo, hi = self.scale
        s = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if hi > lo else float(lo)
        return R, s

    def apply(self, name: str, points: np.ndarray) -> np.ndarray:
        """points (n, 3) of shape ``name`` -> moved points (n, 3) float32."""
        if not self.active:
            return points
        R, s = self.transform(name)
        p = np.asarray(points, dtype=np.float64)
        c = p.mean(axis=0)
        return (s * (p - c) @ R.T + c).astype(np.float32)

    def describe(self) -> str:
        parts = []
        if self.rotation != "none":
            parts.append({"up": f"a random rotation about axis {'xyz'[self.up_axis]}",
                          "so3": "a random rotation (uniform on SO(3))"}[self.rotation])
        if tuple(self.scale) != (1.0, 1.0):
            parts.append(f"a random scale in [{self.scale[0]:g}, {self.scale[1]:g}] "
                         "(log-uniform)")
        return "each shape moved by " + " and ".join(parts) + f" (seed {self.seed})"


class View(NamedTuple):
    """How the matcher sees one test shape, and the way back to its vertices.

    ``shape``: the :class:`Shape` the matcher is given (n_v points); ``near``: (n,) int64,
    each original vertex's nearest seen point in R^3 (a source vertex takes that point's
    map); ``back``: (n_v,) int64, the original vertex each seen point stands for (a matched
    target point is read as that vertex). A map ``m_v`` (n_v_x,) between two views becomes
    ``map_xy = back_y[m_v][near_x]``, (n_x,) on the original shapes.
    """

    shape: Shape
    near: np.ndarray
    back: np.ndarray


FLOOR_SAMPLING = ("sampling floor: the least error of a map onto the target cloud, each true "
                  "image's geodesic distance to its nearest target sample")


@dataclass(frozen=True)
class Resampling:
    """Every test shape seen as a cloud of ``points`` of its vertices: the test resolution.

    The cloud is a farthest-point sampling (:func:`canon.geometry.farthest_point_sampling`)
    from a start vertex drawn from ``(seed, crc32(name))``, so a shape is sampled the same way
    in every pair and run. The matcher sees only the two clouds (a point cloud: no faces);
    source samples map to target samples, and every other source vertex takes the map of
    its nearest source sample in R^3, so a map stays (n_x,) over all vertices. A pair is
    scored at the source samples with a true image, ``err_i = D_Y[map_xy[s_i], gt_xy[s_i]]``
    on the full target's geodesics: a target seen at m points cannot score below the
    *sampling floor*, the distance from each true image to its nearest target sample.
    """

    points: int
    seed: int = 0

    def __post_init__(self):
        if self.points < 1:
            raise ValueError(f"resampling needs >= 1 point per shape, got {self.points}")

    def indices(self, shape: Shape) -> np.ndarray:
        """(m,) int64 vertex indices of ``shape``'s cloud, m = min(points, n)."""
        import zlib

        from .geometry import farthest_point_sampling

        start = np.random.default_rng([self.seed, zlib.crc32(shape.name.encode())]
                                      ).integers(shape.n)
        return farthest_point_sampling(shape.points, self.points, int(start))

    def cloud(self, shape: Shape, idx: np.ndarray) -> Shape:
        """The cloud ``shape.points[idx]`` as a Shape of its own (no faces; reference samples
        re-indexed, -1 where a sample's vertex is not in the cloud; symmetry dropped)."""
        import dataclasses

        where = np.full(shape.n, -1, dtype=np.int64)
        where[idx] = np.arange(idx.size)
        corr = np.where(shape.corr >= 0, where[np.maximum(shape.corr, 0)], -1)
        return dataclasses.replace(shape, points=shape.points[idx], faces=None, corr=corr,
                                   ref_map=shape.ref_map[idx], sym=None)

    def view(self, shape: Shape) -> View:
        """The cloud, each vertex's nearest cloud point, and the cloud's vertex indices."""
        from scipy.spatial import cKDTree

        idx = self.indices(shape)
        _, near = cKDTree(shape.points[idx]).query(shape.points)
        return View(self.cloud(shape, idx), near.astype(np.int64), idx)

    floor_definition = FLOOR_SAMPLING

    def describe(self) -> str:
        return (f"each shape seen as {self.points} of its vertices (farthest-point sampling, "
                f"seed {self.seed}); every other source vertex takes its nearest sample's map")


@dataclass(frozen=True)
class Remeshing:
    """Every test shape seen as its own isotropic remeshing at about ``vertices`` vertices.

    Each shape (a mesh) is remeshed by :func:`data_tools.remesh.isotropic_remesh` (pymeshlab:
    new vertices, new connectivity, on the original surface; the count is aimed within 8 %
    of ``vertices``, and the counts met are the report's ``view_vertices``), and its
    vertices are put in an order drawn from ``(seed, crc32(name))``, so no index of the
    view carries over from the original. The matcher sees only the remeshed shapes (points
    and faces; reference samples moved to their nearest remeshed vertex and each remeshed
    vertex given the reference sample of the vertex it goes back to, so a ground-truth
    matcher still works; symmetry dropped). The map
    on the original shapes is composed (:class:`View`): original source vertex i -> its
    nearest remeshed source vertex in R^3 -> the matched remeshed target vertex -> the
    original target vertex it stands for, the corner of largest barycentric weight of its
    closest point on the original target surface (:func:`data_tools.remesh.closest_points`).
    That corner, rather than the nearest original vertex in R^3, is a vertex of the triangle
    the remeshed vertex lies on (the remesher reprojects onto the surface), so it is within
    one edge of it along the surface and never a vertex across a gap narrower than an edge
    (two sheets nearly touching: a hand on a hip). Where the remesher has put a vertex on the
    other sheet neither rule helps; on FAUST_r tr_reg_080 / 081 at 8k and 15k vertices the
    two rules' floors were within 8 % of each other.

    Pairs are scored as without a view, at the dataset's reference samples on the original
    target's geodesics. A perfect map in the remeshed view still scores the *floor*
    (:func:`remesh_floor`): the round trip of each true image to its nearest remeshed target
    vertex and back. Remeshings are cached per shape name within one :func:`evaluate`.
    """

    vertices: int
    seed: int = 0

    def __post_init__(self):
        if self.vertices < 4:
            raise ValueError(f"remeshing needs >= 4 vertices per shape, got {self.vertices}")

    def view(self, shape: Shape) -> View:
        """The remeshed shape, each original vertex's nearest remeshed vertex, and each
        remeshed vertex's original vertex (see the class docstring). ValueError for a shape
        without faces."""
        import dataclasses
        import zlib

        from scipy.spatial import cKDTree

        from data_tools import remesh
        from data_tools.shape import mesh_area

        if shape.faces is None or len(shape.faces) == 0:
            raise ValueError(f"{shape.name} is a point cloud (no faces): it cannot be remeshed")
        V = np.asarray(shape.points, dtype=np.float64)
        F = np.asarray(shape.faces, dtype=np.int64)
        V2, F2 = remesh.isotropic_remesh(V, F, target_vertices=self.vertices)
        order = np.random.default_rng([self.seed, zlib.crc32(shape.name.encode())]
                                      ).permutation(len(V2))
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        V2, F2 = V2[order], rank[F2]                # remeshed vertex k was order[k]
        _, near = cKDTree(V2).query(V)
        near = near.astype(np.int64)
        face, bary, _ = remesh.closest_points(V, F, V2)
        back = F[face, bary.argmax(axis=1)]
        corr = np.where(shape.corr >= 0, near[np.maximum(shape.corr, 0)], -1)
        seen = dataclasses.replace(
            shape, points=V2.astype(np.float32), faces=F2, corr=corr,
            ref_map=shape.ref_map[back], sym=None, area=float(mesh_area(V2, F2)),
            meta={**shape.meta, "remeshed_from_vertices": shape.n})
        return View(seen, near, back)

    floor_definition = ("remeshing floor: the error of a perfect map in the remeshed view, "
                        "each true image taken to its nearest remeshed target vertex and "
                        "back to the original target")

    def describe(self) -> str:
        return (f"each shape seen as its own isotropic remeshing at about {self.vertices} "
                "vertices (data_tools.remesh.isotropic_remesh, pymeshlab; vertex order "
                f"shuffled, seed {self.seed}); each original source vertex takes the map of "
                "its nearest remeshed vertex, each matched remeshed target vertex stands for "
                "the corner of largest barycentric weight of its closest point on the original "
                "target")


def sampling_floor(D: np.ndarray, cloud_y: np.ndarray, dst: np.ndarray, area: float
                   ) -> np.ndarray:
    """(s,) the least error a map onto the target cloud ``cloud_y`` (m,) can reach at true
    images ``dst`` (s,): min_j D_Y[cloud_y[j], dst_i] / sqrt(area) * 100 (errors' units)."""
    sub = np.asarray(D[np.asarray(cloud_y)][:, np.asarray(dst)], dtype=np.float64)
    sub[~np.isfinite(sub)] = np.inf
    return sub.min(axis=0) / np.sqrt(area) * 100.0


def remesh_floor(D: np.ndarray, view_y: View, dst: np.ndarray, area: float,
                 inf_value=None) -> np.ndarray:
    """(s,) the error at true images ``dst`` (s,) of a perfect map in the view ``view_y`` of
    the target: ``D_Y[back[near[dst_i]], dst_i] / sqrt(area) * 100``, each true image sent
    to its nearest seen point and back (scored as :func:`~canon.metrics.geodesic_errors`
    scores a map, ``inf_value`` included)."""
    dst = np.asarray(dst, dtype=np.int64)
    round_trip = view_y.back[view_y.near]           # (n_y,) Y -> Y
    return geodesic_errors(D, round_trip, dst, dst, area, inf_value)


def _embedder(embed_fn: Callable, perturb: Perturbation | None = None
              ) -> Callable[[Shape], np.ndarray]:
    """Wrap ``embed_fn`` so each shape is embedded once (after ``perturb``) and checked.
    An ``embed_fn`` with the attribute ``takes_faces`` is called as ``embed_fn(points,
    faces)`` (the shape's faces, None for a cloud view)."""
    cache: dict[str, np.ndarray] = {}
    dims: dict[str, int] = {}

    def embedding(shape: Shape) -> np.ndarray:
        if shape.name not in cache:
            points = shape.points if perturb is None else perturb.apply(shape.name, shape.points)
            phi = np.asarray(embed_fn(points, shape.faces) if getattr(embed_fn, "takes_faces",
                                                                      False)
                             else embed_fn(points))
            if phi.ndim != 2 or phi.shape[0] != shape.n:
                raise ValueError(f"embedding of {shape.name} has shape {phi.shape}, expected "
                                 f"({shape.n}, k): one row per point")
            if not np.isfinite(phi).all():
                raise ValueError(f"embedding of {shape.name} is not finite")
            if dims and phi.shape[1] != next(iter(dims.values())):
                first, k = next(iter(dims.items()))
                raise ValueError(f"embedding of {shape.name} has {phi.shape[1]} dimensions, "
                                 f"that of {first} {k}")
            dims.setdefault(shape.name, phi.shape[1])
            cache[shape.name] = np.ascontiguousarray(phi, dtype=np.float32)
        return cache[shape.name]

    return embedding


def evaluate(dataset, split: str = "test", embed_fn: Callable | None = None, *,
             map_fn: Callable | None = None, max_pairs: int | None = None,
             pairs: list | None = None, keep_maps: bool | int = False, progress: bool = True,
             map_method: str | None = None, refine: Callable | None = None,
             perturb: Perturbation | None = None,
             resample: Resampling | None = None,
             remesh: Remeshing | None = None,
             search: str = "nn", csls_k: int = CSLS_K) -> Report:
    """Score maps on the evaluated pairs of a split.

    dataset: a :class:`~data_tools.cache.PreparedDataset` or its folder. Give exactly one of

    - ``embed_fn(points (n, 3) float32) -> (n, k)``: each shape is embedded once and
      ``map_xy = nearest_neighbors(Phi_X, Phi_Y)`` (exact, full resolution), or with
      ``search="csls"`` :func:`canon.matching.neighbors.csls_neighbors` (hubs penalised, ``csls_k``);
    - ``map_fn(shape_x, shape_y) -> map_xy`` (n_x,) int X -> Y, for any other matcher.

    pairs: ordered ``(source, target)`` names (default ``dataset.pairs(split)``), of which
    ``max_pairs`` keeps an evenly spaced subset (:func:`select_pairs`). keep_maps: keep every
    map (True), none (False) or that many evenly spaced ones, in ``Report.maps`` keyed by
    ``(source, target)``. refine: ``refine(shape_x, shape_y, map_xy) -> map_xy``, applied to
    every map before it is scored (e.g. :class:`canon.matching.refine.ZoomOutRefiner`; its
    ``describe()`` is added to the report's map method). Raises
    :class:`~data_tools.cache.CacheError` naming the command to run when a target has no
    geodesic matrix, before anything is embedded. perturb: a :class:`Perturbation` of every
    shape before ``embed_fn`` sees it (robustness to frame and units; ``embed_fn`` only).
    resample: a :class:`Resampling`: the matcher sees each shape as a cloud of that many
    vertices, and pairs are scored at the source samples (``Report.floor`` holds each
    pair's sampling floor). remesh: a :class:`Remeshing`: the matcher sees each shape as its
    own isotropic remeshing, pairs are scored at the reference samples as without it
    (``Report.floor``: each pair's :func:`remesh_floor`). One view at a time: ``resample``
    and ``remesh`` together are a ValueError; ``perturb`` moves the points the matcher sees.
    """
    from tqdm.auto import tqdm

    if (embed_fn is None) == (map_fn is None):
        raise ValueError("give exactly one of embed_fn and map_fn")
    if resample is not None and remesh is not None:
        raise ValueError("resample and remesh are two views of the test shapes; give one "
                         "at a time")
    view = resample if resample is not None else remesh
    ds = dataset if isinstance(dataset, PreparedDataset) else PreparedDataset(dataset)
    split_pairs = ds.pairs(split)
    all_pairs = split_pairs if pairs is None else [tuple(p) for p in pairs]
    chosen, selection = select_pairs(all_pairs, max_pairs)
    if not chosen:
        raise ValueError(f"split {split!r} of {ds.root} has no pairs to evaluate "
                         f"({len(ds.names(split))} shapes)")
    _check_geodesics(ds, split, (y for _, y in chosen))

    if keep_maps is True:
        keep = set(chosen)
    elif keep_maps:
        keep = set(select_pairs(chosen, int(keep_maps))[0])
    else:
        keep = set()

    if perturb is not None and perturb.active and embed_fn is None:
        raise ValueError("perturb needs embed_fn (a map_fn sees the shapes unmoved)")
    if embed_fn is not None:
        from .matching.neighbors import describe_search, search as search_map

        embedding = _embedder(embed_fn, perturb)
        default_method = ("nearest neighbours in the learned embedding, full resolution: "
                          + describe_search(search, csls_k))
        if perturb is not None and perturb.active:
            default_method = perturb.describe() + "; then " + default_method

        def map_fn(x, y):
            return search_map(embedding(x), embedding(y), search, csls_k)
    elif search != "nn":
        raise ValueError(f"search {search!r} reads maps from embeddings: it needs embed_fn "
                         "(a map_fn makes its own maps)")
    else:
        default_method = "maps given by the caller"
    map_method = map_method or default_method
    if refine is not None:
        map_method += "; then " + (refine.describe() if hasattr(refine, "describe")
                                   else "refined by the caller")

    views: dict[str, View] = {}
    view_time = [0.0]
    if view is not None:
        def view_of(shape: Shape) -> View:
            if shape.name not in views:
                t = time.perf_counter()
                views[shape.name] = view.view(shape)
                view_time[0] += time.perf_counter() - t
            return views[shape.name]

        match_views = map_fn

        def map_fn(x, y):
            vx, vy = view_of(x), view_of(y)
            m = _check_map(match_views(vx.shape, vy.shape), vx.shape, vy.shape)
            return vy.back[m][vx.near]

        map_method = view.describe() + "; " + map_method

    inf_cache: dict[str, float] = {}
    results, pair_errors, maps, floors = [], [], {}, []
    t0 = time.perf_counter()
    for xn, yn in tqdm(chosen, desc=f"evaluate {split}", unit="pair", disable=not progress,
                       dynamic_ncols=True):
        x, y = ds.shape(xn), ds.shape(yn)
        try:
            src, dst = sample_ground_truth(x, y)
        except ValueError as e:
            raise ValueError(f"pair {xn} -> {yn} of {ds.root}: {e}") from e
        map_xy = _check_map(map_fn(x, y), x, y)
        if refine is not None:
            map_xy = _check_map(refine(x, y, map_xy), x, y)
        D = ds.geodesics(yn)

        def inf_value(name=yn, D=D):
            if name not in inf_cache:
                inf_cache[name] = largest_finite(D)
            return inf_cache[name]

        if resample is not None:          # scored at the source samples, not the reference ones
            from data_tools.shape import ground_truth_map

            ix = views[xn].back
            gt = ground_truth_map(x, y)[ix]
            src, dst = ix[gt >= 0], gt[gt >= 0]
            floors.append(float(sampling_floor(D, views[yn].back, dst, y.area).mean())
                          if dst.size else float("nan"))
        elif remesh is not None:          # the reference samples, as without a view
            floors.append(float(remesh_floor(D, views[yn], dst, y.area, inf_value).mean())
                          if dst.size else float("nan"))

        err, n_bad = geodesic_errors(D, map_xy, src, dst, y.area, inf_value,
                                     return_unreachable=True)
        flip = flip_score(D, map_xy, src, dst, y.sym, y.area, inf_value, errors=err)
        results.append(PairResult(
            source=xn, target=yn, cls=_pair_class(x, y),
            mean=float(err.mean()) if err.size else float("nan"),
            median=float(np.median(err)) if err.size else float("nan"),
            n_points=int(err.size), flip_mean_sym_err=flip.sym_mean,
            flip_mean_direct_err=flip.direct_mean, flipped=flip.flipped, n_unreachable=n_bad))
        pair_errors.append(err)
        if (xn, yn) in keep:
            maps[(xn, yn)] = map_xy
    wall = time.perf_counter() - t0

    pairing = ds.manifest.get("pairing", "all")
    pairing_text = PAIRING.get(pairing, pairing) if pairs is None else "pairs given by the caller"
    meta = {}
    if views:                             # what the matcher saw, and the time it took to make
        n_seen = np.array([v.shape.n for v in views.values()])
        meta = {"view_vertices": {"min": int(n_seen.min()), "mean": float(n_seen.mean()),
                                  "max": int(n_seen.max()), "n_shapes": int(n_seen.size)},
                "view_time_s": view_time[0]}
    return Report(split=split, pairing=pairing_text, selection=selection,
                  n_pairs_split=len(split_pairs), results=results, pair_errors=pair_errors,
                  geodesics_method=ds.geodesics_method, data=str(ds.root),
                  map_method=map_method, wall_time_s=wall, maps=maps, meta=meta,
                  evaluation_points=EVAL_POINTS if resample is None else
                  f"the source shape's {resample.points} cloud vertices with a true image",
                  floor=floors, floor_definition=view.floor_definition if view else "")


# ----------------------------------------------------------------------------- saved maps

def save_maps(maps: dict, path) -> Path:
    """Write maps to a compressed ``.npz``: one (n_x,) int64 array per pair, named
    ``SOURCE__TARGET``. maps: ``{(source, target): map_xy}``. Atomic."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{pair_key(x, y): np.asarray(m, dtype=np.int64)
                                for (x, y), m in maps.items()})
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def rescore_maps(data_dir, maps_npz, split: str = "test", max_pairs: int | None = None,
                 progress: bool = True, keep_maps: bool | int = False,
                 refine: Callable | None = None) -> Report:
    """Score maps saved by ``--save-maps`` (or written by anyone in that format),
    optionally refined first (``refine`` as in :func:`evaluate`).

    Evaluates the pairs of ``split`` that the file holds, in the dataset's pair order, with
    the code path of :func:`evaluate`. A map named after a pair that is not a pair of the
    split is an error (the file was made for another split or dataset).
    """
    ds = data_dir if isinstance(data_dir, PreparedDataset) else PreparedDataset(data_dir)
    maps_npz = Path(maps_npz)
    with np.load(maps_npz, allow_pickle=False) as z:
        names = set(z.files)
        split_pairs = ds.pairs(split)
        known = {pair_key(x, y) for x, y in split_pairs}
        unknown = sorted(names - known)
        if unknown:
            raise ValueError(
                f"{maps_npz}: {len(unknown)} map(s) are not pairs of split {split!r} of "
                f"{ds.root} (e.g. {', '.join(unknown[:3])}); saved from another split or "
                "dataset?")
        pairs = [p for p in split_pairs if pair_key(*p) in names]

        def map_fn(x, y):
            return z[pair_key(x.name, y.name)]

        report = evaluate(ds, split, map_fn=map_fn, max_pairs=max_pairs, pairs=pairs,
                          keep_maps=keep_maps, progress=progress,
                          map_method=f"maps saved in {maps_npz}", refine=refine)
    report.pairing = (f"the pairs held in {maps_npz.name} ({len(pairs)} of the split's "
                      f"{len(split_pairs)}; split pairing: "
                      f"{PAIRING.get(ds.manifest.get('pairing', 'all'))})")
    return report


# ----------------------------------------------------------------------------- report files

def html_pairs(report: Report, n: int) -> list[tuple[str, str, str]]:
    """The kept maps' pairs to show as HTML views: ``(source, target, label)`` for n pairs
    evenly spaced in the ranking by mean error (``numpy.linspace(0, P - 1, n).round()`` of
    the P ranked pairs, lowest error first): n = 1 the median, n = 2 the best and the worst,
    n = 3 the best, the median and the worst. Pairs whose mean is NaN are not ranked."""
    means = {(r.source, r.target): r.mean for r in report.results}
    ranked = sorted((p for p in report.maps if np.isfinite(means.get(p, np.nan))),
                    key=lambda p: (means[p], p))
    if n < 1 or not ranked:
        return []
    P = len(ranked)
    idx = [P // 2] if n == 1 else sorted(set(np.linspace(0, P - 1, min(n, P)).round().astype(int)))
    out = []
    for i in idx:
        label = ("best" if i == 0 else "worst" if i == P - 1 else
                 "median" if i == (P - 1) // 2 or i == P // 2 else f"rank {i + 1} of {P}")
        out.append((*ranked[i], f"{label}, mean error {means[ranked[i]]:.2f}"))
    return out


def write_report(report: Report, out, dataset=None, render: int = 0, up: str = "y",
                 html: int = 0) -> dict:
    """Write the report folder; returns ``{kind: path}``.

    - ``pairs.csv``: source, target, class, mean, median, flip_mean_sym_err, flipped,
      n_points, flip_mean_direct_err, n_unreachable (empty = not available);
    - ``summary.json``: :meth:`Report.summary`;
    - ``pck.png``: the PCK curve (overall, and per class when there are several);
    - ``pairs.png``: every pair's mean error as a source x target matrix (when the pairs
      involve 2 to :data:`MATRIX_MAX_SHAPES` shapes);
    - ``render.png`` when ``render`` > 0: that many of the kept maps as colour transfer
      (needs ``dataset`` for the shapes);
    - ``views/SOURCE__TARGET.html`` when ``html`` > 0: that many of the kept maps as
      self-contained rotatable 3D pages (:func:`canon.match_cli.write_html`, the view of
      ``canon match --html``), chosen by :func:`html_pairs` (3: best, median, worst pair;
      needs ``dataset``).
    """
    from . import plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["source", "target", "class", "mean", "median", "flip_mean_sym_err", "flipped",
                "n_points", "flip_mean_direct_err", "n_unreachable"])

    def num(v):
        return "" if v is None or not np.isfinite(v) else f"{v:.6g}"

    for r in report.results:
        w.writerow([r.source, r.target, r.cls, num(r.mean), num(r.median),
                    num(r.flip_mean_sym_err), "" if r.flipped is None else int(r.flipped),
                    r.n_points, num(r.flip_mean_direct_err), r.n_unreachable])
    files["csv"] = out / "pairs.csv"
    atomic_write_bytes(files["csv"], buf.getvalue().encode())

    files["json"] = out / "summary.json"
    atomic_write_json(files["json"], report.summary())

    curves = {f"all pairs, mean {report.mean:.2f} (x100)": (PCK_THRESHOLDS, report.pck())}
    classes = report.per_class()
    if 1 < len(classes) <= 12:
        for cls in sorted(classes):
            e = np.concatenate([report.pair_errors[i] for i, r in enumerate(report.results)
                                if r.cls == cls])
            curves[f"{cls}, mean {classes[cls]['mean']:.2f}"] = (
                PCK_THRESHOLDS, pck_curve(e / 100.0, PCK_THRESHOLDS))
    files["pck"] = plots.plot_pck(
        curves, out / "pck.png",
        title=f"PCK, split {report.split}, {report.n_pairs} pairs, "
              f"geodesics: {report.geodesics_method or 'unknown'}")

    names, matrix = report.pair_matrix()
    if 2 <= len(names) <= MATRIX_MAX_SHAPES:
        files["matrix"] = plots.plot_pair_matrix(
            names, matrix, out / "pairs.png",
            title=f"mean error per pair, split {report.split} (blank: not evaluated)")

    if render > 0 and report.maps:
        if dataset is None:
            raise ValueError("rendering needs the dataset the maps were made on")
        ds = dataset if isinstance(dataset, PreparedDataset) else PreparedDataset(dataset)
        means = {(r.source, r.target): r.mean for r in report.results}
        shown, _ = select_pairs(list(report.maps), render)
        items = [(ds.shape(x), ds.shape(y), report.maps[(x, y)], f"mean error {means[(x, y)]:.2f}")
                 for x, y in shown]
        files["render"] = plots.render_pairs(
            items, out / "render.png", up=up,
            title="target coloured by its coordinates, source by the colours pulled back "
                  "through the map")
    if html > 0 and report.maps:
        if dataset is None:
            raise ValueError("HTML views need the dataset the maps were made on")
        from .match_cli import shape_input, write_html

        ds = dataset if isinstance(dataset, PreparedDataset) else PreparedDataset(dataset)
        for x, y, label in html_pairs(report, html):
            sx, sy = ds.shape(x), ds.shape(y)
            files[f"html {x}__{y}"] = write_html(
                out / "views" / f"{pair_key(x, y)}.html", shape_input(x, sx.points, sx.faces),
                shape_input(y, sy.points, sy.faces), report.maps[(x, y)],
                f"{x} -> {y} ({label}; split {report.split})", up)
    return files


# ----------------------------------------------------------------------------- CLI

def _canon_version() -> str | None:
    try:
        from importlib.metadata import version

        return version("canon")
    except Exception:
        return getattr(sys.modules.get("canon"), "__version__", None)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m canon.evaluate",
        description="Mean geodesic error, PCK and symmetric flips of a model (or of saved "
                    "maps) on a prepared dataset.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, help="trained model (canon.matching.api.load_model)")
    src.add_argument("--maps", type=Path, help="re-score maps saved with --save-maps")
    p.add_argument("--data", type=Path, required=True, help="prepared dataset folder")
    p.add_argument("--out", type=Path, default=Path("runs/eval"), help="report folder")
    p.add_argument("--split", default="test")
    p.add_argument("--max-pairs", type=int, default=None,
                   help="evaluate N pairs evenly spaced in the pair order (deterministic)")
    p.add_argument("--save-maps", type=Path, default=None, metavar="FILE.npz",
                   help="write every map (one int64 array per pair, SOURCE__TARGET)")
    p.add_argument("--render", action="store_true",
                   help="write render.png: colour transfer through a few maps")
    p.add_argument("--render-pairs", type=int, default=4, help="pairs shown by --render")
    p.add_argument("--html", type=int, default=0, metavar="N",
                   help="write N self-contained rotatable 3D views of maps, "
                        "REPORT/views/SOURCE__TARGET.html, evenly spaced in the ranking by "
                        "mean error (3: the best, median and worst pair); keeps every map "
                        "in memory")
    p.add_argument("--up", choices=("auto", "x", "y", "z"), default="auto",
                   help="vertical axis of the shapes in --render / --html (auto: the checkpoint's "
                        "training up axis, else y; FAUST_r: y, TOSCA_r: z)")
    p.add_argument("--refine", choices=("none", "zoomout"), default="none",
                   help="refine every map before scoring (zoomout: spectral upsampling, "
                        "full shapes, meshes or point clouds; see canon.matching.refine)")
    p.add_argument("--zoomout", default="%d:%d:%d" % DEFAULT_SCHEDULE, metavar="K0:K1:STEP",
                   help="ZoomOut spectral sizes (default %(default)s)")
    p.add_argument("--search", choices=SEARCHES, default="nn",
                   help="how maps are read from the embeddings: nn, nearest neighbours (the "
                        "paper's); csls, nearest neighbours with hubs penalised "
                        "(canon.matching.neighbors.csls_neighbors; full shapes)")
    p.add_argument("--csls-k", type=int, default=CSLS_K, metavar="K",
                   help="--search csls: neighbours of each target point in its hub score "
                        "(default %(default)s)")
    p.add_argument("--rotate", choices=PERTURB_ROTATIONS, default="none",
                   help="move every shape by a seeded random rotation before embedding it: "
                        "about the model's up axis, or uniform on SO(3)")
    p.add_argument("--scale", default="1:1", metavar="LO:HI",
                   help="scale every shape by a seeded factor, log-uniform in [LO, HI], "
                        "before embedding it (e.g. 0.2:5)")
    p.add_argument("--points", type=int, default=None, metavar="N",
                   help="see each shape as a cloud of N of its vertices (farthest-point "
                        "sampling, seeded by --perturb-seed) and score at the source "
                        "samples: the test sampling resolution (default: every vertex)")
    p.add_argument("--remesh", type=int, default=None, metavar="N",
                   help="see each shape as its own isotropic remeshing at about N >= 4 "
                        "vertices (new connectivity, vertex order shuffled by --perturb-seed), "
                        "the map composed back onto the original shapes and scored there, "
                        "with the floor a perfect map in that view scores; not with --points")
    p.add_argument("--allow-frame-mismatch", action="store_true",
                   help="score a dataset whose recorded up axis differs from the model's "
                        "(refused by default)")
    p.add_argument("--perturb-seed", type=int, default=0,
                   help="seed of --rotate / --scale, of the --points start vertex and of the "
                        "--remesh vertex order (each shape's draw also depends on its name)")
    p.add_argument("--device", default="cpu", help="device for the model")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--protocol", choices=("auto", "samples", "partial"), default="auto",
                   help="auto: the SHREC'16 partial measure (canon.partial_eval: every "
                        "partial vertex against its exact barycentric ground truth) for a "
                        "dataset with pairing 'target' and baryc/ side arrays, the reference "
                        "samples with cached geodesic matrices otherwise")
    p.add_argument("--geodesics", choices=("heat", "exact", "graph"), default="heat",
                   help="partial protocol only: solver on the null shapes, from the "
                        "predicted vertices (default heat v2)")
    return p


def _partial_argv(args) -> list[str]:
    """The ``canon.partial_eval`` command line for these parsed ``canon.evaluate`` args."""
    if args.html:
        raise ValueError("the partial protocol has no --html views; use --protocol samples")
    if args.refine != "none" or args.rotate != "none" or args.scale != "1:1":
        raise ValueError("the partial protocol has no --refine / --rotate / --scale; "
                         "use --protocol samples (needs geodesic matrices) or drop them")
    if args.points is not None or args.remesh is not None:
        raise ValueError("the partial protocol scores every vertex of the partial shape "
                         "against its exact barycentric ground truth, so it has no --points / "
                         "--remesh views; use --protocol samples or drop them")
    argv = (["--checkpoint", str(args.checkpoint)] if args.checkpoint is not None
            else ["--maps", str(args.maps)])
    argv += ["--data", str(args.data), "--out", str(args.out), "--split", args.split,
             "--geodesics", args.geodesics, "--up", args.up, "--device", args.device,
             "--render-pairs", str(args.render_pairs), "--search", args.search,
             "--csls-k", str(args.csls_k)]
    if args.max_pairs is not None:
        argv += ["--max-pairs", str(args.max_pairs)]
    if args.save_maps is not None:
        argv += ["--save-maps", str(args.save_maps)]
    if args.render:
        argv.append("--render")
    if args.no_progress:
        argv.append("--no-progress")
    return argv


def _use_partial(args, ds) -> bool:
    if args.protocol == "samples":
        return False
    target = ds.manifest.get("pairing") == "target" and (ds.root / "baryc").is_dir()
    if args.protocol == "partial" and not target:
        raise ValueError(f"{ds.root}: --protocol partial needs pairing 'target' and baryc/ "
                         "side arrays (python -m data_tools.prepare shrec16)")
    return target


def _parse_scale(text: str) -> tuple:
    """"LO:HI" -> (lo, hi) floats; errors name the option."""
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--scale {text!r}: expected LO:HI, e.g. 0.2:5") from None
    if not (0 < lo <= hi):
        raise ValueError(f"--scale {text!r}: need 0 < LO <= HI")
    return (lo, hi)


def check_frame(model, ds, allow: bool = False) -> list[str]:
    """Compare a prepared dataset's recorded frame (manifest ``"frame"``: up axis, units)
    with what ``model`` was trained on. An up axis other than the model's
    (``config.up_axis``) raises ValueError naming the dataset, unless ``allow`` (then it is
    returned as a warning); for a model that keeps units (``normalize`` other than
    ``"unit"``), units other than its training data's are returned as a warning. Nothing is
    checked where the dataset (or the checkpoint) records no frame."""
    frame = ds.manifest.get("frame") or {}
    warnings = []
    cfg = getattr(model, "config", None)
    up = frame.get("up")
    if cfg is not None and up in ("x", "y", "z") and up != "xyz"[cfg.up_axis]:
        msg = (f"{ds.root}: its shapes are {up} up (manifest 'frame'), the model was trained "
               f"{'xyz'[cfg.up_axis]} up: its maps would be meaningless; rotate the data, or "
               "pass --allow-frame-mismatch to score it anyway")
        if not allow:
            raise ValueError(msg)
        warnings.append(msg)
    trained = getattr(model, "data_frame", None) or {}
    if (cfg is not None and cfg.normalize != "unit" and frame.get("units")
            and trained.get("units") and frame["units"] != trained["units"]):
        warnings.append(f"{ds.root}: its shapes are in {frame['units']}, the model was trained "
                        f"on {trained['units']} and keeps units (normalize: {cfg.normalize}): "
                        "expect a large error (--scale shows how large)")
    return warnings


def matcher_args(model, search: str = "nn", k: int = CSLS_K) -> dict:
    """How a loaded model makes maps, as :func:`evaluate` / ``evaluate_partial`` keywords:
    ``{"embed_fn": ...}`` for an embedding model (plus ``search`` and ``csls_k`` where
    ``search`` is not ``"nn"``), ``{"map_fn": ..., "map_method": ...}`` for a model whose
    maps need both shapes: the Marin baseline (C from the pair's descriptors; ``"nn"``
    only) and ``scale_from: target`` models."""
    if getattr(model, "pairwise", False):
        if search != "nn":
            raise ValueError(f"--search {search}: the Marin baseline makes its own maps "
                             "(canon.marin.match)")
        return {"map_fn": model.matcher(), "map_method": model.describe()}
    from .matching.api import embed, shape_matcher
    from .matching.neighbors import describe_search

    if getattr(getattr(model, "config", None), "scale_from", "self") == "target":
        # X's embedding depends on its target: maps need both shapes
        return {"map_fn": shape_matcher(model, search, k), "map_method": (
            "nearest neighbours in the learned embedding, full resolution: "
            + describe_search(search, k) + ", X divided by Y's RMS radius (scale_from: target)")}
    def embed_fn(points, faces=None):
        return embed(model, points, faces=faces)

    embed_fn.takes_faces = True        # the DiffusionNet backbone's operators need them
    out = {"embed_fn": embed_fn}
    if search != "nn":
        out.update(search=search, csls_k=k)
    return out


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    keep = True if args.save_maps or args.html > 0 else (args.render_pairs if args.render else False)
    errors: tuple = (CacheError, ValueError, FileNotFoundError, KeyError)
    up = "y" if args.up == "auto" else args.up
    try:
        if args.points is not None and args.remesh is not None:
            raise ValueError("--points and --remesh are two views of the test shapes (a "
                             "cloud of its vertices, a remeshing); give one at a time")
        view = (None if args.points is None and args.remesh is None else
                Resampling(args.points, args.perturb_seed) if args.points is not None else
                Remeshing(args.remesh, args.perturb_seed))
        ds = PreparedDataset(args.data)
        if _use_partial(args, ds):
            from .partial_eval import main as partial_main

            return partial_main(_partial_argv(args), command="python -m canon.evaluate " + " ".join(
                sys.argv[1:] if argv is None else map(str, argv)))
        refine = (ZoomOutRefiner(parse_schedule(args.zoomout))
                  if args.refine == "zoomout" else None)
        if args.maps is not None and view is not None:
            raise ValueError(f"--{'points' if args.points is not None else 'remesh'} chooses "
                             "what a model sees; --maps re-scores maps already made (score "
                             "them at the reference samples)")
        if args.maps is not None and (args.rotate != "none" or args.scale != "1:1"):
            raise ValueError("--rotate / --scale move shapes before a model embeds them; "
                             "--maps re-scores maps already made")
        if args.maps is not None and args.search != "nn":
            raise ValueError("--search reads maps from a model's embeddings; --maps re-scores "
                             "maps already made")
        if args.csls_k < 1:
            raise ValueError(f"--csls-k must be >= 1, got {args.csls_k}")
        if args.maps is not None:
            report = rescore_maps(ds, args.maps, args.split, max_pairs=args.max_pairs,
                                  progress=not args.no_progress, keep_maps=keep,
                                  refine=refine)
            meta = {"maps_file": str(args.maps.resolve()),
                    "maps_sha256": file_sha256(args.maps)}
        else:
            from .matching.api import CheckpointError, load_model, resolve_model

            errors += (CheckpointError,)
            args.checkpoint = Path(resolve_model(str(args.checkpoint)))  # a name: its file
            model = load_model(args.checkpoint, device=args.device)
            for warning in check_frame(model, ds, args.allow_frame_mismatch):
                print(f"python -m canon.evaluate: warning: {warning}", file=sys.stderr)
            if args.up == "auto" and getattr(model, "config", None) is not None:
                up = "xyz"[model.config.up_axis]
            perturb = Perturbation(args.rotate, _parse_scale(args.scale), args.perturb_seed,
                                   "xyz".index(up) if up in ("x", "y", "z") else 1)
            report = evaluate(ds, args.split, **matcher_args(model, args.search, args.csls_k),
                              max_pairs=args.max_pairs, keep_maps=keep,
                              progress=not args.no_progress, refine=refine, perturb=perturb,
                              resample=view if isinstance(view, Resampling) else None,
                              remesh=view if isinstance(view, Remeshing) else None)
            meta = {"checkpoint": str(args.checkpoint.resolve()),
                    "checkpoint_sha256": file_sha256(args.checkpoint),
                    "device": args.device}
        report.meta.update(meta, data_source=ds.source, canon_version=_canon_version(),
                           command="python -m canon.evaluate " + " ".join(
                               sys.argv[1:] if argv is None else map(str, argv)))
        if args.save_maps:
            save_maps(report.maps, args.save_maps)
            report.meta["saved_maps"] = str(args.save_maps.resolve())
        report.meta["wall_time_with_loading_s"] = time.perf_counter() - t0
        files = write_report(report, args.out, dataset=ds,
                             render=args.render_pairs if args.render else 0, up=up,
                             html=args.html)
    except errors as e:
        raise SystemExit(f"python -m canon.evaluate: error: {e}") from e
    print(report.table())
    print("report: " + ", ".join(str(p) for p in files.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
