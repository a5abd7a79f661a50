#!/usr/bin/env bash
# Trains the four learned baselines (or the networks named) with configs/<method>_cpu_<SET>.yaml,
# SET=clean by default (SET=unseen for Table 2), one after another, each for the same
# wall-clock budget on this machine (MINUTES, default 15), then copies each run's best.pt,
# config and logs to training/<name>/. Resumes a run that already has a checkpoint.
#   [SET=unseen] bash benchmarks/experiments/train_baselines.sh [MINUTES] [methods...]
set -euo pipefail
cd "$(dirname "$0")/../.."
MINUTES=${1:-15}
shift || true
METHODS=("${@:-deepgmr pointnetlk fmr dcp}")
BIN=${BIN:-.venv/bin}
for m in ${METHODS[@]}; do
  name="${m}_cpu_${SET:-clean}"
  resume=()
  [ -f "runs/$name/checkpoint.pt" ] && resume=(--resume "runs/$name/checkpoint.pt")
  echo "== $name: $MINUTES minutes ($(date -u +%FT%TZ))"
  "$BIN/bagreg" train --config "configs/$name.yaml" --max-minutes "$MINUTES" "${resume[@]}" \
    > "runs/$name.out" 2>&1
  mkdir -p "training/$name"
  cp "runs/$name/best.pt" "runs/$name/config.json" "runs/$name/train_log.csv" \
    "runs/$name/val_log.csv" "training/$name/"
  tail -n 1 "runs/$name/val_log.csv"
done
