"""``python -m canon match``: shapes from files in, a correspondence and pictures out.

::

    python -m canon match SOURCE TARGET --out DIR [--model NAME|PATH] [--refine zoomout|partial|auto]
                          [--up x|y|z] [--rescale] [--html match.html] [--no-picture]
                          [--backend auto|numpy|torch]
    python -m canon match --pairs LIST.txt [--root DIR] --out DIR      # "SOURCE TARGET" lines
    python -m canon match FOLDER --out DIR                             # all ordered pairs
    python -m canon match FOLDER_A FOLDER_B --out DIR                  # A x B

Inputs: any mesh (OFF, PLY, OBJ) or point cloud (PLY without faces, XYZ/TXT/PTS) that
:mod:`data_tools.io` reads. The map is nearest neighbours in the model's embedding space
(:func:`canon.matching.api.embed` + the exact search of :func:`canon.matching.neighbors.nearest_neighbors`,
by :func:`canon.matching.neighbors.nearest_neighbors_numpy` for small runs so that numba is not imported), X -> Y
(docs/conventions.md), optionally refined by ZoomOut, or for a source that is a part of the target by
partial ZoomOut (meshes: cotangent Laplacian; point clouds: :func:`data_tools.spectral.cloud_basis`;
:mod:`canon.matching.refine`). Written per pair: ``map.txt``
(one 0-based target vertex index per source vertex, line i = vertex i), ``map.npy`` (int64),
``match.png`` (the target coloured by its coordinates, the source by the colours pulled back
through the map) and, with ``--html``, a self-contained rotatable 3D page.

Runtime (``--backend``, or ``$CANON_BACKEND``; :func:`choose_backend`): a nearest-neighbour run
of up to :data:`NUMPY_MAX_SHAPES` shapes embeds them with :mod:`canon.nets.numpy_forward` (the
checkpoint read and the networks run in NumPy; torch, ~5 s of CPU to import on 2 cores, is never
imported), equal to torch's embedding to float32 rounding; ZoomOut runs, larger batches,
checkpoints the torch-free reader cannot rebuild, and processes with torch loaded use torch. The
Marin et al. 2020 baseline (:mod:`canon.baselines.marin`, whose maps need both shapes) runs on
torch (``--backend numpy`` refuses it), its map X -> Y :func:`canon.baselines.marin.match`'s.

What is done to the inputs before embedding (and undone on the map):

- vertices no face uses are dropped (they would enter the PointNet max-pool and change every
  embedding); the map is given back on the original indices: a dropped source vertex gets
  the map of its nearest kept vertex, and target indices are only ever kept vertices;
- ``--up AXIS``: the inputs' up axis, turned onto the model's (``config.up_axis``, y for every
  shipped model) by a proper 90-degree rotation, never a mirror;
- ``--rescale``: for models with ``normalize: center`` (which keep the units they were
  trained in), each shape is scaled so that its size (RMS radius of a voxel thinning,
  :func:`canon.training.data.normalization`) matches the training shapes'; without it a size more
  than 1.5x off is reported. Models with ``normalize: unit`` need neither.

Very large inputs: the embedding runs in chunks of :data:`canon.matching.api.EMBED_CHUNK` points with
the exact max-pool (:func:`canon.matching.api.embed_chunked`), the nearest-neighbour search keeps tens
of MiB of scratch: memory stays O(n) (about 1.3 KB a point), time grows as n_x * n_y. Nothing is
subsampled for the map; pictures draw at most :data:`PICTURE_MAX` points. See docs/matching.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

if "numpy" not in sys.modules:
    # OpenBLAS's idle threads spin for 2^28 cycles by default; on the shared 2-core machine the
    # spinning thread starves its partner, and the NumPy forward (canon.nets.numpy_forward) took
    # 1.0-1.1 s a FAUST_r shape instead of 0.3-0.4 s (load 6). Only takes effect before
    # NumPy's first import (python -m canon match); a user's own setting wins.
    os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", "4")

import numpy as np  # noqa: E402  (after the OpenBLAS setting)
from tqdm.auto import tqdm  # noqa: E402

from data_tools.io import ShapeFileError

from .. import checkpoint, config, models
from ..checkpoint import CheckpointError
from ..command import run_command
from ..matching.inputs import AXES, Input, MatchError, lift_map, prepare_input, up_axis_warning
from ..geometry import normalization
from ..matching.neighbors import (CSLS_K, SEARCHES, csls_neighbors, nearest_neighbors,
                                  nearest_neighbors_numpy)
from ..matching.refine import REFINES
from ..nets import numpy_forward
from ..nets.intrinsic_frame import UNSURE_RESIDUAL
from .match_files import unique_names as _unique_names
from .match_files import (collect_pairs, write_map, write_output as _write_output,
                          write_pairs_list, write_shape_records, write_views)

#: a run's nearest-neighbour searches use NumPy up to this many distances in all (n_x * n_y
#: summed over pairs; ~8 FAUST_r pairs), numba's faster kernel beyond (it costs an import)
NUMPY_NN_WORK = 200_000_000
#: ``--backend`` / ``$CANON_BACKEND``: which runtime embeds the shapes (see :class:`Matcher`)
BACKENDS = ("auto", "numpy", "torch")
#: ``auto`` embeds with NumPy (no torch import) for runs of at most this many distinct shapes
NUMPY_MAX_SHAPES = 16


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


def choose_backend(backend: str | None, *, refine: str = "none", n_shapes: int | None = None,
                   adapt: bool = False) -> str:
    """``"numpy"`` or ``"torch"``: the runtime that embeds the shapes of a run.

    ``backend``: ``"numpy"`` / ``"torch"`` force it; ``"auto"`` or None (then
    ``$CANON_BACKEND``, default ``auto``) gives torch when the run refines with ZoomOut (its
    maps stay exactly those of ``canon.match(..., refine="zoomout")``; the eigenproblems
    dominate such a run anyway) or adapts the network to each pair (``adapt``), when torch is imported already (nothing left to save), or
    for more than :data:`NUMPY_MAX_SHAPES` distinct shapes (where torch's forward, a little
    faster, pays for its import); NumPy (:mod:`canon.nets.numpy_forward`, no torch import)
    otherwise."""
    backend = _requested_backend(backend)
    if backend != "auto":
        return backend
    if refine != "none" or adapt or "torch" in sys.modules:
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
                 search: str = "nn", intrinsic_frame: bool = True, adapt=None):
        self.model_spec = model_spec
        self.model_path = checkpoint.resolve_model(model_spec)
        forced = _requested_backend(backend) == "numpy"
        self.backend = choose_backend(backend, refine=refine, n_shapes=n_shapes,
                                      adapt=adapt is not None)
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
            from ..matching.api import load_model  # torch: only on the torch backend

            self.model = load_model(self.model_path)
        if not intrinsic_frame:         # --no-intrinsic-frame: the inputs as they are
            self.model.intrinsic_frame = None
        self.adapt = self._check_adapt(adapt, search)     # test-time adaptation, or None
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
        if refine not in REFINES:
            raise MatchError(f"--refine must be one of {', '.join(REFINES)}, got {refine!r}")
        self.refine = refine
        if search not in SEARCHES:
            raise MatchError(f"--search must be one of {', '.join(SEARCHES)}, got {search!r}")
        if search != "nn" and self.pairwise:
            raise MatchError(f"--search {search}: {self.model_path} is a Marin et al. 2020 "
                             "baseline, whose maps canon.baselines.marin.match makes")
        #: how a map is read from the two embeddings (canon.matching.neighbors.search)
        self.search = search
        self.schedule = None            # (k0, k1, step) of the refinement; None: the method's
        self.own = {}                   # the model's own sizes per method (model_schedules)
        self._k = 0                     # functions in each shape's basis
        if refine != "none" or schedule is not None:
            # scipy: only for ZoomOut
            from ..matching.refine import _check_schedule, basis_size, model_schedules

            self.schedule = None if schedule is None else _check_schedule(schedule)
            self.own = model_schedules(self.model)
            self._k = basis_size("zoomout" if refine == "none" else refine, self.schedule,
                                 self.own)
        self.methods: dict[tuple, str] = {}     # (source, target) -> "zoomout" / "partial"
        self.shapes: dict[Path, Input] = {}
        self.times = {"read": 0.0, "embed": 0.0, "match": 0.0, "refine": 0.0, "adapt": 0.0}
        self._nn_work = 0
        self._towards: dict[tuple, np.ndarray] = {}     # scale_from "target": X's Φ per Y

    def _reference_radius(self):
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

    def _check_adapt(self, adapt, search: str):
        """``adapt`` (a canon.matching.adapt.AdaptConfig of each pair, or None) once the
        backend, the model and the search allow it."""
        if adapt is not None and self.backend == "numpy":
            raise MatchError("--adapt fine-tunes the network on each pair: it needs torch "
                             "(--backend torch or auto)")
        if adapt is not None and getattr(self.model, "backbone", None) != "diffusionnet":
            raise MatchError(f"--adapt: {self.model_spec} is not a DiffusionNet model")
        if adapt is not None and search != "nn":
            raise MatchError("--adapt reads maps by nearest neighbours (--search nn)")
        return adapt

    @property
    def is_diffusionnet(self) -> bool:
        """Whether the model runs the DiffusionNet backbone (on the shape's operators)."""
        if self.backend == "numpy":
            return bool(getattr(self.model, "is_diffusionnet", False))
        return getattr(self.model, "backbone", "pointnet") == "diffusionnet"

    @property
    def intrinsic_input(self) -> bool:
        """A DiffusionNet on WKS / HKS input, read from a mesh's or a cloud's own Laplacian."""
        return self.is_diffusionnet and self.model.config.dn_inputs in config.INTRINSIC_DN_INPUTS

    def embed(self, points: np.ndarray, scale: float | None = None, faces=None) -> np.ndarray:
        """Φ (n, k) float32 of points (n, 3) in the model's frame, by the chosen backend (in
        chunks of :data:`canon.nets.numpy_forward.EMBED_CHUNK` / :data:`canon.matching.api.EMBED_CHUNK`
        points, the max-pool exact); ``scale`` as in :func:`canon.matching.api.embed`; ``faces``
        (m, 3) for the DiffusionNet backbone's operators (None: a point cloud)."""
        if self.backend == "numpy":
            return self.model.embed(points, scale=scale, faces=faces)
        # torch: only on the torch backend
        from ..matching.api import embed, embed_chunked, is_diffusionnet

        if is_diffusionnet(self.model):
            return embed(self.model, points, scale, faces)
        return embed_chunked(self.model, points, scale=scale, faces=faces)

    def _phi_towards(self, x: Input, y: Input) -> np.ndarray:
        """X's embedding for matching X -> Y: ``x.phi``, or for a model with ``scale_from:
        target`` X divided by Y's RMS radius (:func:`canon.matching.api.embed_pair`), per target."""
        if getattr(self.model.config, "scale_from", "self") != "target":
            return x.phi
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
            if s.Fk is None and self.intrinsic_input:
                print(f"warning: {path}: a point cloud; this DiffusionNet model's WKS input "
                      "maps clouds far worse than meshes (its card): give the mesh, or use "
                      "faust_r_dn_xyz or a PointNet model",
                      file=sys.stderr)
            if not self.pairwise and self.adapt is None:   # those embed inside match()
                t = time.perf_counter()
                s.phi = self.embed(s.P, faces=s.Fk)
                self.times["embed"] += time.perf_counter() - t
            self._check_frame(s)
            self.shapes[key] = s
        return self.shapes[key]

    def _check_frame(self, s: Input) -> None:
        """Record what the model's intrinsic 3D frame did to ``s`` (``s.record["frame"]``, a
        note) and warn on stderr when it is unsure; for a model with no 3D frame and no
        intrinsic backbone, warn when the shape's longest axis is far from the model's up
        axis (:func:`canon.matching.inputs.up_axis_warning`)."""
        frame = getattr(self.model, "intrinsic_frame", None)
        est = None if frame is None else frame.estimate(s.P, s.Fk)   # memoised per shape
        if est is not None:
            s.record["frame"] = est.record()
            s.notes.append(f"3D frame left out: {est.skipped}" if est.skipped else
                           f"turned {est.angle_deg:.0f} degrees into the model's frame "
                           f"(nearest reference {est.reference})")
        if est is not None and not est.skipped:
            if est.unsure:
                print(f"warning: {s.path}: unlike the model's reference bodies (frame "
                      f"residual {est.residual:.2f} > {UNSURE_RESIDUAL}): its 3D frame, and "
                      "so the map, may be wrong; check it (--html), or use a DiffusionNet "
                      "model (faust_r_dn)", file=sys.stderr)
        elif not self.is_diffusionnet and not self.pairwise:     # no frame, or a part
            why = up_axis_warning(s.P, self.model_up)
            if why:
                print(f"warning: {s.path}: {why}", file=sys.stderr)

    def _basis(self, s: Input):
        if s.basis is None:       # a mesh's cotangent basis, or a point cloud's (no faces)
            from ..matching.refine import spectral_basis  # scipy: only for ZoomOut

            try:
                s.basis = spectral_basis(s.V[s.keep].astype(np.float32), s.Fk, self._k)
            except ValueError as e:
                raise MatchError(f"{s.path}: {e}") from None
        return s.basis

    def _nearest(self, A, B) -> np.ndarray:
        """Nearest neighbours, the same map either way: NumPy while this run's searches
        total at most :data:`NUMPY_NN_WORK` distance entries, numba's kernel after that
        (its import and cache load, ~1.5-4 s, then pay off) or if numba is loaded already."""
        self._nn_work += A.shape[0] * B.shape[0]
        if self._nn_work > NUMPY_NN_WORK or "numba" in sys.modules:
            return nearest_neighbors(A, B)
        return nearest_neighbors_numpy(A, B)

    def _search(self, A, B) -> np.ndarray:
        """map (n,) int64 from the rows of A to those of B by :attr:`search`: nearest
        neighbours (:meth:`_nearest`), or CSLS (:func:`canon.matching.neighbors.csls_neighbors`,
        whose inner search is :meth:`_nearest`)."""
        if self.search == "csls":
            return csls_neighbors(A, B, nearest=self._nearest)
        return self._nearest(A, B)

    def match(self, x: Input, y: Input) -> np.ndarray:
        """map_xy (n_x,) int64 over X's original vertices, into Y's (kept) vertices."""
        t = time.perf_counter()
        if self.pairwise:
            # the Marin baseline: C_est is solved from both shapes' bases and descriptors, and
            # canon.baselines.marin.match embeds X and Y anew for every pair (the per-shape cache of
            # the embedding does not apply; its time counts as "match")
            from ..baselines.marin import match as marin_match  # torch: the Marin baseline

            m = marin_match(x.P, y.P, self.model)
        elif self.adapt is not None:
            from ..matching.adapt import adapted_map  # torch: the adaptation

            m = adapted_map(self.model, x.P, y.P, x.Fk, y.Fk, self.adapt)
            self.times["adapt"] += time.perf_counter() - t
            t = time.perf_counter()
        else:
            m = self._search(self._phi_towards(x, y), y.phi)
        self.times["match"] += time.perf_counter() - t
        if self.refine != "none":
            t = time.perf_counter()
            from ..matching.refine import refine, refine_method  # scipy: only for ZoomOut

            try:
                method = refine_method(self.refine, x.V[x.keep], x.Fk, y.V[y.keep], y.Fk)
                self.methods[x.path, y.path] = method
                m = refine(m, self._basis(x), self._basis(y), method, self.schedule,
                           own=self.own,
                           points=(x.V[x.keep], y.V[y.keep]))
            except ValueError as e:
                raise MatchError(f"{x.path} -> {y.path}: {e}") from None
            self.times["refine"] += time.perf_counter() - t
        t = time.perf_counter()
        out = lift_map(m, x, y)
        self.times["match"] += time.perf_counter() - t
        return out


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
    ap.add_argument("--refine", choices=REFINES, default="none",
                    help="zoomout: ZoomOut refinement of two full shapes; partial: partial "
                         "ZoomOut, the source a part of the target in the same units; auto: "
                         "partial where the source mesh has an open boundary the target lacks, "
                         "else zoomout (a mesh's cotangent Laplace-Beltrami basis, a point "
                         "cloud's robust_laplacian one)")
    ap.add_argument("--schedule", help="refinement K0:K1:STEP (default: the model's own for the "
                                       "method where it records one, else 20:100:10 for two "
                                       "full shapes, 15:100:5 for a part)")
    ap.add_argument("--adapt", type=int, default=0, metavar="STEPS",
                    help="test-time adaptation: fine-tune a copy of a DiffusionNet model for "
                         "STEPS steps on each pair's unlabelled functional-map losses, then "
                         "match (canon.matching.adapt; docs/matching.md; default 0, off)")
    ap.add_argument("--search", choices=SEARCHES, default="nn",
                    help="how the map is read from the embeddings: nn, nearest neighbours "
                         "(default, the paper's); csls, nearest neighbours with hubs "
                         "penalised (canon.matching.neighbors.csls_neighbors; full shapes; "
                         "docs/matching.md)")
    ap.add_argument("--up", choices=tuple(AXES), default=None,
                    help="the inputs' up axis (default: the model's, y); rotated onto the model's")
    ap.add_argument("--no-intrinsic-frame", action="store_true",
                    help="embed the inputs as they are (given --up), without the model's 3D "
                         "frame: faster, for shapes known to be in the model's frame")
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
    schedule = _parse_schedule(args.schedule)
    t = time.perf_counter()
    matcher = _load_matcher(args, schedule, len({p.resolve() for pair in pairs for p in pair}))
    t_model = time.perf_counter() - t
    out = Path(args.out)
    single = len(pairs) == 1
    picture = single if args.picture is None else args.picture
    names = _unique_names(sorted({p for pair in pairs for p in pair}))
    up = AXES[matcher.up]
    _print_method(args, matcher)
    progress = pairs
    if not single:                      # one pair: no bar, and no tqdm import
        progress = tqdm(pairs, desc="match", unit="pair", file=sys.stderr)
    rows, t_pic = [], 0.0
    for src, tgt in progress:
        row, dt = _match_pair(args, matcher, src, tgt, names, out, single, picture, up)
        rows.append(row)
        t_pic += dt
    if not single:
        for s in matcher.shapes.values():
            if s.notes:
                print(f"{s.path}: {'; '.join(s.notes)}")
        write_pairs_list(out / "pairs.csv", rows)
        once = "embedded per pair" if matcher.pairwise else "each embedded once"
        print(f"{len(pairs)} pairs of {len(matcher.shapes)} shapes ({once}); "
              f"maps in {out}/SOURCE__TARGET/, list in {out / 'pairs.csv'}")
    written_shapes = write_shape_records(out, matcher.shapes.values())
    if single:
        print(f"what was done to each shape: {written_shapes}")
    tm = matcher.times
    total = time.perf_counter() - t0
    print(f"time: model {t_model:.2f} s, read {tm['read']:.2f} s, embed {tm['embed']:.2f} s, "
          f"match {tm['match']:.2f} s" + (f", adapt {tm['adapt']:.2f} s" if args.adapt else "")
          + (f", refine {tm['refine']:.2f} s" if args.refine != "none" else "")
          + (f", pictures {t_pic:.2f} s" if picture or args.html else "") + f"; total {total:.2f} s")
    return {"pairs": rows, "backend": matcher.backend,
            "times": {**tm, "model": t_model, "pictures": t_pic, "total": total}}


def _parse_schedule(text: str | None):
    """``--schedule`` parsed (:func:`canon.matching.refine.parse_schedule`), None if not
    given; a bad one raises MatchError."""
    if not text:
        return None
    from ..matching.refine import parse_schedule  # scipy: only for ZoomOut

    try:
        return parse_schedule(text)
    except ValueError as e:
        raise MatchError(str(e)) from None


def _adapt_config(args):
    """The AdaptConfig of ``--adapt STEPS`` (None without it)."""
    if not args.adapt:
        return None
    from ..matching.adapt import AdaptConfig  # torch: only to adapt

    try:
        return AdaptConfig(steps=args.adapt)
    except ValueError as e:
        raise MatchError(f"--adapt: {e}") from None


def _load_matcher(args, schedule, n_shapes: int) -> "Matcher":
    """The :class:`Matcher` the command line asks for; a checkpoint that cannot be read
    raises MatchError."""
    try:
        return Matcher(args.model, up=args.up, rescale=args.rescale, refine=args.refine,
                       schedule=schedule, backend=args.backend, n_shapes=n_shapes,
                       search=args.search, intrinsic_frame=not args.no_intrinsic_frame,
                       adapt=_adapt_config(args))
    except CheckpointError as e:
        raise MatchError(str(e)) from None


def _print_method(args, matcher: "Matcher") -> None:
    """The matcher's notes (stderr), then the model and how a map is made (stdout)."""
    for note in matcher.notes:
        print(f"note: {note}", file=sys.stderr)
    print(f"model: {matcher.describe()}")
    if matcher.adapt is not None:
        from ..matching.adapt import describe_adapt  # torch: only to adapt

        how = describe_adapt(matcher.adapt)
    else:
        how = (matcher.model.describe() if matcher.pairwise else
               "nearest neighbours in embedding space" + (
                   f", hubs penalised (CSLS, k = {CSLS_K})" if args.search == "csls" else ""))
    if args.refine != "none":
        from ..matching.refine import describe_refine  # scipy: only for ZoomOut

        print(f"map: {how} + {describe_refine(args.refine, matcher.schedule, matcher.own)}")
    else:
        print(f"map: {how}")


def _match_pair(args, matcher: "Matcher", src: Path, tgt: Path, names: dict, out: Path,
                single: bool, picture: bool, up: str) -> tuple[dict, float]:
    """Matches src -> tgt (map_xy (n_src,) int64: source vertex i -> target vertex
    map_xy[i]) and writes its files (map, picture, page) into ``out`` (one pair) or
    ``out/SOURCE__TARGET``. Returns (its row of pairs.csv, seconds spent on pictures)."""
    x, y = matcher.shape(src, names[src]), matcher.shape(tgt, names[tgt])
    map_xy = matcher.match(x, y)
    folder = out if single else out / f"{x.name}__{y.name}"
    written = write_map(folder, map_xy)
    t = time.perf_counter()
    caption = (f"{Path(matcher.model_spec).stem}" + (", CSLS" if args.search == "csls" else "")
               + {"zoomout": " + ZoomOut", "partial": " + partial ZoomOut"}.get(
                   matcher.methods.get((x.path, y.path)), ""))
    written += write_views(folder, x, y, map_xy, caption, up, picture, args.html)
    dt = time.perf_counter() - t
    row = {"source": str(src), "target": str(tgt), "n_source": x.n, "n_target": y.n,
           "out": str(folder)}
    if single:
        print(f"source: {x.describe()}")
        print(f"target: {y.describe()}")
        print("wrote " + ", ".join(str(p) for p in written))
    return row, dt


def main(argv=None) -> int:
    return run_command(build_parser(), lambda args: run(args) and 0, argv,
                       (MatchError, ShapeFileError))


if __name__ == "__main__":
    sys.exit(main())
