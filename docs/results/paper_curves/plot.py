"""The paper's curves from the reports of ``job.sh`` / ``resolution.sh``: three PNGs, canon
and Marin et al. 2020 on the same axes (the tables are ``python -m canon tables`` blocks of
docs/results.md, from the same reports).

    python docs/results/paper_curves/plot.py          (from the repository root)

Reads ``docs/results/paper_curves/NAME/summary.json`` (``python -m canon.evaluate``
reports); a point whose report is missing is left out and named on stderr. Writes
``curve_k.png``, ``curve_shapes.png`` and ``curve_points.png`` beside this file.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
K_CANON, K_MARIN = (10, 20, 50, 80), (10, 20)
SHAPES = (1000, 3000, 5000)
POINTS = (500, 1000, 2000, 3000)          # and the full meshes (~5000 vertices)
METHODS = {"canon": "canon (full loss, k = 50 unless varied)",
           "marin": "Marin et al. 2020 (k = 20, d = 40 unless varied)"}


def summary(name: str) -> dict | None:
    path = HERE / name / "summary.json"
    if not path.is_file():
        print(f"missing report: {path}", file=sys.stderr)
        return None
    return json.loads(path.read_text())


def series(names: dict) -> tuple[list, list, list]:
    """{x: report name} -> (xs, means, summaries) of the reports that exist."""
    xs, ys, ss = [], [], []
    for x, name in names.items():
        s = summary(name)
        if s is not None:
            xs.append(x), ys.append(s["mean"]), ss.append(s)
    return xs, ys, ss


def curves() -> dict:
    """{figure: {method: {x: report name}}} of the three curves."""
    full_mesh = 5000      # drawn at the FAUST_r test meshes' vertex count
    return {
        "k": {"canon": {k: f"full_k{k}_n5000" for k in K_CANON},
              "marin": {k: f"marin_k{k}_n5000" for k in K_MARIN}},
        "shapes": {"canon": {n: f"full_k50_n{n}" for n in SHAPES},
                   "marin": {n: f"marin_k20_n{n}" for n in SHAPES}},
        "points": {"canon": {**{p: f"full_k50_n5000_p{p}" for p in POINTS},
                             full_mesh: "full_k50_n5000_pall"},
                   "marin": {**{p: f"marin_k20_n5000_p{p}" for p in POINTS},
                             full_mesh: "marin_k20_n5000_pall"}},
    }


LABELS = {"k": ("embedding size k (canon) / basis size k (Marin)", "curve_k.png"),
          "shapes": ("training shapes (anny humans)", "curve_shapes.png"),
          "points": ("test points per shape (5000: every vertex of the FAUST_r meshes)",
                     "curve_points.png")}
#: the standard protocol (full meshes, scored at the reference samples), beside the curve
REFERENCE = {"canon": "full_k50_n5000", "marin": "marin_k20_n5000"}


def plot(figure: str, data: dict) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 3.6), dpi=120)
    ax = fig.add_subplot()
    for method, names in data.items():
        xs, ys, ss = series(names)
        if xs:
            line, = ax.plot(xs, ys, "o-", label=METHODS[method])
            ref = summary(REFERENCE[method]) if figure == "points" else None
            if ref is not None:
                ax.plot([5000], [ref["mean"]], "s", mfc="none", color=line.get_color(),
                        label="  the same, full meshes at the reference samples")
        if figure == "points":
            floor = [(x, s.get("sampling_floor_mean_of_pair_means")) for x, s in zip(xs, ss)]
            floor = [(x, f) for x, f in floor if f is not None]
            if floor and method == "canon":
                ax.plot(*zip(*floor), "k:", label="sampling floor (best map onto the cloud)")
    xlabel, png = LABELS[figure]
    ax.set_xlabel(xlabel)
    ax.set_ylabel("FAUST_r test mean geodesic error (x100)")
    if figure != "k":
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(sorted({x for names in data.values() for x in names}))
        ax.set_xticklabels([str(x) for x in ax.get_xticks()])
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("trained on anny humans, 2500 steps a stage; FAUST_r test, 380 pairs",
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / png)
    return HERE / png


def main() -> int:
    for figure, data in curves().items():
        print(f"wrote {plot(figure, data)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
