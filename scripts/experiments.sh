#!/usr/bin/env bash
# The paper's experiments on the twin, as one reproducible table in docs/experiments.md:
#   phantom at 7 N and 15 N with weights [0.1, 1, 1.5, 2];
#   subject-1 .. subject-6 at 10 N with weights [0.1, 1, 1.5, 5];
#   both actuation modes. Full sweeps, L5 to T1.
# Usage: scripts/experiments.sh [--images] [OUT_DIR]   (default out/experiments; --images adds the
#        ultrasound frames, detector steering and curvature, about 10x slower)
set -euo pipefail
cd "$(dirname "$0")/.."
images="--no-images"
if [[ "${1:-}" == "--images" ]]; then images=""; shift; fi
out=${1:-out/experiments}
bin=${SONOSPINE_BIN:-build/release/apps/sonospine}
[[ -x $bin ]] || { cmake --preset release && cmake --build --preset release --target sonospine; }
mkdir -p "$out"
runs=()
for mode in torque velocity; do
  for f in 7 15; do
    runs+=("phantom|$f|0.1,1,1.5,2|$mode")
  done
  for i in 1 2 3 4 5 6; do
    runs+=("subject-$i|10|0.1,1,1.5,5|$mode")
  done
done
for r in "${runs[@]}"; do
  IFS='|' read -r subject force weights mode <<< "$r"
  dir="$out/$subject-${force}N-$mode"
  echo "== $subject $force N $mode"
  $bin scan --subject "$subject" --force "$force" --weights "$weights" --mode "$mode" $images --out "$dir" 2>/dev/null \
    | tail -n 4 || echo "   (scan reported a failure; see $dir/summary.json)"
done
python3 scripts/experiments_table.py "$out" docs/experiments.md "scripts/experiments.sh $images $out"
