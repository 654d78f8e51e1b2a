#!/usr/bin/env bash
# Runs a two-scan trial on the Slurm backend against a one-node cluster on this
# machine (scripts/slurm-local.sh) and checks what it collected.
#
# Usage: tests/slurm/slurm_trial_test.sh SONOSPINE_BINARY PROJECT_SOURCE_DIR
#   (the trial runs from PROJECT_SOURCE_DIR)
#
# Needs root and the slurm-wlm and munge packages (scripts/install-deps.sh);
# without them it fails rather than skips. Whatever happens, the cluster is
# stopped and the temporary folder removed; the test fails if a daemon it
# started is still alive afterwards.
# Environment: SLURM_TRIAL_TIMEOUT (seconds for the trial, default 480),
#   SLURM_TRIAL_KEEP=1 keeps the temporary folder for inspection.
set -euo pipefail

name=slurm.trial_array
fail() { echo "$name: FAIL: $*" >&2; exit 1; }
note() { echo "$name: $*"; }

[[ $# -eq 2 ]] || fail "usage: $0 SONOSPINE_BINARY PROJECT_SOURCE_DIR"
BIN=$1
SRC=$2
[[ -x $BIN ]] || fail "sonospine binary not found or not executable: $BIN"
BIN=$(cd "$(dirname "$BIN")" && pwd -P)/$(basename "$BIN")
[[ -d $SRC ]] || fail "project source folder not found: $SRC"
SRC=$(cd "$SRC" && pwd -P)
# The cluster script of the same checkout as this test.
CLUSTER_SCRIPT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd -P)/scripts/slurm-local.sh
[[ -x $CLUSTER_SCRIPT ]] || fail "missing $CLUSTER_SCRIPT"

[[ $(id -u) -eq 0 ]] || fail "must run as root to start a local Slurm cluster (this is uid $(id -u))"
for c in munged slurmctld slurmd sbatch squeue sinfo scancel python3; do
  command -v "$c" >/dev/null ||
    fail "$c not found: install the slurm-wlm and munge packages (scripts/install-deps.sh)"
done

TMP=$(mktemp -d "${TMPDIR:-/tmp}/sonospine-slurm-test.XXXXXX")
chmod 0755 "$TMP"  # munged runs as user munge and keeps its socket in here
STATE=$TMP/cluster
OUT=$TMP/trial
TRIAL_LOG=$TMP/trial.log
daemon_pids=()
trial_pid=

cleanup() {
  local rc=$? pid alive=()
  trap - EXIT INT TERM
  set +e
  if [[ -n $trial_pid ]] && kill -0 "$trial_pid" 2>/dev/null; then
    kill -TERM "$trial_pid" 2>/dev/null
    sleep 1
    kill -KILL "$trial_pid" 2>/dev/null
  fi
  "$CLUSTER_SCRIPT" stop "$STATE" >&2
  for pid in "${daemon_pids[@]}"; do
    if kill -0 "$pid" 2>/dev/null; then alive+=("$pid"); fi
  done
  if [[ ${#alive[@]} -gt 0 ]]; then
    echo "$name: FAIL: daemons still alive after stop: $(ps -o pid=,comm= -p "$(IFS=,; echo "${alive[*]}")" | tr '\n' ' ')" >&2
    rc=1
  fi
  if [[ ${SLURM_TRIAL_KEEP:-0} == 1 ]]; then
    echo "$name: kept $TMP" >&2
  else
    rm -rf "$TMP"
  fi
  if [[ $rc -eq 0 ]]; then note "PASS"; fi
  exit "$rc"
}
trap cleanup EXIT
trap 'echo "$name: interrupted" >&2; exit 130' INT
trap 'echo "$name: terminated" >&2; exit 143' TERM

# --- cluster -----------------------------------------------------------------
t_start=$SECONDS
env_line=$("$CLUSTER_SCRIPT" start "$STATE") || fail "the local Slurm cluster did not start (see above)"
for f in "$STATE/munge/munged.pid" "$STATE/slurmctld.pid" "$STATE/slurmd.pid"; do
  [[ -s $f ]] || fail "no pid file $f after start"
  daemon_pids+=("$(tr -dc '0-9' <"$f")")
done
[[ $env_line == "export SLURM_CONF=$STATE/slurm.conf" ]] ||
  fail "unexpected output from slurm-local.sh start: $env_line"
eval "$env_line"
note "cluster up in $((SECONDS - t_start)) s (SLURM_CONF=$SLURM_CONF)"

# --- trial -------------------------------------------------------------------
cat >"$TMP/manifest.yaml" <<'EOF'
subjects: [subject-1, phantom]
modes: [torque]
seeds: [1]
forces: [auto]
scan_args: [--no-images, --sweep-seconds, "3"]
EOF

t_trial=$SECONDS
# The trial runs in the background so that a signal reaches the traps at once.
(cd "$SRC" && exec timeout "${SLURM_TRIAL_TIMEOUT:-480}" "$BIN" trial "$TMP/manifest.yaml" \
  --out "$OUT" --backend slurm --jobs 2) >"$TRIAL_LOG" 2>&1 &
trial_pid=$!
set +e
wait "$trial_pid"
trial_rc=$?
set -e
trial_pid=
note "trial finished in $((SECONDS - t_trial)) s with exit code $trial_rc"
if [[ $trial_rc -ne 0 ]]; then
  echo "--- trial output (last 40 lines) ---" >&2
  tail -n 40 "$TRIAL_LOG" >&2
  [[ $trial_rc -eq 124 ]] && fail "trial timed out after ${SLURM_TRIAL_TIMEOUT:-480} s"
  fail "trial exited with $trial_rc"
fi

# --- results -----------------------------------------------------------------
for f in trial.json trial.csv trial.html slurm/trial.sbatch; do
  [[ -s $OUT/$f ]] || fail "missing or empty $OUT/$f"
done
grep -Eq '^#SBATCH[[:space:]]+--array=' "$OUT/slurm/trial.sbatch" ||
  fail "no '#SBATCH --array=' line in $OUT/slurm/trial.sbatch"

python3 - "$OUT" <<'EOF' || fail "trial.json does not match the runs (see above)"
import json, math, os, sys

out = sys.argv[1]
errors = []
with open(os.path.join(out, "trial.json")) as f:
    trial = json.load(f)
runs = trial.get("runs")
if not isinstance(runs, list) or len(runs) != 2:
    sys.exit(f"trial.json: expected 2 runs, found {runs if not isinstance(runs, list) else len(runs)}")
for run in runs:
    rid = run.get("id")
    status = run.get("status")
    if status not in ("completed", "aborted"):
        errors.append(f"run {rid}: status {status!r}, expected completed or aborted")
    summary_path = os.path.join(out, "runs", str(rid), "summary.json")
    if not os.path.isfile(summary_path):
        errors.append(f"run {rid}: no {summary_path}")
        continue
    with open(summary_path) as f:
        summary = json.load(f)
    want = summary.get("force", {}).get("rms_error_N")
    if "force_rms_error_N" not in run:
        errors.append(f"run {rid}: no force_rms_error_N in trial.json")
        continue
    got = run["force_rms_error_N"]
    same = (got is None and want is None) or (
        isinstance(got, (int, float)) and isinstance(want, (int, float))
        and math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12))
    if not same:
        errors.append(f"run {rid}: force_rms_error_N {got!r} in trial.json, {want!r} in summary.json")
    if not os.path.isfile(os.path.join(out, "runs", str(rid), "status.json")):
        errors.append(f"run {rid}: no status.json")
    print(f"run {rid}: {status}, force_rms_error_N {got}")
agg = trial.get("aggregate", {})
if agg.get("runs") != 2:
    errors.append(f"aggregate.runs is {agg.get('runs')!r}, expected 2")
for e in errors:
    print("error:", e, file=sys.stderr)
sys.exit(1 if errors else 0)
EOF

# The array really ran on the cluster: slurmctld allocated and completed its tasks.
ctld_log=$STATE/slurmctld.log
started=$(grep -cE '(sched: Allocate|backfill: Started) JobId=[0-9]+_[0-9]+' "$ctld_log" || true)
completed=$(grep -cE '_job_complete: JobId=[0-9]+_[0-9]+.* done' "$ctld_log" || true)
[[ $started -ge 2 && $completed -ge 2 ]] ||
  fail "slurmctld log shows $started array tasks started and $completed done, expected 2 each ($ctld_log)"
shopt -s nullglob
outs=("$OUT"/slurm/*.out)
shopt -u nullglob
[[ ${#outs[@]} -ge 1 ]] || fail "no Slurm output files $OUT/slurm/*.out"
note "slurmctld ran $completed array tasks; ${#outs[@]} output files in $OUT/slurm"
note "total $((SECONDS - t_start)) s"
