"""Fill the per-shape operator cache of a prepared folder, for ``tests/test_faults.py``.

    python tests/fault_run.py SPEC fault_operators DATA K

``main([DATA, K])`` computes or loads the operators (eigenbasis k = ``K``) of every shape of
the prepared folder ``DATA`` through :class:`data_tools.operators.OperatorCache`, in manifest
order, as a training run of the diffusionnet backbone does before its first step, and prints
``N computed, M reused``.
"""
import sys

from data_tools.cache import PreparedDataset
from data_tools.operators import OperatorCache


def main(argv) -> int:
    data, k = argv[0], int(argv[1])
    with PreparedDataset(data) as ds:
        cache = OperatorCache(ds.root, k)
        for name in ds.manifest["shapes"]:
            s = ds.shape(name)
            cache.get(name, s.points, s.faces)
    print(f"{cache.computed} computed, {cache.reused} reused")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
