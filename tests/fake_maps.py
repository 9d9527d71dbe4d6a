"""Maps with a known share of faults, for the tests that score maps: the ground truth with
some of its vertices sent to random targets."""
import numpy as np

from data_tools.shape import ground_truth_map


def noisy_truth(share: float, seed: int = 0):
    """A ``map_fn(x, y) -> (x.n,)`` map X -> Y: the ground truth, with each vertex sent to a
    uniformly random vertex of Y with probability ``share``. One seeded generator serves
    every call, so a sequence of pairs gets the same maps in every run."""
    rng = np.random.default_rng(seed)

    def noisy(x, y):
        m = ground_truth_map(x, y).copy()
        hit = rng.random(x.n) < share
        m[hit] = rng.integers(0, y.n, hit.sum())
        return m

    return noisy
