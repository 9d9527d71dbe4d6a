"""Shared small fixtures for ``tests/`` and ``benchmarks/``: deterministic and fast."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

#: the real benchmarks (FAUST_r, TOSCA_r), beside the repository unless CANON_DATASETS says
DATASETS = Path(os.environ.get("CANON_DATASETS",
                               Path(__file__).resolve().parent.parent / "shared" / "datasets"))


def _dataset(name: str) -> Path:
    root = DATASETS / name
    if not (root / "off").is_dir():
        pytest.skip(f"{name} not present at {root} (set CANON_DATASETS)")
    return root


@pytest.fixture(scope="session")
def faust_r_root():
    """Raw FAUST_r folder; the test is skipped when it is absent."""
    return _dataset("FAUST_r")


@pytest.fixture(scope="session")
def tosca_r_root():
    """Raw TOSCA_r folder; the test is skipped when it is absent."""
    return _dataset("TOSCA_r")


@pytest.fixture(scope="session")
def icosphere():
    """Unit icosphere, 2 subdivisions: V (162, 3) float64, F (320, 3) int64."""
    from data_tools.sources.toy import icosphere as make

    return make(2)


@pytest.fixture(scope="session")
def square():
    """The unit square as two triangles: V (4, 3) float64, F (2, 3) int64."""
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int64)
    return V, F


@pytest.fixture(scope="session")
def shape_pair():
    """Two toy bodies (642 vertices each) of one mesh in different vertex orders, exact
    symmetry; the ground-truth map ``ground_truth_map(x, y)`` is a permutation that is not
    the identity (nor its own inverse), so a map read the wrong way round scores badly."""
    from data_tools.sources.toy import build_shape

    return build_shape(0, 0, 3, "test"), build_shape(1, 0, 3, "test")


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """Path of a small prepared dataset made by the real pipeline (``prepare toy``).

    Splits train 12 / val 3 / test 3; 642-vertex shapes of one mesh, each in a vertex order
    of its own (ground truth not the identity); exact ``sym``; graph geodesics for val and
    test.
    """
    from data_tools.prepare import main

    out = tmp_path_factory.mktemp("tiny_dataset")
    main(["toy", "--out", str(out), "--geodesics", "graph", "--no-progress"])
    return out
