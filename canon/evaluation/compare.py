"""Compare evaluation reports: their PCK curves in one plot and their numbers in one table.

``python -m canon compare REPORT[=LABEL] ... --out pck.png`` reads each report's
``summary.json`` (written by ``python -m canon.evaluate``; REPORT is the report folder or the
file) and draws the PCK curves together, the first one thicker (the reference), then prints
mean, median, flip rate and PCK area per report. Reports must score the same split and the
same number of pairs, or their numbers are not comparable: a mismatch is an error naming
both files. Example::

    python -m canon compare docs/results/faust_r_full=full docs/results/faust_r_euc=euc \\
        docs/results/faust_r_full_zoomout="full + ZoomOut" --out pck_models.png
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..command import run_command
from ..pictures.plots import plot_pck


class ReportError(ValueError):
    """A report that cannot be compared (names the file and the problem)."""


def read_summary(path) -> tuple[Path, dict]:
    """(path of summary.json, its contents) for a report folder or summary file; checks the
    fields the comparison uses (mean, median, split, n_pairs, pck thresholds and fractions)."""
    path = Path(path)
    if path.is_dir():
        path = path / "summary.json"
    if not path.is_file():
        raise ReportError(f"{path}: no such report (a canon.evaluate report folder or its "
                          f"summary.json)")
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ReportError(f"{path}: not readable as JSON ({e})") from None
    missing = [k for k in ("mean", "median", "split", "n_pairs", "pck") if k not in summary]
    pck = summary.get("pck") or {}
    if not missing and not {"thresholds_fraction_of_sqrt_area", "fraction"} <= set(pck):
        missing = ["pck.thresholds_fraction_of_sqrt_area / pck.fraction"]
    if missing:
        raise ReportError(f"{path}: not a canon.evaluate summary (missing {', '.join(missing)})")
    return path, summary


def check_comparable(reports: dict) -> None:
    """Raise ReportError unless every report scored the same split and number of pairs.

    reports: ``{label: (path, summary)}``.
    """
    items = list(reports.values())
    path0, first = items[0]
    for path, s in items[1:]:
        for key in ("split", "n_pairs"):
            if s[key] != first[key]:
                raise ReportError(f"{path} scored {key} = {s[key]!r} but {path0} "
                                  f"{key} = {first[key]!r}: not comparable")


def parse_report(spec: str) -> tuple[str, str]:
    """``"REPORT=label"`` -> (label, REPORT); the label defaults to the report folder's name."""
    path, _, label = spec.partition("=")
    if not path:
        raise ReportError(f"{spec!r}: expected REPORT[=LABEL]")
    if not label:
        p = Path(path)
        label = p.parent.name if p.name == "summary.json" else p.name
    return label, path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m canon compare",
                                description="PCK curves and numbers of several evaluation "
                                            "reports side by side.")
    p.add_argument("reports", nargs="+", metavar="REPORT[=LABEL]",
                   help="canon.evaluate report folder or its summary.json")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--title", default="", help="plot title (default: split and pair count)")
    return p


def main(argv=None) -> int:
    return run_command(build_parser(), _run, argv, (ReportError,))


def _run(args) -> int:
    reports = {}
    for spec in args.reports:
        label, path = parse_report(spec)
        reports[label] = read_summary(path)
    check_comparable(reports)
    first = next(iter(reports.values()))[1]
    curves = {f"{label}, mean {s['mean']:.2f}":
              (np.asarray(s["pck"]["thresholds_fraction_of_sqrt_area"]),
               np.asarray(s["pck"]["fraction"]))
              for label, (_, s) in reports.items()}
    out = Path(args.out)
    title = args.title or f"PCK, split {first['split']}, {first['n_pairs']} pairs"
    plot_pck(curves, out, title=title)
    width = max(len(k) for k in reports)
    print(f"{'report':<{width}}  pairs   mean  median  flip rate  PCK area  geodesics")
    for label, (_, s) in reports.items():
        flips = s.get("flip_rate")
        flips = "-" if flips is None else f"{100 * flips:.1f}%"
        auc = s["pck"].get("auc")
        auc = "-" if auc is None else f"{auc:.3f}"
        print(f"{label:<{width}}  {s['n_pairs']:5d}  {s['mean']:5.2f}  {s['median']:6.2f}  "
              f"{flips:>9}  {auc:>8}  {s.get('geodesics_method', '-')}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
