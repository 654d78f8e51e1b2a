#!/usr/bin/env bash
# The paper's experiments on the twin, as one reproducible table in docs/experiments.md:
#   phantom at 7 N and 15 N with weights [0.1, 1, 1.5, 2];
#   subject-1 .. subject-6 at 10 N with weights [0.1, 1, 1.5, 5];
#   models/subjects/examples/heavy-lumbar.yaml (outside the built-ins' ranges) at its default force;
#   both actuation modes. Full sweeps (from between L5 and S1 to T1) with the ultrasound frames and detector steering.
#   torque mode also with the impedance learned from 5 expert demonstrations of the phantom,
#   once with K chosen by held-out demonstrations (the default) and once with K = 4 (the paper's choice).
# Usage: scripts/experiments.sh [--no-images] [OUT_DIR]   (default out/experiments; --no-images:
#        control only, the probe follows the surface midline). Runs whose summary.json exists
#        are kept; delete OUT_DIR to start afresh.
set -euo pipefail
cd "$(dirname "$0")/.."
images=""
if [[ "${1:-}" == "--no-images" ]]; then images="--no-images"; shift; fi
out=${1:-out/experiments}
bin=${SONOSPINE_BIN:-build/release/apps/sonospine}
[[ -x $bin ]] || { cmake --preset release && cmake --build --preset release --target sonospine; }
mkdir -p "$out"
# The learned impedance: 5 scripted expert demonstrations of the phantom -> GMM/GMR.
if [[ ! -f $out/impedance.json ]]; then
  $bin demos --subject phantom --n 5 --out "$out/demos"
  $bin learn "$out/demos" --out "$out/impedance.json"
fi
[[ -f $out/impedance_k4.json ]] || $bin learn "$out/demos" --k 4 --out "$out/impedance_k4.json" > /dev/null
runs=()
for mode in torque velocity; do
  impedances=(constant)
  [[ $mode == torque ]] && impedances+=(learned learned_k4)
  for imp in "${impedances[@]}"; do
    for f in 7 15; do
      runs+=("phantom|--subject phantom --force $f|$f|0.1,1,1.5,2|$mode|$imp")
    done
    for i in 1 2 3 4 5 6; do
      runs+=("subject-$i|--subject subject-$i --force 10|10|0.1,1,1.5,5|$mode|$imp")
    done
    runs+=("heavy-lumbar|--subject-file models/subjects/examples/heavy-lumbar.yaml|default|0.1,1,1.5,5|$mode|$imp")
  done
done
for r in "${runs[@]}"; do
  IFS='|' read -r name subject_args force weights mode imp <<< "$r"
  dir="$out/$name-${force}N-$mode-$imp"
  [[ -f $dir/summary.json ]] && continue
  imp_arg=constant
  [[ $imp == learned ]] && imp_arg=$out/impedance.json
  [[ $imp == learned_k4 ]] && imp_arg=$out/impedance_k4.json
  echo "== $name $force N $mode $imp"
  # shellcheck disable=SC2086
  $bin scan $subject_args --weights "$weights" --mode "$mode" --impedance "$imp_arg" $images \
    --out "$dir" 2>/dev/null | tail -n 4 || echo "   (scan reported a failure; see $dir/summary.json)"
done
python3 scripts/experiments_table.py "$out" docs/experiments.md "scripts/experiments.sh${images:+ $images} $out"
