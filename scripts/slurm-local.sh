#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for running trials on the Slurm
# backend without a real cluster.
#
# Usage:
#   scripts/slurm-local.sh start STATE_DIR
#   scripts/slurm-local.sh stop  STATE_DIR
#
# start: makes sure a munge key exists, starts munged (as user munge, with its
#   socket, pid, seed and log files in STATE_DIR/munge), writes
#   STATE_DIR/slurm.conf (one node, this host, all its CPUs, one partition
#   "debug", no accounting, no cgroups, two free TCP ports on loopback), starts
#   slurmctld and slurmd, and waits until the node is idle. On success it
#   prints one line on stdout,
#     export SLURM_CONF=STATE_DIR/slurm.conf
#   so a caller can run: eval "$(scripts/slurm-local.sh start DIR)".
#   Progress and errors go to stderr. If anything fails, whatever was started
#   is stopped again and the tail of the relevant log is shown.
# stop: stops slurmd, slurmctld and munged by their pid files in STATE_DIR
#   (TERM, up to 10 s, then KILL), together with any job step processes the
#   cluster left behind. Stopping a cluster that does not run is not an error.
#
# Must run as root (slurmd runs jobs as their submitting user).
# Environment: SLURM_LOCAL_TIMEOUT (seconds to wait for the node, default 60),
#   SLURM_LOCAL_PORT_BASE (first port tried, default 16817).
set -euo pipefail

prog=slurm-local
say() { echo "$prog: $*" >&2; }
die() { echo "$prog: error: $*" >&2; exit 1; }

usage() {
  echo "usage: $0 start|stop STATE_DIR" >&2
  exit 2
}

[[ $# -eq 2 ]] || usage
action=$1
[[ $action == start || $action == stop ]] || usage
[[ $(id -u) -eq 0 ]] || die "must run as root (this is uid $(id -u))"

if [[ $action == stop && ! -d $2 ]]; then exit 0; fi
mkdir -p "$2"
STATE_DIR=$(cd "$2" && pwd -P)
CONF=$STATE_DIR/slurm.conf
MUNGE_DIR=$STATE_DIR/munge
MUNGE_SOCKET=$MUNGE_DIR/munge.socket
MUNGE_PID=$MUNGE_DIR/munged.pid
CTLD_PID=$STATE_DIR/slurmctld.pid
SLURMD_PID=$STATE_DIR/slurmd.pid
CTLD_LOG=$STATE_DIR/slurmctld.log
SLURMD_LOG=$STATE_DIR/slurmd.log
MUNGE_LOG=$MUNGE_DIR/munged.log
TIMEOUT=${SLURM_LOCAL_TIMEOUT:-60}

# The pid in FILE if that process is alive and is the daemon the file belongs
# to (a stale pid file may name a pid that has since been reused), else nothing.
live_pid() {
  local file=$1 pid comm
  [[ -s $file ]] || return 1
  pid=$(tr -dc '0-9' <"$file")
  [[ -n $pid ]] && kill -0 "$pid" 2>/dev/null || return 1
  comm=$(cat "/proc/$pid/comm" 2>/dev/null) || return 1
  [[ $comm == "$(basename "$file" .pid)" ]] || return 1
  echo "$pid"
}

# TERM the process, wait up to 10 s, then KILL it.
stop_pid() {
  local name=$1 pid=$2 i
  kill -TERM "$pid" 2>/dev/null || return 0
  for ((i = 0; i < 100; i++)); do
    kill -0 "$pid" 2>/dev/null || { say "stopped $name (pid $pid)"; return 0; }
    sleep 0.1
  done
  say "$name (pid $pid) still alive after 10 s; killing it"
  kill -KILL "$pid" 2>/dev/null || true
  for ((i = 0; i < 50; i++)); do
    kill -0 "$pid" 2>/dev/null || return 0
    sleep 0.1
  done
  say "warning: $name (pid $pid) did not exit after KILL"
}

stop_file() {
  local name=$1 file=$2 pid
  if pid=$(live_pid "$file"); then stop_pid "$name" "$pid"; fi
  rm -f "$file"
}

# Job step daemons (slurmstepd) outlive slurmd; find those of this cluster by
# the SLURM_CONF they inherited from slurmd.
stepd_pids() {
  local p env
  for p in $(pgrep -x slurmstepd 2>/dev/null || true); do
    env=$(tr '\0' '\n' <"/proc/$p/environ" 2>/dev/null || true)
    if grep -qxF "SLURM_CONF=$CONF" <<<"$env"; then echo "$p"; fi
  done
}

do_stop() {
  local pid
  # Cancel what still runs, so job steps end through Slurm first.
  if live_pid "$CTLD_PID" >/dev/null && [[ -f $CONF ]] && command -v scancel >/dev/null; then
    SLURM_CONF=$CONF timeout 10 scancel --quiet --user=root 2>/dev/null || true
  fi
  stop_file slurmd "$SLURMD_PID"
  for pid in $(stepd_pids); do stop_pid slurmstepd "$pid"; done
  stop_file slurmctld "$CTLD_PID"
  stop_file munged "$MUNGE_PID"
  rm -f "$MUNGE_SOCKET" "$MUNGE_SOCKET.lock"
}

# Fails (with the log tail) and stops whatever started.
fail_start() {
  local msg=$1 log=${2:-}
  say "error: $msg"
  if [[ -n $log && -s $log ]]; then
    say "last lines of $log:"
    tail -n 25 "$log" | sed 's/^/    /' >&2
  fi
  do_stop 2>/dev/null || true
  exit 1
}

port_in_use() {
  ss -Hltn "sport = :$1" 2>/dev/null | grep -q .
}

# Two free TCP ports next to each other, from SLURM_LOCAL_PORT_BASE on.
pick_ports() {
  local p=${SLURM_LOCAL_PORT_BASE:-16817} last
  last=$((p + 400))
  while ((p < last)); do
    if ! port_in_use "$p" && ! port_in_use "$((p + 1))"; then
      echo "$p $((p + 1))"
      return 0
    fi
    p=$((p + 2))
  done
  return 1
}

wait_for() {  # wait_for SECONDS CMD...: runs CMD every 0.2 s until it succeeds
  local secs=$1 i
  shift
  for ((i = 0; i < secs * 5; i++)); do
    "$@" && return 0
    sleep 0.2
  done
  return 1
}

need_cmd() {
  command -v "$1" >/dev/null ||
    die "$1 not found; install the slurm-wlm and munge packages (scripts/install-deps.sh)"
}

start_munge() {
  local key=/etc/munge/munge.key
  if [[ ! -s $key ]]; then
    say "creating munge key $key"
    install -d -o munge -g munge -m 0700 /etc/munge
    if command -v mungekey >/dev/null; then
      mungekey --create --keyfile="$key" --force
    else
      dd if=/dev/urandom of="$key" bs=1 count=1024 status=none
    fi
  fi
  chown munge:munge "$key"
  chmod 0400 "$key"

  # munged runs as user munge: it must reach its folder (munged also refuses
  # folders that others may write to).
  chmod 0755 "$STATE_DIR"
  install -d -o munge -g munge -m 0755 "$MUNGE_DIR"
  runuser -u munge -- test -w "$MUNGE_DIR" ||
    fail_start "user munge cannot reach $MUNGE_DIR: every folder above it must be searchable by others (chmod o+x)"
  rm -f "$MUNGE_SOCKET" "$MUNGE_SOCKET.lock"
  runuser -u munge -- munged \
    --socket="$MUNGE_SOCKET" --pid-file="$MUNGE_PID" \
    --log-file="$MUNGE_LOG" --seed-file="$MUNGE_DIR/munged.seed" ||
    fail_start "munged did not start" "$MUNGE_LOG"
  wait_for 10 test -S "$MUNGE_SOCKET" ||
    fail_start "munged made no socket at $MUNGE_SOCKET" "$MUNGE_LOG"
  if command -v munge >/dev/null && command -v unmunge >/dev/null; then
    munge --socket="$MUNGE_SOCKET" -n | unmunge --socket="$MUNGE_SOCKET" >/dev/null 2>&1 ||
      fail_start "munged at $MUNGE_SOCKET does not answer" "$MUNGE_LOG"
  fi
  say "munged running (pid $(live_pid "$MUNGE_PID"), socket $MUNGE_SOCKET)"
}

write_conf() {
  local host=$1 ctld_port=$2 slurmd_port=$3 cpus=$4
  cat >"$CONF" <<EOF
# One-node Slurm cluster on this host, written by scripts/slurm-local.sh.
ClusterName=sonospine
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$MUNGE_SOCKET
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
InactiveLimit=0
KillWait=10
MinJobAge=300
SlurmdTimeout=120
SlurmctldTimeout=120
StateSaveLocation=$STATE_DIR/ctld-state
SlurmdSpoolDir=$STATE_DIR/slurmd-spool
SlurmctldPidFile=$CTLD_PID
SlurmdPidFile=$SLURMD_PID
SlurmctldLogFile=$CTLD_LOG
SlurmdLogFile=$SLURMD_LOG
SlurmctldDebug=info
SlurmdDebug=info
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
}

node_idle() {
  local state
  state=$(SLURM_CONF=$CONF sinfo -h -N -o '%t' 2>/dev/null | head -n 1) || return 1
  [[ $state == idle ]]
}

do_start() {
  local c host ports ctld_port slurmd_port cpus pid
  for c in munged slurmctld slurmd sinfo sbatch squeue scancel runuser ss; do need_cmd "$c"; done
  id munge >/dev/null 2>&1 || die "user munge does not exist; install the munge package"
  for f in "$MUNGE_PID" "$CTLD_PID" "$SLURMD_PID"; do
    if pid=$(live_pid "$f"); then
      die "a cluster already runs in $STATE_DIR (pid $pid from $f); run: $0 stop $STATE_DIR"
    fi
  done

  host=$(hostname -s)
  cpus=$(nproc)
  ports=$(pick_ports) || die "no two free TCP ports found from ${SLURM_LOCAL_PORT_BASE:-16817} on"
  read -r ctld_port slurmd_port <<<"$ports"

  start_munge

  mkdir -p "$STATE_DIR/ctld-state" "$STATE_DIR/slurmd-spool"
  rm -f "$CTLD_LOG" "$SLURMD_LOG"
  write_conf "$host" "$ctld_port" "$slurmd_port" "$cpus"
  export SLURM_CONF=$CONF

  # -c: start from a clean state (no jobs from an earlier run in this folder).
  slurmctld -c </dev/null >>"$STATE_DIR/slurmctld.stderr" 2>&1 ||
    fail_start "slurmctld did not start" "$CTLD_LOG"
  wait_for 20 live_pid "$CTLD_PID" >/dev/null ||
    fail_start "slurmctld wrote no pid file / exited" "$CTLD_LOG"
  say "slurmctld running (pid $(live_pid "$CTLD_PID"), port $ctld_port)"

  slurmd </dev/null >>"$STATE_DIR/slurmd.stderr" 2>&1 ||
    fail_start "slurmd did not start" "$SLURMD_LOG"
  wait_for 20 live_pid "$SLURMD_PID" >/dev/null ||
    fail_start "slurmd wrote no pid file / exited" "$SLURMD_LOG"
  say "slurmd running (pid $(live_pid "$SLURMD_PID"), port $slurmd_port)"

  if ! wait_for "$TIMEOUT" node_idle; then
    say "sinfo: $(sinfo -N -o '%N %t %E' 2>&1 | tr '\n' ' ')"
    [[ -s $SLURMD_LOG ]] && { say "last lines of $SLURMD_LOG:"; tail -n 15 "$SLURMD_LOG" | sed 's/^/    /' >&2; }
    fail_start "node $host not idle after $TIMEOUT s" "$CTLD_LOG"
  fi
  say "node $host idle with $cpus CPUs; partition debug up"
  echo "export SLURM_CONF=$CONF"
}

case $action in
  start) do_start ;;
  stop) do_stop ;;
esac
