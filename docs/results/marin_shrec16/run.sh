#!/usr/bin/env bash
# Marin et al. 2020 on SHREC'16 partial (issue 19 item 1), with the shipped partial model's
# input handling (partial_cpu: 1024 points, unit scale, +-30 deg about z, z up): stage 1
# (basis, k = 20) then stage 2 (descriptors, d = 40), each STEPS (3500: the shipped partial
# model's 1000 + 2250 steps, rounded up), cosine 1e-3 -> 1e-5; scored with the contest's measure.
#   bash docs/results/marin_shrec16/run.sh       (resumes a cut-off stage)
set -euo pipefail
cd "$(dirname "$0")/../../.."
DATA=${DATA:-/work/data/shrec16}; RUN=${RUN:-/work/runs/marin_shrec16}; STEPS=${STEPS:-3500}
IN=(--set n_points=1024 --set normalize=unit --set rotation=up --set rotation_deg=30
    --set up_axis=2 --set val_pairs=16 --set val_every=250 --set ckpt_every=250
    --set lr_schedule=cosine --set lr_min=1e-5 --set lr_decay_steps="$STEPS")
stage() {  # stage RUN ARGS...
  local run=$1; shift
  [[ -f $run/done ]] && return
  if [[ -f $run/last.pt ]]; then
    python -m canon.train --data "$DATA" --out "$run" --resume --steps "$STEPS" --no-progress
  else
    python -m canon.train --config marin_cpu --data "$DATA" --out "$run" --steps "$STEPS" \
        "${IN[@]}" "$@" --no-progress
  fi
  touch "$run/done"
}
stage "$RUN/basis"
stage "$RUN/desc" --set marin_stage=desc --init "$RUN/basis/best.pt"
OUT=docs/results/marin_shrec16
python -m canon.evaluate --checkpoint "$RUN/desc/best.pt" --data "$DATA" --out "$OUT" --no-progress
mkdir -p "$OUT/logs/basis" "$OUT/logs/desc"
for s in basis desc; do cp "$RUN/$s/log.csv" "$RUN/$s/train.log" "$OUT/logs/$s/"; done
