"""The rotatable HTML view (canon.pictures.html_view.write_html) in evaluation reports
(``canon.evaluation.evaluate --html N``), and in a real headless browser: the page's script runs to its
end without a JavaScript error and both canvases (source left, target right) are drawn."""
from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from canon.evaluation.evaluate import evaluate, main
from canon.evaluation.report import html_pairs, write_report
from data_tools.cache import PreparedDataset
from data_tools.shape import ground_truth_map


def chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


needs_chromium = pytest.mark.skipif(chromium() is None, reason="no Chromium installed")


def load_in_chromium(page, shot, size=(800, 500)):
    """Open ``page`` in headless Chromium, screenshot it to ``shot``; returns the console
    messages (``CONSOLE`` log lines: everything the page logged, and uncaught errors)."""
    res = subprocess.run([chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                          "--enable-logging=stderr", "--v=0", f"--window-size={size[0]},{size[1]}",
                          f"--screenshot={shot}", page.resolve().as_uri()],
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    return [line for line in res.stderr.splitlines() if ":CONSOLE" in line]


def js_errors(console):
    return [line for line in console if re.search(r"Uncaught|Error", line)]


def drawn_halves(shot, top=60):
    """Fraction of coloured (not grey / white) pixels in the left and right halves of a
    screenshot, below the page's title bar."""
    import matplotlib.image

    img = matplotlib.image.imread(shot)[..., :3][top:]
    w = img.shape[1]
    out = []
    for half in (img[:, : w // 2], img[:, w // 2:]):
        out.append(float((np.abs(half - half.mean(-1, keepdims=True)).max(-1) > 0.05).mean()))
    return out


@pytest.fixture(scope="module")
def report(tiny_dataset):
    """Every test pair's map: the truth with a share of the vertices sent anywhere that
    grows with the pair, so the pairs' errors differ and are ranked."""
    ds = PreparedDataset(tiny_dataset)
    rng = np.random.default_rng(0)
    share = {}

    def noisy(x, y):
        m = ground_truth_map(x, y).copy()
        frac = share.setdefault((x.name, y.name), 0.05 + 0.1 * len(share))
        hit = rng.random(x.n) < frac
        m[hit] = rng.integers(0, y.n, hit.sum())
        return m

    return ds, evaluate(ds, "test", map_fn=noisy, keep_maps=True, progress=False)


def test_report_views_are_the_best_median_and_worst_pairs(report, tmp_path):
    ds, rep = report
    means = sorted((r.mean, r.source, r.target) for r in rep.results)
    assert len(means) == 6 and len({m for m, _, _ in means}) == 6
    chosen = html_pairs(rep, 3)
    assert [(x, y) for x, y, _ in chosen] == [means[0][1:], means[2][1:], means[-1][1:]]
    assert [label.split(",")[0] for _, _, label in chosen] == ["best", "median", "worst"]
    assert [(x, y) for x, y, _ in html_pairs(rep, 2)] == [means[0][1:], means[-1][1:]]
    assert len(html_pairs(rep, 50)) == 6                 # never more than the kept maps
    files = write_report(rep, tmp_path / "r", dataset=ds, html=3)
    views = sorted((tmp_path / "r" / "views").glob("*.html"))
    assert [v.name for v in views] == sorted(f"{x}__{y}.html" for _, x, y in
                                             (means[0], means[2], means[-1]))
    assert set(views) <= set(files.values())
    worst = (tmp_path / "r" / "views" / f"{means[-1][1]}__{means[-1][2]}.html").read_text()
    assert f"worst, mean error {means[-1][0]:.2f}" in worst
    assert "<script src" not in worst and "http://" not in worst and "https://" not in worst
    # the page carries the report's map: the source's colours are the target's pulled back
    import base64
    import json

    data = json.loads(re.search(r"const DATA = (\{.*?\});\n", worst, re.S).group(1))
    cx = np.frombuffer(base64.b64decode(data["shapes"][0]["colors"]), np.uint8).reshape(-1, 3)
    cy = np.frombuffer(base64.b64decode(data["shapes"][1]["colors"]), np.uint8).reshape(-1, 3)
    np.testing.assert_array_equal(cx, cy[rep.maps[means[-1][1:]]])
    with pytest.raises(ValueError, match="dataset"):
        write_report(rep, tmp_path / "r2", html=1)


def test_evaluate_cli_html_option(tiny_dataset, tmp_path, capsys):
    import json

    from canon.evaluation.protocol import save_maps

    ds = PreparedDataset(tiny_dataset)
    maps = {(x, y): ground_truth_map(ds.shape(x), ds.shape(y)) for x, y in ds.pairs("test")}
    save_maps(maps, tmp_path / "m.npz")
    assert main(["--maps", str(tmp_path / "m.npz"), "--data", str(tiny_dataset), "--out",
                 str(tmp_path / "rep"), "--html", "3", "--no-progress"]) == 0
    views = list((tmp_path / "rep" / "views").glob("*.html"))
    assert len(views) == 3 and "views" in capsys.readouterr().out
    assert json.loads((tmp_path / "rep" / "summary.json").read_text())["n_pairs"] == 6
    assert main(["--maps", str(tmp_path / "m.npz"), "--data", str(tiny_dataset), "--out",
                 str(tmp_path / "rep0"), "--no-progress"]) == 0
    assert not (tmp_path / "rep0" / "views").exists()  # off by default


@needs_chromium
def test_report_view_draws_both_shapes_in_headless_chromium(report, tmp_path):
    ds, rep = report
    write_report(rep, tmp_path / "r", dataset=ds, html=1)
    (page,) = (tmp_path / "r" / "views").glob("*.html")
    console = load_in_chromium(page, tmp_path / "shot.png")
    assert js_errors(console) == [], console
    assert any("canon view drawn: source 642, target 642" in line for line in console), console
    left, right = drawn_halves(tmp_path / "shot.png")
    assert left > 0.01 and right > 0.01, (left, right)


@needs_chromium
def test_the_browser_check_sees_errors_and_blank_halves(tmp_path):
    """The checks above can fail: a page whose script throws, and one that draws only on
    the left, are caught."""
    page = tmp_path / "bad.html"
    page.write_text("<!DOCTYPE html><html><body style='margin:0'>"
                    "<canvas id=c width=400 height=500 style='display:block'></canvas><script>"
                    "const g=document.getElementById('c').getContext('2d');"
                    "g.fillStyle='rgb(200,30,30)';g.fillRect(0,0,400,500);"
                    "undefinedFunction();</script></body></html>")
    console = load_in_chromium(page, tmp_path / "bad.png")
    assert any("undefinedFunction" in line for line in js_errors(console)), console
    left, right = drawn_halves(tmp_path / "bad.png")
    assert left > 0.5 and right < 0.01, (left, right)
