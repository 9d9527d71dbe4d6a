"""How concentrated the maps are: for every val pair, how many source vertices land on each
target vertex, by nearest neighbours and by CSLS (k = 30).

    python docs/results/csls_val/hubness.py CKPT DATA      # DATA: a prepared FAUST_r folder

Prints, over the pairs of the val split: the mean of each pair's largest count, the share
of target vertices no source vertex reaches, and the share of source vertices that land on
a target vertex hit 5 times or more.
"""
import sys

import numpy as np

from canon.api import embed, load_model
from canon.neighbors import csls_neighbors, nearest_neighbors
from data_tools.cache import PreparedDataset


def concentration(map_xy, n_y):
    """(largest count, share of targets never hit, share of sources on targets hit >= 5)."""
    counts = np.bincount(map_xy, minlength=n_y)
    return counts.max(), (counts == 0).mean(), (counts[map_xy] >= 5).mean()


def main(ckpt, data):
    model, ds = load_model(ckpt), PreparedDataset(data)
    phi = {n: embed(model, ds.shape(n).points) for n in ds.names("val")}
    for name, search in (("nearest neighbour", nearest_neighbors), ("CSLS k = 30", csls_neighbors)):
        rows = [concentration(search(phi[x], phi[y]), len(phi[y])) for x, y in ds.pairs("val")]
        top, empty, crowded = np.mean(rows, axis=0)
        print(f"{ckpt} {name:>17s}: largest count {top:5.1f}, targets never hit {empty:.1%}, "
              f"sources on a target hit >= 5 times {crowded:.1%} ({len(rows)} val pairs)")


if __name__ == "__main__":
    main(*sys.argv[1:])
