"""Test-time turn views: each shape embedded as the mean of its embeddings turned by a few
small angles about the model's up axis (after the frame network and the input
normalisation), then matched by nearest neighbours. Measured on FAUST_r val, not in canon.

    python docs/results/faust_r_width1/turn_views.py CKPT DATA SPLIT ANGLES [ANGLES ...]

ANGLES: comma-separated degrees, e.g. ``0`` (the plain embedding) or ``-4,4`` (two views).
Prints the mean geodesic error (x100 / sqrt(area)) and the flip rate of each set.
"""
import sys
import time

import numpy as np
import torch

from canon.api import load_model, model_points
from canon.evaluate import evaluate
from canon.geometry import turn


def turn_view_embedder(model, angles):
    """embed_fn(points (n, 3)) -> (n, k): the mean over ``angles`` of the network's output on
    the model's input cloud turned about its centroid by each angle."""
    up = model.config.up_axis

    @torch.no_grad()
    def embed_fn(points):
        p = model_points(model, points)
        views = [turn(p, np.deg2rad(a), up, center=p.mean(0)) for a in angles]
        return np.mean([model(torch.from_numpy(v)[None])[0].float().numpy() for v in views], 0)

    return embed_fn


def main(argv):
    ckpt, data, split, *specs = argv
    model = load_model(ckpt)
    for spec in specs:
        angles = [float(a) for a in spec.split(",")]
        t = time.perf_counter()
        r = evaluate(data, split, turn_view_embedder(model, angles), progress=False)
        mean = np.mean(np.concatenate(r.pair_errors))
        flips = np.mean([p.flipped for p in r.results])
        print(f"{ckpt} {split} angles {spec:>10s}: mean {mean:.3f}, flips {flips:.1%} "
              f"({len(r.results)} pairs, {time.perf_counter() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
