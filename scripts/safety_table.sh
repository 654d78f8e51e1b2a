#!/usr/bin/env bash
# The fault table of docs/safety.md: one short scan per fault kind (and the
# ride-through / abort variants) on the phantom and subject-1, torque and
# velocity mode, then scripts/safety_table.py rewrites the marked block.
#   scripts/safety_table.sh OUTDIR [--modes "torque velocity"] [--subjects "phantom subject-1"] [--no-doc]
# Scans: --sweep-seconds 3, the fault 1.5 s into the sweep, --no-images except
# image-dropout (classical detector), seed 3. Needs the release build.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: scripts/safety_table.sh OUTDIR [--modes M] [--subjects S] [--no-doc]}
shift
modes="torque velocity"
subjects="phantom subject-1"
doc=docs/safety.md
while [[ $# -gt 0 ]]; do
  case "$1" in
    --modes) modes=$2; shift 2 ;;
    --subjects) subjects=$2; shift 2 ;;
    --no-doc) doc=""; shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
bin=${SONOSPINE_BIN:-build/release/apps/sonospine}
[[ -x $bin ]] || { echo "build first: cmake --preset release && cmake --build --preset release" >&2; exit 1; }

# KIND@T[+D] as in tests/safety/test_fault_scans.cpp: every kind with its
# default duration, and the longer/shorter variant that flips the action.
faults=(
  ft-dropout@1.5 ft-dropout@1.5+0.1 ft-stale@1.5 ft-spike@1.5 ft-bias@1.0 ft-nan@1.5 ft-nan@1.5+0.1
  image-dropout@1.5 image-dropout@1.5+0.5 joint-noise@1.5+0.001 joint-noise@1.5
  patient-shift@1.5 cough@1.5 qp-fail@1.5+0.002 qp-fail@1.5 stop@1.5
)
mkdir -p "$out"
for mode in $modes; do
  for subject in $subjects; do
    for f in "${faults[@]}"; do
      dir="$out/$mode/$subject/${f//[@+]/_}"
      mkdir -p "$(dirname "$dir")"
      images=(--no-images)
      [[ $f == image-dropout* ]] && images=(--detector classical)
      if [[ -f $dir/summary.json ]]; then continue; fi
      echo "safety_table: $mode $subject $f" >&2
      # Exit code 1 is an aborted scan (expected for many faults); anything else is an error.
      rc=0
      "$bin" scan --subject "$subject" --mode "$mode" --sweep-seconds 3 --seed 3 "${images[@]}" \
        --fault "$f" --out "$dir" >"$dir.log" 2>&1 || rc=$?
      if [[ $rc -gt 1 || ! -f $dir/summary.json ]]; then
        echo "safety_table: scan failed (rc $rc), see $dir.log" >&2; exit 1
      fi
    done
  done
done
python3 scripts/safety_table.py "$out" ${doc:+--doc "$doc"}
