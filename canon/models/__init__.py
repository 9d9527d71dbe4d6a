"""Shipped models: weights-only checkpoints installed with the package, loadable by name.

>>> import canon
>>> model = canon.load_model("faust_r")       # canon/models/faust_r.pt
>>> canon.models.names()
['faust_r', 'faust_r_euc', 'shrec16_partial', 'synthetic']

Every shipped model is three files in this folder, all written by :func:`build` from a
training checkpoint and its card (``checkpoints/NAME.pt`` + ``checkpoints/NAME.md``):

- ``NAME.pt``: a canon checkpoint with ``config``, ``arch``, ``model`` (the state_dict),
  ``step``, ``best_val`` and ``best_of`` (``"val"``, or ``"train_loss"`` for a run without a
  val split; absent in checkpoints older than it) only: no optimizer state, no RNG state (loads with
  :func:`canon.api.load_model`, ``weights_only=True``);
- ``NAME.md``: the checkpoint's card, copied verbatim;
- ``NAME.json``: what the build read from the checkpoint and the card: the source
  checkpoint's path and sha256, the card's facts (its ``- **key**: value`` lines), the rows
  of its "Scores" table, the config, step and best_val.

Nothing here is hand-edited: when a checkpoint (or its card) is replaced, one
``python -m canon models --build`` rewrites the three files, and :func:`card` computes the
shipped file's size and sha256 from the file itself. The registry is the set of
``NAME.json`` files in this folder; each may list aliases (``faust_r_full`` -> ``faust_r``).
"""
from __future__ import annotations

import hashlib
import json
import re
import shutil
import sys
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent

#: what ``--build`` ships by default: name -> (checkpoint relative to the source checkout,
#: aliases, reference RMS radius of the training shapes in their own units (see
#: :func:`canon.data.normalization`, mode "unit"), used to warn about inputs in other units
#: for models whose config has ``normalize: center``)
BUILD_SOURCES = {
    "faust_r": ("checkpoints/faust_r_full.pt", ["faust_r_full"], 0.28),
    "faust_r_euc": ("checkpoints/faust_r_euc.pt", [], 0.28),
    "synthetic": ("checkpoints/synthetic_full.pt", ["synthetic_full"], 0.42),
    "shrec16_partial": ("checkpoints/shrec16_partial.pt", ["partial"], None),
}

#: checkpoint keys a shipped model keeps (the rest, optimizer and rng, is training state)
KEEP_KEYS = ("config", "arch", "model", "step", "best_val", "best_of", "frame")  # frame: canon.frame


class UnknownModel(KeyError):
    """A model name that is not shipped."""

    def __str__(self):
        return self.args[0]


def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _entries() -> dict[str, dict]:
    out = {}
    for js in sorted(MODELS_DIR.glob("*.json")):
        try:
            meta = json.loads(js.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(meta, dict) and meta.get("format") == "canon.shipped_model":
            out[js.stem] = meta
    return out


def names() -> list[str]:
    """The shipped model names (without aliases), sorted."""
    return sorted(_entries())


def resolve(name: str) -> str:
    """A model name or alias -> the shipped name; :class:`UnknownModel` otherwise."""
    entries = _entries()
    if name in entries:
        return name
    for key, meta in entries.items():
        if name in meta.get("aliases", []):
            return key
    raise UnknownModel(f"{name!r} is not a shipped model (shipped: "
                       f"{', '.join(_display_names(entries)) or 'none; run python -m canon models --build'})")


def _display_names(entries) -> list[str]:
    return [k + (f" (alias {', '.join(m['aliases'])})" if m.get("aliases") else "")
            for k, m in sorted(entries.items())]


def model_path(name: str) -> Path:
    """The weights file of a shipped model (name or alias)."""
    key = resolve(name)
    path = MODELS_DIR / _entries()[key]["file"]
    if not path.is_file():
        raise UnknownModel(f"shipped model {key!r}: {path} is missing (reinstall canon or "
                           "rebuild with python -m canon models --build)")
    return path


def info(name: str) -> dict:
    """The build's record of a shipped model plus ``size`` (bytes) and ``sha256`` of its
    weights file, both computed from the file now."""
    key = resolve(name)
    meta = dict(_entries()[key])
    path = MODELS_DIR / meta["file"]
    meta["name"] = key
    meta["path"] = str(path)
    meta["size"] = path.stat().st_size
    meta["sha256"] = _sha256(path)
    return meta


def card(name: str) -> str:
    """A model's card as text: name, file, size, hashes, facts, config, scores."""
    m = info(name)
    cfg = m.get("config", {})
    lines = [f"{m['name']}" + (f"  (alias: {', '.join(m['aliases'])})" if m.get("aliases") else ""),
             f"  {m.get('title', '')}".rstrip(),
             f"  file: {m['path']}  ({m['size'] / 1e6:.2f} MB, weights only)",
             f"  sha256: {m['sha256']}",
             f"  from: {m['source']} (sha256 {m['source_sha256']}, "
             f"{m['source_size'] / 1e6:.2f} MB)"]
    if m.get("card_sha256_mismatch"):
        lines.append(f"  WARNING: the card states sha256 {m['card_sha256']}, the checkpoint "
                     "built from differs: the card may describe an older checkpoint")
    for key in ("training data", "losses", "steps", "validation", "architecture"):
        if key in m.get("facts", {}):
            lines.append(f"  {key}: {m['facts'][key]}")
    best = ("best training loss (the run had no val split)" if m.get("best_of") == "train_loss"
            else "best_val")
    lines.append(f"  step: {m.get('step')}, {best}: {_fmt(m.get('best_val'))}")
    lines.append("  config: " + ", ".join(f"{k}={cfg[k]}" for k in
                                           ("name", "k", "width", "norm", "normalize", "up_axis",
                                            "n_points", "lam", "gam", "rotation") if k in cfg))
    if m.get("scores"):
        lines.append("  test scores (mean geodesic error x100 / sqrt(target area)):")
        for row in m["scores"]:
            lines.append("    " + " | ".join(f"{k}: {v}" for k, v in row.items() if v))
    else:
        lines.append("  test scores: none in the card")
    return "\n".join(lines)


def _fmt(v):
    return f"{v:.3f}" if isinstance(v, float) else str(v)


# ----------------------------------------------------------------------------- build

def _strip_md(text: str) -> str:
    return re.sub(r"\*\*|`", "", text).strip()


def parse_card(text: str) -> dict:
    """Read a checkpoint card: title (first heading), facts (``- **key**: value`` bullets,
    continuation lines joined) and the rows of the first table under a "Scores" heading."""
    lines = text.splitlines()
    title = next((_strip_md(ln.lstrip("# ")) for ln in lines if ln.startswith("# ")), "")
    facts, key = {}, None
    for ln in lines:
        m = re.match(r"^- \*\*(.+?)\*\*:\s*(.*)$", ln)
        if m:
            key = m.group(1).strip()
            facts[key] = _strip_md(m.group(2))
        elif key and ln.startswith("  ") and ln.strip():
            facts[key] += " " + _strip_md(ln)
        else:
            key = None
    scores, in_scores, header = [], False, None
    for ln in lines:
        if ln.startswith("#"):
            if in_scores and scores:
                break
            in_scores = "score" in ln.lower()
            header = None
            continue
        if not in_scores:
            continue
        if ln.startswith("|"):
            cells = [_strip_md(c) for c in ln.strip().strip("|").split("|")]
            if header is None:
                header = cells
            elif not all(set(c) <= set("-: ") for c in cells):
                scores.append(dict(zip(header, cells)))
        elif header is not None and scores:
            break
    return {"title": title, "facts": facts, "scores": scores}


def build_one(name: str, checkpoint, *, aliases=(), reference_radius=None, out_dir=None) -> dict:
    """Write ``NAME.pt`` (weights only), ``NAME.md`` (the card next to the checkpoint,
    ``CHECKPOINT`` with suffix ``.md``) and ``NAME.json`` into ``out_dir`` (this folder)."""
    import torch  # noqa: F401  (read_checkpoint needs it)

    from ..api import read_checkpoint, save_checkpoint

    out_dir = Path(out_dir or MODELS_DIR)
    checkpoint = Path(checkpoint)
    ckpt = read_checkpoint(checkpoint)
    card_path = checkpoint.with_suffix(".md")
    card_text = card_path.read_text() if card_path.is_file() else ""
    parsed = parse_card(card_text)
    payload = {k: ckpt[k] for k in KEEP_KEYS if k in ckpt}
    save_checkpoint(out_dir / f"{name}.pt", payload)
    if card_text:
        shutil.copyfile(card_path, out_dir / f"{name}.md")
    src_sha = _sha256(checkpoint)
    stated = parsed["facts"].get("sha256", "")
    meta = {
        "format": "canon.shipped_model", "file": f"{name}.pt",
        "card": f"{name}.md" if card_text else None, "aliases": list(aliases),
        "source": str(checkpoint), "source_sha256": src_sha,
        "source_size": checkpoint.stat().st_size,
        "card_sha256": stated, "card_sha256_mismatch": bool(stated) and stated != src_sha,
        "title": parsed["title"], "facts": parsed["facts"], "scores": parsed["scores"],
        "config": ckpt["config"], "arch": ckpt["arch"], "step": ckpt.get("step"),
        "best_val": ckpt.get("best_val"), "best_of": ckpt.get("best_of"),
        "reference_radius": reference_radius,
    }
    (out_dir / f"{name}.json").write_text(json.dumps(meta, indent=1, default=str) + "\n")
    return meta


def build(root=".", only=None, out_dir=None) -> list[dict]:
    """Rebuild the shipped models from :data:`BUILD_SOURCES` (paths relative to ``root``,
    the source checkout); ``only``: a list of names to rebuild (default all)."""
    done = []
    for name, (rel, aliases, radius) in BUILD_SOURCES.items():
        if only and name not in only:
            continue
        done.append(build_one(name, Path(root) / rel, aliases=aliases,
                              reference_radius=radius, out_dir=out_dir))
    return done


def main(argv=None) -> int:
    """``python -m canon models [--build [NAME ...]] [--root DIR]``: print the cards."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m canon models",
                                 description="List the shipped models with their cards; "
                                             "--build regenerates them from the checkpoints.")
    ap.add_argument("--build", nargs="*", metavar="NAME", default=None,
                    help="rewrite canon/models/NAME.{pt,md,json} from the training checkpoints "
                         f"({', '.join(f'{k} <- {v[0]}' for k, v in BUILD_SOURCES.items())}); "
                         "no NAME: all")
    ap.add_argument("--root", default=".", help="source checkout holding checkpoints/ (default .)")
    ap.add_argument("--card", action="store_true", help="also print each full card (markdown)")
    args = ap.parse_args(argv)
    if args.build is not None:
        unknown = set(args.build) - set(BUILD_SOURCES)
        if unknown:
            ap.error(f"unknown model(s) {sorted(unknown)}; buildable: {sorted(BUILD_SOURCES)}")
        from ..api import CheckpointError

        try:
            built = build(args.root, args.build or None)
        except CheckpointError as e:
            print(f"error: {e} (run --build in the source checkout, or give --root)",
                  file=sys.stderr)
            return 2
        for meta in built:
            path = MODELS_DIR / meta["file"]
            print(f"built {path} ({path.stat().st_size / 1e6:.2f} MB) from {meta['source']} "
                  f"({meta['source_size'] / 1e6:.2f} MB)")
            if meta["card_sha256_mismatch"]:
                print(f"  WARNING: {meta['source']}'s card states sha256 {meta['card_sha256']}, "
                      f"the file's is {meta['source_sha256']}")
    entries = names()
    if not entries:
        print("no shipped models; build them with python -m canon models --build")
        return 1
    for i, name in enumerate(entries):
        print(("\n" if i else "") + card(name))
        if args.card:
            md = MODELS_DIR / f"{name}.md"
            if md.is_file():
                print("\n" + md.read_text())
    return 0
