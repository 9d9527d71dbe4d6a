"""Validation curves of training runs: read ``log.csv`` files, compare runs in one plot.

``python -m canon curves RUN [RUN ...] --out curves.png`` draws the validation error the
training loop logs (``val_err`` in ``log.csv``, every ``val_every`` steps) against the step,
one line per run, and prints each run's best. A RUN is a run folder (its ``log.csv``) or a
``log.csv`` path, optionally ``=LABEL``; ``A+B+C`` chains stages that started from each
other's ``best.pt`` (``canon.training.loop --init A/best.pt``): stage B's steps are shifted by the
step at which A's validation error was lowest, so the line follows the weights that were
carried on (A's tail after its best is drawn too, though B did not start from it).

Example, the ablation at one budget::

    python -m canon curves runs/faust_r_full=full runs/faust_r_euc=euc \\
        runs/faust_r_euc_comm=euc+comm --out ablation.png
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from ..command import run_command
from ..pictures.plots import plot_curves


class CurveError(ValueError):
    """A log file that cannot be read as a training curve (names the file and the problem)."""


def _log_path(path) -> Path:
    path = Path(path)
    if path.is_dir():
        path = path / "log.csv"
    if not path.is_file():
        raise CurveError(f"{path}: no such training log (a run folder with log.csv, or a "
                         f"log.csv file)")
    return path


def read_curve(path) -> tuple[np.ndarray, np.ndarray]:
    """Validation curve of one run: (steps (t,) int64, val_err (t,) float64), by step.

    ``path``: a run folder or its ``log.csv``. Rows without a validation error (the
    loss-only rows) are skipped; a step logged twice (a resumed run) keeps its last row.
    Raises CurveError if the file lacks the ``step``/``val_err`` columns, has an unreadable
    value, or holds no validation error at all.
    """
    path = _log_path(path)
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if not reader.fieldnames or not {"step", "val_err"} <= set(reader.fieldnames):
            raise CurveError(f"{path}: not a canon.train log (needs the columns step and "
                             f"val_err, found {reader.fieldnames})")
        by_step = {}
        for line, row in enumerate(reader, start=2):
            if not row.get("val_err"):
                continue
            try:
                by_step[int(row["step"])] = float(row["val_err"])
            except (TypeError, ValueError):
                raise CurveError(f"{path}, line {line}: unreadable step or val_err "
                                 f"({row.get('step')!r}, {row.get('val_err')!r})") from None
    if not by_step:
        raise CurveError(f"{path}: no validation error logged (did the run reach "
                         f"val_every steps?)")
    steps = np.array(sorted(by_step), dtype=np.int64)
    return steps, np.array([by_step[s] for s in steps], dtype=np.float64)


def chain_curves(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Join stages that started from each other's best weights into one curve.

    curves: ``[(steps, values), ...]`` in training order. Stage k+1's steps are shifted by
    the (shifted) step of stage k's lowest value, where its ``best.pt`` was saved.
    """
    steps_out, values_out, offset = [], [], 0
    for steps, values in curves:
        steps_out.append(steps + offset)
        values_out.append(values)
        offset = int(steps[int(np.argmin(values))]) + offset
    return np.concatenate(steps_out), np.concatenate(values_out)


def parse_run(spec: str) -> tuple[str, list[str]]:
    """``"A+B=label"`` -> (label, [A, B]); the label defaults to the last stage's name."""
    paths, _, label = spec.partition("=")
    parts = [p for p in paths.split("+") if p]
    if not parts:
        raise CurveError(f"{spec!r}: expected RUN[+RUN...][=LABEL]")
    if not label:
        last = Path(parts[-1])
        label = last.parent.name if last.name == "log.csv" else last.name
    return label, parts


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m canon curves",
        description="Plot and compare the validation curves of training runs.")
    p.add_argument("runs", nargs="+", metavar="RUN[+RUN...][=LABEL]",
                   help="run folder or log.csv; '+' chains stages started from best.pt")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--title", default="", help="plot title")
    return p


def main(argv=None) -> int:
    return run_command(build_parser(), _run, argv, (CurveError,))


def _run(args) -> int:
    curves = {}
    for spec in args.runs:
        label, parts = parse_run(spec)
        curves[label] = chain_curves([read_curve(p) for p in parts])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_curves(curves, out, title=args.title)
    width = max(len(k) for k in curves)
    print(f"{'run':<{width}}  best val  at step  last val  last step")
    for label, (steps, values) in curves.items():
        i = int(np.argmin(values))
        print(f"{label:<{width}}  {values[i]:8.3f}  {steps[i]:7d}  {values[-1]:8.3f}  "
              f"{steps[-1]:9d}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
