"""Each shipped model still scores what its card says: a few real FAUST_r test pairs,
prepared and evaluated by the same commands as the card's report, within 10% of that
report's numbers for the same pairs (the cards' tables are checked against the reports by
``python -m canon tables --check``, tests/test_tables.py)."""
import csv
import json
from pathlib import Path

import pytest

from canon import models as shipped
from canon.evaluation.evaluate import main as evaluate

REPO = Path(__file__).resolve().parents[1]
TOLERANCE = 0.10


def _faust_report(name):
    """The folder of the card's nearest-neighbour FAUST_r test report with heat geodesics
    (the first such Scores row), or None for a model whose card scores no FAUST_r pairs."""
    for row in shipped.info(name)["scores"]:
        folder = REPO / row.get("report", "").strip()
        if not row.get("report") or not (folder / "pairs.csv").is_file():
            continue
        summary = json.loads((folder / "summary.json").read_text())
        plain = "rotate" not in summary.get("command", "") and "--" not in row.get("map", "")
        if (row.get("map") == "nearest neighbour" and plain and summary.get("split") == "test"
                and summary.get("geodesics_method") == "heat v2"
                and summary.get("data_source") == "faust_r"):
            return folder
    return None


FAUST_MODELS = [n for n in shipped.names() if _faust_report(n) is not None]


def test_every_full_shape_model_is_checked():
    # every model whose card scores FAUST_r test is in the parametrisation below; the partial
    # model's card scores SHREC'16 only
    assert {"faust_r", "faust_r_euc", "synthetic"} <= set(FAUST_MODELS)
    assert "shrec16_partial" not in FAUST_MODELS


@pytest.mark.parametrize("name", FAUST_MODELS)
def test_shipped_model_scores_its_card_on_a_few_faust_r_pairs(name, faust_r_few, tmp_path):
    report = _faust_report(name)
    card = {(r["source"], r["target"]): float(r["mean"])
            for r in csv.DictReader(open(report / "pairs.csv"))}
    out = tmp_path / "report"
    assert evaluate(["--checkpoint", str(shipped.model_path(name)), "--data", str(faust_r_few),
                     "--out", str(out), "--no-progress"]) == 0
    rows = list(csv.DictReader(open(out / "pairs.csv")))
    assert len(rows) == 6
    got = {(r["source"], r["target"]): float(r["mean"]) for r in rows}
    want = {pair: card[pair] for pair in got}
    mean_got, mean_want = sum(got.values()) / 6, sum(want.values()) / 6
    assert abs(mean_got - mean_want) <= TOLERANCE * mean_want, (name, mean_got, mean_want)
    for pair in got:                                  # and no pair far off its reported value
        assert abs(got[pair] - want[pair]) <= 2 * TOLERANCE * want[pair], (name, pair)
