"""Validation curves: reading canon.training.loop's log.csv, chaining stages, the CLI and its errors."""
import csv

import numpy as np
import pytest
import yaml

from canon.__main__ import main as canon_main
from canon.matching.api import read_checkpoint
from canon.evaluation.curves import CurveError, chain_curves, parse_run, read_curve
from canon.training.loop import LOG_FIELDS
from canon.training.loop import main as train_main

QUICK = {"name": "quick", "n_points": 96, "batch_size": 2, "width": 0.25, "k": 16,
         "lr": 1e-3, "rotation": "none", "log_every": 1, "val_every": 2, "val_pairs": 3,
         "ckpt_every": 2, "steps": 6}


def write_log(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in LOG_FIELDS})


def _val_error(ckpt, data, n_pairs):
    """Mean over n evenly spaced val pairs of each pair's mean error x100 / sqrt(area_Y)."""
    from canon.matching.api import embed, load_model
    from data_tools.cache import PreparedDataset

    model, ds = load_model(ckpt), PreparedDataset(data)
    pairs = ds.pairs("val")
    pairs = [pairs[i] for i in np.linspace(0, len(pairs) - 1, n_pairs).round().astype(int)]
    means = []
    for xn, yn in pairs:
        x, y = ds.shape(xn), ds.shape(yn)
        px = embed(model, x.points).astype(np.float64)
        py = embed(model, y.points).astype(np.float64)
        m = ((px[:, None, :] - py[None, :, :]) ** 2).sum(-1).argmin(1)
        D = np.asarray(ds.geodesics(yn), dtype=np.float64)
        means.append((D[m[x.corr], y.corr] * 100 / np.sqrt(y.area)).mean())
    return float(np.mean(means))


def test_curve_of_a_real_run_finds_the_step_of_best_pt(tiny_dataset, tmp_path):
    cfg = tmp_path / "quick.yaml"
    cfg.write_text(yaml.safe_dump(QUICK))
    run = tmp_path / "run"
    assert train_main(["--config", str(cfg), "--data", str(tiny_dataset), "--out", str(run),
                       "--no-progress"]) == 0
    steps, values = read_curve(run)
    assert steps.tolist() == [2, 4, 6]                 # loss-only rows skipped
    assert steps[np.argmin(values)] == read_checkpoint(run / "best.pt")["step"]
    # the logged value of the last step is the validation error of last.pt, recomputed from
    # the definitions (dense nearest neighbours, geodesics gathered by hand)
    assert read_checkpoint(run / "last.pt")["step"] == 6
    assert values[-1] == pytest.approx(_val_error(run / "last.pt", tiny_dataset, 3), rel=1e-5)
    assert values.min() == pytest.approx(_val_error(run / "best.pt", tiny_dataset, 3), rel=1e-5)
    assert read_curve(run / "log.csv")[0].tolist() == [2, 4, 6]


def test_read_curve_keeps_the_last_row_of_a_redone_step(tmp_path):
    write_log(tmp_path / "log.csv", [{"step": 1, "loss": 1.0}, {"step": 2, "val_err": 9.0},
                                     {"step": 4, "val_err": 7.0}, {"step": 2, "val_err": 8.0}])
    steps, values = read_curve(tmp_path)
    assert steps.tolist() == [2, 4] and values.tolist() == [8.0, 7.0]


def test_chain_shifts_each_stage_to_the_best_step_of_the_previous():
    a = (np.array([10, 20, 30]), np.array([5.0, 3.0, 4.0]))    # best at 20
    b = (np.array([10, 20]), np.array([2.5, 2.0]))             # best at 20 -> 40
    c = (np.array([10]), np.array([1.9]))
    steps, values = chain_curves([a, b, c])
    assert steps.tolist() == [10, 20, 30, 30, 40, 50]
    assert values.tolist() == [5.0, 3.0, 4.0, 2.5, 2.0, 1.9]


def test_parse_run_labels():
    assert parse_run("runs/a+runs/b=mine") == ("mine", ["runs/a", "runs/b"])
    assert parse_run("runs/euc/log.csv") == ("euc", ["runs/euc/log.csv"])
    assert parse_run("runs/euc") == ("euc", ["runs/euc"])
    with pytest.raises(CurveError, match="expected"):
        parse_run("=label")


def test_bad_logs_name_the_file(tmp_path):
    with pytest.raises(CurveError, match="no such training log"):
        read_curve(tmp_path / "missing")
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(CurveError, match="other.csv: not a canon.train log"):
        read_curve(tmp_path / "other.csv")
    write_log(tmp_path / "early.csv", [{"step": 1, "loss": 1.0}])
    with pytest.raises(CurveError, match="early.csv: no validation error"):
        read_curve(tmp_path / "early.csv")
    write_log(tmp_path / "broken.csv", [{"step": 2, "val_err": "nan?"}])
    with pytest.raises(CurveError, match="broken.csv, line 2: unreadable"):
        read_curve(tmp_path / "broken.csv")


def test_cli_plots_and_prints_the_best(tmp_path, capsys):
    write_log(tmp_path / "a.csv", [{"step": 100, "val_err": 9.0}, {"step": 200, "val_err": 6.0},
                                   {"step": 300, "val_err": 7.0}])
    write_log(tmp_path / "b.csv", [{"step": 100, "val_err": 5.0}])
    out = tmp_path / "plots" / "curves.png"
    assert canon_main(["curves", f"{tmp_path / 'a.csv'}=first",
                       f"{tmp_path / 'a.csv'}+{tmp_path / 'b.csv'}=chained",
                       "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out.splitlines()
    assert text[1].split() == ["first", "6.000", "200", "7.000", "300"]
    assert text[2].split() == ["chained", "5.000", "300", "5.000", "300"]
    assert canon_main(["curves", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert "missing: no such training log" in capsys.readouterr().err
