"""The docs a user reads: short where promised, no machine paths, no tracker references, and
every report they cite present in the tree."""
import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MACHINE_PATH = re.compile(r"(?<![\w.])/(?:work|tmp|home|root|Users)/")
TRACKER = re.compile(r"\b(?:issue|item)s? \d+", re.IGNORECASE)
CITED = re.compile(r"docs/results/[\w./-]*\w")


def _tracked(*patterns):
    out = subprocess.run(["git", "ls-files", *patterns], cwd=REPO, capture_output=True,
                         text=True, check=True).stdout.split()
    return [REPO / f for f in out if (REPO / f).is_file()]


def _user_docs():
    return _tracked("README.md", "docs/*.md", "canon/models/*.md")


def test_docs_folder_is_small():
    assert len(_tracked("docs")) <= 250


def test_no_machine_paths_in_docs_and_reports():
    text_files = [f for f in _tracked("README.md", "docs", "canon/models")
                  if f.suffix in (".md", ".json", ".csv", ".yaml", ".txt", ".sh", ".py")]
    bad = [f"{f.relative_to(REPO)}:{i + 1}" for f in text_files
           for i, line in enumerate(f.read_text(encoding="utf-8").splitlines())
           if MACHINE_PATH.search(line)]
    assert not bad, bad[:10]


def test_no_tracker_references_in_docs():
    bad = [f"{f.relative_to(REPO)}:{i + 1}" for f in _user_docs()
           for i, line in enumerate(f.read_text(encoding="utf-8").splitlines())
           if TRACKER.search(line)]
    assert not bad, bad[:10]


def test_every_cited_report_is_in_the_tree():
    missing = []
    for f in _user_docs():
        for m in CITED.finditer(f.read_text(encoding="utf-8")):
            path = m.group(0).split("{")[0].rstrip("*_")
            if not (REPO / path).exists():
                missing.append(f"{f.relative_to(REPO)}: {m.group(0)}")
    assert not missing, missing


def test_readme_is_short():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.split()) <= 900
    for para in re.split(r"\n\s*\n", text):
        if para.startswith("Protocol"):
            assert len(para.split()) <= 80, para[:60]
