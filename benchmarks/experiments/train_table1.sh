#!/usr/bin/env bash
# Trains the five attention variants of Table 1 (configs/dcdnet_cpu_att_*.yaml) from scratch,
# each for the same number of optimiser steps (the configs' max_steps), one after another,
# then exports each run's last weights (final.pt: at an equal step budget the last weights
# are compared, not the best validated ones) and copies them with the config and logs to
# training/<name>/. A run with a checkpoint is resumed (exactly: the same batches as an
# uninterrupted run) up to the step budget.
#   bash benchmarks/experiments/train_table1.sh [variants...]
set -euo pipefail
cd "$(dirname "$0")/../.."
VARIANTS=("${@:-none s c s_c c_s}")
BIN=${BIN:-.venv/bin}
for v in ${VARIANTS[@]}; do
  name="dcdnet_cpu_att_${v}"
  ckpt="runs/$name/checkpoint.pt"
  resume=()
  if [ -f "$ckpt" ]; then
    resume=(--resume "$ckpt")
    done_steps=$("$BIN/python" -c "import torch,sys; print(torch.load(sys.argv[1], weights_only=False)['step'])" "$ckpt")
    budget=$(grep -E '^max_steps:' "configs/$name.yaml" | awk '{print $2}')
    if [ "$done_steps" -ge "$budget" ]; then
      echo "== $name: $done_steps steps done (budget $budget)"
      resume=(skip)
    fi
  fi
  if [ "${resume[0]:-}" != skip ]; then
    echo "== $name ($(date -u +%FT%TZ))"
    "$BIN/bagreg" train --config "configs/$name.yaml" "${resume[@]}" >> "runs/$name.out" 2>&1
  fi
  mkdir -p "training/$name"
  "$BIN/python" -c "import sys; from bagreg.train.checkpoint import export_final_weights as e; e(*sys.argv[1:])" \
    "runs/$name/checkpoint.pt" "training/$name/final.pt"
  cp "runs/$name/config.json" "runs/$name/train_log.csv" \
    "runs/$name/val_log.csv" "runs/$name.out" "training/$name/"
  [ -f "runs/$name/val_iterations.csv" ] && cp "runs/$name/val_iterations.csv" "training/$name/"
  tail -n 1 "runs/$name/val_log.csv"
done
