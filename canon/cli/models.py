"""``python -m canon models``: list the shipped models (:mod:`canon.models`, two lines each),
print one's card, or ship a finished training run (``--build NAME CHECKPOINT``)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from data_tools.cache import file_sha256

from ..checkpoint import CheckpointError
from ..models import KEEP_KEYS, MODELS_DIR, UnknownModel, _entries, card, listing, names


def build_one(name: str, checkpoint, *, aliases=None, reference_radius=None,
              zoomout_schedule=None, partial_schedule=None, out_dir=None) -> dict:
    """Write ``NAME.pt`` (the weights of training checkpoint ``checkpoint``, no training
    state) and ``NAME.json`` into ``out_dir`` (default: this folder), beside the card
    ``NAME.md`` that must already be there. ``aliases`` / ``reference_radius`` /
    ``zoomout_schedule`` / ``partial_schedule`` ((k0, k1, step), the model's own ZoomOut sizes
    for two full shapes / for a part matched to its whole, chosen on its validation pairs):
    None keeps those of an existing ``NAME.json``. Returns the record written."""
    from ..matching.api import read_checkpoint, save_checkpoint  # torch: only to build

    out_dir = Path(out_dir or MODELS_DIR)
    checkpoint = Path(checkpoint)
    if not (out_dir / f"{name}.md").is_file():
        raise CheckpointError(f"{out_dir / f'{name}.md'}: no card; write the card first "
                              "(what the model is for, its inputs, scores and commands)")
    old = _entries(out_dir).get(name, {})
    ckpt = read_checkpoint(checkpoint)
    kept = {k: ckpt[k] for k in KEEP_KEYS if k in ckpt}
    for key, given in (("zoomout_schedule", zoomout_schedule),
                       ("partial_schedule", partial_schedule)):
        schedule = old.get(key) if given is None else given
        if schedule is not None:
            kept[key] = [int(v) for v in schedule]
    save_checkpoint(out_dir / f"{name}.pt", kept)
    meta = {
        "format": "canon.shipped_model", "file": f"{name}.pt", "card": f"{name}.md",
        "aliases": list(old.get("aliases", []) if aliases is None else aliases),
        "reference_radius": old.get("reference_radius") if reference_radius is None
        else reference_radius,
        "source_sha256": file_sha256(checkpoint), "source_size": checkpoint.stat().st_size,
        "config": ckpt["config"], "arch": ckpt["arch"], "step": ckpt.get("step"),
        "best_val": ckpt.get("best_val"), "best_of": ckpt.get("best_of"),
        "zoomout_schedule": kept.get("zoomout_schedule"),
        "partial_schedule": kept.get("partial_schedule"),
    }
    (out_dir / f"{name}.json").write_text(json.dumps(meta, indent=1, default=str) + "\n")
    return meta


def main(argv=None) -> int:
    """``python -m canon models [NAME] [--build NAME CHECKPOINT ...]``."""
    ap = argparse.ArgumentParser(prog="python -m canon models",
                                 description="List the shipped models (two lines each), print "
                                             "one's card, or ship a trained checkpoint.")
    ap.add_argument("name", nargs="?", help="print this model's card (a name or an alias)")
    ap.add_argument("--build", nargs=2, metavar=("NAME", "CHECKPOINT"),
                    help="write canon/models/NAME.pt (weights only) and NAME.json from a "
                         "training checkpoint; the card canon/models/NAME.md must exist")
    ap.add_argument("--alias", action="append", default=None,
                    help="with --build: another name the model loads by (repeatable; default: "
                         "the existing model's aliases)")
    ap.add_argument("--reference-radius", type=float, default=None,
                    help="with --build: RMS radius of the training shapes in their units, for "
                         "models with normalize: center (default: the existing model's)")
    ap.add_argument("--zoomout", default=None, metavar="K0:K1:STEP",
                    help="with --build: the model's own ZoomOut sizes for two full shapes, "
                         "chosen on its validation pairs; what --refine zoomout uses where no "
                         "sizes are given (default: the existing model's, else the library's)")
    ap.add_argument("--partial", default=None, metavar="K0:K1:STEP",
                    help="with --build: the model's own partial ZoomOut sizes (of the whole) "
                         "for a part matched to its whole, chosen on its validation pairs; "
                         "what --refine partial uses where no sizes are given (default: the "
                         "existing model's, else the library's)")
    args = ap.parse_args(argv)
    if args.build is not None:
        name, ckpt = args.build
        try:
            from ..matching.refine import parse_schedule  # scipy: only to build

            full, part = (None if text is None else parse_schedule(text)
                          for text in (args.zoomout, args.partial))
            build_one(name, ckpt, aliases=args.alias, reference_radius=args.reference_radius,
                      zoomout_schedule=full, partial_schedule=part)
        except (CheckpointError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        path = MODELS_DIR / f"{name}.pt"
        print(f"built {path} ({path.stat().st_size / 1e6:.2f} MB) from {ckpt}")
        return 0
    if args.name is not None:
        try:
            print(card(args.name))
        except UnknownModel as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return 0
    entries = names()
    if not entries:
        print("no shipped models")
        return 1
    for name in entries:
        print(listing(name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
