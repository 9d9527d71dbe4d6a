"""Generated results tables: blocks filled from reports, --check, --rerun, errors, and this
repository's own tables against its reports."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from canon.evaluation.evaluate import evaluate
from canon.evaluation.protocol import save_maps
from canon.evaluation.report import write_report
from canon.evaluation.tables import TableError, format_value, load_spec, main, update_files
from data_tools.cache import PreparedDataset
from data_tools.shape import ground_truth_map

REPO = Path(__file__).resolve().parents[1]

SPEC = """
reports:
  a: {path: reports/a, data: toy, args: --maps maps/a.npz}
  p: {path: reports/p}
tables:
  main:
    file: doc.md
    header: [model, mean, flips, PCK area]
    rows:
      - [model A, "**{a:mean}**", "{a:flip_rate}", "{a:pck_area}"]
      - [partial, "{p:by_kind.cuts.mean} / {p:by_kind.holes.mean}", "{p:all.flip_rate}", "-"]
"""

DOC = """# A page

Text before.

<!-- canon-table: main -->
| model | mean | flips | PCK area |
|---|---|---|---|
| model A | **1.00** | 0.0% | 0.50 |
<!-- /canon-table -->

Text after, kept as it is.
"""


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def fake_reports(root: Path):
    write(root / "reports/a/summary.json", json.dumps(
        {"mean": 3.14159, "flip_rate": 0.05, "pck": {"fraction": [0.2, 0.6, 1.0]}}))
    write(root / "reports/p/summary.json", json.dumps(
        {"all": {"flip_rate": 0.025}, "by_kind": {"cuts": {"mean": 25.356},
                                                   "holes": {"mean": 19.0}}}))


def test_blocks_are_filled_from_the_reports_and_check_sees_stale_ones(tmp_path, monkeypatch,
                                                                       capsys):
    monkeypatch.chdir(tmp_path)
    fake_reports(tmp_path)
    spec = write(tmp_path / "tables.yaml", SPEC)
    doc = write(tmp_path / "doc.md", DOC)
    assert main(["--spec", str(spec), "--check"]) == 1          # the block holds old numbers
    assert doc.read_text() == DOC                                # --check writes nothing
    assert main(["--spec", str(spec)]) == 0
    text = doc.read_text()
    assert "| model A | **3.14** | 5.0% | 0.60 |" in text
    assert "| partial | 25.36 / 19.00 | 2.5% | - |" in text
    assert "| model A | **1.00**" not in text
    assert text.startswith("# A page\n\nText before.\n") and text.endswith(
        "Text after, kept as it is.\n")
    assert main(["--spec", str(spec), "--check"]) == 0
    # a changed report makes the block stale again
    write(tmp_path / "reports/a/summary.json", json.dumps(
        {"mean": 2.0, "flip_rate": 0.0, "pck": {"fraction": [1.0]}}))
    assert main(["--spec", str(spec), "--check"]) == 1
    assert "main" in capsys.readouterr().err


def test_formats():
    assert format_value("flip_rate", 0.39473) == "39.5%"
    assert format_value("all.flip_rate", 0.1) == "10.0%"
    assert format_value("mean", 9.544281) == "9.54"
    assert format_value("n_pairs", 380) == "380"


@pytest.mark.parametrize("change, message", [
    (("doc.md", DOC.replace("<!-- /canon-table -->\n", "")), "has no '<!-- /canon-table -->'"),
    (("doc.md", "no block here\n"), "no block '<!-- canon-table: main -->'"),
    (("reports/a/summary.json", None), "reports/a/summary.json: no such report summary"),
    (("reports/a/summary.json", "{not json"), "reports/a/summary.json: not valid JSON"),
    (("tables.yaml", SPEC.replace("{a:mean}", "{a:nonsense}")), "no field 'nonsense'"),
    (("tables.yaml", SPEC.replace("{a:mean}", "{b:mean}")), "cites report 'b'"),
    (("tables.yaml", SPEC.replace('"-"]', "]")), "row 2 has 3 cells, the header 4"),
])
def test_errors_name_the_file_and_the_problem(tmp_path, monkeypatch, capsys, change, message):
    monkeypatch.chdir(tmp_path)
    fake_reports(tmp_path)
    write(tmp_path / "tables.yaml", SPEC)
    write(tmp_path / "doc.md", DOC)
    name, text = change
    if text is None:
        (tmp_path / name).unlink()
    else:
        write(tmp_path / name, text)
    assert main(["--spec", "tables.yaml"]) == 2
    assert message in capsys.readouterr().err
    if name != "doc.md":
        assert (tmp_path / "doc.md").read_text() == DOC          # nothing half-written


def test_rerun_remakes_the_reports_and_the_tables_follow(tiny_dataset, tmp_path, monkeypatch,
                                                         capsys):
    """A stored report whose mean was tampered with: the rerun re-scores its maps on the
    dataset and the table gets the true mean (computed here from the maps by hand)."""
    monkeypatch.chdir(tmp_path)
    ds = PreparedDataset(tiny_dataset)
    rng = np.random.default_rng(1)
    maps = {}
    for x, y in ds.pairs("test"):
        m = ground_truth_map(ds.shape(x), ds.shape(y)).copy()
        hit = rng.random(m.size) < 0.3
        m[hit] = rng.integers(0, ds.shape(y).n, hit.sum())
        maps[(x, y)] = m
    (tmp_path / "maps").mkdir()
    save_maps(maps, tmp_path / "maps/a.npz")
    report = evaluate(ds, "test", map_fn=lambda a, b: maps[(a.name, b.name)], progress=False)
    write_report(report, tmp_path / "reports/a")
    true_mean = json.loads((tmp_path / "reports/a/summary.json").read_text())["mean"]
    errs = []
    for (xn, yn), m in maps.items():
        x, y = ds.shape(xn), ds.shape(yn)
        D = np.asarray(ds.geodesics(yn), dtype=np.float64)
        errs.append(D[m[x.corr], y.corr] * 100 / np.sqrt(y.area))
    assert true_mean == pytest.approx(float(np.concatenate(errs).mean()), rel=1e-9)
    tampered = json.loads((tmp_path / "reports/a/summary.json").read_text())
    tampered["mean"] = 99.0
    write(tmp_path / "reports/a/summary.json", json.dumps(tampered))
    shutil.copytree(tmp_path / "reports/a", tmp_path / "stored_a")
    fake_p = {"all": {"flip_rate": 0.0}, "by_kind": {"cuts": {"mean": 1.0},
                                                      "holes": {"mean": 2.0}}}
    write(tmp_path / "reports/p/summary.json", json.dumps(fake_p))
    write(tmp_path / "tables.yaml", SPEC)
    doc = write(tmp_path / "doc.md", DOC)

    assert main(["--spec", "tables.yaml", "--rerun", "rerun", "--data",
                 f"toy={tiny_dataset}"]) == 0
    out = capsys.readouterr().out
    assert "not rerun: p (no 'args' in the spec)" in out
    assert f"a, mean: 99.00 -> {true_mean:.2f}   (differs)" in out
    assert f"**{true_mean:.2f}**" in doc.read_text()
    # the stored report is left as it was
    assert json.loads((tmp_path / "reports/a/summary.json").read_text())["mean"] == 99.0
    # without the dataset folder, nothing is rerun and the stored numbers are used
    assert main(["--spec", "tables.yaml", "--rerun", "rerun2"]) == 0
    assert "not rerun: a (no --data toy=DIR given)" in capsys.readouterr().out
    assert "**99.00**" in doc.read_text()


def test_this_repositorys_tables_match_their_reports(monkeypatch):
    """Every generated table of the README, docs and cards says what its reports say."""
    monkeypatch.chdir(REPO)
    reports, tables = load_spec(REPO / "docs/tables.yaml")
    assert update_files(reports, tables, write=False) == []
