#!/usr/bin/env bash
# Installs the optional Debian 12 packages used only to train the spinous-process
# detector (training/train_detector.sh). Building and running sonospine does not
# need them: inference goes through OpenCV DNN from the committed ONNX file.
# Usage: training/install-training-deps.sh [--print]
set -euo pipefail

PACKAGES=(python3 python3-torch python3-numpy python3-pil)

if [[ "${1:-}" == "--print" ]]; then
  printf '%s\n' "${PACKAGES[@]}"
  exit 0
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
  echo "install-training-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then
  if command -v sudo >/dev/null; then SUDO="sudo"; else
    echo "install-training-deps: need root to install: ${missing[*]}" >&2; exit 1; fi
fi
echo "install-training-deps: installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
