"""Make a model trained in one unit system accept shapes in any units.

A model trained with ``normalize: center`` sees its training shapes in their own units
(FAUST_r's meshes are normalised per shape, RMS radius 0.277 ± 0.012), so the same body in
metres (1.6-1.8x larger) or scaled by any factor is off its training distribution. Since its
training shapes all have about the same size, feeding it every input rescaled to that size
is what it was trained on: :func:`unit_free` writes a copy of the checkpoint whose config
says ``normalize: unit`` with ``unit_radius`` = the mean RMS radius (of a voxel thinning,
:func:`canon.training.data.normalization`) of the training split's shapes. The weights are unchanged;
only the input normalisation is: the scale, and the centre (the mean of the voxel thinning
instead of the mean of the vertices: the same on uniformly sampled meshes such as FAUST_r's,
and steadier on unevenly sampled ones).

    python -m canon.units --model checkpoints/faust_r_full.pt --data DIR --out OUT.pt
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from data_tools.cache import PreparedDataset

from ..checkpoint import CheckpointError
from ..geometry import normalization
from .api import read_checkpoint, save_checkpoint


def training_radius(ds: PreparedDataset, split: str = "train") -> tuple[float, float, int]:
    """(mean, std, count) of the RMS radius (voxel thinning) of the shapes of ``split``."""
    names = ds.names(split)
    if not names:
        raise ValueError(f"{ds.root}: split {split!r} is empty")
    r = np.array([normalization(ds.shape(n).points, "unit")[1] for n in names])
    return float(r.mean()), float(r.std()), len(names)


def unit_free(model_path, data, out_path, split: str = "train") -> float:
    """Write ``out_path``: checkpoint ``model_path`` with ``normalize: unit`` and
    ``unit_radius`` measured on ``data``'s ``split`` (which must be what the model was trained
    on). Returns the radius. Refuses a model that is not ``normalize: center``."""
    ckpt = read_checkpoint(model_path)
    cfg = ckpt["config_obj"]
    if cfg.normalize != "center":
        raise ValueError(f"{model_path}: normalize is {cfg.normalize!r}; only a 'center' model "
                         "has units to remove")
    mean, _, _ = training_radius(PreparedDataset(data), split)
    for key in ("config_obj", "format", "version"):
        ckpt.pop(key, None)
    ckpt["config"] = {**ckpt["config"], "normalize": "unit", "unit_radius": mean}
    ckpt["units_from"] = {"checkpoint": str(model_path), "data": str(data), "split": split,
                          "unit_radius": mean}
    save_checkpoint(out_path, ckpt)
    return mean


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m canon.units", description=__doc__.split("\n")[0])
    p.add_argument("--model", required=True, help="a checkpoint trained with normalize: center")
    p.add_argument("--data", required=True, help="the prepared dataset it was trained on")
    p.add_argument("--split", default="train")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    try:
        ds = PreparedDataset(args.data)
        mean, std, n = training_radius(ds, args.split)
        unit_free(args.model, args.data, args.out, args.split)
    except (ValueError, CheckpointError, FileNotFoundError) as e:
        print(f"python -m canon.units: error: {e}", file=sys.stderr)
        return 2
    print(f"{args.out}: normalize unit, unit_radius {mean:.4f} (RMS radius of {n} {args.split} "
          f"shapes: {mean:.4f} ± {std:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
