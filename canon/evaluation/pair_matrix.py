"""Per-pair errors as a matrix: which sources and targets a model fails on, by shape or group.

``python -m canon pairs REPORT [--group REGEX] [--out PNG]`` reads a report's ``pairs.csv``
(written by ``python -m canon.evaluate``; REPORT is the report folder or the file) and prints
the mean pair error of every (source group, target group) cell, then the means of pairs
within a group and across groups and each group's mean as source and as target. ``--group``
names the group of a shape by the first capture group of a regular expression searched in
its name; without it every shape is its own group. ``--out`` draws the matrix
(:func:`canon.pictures.plots.plot_pair_matrix`). A cell is the mean of its pairs' mean errors (the
pairs of a dataset have about the same number of evaluation points). Example, FAUST's poses
(``tr_reg_SSP``: subject SS, pose P)::

    python -m canon pairs docs/results/synthetic_full_faust --group 'tr_reg_\\d\\d(\\d)'
"""
from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..command import run_command
from ..pictures.plots import plot_pair_matrix


class PairsError(ValueError):
    """A pairs file or grouping that cannot be read (names the file or shape and the problem)."""


def group_matrix(pairs: Iterable[tuple[str, str, float]],
                 group: Callable[[str], str] = str) -> tuple[list, np.ndarray]:
    """Mean value per (source group, target group).

    pairs: ``(source, target, value)`` triples; group: shape name -> group label.
    Returns ``(labels, M)``: the sorted group labels and M (g, g) float64, ``M[i, j]`` the mean
    value of the pairs from group labels[i] to group labels[j], NaN where there is none.
    """
    sums: dict[tuple[str, str], list] = {}
    labels = set()
    for source, target, value in pairs:
        a, b = group(source), group(target)
        labels.update((a, b))
        sums.setdefault((a, b), []).append(float(value))
    labels = sorted(labels)
    index = {label: i for i, label in enumerate(labels)}
    m = np.full((len(labels), len(labels)), np.nan)
    for (a, b), values in sums.items():
        m[index[a], index[b]] = float(np.mean(values))
    return labels, m


def read_pairs(path) -> tuple[Path, list[tuple[str, str, float]]]:
    """(path of pairs.csv, its ``(source, target, mean)`` rows) for a report folder or file;
    rows without a mean (not scored) are left out."""
    path = Path(path)
    if path.is_dir():
        path = path / "pairs.csv"
    if not path.is_file():
        raise PairsError(f"{path}: no such report (a canon.evaluate report folder or its "
                         f"pairs.csv)")
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = {"source", "target", "mean"} - set(reader.fieldnames or ())
            if missing:
                raise PairsError(f"{path}: not a canon.evaluate pairs.csv (no column "
                                 f"{', '.join(sorted(missing))})")
            rows = []
            for line, row in enumerate(reader, start=2):
                if not row["mean"]:
                    continue
                try:
                    rows.append((row["source"], row["target"], float(row["mean"])))
                except (TypeError, ValueError):
                    raise PairsError(f"{path}, line {line}: mean {row['mean']!r} is not a "
                                     f"number") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise PairsError(f"{path}: not readable ({e})") from None
    if not rows:
        raise PairsError(f"{path}: no scored pairs")
    return path, rows


def regex_group(pattern: str) -> Callable[[str], str]:
    """Shape name -> the first capture group of ``pattern`` searched in it (the whole match
    if the pattern has no group); a name it does not match is a PairsError."""
    try:
        rx = re.compile(pattern)
    except re.error as e:
        raise PairsError(f"--group {pattern!r}: not a regular expression ({e})") from None

    def group(name: str) -> str:
        m = rx.search(name)
        if m is None:
            raise PairsError(f"--group {pattern!r} does not match shape {name!r}")
        return m.group(1) if rx.groups else m.group(0)

    return group


def format_table(labels: list, m: np.ndarray) -> str:
    """The matrix as text (rows: source groups, columns: target groups), then the within- and
    across-group means and each group's mean as source and as target."""
    w = max(6, max(len(label) for label in labels) + 1)
    lines = ["source \\ target".ljust(w) + "".join(f"{label:>{w}}" for label in labels)]
    for label, row in zip(labels, m):
        lines.append(f"{label:<{w}}" + "".join("-".rjust(w) if np.isnan(v) else f"{v:>{w}.2f}"
                                               for v in row))
    eye = np.eye(len(labels), dtype=bool)

    def mean(values):
        values = values[np.isfinite(values)]
        return f"{values.mean():.2f}" if values.size else "-"

    lines.append(f"within a group {mean(m[eye])}, across groups {mean(m[~eye])} "
                 "(means of the cells)")
    as_source = [mean(row) for row in m]
    as_target = [mean(col) for col in m.T]
    lines.append("as source: " + ", ".join(f"{a} {v}" for a, v in zip(labels, as_source)))
    lines.append("as target: " + ", ".join(f"{a} {v}" for a, v in zip(labels, as_target)))
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m canon pairs",
                                description="A report's per-pair errors as a source x target "
                                            "matrix, by shape or by group.")
    p.add_argument("report", help="canon.evaluate report folder or its pairs.csv")
    p.add_argument("--group", default=None, metavar="REGEX",
                   help="group shapes by the first capture group of REGEX in their names")
    p.add_argument("--out", default=None, help="PNG of the matrix to write")
    p.add_argument("--title", default="", help="plot title (default: the report's path)")
    return p


def main(argv=None) -> int:
    return run_command(build_parser(), _run, argv, (PairsError,))


def _run(args) -> int:
    path, rows = read_pairs(args.report)
    group = regex_group(args.group) if args.group else str
    labels, m = group_matrix(rows, group)
    print(f"{path}: {len(rows)} pairs, {len(labels)} "
          f"{'groups' if args.group else 'shapes'}; mean pair error (x100)")
    print(format_table(labels, m))
    if args.out:
        what = f"grouped by {args.group}" if args.group else "per pair"
        plot_pair_matrix(labels, m, args.out, title=args.title or f"{path.parent.name}: {what}",
                         label="mean of the pairs' mean errors (x100)")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
