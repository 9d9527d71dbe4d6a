"""``python -m data_tools.prepare SOURCE --out DIR [...]``: build a prepared dataset.

Runs a source's :class:`~data_tools.sources.Plan`: builds every shape (in parallel with
``--jobs``), stores it atomically, writes the manifest, and with ``--geodesics exact|heat``
computes the all-pairs geodesic matrices of the evaluation splits. Rerunning skips every shape
whose stored input key matches and every geodesic matrix already finished; an interrupted run
resumes where it stopped. The format is documented in :mod:`data_tools.cache`.
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from tqdm import tqdm

from .cache import (FORMAT_VERSION, PreparedDataset, atomic_write_json, mesh_hash,
                    migrate_geodesic_record, stored_key, stored_mesh_hash, write_shape)
from .sources import SOURCES, load_source

GEODESIC_METHODS = ("exact", "heat", "graph", "none")


def build_parser() -> argparse.ArgumentParser:
    """The CLI: one sub-command per source, each with the common options and its own."""
    parser = argparse.ArgumentParser(
        prog="python -m data_tools.prepare",
        description="Prepare a dataset for canon: shapes, correspondences, symmetry maps, "
                    "geodesic matrices. Run `SOURCE --help` for a source's options.")
    sub = parser.add_subparsers(dest="source", required=True, metavar="SOURCE",
                                title="sources")
    for name in SOURCES:
        try:
            module = load_source(name)
        except ImportError as e:  # e.g. anny not installed: the other sources still work
            sub.add_parser(name, help=f"(unavailable: {e})")
            continue
        text = getattr(module, "HELPS", {}).get(name, module.HELP)
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument("--out", required=True, type=Path, help="the prepared folder to write")
        p.add_argument("--jobs", type=int, default=1, help="processes building shapes")
        p.add_argument("--geodesics", choices=GEODESIC_METHODS, default="none",
                       help="compute all-pairs geodesic matrices of the evaluation splits")
        p.add_argument("--geodesic-splits", default=None,
                       help="comma-separated splits that get geodesics (default: val,test)")
        p.add_argument("--no-progress", action="store_true", help="no progress bars")
        module.add_arguments(p)
    return parser


def _build(task):
    return task.name, task.build()


def _shape_entry(task, shape, digest) -> dict:
    return {"key": task.key, "hash": digest, "mesh": mesh_hash(shape.points, shape.faces),
            "n": shape.n, "s": int(len(shape.corr)),
            "class": task.cls, "split": task.split}


def prepare_shapes(plan, out: Path, jobs: int = 1, progress: bool = True) -> dict:
    """Build and store every shape of ``plan`` not already stored with the same input key.

    Returns the manifest's ``shapes`` dict {name: entry}, in plan order.
    """
    shapes_dir = out / "shapes"
    shapes_dir.mkdir(parents=True, exist_ok=True)
    old = {}
    mpath = out / "manifest.json"
    if mpath.is_file():
        try:
            old = PreparedDataset(out, verify=False).manifest.get("shapes", {})
        except Exception:
            old = {}
    entries, todo = {}, []
    for task in plan.tasks:
        prev = old.get(task.name)
        path = shapes_dir / f"{task.name}.npz"
        if prev and prev.get("key") == task.key and stored_key(path) == task.key:
            entry = dict(prev, split=task.split, **{"class": task.cls})
            if "mesh" not in entry:  # written before mesh hashes
                entry["mesh"] = stored_mesh_hash(path)
            entries[task.name] = entry
        else:
            todo.append(task)
    bar = tqdm(total=len(plan.tasks), initial=len(plan.tasks) - len(todo), unit="shape",
               desc="shapes", disable=not progress)
    by_name = {t.name: t for t in todo}

    def store(name, shape):
        task = by_name[name]
        digest = write_shape(shapes_dir / f"{name}.npz", shape, task.key)
        entries[name] = _shape_entry(task, shape, digest)
        bar.update()

    if jobs > 1 and len(todo) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: a forked child of a process whose torch / warp / OpenMP threads are
        # running can deadlock (anny's model is built in the parent for the preview)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            for name, shape in pool.map(_build, todo, chunksize=max(1, len(todo) // (8 * jobs))):
                store(name, shape)
    else:
        for task in todo:
            store(*_build(task))
    bar.close()
    return {t.name: entries[t.name] for t in plan.tasks}


def prepare_geodesics(out: Path, manifest: dict, method: str, splits, jobs: int,
                      progress: bool = True) -> dict:
    """Compute (or resume) the all-pairs geodesic matrix of every shape of ``splits``.

    Matrices go to ``out/geodesics/NAME.npy``; the manifest's ``geodesics`` entry records the
    method and, per shape, the mesh hash (:func:`~data_tools.cache.mesh_hash`) the matrix was
    computed for, and the solver's version. A matrix is recomputed when the method, its
    solver version or the mesh changed, not when only the symmetry, samples or split of the
    shape did.
    """
    import geodesics

    prev = manifest.get("geodesics") or {}
    # a solver whose rows changed (geodesics.SOLVERS[m].VERSION) invalidates its old matrices
    version = int(getattr(geodesics.SOLVERS[method], "VERSION", 1))
    same = prev.get("method") == method and int(prev.get("solver_version", 1)) == version
    done = dict(prev.get("shapes", {})) if same else {}
    names = [n for s in splits for n in manifest["splits"].get(s, [])]
    ds = PreparedDataset(out)
    gdir = out / "geodesics"
    gdir.mkdir(exist_ok=True)
    record = {"method": method, "solver_version": version, "splits": list(splits),
              "keyed_by": "mesh", "shapes": {}}
    for i, name in enumerate(names):
        digest = manifest["shapes"][name]["mesh"]
        path = gdir / f"{name}.npy"
        if done.get(name) == digest and path.is_file():
            record["shapes"][name] = digest
            continue
        shape = ds.shape(name)
        if shape.faces is None:
            raise ValueError(f"{name}: a point cloud; --geodesics needs meshes")
        if progress:
            tqdm.write(f"geodesics ({method}) {i + 1}/{len(names)}: {name} ({shape.n} vertices)")
        t0 = time.time()
        geodesics.distance_matrix(shape.points.astype("float64"), shape.faces, method=method,
                                  out=path, n_jobs=jobs, progress=progress)
        record["shapes"][name] = digest
        manifest["geodesics"] = dict(record, shapes={**done, **record["shapes"]})
        atomic_write_json(out / "manifest.json", manifest)  # a finished matrix is never redone
        if progress:
            tqdm.write(f"  {name}: {time.time() - t0:.1f} s")
    # matrices of other splits computed earlier with the same method stay valid
    kept = {n: h for n, h in done.items() if manifest["shapes"].get(n, {}).get("mesh") == h}
    record["shapes"] = {**kept, **record["shapes"]}
    record["splits"] = sorted(set(prev.get("splits", [])) | set(splits)) if done else list(splits)
    manifest["geodesics"] = record
    return record


def main(argv=None) -> int:
    """Entry point of ``python -m data_tools.prepare``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise SystemExit(f"error: cannot write to {out}: {e}")
    module = load_source(args.source)  # raises the ImportError of an unavailable source
    try:
        plan = module.plan(args)
    except ValueError as e:
        raise SystemExit(f"error: {e}")
    progress = not args.no_progress
    old_path = out / "manifest.json"
    old_geo = None
    if old_path.is_file():
        try:
            # before any shape file is rewritten: an older record names content hashes,
            # which are turned into mesh hashes from the shape files they were computed for
            old_geo = migrate_geodesic_record(out, PreparedDataset(out, verify=False).manifest)
        except Exception:
            old_geo = None
    shapes = prepare_shapes(plan, out, jobs=args.jobs, progress=progress)
    params = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
              if k not in ("out", "no_progress", "jobs")}
    command = "python -m data_tools.prepare " + " ".join(shlex.quote(a) for a in argv)
    manifest = {
        "format_version": FORMAT_VERSION,
        "source": args.source,
        "params": {**params, **plan.params},
        "command": command,
        "splits": plan.splits,
        "pairing": plan.pairing,
        "symmetry": plan.symmetry,
        "shapes": shapes,
    }
    if plan.frame:
        manifest["frame"] = dict(plan.frame)
    if old_geo:
        # matrices of meshes that changed are dropped from the record (and so recomputed)
        old_geo["shapes"] = {n: h for n, h in old_geo["shapes"].items()
                             if shapes.get(n, {}).get("mesh") == h}
        manifest["geodesics"] = old_geo
    atomic_write_json(old_path, manifest)
    if args.geodesics != "none":
        splits = (args.geodesic_splits.split(",") if args.geodesic_splits
                  else [s for s in plan.eval_splits if s in plan.splits])
        prepare_geodesics(out, manifest, args.geodesics, splits, args.jobs, progress)
        atomic_write_json(old_path, manifest)
    n_split = ", ".join(f"{k} {len(v)}" for k, v in plan.splits.items())
    print(f"prepared {len(shapes)} shapes ({n_split}) in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
