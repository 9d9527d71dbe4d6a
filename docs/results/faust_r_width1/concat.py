"""Nearest neighbours in the concatenated embeddings of several models (docs/partial.md,
"Two test-time alignments"); not part of canon.

    python docs/results/faust_r_width1/concat.py DATA SPLIT CKPT [CKPT ...]

Each model's Φ (n, k) is divided by its RMS norm over the shape's points, so every model
weighs the same; the map X -> Y is the nearest neighbour in the joint (n, k * models) space.
"""
import sys

import numpy as np
import torch

from canon.api import embed, load_model
from canon.evaluate import evaluate


def main(data, split, checkpoints):
    torch.set_num_threads(1)
    models = [load_model(c) for c in checkpoints]

    def joint(points):
        phis = [embed(m, points) for m in models]
        return np.concatenate([p / np.sqrt((p ** 2).sum(1).mean()) for p in phis], 1)

    r = evaluate(data, split, embed_fn=joint, progress=False)
    print(f"{split} {' + '.join(checkpoints)}: mean {r.mean:.3f}, median {r.median:.3f}, "
          f"flips {r.flip_rate:.3f}")


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
