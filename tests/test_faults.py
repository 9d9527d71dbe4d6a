"""Every long job killed with SIGKILL at a seeded random point, then rerun (or resumed).

Each job runs as a subprocess through ``tests/fault_run.py``, which kills it at the K-th call
of a named function (K drawn from a generator seeded by ``CANON_FAULT_SEED``, default 0, and
the fault's name; run with other seeds to try other points). The rerun must finish, redo
only what was unfinished (counted by wrapping the function that does the work) and give the
same manifest, matrices, checkpoints and outputs as an uninterrupted run, bit for bit (one
thread each). Also: corrupt cache files are rebuilt, and two writers are refused.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from data_tools.cache import (FolderBusy, PreparedDataset, load_or_build, read_entry,
                              register_reader, write_entry, writer_lock)

RUNNER = Path(__file__).with_name("fault_run.py")
SEED = int(os.environ.get("CANON_FAULT_SEED", "0"))
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
       "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
#: a small toy set: 6 shapes of 162 vertices, exact geodesics for val and test (4 matrices)
TOY = ["toy", "--out", "D", "--count", "2", "--val-count", "2", "--test-count", "2",
       "--subdivisions", "2", "--no-progress"]
GEO = ["--geodesics", "exact", "--jobs", "1"]


def fault_point(name: str, n: int) -> int:
    """The seeded random call (1..n) at which fault ``name`` strikes."""
    return int(np.random.default_rng([SEED, zlib.crc32(name.encode())]).integers(1, n + 1))


def run(cwd: Path, module: str, args, kill: dict | None = None, count=()) -> tuple:
    """Run ``module.main(args)`` in ``cwd`` (a subprocess); returns (process, counts).
    With ``kill`` it must die of SIGKILL, otherwise succeed."""
    cwd.mkdir(parents=True, exist_ok=True)
    spec = {"kill": kill, "count": [{"target": t, "match": m} for t, m in count],
            "counts_file": str(cwd / "counts.json")}
    p = subprocess.run([sys.executable, str(RUNNER), json.dumps(spec), module, *args], cwd=cwd,
                       env=ENV, capture_output=True, text=True, timeout=300)
    if kill:
        assert p.returncode == -signal.SIGKILL, (kill, p.returncode, p.stderr[-3000:])
        return p, {}
    assert p.returncode == 0, p.stderr[-3000:]
    return p, json.loads((cwd / "counts.json").read_text())


def label(target: str, match=None) -> str:
    """The key of a count in ``run``'s counts."""
    return f"{target}|{match or ''}"


def kill_spec(target: str, when: str, match, call: int) -> dict:
    return {"target": target, "when": when, "match": match, "call": call}


def leftovers(folder: Path) -> list[str]:
    """Temporary files (hidden, or an unfinished progress file) under ``folder``."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                  if p.is_file() and (p.name.startswith(".") and p.name != ".lock"
                                      or p.name.endswith(".tmp")))


def inodes(folder: Path, pattern: str) -> dict:
    """{name: inode} of the files under their final names (not hidden temporaries)."""
    return {p.name: p.stat().st_ino for p in folder.glob(pattern) if not p.name.startswith(".")}


# ----------------------------------------------------------------------------- prepare: shapes

@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted prepare (shapes and exact geodesics) and how often each fault target
    ran in it."""
    root = tmp_path_factory.mktemp("reference")
    targets = [("data_tools.prepare:_build", None), ("os:replace", "shapes"),
               ("os:replace", "manifest.json"), ("geodesics.matrix:_chunk", None),
               ("os:replace", "progress.json"), ("os:remove", "progress.json")]
    _, counts = run(root, "data_tools.prepare", TOY + GEO, count=targets)
    return root / "D", counts


@pytest.fixture(scope="module")
def reference_shapes(tmp_path_factory):
    """An uninterrupted prepare of the shapes alone."""
    root = tmp_path_factory.mktemp("reference_shapes")
    run(root, "data_tools.prepare", TOY)
    return root / "D"


SHAPE_FAULTS = {  # name: (target, when, match); rerun builds n - stored
    "building a shape": ("data_tools.prepare:_build", "before", None),
    "writing a shape file": ("os:replace", "before", "shapes"),
    "just after a shape file": ("os:replace", "after", "shapes"),
    "writing the manifest": ("os:replace", "before", "manifest.json"),
}


@pytest.mark.parametrize("fault", SHAPE_FAULTS)
def test_killed_prepare_rebuilds_only_missing_shapes(fault, reference, reference_shapes,
                                                     tmp_path):
    _, ref_counts = reference
    target, when, match = SHAPE_FAULTS[fault]
    n_shapes = ref_counts[label("data_tools.prepare:_build")]
    calls = ref_counts[label(target, match)]
    if match == "manifest.json":
        calls = 1                       # the shapes' manifest, before any geodesics
    k = fault_point(fault, calls)
    run(tmp_path, "data_tools.prepare", TOY, kill=kill_spec(target, when, match, k))
    out = tmp_path / "D"
    stored = inodes(out / "shapes", "*.npz")
    for name in stored:                 # whatever has its final name is whole
        read_entry(out / "shapes" / name)
    if (when, match) == ("before", "shapes"):
        assert len(leftovers(out / "shapes")) == 1      # killed with the temporary file written
    if match == "manifest.json":
        assert len(stored) == n_shapes
    else:
        assert len(stored) == k - (when == "before"), (fault, k, sorted(stored))
    p, counts = run(tmp_path, "data_tools.prepare", TOY,
                    count=[("data_tools.prepare:_build", None)])
    assert counts[label("data_tools.prepare:_build")] == n_shapes - len(stored), (fault, k)
    after = inodes(out / "shapes", "*.npz")
    assert all(after[name] == ino for name, ino in stored.items())   # reused, not rewritten
    assert "did not finish; taking over its lock" in p.stderr
    assert (out / "manifest.json").read_bytes() == (reference_shapes / "manifest.json").read_bytes()
    assert leftovers(out) == []


# ----------------------------------------------------------------------------- prepare: geodesics

GEODESIC_FAULTS = {  # name: (target, when, match)
    "computing a row block": ("geodesics.matrix:_chunk", "before", None),
    "recording a finished row block": ("os:replace", "before", "progress.json"),
    "finishing a matrix": ("os:remove", "after", "progress.json"),
}


def unfinished_chunks(out: Path, chunks_per_matrix: int) -> int:
    """Row blocks a resume must compute, read from the folder: every block of a matrix never
    begun or without its record, the blocks its progress file lacks for one under way."""
    todo = 0
    for name in json.loads((out / "manifest.json").read_text())["shapes"]:
        path = out / "geodesics" / f"{name}.npy"
        side = Path(str(path) + ".progress.json")
        if name in ("toy_000", "toy_001"):
            continue                    # train split: no geodesics
        if side.is_file():
            todo += chunks_per_matrix - len(json.loads(side.read_text())["done"])
        elif not (path.is_file() and path.with_suffix(".json").is_file()):
            todo += chunks_per_matrix
    return todo


@pytest.mark.parametrize("fault", GEODESIC_FAULTS)
def test_killed_geodesics_resume_at_the_unfinished_row_blocks(fault, reference, tmp_path):
    ref, ref_counts = reference
    target, when, match = GEODESIC_FAULTS[fault]
    total = ref_counts[label("geodesics.matrix:_chunk")]
    per_matrix = total // 4
    k = fault_point(fault, ref_counts[label(target, match)])
    run(tmp_path, "data_tools.prepare", TOY + GEO, kill=kill_spec(target, when, match, k))
    out = tmp_path / "D"
    expected = unfinished_chunks(out, per_matrix)
    if target.endswith("_chunk"):
        assert expected == total - (k - 1)
    _, counts = run(tmp_path, "data_tools.prepare", TOY + GEO,
                    count=[("geodesics.matrix:_chunk", None), ("data_tools.prepare:_build", None)])
    assert counts[label("geodesics.matrix:_chunk")] == expected, (fault, k)
    assert counts[label("data_tools.prepare:_build")] == 0
    assert (out / "manifest.json").read_bytes() == (ref / "manifest.json").read_bytes()
    for D_ref in sorted((ref / "geodesics").glob("*.npy")):
        D = np.load(out / "geodesics" / D_ref.name)
        assert D.tobytes() == np.load(D_ref).tobytes(), D_ref.name
        assert json.loads(D_ref.with_suffix(".json").read_text()) == json.loads(
            (out / "geodesics" / D_ref.with_suffix(".json").name).read_text())
    assert leftovers(out) == []


# ----------------------------------------------------------------------------- corrupt files

def _flip(path: Path, where: float = 0.6) -> None:
    data = bytearray(path.read_bytes())
    data[int(len(data) * where)] ^= 0x10
    path.write_bytes(bytes(data))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


@pytest.mark.parametrize("damage", [_flip, _truncate], ids=["bit flip", "truncated"])
def test_corrupt_shape_and_matrix_are_detected_and_rebuilt(damage, reference, tmp_path):
    import shutil

    ref, _ = reference
    shutil.copytree(ref, tmp_path / "D")
    out = tmp_path / "D"
    damage(out / "shapes" / "toy_004.npz")
    damage(out / "geodesics" / "toy_003.npy")
    targets = [("data_tools.prepare:_build", None), ("geodesics:distance_matrix", None)]
    p, counts = run(tmp_path, "data_tools.prepare", TOY + GEO, count=targets)
    assert counts == {label(*t): 1 for t in targets}
    warnings = [line for line in p.stderr.splitlines()
                if "rebuilding" in line or "recomputing" in line]
    assert len(warnings) == 2 and "toy_004.npz" in warnings[0] and "toy_003.npy" in warnings[1]
    assert "1 built (1 of them corrupt), 5 reused" in p.stdout
    assert "1 computed (1 of them corrupt), 3 reused" in p.stdout
    assert (out / "manifest.json").read_bytes() == (ref / "manifest.json").read_bytes()
    for name in ("toy_003.npy", "toy_004.npy"):
        got, want = (np.load(d / "geodesics" / name) for d in (out, ref))
        assert got.tobytes() == want.tobytes(), name


def test_cache_entry_helper(tmp_path, caplog):
    """load_or_build: built once, then reused; a damaged file is rebuilt with one warning
    naming it; another key is stale (rebuilt silently); reserved names are refused."""
    path, calls = tmp_path / "op" / "x.npz", []

    def build():
        calls.append(1)
        return {"evals": np.arange(5.0), "evecs": np.eye(5, dtype=np.float32)}

    a, status = load_or_build(path, "k1", build)
    assert status == "built" and load_or_build(path, "k1", build)[1] == "reused"
    assert len(calls) == 1 and np.array_equal(read_entry(path, "k1")["evals"], a["evals"])
    _flip(path, 0.5)
    with caplog.at_level("WARNING", logger="data_tools"):
        b, status = load_or_build(path, "k1", build)
    assert status == "rebuilt" and len(calls) == 2 and np.array_equal(b["evecs"], a["evecs"])
    assert len(caplog.records) == 1 and str(path) in caplog.records[0].getMessage()
    caplog.clear()
    assert load_or_build(path, "k2", build)[1] == "built" and not caplog.records
    with pytest.raises(ValueError, match="reserved"):
        write_entry(path, {"key": np.zeros(1)}, "k")


# ----------------------------------------------------------------------------- operator cache

OPS_K = 16


def _operator_arrays(folder: Path) -> dict:
    """{file name: {array name: array}} of a folder's operator files."""
    out = {}
    for path in sorted((folder / "operators" / f"k{OPS_K}").glob("*.npz")):
        with np.load(path, allow_pickle=False) as z:
            out[path.name] = {k: z[k] for k in z.files}
    return out


def test_killed_operator_fill_resumes_shape_by_shape(reference_shapes, tmp_path):
    """The per-shape operator cache (filled before a diffusionnet training's first step),
    killed while storing one file: the rerun computes only the shapes without a file and
    every file holds what an uninterrupted fill stores."""
    import shutil

    for run_dir in ("straight", "killed"):
        shutil.copytree(reference_shapes, tmp_path / run_dir / "D")
    args = ["D", str(OPS_K)]
    _, counts = run(tmp_path / "straight", "fault_operators", args,
                    count=[("data_tools.operators:shape_operators", None)])
    n = counts[label("data_tools.operators:shape_operators")]
    assert n == 6
    k = fault_point("storing an operator file", n)
    run(tmp_path / "killed", "fault_operators", args,
        kill=kill_spec("os:replace", "before", "operators", k))
    stored = inodes(tmp_path / "killed" / "D" / "operators" / f"k{OPS_K}", "*.npz")
    assert len(stored) == k - 1
    p, counts = run(tmp_path / "killed", "fault_operators", args,
                    count=[("data_tools.operators:shape_operators", None)])
    assert counts[label("data_tools.operators:shape_operators")] == n - (k - 1), k
    assert f"{n - (k - 1)} computed, {k - 1} reused" in p.stdout
    after = inodes(tmp_path / "killed" / "D" / "operators" / f"k{OPS_K}", "*.npz")
    assert all(after[name] == ino for name, ino in stored.items())   # reused, not rewritten
    want, got = _operator_arrays(tmp_path / "straight" / "D"), _operator_arrays(
        tmp_path / "killed" / "D")
    assert want.keys() == got.keys() and len(want) == n
    for name in want:
        assert_same(got[name], want[name], name)


@pytest.mark.parametrize("damage", [_flip, _truncate], ids=["bit flip", "truncated"])
def test_a_damaged_operator_file_is_detected_and_rebuilt(damage, reference_shapes, tmp_path,
                                                         caplog):
    """A truncated operator file, or one with a bit flipped in its arrays, is rebuilt with
    one warning naming it; the other shapes' files are reused."""
    import logging
    import shutil

    from data_tools.operators import OperatorCache

    shutil.copytree(reference_shapes, tmp_path / "D")
    ds = PreparedDataset(tmp_path / "D", lock=False)
    names = list(ds.manifest["shapes"])

    def fill():
        cache = OperatorCache(ds.root, OPS_K)
        for name in names:
            s = ds.shape(name)
            cache.get(name, s.points, s.faces)
        return cache

    fill()
    want = _operator_arrays(tmp_path / "D")
    path = OperatorCache(ds.root, OPS_K).path(names[2])
    damage(path)
    with caplog.at_level(logging.WARNING, logger="data_tools"):
        cache = fill()
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1 and str(path) in warnings[0], warnings
    assert (cache.computed, cache.reused) == (1, len(names) - 1)
    got = _operator_arrays(tmp_path / "D")
    for name in want:
        if name != path.name:   # the rebuilt file's arrays are equal, its zip timestamps not
            assert_same(got[name], want[name], name)
    for key in ("mass", "evals", "evecs", "normals", "grad_x_data"):
        assert np.array_equal(got[path.name][key], want[path.name][key]), key


def test_a_bit_flipped_operator_file_never_loads_as_other_operators(tmp_path):
    """Bytes of a small operator file flipped in turn (every header byte, 1 in 100 of the
    arrays'): each load reports the file (rebuilt), returns the same operators (a byte
    nothing reads, such as a timestamp) or raises, never other operators. (A flip in the zip
    directory's compression-method, version or flag fields raises NotImplementedError or
    RuntimeError out of ``np.load``, which ``OperatorCache.load`` does not catch: such a file
    stops the fill instead of being rebuilt.)"""
    import logging

    from data_tools.operators import OperatorCache, operator_key
    from data_tools.sources.toy import build_shape

    s = build_shape(0, 0, 1, "test")                   # 42 vertices: a 12 kB file
    cache = OperatorCache(tmp_path, OPS_K)
    ref = cache.get("s", s.points, s.faces)
    path, key = cache.path("s"), operator_key(s.points, s.faces, OPS_K)
    good = path.read_bytes()
    with zipfile.ZipFile(path) as z:    # every byte of the archive's headers, 1 in 100 of data
        heads = [range(i.header_offset, i.header_offset + 30 + len(i.filename) + len(i.extra))
                 for i in z.infolist()]
        directory = range(z.start_dir, len(good))     # the central directory and its end
    where = sorted({*range(0, len(good), 100), *directory, *(at for h in heads for at in h)})
    wrong = []
    logging.getLogger("data_tools").disabled = True
    try:
        for at in where:
            data = bytearray(good)
            data[at] ^= 0x10
            path.write_bytes(bytes(data))
            try:
                ops = cache.load("s", key)
            except Exception:
                continue
            if ops is not None and not (
                    all(np.array_equal(getattr(ops, a), getattr(ref, a))
                        for a in ("mass", "evals", "evecs", "normals"))
                    and (ops.grad_x != ref.grad_x).nnz == 0
                    and (ops.grad_y != ref.grad_y).nnz == 0):
                wrong.append(at)
    finally:
        logging.getLogger("data_tools").disabled = False
    assert not wrong, wrong


# ----------------------------------------------------------------------------- two writers

def test_a_second_writer_is_refused_naming_the_holder(reference, tmp_path):
    import shutil

    ref, _ = reference
    out = tmp_path / "D"
    shutil.copytree(ref, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    with writer_lock(out, "the test's prepare"):
        p = subprocess.run([sys.executable, "-m", "data_tools.prepare", *TOY, "--count", "3"],
                           cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120)
        assert p.returncode != 0
        assert f"{out.name}: another writer holds its lock (pid {os.getpid()}" in p.stderr
        assert "the test's prepare" in p.stderr
        with pytest.raises(FolderBusy, match="being written"):   # and readers wait too
            PreparedDataset(out)
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    assert after == before


def test_a_writer_is_refused_while_another_process_reads(reference, tmp_path):
    import shutil

    from data_tools import prepare

    ref, _ = reference
    out = tmp_path / "D"
    shutil.copytree(ref, out)
    reader = subprocess.Popen(
        [sys.executable, "-c", "import sys; from data_tools.cache import PreparedDataset; "
         f"ds = PreparedDataset({str(out)!r}); print('open', flush=True); sys.stdin.read()"],
        env=ENV, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert reader.stdout.readline().strip() == "open"
        with pytest.raises(SystemExit, match=rf"D: read by pid {reader.pid}"):
            prepare.main([a if a != "D" else str(out) for a in TOY])
    finally:
        reader.communicate("", timeout=60)
    prepare.main([a if a != "D" else str(out) for a in TOY])   # the reader is gone


def test_stale_lock_and_copied_reader_marks_are_taken_over(reference, tmp_path):
    """A lock file naming a writer that died, and a reader mark copied with the folder (its
    pid alive: this process), do not block a writer; the dead writer is reported."""
    import shutil

    ref, _ = reference
    src = tmp_path / "src"
    shutil.copytree(ref, src)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (src / ".lock").write_text(json.dumps({"pid": int(dead), "command": "prepare X"}))
    mark = register_reader(src)                 # this process reads src
    shutil.copytree(src, tmp_path / "D")        # the copy carries the mark and the lock
    p = subprocess.run([sys.executable, "-m", "data_tools.prepare", *TOY], cwd=tmp_path,
                       env=ENV, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert f"last writer (pid {dead}, `prepare X`) did not finish; taking over" in p.stderr
    assert not list((tmp_path / "D" / ".readers").iterdir())
    assert len(list((src / ".readers").iterdir())) == 1
    mark.close()
    assert not list((src / ".readers").iterdir())


# ----------------------------------------------------------------------------- training

#: last.pt every 2 steps, best.pt (when val improves) every 3
TRAIN_CONFIG = {"name": "faults", "n_points": 64, "batch_size": 2, "width": 0.25, "k": 8,
                "lr": 1e-3, "rotation": "none", "log_every": 1, "val_every": 3,
                "val_pairs": 2, "ckpt_every": 2, "steps": 6}
TRAIN_FAULTS = {  # name: (target, when, match)
    "during a training step": ("canon.training.loop:train_step", "before", None),
    "writing last.pt": ("os:replace", "before", "last.pt"),
    "writing best.pt": ("os:replace", "before", "best.pt"),
}


@pytest.fixture(scope="module")
def training(tmp_path_factory, reference_shapes):
    """(arguments, run folder, counts) of an uninterrupted 6-step run on the toy shapes."""
    import yaml

    root = tmp_path_factory.mktemp("training")
    (root / "faults.yaml").write_text(yaml.safe_dump(TRAIN_CONFIG))
    args = ["--config", str(root / "faults.yaml"), "--data", str(reference_shapes),
            "--out", "RUN", "--device", "cpu", "--no-progress"]
    _, counts = run(root / "straight", "canon.train", args,
                    count=[(t, m) for t, _, m in TRAIN_FAULTS.values()])
    return args, root / "straight" / "RUN", counts


def assert_same(a, b, where="checkpoint"):
    """Two loaded checkpoints (nested dicts / lists of tensors, arrays, numbers) are equal,
    tensors bit for bit."""
    import torch

    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        assert np.array_equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, (where, a, b)


def losses(run_dir: Path) -> list:
    import csv

    with open(run_dir / "log.csv", newline="") as f:
        return [(r["step"], r["loss"], r["euc"], r["val_err"]) for r in csv.DictReader(f)]


@pytest.mark.parametrize("fault", TRAIN_FAULTS)
def test_killed_training_resumes_to_the_same_checkpoints(fault, training, tmp_path):
    import torch

    args, straight, counts = training
    target, when, match = TRAIN_FAULTS[fault]
    steps, every = TRAIN_CONFIG["steps"], TRAIN_CONFIG["ckpt_every"]
    k = fault_point(fault, counts[label(target, match)])
    run(tmp_path, "canon.train", args, kill=kill_spec(target, when, match, k))
    last = tmp_path / "RUN" / "last.pt"
    start = torch.load(last, weights_only=True)["step"] if last.is_file() else 0
    if target.endswith("train_step"):
        assert start == every * ((k - 1) // every), (fault, k, start)
    elif match == "last.pt":
        assert start == every * (k - 1), (fault, k, start)
    if target == "os:replace":          # killed with the checkpoint's temporary file written
        assert len(leftovers(tmp_path / "RUN")) == 1, leftovers(tmp_path / "RUN")
    _, c = run(tmp_path, "canon.train", args + ["--resume"],
               count=[("canon.training.loop:train_step", None)])
    assert c[label("canon.training.loop:train_step")] == steps - start, (fault, k, start)
    assert leftovers(tmp_path / "RUN") == []
    for name in ("last.pt", "best.pt"):
        assert_same(torch.load(tmp_path / "RUN" / name, weights_only=True),
                    torch.load(straight / name, weights_only=True), name)
    assert losses(tmp_path / "RUN") == losses(straight)


def test_training_refuses_a_folder_being_written(reference_shapes, training, tmp_path):
    """A training run started while a prepare holds the folder stops with a message naming
    the folder and the writer, before it writes anything."""
    args, _, _ = training
    with writer_lock(reference_shapes, "the test's prepare"):
        p = subprocess.run([sys.executable, "-m", "canon.train", *args], cwd=tmp_path, env=ENV,
                           capture_output=True, text=True, timeout=300)
    assert p.returncode != 0
    assert f"{reference_shapes}: being written (pid {os.getpid()}" in p.stderr
    assert not (tmp_path / "RUN" / "last.pt").exists()


# ----------------------------------------------------------------------------- canon match

MATCH = ["shapes", "--out", "OUT", "--backend", "numpy", "--html", "view.html"]


def _outputs(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def match_run(tmp_path_factory):
    """Three toy meshes (6 ordered pairs) and the outputs of an uninterrupted match."""
    from data_tools.io import write_mesh
    from data_tools.sources.toy import build_shape

    root = tmp_path_factory.mktemp("match")
    for i in range(3):
        s = build_shape(i, 0, 2, "test")
        write_mesh(root / "straight" / "shapes" / f"t{i}.off", s.points, s.faces)
    _, counts = run(root / "straight", "canon.cli.match", MATCH, count=[("os:replace", "OUT")])
    return root / "straight", counts


def test_killed_match_leaves_only_whole_outputs_and_reruns_the_same(match_run, tmp_path):
    import shutil

    straight, counts = match_run
    shutil.copytree(straight / "shapes", tmp_path / "shapes")
    k = fault_point("canon match writing its outputs", counts[label("os:replace", "OUT")])
    run(tmp_path, "canon.cli.match", MATCH, kill=kill_spec("os:replace", "before", "OUT", k))
    want = _outputs(straight / "OUT")
    got = {name: data for name, data in _outputs(tmp_path / "OUT").items()
           if not Path(name).name.startswith(".")}
    assert len(got) == k - 1 and all(want[name] == data for name, data in got.items()), k
    run(tmp_path, "canon.cli.match", MATCH)
    got = {n: d for n, d in _outputs(tmp_path / "OUT").items() if not Path(n).name.startswith(".")}
    assert got == want
