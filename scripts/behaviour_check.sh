#!/usr/bin/env bash
# Same commands, same figures: runs a fixed set of fixed-seed scans and either
# records their summary.json, curvature.json and log.csv (record) or compares
# them to a recording (compare), every figure to the last printed digit except
# the wall-clock timing ones.
#   scripts/behaviour_check.sh record  DIR [BIN]
#   scripts/behaviour_check.sh compare DIR [BIN]
# BIN defaults to build/release/apps/sonospine. A refactor records before the
# change with the old binary and compares after it with the new one.
set -euo pipefail
cd "$(dirname "$0")/.."
action=${1:?record or compare}
dir=${2:?directory}
bin=${3:-build/release/apps/sonospine}
[[ -x "$bin" ]] || { echo "behaviour_check: $bin is not built" >&2; exit 2; }

# name | scan options
cases=(
  "default-short|--sweep-seconds 20"
  "velocity-short|--mode velocity --sweep-seconds 20"
  "phantom-cough|--subject phantom --fault cough@20 --no-images"
  "velocity-noimages|--mode velocity --no-images --sweep-seconds 40 --seed 3"
  "subject-4-ft-stale|--subject subject-4 --no-images --sweep-seconds 10 --fault ft-stale@scan:3+0.2"
)

run_case() {  # name options... -> $work/name
  local name=$1; shift
  local out="$work/$name"
  rm -rf "$out"; mkdir -p "$out"
  "$bin" scan --out "$out" "$@" >"$out/console.txt" 2>&1 || echo "exit $?" >>"$out/console.txt"
}

# The figures that depend on the wall clock, not on the scan.
strip_timing() {  # summary.json -> stdout
  python3 - "$1" <<'PY'
import json, sys
def strip(o):
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items()
                if k not in ("timing", "wall_s", "real_time_factor", "control_step_us_median", "qp_us_median",
                             "qp_us_p99", "reconstruction_s", "created", "date", "command", "version")}
    if isinstance(o, list):
        return [strip(v) for v in o]
    return o
print(json.dumps(strip(json.load(open(sys.argv[1]))), indent=1, sort_keys=True))
PY
}

case $action in
  record) work=$dir ;;
  compare) work=$(mktemp -d); trap 'rm -rf "$work"' EXIT ;;
  *) echo "behaviour_check: record or compare, not '$action'" >&2; exit 2 ;;
esac
mkdir -p "$work"
status=0
for c in "${cases[@]}"; do
  name=${c%%|*}; opts=${c#*|}
  echo "behaviour_check: $name: scan $opts"
  # shellcheck disable=SC2086
  run_case "$name" $opts
  strip_timing "$work/$name/summary.json" >"$work/$name/figures.json"
  [[ -f "$work/$name/curvature.json" ]] && cp "$work/$name/curvature.json" "$work/$name/curvature.ref.json"
  if [[ $action == compare ]]; then
    for f in figures.json log.csv curvature.ref.json; do
      [[ -f "$dir/$name/$f" || -f "$work/$name/$f" ]] || continue
      if ! cmp -s "$dir/$name/$f" "$work/$name/$f"; then
        echo "behaviour_check: $name: $f differs:"; diff "$dir/$name/$f" "$work/$name/$f" | head -20 || true
        status=1
      fi
    done
  fi
  # Keep only what is compared (the recording stays small).
  find "$work/$name" -type f ! -name figures.json ! -name log.csv ! -name curvature.ref.json ! -name console.txt -delete
done
[[ $action == compare && $status == 0 ]] && echo "behaviour_check: every figure, log row and curvature the same"
exit $status
