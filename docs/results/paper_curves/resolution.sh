#!/usr/bin/env bash
# The resolution curve: the two k = 50 / k = 20 models of job.sh (5000 training shapes)
# scored with each FAUST_r test shape seen as a cloud of P of its vertices (farthest-point
# sampling; canon.evaluate --points P), P = 500, 1000, 2000, 3000, and "all" (P above every
# shape's vertex count: the whole mesh, scored at every vertex, the same measure); the
# reference-sample protocol on the full meshes is the jobs' own reports.
#   bash docs/results/paper_curves/resolution.sh [P ...]
set -euo pipefail
cd "$(dirname "$0")/../../.."
FAUST=${FAUST:-/work/data/faust_r_heat}; RUNS=${RUNS:-/work/runs/paper_curves}
OUT=docs/results/paper_curves
points=("$@"); [[ ${#points[@]} -gt 0 ]] || points=(500 1000 2000 3000 all)
for p in "${points[@]}"; do
  n=$p; [[ $p == all ]] && n=1000000
  python -m canon.evaluate --checkpoint "$RUNS/full_k50_n5000/framed.pt" --data "$FAUST" \
      --points "$n" --out "$OUT/full_k50_n5000_p$p" --no-progress
  python -m canon.evaluate --checkpoint "$RUNS/marin_k20_n5000/desc/framed.pt" --data "$FAUST" \
      --points "$n" --out "$OUT/marin_k20_n5000_p$p" --no-progress
done
