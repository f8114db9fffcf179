#!/usr/bin/env bash
# Slurm smoke test for Kestrel's sharded sweeps.
#
# Proves that `kestrel sweep ... --emit slurm` shards run under a real Slurm job array on a
# one-node cluster on this machine, and that `kestrel report` merges them to the same
# tables.md and summary.csv as a local `kestrel reproduce` run.
#
#   scripts/slurm-smoke.sh                     # the real smoke (needs target/release/kestrel)
#   SMOKE_SELFTEST=1 scripts/slurm-smoke.sh    # cluster only: a trivial array job, no kestrel
#
# Environment:
#   KESTREL        the kestrel binary (default target/release/kestrel, relative to the repo root)
#   SMOKE_ARGS     extra args for both `sweep` and `reproduce`, e.g. "--steps 2000 --instances 50"
#   SMOKE_TIMEOUT  seconds to wait for the job array to leave the queue (default 900)
#   SMOKE_NODE_TIMEOUT  seconds to wait for the node to become idle (default 90)
#   SMOKE_SELFTEST 1: submit a stand-in array job instead of kestrel's (debugs the cluster)
#   KEEP           1: keep the work dir (printed at the start) after the run
#   SLURMCTLD_PORT / SLURMD_PORT  the daemons' ports (default 6817 / 6818)
#
# Needs root (apt-get, munged as the munge user, slurmd). Installs slurm-wlm and munge from
# Debian if missing. Starts munged (unless one already answers), slurmctld and slurmd by hand
# (no systemd here) and stops what it started on exit. Never builds anything.
set -euo pipefail

cd "$(dirname "$0")/.."
REPO_ROOT=$(pwd)

KESTREL=${KESTREL:-target/release/kestrel}
SMOKE_TIMEOUT=${SMOKE_TIMEOUT:-900}
SMOKE_NODE_TIMEOUT=${SMOKE_NODE_TIMEOUT:-90}
SMOKE_SELFTEST=$([[ ${SMOKE_SELFTEST:-0} == 1 ]] && echo 1 || echo 0)
KEEP=${KEEP:-0}
SLURMCTLD_PORT=${SLURMCTLD_PORT:-6817}
SLURMD_PORT=${SLURMD_PORT:-6818}
read -r -a EXTRA_ARGS <<<"${SMOKE_ARGS:-}"

SHARDS=3
EXPERIMENT=kinodynamic

# The binary is checked before anything is installed or started; this script never builds.
if [[ $SMOKE_SELFTEST != 1 ]]; then
  [[ $KESTREL == /* ]] || KESTREL=$REPO_ROOT/$KESTREL
  if [[ ! -x $KESTREL ]]; then
    echo "slurm smoke: no kestrel binary at $KESTREL" >&2
    echo "build it first: cargo build --release" >&2
    exit 1
  fi
fi

# The work dir and everything the smoke compares. Adjust the two report locations here if
# kestrel writes its reports elsewhere.
W=$(mktemp -d "${TMPDIR:-/tmp}/kestrel-slurm-smoke.XXXXXX")
SHARDS_DIR=$W/shards
MERGED_REPORT=$W/merged
LOCAL_REPORT=$W/local/$EXPERIMENT/report
COMPARED_FILES=(tables.md summary.csv)
# Each array task I (0-based, = SLURM_ARRAY_TASK_ID) must leave this file in SHARDS_DIR.
done_file() { printf '%s/.shard-%d-of-%d.done' "$SHARDS_DIR" "$1" "$SHARDS"; }

# The cluster's own files: config, state, spool, pid files and logs.
S=$W/slurm
LOGS=$W/logs # the array tasks' stdout/stderr
NODE=$(hostname -s)
export SLURM_CONF=$S/slurm.conf # read by slurmctld, slurmd, sbatch, squeue, sinfo, scontrol

T0=$SECONDS
CTLD_PID="" SLURMD_PID="" MUNGED_PID="" JOB_ID=""
POLICY_RC_ADDED=0

step() { printf '\n=== slurm smoke: %s (+%ds)\n' "$*" "$((SECONDS - T0))"; }
die() {
  printf 'slurm smoke: FAILED: %s\n' "$*" >&2
  exit 1
}

# Print the last lines of every log that may explain a failure.
dump_logs() {
  local f
  for f in "$S"/log/*.log "$LOGS"/*; do
    [[ -s $f ]] || continue
    printf '\n--- tail of %s\n' "$f" >&2
    tail -n 40 "$f" >&2
  done
}

cleanup() {
  local rc=$?
  set +e
  if [[ -n $JOB_ID && -n $CTLD_PID ]] && kill -0 "$CTLD_PID" 2>/dev/null; then
    scancel "$JOB_ID" 2>/dev/null
    # Give slurmd time to kill the tasks before it is stopped itself (KillWait=5).
    local i
    for ((i = 0; i < 30; i++)); do
      [[ -z $(squeue -h -j "$JOB_ID" 2>/dev/null) ]] && break
      sleep 0.5
    done
  fi
  stop_pid slurmd "$SLURMD_PID"
  stop_pid slurmctld "$CTLD_PID"
  stop_pid munged "$MUNGED_PID"
  if ((POLICY_RC_ADDED)); then rm -f /usr/sbin/policy-rc.d; fi
  if [[ $KEEP == 1 ]]; then
    echo "slurm smoke: kept work dir $W"
  else
    rm -rf "$W"
    ((rc == 0)) || echo "slurm smoke: rerun with KEEP=1 to keep the work dir and logs" >&2
  fi
  echo "slurm smoke: exit $rc after $((SECONDS - T0))s"
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# Stop a daemon we started: SIGTERM, up to 10 s for it to go, then SIGKILL.
stop_pid() {
  local name=$1 pid=$2 i
  [[ -n $pid ]] && kill -0 "$pid" 2>/dev/null || return 0
  kill "$pid" 2>/dev/null
  for ((i = 0; i < 50; i++)); do
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.2
  done
  kill -0 "$pid" 2>/dev/null && kill -9 "$pid" 2>/dev/null
  wait "$pid" 2>/dev/null
  echo "slurm smoke: stopped $name (pid $pid)"
}

port_in_use() { (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }

# ---------------------------------------------------------------------------------------------
install_slurm() {
  step "install slurm-wlm and munge"
  if command -v slurmctld >/dev/null && command -v slurmd >/dev/null &&
    command -v sbatch >/dev/null && command -v munged >/dev/null; then
    echo "already installed: $(slurmctld -V), munge $(munged -V 2>&1 | awk '{print $2}')"
    return 0
  fi
  [[ $(id -u) == 0 ]] || die "installing slurm needs root"
  # Keep the packages' maintainer scripts from starting the daemons (no init system here,
  # and there is no slurm.conf yet): policy-rc.d exit 101 = "action forbidden".
  if [[ ! -e /usr/sbin/policy-rc.d ]]; then
    printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
    chmod 755 /usr/sbin/policy-rc.d
    POLICY_RC_ADDED=1
  fi
  local t=$SECONDS
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  # --no-install-recommends: 9 packages instead of ~43 (no docs, mail, X libs).
  apt-get install -y -qq --no-install-recommends slurm-wlm munge >"$W/apt.log" 2>&1 ||
    { tail -n 40 "$W/apt.log" >&2; die "apt-get install slurm-wlm munge"; }
  if ((POLICY_RC_ADDED)); then rm -f /usr/sbin/policy-rc.d; POLICY_RC_ADDED=0; fi
  echo "installed $(slurmctld -V) in $((SECONDS - t))s"
}

# ---------------------------------------------------------------------------------------------
start_munge() {
  step "munge"
  if munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    echo "a munged already answers; using it"
    return 0
  fi
  # The key: Debian's munge postinst normally makes one; make it if absent.
  if [[ ! -s /etc/munge/munge.key ]]; then
    mkdir -p /etc/munge
    if command -v mungekey >/dev/null; then
      mungekey --create --keyfile=/etc/munge/munge.key
    else
      dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    fi
    echo "created /etc/munge/munge.key"
  fi
  chown munge:munge /etc/munge/munge.key
  chmod 400 /etc/munge/munge.key
  # /run/munge is normally made by systemd-tmpfiles; there is none here.
  mkdir -p /run/munge /var/lib/munge /var/log/munge
  chown munge:munge /run/munge /var/lib/munge /var/log/munge
  chmod 755 /run/munge
  # Runs as the munge user (munged insists the key is owned by the user running it) and
  # daemonizes itself; --force removes a stale socket left by a killed munged.
  runuser -u munge -- munged --force --pid-file=/run/munge/munged.pid ||
    { tail -n 20 /var/log/munge/munged.log >&2; die "munged did not start"; }
  local i
  for ((i = 0; i < 50; i++)); do
    if munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then break; fi
    sleep 0.2
  done
  MUNGED_PID=$(cat /run/munge/munged.pid 2>/dev/null || true)
  munge -n | unmunge >/dev/null ||
    { tail -n 20 /var/log/munge/munged.log >&2; die "munge credentials do not round-trip"; }
  echo "munged started (pid $MUNGED_PID)"
}

write_slurm_conf() {
  step "slurm.conf"
  mkdir -p "$S/ctld" "$S/spool" "$S/log" "$LOGS"
  local cpus mem topo=""
  cpus=$(nproc)
  # RealMemory: a bit below the memory available now (MiB). slurmd drains a node whose
  # RealMemory is above what it finds, so staying below is what matters.
  mem=$(awk '/^MemAvailable:/ {printf "%d", $2 / 1024 * 0.9}' /proc/meminfo)
  # Take the socket/core/thread layout from slurmd itself when it agrees with nproc: with
  # CPUs= alone Slurm assumes one core per socket, which is harmless but less faithful.
  local probe
  probe=$(slurmd -C 2>/dev/null | head -n 1 || true)
  if [[ $probe =~ CPUs=([0-9]+) ]] && [[ ${BASH_REMATCH[1]} == "$cpus" ]]; then
    topo=$(grep -oE '(Boards|SocketsPerBoard|CoresPerSocket|ThreadsPerCore)=[0-9]+' <<<"$probe" | tr '\n' ' ')
  fi
  cat >"$SLURM_CONF" <<EOF
# Written by scripts/slurm-smoke.sh: a one-node cluster on localhost.
ClusterName=kestrel-smoke
# Name(address): the controller checks that its own short hostname is this name.
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$SLURMCTLD_PORT
SlurmdPort=$SLURMD_PORT
AuthType=auth/munge
# Both daemons as root: jobs run as root (who submits them here), no slurm user needed.
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$S/ctld
SlurmdSpoolDir=$S/spool
SlurmctldPidFile=$S/slurmctld.pid
SlurmdPidFile=$S/slurmd.pid
SlurmctldLogFile=$S/log/slurmctld.log
SlurmdLogFile=$S/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# No cgroups in this sandbox: track job processes by their parent pid, bind no tasks.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SchedulerType=sched/backfill
# Cores are the consumable resource; memory is not (no --mem needed in job scripts).
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
# A node that was DOWN comes back by itself as soon as its slurmd registers.
ReturnToService=2
# Trust the node line below even if slurmd finds a different layout (a VM may report its
# CPUs oddly); otherwise the node would be drained and never run a job.
SlurmdParameters=config_overrides
# Keep finished jobs in the controller for an hour: without accounting, 'scontrol show job'
# is the only place the array tasks' exit codes can be read (default: 300 s).
MinJobAge=3600
# Fast turnaround on one idle node.
SchedulerParameters=sched_interval=2
SlurmdTimeout=60
InactiveLimit=0
KillWait=5
# No mail client is installed (--no-install-recommends); silences "MailProg is invalid".
MailProg=/bin/true
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus ${topo}RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
  sed -n '/^NodeName/p;/^PartitionName/p' "$SLURM_CONF"
}

start_slurm() {
  step "start slurmctld and slurmd"
  local p
  for p in "$SLURMCTLD_PORT" "$SLURMD_PORT"; do
    port_in_use "$p" && die "port $p is in use (a slurm daemon from an earlier run?); stop it or set SLURMCTLD_PORT/SLURMD_PORT"
  done
  # -D: stay in the foreground (we keep the pid and kill it on exit); -i: ignore any saved
  # state (the state dir is new anyway).
  slurmctld -D -i -f "$SLURM_CONF" >"$S/log/slurmctld.out" 2>&1 &
  CTLD_PID=$!
  local i
  for ((i = 0; i < 100; i++)); do
    scontrol ping 2>/dev/null | grep -q UP && break
    kill -0 "$CTLD_PID" 2>/dev/null || break
    sleep 0.2
  done
  if ! scontrol ping 2>/dev/null | grep -q UP; then
    cat "$S/log/slurmctld.out" >&2
    dump_logs
    die "slurmctld did not come up"
  fi
  echo "slurmctld up (pid $CTLD_PID)"
  # -N: the node name to register as, whatever hostname resolution says.
  slurmd -D -N "$NODE" -f "$SLURM_CONF" >"$S/log/slurmd.out" 2>&1 &
  SLURMD_PID=$!
  echo "slurmd started (pid $SLURMD_PID)"
}

wait_node_idle() {
  step "wait for node $NODE to be idle (timeout ${SMOKE_NODE_TIMEOUT}s)"
  local t=$SECONDS state=""
  while ((SECONDS - t < SMOKE_NODE_TIMEOUT)); do
    kill -0 "$SLURMD_PID" 2>/dev/null || { cat "$S/log/slurmd.out" >&2; dump_logs; die "slurmd exited"; }
    state=$(sinfo -h -n "$NODE" -o '%T' 2>/dev/null | head -n 1 || true)
    case $state in
    idle) break ;;
    drain* | down* | fail*) break ;;
    esac
    sleep 1
  done
  if [[ $state != idle ]]; then
    scontrol show node "$NODE" >&2 || true
    cat "$S/log/slurmd.out" >&2
    dump_logs
    die "node $NODE is '${state:-unknown}', not idle, after $((SECONDS - t))s"
  fi
  sinfo
}

# ---------------------------------------------------------------------------------------------
# The stand-in for kestrel in SMOKE_SELFTEST=1 mode: a trivial array job whose tasks each
# write one part of a table and their done file; "merge" and "local" then build the same
# report files from the parts and directly, so the compare step runs too.
selftest_rows() { # shard index -> that shard's rows (SMOKE_ARGS included to prove passthrough)
  local i=$1
  printf '| shard %d | %d | %s |\n' "$i" "$((i * i + 7))" "${EXTRA_ARGS[*]:-none}"
}

emit_job() {
  if ((SMOKE_SELFTEST)); then
    cat <<EOF
#!/bin/bash
#SBATCH --job-name=kestrel-smoke-selftest
#SBATCH --array=0-$((SHARDS - 1))
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
set -euo pipefail
i=\$SLURM_ARRAY_TASK_ID
echo "selftest task \$i of array \$SLURM_ARRAY_JOB_ID on \$(hostname) in \$PWD"
mkdir -p '$SHARDS_DIR'
printf '| shard %d | %d | %s |\n' "\$i" "\$((i * i + 7))" '${EXTRA_ARGS[*]:-none}' >'$SHARDS_DIR'/part-\$i.md
sleep 2
touch "\$(printf '%s/.shard-%d-of-%d.done' '$SHARDS_DIR' "\$i" $SHARDS)"
echo "selftest task \$i done"
EOF
  else
    "$KESTREL" sweep "$EXPERIMENT" --quick --shards "$SHARDS" --emit slurm --out "$SHARDS_DIR" "${EXTRA_ARGS[@]}"
  fi
}

merge_shards() {
  if ((SMOKE_SELFTEST)); then
    mkdir -p "$MERGED_REPORT"
    local i
    for ((i = 0; i < SHARDS; i++)); do cat "$SHARDS_DIR/part-$i.md"; done >"$MERGED_REPORT/tables.md"
    sed 's/^| //; s/ |$//; s/ | /,/g' "$MERGED_REPORT/tables.md" >"$MERGED_REPORT/summary.csv"
  else
    "$KESTREL" report "$SHARDS_DIR" --out "$MERGED_REPORT"
  fi
}

local_reference() {
  if ((SMOKE_SELFTEST)); then
    mkdir -p "$LOCAL_REPORT"
    local i
    for ((i = 0; i < SHARDS; i++)); do selftest_rows "$i"; done >"$LOCAL_REPORT/tables.md"
    sed 's/^| //; s/ |$//; s/ | /,/g' "$LOCAL_REPORT/tables.md" >"$LOCAL_REPORT/summary.csv"
  else
    "$KESTREL" reproduce "$EXPERIMENT" --quick --jobs 2 --out "$W/local" "${EXTRA_ARGS[@]}"
  fi
}

# ---------------------------------------------------------------------------------------------
submit_job() {
  step "emit the job-array script"
  emit_job >"$W/job.sh" || die "emitting the job script failed"
  grep -qE "^#SBATCH +--array[= ]0-$((SHARDS - 1))([^0-9]|$)" "$W/job.sh" ||
    { cat "$W/job.sh" >&2; die "job script has no '#SBATCH --array=0-$((SHARDS - 1))'"; }
  # The job runs with the work dir as its cwd (below), so a relative path in it would break;
  # the out dir at least must appear as the absolute path we passed.
  grep -qF "$SHARDS_DIR" "$W/job.sh" ||
    { cat "$W/job.sh" >&2; die "job script does not name the absolute out dir $SHARDS_DIR"; }
  cat "$W/job.sh"

  step "sbatch"
  # Submitted from the work dir (not the repo root), so the script must not lean on the cwd.
  # --output on the command line overrides any #SBATCH --output, so the logs are where we
  # look; %A = array job id, %a = task index.
  local out
  out=$(cd "$W" && sbatch --parsable --output="$LOGS/slurm-%A_%a.out" "$W/job.sh") ||
    die "sbatch failed"
  JOB_ID=${out%%;*} # --parsable prints "id" or "id;cluster"
  [[ $JOB_ID =~ ^[0-9]+$ ]] || die "sbatch printed '$out', not a job id"
  echo "submitted array job $JOB_ID"
}

wait_job() {
  step "wait for job $JOB_ID to leave the queue (timeout ${SMOKE_TIMEOUT}s)"
  local t=$SECONDS q last=""
  while :; do
    if ! q=$(squeue -h -j "$JOB_ID" -o '%i %T %R' 2>&1); then
      # squeue fails for a job id the controller has purged; make sure it is not the
      # controller that is gone.
      kill -0 "$CTLD_PID" 2>/dev/null || { dump_logs; die "slurmctld died while job $JOB_ID ran"; }
      grep -qi 'invalid job id' <<<"$q" || { dump_logs; die "squeue: $q"; }
      q=""
    fi
    [[ -z $q ]] && break
    if [[ $q != "$last" ]]; then
      printf '[%4ds] %s\n' "$((SECONDS - t))" "$(tr '\n' ';' <<<"$q")"
      last=$q
    fi
    if ((SECONDS - t >= SMOKE_TIMEOUT)); then
      squeue >&2 || true
      scontrol show node "$NODE" >&2 || true
      dump_logs
      die "job $JOB_ID still queued after ${SMOKE_TIMEOUT}s"
    fi
    sleep 2
  done
  echo "job $JOB_ID left the queue after $((SECONDS - t))s"
}

check_tasks() {
  step "check the array tasks"
  local bad=0 i line state code
  # Without accounting, the controller's record (kept by MinJobAge) holds each task's state
  # and exit code: one line per task with -o.
  for ((i = 0; i < SHARDS; i++)); do
    line=$(scontrol -o show job "${JOB_ID}_$i" 2>/dev/null | head -n 1 || true)
    state=$(grep -oE 'JobState=[A-Z_]+' <<<"$line" | cut -d= -f2 || true)
    code=$(grep -oE ' ExitCode=[0-9]+:[0-9]+' <<<"$line" | cut -d= -f2 || true)
    if [[ $state == COMPLETED && $code == 0:0 && -e $(done_file "$i") ]]; then
      echo "task $i: $state, exit $code, $(basename "$(done_file "$i")") present"
    else
      echo "task $i: state '${state:-?}', exit '${code:-?}', done file $(done_file "$i") $([[ -e $(done_file "$i") ]] && echo present || echo MISSING)" >&2
      bad=1
    fi
  done
  if ((bad)); then
    local f
    for f in "$LOGS"/*; do
      [[ -e $f ]] || continue
      printf '\n--- tail of task log %s\n' "$f" >&2
      tail -n 30 "$f" >&2
    done
    die "not every array task of job $JOB_ID succeeded"
  fi
}

compare_reports() {
  step "merge the shards"
  merge_shards || die "merging the shards failed"
  step "local reference run"
  local_reference || die "the local reference run failed"
  step "compare $MERGED_REPORT with $LOCAL_REPORT"
  local f differ=0
  for f in "${COMPARED_FILES[@]}"; do
    [[ -f $MERGED_REPORT/$f ]] || die "no $f in the merged report $MERGED_REPORT"
    [[ -f $LOCAL_REPORT/$f ]] || die "no $f in the local report $LOCAL_REPORT"
    if diff -u "$LOCAL_REPORT/$f" "$MERGED_REPORT/$f"; then
      echo "$f: identical ($(wc -l <"$MERGED_REPORT/$f") lines)"
    else
      differ=1
    fi
  done
  ((differ == 0)) || die "shard tables differ from the local run (diff above: - local, + merged)"
}

# ---------------------------------------------------------------------------------------------
main() {
  echo "slurm smoke: work dir $W$( ((SMOKE_SELFTEST)) && echo ' (self-test: stand-in job, no kestrel)')"
  install_slurm
  start_munge
  write_slurm_conf
  start_slurm
  wait_node_idle
  submit_job
  wait_job
  check_tasks
  compare_reports
  echo
  if ((SMOKE_SELFTEST)); then
    echo "slurm smoke: self-test passed: $SHARDS array tasks ran on the cluster and merged identically"
  else
    echo "slurm smoke: shard tables identical to the local run"
  fi
}

main "$@"
