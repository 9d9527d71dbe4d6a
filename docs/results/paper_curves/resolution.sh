#!/usr/bin/env bash
# The resolution curve: the two k = 50 / k = 20 models of job.sh (5000 training shapes)
# scored with each FAUST_r test shape seen as a cloud of P of its vertices (farthest-point
# sampling; canon.evaluate --points P), P = 500, 1000, 2000, 3000; the full meshes are the
# jobs' own reports.   bash docs/results/paper_curves/resolution.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
FAUST=${FAUST:-/work/data/faust_r_heat}; RUNS=${RUNS:-/work/runs/paper_curves}
OUT=docs/results/paper_curves
for p in 500 1000 2000 3000; do
  python -m canon.evaluate --checkpoint "$RUNS/full_k50_n5000/framed.pt" --data "$FAUST" \
      --points "$p" --out "$OUT/full_k50_n5000_p$p" --no-progress
  python -m canon.evaluate --checkpoint "$RUNS/marin_k20_n5000/desc/framed.pt" --data "$FAUST" \
      --points "$p" --out "$OUT/marin_k20_n5000_p$p" --no-progress
done
