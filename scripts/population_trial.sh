#!/usr/bin/env bash
# Population experiment (docs/experiments.md, block "population"): one random
# population (sonospine population, docs/subjects.md "Populations") scanned
# as four trials with sonospine trial: torque and velocity mode without
# images (control only), and both modes with images (detector steering,
# reconstruction, Cobb measurement). scripts/population_table.py writes the
# table from the trials' trial.json.
# Usage: scripts/population_trial.sh [OUT_DIR] [N] [SEED]  (default out/population 30 17).
# Resumable: finished runs are kept (sonospine trial); delete OUT_DIR to redo.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/population}
n=${2:-30}
seed=${3:-17}
bin=${SONOSPINE_BIN:-build/release/apps/sonospine}
[[ -x $bin ]] || { cmake --preset release && cmake --build --preset release --target sonospine -j2; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
trials=("torque-control|torque|[--no-images]" "velocity-control|velocity|[--no-images]" "torque-images|torque|[]"
        "velocity-images|velocity|[]")
for t in "${trials[@]}"; do
  IFS='|' read -r name mode args <<< "$t"
  printf 'subjects: [{population: {n: %d, seed: %d}}]\nmodes: [%s]\nscan_args: %s\n' "$n" "$seed" "$mode" "$args" \
    > "$out/$name.yaml"
  echo "== trial $name"
  start=$SECONDS
  $bin trial "$out/$name.yaml" --out "$out/$name" --jobs "${JOBS:-2}"
  echo "$((SECONDS - start))" > "$out/$name/wall_seconds"
done
python3 scripts/population_table.py "$out" docs/experiments.md "scripts/population_trial.sh ${1:-out/population} $n $seed"
