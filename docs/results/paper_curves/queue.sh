#!/usr/bin/env bash
# Every point of the curves and the ablation, two jobs at a time, one thread each (2 cores).
# (Marin stops at k = 20: its descriptor dimension d = 40 must be >= k.)
#   bash docs/results/paper_curves/queue.sh [JOB ...]     (default: all, in this order)
set -uo pipefail
here=$(dirname "$0")
jobs=("$@")
[[ ${#jobs[@]} -gt 0 ]] || jobs=(full_k50_n5000 marin_k20_n5000 euc_n5000 euccomm_n5000
  full_k50_n1000 full_k50_n3000 marin_k20_n1000 marin_k20_n3000 full_k10_n5000
  full_k20_n5000 full_k80_n5000 marin_k10_n5000 full_k50_n5000_s1 euc_n5000_s1 euccomm_n5000_s1)
mkdir -p "${RUNS:-/work/runs/paper_curves}"
printf '%s\n' "${jobs[@]}" | OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 xargs -P 2 -I{} \
  bash -c "bash $here/job.sh {} > \${RUNS:-/work/runs/paper_curves}/{}.out 2>&1; echo \"{} rc=\$?\""
