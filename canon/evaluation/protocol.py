"""What the full-shape and the partial protocols share: the pairs of a split and their keys,
the checks of a map and of an embedding, the embedder that embeds each shape once, the maps'
file, the report JSON's cleaning and version stamp, and how a loaded model makes maps.

Maps are ``map_xy`` (n_x,) int64, x_i -> y_{map_xy[i]} (docs/conventions.md); saved maps are one
array per pair, named ``SOURCE__TARGET`` (:func:`pair_key`)."""
from __future__ import annotations

import io
import sys
from importlib.metadata import version
from pathlib import Path
from typing import Callable

import numpy as np

from data_tools.cache import atomic_write_bytes
from data_tools.shape import Shape
from data_tools.sources.parts import part_groupings

from ..matching.neighbors import CSLS_K, describe_search
from .perturb import Perturbation


def pair_key(source: str, target: str) -> str:
    """The name of a pair's map in a saved ``.npz``: ``SOURCE__TARGET``."""
    return f"{source}__{target}"


def pair_groupings(ds, pairs) -> dict[str, list[str]]:
    """``{grouping: [label of each pair]}`` for a report's breakdown: a parts folder's
    pairs by the source part's kind and kept-area bin; ``{}`` for any other dataset."""
    if ds.manifest.get("pairing") != "parts":
        return {}
    return part_groupings(ds.manifest, [x for x, _ in pairs])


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


def json_clean(obj):
    if isinstance(obj, float):
        return None if not np.isfinite(obj) else obj
    if isinstance(obj, dict):
        return {k: json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_clean(obj.item())
    return obj


def check_map(map_xy, x: Shape, y: Shape) -> np.ndarray:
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


def embedder(embed_fn: Callable, perturb: Perturbation | None = None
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


def save_maps(maps: dict, path) -> Path:
    """Write maps to a compressed ``.npz``: one (n_x,) int64 array per pair, named
    ``SOURCE__TARGET``. maps: ``{(source, target): map_xy}``. Atomic."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{pair_key(x, y): np.asarray(m, dtype=np.int64)
                                for (x, y), m in maps.items()})
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def canon_version() -> str | None:
    try:
        return version("canon")
    except Exception:
        return getattr(sys.modules.get("canon"), "__version__", None)


def matcher_args(model, search: str = "nn", k: int = CSLS_K) -> dict:
    """How a loaded model makes maps, as :func:`evaluate` / ``evaluate_partial`` keywords:
    ``{"embed_fn": ...}`` for an embedding model (plus ``search`` and ``csls_k`` where
    ``search`` is not ``"nn"``), ``{"map_fn": ..., "map_method": ...}`` for a model whose
    maps need both shapes: the Marin baseline (C from the pair's descriptors; ``"nn"``
    only) and ``scale_from: target`` models."""
    # torch: only once a model is loaded (re-scoring saved maps does without)
    from ..baselines.marin import matcher as marin_matcher
    from ..matching.api import embed, shape_matcher

    if getattr(model, "pairwise", False):
        if search != "nn":
            raise ValueError(f"--search {search}: the Marin baseline makes its own maps "
                             "(canon.baselines.marin.match)")
        return {"map_fn": marin_matcher(model), "map_method": model.describe()}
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


def add_adapt_arguments(parser) -> None:
    """``--adapt STEPS``, ``--adapt-lr``, ``--adapt-blocks`` (test-time adaptation of each
    pair, :mod:`canon.matching.adapt`) on an evaluation command line."""
    parser.add_argument("--adapt", type=int, default=0, metavar="STEPS",
                        help="test-time adaptation: fine-tune a copy of the network "
                             "(DiffusionNet) for STEPS steps on each pair's unlabelled "
                             "functional-map losses before matching it (canon.matching.adapt; "
                             "default 0, off)")
    parser.add_argument("--adapt-lr", type=float, default=None, metavar="LR",
                        help="with --adapt: its Adam rate (default canon.matching.adapt's)")
    parser.add_argument("--adapt-blocks", type=int, default=None, metavar="N",
                        help="with --adapt: how many of the last diffusion blocks it trains, "
                             "with the output layer (default canon.matching.adapt's)")


def adapted_matcher_args(model, steps: int, lr: float | None = None,
                         blocks: int | None = None) -> dict:
    """:func:`evaluate` keywords for maps by test-time adaptation of each pair
    (:func:`canon.matching.adapt.adapted_map`, ``steps`` steps; ``lr`` / ``blocks`` None:
    :class:`~canon.matching.adapt.AdaptConfig`'s defaults): ``{"map_fn", "map_method"}``."""
    # torch: only once a model is loaded
    from ..matching.adapt import AdaptConfig, adapted_map, describe_adapt

    given = {"lr": lr, "blocks": blocks}
    config = AdaptConfig(steps=steps, **{k: v for k, v in given.items() if v is not None})

    def map_fn(x, y):
        return adapted_map(model, x.points, y.points, x.faces, y.faces, config)

    return {"map_fn": map_fn, "map_method": describe_adapt(config)}
