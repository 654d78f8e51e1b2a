#!/usr/bin/env bash
# Installs missing dependencies, builds (Release) and runs the main job.
# Usage: scripts/run-scan.sh [OUT_DIR [scan options...]]   (default out/default)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/default}
scripts/install-deps.sh
cmake --preset release
cmake --build --preset release
mkdir -p "$out"
# A complete simulated scan of the default subject (subject-1), waist to neck.
./build/release/apps/sonospine scan --out "$out" "${@:2}"
