#!/usr/bin/env bash
# One point of the paper's curves and ablation (issue 19 item 3, issue 15 item 5): train from
# scratch on the anny_mix4 humans at one fixed budget, attach the shipped canonical frame,
# score on FAUST_r test (380 pairs, heat v2 geodesics, nearest neighbours).
#   bash docs/results/paper_curves/job.sh NAME      (NAME: see the case below)
# Environment: DATA (anny_mix4), FAUST (faust_r_heat), RUNS (run folders), STEPS (2500).
# Resumes: a run with last.pt continues (--resume), a finished stage is skipped.
set -euo pipefail
cd "$(dirname "$0")/../../.."
DATA=${DATA:-/work/data/anny_mix4}; FAUST=${FAUST:-/work/data/faust_r_heat}
RUNS=${RUNS:-/work/runs/paper_curves}; STEPS=${STEPS:-2500}
OUT=docs/results/paper_curves; name=$1
# NAME_sS: the same point with seed S (default 0): a seed replicate
seed=0; base=$name
if [[ $name =~ ^(.*)_s([0-9]+)$ ]]; then base=${BASH_REMATCH[1]}; seed=${BASH_REMATCH[2]}; fi
SCHED=(--steps "$STEPS" --set lr_schedule=cosine --set lr_decay_steps="$STEPS"
       --set lr_min=1e-5 --set val_every=250 --set ckpt_every=250 --no-progress)
# Marin et al. 2020 with canon's input handling (unit scale, area sampling, canonical frame).
MARIN_IN=(--set normalize=unit --set sampling=area --set rotation=up --set rotation_deg=15)

train() {  # train RUN ARGS...: one stage, resumed if cut off, skipped when done
  local run=$1; shift
  if [[ -f $run/done ]]; then return; fi
  if [[ -f $run/last.pt ]]; then   # cut off: continue bit for bit, config from last.pt
    python -m canon.train --data "$DATA" --out "$run" --resume --steps "$STEPS" --no-progress
  else
    python -m canon.train --data "$DATA" --out "$run" "${SCHED[@]}" --seed "$seed" "$@"
  fi
  touch "$run/done"
}

case $base in
  full_k*_n*) k=${base#full_k}; k=${k%_n*}; n=${base##*_n}
              train "$RUNS/$name" --config synthetic_cpu --set k="$k" --set train_shapes="$n" ;;
  euc_n5000)  train "$RUNS/$name" --config synthetic_cpu --set lam=0 --set gam=0 --set train_shapes=5000 ;;
  euccomm_n5000) train "$RUNS/$name" --config synthetic_cpu --set lam=0 --set train_shapes=5000 ;;
  marin_k*_n*) k=${base#marin_k}; k=${k%_n*}; n=${base##*_n}
              train "$RUNS/$name/basis" --config marin_cpu "${MARIN_IN[@]}" --set k="$k" --set train_shapes="$n"
              train "$RUNS/$name/desc" --config marin_cpu "${MARIN_IN[@]}" --set k="$k" --set train_shapes="$n" \
                    --set marin_stage=desc --init "$RUNS/$name/basis/best.pt" ;;
  *) echo "unknown job $name" >&2; exit 2 ;;
esac
run=$RUNS/$name; [[ -d $run/desc ]] && run=$run/desc
python -m canon.frame attach --model "$run/best.pt" --frame checkpoints/synthetic_full.pt --out "$run/framed.pt"
python -m canon.evaluate --checkpoint "$run/framed.pt" --data "$FAUST" --out "$OUT/$name" --no-progress
mkdir -p "$OUT/$name/logs"
for f in $(cd "$RUNS/$name" && find . -name log.csv -o -name train.log); do
  d=$OUT/$name/logs/$(dirname "$f"); mkdir -p "$d"; cp "$RUNS/$name/$f" "$d/"
done
