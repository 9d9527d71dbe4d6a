"""``.ci/run``'s skip check and conftest.py's skip log: CI fails on a skip it did not expect
(anything but a real dataset being absent), and the dataset fixtures skip with the reason
it allows."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CI = REPO / ".ci" / "run"

SKIPPING_TESTS = '''
import pytest

def test_runs():
    pass

def test_needs_faust(faust_r_root):
    pass

def test_switched_off():
    pytest.skip("flaky, turned off for now")

@pytest.mark.skipif(True, reason="not on this platform")
def test_marked():
    pass
'''


def expected_pattern() -> re.Pattern:
    m = re.search(r"^EXPECTED_SKIP='(.*)'$", CI.read_text(), re.M)
    assert m, "EXPECTED_SKIP not found in .ci/run"
    return re.compile(m.group(1))


def check_skips(log) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(CI), "--check-skips", str(log)], capture_output=True,
                          text=True, timeout=60)


def run_pytest(tmp_path, body, datasets) -> tuple[subprocess.CompletedProcess, list]:
    """Run pytest on one test file with the repository's conftest.py as a plugin; returns
    the run and the skip log's (nodeid, reason) lines."""
    (tmp_path / "test_sample.py").write_text(body)
    log = tmp_path / "skips.log"
    env = {**os.environ, "CANON_SKIP_LOG": str(log), "CANON_DATASETS": str(datasets),
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "-p", "conftest", "test_sample.py"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    lines = [tuple(line.split("\t", 1)) for line in log.read_text().splitlines()]
    return run, lines


def test_the_dataset_skip_is_the_one_ci_allows(tmp_path, monkeypatch):
    import conftest

    monkeypatch.setattr(conftest, "DATASETS", tmp_path)          # no FAUST_r there
    with pytest.raises(pytest.skip.Exception) as e:
        conftest._dataset("FAUST_r")
    assert expected_pattern().search(str(e.value.msg))
    assert str(tmp_path / "FAUST_r") in str(e.value.msg)
    (tmp_path / "FAUST_r" / "off").mkdir(parents=True)           # present: no skip
    assert conftest._dataset("FAUST_r") == tmp_path / "FAUST_r"


def test_skip_log_records_every_skip_and_ci_fails_on_the_unexpected(tmp_path):
    run, lines = run_pytest(tmp_path, SKIPPING_TESTS, tmp_path / "no-datasets")
    assert run.returncode == 0, run.stdout + run.stderr
    reasons = dict(lines)
    assert set(reasons) == {"test_sample.py::test_needs_faust", "test_sample.py::test_switched_off",
                            "test_sample.py::test_marked"}
    assert reasons["test_sample.py::test_needs_faust"].startswith("dataset absent: FAUST_r")
    assert reasons["test_sample.py::test_switched_off"] == "flaky, turned off for now"
    assert reasons["test_sample.py::test_marked"] == "not on this platform"

    ci = check_skips(tmp_path / "skips.log")
    assert ci.returncode != 0
    assert "UNEXPECTED skip: test_sample.py::test_switched_off" in ci.stderr
    assert "UNEXPECTED skip: test_sample.py::test_marked" in ci.stderr
    assert "2 unexpected skip(s)" in ci.stderr
    assert "expected skip: test_sample.py::test_needs_faust" in ci.stdout


def test_ci_passes_when_only_datasets_are_absent_or_nothing_skips(tmp_path):
    only_data = "def test_needs_faust(faust_r_root):\n    pass\n"
    run, lines = run_pytest(tmp_path, only_data, tmp_path / "no-datasets")
    assert run.returncode == 0 and len(lines) == 1
    assert check_skips(tmp_path / "skips.log").returncode == 0
    # the datasets present (as where CI lays shared/ beside the clone): nothing skips
    (tmp_path / "data" / "FAUST_r" / "off").mkdir(parents=True)
    run, lines = run_pytest(tmp_path, only_data, tmp_path / "data")
    assert run.returncode == 0 and lines == []
    assert check_skips(tmp_path / "skips.log").returncode == 0


def test_a_module_skipped_at_collection_is_caught(tmp_path):
    body = 'import pytest\npytest.importorskip("no_such_module_xyz")\n\ndef test_a():\n    pass\n'
    run, lines = run_pytest(tmp_path, body, tmp_path)
    assert len(lines) == 1 and "no_such_module_xyz" in lines[0][1]
    assert check_skips(tmp_path / "skips.log").returncode != 0


def test_a_missing_skip_log_fails(tmp_path):
    ci = check_skips(tmp_path / "never-written.log")
    assert ci.returncode != 0 and "no skip log" in ci.stderr


def test_ci_script_keeps_the_no_tests_check():
    text = CI.read_text()
    assert re.search(r'if \[ "\$rc" -eq 5 \]; then\s+echo "CI: pytest collected no tests" '
                     r'>&2\s+exit 1', text)
    assert "CANON_SKIP_LOG=" in text and "check_skips \"$skip_log\"" in text
