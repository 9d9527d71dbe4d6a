"""Tiny deformed "bodies" for tests and smoke runs: no download, built in milliseconds.

Every shape is the same icosphere stretched into a mirror-symmetric ellipsoid with a "head"
bump, then bent and twisted by a random smooth deformation, so the pose breaks the extrinsic
left-right symmetry while the vertex symmetry ``sym`` (reflection x -> -x of the rest shape)
stays exact. Each shape's vertices are then stored in an order of its own (a permutation
seeded by the shape's index and seed; faces, reference samples and ``sym`` renumbered with
it), so the ground-truth map between two shapes is *not* the identity and a map read the
wrong way round (``map_yx`` for ``map_xy``) scores a large error. Reference sample ``i`` is
rest-shape vertex ``i``.
"""
from __future__ import annotations

from functools import lru_cache, partial

import numpy as np

from ..cache import input_key
from ..shape import Shape, mesh_area
from . import Plan, ShapeTask

HELP = "tiny deformed ellipsoids with exact symmetry (tests, smoke runs)"


def add_arguments(parser) -> None:
    """Options of the toy source."""
    parser.add_argument("--count", type=int, default=12, help="training shapes")
    parser.add_argument("--val-count", type=int, default=3)
    parser.add_argument("--test-count", type=int, default=3)
    parser.add_argument("--subdivisions", type=int, default=3,
                        help="icosphere subdivisions (3: 642 vertices)")
    parser.add_argument("--seed", type=int, default=0)


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: V (n, 3) float64, F (m, 3) int64; symmetric under x -> -x."""
    t = (1 + 5 ** 0.5) / 2
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
         [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(subdivisions):
        mid = {}
        newF = []
        for a, b, c in F:
            ids = []
            for u, w in ((a, b), (b, c), (c, a)):
                k = (min(u, w), max(u, w))
                if k not in mid:
                    m = V[u] + V[w]
                    V.append(m / np.linalg.norm(m))
                    mid[k] = len(V) - 1
                ids.append(mid[k])
            ab, bc, ca = ids
            newF += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        F = newF
    return np.array(V), np.array(F, np.int64)


def reflection_symmetry(V: np.ndarray, axis: int = 0) -> np.ndarray:
    """Vertex involution of a mirror-symmetric point set: (n,) int64, ``V[sym] ~ V * flip``."""
    from scipy.spatial import cKDTree

    W = V.copy()
    W[:, axis] *= -1
    dist, sym = cKDTree(V).query(W)
    if dist.max() > 1e-9 * np.ptp(V):
        raise ValueError(f"point set is not mirror-symmetric (mismatch {dist.max():.3g})")
    return sym.astype(np.int64)


@lru_cache(maxsize=4)
def rest_body(subdivisions: int):
    """The rest shape: V (n, 3), F (m, 3), sym (n,)."""
    V, F = icosphere(subdivisions)
    V = V * np.array([0.35, 1.0, 0.22])
    head = np.exp(-((V - [0, 1, 0]) ** 2).sum(1) / 0.08)
    V = V * (1 + 0.35 * head)[:, None]
    return V, F, reflection_symmetry(V)


#: part of every toy shape's input key: bump when build_shape's output changes
VERSION = "toy v2: per-shape vertex order"


def vertex_order(index: int, seed: int, n: int) -> np.ndarray:
    """The vertex order of toy shape ``index``: (n,) int64 permutation, stored vertex ``k``
    is rest-shape vertex ``order[k]``."""
    return np.random.default_rng([seed, index, 1]).permutation(n).astype(np.int64)


def permute_shape(order: np.ndarray, points, faces, sym):
    """Renumber a mesh so that new vertex ``k`` is old vertex ``order[k]``.

    Returns ``(points[order], faces', sym', corr)``: faces and the involution ``sym``
    (``-1`` kept) renumbered, and ``corr`` (n,) the new index of each old vertex (so old
    vertex ``i`` as reference sample ``i`` sits at ``corr[i]``).
    """
    inv = np.empty_like(order)
    inv[order] = np.arange(order.shape[0])
    new_sym = None
    if sym is not None:
        s = sym[order]
        new_sym = np.where(s >= 0, inv[np.maximum(s, 0)], -1).astype(np.int64)
    return points[order], inv[faces], new_sym, inv


def build_shape(index: int, seed: int, subdivisions: int, split: str) -> Shape:
    """Shape ``index`` of the toy set: a randomly bent and twisted rest body, its vertices in
    an order of its own (:func:`vertex_order`)."""
    V, F, sym = rest_body(subdivisions)
    rng = np.random.default_rng([seed, index])
    bend, twist, lean = rng.normal(0, 0.5, 3)
    y = V[:, 1]
    P = V.copy()
    a = twist * y  # twist about the long axis, growing along it
    P[:, 0] = V[:, 0] * np.cos(a) - V[:, 2] * np.sin(a)
    P[:, 2] = V[:, 0] * np.sin(a) + V[:, 2] * np.cos(a)
    P[:, 0] += bend * 0.3 * y ** 2 + lean * 0.2 * np.maximum(y, 0) ** 3
    P *= rng.uniform(0.9, 1.1)
    order = vertex_order(index, seed, len(V))
    P, F, sym, corr = permute_shape(order, P, F, sym)
    return Shape(name=f"toy_{index:03d}", points=P.astype(np.float32), faces=F, corr=corr,
                 ref_map=order.copy(), sym=sym, area=mesh_area(P, F), cls="")


def plan(args) -> Plan:
    """Plan the toy source: count + val_count + test_count shapes."""
    counts = {"train": args.count, "val": args.val_count, "test": args.test_count}
    for k, v in counts.items():
        if v < 0 or (k == "train" and v == 0):
            raise ValueError(f"--{'count' if k == 'train' else k + '-count'} must be "
                             f"{'positive' if k == 'train' else '>= 0'}, got {v}")
    tasks, splits, index = [], {}, 0
    for split, count in counts.items():
        splits[split] = []
        for _ in range(count):
            name = f"toy_{index:03d}"
            key = input_key("toy", VERSION, index, args.seed, args.subdivisions)
            tasks.append(ShapeTask(name=name, split=split, key=key, build=partial(
                build_shape, index, args.seed, args.subdivisions, split)))
            splits[split].append(name)
            index += 1
    return Plan(tasks=tasks, splits=splits, pairing="all",
                params={"count": args.count, "val_count": args.val_count,
                        "test_count": args.test_count, "subdivisions": args.subdivisions,
                        "seed": args.seed},
                symmetry={"method": "template-reflection", "axis": "x"},
                eval_splits=("val", "test"))
