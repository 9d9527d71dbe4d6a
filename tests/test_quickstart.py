"""The README's main job, end to end on its tiny configuration."""
import json

import numpy as np
import pytest

from canon.cli.quickstart import main


def _mean_error(ckpt, data):
    """Mean error x100 over the test pairs of ``data`` of the model in ``ckpt``, from the
    definitions: map_xy[i] = argmin_j |phi_x[i] - phi_y[j]|, error at sample i =
    D_Y[map_xy[corr_x[i]], corr_y[i]] / sqrt(area_Y) * 100."""
    from canon.matching.api import embed, load_model
    from data_tools.cache import PreparedDataset

    model, ds = load_model(ckpt), PreparedDataset(data)
    errors = []
    for xn, yn in ds.pairs("test"):
        x, y = ds.shape(xn), ds.shape(yn)
        px, py = embed(model, x.points).astype(np.float64), embed(model, y.points).astype(np.float64)
        d = ((px[:, None, :] - py[None, :, :]) ** 2).sum(-1)
        m = d.argmin(1)
        D = np.asarray(ds.geodesics(yn), dtype=np.float64)
        errors.append(D[m[x.corr], y.corr] * 100 / np.sqrt(y.area))
    return float(np.concatenate(errors).mean())


def test_quickstart_tiny_runs_end_to_end(tmp_path, capsys):
    assert main(["--tiny", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "quickstart finished" in out and "synthetic" in out
    summary = json.loads((tmp_path / "report_synthetic" / "summary.json").read_text())
    assert summary["n_pairs"] == 2
    # the reported mean, recomputed from the checkpoint it names: dense nearest neighbours
    # in the embedding, errors gathered from the prepared geodesics by hand
    ckpt = tmp_path / "run" / "best.pt"
    assert ckpt.is_file() and summary["checkpoint"] == str(ckpt.resolve())
    assert summary["mean"] == pytest.approx(_mean_error(ckpt, tmp_path / "data" / "toy"),
                                            rel=1e-6)
    assert (tmp_path / "report_synthetic" / "pck.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a rerun resumes: nothing is prepared or trained again, the report is rewritten
    assert main(["--tiny", "--out", str(tmp_path), "--no-progress"]) == 0
    from canon.matching.api import read_checkpoint

    ck = read_checkpoint(tmp_path / "run" / "last.pt")
    assert ck["step"] == 6 and ck["config"]["name"] == "cpu_small"


def test_quickstart_stops_when_a_step_fails(tmp_path, capsys):
    assert main(["--tiny", "--out", str(tmp_path), "--config", "no_such_preset",
                 "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "training failed" in err and "no preset 'no_such_preset'" in err
