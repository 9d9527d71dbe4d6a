"""``python -m canon quickstart``: the whole method end to end on data it generates itself.

1. prepares a small synthetic-human set with anny (``data_tools.prepare anny``; val and test
   shapes remeshed independently, heat geodesics for them);
2. trains the CPU preset on it (``canon.training.loop``; at its constant learning rate: a cosine decay
   over the 1000 steps measured no better, validation 14.80 vs 14.76);
3. evaluates the best checkpoint on the synthetic test split and, with ``--faust-r PATH``, on
   FAUST_r 080-099 (prepared with heat geodesics unless ``--geodesics exact``);
4. writes the reports under ``--out`` and prints the table.

Every step is resumable: rerunning the same command skips what is done (prepared shapes,
geodesic matrices, a finished training run). ``--tiny`` is a seconds-long configuration for
tests (toy shapes instead of anny).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from canon.evaluation.evaluate import main as evaluate
from canon.training.loop import main as train
from data_tools.prepare import main as prepare


def build_parser() -> argparse.ArgumentParser:
    """The quickstart's options."""
    p = argparse.ArgumentParser(prog="python -m canon quickstart", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/quickstart"),
                   help="folder for the data, the run and the reports")
    p.add_argument("--count", type=int, default=200, help="synthetic training shapes")
    p.add_argument("--val-count", type=int, default=8)
    p.add_argument("--test-count", type=int, default=8)
    p.add_argument("--config", default="cpu_small", help="training preset or YAML")
    p.add_argument("--steps", type=int, default=1000,
                   help="training steps (1000 fit the 15-minute budget on 2 cores)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=2, help="processes for data preparation")
    p.add_argument("--faust-r", type=Path, default=None, metavar="PATH",
                   help="also evaluate on FAUST_r 080-099 from this raw folder")
    p.add_argument("--geodesics", choices=["heat", "exact", "graph"], default="heat",
                   help="geodesics of the evaluated shapes (exact: ~minutes per shape)")
    p.add_argument("--max-pairs", type=int, default=None, help="evaluate at most N pairs per set")
    p.add_argument("--tiny", action="store_true", help="seconds-long run on toy shapes (tests)")
    p.add_argument("--no-progress", action="store_true")
    return p


class QuickstartError(RuntimeError):
    """A step of the quickstart failed (its own message was printed above)."""


def _check(rc, what: str) -> None:
    """Stop the quickstart when a step's ``main`` returned a nonzero exit status."""
    if rc not in (0, None):
        raise QuickstartError(f"{what} failed (exit status {rc}); see the message above")


def _step(title: str) -> float:
    print(f"\n=== {title}", flush=True)
    return time.time()


def main(argv=None) -> int:
    """Run the quickstart; returns 0 on success, 1 when a step failed."""
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except QuickstartError as e:
        print(f"quickstart: error: {e}", file=sys.stderr)
        return 1


def _run(args) -> int:
    """The three steps (see the module docstring)."""
    out: Path = args.out
    quiet = ["--no-progress"] if args.no_progress else []
    t_all = time.time()

    t = _step("1/3 prepare synthetic humans")
    data = out / "data" / ("toy" if args.tiny else "anny")
    if args.tiny:
        prep_args = ["toy", "--out", str(data), "--count", "6", "--val-count", "2",
                     "--test-count", "2", "--subdivisions", "2", "--geodesics", "graph",
                     "--seed", str(args.seed)]
    else:
        prep_args = ["anny", "--out", str(data), "--count", str(args.count), "--val-count",
                     str(args.val_count), "--test-count", str(args.test_count), "--seed",
                     str(args.seed), "--jobs", str(args.jobs), "--geodesics", args.geodesics,
                     "--preview", str(out / "anny_preview.png")]
    _check(prepare(prep_args + quiet), "preparing the synthetic humans")
    print(f"    {time.time() - t:.0f} s")

    t = _step("2/3 train")
    run = out / "run"
    steps = 6 if args.tiny else args.steps
    if (run / "last.pt").is_file():  # the run keeps the config it started with
        train_args = ["--data", str(data), "--out", str(run), "--resume"]
    else:
        train_args = ["--config", args.config, "--data", str(data), "--out", str(run),
                      "--seed", str(args.seed)]
    _check(train(train_args + ["--steps", str(steps), *quiet]), "training")
    ckpt = run / "best.pt" if (run / "best.pt").is_file() else run / "last.pt"
    print(f"    {time.time() - t:.0f} s")

    t = _step("3/3 evaluate")
    sets = [("synthetic", data)]
    if args.faust_r is not None:
        faust = out / "data" / "faust_r"
        _check(prepare(["faust_r", "--root", str(args.faust_r), "--out", str(faust), "--jobs",
                        str(args.jobs), "--geodesics", args.geodesics, "--geodesic-splits",
                        "test", *quiet]), "preparing FAUST_r")
        sets.append(("faust_r", faust))
    rows = []
    for name, folder in sets:
        report = out / f"report_{name}"
        eval_args = ["--checkpoint", str(ckpt), "--data", str(folder), "--out", str(report),
                     "--split", "test", *quiet]
        if args.max_pairs:
            eval_args += ["--max-pairs", str(args.max_pairs)]
        _check(evaluate(eval_args), f"evaluation on {name}")
        summary = json.loads((report / "summary.json").read_text())
        rows.append((name, summary))
    print(f"    {time.time() - t:.0f} s")

    print(f"\nquickstart finished in {time.time() - t_all:.0f} s; checkpoint {ckpt}")
    print(f"{'test set':<12} {'pairs':>6} {'mean err x100':>14} {'median':>8} {'flip rate':>10}"
          f"  geodesics")
    for name, s in rows:
        flip = s.get("flip_rate")
        flip = "n/a" if flip is None else f"{100 * flip:.1f}%"
        print(f"{name:<12} {s['n_pairs']:>6} {s['mean']:>14.2f} {s['median']:>8.2f} "
              f"{flip:>10}  {s.get('geodesics_method', '?')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
