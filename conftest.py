"""Shared small fixtures for ``tests/`` and ``benchmarks/``: deterministic and fast."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

#: the real benchmarks (FAUST_r, TOSCA_r, SHREC16_partial): $CANON_DATASETS, else
#: ../shared/datasets beside the repository (where CI lays them). Tests and benchmarks find a
#: dataset only through :func:`dataset_path` / :func:`require_dataset`.
DATASETS = Path(os.environ.get("CANON_DATASETS",
                               Path(__file__).resolve().parent.parent / "shared" / "datasets"))

#: every skip of a test whose real dataset is missing starts so; ``.ci/run`` allows these
#: skips and no other
DATASET_ABSENT = "dataset absent: "

#: the subfolder that marks each dataset as present
_MARKER = {"FAUST_r": "off", "TOSCA_r": "off", "SHREC16_partial": "null"}


def dataset_path(name: str) -> Path | None:
    """The folder of real dataset ``name`` (a key of ``_MARKER``), or None when it is absent."""
    root = DATASETS / name
    return root if (root / _MARKER.get(name, "")).is_dir() else None


def require_dataset(name: str) -> Path:
    """The folder of real dataset ``name``; skips the calling test (reason starting with
    :data:`DATASET_ABSENT`) when it is absent."""
    root = dataset_path(name)
    if root is None:
        pytest.skip(f"{DATASET_ABSENT}{name} not present at {DATASETS / name} "
                    "(set CANON_DATASETS)")
    return root


_dataset = require_dataset


# ----------------------------------------------------------------------------- skip log
# With CANON_SKIP_LOG=FILE, every skipped test (or module skipped at collection) is written
# to FILE as ``nodeid<TAB>reason`` lines; the file is created even when nothing skips.
# .ci/run reads it and fails on any skip whose reason is not a real dataset being absent.

def _skip_log_path():
    return os.environ.get("CANON_SKIP_LOG")


def pytest_sessionstart(session):
    path = _skip_log_path()
    if path:
        Path(path).write_text("")


def _log_skip(report) -> None:
    path = _skip_log_path()
    if not path or not report.skipped:
        return
    if hasattr(report, "wasxfail"):
        reason = "xfail: " + str(report.wasxfail)
    elif isinstance(report.longrepr, tuple):
        reason = str(report.longrepr[2])
    else:
        reason = str(report.longrepr)
    reason = reason.removeprefix("Skipped: ").replace("\n", " ").replace("\t", " ")
    with open(path, "a", encoding="utf-8") as f:
        f.write(f"{report.nodeid}\t{reason}\n")


def pytest_runtest_logreport(report):
    _log_skip(report)


def pytest_collectreport(report):
    _log_skip(report)


@pytest.fixture(scope="session")
def faust_r_root():
    """Raw FAUST_r folder; the test is skipped when it is absent."""
    return _dataset("FAUST_r")


@pytest.fixture(scope="session")
def tosca_r_root():
    """Raw TOSCA_r folder; the test is skipped when it is absent."""
    return _dataset("TOSCA_r")


@pytest.fixture(scope="session")
def shrec16_root():
    """Raw SHREC16_partial folder; the test is skipped when it is absent."""
    return _dataset("SHREC16_partial")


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


# ----------------------------------------------------------------------------- stand-ins
# Folders laid out exactly like FAUST_r and TOSCA_r (``../shared/datasets/README.md``), made
# of tiny toy bodies, so the readers and the split rules run where the real data are absent.

#: TOSCA_r's classes and their shape counts (76 shapes)
TOSCA_CLASSES = {"cat": 11, "centaur": 6, "david": 7, "dog": 9, "horse": 8, "michael": 20,
                 "victoria": 12, "wolf": 3}


class StandIn:
    """A generated vts folder and its truth.

    ``root``: the folder (``off/NAME.off``, ``corres/NAME.vts``, ``corres/NAME.sym.vts``,
    sample files). For each shape: ``order[name]`` (n,) the rest-body vertex of each stored
    vertex; ``samples[cls]`` (s,) the rest vertex of each reference sample of a class;
    ``rest_sym`` (n,) the rest body's exact mirror symmetry.
    """

    def __init__(self, root, order, samples, cls, rest_sym):
        self.root, self.order, self.samples, self.cls = root, order, samples, cls
        self.rest_sym = rest_sym

    def inverse(self, name):
        """(n,) stored vertex of each rest vertex, for shape ``name``."""
        o = self.order[name]
        inv = np.empty_like(o)
        inv[o] = np.arange(o.size)
        return inv

    def true_map(self, x, y):
        """(n_x,) the true vertex map X -> Y (same rest vertex)."""
        return self.inverse(y)[self.order[x]]

    def true_sym(self, name):
        """(n,) the true self-symmetry of shape ``name`` in its stored order."""
        return self.inverse(name)[self.rest_sym[self.order[name]]]


def write_standin(root, names, classes=None, subdivisions=2, seed=0) -> StandIn:
    """Write a FAUST_r / TOSCA_r-like folder at ``root``.

    names: shape names (each a toy body bent and twisted its own way, vertices in an order of
    its own). classes: ``{name: class}`` for TOSCA_r's layout (one ``CLASS_sampleID.vts`` per
    class, each class its own number of samples), or None for FAUST_r's (one
    ``sampleID.vts``). Samples are a symmetric-closed subset of the rest vertices (about 90%),
    so ``ref_map`` extends them to the other vertices by nearest sample. All index files are
    1-based, as published.
    """
    from data_tools.io import write_mesh, write_vts
    from data_tools.sources.toy import build_shape, rest_body, vertex_order

    root = Path(root)
    (root / "off").mkdir(parents=True)
    (root / "corres").mkdir()
    V, _, rest_sym = rest_body(subdivisions)
    n = len(V)
    rng = np.random.default_rng(seed)
    cls_of = {nm: (classes or {}).get(nm, "") for nm in names}
    samples = {}
    for k, c in enumerate(sorted(set(cls_of.values()))):
        pairs = np.flatnonzero(rest_sym > np.arange(n))           # one vertex of each pair
        keep = rng.permutation(pairs)[: int(0.9 * pairs.size) - k]  # own count per class
        s = np.concatenate([keep, rest_sym[keep], np.flatnonzero(rest_sym == np.arange(n))])
        samples[c] = rng.permutation(s)                           # samples in any order
        # the template vertex of each sample (here: the rest body's)
        write_vts(root / "corres" / (f"{c}_sampleID.vts" if c else "sampleID.vts"), samples[c])
    order = {}
    for index, name in enumerate(names):
        shape = build_shape(index, seed, subdivisions, "any")     # corr: rest vertex -> stored
        order[name] = vertex_order(index, seed, n)
        write_mesh(root / "off" / f"{name}.off", shape.points.astype(np.float64), shape.faces)
        s = samples[cls_of[name]]
        write_vts(root / "corres" / f"{name}.vts", shape.corr[s])
        write_vts(root / "corres" / f"{name}.sym.vts", shape.corr[rest_sym[s]])
    return StandIn(root, order, samples, cls_of, rest_sym)


@pytest.fixture(scope="session")
def faust_r_standin(tmp_path_factory):
    """A FAUST_r stand-in: off/tr_reg_000.off .. tr_reg_099.off (162-vertex toy bodies),
    corres/*.vts, *.sym.vts and sampleID.vts; a :class:`StandIn`."""
    root = tmp_path_factory.mktemp("standin") / "FAUST_r"
    out = write_standin(root, [f"tr_reg_{i:03d}" for i in range(100)])
    (root / "test_pairs.txt").write_text(
        "".join(f"tr_reg_{i:03d} tr_reg_{j:03d}\n" for i in range(80, 100)
                for j in range(80, 100) if i != j))
    return out


@pytest.fixture(scope="session")
def tosca_r_standin(tmp_path_factory):
    """A TOSCA_r stand-in: 76 shapes named CLASS0, CLASS1, ... in TOSCA_r's 8 classes and
    counts, one CLASS_sampleID.vts per class (class sample counts differ); a
    :class:`StandIn`."""
    root = tmp_path_factory.mktemp("standin") / "TOSCA_r"
    classes = {f"{c}{i}": c for c, k in TOSCA_CLASSES.items() for i in range(k)}
    return write_standin(root, sorted(classes), classes)


#: the FAUST_r test shapes of :func:`faust_r_few`: 6 ordered pairs, each a row of every
#: FAUST_r report's pairs.csv
FAUST_R_FEW = ("tr_reg_080", "tr_reg_081", "tr_reg_082")


@pytest.fixture(scope="session")
def faust_r_few(tmp_path_factory):
    """A prepared folder of real FAUST_r made by ``prepare faust_r`` as the reports' was
    (``--given-method sparse --geodesics heat``), with the shapes :data:`FAUST_R_FEW` as its
    test split (and one train shape); ~20 s. Skipped when FAUST_r is absent."""
    import json

    from data_tools.prepare import main

    root = require_dataset("FAUST_r")
    tmp = tmp_path_factory.mktemp("faust_r_few")
    split = tmp / "split.json"
    split.write_text(json.dumps({"train": ["tr_reg_000"], "val": [], "test": list(FAUST_R_FEW)}))
    out = tmp / "data"
    main(["faust_r", "--root", str(root), "--out", str(out), "--given-method", "sparse",
          "--geodesics", "heat", "--split-file", str(split), "--no-progress", "--jobs", "1"])
    return out
