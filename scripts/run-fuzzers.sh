#!/usr/bin/env bash
# Builds the libFuzzer targets (preset fuzz: clang, ASan + UBSan) and runs each
# for a bounded time, one at a time, single process.
#   scripts/run-fuzzers.sh SECONDS [TARGET...]   (default: every target in fuzz/)
# Each target starts from its committed seeds (fuzz/corpus/<target>/) plus the
# corpus it grew in earlier runs (build/fuzz/corpus/<target>/, not committed).
# Crashes, leaks, timeouts (-timeout=10) and out-of-memory (-rss_limit_mb=2048)
# leave the input in build/fuzz/artifacts/<target>/ and fail the script.
# One line per target: executions, corpus size, result (also build/fuzz/results.txt);
# on a failure the end of the target's log (the report and the input) is printed too.
# The mutation seed is fixed (FUZZ_SEED, default 1) so that a run from the committed
# seeds is reproducible: the same inputs in the same order, however long it runs.
# FUZZ_SEED=0 lets libFuzzer pick a seed (exploratory runs).
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:?usage: scripts/run-fuzzers.sh SECONDS [TARGET...]}
shift
targets=("$@")
if [[ ${#targets[@]} -eq 0 ]]; then
  for f in fuzz/fuzz_*.cpp; do targets+=("$(basename "$f" .cpp)"); done
fi
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD}
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:allocator_may_return_null=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
results=build/fuzz/results.txt
: >"$results"
status=0
for t in "${targets[@]}"; do
  bin=build/fuzz/fuzz/$t
  [[ -x $bin ]] || { echo "run-fuzzers: no target $t" >&2; exit 2; }
  work=build/fuzz/corpus/$t
  art=build/fuzz/artifacts/$t/
  mkdir -p "$work" "$art"
  log=build/fuzz/$t.log
  rc=0
  "$bin" -seed="${FUZZ_SEED:-1}" -max_total_time="$secs" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="$art" "$work" "fuzz/corpus/$t" >"$log" 2>&1 || rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  units=$(ls "$work" | wc -l)
  if [[ $rc -eq 0 ]]; then res=ok; else res="FAILED (rc $rc, see $log and $art)"; status=1; fi
  line="$t: ${secs}s, $execs executions, corpus $units, $res"
  [[ $rc -eq 0 ]] || grep -v '^ *#[0-9]' "$log" | tail -n 25 >&2
  echo "$line" | tee -a "$results"
done
exit $status
