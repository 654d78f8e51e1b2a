#!/usr/bin/env bash
# Reproduces models/detector/spinous_heatmap.onnx and its settings
# (spinous_heatmap.json): labelled frames from `sonospine synth-us` on the
# training subjects, training with Debian's python3-torch on 2 CPU threads,
# export to ONNX. docs/ultrasound.md describes the data, the network and the
# figures. Subjects subject-4 and subject-6 are held out for the tests.
#
# Usage: training/train_detector.sh [--quick]
#   SONOSPINE=path/to/sonospine   the CLI (default build/release/apps/sonospine, built when missing)
#   WORK=dir                      where the frames go (default: a temporary folder, removed afterwards)
#   OUT=file.onnx                 default models/detector/spinous_heatmap.onnx
# --quick: a few hundred frames and 2 epochs (checks the pipeline; the model is not usable).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
SONOSPINE="${SONOSPINE:-$ROOT/build/release/apps/sonospine}"
OUT="${OUT:-$ROOT/models/detector/spinous_heatmap.onnx}"
PY=/usr/bin/python3  # Debian's interpreter, where python3-torch lives

TRAIN_SUBJECTS=(phantom subject-1 subject-2 subject-3 subject-5)
VAL_SUBJECTS=(subject-1 subject-3)
N_TRAIN=900
N_VAL=150
EPOCHS=10
if [[ "${1:-}" == "--quick" ]]; then
  N_TRAIN=120; N_VAL=60; EPOCHS=2
fi

if ! "$PY" -c "import torch, numpy, PIL" 2>/dev/null; then
  echo "train_detector: python3-torch, python3-numpy or python3-pil missing; run training/install-training-deps.sh" >&2
  exit 1
fi
if [[ ! -x "$SONOSPINE" ]]; then
  echo "train_detector: building $SONOSPINE"
  cmake --preset release >/dev/null
  cmake --build --preset release --target sonospine
fi

CLEANUP=0
if [[ -z "${WORK:-}" ]]; then
  WORK="$(mktemp -d)"
  CLEANUP=1
fi
trap '[[ $CLEANUP == 1 ]] && rm -rf "$WORK"' EXIT

# Seeds: training folders 101.., validation 201..; the tests use 7001 and 7002.
train_dirs=()
seed=101
for s in "${TRAIN_SUBJECTS[@]}"; do
  "$SONOSPINE" synth-us --subject "$s" --n "$N_TRAIN" --seed "$seed" --resize 128x96 --out "$WORK/train-$s"
  train_dirs+=("$WORK/train-$s")
  seed=$((seed + 1))
done
val_dirs=()
seed=201
for s in "${VAL_SUBJECTS[@]}"; do
  "$SONOSPINE" synth-us --subject "$s" --n "$N_VAL" --seed "$seed" --resize 128x96 --out "$WORK/val-$s"
  val_dirs+=("$WORK/val-$s")
  seed=$((seed + 1))
done

"$PY" training/train_detector.py --train "${train_dirs[@]}" --val "${val_dirs[@]}" --out "$OUT" \
  --epochs "$EPOCHS" --batch 32 --threads 2 --seed 1 \
  --command "training/train_detector.sh ${1:-} (train ${TRAIN_SUBJECTS[*]} x $N_TRAIN from seed 101; val ${VAL_SUBJECTS[*]} x $N_VAL from seed 201)"
