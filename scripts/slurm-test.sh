#!/usr/bin/env bash
# Runs the Slurm job array of docs/tuning.md ("Monte Carlo over stages") on a REAL, private, single-node
# Slurm and checks that `harness merge` of the shards equals the unsharded study byte for byte:
#   1. installs slurm-wlm and munge when missing (apt-get; as another user than root the whole script
#      re-runs itself with sudo, see below);
#   2. starts munged, slurmctld and slurmd by hand (no systemd), all state, sockets, logs and outputs under
#      one temporary directory, on free ports, with a fresh munge key;
#   3. submits docs/tuning.md's job array, made small (`--array=0-3`, 1 CPU, 8 samples, `--shard
#      $SLURM_ARRAY_TASK_ID/4`), with `sbatch --wait` (bounded
#      by SLURM_TEST_TIMEOUT seconds, default 600), checks each task ran under Slurm (4 distinct task ids,
#      one array job id, 4 distinct job ids), merges the shards and compares samples.csv, summary.csv,
#      robust.json and rms_cdf.svg with the same study run unsharded (`cmp`).
# The daemons (and anything left of the job) are stopped on exit and the temporary directory is removed
# (kept when SLURM_TEST_KEEP=1). Slurm's daemons run as root (SlurmUser=root): as another user the script
# re-runs itself with sudo. The harness binary is $HARNESS (default target/release/harness).
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)

fail_msg=""
fail() { fail_msg="$*"; echo "slurm-test: FAIL: $*" >&2; exit 1; }
log() { echo "slurm-test: $*"; }

HARNESS=${HARNESS:-target/release/harness}
[ -x "$HARNESS" ] || fail "harness binary '$HARNESS' not found or not executable (build it: cargo build --release -p harness, or set HARNESS)"
HARNESS=$(realpath "$HARNESS")

if [ "$(id -u)" -ne 0 ]; then
  exec sudo env HARNESS="$HARNESS" SLURM_TEST_KEEP="${SLURM_TEST_KEEP:-}" \
    SLURM_TEST_TIMEOUT="${SLURM_TEST_TIMEOUT:-}" bash "$repo/scripts/slurm-test.sh" "$@"
fi

# --- 1. packages ---------------------------------------------------------------------------------------
need_apt=()
for pkg in slurm-wlm munge; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  log "installing Debian packages: ${need_apt[*]}"
  apt-get update -qq
  env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi
for bin in munged slurmctld slurmd sbatch sinfo scontrol squeue; do
  command -v "$bin" >/dev/null || fail "$bin not found after installing slurm-wlm/munge"
done

timeout_s=${SLURM_TEST_TIMEOUT:-600}
[ -n "$timeout_s" ] || timeout_s=600
start_time=$(date +%s)

# --- 2. a private single-node Slurm ----------------------------------------------------------------------
T=$(mktemp -d "${TMPDIR:-/tmp}/slurm-test.XXXXXX")
# munged requires execute permission for all on every directory above its socket
chmod 755 "$T"
munged_pid="" ctld_pid="" slurmd_pid="" sbatch_pid=""
status=1

# The daemons and sbatch get SLURM_TEST_MARK=$T in their environment (this shell has not), which the
# slurmstepd's they fork and the job's processes inherit. On exit, stop the daemons by pid, then any such
# process still alive (found by that exact variable in /proc/PID/environ), never by name.
own_pids() {
  local p
  for p in /proc/[0-9]*; do
    p=${p#/proc/}
    { tr '\0' '\n' <"/proc/$p/environ"; } 2>/dev/null | grep -qxF "SLURM_TEST_MARK=$T" && echo "$p"
  done
  return 0
}
stop_pid() { # TERM, up to 5 s, then KILL
  [ -n "$1" ] || return 0
  kill "$1" 2>/dev/null || true
  for _ in $(seq 50); do kill -0 "$1" 2>/dev/null || break; sleep 0.1; done
  kill -9 "$1" 2>/dev/null || true
  wait "$1" 2>/dev/null || true
}
cleanup() {
  local rc=$? p
  trap - EXIT INT TERM
  [ "$status" -eq 0 ] || [ "$rc" -ne 0 ] || rc=1
  if [ "$rc" -ne 0 ] && [ -d "$T" ]; then
    for f in "$T"/log/* "$T"/work/logs/*; do
      [ -f "$f" ] || continue
      echo "----- $f (last 20 lines)" >&2
      tail -n 20 "$f" >&2
    done
    [ -z "$fail_msg" ] || echo "slurm-test: FAIL: $fail_msg" >&2
  fi
  # the submitter first, then the jobs (while the controller is up, so no pending task starts), then the
  # controller before slurmd (nothing new is launched), munged last
  stop_pid "$sbatch_pid"
  if [ -n "$ctld_pid" ] && kill -0 "$ctld_pid" 2>/dev/null; then
    timeout 10 scancel --quiet --user=root 2>/dev/null || true
    for _ in $(seq 50); do
      [ -z "$(timeout 5 squeue -h -o %i 2>/dev/null || echo error)" ] && break
      sleep 0.2
    done
  fi
  stop_pid "$ctld_pid"
  stop_pid "$slurmd_pid"
  stop_pid "$munged_pid"
  for p in $(own_pids); do kill -9 "$p" 2>/dev/null || true; done
  sleep 0.2
  left_over=$(own_pids | tr '\n' ' ')
  [ -z "$left_over" ] || { echo "slurm-test: processes left behind: $left_over" >&2; [ "$rc" -ne 0 ] || rc=1; }
  if [ "${SLURM_TEST_KEEP:-}" = 1 ]; then
    echo "slurm-test: kept $T" >&2
  else
    rm -rf "$T"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

mkdir -p "$T"/munge "$T"/munge-key "$T"/log "$T"/ctld "$T"/spool "$T"/run "$T"/work/logs "$T"/work/tasks "$T"/work/shards
chmod 755 "$T"/munge
chmod 700 "$T"/munge-key

# munge: a fresh key (munged refuses a key readable by others) and a private socket
key="$T/munge-key/munge.key"
dd if=/dev/urandom of="$key" bs=1024 count=1 status=none
chmod 400 "$key"
sock="$T/munge/munge.socket.2"
mark=(env "SLURM_TEST_MARK=$T")
"${mark[@]}" munged --foreground --socket="$sock" --key-file="$key" --pid-file="$T/munge/munged.pid" \
  --log-file="$T/log/munged.log" --seed-file="$T/munge-key/munged.seed" >"$T/log/munged.out" 2>&1 &
munged_pid=$!
for _ in $(seq 100); do [ -S "$sock" ] && break; sleep 0.1; done
[ -S "$sock" ] || fail "munged did not create its socket $sock"
munge --socket="$sock" -n | unmunge --socket="$sock" >/dev/null || fail "munge/unmunge round trip failed"

# two free TCP ports for slurmctld and slurmd (from 6817 on, the defaults, skipping ports in use)
port_free() { ! (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
free_ports=()
for ((p = 6817; p < 6917 && ${#free_ports[@]} < 2; p++)); do port_free "$p" && free_ports+=("$p"); done
[ ${#free_ports[@]} -eq 2 ] || fail "no two free TCP ports in 6817..6916"

host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(awk '/^MemTotal:/ { print int($2 / 1024) }' /proc/meminfo)
# slurmd refuses a node with more memory than it has: leave a margin
mem_mb=$((mem_mb * 9 / 10))
export SLURM_CONF="$T/slurm.conf"
cat >"$SLURM_CONF" <<EOF
ClusterName=slurmtest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=${free_ports[0]}
SlurmdPort=${free_ports[1]}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$sock
StateSaveLocation=$T/ctld
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/run/slurmctld.pid
SlurmdPidFile=$T/run/slurmd.pid
SlurmctldLogFile=$T/log/slurmctld.log
SlurmdLogFile=$T/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MailProg=/bin/true
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF

"${mark[@]}" slurmctld -D -i -f "$SLURM_CONF" >"$T/log/slurmctld.out" 2>&1 &
ctld_pid=$!
"${mark[@]}" slurmd -D -f "$SLURM_CONF" -N "$host" >"$T/log/slurmd.out" 2>&1 &
slurmd_pid=$!
for _ in $(seq 120); do
  state=$(timeout 5 sinfo -h -n "$host" -o %T 2>/dev/null || true)
  [ "$state" = idle ] && break
  for p in "$munged_pid" "$ctld_pid" "$slurmd_pid"; do
    kill -0 "$p" 2>/dev/null || fail "a daemon (pid $p) died at start (see the logs above)"
  done
  sleep 0.5
done
[ "$state" = idle ] || fail "node $host not idle after 60 s (sinfo: '${state:-no answer}')"
log "Slurm $(sinfo -V | awk '{print $2}') up: node $host idle ($cpus CPUs), ports ${free_ports[*]}, in $T"

# --- 3. the docs' job array, small -----------------------------------------------------------------------
W="$T/work"
# one copy of the binary for the shards and the whole study (a rebuild meanwhile cannot mix versions)
mkdir -p "$T/bin"
cp "$HARNESS" "$T/bin/harness"
HARNESS="$T/bin/harness"
# The job is docs/tuning.md's own ("A Slurm job array:"), made small: 4 tasks of 1 CPU, 8 samples, the
# repository's files. Each substitution must apply: a changed docs block fails here, not silently.
job=$(awk '/A Slurm job array:/ {f = 1} f && /^```sh/ {g = 1; next} g && /^```/ {exit} g' "$repo/docs/tuning.md")
[ -n "$job" ] || fail "docs/tuning.md has no Slurm job array block after 'A Slurm job array:'"
sub() {
  [[ "$job" == *"$1"* ]] || fail "docs/tuning.md's job array no longer contains '$1' (update scripts/slurm-test.sh)"
  job=${job//"$1"/"$2"}
}
sub "--array=0-15" "--array=0-3"
sub "--cpus-per-task=4" "--cpus-per-task=1"
sub '/16"' '/4"'
sub "harness robust study.toml" "$(printf '%q' "$HARNESS") robust $(printf '%q' "$repo/scenarios/fosmc_1hz.toml")"
sub "--uncertainty scenarios/uncertainty.toml" "--uncertainty $(printf '%q' "$repo/scenarios/uncertainty.toml")"
sub "--samples 100000" "--samples 8"
sub "--controller-params fosmc.toml" "--controller-params $(printf '%q' "$repo/scenarios/tuned/fosmc.toml")"
sub '--out "shards/' "--out \"$W/shards/"
command=$(grep -v '^#' <<<"$job")
{
  echo '#!/bin/bash'
  grep '^#SBATCH' <<<"$job"
  echo "#SBATCH --output=$W/logs/%A_%a.out"
  echo 'set -euo pipefail'
  echo '[ -n "${SLURM_JOB_ID:-}" ] && [ -n "${SLURM_ARRAY_TASK_ID:-}" ] || { echo "not under Slurm" >&2; exit 1; }'
  echo 'echo "$SLURM_JOB_ID $SLURM_ARRAY_JOB_ID $SLURM_ARRAY_TASK_ID $SLURM_ARRAY_TASK_COUNT $(hostname -s)" \'
  echo "  >\"$W/tasks/\$SLURM_ARRAY_TASK_ID\""
  echo "$command"
} >"$W/robust.sh"
# The same study unsharded: the docs' command without --shard, into whole/.
whole=$(tr -d '\\\n' <<<"$command" | sed -e 's|--shard "$SLURM_ARRAY_TASK_ID/4"||' -e "s|--out \"$W/shards/\$SLURM_ARRAY_TASK_ID\"|--out \"$W/whole\"|")
[[ "$whole" != *SLURM_ARRAY_TASK_ID* ]] || fail "could not make the unsharded command from: $command"

left=$((timeout_s - ($(date +%s) - start_time)))
[ "$left" -gt 0 ] || fail "no time left for the job array (SLURM_TEST_TIMEOUT=$timeout_s s)"
log "sbatch --array=0-3 --wait (at most $left s)"
# in the background: `wait` returns at once on INT/TERM, so the trap can stop everything
(cd "$W" && exec timeout "$left" "${mark[@]}" sbatch --parsable --wait "$W/robust.sh") >"$W/sbatch.out" 2>"$W/logs/sbatch.err" &
sbatch_pid=$!
set +e
wait "$sbatch_pid"
rc=$?
set -e
sbatch_pid=""
array_job=$(head -n 1 "$W/sbatch.out")
if [ "$rc" -eq 124 ]; then
  squeue -a >&2 || true
  fail "the job array did not finish within $timeout_s s (SLURM_TEST_TIMEOUT)"
fi
[ "$rc" -eq 0 ] || fail "the job array failed (sbatch --wait exit code $rc; see the logs above)"
array_job=${array_job%%;*}
log "array job $array_job done"

# each task ran under Slurm: 4 files, task ids 0..3, one array job id (the submitted one), distinct job ids
ntasks=$(find "$W/tasks" -type f | wc -l)
[ "$ntasks" -eq 4 ] || fail "$ntasks task files, expected 4 (one per array task)"
tasks=$(cat "$W"/tasks/*)
echo "$tasks" | sed 's/^/  task: job_id array_job_id task_id task_count host = /'
[ "$(echo "$tasks" | awk '{print $3}' | sort -n | tr '\n' ' ')" = "0 1 2 3 " ] ||
  fail "array task ids are not 0 1 2 3"
[ "$(echo "$tasks" | awk '{print $2}' | sort -u)" = "$array_job" ] ||
  fail "tasks do not all belong to array job $array_job"
[ "$(echo "$tasks" | awk '{print $1}' | sort -u | wc -l)" -eq 4 ] || fail "the 4 tasks do not have 4 distinct job ids"
[ "$(echo "$tasks" | awk '{print $4}' | sort -u)" = 4 ] || fail "SLURM_ARRAY_TASK_COUNT is not 4"
for k in 0 1 2 3; do
  [ -f "$W/shards/$k/samples.csv" ] || fail "shard $k wrote no samples.csv"
done

"$HARNESS" merge --out "$W/merged" "$W"/shards/* >"$W/logs/merge.out" 2>&1 ||
  fail "harness merge failed: $(cat "$W/logs/merge.out")"
SLURM_CPUS_PER_TASK=1 bash -c "$whole" >"$W/logs/whole.out" 2>&1 ||
  fail "unsharded harness robust failed: $(cat "$W/logs/whole.out")"
# (manifest.json differs by design: it records the command line and the merged shard directories)
for f in samples.csv summary.csv robust.json rms_cdf.svg; do
  cmp "$W/merged/$f" "$W/whole/$f" || fail "$f of the merged shards differs from the unsharded study"
done
# 8 samples for each of the job's two controllers (the tuned file and FOSMC's defaults)
nsamples=$(($(wc -l <"$W/whole/samples.csv") - 1))
[ "$nsamples" -eq 16 ] || fail "the study has $nsamples rows, expected 16 (8 samples x 2 controllers)"
status=0
log "ok: 4 array tasks under Slurm, merge of the shards = unsharded study ($nsamples samples; samples.csv, summary.csv, robust.json, rms_cdf.svg byte-identical) in $(($(date +%s) - start_time)) s"
