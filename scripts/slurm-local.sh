#!/usr/bin/env bash
# slurm-local.sh -- turn this one (Debian) machine into a real one-node Slurm
# cluster, so that the job scripts written by `fingereye experiment slurm` can be
# submitted and run end to end (sbatch arrays, --dependency chains) without
# access to a real cluster.
#
# Usage (needs root, or sudo is used):
#   scripts/slurm-local.sh up        install slurm-wlm + munge if missing, write
#                                    /etc/slurm/slurm.conf, start munged,
#                                    slurmctld and slurmd, wait for node idle
#   scripts/slurm-local.sh down      scancel all jobs, stop the three daemons
#   scripts/slurm-local.sh status    sinfo + squeue
#   scripts/slurm-local.sh selftest  array job (0-2) + afterok dependent job
#   scripts/slurm-local.sh smoke [FINGEREYE] [SPEC]
#                                    the cluster check: plan SPEC (default
#                                    experiments/smoke.toml) twice, run one copy
#                                    locally (`experiment run --all`) and submit
#                                    the other through `experiment slurm`, wait,
#                                    and require identical reports and
#                                    per-episode results (latencies aside)
#
# Designed for containers: no systemd needed (daemons are started directly
# unless systemd is PID 1), and no cgroups needed (proctrack/linuxproc,
# task/none, no accounting).  `up` is idempotent: if everything is already
# running with the same config it only waits for the node; otherwise it
# restarts the daemons cleanly.
set -euo pipefail

if [[ $(id -u) -ne 0 ]]; then
    exec sudo -E "$0" "$@"
fi

CLUSTER=fingereye-local
NODE=$(hostname -s)
CONF_DIR=/etc/slurm
CONF=$CONF_DIR/slurm.conf
LOG_DIR=/var/log/slurm
STATE_DIR=/var/lib/slurm/slurmctld
SPOOL_DIR=/var/lib/slurm/slurmd
MUNGE_KEY=/etc/munge/munge.key
UP_TIMEOUT=${UP_TIMEOUT:-60}
SELFTEST_TIMEOUT=${SELFTEST_TIMEOUT:-120}

log() { echo "[slurm-local] $*" >&2; }
die() { log "ERROR: $*"; exit 1; }

have_systemd() { [[ $(ps -p 1 -o comm= 2>/dev/null) == systemd ]]; }

# pid_alive PIDFILE: true if the pid file names a running process
pid_alive() { [[ -s $1 ]] && kill -0 "$(cat "$1")" 2>/dev/null; }

install_packages() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null \
        && command -v munged >/dev/null; then
        return
    fi
    log "installing slurm-wlm and munge with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q --no-install-recommends slurm-wlm munge
    # Debian's postinst may try to start services; make sure nothing half-started
    # lingers with a config we are about to replace.
    stop_daemons quiet
}

setup_munge() {
    install -d -m 0700 -o munge -g munge /etc/munge /var/lib/munge /var/log/munge
    install -d -m 0755 -o munge -g munge /run/munge
    if [[ ! -s $MUNGE_KEY ]]; then
        log "creating munge key $MUNGE_KEY"
        dd if=/dev/urandom of=$MUNGE_KEY bs=1 count=1024 status=none
    fi
    chown munge:munge $MUNGE_KEY
    chmod 0400 $MUNGE_KEY
}

write_conf() {
    local cpus mem_mb real_mem slurm_user new
    cpus=$(nproc)
    mem_mb=$(( $(awk '/^MemTotal:/ {print $2}' /proc/meminfo) / 1024 ))
    real_mem=$(( mem_mb * 95 / 100 ))           # a bit under the total
    slurm_user=slurm
    id slurm >/dev/null 2>&1 || slurm_user=root
    install -d -m 0755 $CONF_DIR
    install -d -m 0755 -o $slurm_user $LOG_DIR $STATE_DIR
    install -d -m 0755 $SPOOL_DIR
    new=$(cat <<EOF
# Written by scripts/slurm-local.sh -- one-node test cluster, no cgroups.
ClusterName=$CLUSTER
SlurmctldHost=$NODE
SlurmUser=$slurm_user
SlurmdUser=root
AuthType=auth/munge
MpiDefault=none
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
DefMemPerCPU=$(( real_mem / cpus / 4 ))
ReturnToService=2
SchedulerType=sched/backfill
StateSaveLocation=$STATE_DIR
SlurmdSpoolDir=$SPOOL_DIR
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=$LOG_DIR/slurmctld.log
SlurmdLogFile=$LOG_DIR/slurmd.log
SlurmctldTimeout=30
SlurmdTimeout=60
MinJobAge=60
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$real_mem State=UNKNOWN
PartitionName=local Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
)
    if [[ -f $CONF ]] && [[ $(cat $CONF) == "$new" ]]; then
        return 1                                  # unchanged
    fi
    log "writing $CONF ($cpus CPUs, RealMemory=${real_mem}M)"
    printf '%s\n' "$new" > $CONF
    return 0
}

daemons_running() {
    pid_alive /run/munge/munged.pid && pid_alive /run/slurmctld.pid \
        && pid_alive /run/slurmd.pid
}

start_daemons() {
    if have_systemd; then
        systemctl restart munge slurmctld slurmd
        return
    fi
    if ! pid_alive /run/munge/munged.pid; then
        log "starting munged"
        runuser -u munge -- /usr/sbin/munged
    fi
    log "starting slurmctld and slurmd"
    pid_alive /run/slurmctld.pid || /usr/sbin/slurmctld
    pid_alive /run/slurmd.pid || /usr/sbin/slurmd
}

# stop_daemons [quiet]: scancel everything, stop slurmd, slurmctld, munged
stop_daemons() {
    if have_systemd; then
        systemctl stop slurmd slurmctld munge 2>/dev/null || true
        return
    fi
    if pid_alive /run/slurmctld.pid; then
        scancel --quiet $(squeue -h -o %i 2>/dev/null) 2>/dev/null || true
    fi
    local name pidfile pid
    for name in slurmd slurmctld munged; do
        pidfile=/run/$name.pid
        [[ $name == munged ]] && pidfile=/run/munge/munged.pid
        pid_alive $pidfile || { pkill_exact $name; continue; }
        pid=$(cat $pidfile)
        [[ ${1:-} == quiet ]] || log "stopping $name (pid $pid)"
        kill "$pid"
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
        kill -9 "$pid" 2>/dev/null || true
        rm -f $pidfile
    done
}

# Stray daemons without a pid file (e.g. started by a package postinst):
# stop them by exact process name and pid, never by pattern.
pkill_exact() {
    local pid
    for pid in $(pgrep -x "$1" || true); do kill "$pid" 2>/dev/null || true; done
}

node_state() { sinfo -h -n "$NODE" -o %T 2>/dev/null | head -n1; }

wait_idle() {
    local state="" t0=$SECONDS
    while (( SECONDS - t0 < UP_TIMEOUT )); do
        state=$(node_state || true)
        case $state in
            idle|mixed|allocated) log "node $NODE is $state"; return 0 ;;
            down*|drain*|fail*)
                scontrol update NodeName="$NODE" State=RESUME 2>/dev/null || true ;;
        esac
        sleep 1
    done
    log "node $NODE not idle after ${UP_TIMEOUT}s (state: '${state}')"
    for f in /var/log/munge/munged.log $LOG_DIR/slurmctld.log $LOG_DIR/slurmd.log; do
        [[ -f $f ]] && { echo "==> $f <=="; tail -n 25 "$f"; }
    done >&2
    return 1
}

cmd_up() {
    install_packages
    setup_munge
    local changed=0
    write_conf && changed=1
    if (( changed )) || ! daemons_running; then
        daemons_running && log "config changed: restarting daemons"
        stop_daemons quiet
        start_daemons
    else
        log "munged, slurmctld and slurmd already running"
    fi
    wait_idle
    sinfo
}

cmd_down() {
    stop_daemons
    log "cluster down"
}

cmd_status() {
    if ! scontrol ping >/dev/null 2>&1; then
        log "slurmctld not reachable: cluster is down (run: $0 up)"
        return 1
    fi
    sinfo
    squeue
}

cmd_selftest() {
    local dir t0 j1 j2 left
    dir=$(mktemp -d /tmp/slurm-selftest.XXXXXX)
    chmod 0755 "$dir"
    t0=$(date +%s.%N)
    j1=$(sbatch --parsable --array=0-2 --job-name=st-stage1 --chdir="$dir" \
        --output="$dir/stage1-%a.out" --ntasks=1 --cpus-per-task=1 --mem=100M \
        --wrap 'echo "$SLURM_ARRAY_TASK_ID" > "task-$SLURM_ARRAY_TASK_ID.txt"')
    j2=$(sbatch --parsable --dependency=afterok:"$j1" --job-name=st-stage2 \
        --chdir="$dir" --output="$dir/stage2.out" --ntasks=1 --mem=100M \
        --wrap 'for i in 0 1 2; do [ "$(cat task-$i.txt)" = "$i" ] || exit 1; done; echo OK > result.txt')
    log "submitted stage1 array $j1, stage2 $j2 (dir $dir)"
    while :; do
        left=$(squeue -h -j "$j1,$j2" -o '%i %T %r' 2>/dev/null || true)
        [[ -z $left ]] && break
        if grep -q DependencyNeverSatisfied <<<"$left"; then
            scancel "$j2"; die "stage1 failed, dependency never satisfied: $dir"
        fi
        if (( $(date +%s) - ${t0%.*} > SELFTEST_TIMEOUT )); then
            squeue; scancel "$j1" "$j2"; die "selftest timed out after ${SELFTEST_TIMEOUT}s"
        fi
        sleep 0.5
    done
    local wall
    wall=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN {printf "%.1f", b - a}')
    if [[ $(cat "$dir/result.txt" 2>/dev/null) == OK ]]; then
        log "selftest OK in ${wall}s (jobs $j1, $j2; dir $dir)"
        rm -rf "$dir"
    else
        ls -l "$dir" >&2; cat "$dir"/*.out >&2 2>/dev/null || true
        die "selftest FAILED after ${wall}s: no OK in $dir/result.txt"
    fi
}

cmd_smoke() {
    local bin=${1:-} spec=${2:-} root t0 t_local t_slurm ids left
    local here
    here=$(cd "$(dirname "$0")/.." && pwd)
    [[ -n $bin ]] || bin=$(command -v fingereye || echo "${CARGO_TARGET_DIR:-$HOME/.cache/fingereye-target}/release/fingereye")
    [[ -n $spec ]] || spec=$here/experiments/smoke.toml
    [[ -x $bin ]] || die "no fingereye binary at $bin (build it: cargo build --release -p fingereye)"
    scontrol ping >/dev/null 2>&1 || die "the cluster is down (run: $0 up)"
    root=$(mktemp -d /tmp/fingereye-slurm-smoke.XXXXXX)
    chmod 0755 "$root"
    "$bin" experiment plan --spec "$spec" --out "$root/local" >/dev/null
    "$bin" experiment plan --spec "$spec" --out "$root/slurm" >/dev/null
    t0=$(date +%s)
    "$bin" experiment run "$root/local" --all --jobs 2 > "$root/local-run.log" 2>&1 \
        || { tail -n 20 "$root/local-run.log" >&2; die "the local run failed ($root/local-run.log)"; }
    t_local=$(( $(date +%s) - t0 ))
    log "local run --all: ${t_local}s"
    t0=$(date +%s)
    "$bin" experiment slurm "$root/slurm" --cpus-per-task 1 --submit
    mapfile -t ids < "$root/slurm/slurm/submitted"
    local joined
    joined=$(IFS=,; echo "${ids[*]}")
    while :; do
        left=$(squeue -h -j "$joined" -o '%i %T %r' 2>/dev/null || true)
        [[ -z $left ]] && break
        if grep -q DependencyNeverSatisfied <<<"$left"; then
            scancel "${ids[@]}"
            "$bin" experiment status "$root/slurm" >&2 || true
            die "a stage failed on Slurm (logs in $root/slurm/logs)"
        fi
        sleep 2
    done
    t_slurm=$(( $(date +%s) - t0 ))
    log "Slurm submission to completion: ${t_slurm}s"
    "$bin" experiment status "$root/slurm"
    "$bin" experiment report "$root/local" > /dev/null
    "$bin" experiment report "$root/slurm" > /dev/null
    local f ok=1
    for f in tables.md tables.csv; do
        if cmp -s "$root/local/report/$f" "$root/slurm/report/$f"; then
            log "report/$f identical"
        else
            ok=0; diff "$root/local/report/$f" "$root/slurm/report/$f" >&2 || true
        fi
    done
    grep -q "Evaluations done: \([0-9]*\) of \1\." "$root/slurm/report/tables.md" \
        || { ok=0; log "the Slurm report is incomplete"; }
    python3 - "$root/local" "$root/slurm" <<'PY' || ok=0
import json, pathlib, sys
a, b = map(pathlib.Path, sys.argv[1:3])
files = sorted(p.relative_to(a) for p in a.glob("evals/**/*.jsonl"))
assert files, "no evaluation results"
def rows(p):
    out = []
    for line in p.read_text().splitlines():
        r = json.loads(line)
        r.pop("mean_replan_latency_s", None)
        out.append(r)
    return out
bad = [str(f) for f in files if rows(a / f) != rows(b / f)]
print(f"[slurm-local] {len(files) - len(bad)} of {len(files)} per-episode result files identical (latencies aside)", file=sys.stderr)
sys.exit(1 if bad else 0)
PY
    if (( ok )); then
        if [[ ${SLURM_SMOKE_KEEP:-0} == 1 ]]; then
            log "smoke OK: local ${t_local}s, Slurm ${t_slurm}s; folders in $root"
        else
            # ~260 MB a run; a failed run keeps its folders for the logs.
            rm -rf "$root"
            log "smoke OK: local ${t_local}s, Slurm ${t_slurm}s (folders removed; SLURM_SMOKE_KEEP=1 keeps them)"
        fi
    else
        die "smoke FAILED: local and Slurm results differ ($root)"
    fi
}

case ${1:-} in
    up) cmd_up ;;
    down) cmd_down ;;
    status) cmd_status ;;
    selftest) cmd_selftest ;;
    smoke) shift; cmd_smoke "$@" ;;
    *) sed -n '2,25p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
