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
is scored with the SHREC'16 partial measure instead (:mod:`canon.evaluation.partial`;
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
import sys
import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
from tqdm.auto import tqdm

from data_tools.cache import CacheError, PreparedDataset, file_sha256
from data_tools.shape import Shape, ground_truth_map, sample_ground_truth

from ..checkpoint import CheckpointError, resolve_model
from ..matching.neighbors import CSLS_K, SEARCHES, describe_search, search as search_map
from ..matching.refine import REFINES, make_refiner
from .metrics import flip_score, geodesic_errors, largest_finite
from .partial import main as partial_main
from .perturb import (PERTURB_ROTATIONS, Perturbation, Remeshing, Resampling, remesh_floor,
                      sampling_floor)
from .protocol import (add_adapt_arguments, adapted_matcher_args, canon_version, check_map,
                       embedder, matcher_args, pair_groupings, pair_key, save_maps,
                       select_pairs)
from .report import EVAL_POINTS, PAIRING, PairResult, Report, write_report


# ----------------------------------------------------------------------------- results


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
    With a view, ``refine`` works on the two views (a cloud: its point-cloud basis), before
    the map is brought back to the original shapes.
    """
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
    keep = _kept_pairs(chosen, keep_maps)

    map_fn, map_method = _matcher(embed_fn, map_fn, map_method, refine, perturb, search, csls_k)
    views: dict[str, View] = {}
    view_time = [0.0]
    if view is not None:
        if refine is not None:      # refined on what the matcher saw, as a user's map would be
            map_fn, refine = _refined(map_fn, refine), None
        map_fn, map_method = _through_view(view, map_fn, map_method, views, view_time)

    results, pair_errors, maps, floors, wall = _score_pairs(
        ds, split, chosen, map_fn, refine, keep, views, resample, remesh, progress)
    return Report(split=split, pairing=_pairing_text(ds, pairs), selection=selection,
                  n_pairs_split=len(split_pairs), results=results, pair_errors=pair_errors,
                  geodesics_method=ds.geodesics_method, data=str(ds.root),
                  map_method=map_method, wall_time_s=wall, maps=maps,
                  meta=_view_meta(views, view_time[0]),
                  evaluation_points=EVAL_POINTS if resample is None else
                  f"the source shape's {resample.points} cloud vertices with a true image",
                  floor=floors, floor_definition=view.floor_definition if view else "",
                  groupings=pair_groupings(ds, chosen))


def _kept_pairs(chosen: list, keep_maps: bool | int) -> set:
    """The ``(source, target)`` pairs of ``chosen`` whose maps :func:`evaluate` keeps: all
    (``keep_maps`` True), none (False) or that many evenly spaced ones (:func:`select_pairs`)."""
    if keep_maps is True:
        return set(chosen)
    if keep_maps:
        return set(select_pairs(chosen, int(keep_maps))[0])
    return set()


def _score_pairs(ds: PreparedDataset, split: str, chosen: list, map_fn: Callable,
                 refine: Callable | None, keep: set, views: dict, resample, remesh,
                 progress: bool):
    """Map and score every pair ``(source, target)`` of ``chosen``, in order:
    ``(results, pair_errors, maps, floors, wall)`` with one :class:`PairResult` and one
    (n_points,) error array per pair, ``maps`` {(source, target): map_xy (n_x,) int X -> Y}
    of the pairs in ``keep``, the view's floor of each pair (none without a view) and the
    seconds the loop took. ``map_fn(x, y) -> map_xy`` then ``refine(x, y, map_xy)`` (when
    given) make each map, checked by :func:`check_map`."""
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
        map_xy = check_map(map_fn(x, y), x, y)
        if refine is not None:
            map_xy = check_map(refine(x, y, map_xy), x, y)
        D = ds.geodesics(yn)

        def inf_value(name=yn, D=D):
            if name not in inf_cache:
                inf_cache[name] = largest_finite(D)
            return inf_cache[name]

        result, err, floor = _score_pair(x, y, map_xy, src, dst, D, inf_value, views,
                                         resample, remesh)
        results.append(result)
        if floor is not None:
            floors.append(floor)
        pair_errors.append(err)
        if (xn, yn) in keep:
            maps[(xn, yn)] = map_xy
    return results, pair_errors, maps, floors, time.perf_counter() - t0


def _pairing_text(ds: PreparedDataset, pairs: list | None) -> str:
    """The report's words for how the evaluated pairs were formed: the dataset's pairing
    (:data:`PAIRING`), or that the caller gave them."""
    pairing = ds.manifest.get("pairing", "all")
    return PAIRING.get(pairing, pairing) if pairs is None else "pairs given by the caller"


def _view_meta(views: dict, view_time: float) -> dict:
    """What the matcher saw and the time it took to make: the vertex counts of the
    ``views`` {shape name: View} and ``view_time`` seconds; ``{}`` without a view."""
    if not views:
        return {}
    n_seen = np.array([v.shape.n for v in views.values()])
    return {"view_vertices": {"min": int(n_seen.min()), "mean": float(n_seen.mean()),
                              "max": int(n_seen.max()), "n_shapes": int(n_seen.size)},
            "view_time_s": view_time}

def _matcher(embed_fn, map_fn, map_method, refine, perturb, search: str, csls_k: int):
    """(map_fn(x, y) -> map_xy, the map method's description) of :func:`evaluate`'s
    arguments: maps read from ``embed_fn``'s embeddings by ``search`` (each shape embedded
    once, after ``perturb``), or the caller's ``map_fn``; ``refine`` described after it."""
    if perturb is not None and perturb.active and embed_fn is None:
        raise ValueError("perturb needs embed_fn (a map_fn sees the shapes unmoved)")
    if embed_fn is not None:
        embedding = embedder(embed_fn, perturb)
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
    return map_fn, map_method


def _refined(map_fn: Callable, refine: Callable) -> Callable:
    """``map_fn`` followed by ``refine(x, y, map_xy)`` on the same two shapes."""
    def refined(x, y):
        return refine(x, y, check_map(map_fn(x, y), x, y))

    return refined


def _through_view(view, match_views, map_method: str, views: dict, view_time: list):
    """``match_views`` run on each shape's ``view`` (made once, kept in ``views``, the time
    spent added to ``view_time[0]``) and its map brought back to the original shapes:
    (map_fn(x, y) -> map_xy (n_x,), the map method's description)."""
    def view_of(shape: Shape) -> View:
        if shape.name not in views:
            t = time.perf_counter()
            views[shape.name] = view.view(shape)
            view_time[0] += time.perf_counter() - t
        return views[shape.name]

    def map_fn(x, y):
        vx, vy = view_of(x), view_of(y)
        m = check_map(match_views(vx.shape, vy.shape), vx.shape, vy.shape)
        return vy.back[m][vx.near]

    return map_fn, view.describe() + "; " + map_method


def _score_pair(x: Shape, y: Shape, map_xy, src, dst, D, inf_value, views: dict,
                resample, remesh):
    """(:class:`PairResult`, errors at the evaluation points, the view's floor or None) of
    one pair X -> Y; with ``resample`` the pair is scored at the source's cloud samples."""
    floor = None
    if resample is not None:          # scored at the source samples, not the reference ones
        ix = views[x.name].back
        gt = ground_truth_map(x, y)[ix]
        src, dst = ix[gt >= 0], gt[gt >= 0]
        floor = (float(sampling_floor(D, views[y.name].back, dst, y.area).mean())
                 if dst.size else float("nan"))
    elif remesh is not None:          # the reference samples, as without a view
        floor = (float(remesh_floor(D, views[y.name], dst, y.area, inf_value).mean())
                 if dst.size else float("nan"))
    err, n_bad = geodesic_errors(D, map_xy, src, dst, y.area, inf_value,
                                 return_unreachable=True)
    flip = flip_score(D, map_xy, src, dst, y.sym, y.area, inf_value, errors=err)
    result = PairResult(
        source=x.name, target=y.name, cls=_pair_class(x, y),
        mean=float(err.mean()) if err.size else float("nan"),
        median=float(np.median(err)) if err.size else float("nan"),
        n_points=int(err.size), flip_mean_sym_err=flip.sym_mean,
        flip_mean_direct_err=flip.direct_mean, flipped=flip.flipped, n_unreachable=n_bad)
    return result, err, floor


# ----------------------------------------------------------------------------- saved maps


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


# ----------------------------------------------------------------------------- CLI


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
    p.add_argument("--refine", choices=REFINES, default="none",
                   help="refine every map before scoring, meshes or point clouds "
                        "(canon.matching.refine): zoomout, spectral upsampling of full shapes; "
                        "partial, partial ZoomOut of a part to its whole; auto, partial where "
                        "the source mesh has an open boundary the target lacks, else zoomout")
    p.add_argument("--zoomout", default=None, metavar="K0:K1:STEP",
                   help="spectral sizes of --refine (default: the model's own for the method "
                        "where it records one, else 20:100:10 for two full shapes, 15:100:5 "
                        "for a part)")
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
    p.add_argument("--no-intrinsic-frame", action="store_true",
                   help="embed the shapes as they are, without the model's 3D frame "
                        "(canon.nets.intrinsic_frame), if it has one")
    p.add_argument("--allow-frame-mismatch", action="store_true",
                   help="score a dataset whose recorded up axis differs from the model's "
                        "(refused by default)")
    p.add_argument("--perturb-seed", type=int, default=0,
                   help="seed of --rotate / --scale, of the --points start vertex and of the "
                        "--remesh vertex order (each shape's draw also depends on its name)")
    add_adapt_arguments(p)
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
    """The ``canon.evaluation.partial`` command line for these parsed ``canon.evaluation.evaluate`` args."""
    if args.html:
        raise ValueError("the partial protocol has no --html views; use --protocol samples")
    if args.rotate != "none" or args.scale != "1:1":
        raise ValueError("the partial protocol has no --rotate / --scale; "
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
             "--csls-k", str(args.csls_k), "--refine", args.refine]
    if args.zoomout is not None:
        argv += ["--zoomout", args.zoomout]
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


def main(argv=None) -> int:
    from ..matching.api import load_model  # torch: not for re-scoring saved maps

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
            return partial_main(_partial_argv(args), command="python -m canon.evaluate " + " ".join(
                sys.argv[1:] if argv is None else map(str, argv)))
        refine = make_refiner(args.refine, args.zoomout)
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
            errors += (CheckpointError,)
            args.checkpoint = Path(resolve_model(str(args.checkpoint)))  # a name: its file
            model = load_model(args.checkpoint, device=args.device)
            if args.no_intrinsic_frame:
                model.intrinsic_frame = None
            refine = make_refiner(args.refine, args.zoomout, model)
            for warning in check_frame(model, ds, args.allow_frame_mismatch):
                print(f"python -m canon.evaluate: warning: {warning}", file=sys.stderr)
            if args.up == "auto" and getattr(model, "config", None) is not None:
                up = "xyz"[model.config.up_axis]
            perturb = Perturbation(args.rotate, _parse_scale(args.scale), args.perturb_seed,
                                   "xyz".index(up) if up in ("x", "y", "z") else 1)
            if args.adapt and (args.search != "nn" or perturb.active):
                raise ValueError("--adapt reads maps by nearest neighbours of the shapes as "
                                 "they are: not with --search csls, --rotate or --scale")
            how = (matcher_args(model, args.search, args.csls_k) if args.adapt == 0 else
                   adapted_matcher_args(model, args.adapt, args.adapt_lr, args.adapt_blocks))
            report = evaluate(ds, args.split, **how,
                              max_pairs=args.max_pairs, keep_maps=keep,
                              progress=not args.no_progress, refine=refine, perturb=perturb,
                              resample=view if isinstance(view, Resampling) else None,
                              remesh=view if isinstance(view, Remeshing) else None)
            meta = {"checkpoint": str(args.checkpoint.resolve()),
                    "checkpoint_sha256": file_sha256(args.checkpoint),
                    "device": args.device,
                    "intrinsic_frame": getattr(model, "intrinsic_frame", None) is not None}
        report.meta.update(meta, data_source=ds.source, canon_version=canon_version(),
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
