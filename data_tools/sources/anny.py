"""Synthetic humans from ``anny`` (Apache-2.0 parametric body model): canon's embedded default.

``python -m data_tools.prepare anny --out DIR --count N --seed S``

- **Bodies**: every phenotype parameter of anny (gender, age, muscle, weight, height,
  proportions) drawn uniformly in [0, 1] (``--fix NAME=VALUE`` pins one).
- **Poses**: the major joints (spine, neck, clavicles, shoulders, elbows, wrists, hips,
  knees, ankles) rotated by a random axis-angle within a per-joint bound, left and right
  independently, so the pose breaks left-right symmetry. Fingers, toes and face stay at rest.
  A sample whose self-intersection (anny's collision module) exceeds ``--max-intersect`` of
  the faces is redrawn (up to 8 tries; the last try is kept and counted in the manifest).
- **Topology**: anny's ``anny-noeyes-notongue`` mesh (13348 vertices, one connected
  component: the eyeballs and tongue of the default 13718-vertex mesh are separate components
  that would make geodesics infinite). Training shapes keep it; validation and test shapes are
  each remeshed independently (isotropic remeshing to about ``--remesh-vertices``) with the
  correspondence transferred by closest point, so no test connectivity is seen in training.
- **Frame**: metres, y up, facing +z, x left-right (as FAUST): anny's (x, y, z) -> (x, z, -y).
- **Reference sampling**: every template vertex. Template-topology shapes have
  ``corr = ref_map = arange`` (exact identity correspondence); a remeshed shape has
  ``corr[i]`` = its vertex nearest to posed template vertex i and ``ref_map[v]`` = the template
  vertex nearest to v.
- **Symmetry** (method "template-reflection"): the rest template reflected through its sagittal
  plane x = 0 and matched vertex to vertex; an exact involution on anny, the same permutation
  for every posed shape; carried to remeshed shapes through ``ref_map`` and ``corr``.

Every shape is seeded from ``(seed, index)``, so the set is the same whatever ``--jobs``.
anny's model data is cached under ``--cache-dir`` (default ``~/.cache/canon/anny``).
"""
from __future__ import annotations

import os
from functools import lru_cache, partial
from pathlib import Path

import numpy as np

from ..cache import input_key
from ..shape import Shape, mesh_area
from . import Plan, ShapeTask

HELP = "synthetic humans from the anny body model (no download; the embedded default)"
TOPOLOGY = "anny-noeyes-notongue"
PHENOTYPES = ("gender", "age", "muscle", "weight", "height", "proportions")

#: joint -> largest rotation angle (degrees) of a random pose; both sides independently
JOINT_LIMITS = {
    "spine01": 15, "spine02": 15, "spine03": 15, "spine04": 10, "spine05": 10,
    "neck01": 20, "neck02": 15, "head": 20,
    "clavicle.L": 10, "clavicle.R": 10,
    "upperarm01.L": 60, "upperarm01.R": 60,
    "lowerarm01.L": 60, "lowerarm01.R": 60,
    "wrist.L": 30, "wrist.R": 30,
    "upperleg01.L": 40, "upperleg01.R": 40,
    "lowerleg01.L": 45, "lowerleg01.R": 45,
    "foot.L": 20, "foot.R": 20,
}
#: anny (x right-left, y back-front, z up) -> canon's frame (x, y up, z front)
TO_CANON = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def add_arguments(parser) -> None:
    """Options of the anny source."""
    parser.add_argument("--count", type=int, default=200, help="training shapes")
    parser.add_argument("--val-count", type=int, default=8, help="validation shapes")
    parser.add_argument("--test-count", type=int, default=8, help="test shapes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pose-scale", type=float, default=1.0,
                        help="multiplier on every joint limit (0: rest pose)")
    parser.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                        help=f"pin a phenotype ({', '.join(PHENOTYPES)}) to a value in [0, 1]")
    parser.add_argument("--max-intersect", type=float, default=0.002,
                        help="largest fraction of self-intersecting faces accepted")
    parser.add_argument("--remesh-vertices", type=int, default=5000,
                        help="about this many vertices for remeshed val/test shapes")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help="anny's model cache (default ~/.cache/canon/anny)")
    parser.add_argument("--preview", type=Path, default=None, metavar="PNG",
                        help="write a contact sheet of 16 training samples")


def _parse_fix(items) -> dict:
    fixed = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--fix {item!r}: expected NAME=VALUE")
        if name not in PHENOTYPES:
            raise ValueError(f"--fix {item!r}: unknown phenotype {name!r}; phenotypes are "
                             f"{', '.join(PHENOTYPES)}")
        v = float(value)
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"--fix {item!r}: value must be in [0, 1]")
        fixed[name] = v
    return fixed


# ----------------------------------------------------------------------------- the model

def _quiet_warp() -> None:
    os.environ.setdefault("WARP_LOG_LEVEL", "warning")
    import warp

    warp.config.quiet = True  # no "CUDA not available" banner on CPU machines


@lru_cache(maxsize=2)
def body_model(cache_dir: str):
    """anny's model (built once per process; its data cached in ``cache_dir``)."""
    _quiet_warp()
    import anny
    import anny.paths

    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    anny.paths.set_anny_cache_path(cache_dir)
    model = anny.Anny(topology=TOPOLOGY)
    missing = [j for j in JOINT_LIMITS if j not in model.bone_labels]
    if missing:
        raise RuntimeError(f"anny {anny.__version__}: joints {missing} not in its rig")
    return model


@lru_cache(maxsize=2)
def template(cache_dir: str):
    """Rest template in canon's frame: V (n, 3) float64, F (m, 3) int64, sym (n,) int64, and
    the largest reflection mismatch (metres)."""
    from scipy.spatial import cKDTree

    model = body_model(cache_dir)
    V = model.template_vertices.detach().cpu().numpy().astype(np.float64) @ TO_CANON.T
    F = model.faces.detach().cpu().numpy().astype(np.int64)
    W = V * [-1.0, 1.0, 1.0]
    dist, sym = cKDTree(V).query(W)
    sym = sym.astype(np.int64)
    if not np.array_equal(sym[sym], np.arange(len(V))):
        raise RuntimeError("anny's template is not mirror-symmetric: no exact involution")
    return V, F, sym, float(dist.max())


@lru_cache(maxsize=2)
def _collisions(cache_dir: str):
    from anny.utils.collision import SelfInterpenetrationModule

    return SelfInterpenetrationModule(body_model(cache_dir))


def _random_pose(rng, model, pose_scale: float):
    import torch
    from scipy.spatial.transform import Rotation

    pose = {}
    for joint, limit in JOINT_LIMITS.items():
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.deg2rad(limit * pose_scale) * rng.uniform(0, 1)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(axis * angle).as_matrix()
        pose[joint] = torch.from_numpy(T[None])
    return pose


def posed_body(index: int, seed: int, pose_scale: float, fixed: dict, max_intersect: float,
               cache_dir: str):
    """Shape ``index``: vertices (n, 3) float64 in canon's frame, the phenotype, the
    self-intersecting fraction of faces and the number of tries."""
    import torch

    model = body_model(cache_dir)
    rng = np.random.default_rng([seed, index])
    pheno = {k: fixed.get(k, float(rng.uniform())) for k in PHENOTYPES}
    coeffs = torch.tensor([[pheno[k] for k in model.phenotype_labels]], dtype=torch.float64)
    with torch.no_grad():
        for attempt in range(1, 9):
            pose = _random_pose(rng, model, pose_scale)
            out = model(pose_parameters=pose, phenotype_kwargs=coeffs)
            V = out["vertices"][0].detach().cpu().numpy().astype(np.float64)
            hit = _collisions(cache_dir).detect_self_intersections(out["vertices"][0])
            frac = float((hit >= 0).float().mean())
            if frac <= max_intersect:
                break
    V = V @ TO_CANON.T
    V -= [V[:, 0].mean(), V[:, 1].min(), V[:, 2].mean()]  # feet on y = 0, centred in x, z
    return V, pheno, frac, attempt


def build_shape(index: int, name: str, split: str, seed: int, pose_scale: float,
                fixed: tuple, max_intersect: float, remesh_vertices: int,
                cache_dir: str) -> Shape:
    """One synthetic human; remeshed (and its correspondence transferred) unless ``train``."""
    from scipy.spatial import cKDTree

    from ..remesh import isotropic_remesh

    Vt, F, sym_t, _ = template(cache_dir)
    V, pheno, frac, tries = posed_body(index, seed, pose_scale, dict(fixed), max_intersect,
                                       cache_dir)
    n = len(V)
    meta = {"phenotype": pheno, "intersecting_faces": frac, "tries": tries}
    if split == "train":
        ids = np.arange(n, dtype=np.int64)
        return Shape(name=name, points=V.astype(np.float32), faces=F, corr=ids, ref_map=ids,
                     sym=sym_t, area=mesh_area(V, F), cls="", meta=meta)
    R, G = isotropic_remesh(V, F, remesh_vertices)
    corr = cKDTree(R).query(V)[1].astype(np.int64)      # template vertex i -> remeshed vertex
    ref_map = cKDTree(V).query(R)[1].astype(np.int64)   # remeshed vertex -> template vertex
    sym = corr[sym_t[ref_map]]
    return Shape(name=name, points=R.astype(np.float32), faces=G, corr=corr, ref_map=ref_map,
                 sym=sym, area=mesh_area(R, G), cls="", meta=meta)


def default_cache_dir() -> Path:
    """``~/.cache/canon/anny`` (or ``$CANON_CACHE/anny``)."""
    root = os.environ.get("CANON_CACHE", str(Path.home() / ".cache" / "canon"))
    return Path(root) / "anny"


def plan(args) -> Plan:
    """Plan the anny source: ``count`` train, ``val_count`` val and ``test_count`` test shapes."""
    if args.count <= 0:
        raise ValueError(f"--count must be positive, got {args.count}")
    if args.val_count < 0 or args.test_count < 0:
        raise ValueError("--val-count and --test-count must be >= 0")
    if args.remesh_vertices < 100:
        raise ValueError(f"--remesh-vertices {args.remesh_vertices}: too few (>= 100)")
    fixed = _parse_fix(args.fix)
    cache_dir = str(Path(args.cache_dir or default_cache_dir()).expanduser().resolve())
    _, _, _, mismatch = template(cache_dir)
    import anny

    params = {"anny_version": anny.__version__, "topology": TOPOLOGY, "count": args.count,
              "val_count": args.val_count, "test_count": args.test_count, "seed": args.seed,
              "pose_scale": args.pose_scale, "fixed": fixed, "joint_limits_deg": JOINT_LIMITS,
              "max_intersect": args.max_intersect, "remesh_vertices": args.remesh_vertices,
              "units": "metres", "frame": "y up, facing +z, x left-right"}
    tasks, splits, index = [], {}, 0
    for split, count in (("train", args.count), ("val", args.val_count),
                         ("test", args.test_count)):
        splits[split] = []
        for _ in range(count):
            name = f"anny_{index:05d}"
            key = input_key("anny", index, split, {k: v for k, v in params.items()})
            tasks.append(ShapeTask(name=name, split=split, key=key, build=partial(
                build_shape, index, name, split, args.seed, args.pose_scale,
                tuple(sorted(fixed.items())), args.max_intersect, args.remesh_vertices,
                cache_dir)))
            splits[split].append(name)
            index += 1
    if args.preview is not None:
        from ..preview import contact_sheet

        contact_sheet([t.build() for t in tasks[:16]], args.preview,
                      title=f"anny synthetic humans (seed {args.seed})")
    return Plan(tasks=tasks, splits=splits, pairing="all", params=params,
                symmetry={"method": "template-reflection", "plane": "x = 0 of the rest template",
                          "max_mismatch_m": mismatch,
                          "remeshed": "sym = corr[sym_template[ref_map]]"},
                eval_splits=("val", "test"))
