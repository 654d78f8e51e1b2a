#!/usr/bin/env bash
# Installs missing dependencies, builds (Release) and runs the main job.
# Usage: scripts/run-scan.sh [OUT_DIR]   (default out/default)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/default}
scripts/install-deps.sh
cmake --preset release
cmake --build --preset release
mkdir -p "$out"
# Until the closed-loop scan lands, the most complete pipeline is the robot model.
./build/release/apps/sonospine model --q 0,-0.5,-0.6,0,1.1,0 | tee "$out/model.json"
echo "wrote $out/model.json"
