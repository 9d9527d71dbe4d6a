"""The README's main job, end to end on its tiny configuration."""
import json

from canon.quickstart import main


def test_quickstart_tiny_runs_end_to_end(tmp_path, capsys):
    assert main(["--tiny", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "quickstart finished" in out and "synthetic" in out
    summary = json.loads((tmp_path / "report_synthetic" / "summary.json").read_text())
    assert summary["n_pairs"] == 2 and summary["mean"] >= 0
    assert (tmp_path / "report_synthetic" / "pck.png").stat().st_size > 0
    assert (tmp_path / "run" / "best.pt").is_file()
    # a rerun resumes: nothing is prepared or trained again, the report is rewritten
    assert main(["--tiny", "--out", str(tmp_path), "--no-progress"]) == 0
    from canon.api import read_checkpoint

    ck = read_checkpoint(tmp_path / "run" / "last.pt")
    assert ck["step"] == 6 and ck["config"]["name"] == "cpu_small"


def test_quickstart_stops_when_a_step_fails(tmp_path, capsys):
    assert main(["--tiny", "--out", str(tmp_path), "--config", "no_such_preset",
                 "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "training failed" in err and "no preset 'no_such_preset'" in err
