"""``python -m canon.axiomatic``: the axiomatic functional-map baseline
(:mod:`canon.baselines.axiomatic`) over every pair of a split of a prepared dataset.

Writes ``OUT/fmap.npz`` and ``OUT/zoomout.npz`` (one map per pair, named ``SOURCE__TARGET``, the
format of ``canon.evaluate --save-maps``) and ``OUT/axiomatic.json`` (parameters, timings,
load); ``--score`` then runs ``python -m canon.evaluate --maps`` on both files."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from data_tools.cache import PreparedDataset, atomic_write_json

from ..baselines.axiomatic import AxiomaticMatcher, AxiomaticParams
from ..evaluation.evaluate import main as evaluate_main
from ..evaluation.protocol import save_maps, select_pairs
from ..matching.refine import parse_schedule


def build_parser() -> argparse.ArgumentParser:
    d = AxiomaticParams()
    p = argparse.ArgumentParser(
        prog="python -m canon.axiomatic",
        description="The axiomatic baseline (WKS/HKS descriptors, functional map with "
                    "Laplacian commutativity and the orientation term, ZoomOut) on the pairs "
                    "of a prepared dataset; writes maps in canon.evaluate's --maps format.")
    p.add_argument("--data", type=Path, required=True, help="prepared dataset folder")
    p.add_argument("--split", default="test")
    p.add_argument("--out", type=Path, required=True,
                   help="folder for fmap.npz, zoomout.npz and axiomatic.json")
    p.add_argument("--max-pairs", type=int, default=None,
                   help="an evenly spaced subset of the pairs (canon.evaluation.evaluate.select_pairs)")
    p.add_argument("--k", type=int, default=d.k, help="functional map size")
    p.add_argument("--k-basis", type=int, default=d.k_basis, help="eigenpairs per shape")
    p.add_argument("--descriptor", choices=("wks", "hks"), default=d.descriptor)
    p.add_argument("--n-descr", type=int, default=d.n_descr)
    p.add_argument("--descr-step", type=int, default=d.descr_step)
    p.add_argument("--k-descr", type=int, default=d.k_descr)
    p.add_argument("--w-descr", type=float, default=d.w_descr)
    p.add_argument("--w-lap", type=float, default=d.w_lap)
    p.add_argument("--w-orient", type=float, default=d.w_orient)
    p.add_argument("--w-dcomm", type=float, default=d.w_dcomm)
    p.add_argument("--zoomout", default="%d:%d:%d" % d.zoomout, metavar="K0:K1:STEP|none")
    p.add_argument("--score", action="store_true",
                   help="also run python -m canon.evaluate --maps on both files "
                        "(reports OUT/report_fmap, OUT/report_zoomout)")
    p.add_argument("--no-progress", action="store_true")
    return p


def _params_from_args(args) -> AxiomaticParams:
    zo = None if args.zoomout.lower() == "none" else parse_schedule(args.zoomout)
    return AxiomaticParams(k=args.k, k_basis=args.k_basis, descriptor=args.descriptor,
                           n_descr=args.n_descr, descr_step=args.descr_step,
                           k_descr=args.k_descr, w_descr=args.w_descr, w_lap=args.w_lap,
                           w_orient=args.w_orient, w_dcomm=args.w_dcomm, zoomout=zo)


def run(data, split: str, out, params: AxiomaticParams, max_pairs: int | None = None,
        progress: bool = True, command: str = "") -> dict:
    """Match every (selected) pair of a split; write ``out/fmap.npz``, ``out/zoomout.npz``
    (when params.zoomout) and ``out/axiomatic.json``; return the JSON record."""
    ds = data if isinstance(data, PreparedDataset) else PreparedDataset(data)
    pairs, selection = select_pairs(ds.pairs(split), max_pairs)
    if not pairs:
        raise ValueError(f"split {split!r} of {ds.root} has no pairs")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    matcher = AxiomaticMatcher(params)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    maps_f, maps_z, t_f, t_z = {}, {}, [], []
    for xn, yn in tqdm(pairs, desc=f"axiomatic {split}", unit="pair", disable=not progress,
                       dynamic_ncols=True):
        r = matcher.match(ds.shape(xn), ds.shape(yn))
        maps_f[(xn, yn)] = r["fmap"]
        t_f.append(r["seconds_fmap"])
        if r["zoomout"] is not None:
            maps_z[(xn, yn)] = r["zoomout"]
            t_z.append(r["seconds_zoomout"])
    wall = time.perf_counter() - t0
    files = {"fmap": str(save_maps(maps_f, out / "fmap.npz"))}
    if maps_z:
        files["zoomout"] = str(save_maps(maps_z, out / "zoomout.npz"))
    feats = matcher._features.values()
    t_shapes = float(sum(f.seconds for f in feats))
    rec = {
        "method": params.describe(),
        "params": asdict(params),
        "data": str(ds.root), "split": split, "pairs": selection, "n_pairs": len(pairs),
        "n_shapes": len(matcher._features),
        "faces_reversed_to_face_outward": sorted(f.name for f in feats if f.faces_flipped),
        "map_direction": "map_xy[i] = j: x_i -> y_j; C maps coefficients on Y to X",
        "files": files,
        "seconds": {
            "wall": wall,
            "per_shape_features_mean": t_shapes / max(len(matcher._features), 1),
            "per_pair_fmap_mean": float(np.mean(t_f)),
            "per_pair_zoomout_mean": float(np.mean(t_z)) if t_z else None,
            "per_pair_all_in": wall / len(pairs),
        },
        "loadavg_1_5_15": {"start": list(load0), "end": list(os.getloadavg())},
        "cpu_count": os.cpu_count(),
        "command": command,
    }
    atomic_write_json(out / "axiomatic.json", rec)
    return rec


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = _params_from_args(args)
        cmd = "python -m canon.axiomatic " + " ".join(
            sys.argv[1:] if argv is None else map(str, argv))
        rec = run(args.data, args.split, args.out, params, max_pairs=args.max_pairs,
                  progress=not args.no_progress, command=cmd)
    except (ValueError, FileNotFoundError, KeyError) as e:
        raise SystemExit(f"python -m canon.axiomatic: error: {e}") from e
    s = rec["seconds"]
    print(f"{rec['n_pairs']} pairs in {s['wall']:.1f} s ({s['per_pair_all_in']:.2f} s a pair "
          f"all in; features {s['per_shape_features_mean']:.2f} s a shape, fmap "
          f"{s['per_pair_fmap_mean']:.2f} s, ZoomOut {s['per_pair_zoomout_mean'] or 0:.2f} s "
          f"a pair; load {rec['loadavg_1_5_15']['start'][0]:.1f} -> "
          f"{rec['loadavg_1_5_15']['end'][0]:.1f})")
    print("maps: " + ", ".join(rec["files"].values()))
    if args.score:
        for kind, path in rec["files"].items():
            evaluate_main(["--maps", path, "--data", str(args.data), "--split", args.split,
                           "--out", str(args.out / f"report_{kind}")]
                          + (["--no-progress"] if args.no_progress else []))
    return 0


if __name__ == "__main__":
    sys.exit(main())
