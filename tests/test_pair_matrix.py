"""Per-pair errors as a matrix: grouping on hand-made pairs, a real report, the refusals."""
import numpy as np
import pytest

from canon.__main__ import main as canon_main
from canon.evaluation.evaluate import evaluate
from canon.evaluation.report import write_report
from canon.evaluation.pair_matrix import PairsError, group_matrix, read_pairs, regex_group
from data_tools.cache import PreparedDataset
from data_tools.shape import ground_truth_map


def test_group_matrix_averages_each_cell_and_leaves_missing_cells_nan():
    pairs = [("a1", "b1", 2.0), ("a2", "b1", 4.0), ("b1", "a1", 10.0), ("a1", "a2", 1.0)]
    labels, m = group_matrix(pairs, lambda name: name[0])
    assert labels == ["a", "b"]
    assert m[0, 1] == 3.0                 # a -> b: mean of 2 and 4
    assert m[1, 0] == 10.0 and m[0, 0] == 1.0
    assert np.isnan(m[1, 1])              # no pair within b
    labels, m = group_matrix(pairs)       # every shape its own group
    assert labels == ["a1", "a2", "b1"] and m[labels.index("a2"), labels.index("b1")] == 4.0


def test_regex_group_takes_the_first_capture_group_and_names_a_shape_it_misses():
    pose = regex_group(r"tr_reg_\d\d(\d)")
    assert pose("tr_reg_087") == "7"
    assert regex_group(r"cat|dog")("my_dog3") == "dog"          # no group: the whole match
    with pytest.raises(PairsError, match="does not match shape 'wolf1'"):
        pose("wolf1")
    with pytest.raises(PairsError, match="not a regular expression"):
        regex_group("(unclosed")


def test_pairs_command_on_a_real_report(tiny_dataset, tmp_path, capsys):
    ds = PreparedDataset(tiny_dataset)
    rng = np.random.default_rng(0)
    bad = ds.pairs("test")[0]

    def map_fn(x, y):                     # exact, except one pair sent to random vertices
        m = ground_truth_map(x, y)
        return rng.integers(0, y.n, x.n) if (x.name, y.name) == bad else m

    report = evaluate(ds, "test", map_fn=map_fn, progress=False, keep_maps=True)
    write_report(report, tmp_path / "report")
    png = tmp_path / "m.png"
    assert canon_main(["pairs", str(tmp_path / "report"), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert f"{report.n_pairs} pairs" in out
    _, rows = read_pairs(tmp_path / "report")
    errors = {(s, t): e for s, t, e in rows}
    x, y = ds.shape(bad[0]), ds.shape(bad[1])              # the bad pair's mean by hand
    D = np.asarray(ds.geodesics(y.name), dtype=np.float64)
    by_hand = (D[report.maps[bad][x.corr], y.corr] * 100 / np.sqrt(y.area)).mean()
    assert errors[bad] == pytest.approx(by_hand, rel=1e-5) and by_hand > 20.0
    assert all(e == 0 for pair, e in errors.items() if pair != bad)
    # every shape is one group: "within a group" has no cell (no pair maps a shape to itself)
    assert "within a group -, across groups" in out


def test_bad_pairs_files_name_the_file_and_line(tmp_path, capsys):
    with pytest.raises(PairsError, match="no such report"):
        read_pairs(tmp_path / "missing")
    (tmp_path / "a.csv").write_text("source,target\nx,y\n")
    with pytest.raises(PairsError, match=r"a.csv: not a canon.evaluate pairs.csv \(no column mean\)"):
        read_pairs(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("source,target,mean\nx,y,1.5\nx,z,oops\n")
    with pytest.raises(PairsError, match="b.csv, line 3: mean 'oops' is not a number"):
        read_pairs(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("source,target,mean\nx,y,\n")
    with pytest.raises(PairsError, match="no scored pairs"):
        read_pairs(tmp_path / "c.csv")
    assert canon_main(["pairs", str(tmp_path / "b.csv")]) == 2
    assert "line 3" in capsys.readouterr().err
