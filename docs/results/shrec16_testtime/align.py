"""Two test-time alignments tried on the partial model (docs/partial.md); not part of canon.

    python docs/results/shrec16_testtime/align.py CKPT DATA SPLIT METHOD ITERS TRIM

METHOD
  rigid      turn X about its up axis by the 2-D Procrustes fit of X's points onto the
             null points its current map names, then re-embed X and match again
  embedding  fit an orthogonal C (k, k) with Phi_X C ~ Phi_N[map] (orthogonal Procrustes in
             the embedding), then match Phi_X C to Phi_N by nearest neighbours
ITERS rounds of (fit, re-match), each fit on the TRIM fraction of the vertices whose
current residual is smallest (ITERS 0: the plain nearest-neighbour map). Maps go X -> N;
the score is the contest's measure (canon.partial_eval) and is printed as JSON. A dataset
of full shapes (pairing other than "target", e.g. FAUST_r) is scored with canon.evaluate.
"""
import json
import sys

import numpy as np
import torch

from canon.api import embed, load_model, target_scale
from canon.neighbors import nearest_neighbors
from canon.evaluate import evaluate
from canon.partial_eval import evaluate_partial
from data_tools.cache import PreparedDataset


def turn_fit(P, Q, up):
    """Rotation (3, 3) about axis ``up`` minimising sum |R (P - p̄) - (Q - q̄)|^2; P, Q (n, 3)."""
    a, b = [i for i in range(3) if i != up]
    A, B = P - P.mean(0), Q - Q.mean(0)
    t = np.arctan2((A[:, a] * B[:, b] - A[:, b] * B[:, a]).sum(),
                   (A[:, a] * B[:, a] + A[:, b] * B[:, b]).sum())
    R = np.eye(3)
    R[a, a] = R[b, b] = np.cos(t)
    R[b, a], R[a, b] = np.sin(t), -np.sin(t)
    return R


def orthogonal_fit(A, B):
    """Orthogonal C (k, k) minimising |A C - B|_F; A, B (n, k)."""
    U, _, Vt = np.linalg.svd(A.T @ B)
    return U @ Vt


def main(ck, data, split, method, iters, trim):
    torch.set_num_threads(1)
    model = load_model(ck)
    up = model.config.up_axis
    targets = {}

    def map_fn(x, y):
        if y.name not in targets:   # Phi_N and the scale X is embedded at, once per target
            targets[y.name] = (embed(model, y.points).astype(np.float64),
                               target_scale(model, y.points))
        py, s = targets[y.name]
        P = x.points.astype(np.float64)
        px = embed(model, P, s).astype(np.float64)
        m = nearest_neighbors(px, py)
        for _ in range(iters):
            if method == "rigid":
                Q, c = y.points[m].astype(np.float64), P.mean(0)
                r = np.linalg.norm((P - c) - (Q - Q.mean(0)), axis=1)
                keep = r <= np.quantile(r, trim)
                R = turn_fit(P[keep], Q[keep], up)
                P = (P - c) @ R.T + c
                px = embed(model, P, s).astype(np.float64)
                m = nearest_neighbors(px, py)
            else:
                r = np.linalg.norm(px - py[m], axis=1)
                keep = r <= np.quantile(r, trim)
                C = orthogonal_fit(px[keep], py[m[keep]])
                m = nearest_neighbors(px @ C, py)
        return m

    head = {"checkpoint": ck, "split": split, "method": method, "iters": iters, "trim": trim}
    if PreparedDataset(data).manifest.get("pairing") != "target":
        r = evaluate(data, split, map_fn=map_fn, progress=False)
        print(json.dumps({**head, "mean": round(r.mean, 3), "flip_rate": round(r.flip_rate, 3)}))
        return
    s = evaluate_partial(data, split, map_fn=map_fn, progress=False).summary()
    out = {k: {"mean": round(v["mean"], 2), "flipped": v["n_flipped"]}
           for k, v in s["by_kind"].items()}
    print(json.dumps({**head, **out}))

if __name__ == "__main__":
    a = sys.argv[1:]
    if len(a) != 6 or a[3] not in ("rigid", "embedding"):
        sys.exit(__doc__)
    main(a[0], a[1], a[2], a[3], int(a[4]), float(a[5]))
