#!/usr/bin/env bash
# The whole TCFP run on one dataset: parent, then for each removal target a
# sparsity stage, prune, retrain and export.  Re-running skips finished
# stages (final.pt / pruned.pt present) and resumes interrupted ones.
#   models/train/tcfp.sh TRAIN_DIR VAL_DIR OUT_DIR [EPOCHS]
# Environment: TARGETS (default "0.3 0.4 0.5"), BUDGET_S per stage (2700),
# THREADS (1), EXTRA (more train.py arguments, e.g. "--imgsz 320 --batch 16"),
# SPARSE_EPOCHS and RETRAIN_EPOCHS (default EPOCHS), GAMMA_LR_MULT (1).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
py="${PYTHON:-$here/../../.venv/bin/python}"
train="$1" val="$2" out="$3" epochs="${4:-30}"
targets="${TARGETS:-0.3 0.4 0.5}"
common=(--data "$train" --val "$val" --threads "${THREADS:-1}" --time-budget-s "${BUDGET_S:-2700}")
# shellcheck disable=SC2206
extra=(${EXTRA:-})
cd "$here"

stage() { # stage NAME OUT ARGS...: run, or resume, a training stage until final.pt exists
  local name="$1" dir="$2"
  shift 2
  if [[ -f "$dir/final.pt" ]]; then return 0; fi
  if [[ -f "$dir/last.pt" ]]; then
    "$py" -m halo_train.train --stage "$name" --out "$dir" --resume "$dir/last.pt" "${common[@]}" "${extra[@]}" "$@"
  else
    "$py" -m halo_train.train --stage "$name" --out "$dir" "${common[@]}" "${extra[@]}" "$@"
  fi
  [[ -f "$dir/final.pt" ]] || { echo "$name in $dir stopped on its time budget: run again to resume" >&2; exit 3; }
}

stage parent "$out/parent" --epochs "$epochs" --export
for r in $targets; do
  tag="$(awk -v r="$r" 'BEGIN { printf "%d", r * 100 + 0.5 }')"
  stage sparsity "$out/s$tag" --init "$out/parent/final.pt" --removal "$r" \
    --epochs "${SPARSE_EPOCHS:-$epochs}" --gamma-lr-mult "${GAMMA_LR_MULT:-1}"
  [[ -f "$out/p$tag/pruned.pt" ]] || "$py" -m halo_train.train --stage prune --init "$out/s$tag/final.pt" --out "$out/p$tag"
  stage retrain "$out/r$tag" --init "$out/p$tag/pruned.pt" --epochs "${RETRAIN_EPOCHS:-$epochs}" --export
done
echo "done: $out/{parent,r*}/model.onnx; logs in */log.jsonl"
