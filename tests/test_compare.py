"""Comparing evaluation reports: real reports of the tiny dataset, the table, the refusals."""
import json

import numpy as np
import pytest

from canon.__main__ import main as canon_main
from canon.evaluation.compare import ReportError, parse_report, read_summary
from canon.evaluation.evaluate import evaluate
from canon.evaluation.report import write_report
from data_tools.cache import PreparedDataset
from data_tools.shape import ground_truth_map
from fake_maps import noisy_truth


@pytest.fixture(scope="module")
def reports(tiny_dataset, tmp_path_factory):
    """Report folders of the oracle map, a noisy map, and the oracle on 3 pairs only."""
    ds = PreparedDataset(tiny_dataset)
    noisy = noisy_truth(0.3)
    root = tmp_path_factory.mktemp("reports")
    out = {}
    for name, fn, max_pairs in (("oracle", ground_truth_map, None), ("noisy", noisy, None),
                                ("oracle3", ground_truth_map, 3)):
        report = evaluate(ds, "test", map_fn=fn, max_pairs=max_pairs, progress=False,
                          keep_maps=True)
        write_report(report, root / name)
        out[name] = root / name
        if name == "noisy":                   # its mean by hand, from the maps it scored
            errs = []
            for (xn, yn), m in report.maps.items():
                x, y = ds.shape(xn), ds.shape(yn)
                D = np.asarray(ds.geodesics(yn), dtype=np.float64)
                errs.append(D[m[x.corr], y.corr] * 100 / np.sqrt(y.area))
            out["noisy_mean"] = float(np.concatenate(errs).mean())
    return out


def test_compare_plots_and_tabulates_real_reports(reports, tmp_path, capsys):
    png = tmp_path / "pck.png"
    assert canon_main(["compare", f"{reports['oracle']}=oracle",
                       str(reports["noisy"] / "summary.json"), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = capsys.readouterr().out.splitlines()
    oracle, noisy = lines[1].split(), lines[2].split()
    assert oracle[0] == "oracle" and float(oracle[2]) == 0.0 and oracle[4] == "0.0%"
    assert noisy[0] == "noisy" and float(noisy[2]) == pytest.approx(reports["noisy_mean"],
                                                                    abs=0.006)
    assert reports["noisy_mean"] > 5.0                      # a third of each map sent anywhere


def test_reports_of_different_pair_sets_are_refused(reports, tmp_path, capsys):
    assert canon_main(["compare", str(reports["oracle"]), str(reports["oracle3"]),
                       "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "oracle3" in err and "n_pairs" in err and "not comparable" in err
    assert not (tmp_path / "x.png").exists()


def test_bad_reports_name_the_file(tmp_path):
    with pytest.raises(ReportError, match="no such report"):
        read_summary(tmp_path / "missing")
    (tmp_path / "broken.json").write_text("{ not json")
    with pytest.raises(ReportError, match="broken.json: not readable as JSON"):
        read_summary(tmp_path / "broken.json")
    (tmp_path / "other.json").write_text(json.dumps({"mean": 1.0, "median": 1.0}))
    with pytest.raises(ReportError, match="other.json: not a canon.evaluate summary "
                                          r"\(missing split, n_pairs, pck\)"):
        read_summary(tmp_path / "other.json")
    assert parse_report("reports/a=mine") == ("mine", "reports/a")
    assert parse_report("reports/a/summary.json") == ("a", "reports/a/summary.json")
    with pytest.raises(ReportError, match="expected"):
        parse_report("=x")
