#!/usr/bin/env bash
# Curvature experiment (docs/experiments.md, block "curvature"): one full
# simulated scan of every built-in subject (their own contact force), of the
# example subject models/subjects/examples/lumbar-right-32.yaml and of the
# phantom at 7 N and 15 N; each saved volume is then measured again with
# `sonospine measure` (so the table follows the current measurement code) and
# scripts/curvature_table.py writes the table.
# Usage: scripts/curvature_table.sh [OUT_DIR]   (default out/curvature). Scans
# whose volume.nrrd and summary.json exist are kept (resumable); delete a
# scan's folder to redo it.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/curvature}
bin=${SONOSPINE_BIN:-build/release/apps/sonospine}
[[ -x $bin ]] || { cmake --preset release && cmake --build --preset release --target sonospine -j2; }
mkdir -p "$out"
# name|subject YAML|scan options (the built-in subjects are the YAML files of models/subjects)
runs=("phantom-7N|models/subjects/phantom.yaml|--subject phantom --force 7"
      "phantom-15N|models/subjects/phantom.yaml|--subject phantom --force 15")
for i in 1 2 3 4 5 6; do runs+=("subject-$i|models/subjects/subject-$i.yaml|--subject subject-$i"); done
ex=models/subjects/examples/lumbar-right-32.yaml
runs+=("lumbar-right-32|$ex|--subject-file $ex")
for r in "${runs[@]}"; do
  IFS='|' read -r name yaml args <<< "$r"
  dir="$out/$name"
  if [[ ! -f $dir/summary.json || ! -f $dir/volume.nrrd ]]; then
    echo "== scan $name"
    # shellcheck disable=SC2086
    $bin scan $args --out "$dir" > "$dir.log" 2>&1 || echo "   (scan failed; see $dir.log)"
  fi
  [[ -f $dir/volume.nrrd ]] || continue
  # The patient's height (known in the clinic) scales the process length of the Cobb estimate.
  height=$(awk '/^height_m:/ {print $2}' "$yaml")
  $bin measure "$dir/volume.nrrd" --height "$height" --out "$dir/measure/coronal.png" > /dev/null
done
python3 scripts/curvature_table.py "$out" docs/experiments.md "scripts/curvature_table.sh $out"
