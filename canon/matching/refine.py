"""Optional test-time refinement of a pointwise map: ZoomOut, and its partial variant for a
part matched to its whole.

The paper's map is the nearest neighbour in the learned embedding (:func:`canon.matching.api.match`).
Users of learned matchers usually also want it refined; ZoomOut (Melzi, Ren, Rodolà, Sharma,
Wonka, Ovsjanikov, "ZoomOut: spectral upsampling for efficient shape correspondence",
SIGGRAPH Asia 2019) is the standard, training-free step. Starting from ``map_xy`` it
alternates, for a growing spectral size k:

1. the functional map of the current map in the first k Laplace–Beltrami eigenfunctions,
   ``C = Phi_X[:, :k]^T M_X Phi_Y[map_xy, :k]`` (k, k): it takes the coefficients of a
   function on Y to those of its pull-back ``f_Y[map_xy]`` on X;
2. the pointwise map it induces, ``map_xy[i] = argmin_j |Phi_X[i, :k] C - Phi_Y[j, :k]|``
   (exact nearest neighbours, :func:`canon.matching.neighbors.nearest_neighbors`).

Map direction throughout: ``map_xy`` (n_x,) int64, x_i -> y_{map_xy[i]} (docs/conventions.md).

Each shape needs a Laplace–Beltrami basis: a mesh's from its cotangent Laplacian and Voronoi
mass matrix (libigl, :func:`data_tools.spectral.laplace_beltrami`), a point cloud's from the
``robust_laplacian`` point-cloud Laplacian (:func:`data_tools.spectral.cloud_basis`); a mesh
may be matched to a cloud. The bases and the ZoomOut loop live in :mod:`data_tools.spectral`,
shared with the intrinsic symmetry; this module checks the user's input and caches bases.

:func:`zoomout` is meant for full shapes: on a part the square (k, k) map forces the part's
spectrum onto the whole's, which it does not match. :func:`partial_zoomout` is ZoomOut for a
part X of a whole Y (Melzi et al. 2019, the partial variant: a rectangular (k_x, k_y) map
whose slope follows the area ratio): at each size k_y of the whole, the part's size is the
rank of Rodola et al. 2017 ("Partial functional correspondence"), ``k_x = #{eigenvalues of X
below the k_y-th of Y}`` (:func:`data_tools.spectral.partial_rank`), with both shapes scaled
by the whole's area (never each by its own, which would make k_x = k_y). The part is first
brought to the whole's units by the map's own scale (:func:`map_scale`) when the points are
given, as every entry point does, and that scale is far from 1 (:data:`SAME_UNITS_RATIO`), so
a scan in millimetres matched to a template in metres gets the rank of its kept fraction;
otherwise the two are taken to be in the same units, as a part cut from (a posed copy of) its
whole is, and the part keeps at most the whole's area.
``refine="auto"`` picks partial for a part (:func:`is_part`: a source mesh with an open
boundary that the target lacks) and ZoomOut otherwise.

The sizes that refine a map best depend on the map: a model may carry its own schedules,
chosen on its validation pairs, one per method (``zoomout_schedule`` / ``partial_schedule``
of a shipped model, ``python -m canon models --build ... --zoomout K0:K1:STEP --partial
K0:K1:STEP``; :func:`model_schedules`), which every entry point uses where the caller gives
none (``own`` below: method -> (k0, k1, step)).

Both keep a symmetric flip a flip: they fix local errors, not the global ambiguity the
symmetry losses address. Reports say when refinement was used ("map" in ``summary.json``).
"""
from __future__ import annotations

import numpy as np

from data_tools.spectral import (CLOUD_NEIGHBORS, SpectralBasis, cloud_basis, mesh_basis,
                                 partial_sizes, scale_basis, zoomout as _spectral_zoomout)

from ..checkpoint import SCHEDULE_KEYS
from ..geometry import PART_BOUNDARY, boundary_ratio  # noqa: F401  (re-exported)
from .neighbors import nearest_neighbors

__all__ = ["DEFAULT_SCHEDULE", "PARTIAL_SCHEDULE", "REFINES", "SpectralBasis", "spectral_basis",
           "parse_schedule", "zoomout", "partial_zoomout", "map_scale", "is_part", "refine_method",
           "default_schedule", "model_schedules", "describe_refine", "basis_size", "refine",
           "ZoomOutRefiner", "make_refiner"]

#: default schedule (k0, k1, step): k = 20, 30, ..., 100. ZoomOut's paper grows k one by
#: one; on FAUST_r val (56 pairs, an early FAUST_r model with lambda = gamma = 5) steps of
#: 10 and of 5 score the same (6.57 vs 6.59 mean, from 8.40 unrefined) and 10 costs half as
#: much.
DEFAULT_SCHEDULE = (20, 100, 10)
#: default schedule of :func:`partial_zoomout`, sizes of the whole (the part's follow its
#: spectrum). Chosen on SHREC'16 val (16 shapes carved from the training split, the shipped
#: shrec16_partial maps; mean of cuts and holes, from 20.8 unrefined): 15:100:5 16.4,
#: 20:100:5 17.8, 20:120:5 17.4, 20:100:10 18.4, 20:100:2 18.1, 10:100:5 19.0, 5:100:5
#: 23.5 (docs/matching.md)
PARTIAL_SCHEDULE = (15, 100, 5)
#: the ``refine`` choices of canon.match, ``canon match`` and ``canon.evaluate``
REFINES = ("none", "zoomout", "partial", "auto")
#: a part's area may exceed its whole's by this factor (a part cut from a posed copy of the
#: whole: SHREC'16's parts keep 12-93 % of the whole's area); beyond it, an error
PART_AREA_TOL = 1.05
#: a scale read off a map (:func:`map_scale`) within [1 / r, r] of 1 is taken for the same
#: units: the map's own errors move it that much (a poor map by 10-25 %), people's sizes
#: differ less, and units differ by more (2.54, 10, 1000)
SAME_UNITS_RATIO = 1.5


def spectral_basis(points: np.ndarray, faces: np.ndarray | None = None,
                   k: int = 100) -> SpectralBasis:
    """Laplace–Beltrami basis of a shape: points (n, 3), faces (m, 3) or None -> its first k
    eigenpairs. With faces: the mesh's cotangent basis; without (None or no rows): the point
    cloud's (:func:`data_tools.spectral.cloud_basis`).

    Raises ValueError for too few points (k + 2; a cloud also needs more than
    :data:`data_tools.spectral.CLOUD_NEIGHBORS`) or non-finite coordinates.
    """
    V = np.asarray(points, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or not np.isfinite(V).all():
        raise ValueError(f"points must be finite (n, 3), got shape {V.shape}")
    if faces is None or len(faces) == 0:
        if V.shape[0] < max(k + 2, CLOUD_NEIGHBORS + 1):
            raise ValueError(f"a {V.shape[0]}-point cloud has too few points for a "
                             f"{k}-function spectral basis (needs {max(k + 2, CLOUD_NEIGHBORS + 1)})")
        return cloud_basis(V, k)
    F = np.asarray(faces, dtype=np.int64)
    if V.shape[0] < k + 2:
        raise ValueError(f"a {V.shape[0]}-vertex mesh has too few vertices for a "
                         f"{k}-function spectral basis")
    return mesh_basis(V, F, k)


def _check_schedule(schedule) -> tuple[int, int, int]:
    """(k0, k1, step) as ints, or ValueError unless 1 <= k0 <= k1 and step >= 1."""
    k0, k1, step = (int(v) for v in schedule)
    if not (1 <= k0 <= k1 and step >= 1):
        raise ValueError(f"ZoomOut schedule {tuple(schedule)}: need 1 <= K0 <= K1 and STEP >= 1")
    return k0, k1, step


def parse_schedule(text: str) -> tuple[int, int, int]:
    """``"K0:K1:STEP"`` -> (k0, k1, step), checked: 1 <= k0 <= k1, step >= 1."""
    try:
        k0, k1, step = (int(t) for t in text.split(":"))
    except ValueError:
        raise ValueError(f"ZoomOut schedule {text!r}: expected K0:K1:STEP, e.g. 20:100:5") from None
    return _check_schedule((k0, k1, step))


def _checked_map(map_xy, basis_x: SpectralBasis, basis_y: SpectralBasis, k1: int) -> np.ndarray:
    """map_xy as (n_x,) int64, or ValueError: bases of fewer than k1 functions, a wrong
    shape or dtype, values outside [0, n_y)."""
    if min(basis_x.k, basis_y.k) < k1:
        raise ValueError(f"ZoomOut up to k = {k1} needs bases of at least {k1} functions, "
                         f"got {basis_x.k} and {basis_y.k}")
    m = np.asarray(map_xy)
    if m.shape != (basis_x.n,) or not np.issubdtype(m.dtype, np.integer):
        raise ValueError(f"map_xy must be ({basis_x.n},) integers, got {m.shape} {m.dtype}")
    if m.size and (m.min() < 0 or m.max() >= basis_y.n):
        raise ValueError(f"map_xy has values outside [0, {basis_y.n})")
    return m.astype(np.int64)


def _sizes(k0: int, k1: int, step: int) -> list[int]:
    return list(range(k0, k1, step)) + [k1]


def zoomout(map_xy, basis_x: SpectralBasis, basis_y: SpectralBasis,
            schedule: tuple[int, int, int] = DEFAULT_SCHEDULE) -> np.ndarray:
    """Refine a pointwise map X -> Y between two full shapes by spectral upsampling.

    map_xy: (n_x,) integer array, values in [0, n_y). basis_x, basis_y: the shapes'
    :class:`SpectralBasis`, each with at least ``schedule[1]`` functions. schedule:
    (k0, k1, step): sizes k0, k0 + step, ..., and k1 last. Returns the refined map_xy
    (n_x,) int64 (same direction: x_i -> y_{map_xy[i]}).
    """
    k0, k1, step = _check_schedule(schedule)
    m = _checked_map(map_xy, basis_x, basis_y, k1)
    return _spectral_zoomout(m, basis_x, basis_y, _sizes(k0, k1, step), nearest=nearest_neighbors)


def partial_zoomout(map_xy, basis_x: SpectralBasis, basis_y: SpectralBasis,
                    schedule: tuple[int, int, int] = PARTIAL_SCHEDULE,
                    scale_xy: float | None = None) -> np.ndarray:
    """Refine a pointwise map from a part X to its whole Y (partial ZoomOut, module docstring).

    map_xy: (n_x,) integer array, x_i -> y_{map_xy[i]}, values in [0, n_y). basis_x (the
    part's), basis_y (the whole's): :class:`SpectralBasis`, each with at least
    ``schedule[1]`` functions. schedule (k0, k1, step): the whole's sizes k_y = k0, k0 +
    step, ..., k1; the part's k_x follows from the two spectra, both scaled by the whole's
    area (:func:`data_tools.spectral.partial_sizes`). scale_xy: the factor that brings X's
    units to Y's (:func:`map_scale`); the part then keeps at most the whole's area. None: the
    two are in the same units. Returns the refined map_xy (n_x,) int64.

    Raises ValueError, with ``scale_xy`` None, for a "part" whose area exceeds the whole's
    by more than :data:`PART_AREA_TOL` (swap the shapes, or use :func:`zoomout` for two
    full shapes). With ``scale_xy``, a part larger than the whole in its units (a scale
    read off a poor map) is taken to keep the whole's area.
    """
    k0, k1, step = _check_schedule(schedule)
    m = _checked_map(map_xy, basis_x, basis_y, k1)
    ax, ay = basis_x.area, basis_y.area
    if not ax > 0 or not ay > 0:
        raise ValueError(f"partial ZoomOut needs positive areas, got part {ax:.4g}, whole {ay:.4g}")
    if scale_xy is None and ax > PART_AREA_TOL * ay:
        raise ValueError(f"the part (area {ax:.4g}) is larger than the whole (area {ay:.4g}): "
                         "partial ZoomOut maps a part X to its whole Y; swap the shapes, or "
                         "refine two full shapes with zoomout")
    s_xy = 1.0 if scale_xy is None else float(scale_xy)
    if not (np.isfinite(s_xy) and s_xy > 0):
        raise ValueError(f"scale_xy must be a positive number, got {scale_xy}")
    s_xy = min(s_xy, float(np.sqrt(ay / ax)))        # a part keeps at most the whole's area
    s = 1.0 / np.sqrt(ay)                  # both by the WHOLE's area: the rank stays right
    bx, by = scale_basis(basis_x, s * s_xy), scale_basis(basis_y, s)
    sizes = partial_sizes(bx.evals, by.evals, _sizes(k0, k1, step))
    return _spectral_zoomout(m, bx, by, sizes, nearest=nearest_neighbors)


def map_scale(points_x: np.ndarray, points_y: np.ndarray, map_xy, pairs: int = 4000,
              seed: int = 0) -> float:
    """The factor that brings X's units to Y's, read off a map: the median, over ``pairs``
    seeded random pairs (i, j) of X's points at least the median pair distance apart, of
    ``|y_map[i] - y_map[j]| / |x_i - x_j|``. points_x (n_x, 3), points_y (n_y, 3), map_xy
    (n_x,) int, x_i -> y_{map_xy[i]}. Far pairs make it robust to local errors and to pose
    (a body's far points stay far); the median, to a minority of wrong matches. ValueError
    when X spans no distance."""
    px = np.asarray(points_x, np.float64)
    py = np.asarray(points_y, np.float64)[np.asarray(map_xy, np.int64)]
    rng = np.random.default_rng(seed)
    i, j = rng.integers(len(px), size=(2, pairs))
    dx = np.linalg.norm(px[i] - px[j], axis=1)
    far = dx >= max(np.median(dx), 1e-300)
    if not (dx[far] > 0).any():
        raise ValueError("map_scale: the source points span no distance")
    far &= dx > 0
    return float(np.median(np.linalg.norm(py[i] - py[j], axis=1)[far] / dx[far]))


def is_part(points_x, faces_x, points_y, faces_y) -> bool:
    """Whether source X looks like a part of target Y, for ``refine="auto"``: both meshes and
    X's open boundary (:func:`boundary_ratio`) above :data:`PART_BOUNDARY` and over twice
    Y's. A point cloud has no boundary to read: False (say ``partial`` for a part cloud)."""
    bx, by = boundary_ratio(points_x, faces_x), boundary_ratio(points_y, faces_y)
    return bx is not None and by is not None and bx > PART_BOUNDARY and bx > 2.0 * by


def refine_method(how: str, points_x=None, faces_x=None, points_y=None, faces_y=None) -> str:
    """``"zoomout"`` or ``"partial"`` for a ``refine`` choice other than ``"none"``
    (:data:`REFINES`); ``"auto"``: partial where :func:`is_part`, else zoomout. ValueError
    for ``"partial"`` from a whole mesh to a part of it (:func:`is_part` of Y in X): the
    shapes are the wrong way round."""
    if how not in REFINES or how == "none":
        raise ValueError(f"refine must be one of {', '.join(REFINES[1:])} here, got {how!r}")
    if how == "auto":
        return "partial" if is_part(points_x, faces_x, points_y, faces_y) else "zoomout"
    if how == "partial" and points_x is not None and is_part(points_y, faces_y, points_x,
                                                             faces_x):
        raise ValueError("the target looks like a part of the source (an open boundary the "
                         "source lacks): partial ZoomOut maps a part X to its whole Y; swap "
                         "the shapes, or refine two full shapes with zoomout")
    return how


def default_schedule(method: str, own=None) -> tuple[int, int, int]:
    """The default (k0, k1, step) of ``"zoomout"`` or ``"partial"``: a model's own for that
    method where ``own`` (method -> schedule, :func:`model_schedules`) has one, else the
    library's, :data:`DEFAULT_SCHEDULE` / :data:`PARTIAL_SCHEDULE`."""
    if own and own.get(method) is not None:
        return _check_schedule(own[method])
    return PARTIAL_SCHEDULE if method == "partial" else DEFAULT_SCHEDULE


def model_schedules(model) -> dict[str, tuple[int, int, int]]:
    """A model's own ZoomOut schedules, chosen on its validation pairs and recorded in its
    checkpoint (:data:`SCHEDULE_KEYS`): method -> (k0, k1, step), only the methods it records
    (none: the library's defaults). ``model``: a loaded model (torch or NumPy) or None."""
    own = {}
    for method, key in SCHEDULE_KEYS.items():
        s = getattr(model, key, None)
        if s is not None:
            own[method] = _check_schedule(s)
    return own


def describe_refine(how: str, schedule=None, own=None) -> str:
    """One line naming a ``refine`` choice (not ``"none"``) and its sizes, for reports;
    ``schedule`` None: each method's default (:func:`default_schedule`)."""
    methods = ("zoomout", "partial") if how == "auto" else (refine_method(how),)
    parts = []
    for method in methods:
        k0, k1, step = schedule or default_schedule(method, own)
        name = "ZoomOut refinement" if method == "zoomout" else "partial ZoomOut refinement"
        note = ("" if method == "zoomout" else " of the whole, the part's size the number of "
                "its eigenvalues below the whole's k-th (both scaled by the whole's area)")
        parts.append(f"{name}, k = {k0}..{k1} step {step}{note}")
    head = ("auto: partial for a source mesh with an open boundary the target lacks, else "
            if how == "auto" else "")
    return (head + "; ".join(parts) + " (Laplace-Beltrami: cotangent on meshes, "
            "robust_laplacian on point clouds)")


def basis_size(how: str, schedule=None, own=None) -> int:
    """Functions each shape's basis needs for a ``refine`` choice: the largest k1."""
    methods = ("zoomout", "partial") if how == "auto" else (refine_method(how),)
    return max((schedule or default_schedule(m, own))[1] for m in methods)


def refine(map_xy, basis_x: SpectralBasis, basis_y: SpectralBasis, method: str,
           schedule=None, points=None, own=None) -> np.ndarray:
    """:func:`zoomout` or :func:`partial_zoomout` (``method``), ``schedule`` defaulting to
    the method's (:func:`default_schedule`, a model's ``own`` first); map_xy (n_x,) -> the
    refined (n_x,) int64, x_i -> y_{map_xy[i]}.
    points: ``(points_x (n_x, 3), points_y (n_y, 3))``, the points the bases were computed
    on: partial ZoomOut then brings the part to the whole's units by :func:`map_scale` where
    that is more than :data:`SAME_UNITS_RATIO` from 1 (else it takes them for the same), and
    lets no part exceed its whole's area."""
    schedule = tuple(schedule or default_schedule(method, own))
    if method != "partial":
        return zoomout(map_xy, basis_x, basis_y, schedule)
    scale = None if points is None else map_scale(points[0], points[1], map_xy)
    if scale is not None and 1 / SAME_UNITS_RATIO <= scale <= SAME_UNITS_RATIO:
        scale = 1.0                       # the same units (SAME_UNITS_RATIO)
    return partial_zoomout(map_xy, basis_x, basis_y, schedule, scale)


class ZoomOutRefiner:
    """Refinement with each shape's basis computed once: ``refiner(x, y, map_xy) -> map_xy``.

    x, y: :class:`data_tools.shape.Shape` (meshes, or point clouds with ``faces`` None: their
    basis is the point-cloud one); bases are cached by shape name, so an evaluation over all
    pairs of a split solves one eigenproblem per shape. how: ``"zoomout"`` (two full shapes),
    ``"partial"`` (x a part of y: :func:`partial_zoomout`) or ``"auto"`` (per pair,
    :func:`refine_method`); schedule: (k0, k1, step), None for each method's default
    (:func:`default_schedule`; ``own``: a model's own per method, :func:`model_schedules`).
    """

    def __init__(self, schedule: tuple[int, int, int] | None = DEFAULT_SCHEDULE,
                 how: str = "zoomout", own=None):
        refine_method(how)                                   # checks the choice
        self.how = how
        self.schedule = None if schedule is None else _check_schedule(schedule)
        self.own = {m: _check_schedule(v) for m, v in (own or {}).items()}
        self.k = basis_size(how, self.schedule, self.own)
        self._bases: dict[str, SpectralBasis] = {}

    def _schedule(self, method: str) -> tuple[int, int, int]:
        return self.schedule or default_schedule(method, self.own)

    def describe(self) -> str:
        return describe_refine(self.how, self.schedule, self.own)

    def basis(self, shape) -> SpectralBasis:
        if shape.name not in self._bases:
            try:
                self._bases[shape.name] = spectral_basis(shape.points, shape.faces, self.k)
            except ValueError as e:
                raise ValueError(f"shape {shape.name}: {e}") from e
        return self._bases[shape.name]

    def __call__(self, x, y, map_xy) -> np.ndarray:
        try:
            method = refine_method(self.how, x.points, x.faces, y.points, y.faces)
            return refine(map_xy, self.basis(x), self.basis(y), method, self._schedule(method),
                          points=(x.points, y.points))
        except ValueError as e:
            raise ValueError(f"{x.name} -> {y.name}: {e}") from e


def make_refiner(how: str, schedule=None, model=None) -> ZoomOutRefiner | None:
    """The refinement a command line asks for (``--refine HOW``, ``--zoomout K0:K1:STEP``),
    or None for ``"none"``: sizes ``schedule`` (text or a tuple) where given, else each
    method's default, ``model``'s own where it records one (:func:`model_schedules`)."""
    if how == "none":
        return None
    if isinstance(schedule, str):
        schedule = parse_schedule(schedule)
    return ZoomOutRefiner(schedule or None, how=how, own=model_schedules(model))
