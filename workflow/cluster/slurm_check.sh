#!/usr/bin/env bash
# make slurm-check: the default workflow on a single-node SLURM cluster, compared with a local run.
#
#   workflow/cluster/slurm_check.sh [LOCAL_METRICS_CSV]
#   workflow/cluster/slurm_check.sh --setup-only     # steps 1-2 only; the daemons keep running
#
# Needs root (apt-get, daemons) and minutes. It
#   1. installs Debian's slurm-wlm, slurmdbd, munge and mariadb-server if missing, and the
#      Snakemake SLURM executor plugin into the venv;
#   2. writes a one-node configuration (this machine as node and controller, no cgroups,
#      accounting through slurmdbd on MariaDB so that `sacct` lists finished jobs) and starts
#      munged, mariadb, slurmdbd, slurmctld and slurmd;
#   3. copies the repository (without results/, logs/, benchmarks/, .snakemake/, .git) twice to a
#      temporary folder and runs the default workflow locally in one (snakemake --cores 2), unless
#      a local metrics.csv is given as argument (or LOCAL_METRICS);
#   4. meanwhile (after it with SEQUENTIAL=1) runs the default workflow in the other copy with
#      snakemake --executor slurm --profile profiles/slurm;
#   5. prints the jobs that `sacct` lists for the run, and per rule the requested against the used
#      memory and time (a job above its request fails the check);
#   6. compares the two results/report/metrics.csv (every column but timings, as text).
# Exit status 1 on any difference or failure.
# The daemons that this run started are stopped at the end unless KEEP_DAEMONS=1; a rerun reuses
# daemons that are already running. The working tree's results/ is never touched.
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
VENV=${VENV:-$REPO/.venv}
CORES=${CORES:-2}
SETUP_ONLY=0
if [ "${1:-}" = --setup-only ]; then SETUP_ONLY=1; shift; fi
LOCAL_METRICS=${1:-${LOCAL_METRICS:-}}
KEEP_DAEMONS=${KEEP_DAEMONS:-0}
WORK=${SLURM_CHECK_DIR:-$(mktemp -d /tmp/morphlib-slurm-check.XXXXXX)}
MARK="# written by morphlib workflow/cluster/slurm_check.sh"
RUNDIR=/run/morphlib-slurm
STATEDIR=/var/lib/morphlib-slurm
LOGDIR=/var/log/morphlib-slurm
STARTED=()

step() { printf '\n== %s  [%s]\n' "$*" "$(date -u +%H:%M:%S)"; }
die() { echo "slurm-check: FAIL: $*" >&2; exit 1; }
running() { pgrep -x "$1" >/dev/null 2>&1; }

stop_daemons() {
    [ "$KEEP_DAEMONS" = 1 ] && return 0
    local i name
    for ((i = ${#STARTED[@]} - 1; i >= 0; i--)); do
        name=${STARTED[i]}
        case $name in
            mariadb) mysqladmin shutdown >/dev/null 2>&1 || true ;;
            munged) [ -f /run/munge/munged.pid ] && kill "$(cat /run/munge/munged.pid)" 2>/dev/null || true ;;
            *) [ -f "$RUNDIR/$name.pid" ] && kill "$(cat "$RUNDIR/$name.pid")" 2>/dev/null || true ;;
        esac
    done
    [ ${#STARTED[@]} -gt 0 ] && echo "stopped: ${STARTED[*]} (KEEP_DAEMONS=1 keeps them)"
    return 0
}
cleanup() {
    # a local run still going (the SLURM run failed): its process group
    if [ -n "${LOCAL_PID:-}" ]; then kill -TERM -- "-$LOCAL_PID" 2>/dev/null || true; fi
    stop_daemons
}
trap cleanup EXIT

wait_for() {  # wait_for SECONDS DESCRIPTION COMMAND...
    local n=$1 what=$2; shift 2
    for ((i = 0; i < n; i++)); do "$@" >/dev/null 2>&1 && return 0; sleep 1; done
    die "$what did not come up in ${n}s (logs: $LOGDIR)"
}

[ "$(id -u)" = 0 ] || die "needs root (apt-get and the SLURM daemons)"
[ -x "$VENV/bin/snakemake" ] || die "no $VENV/bin/snakemake: run make setup first"

step "1. packages"
need=()
command -v slurmctld >/dev/null || need+=(slurm-wlm)
command -v slurmdbd >/dev/null || need+=(slurmdbd)
command -v munged >/dev/null || need+=(munge)
command -v mariadbd >/dev/null || need+=(mariadb-server)
if [ ${#need[@]} -gt 0 ]; then
    echo "apt-get install ${need[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
echo "slurm: $(slurmctld -V)   munge: $(munged --version 2>&1 | head -1)   $(mariadbd --version | cut -d' ' -f2-4)"
if ! "$VENV/bin/python" -c 'import snakemake_executor_plugin_slurm' 2>/dev/null; then
    echo "pip install snakemake-executor-plugin-slurm (extra [slurm] of pyproject.toml)"
    "$VENV/bin/python" -m pip install --quiet 'snakemake-executor-plugin-slurm>=1.0'
fi
echo "snakemake $("$VENV/bin/snakemake" --version), $("$VENV/bin/python" -m pip show snakemake-executor-plugin-slurm 2>/dev/null | sed -n 's/^Version: /snakemake-executor-plugin-slurm /p')"

step "2. one-node SLURM on $(hostname -s)"
mkdir -p "$RUNDIR" "$STATEDIR/ctld" "$STATEDIR/d" "$LOGDIR" /etc/slurm
NODE=$(hostname -s)
# this machine's CPUs and memory as slurmd sees them; 1 GiB kept for the daemons
HW=$(slurmd -C | head -1 | grep -o 'CPUs=.*ThreadsPerCore=[0-9]*')
MEM=$(slurmd -C | head -1 | sed 's/.*RealMemory=\([0-9]*\).*/\1/')
MEM=$((MEM > 2048 ? MEM - 1024 : MEM))
DBPASS=morphlib-slurm
for f in /etc/slurm/slurm.conf /etc/slurm/slurmdbd.conf; do
    [ ! -e "$f" ] || grep -qF "$MARK" "$f" || die "$f exists and was not written by this check; not touching it"
done
cat >/etc/slurm/slurm.conf <<EOF
$MARK
ClusterName=morphlib
SlurmctldHost=$NODE(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
StateSaveLocation=$STATEDIR/ctld
SlurmdSpoolDir=$STATEDIR/d
SlurmctldPidFile=$RUNDIR/slurmctld.pid
SlurmdPidFile=$RUNDIR/slurmd.pid
SlurmctldLogFile=$LOGDIR/slurmctld.log
SlurmdLogFile=$LOGDIR/slurmd.log
# no cgroups in a container: processes tracked through /proc, no task binding
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MailProg=/bin/true
MinJobAge=20   # below 3 x the profile's status interval: the plugin polls sacct
# accounting: slurmdbd (MariaDB), so that sacct lists finished jobs; job comments hold the rule
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=5
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
AccountingStorageEnforce=associations
AccountingStoreFlags=job_comment
JobCompType=jobcomp/none
NodeName=$NODE NodeAddr=127.0.0.1 $HW RealMemory=$MEM State=UNKNOWN
PartitionName=main Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
cat >/etc/slurm/slurmdbd.conf <<EOF
$MARK
AuthType=auth/munge
DbdHost=localhost
SlurmUser=root
PidFile=$RUNDIR/slurmdbd.pid
LogFile=$LOGDIR/slurmdbd.log
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=slurm
StoragePass=$DBPASS
StorageLoc=slurm_acct_db
EOF
chmod 600 /etc/slurm/slurmdbd.conf
sed -n 's/^NodeName=/node: NodeName=/p' /etc/slurm/slurm.conf

if ! running munged; then
    [ -s /etc/munge/munge.key ] || { mungekey --create --keyfile /etc/munge/munge.key; chown munge:munge /etc/munge/munge.key; chmod 400 /etc/munge/munge.key; }
    mkdir -p /run/munge && chown munge:munge /run/munge
    su -s /bin/sh munge -c /usr/sbin/munged
    STARTED+=(munged)
fi
wait_for 20 munged sh -c 'munge -n | unmunge'
if ! running mariadbd; then
    mkdir -p /run/mysqld && chown mysql:mysql /run/mysqld
    (mysqld_safe >"$LOGDIR/mariadb.log" 2>&1 &)
    STARTED+=(mariadb)
fi
wait_for 60 mariadb mysqladmin ping
mysql <<EOF
CREATE DATABASE IF NOT EXISTS slurm_acct_db;
CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY '$DBPASS';
GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost';
EOF
if ! running slurmdbd; then slurmdbd; STARTED+=(slurmdbd); fi
wait_for 60 slurmdbd sacctmgr -n list cluster
sacctmgr -i -Q add cluster morphlib >/dev/null 2>&1 || true
sacctmgr -i -Q add account morphlib Cluster=morphlib Description=morphlib Organization=morphlib >/dev/null 2>&1 || true
sacctmgr -i -Q add user "$(id -un)" Account=morphlib DefaultAccount=morphlib >/dev/null 2>&1 || true
if running slurmctld; then scontrol reconfigure; else slurmctld; STARTED+=(slurmctld); fi
wait_for 60 slurmctld scontrol ping
if ! running slurmd; then slurmd; STARTED+=(slurmd); fi
wait_for 60 "node $NODE" sh -c "sinfo -h -N -n $NODE -o %t | grep -Eq '^(idle|mix|alloc)'"
scontrol update NodeName="$NODE" State=RESUME >/dev/null 2>&1 || true
sinfo
sacctmgr -n -P list association format=Cluster,Account,User | sed 's/^/association: /'
[ ${#STARTED[@]} -gt 0 ] && echo "started: ${STARTED[*]}"
if [ "$SETUP_ONLY" = 1 ]; then KEEP_DAEMONS=1; echo "cluster up (--setup-only)"; exit 0; fi

copy_repo() {  # copy_repo DEST: the repository without outputs, .git and the venv (used in place)
    mkdir -p "$1"
    tar -C "$REPO" -c --exclude=./results --exclude=./logs --exclude=./benchmarks \
        --exclude=./.snakemake --exclude=./.venv --exclude=./.git . | tar -C "$1" -x
}
export PATH="$VENV/bin:$PATH"
LOCAL_PID=

step "3. copies of the repository"
# one snapshot for both runs (the working tree may change meanwhile); each copy imports morphlib
# from its own tree (PYTHONPATH), not from the venv's editable install
copy_repo "$WORK/slurm"
if [ -n "$LOCAL_METRICS" ]; then
    [ -s "$LOCAL_METRICS" ] || die "no file $LOCAL_METRICS"
    LOCAL_METRICS=$(realpath "$LOCAL_METRICS")
    echo "local run: the given $LOCAL_METRICS"
else
    cp -a "$WORK/slurm" "$WORK/local"
    LOCAL_METRICS=$WORK/local/results/report/metrics.csv
    echo "local run: snakemake --cores $CORES in $WORK/local"
    echo "$(date +%s)" >"$WORK/local.t0"
    # own process group (setsid), so that a failure here can stop it with everything it started
    setsid bash -c 'cd "$1/local" && PYTHONPATH="$1/local" snakemake --cores "$2" >"$1/local.log" 2>&1
                    echo $? >"$1/local.rc"; date +%s >"$1/local.t1"' _ "$WORK" "$CORES" &
    LOCAL_PID=$!
    # SEQUENTIAL=1: wait for it before the SLURM run; else both run at once
    [ "${SEQUENTIAL:-0}" = 1 ] && { wait "$LOCAL_PID" || true; LOCAL_PID=; }
fi
echo "SLURM run: in $WORK/slurm"

step "4. SLURM run: snakemake --executor slurm --profile profiles/slurm"
SINCE=$(date +%Y-%m-%dT%H:%M:%S)
t0=$(date +%s)
(cd "$WORK/slurm" && PYTHONPATH="$WORK/slurm" snakemake --executor slurm --profile profiles/slurm >"$WORK/slurm.log" 2>&1) \
    || { tail -40 "$WORK/slurm.log"; die "SLURM run failed (log: $WORK/slurm.log)"; }
echo "SLURM run done in $(($(date +%s) - t0)) s: $(grep -c '^Job [0-9]* has been submitted with SLURM jobid' "$WORK/slurm.log") SLURM jobs; log: $WORK/slurm.log"
if [ -e "$WORK/local.t0" ]; then
    [ -n "$LOCAL_PID" ] && { echo "waiting for the local run"; wait "$LOCAL_PID" || true; LOCAL_PID=; }
    [ "$(cat "$WORK/local.rc" 2>/dev/null)" = 0 ] || { tail -30 "$WORK/local.log"; die "local run failed (log: $WORK/local.log)"; }
    echo "local run done in $(($(cat "$WORK/local.t1") - $(cat "$WORK/local.t0"))) s: $(grep -c '^Finished jobid' "$WORK/local.log") jobs; log: $WORK/local.log"
fi

step "5. sacct: the run's jobs"
RUN_ID=$(sed -n 's/^SLURM run ID: //p' "$WORK/slurm.log" | head -1)
[ -n "$RUN_ID" ] || die "no 'SLURM run ID' in $WORK/slurm.log"
sleep 2  # let slurmctld hand the last records to slurmdbd
echo "sacct -X --name $RUN_ID (the run ID is every job's name; the comment names rule and wildcards):"
sacct -X --name "$RUN_ID" --starttime "$SINCE" \
    --format JobID,Comment%64,Partition,Account,AllocCPUS,ReqMem,Timelimit,Elapsed,State,ExitCode \
    | tee "$WORK/sacct.txt"
sacct --name "$RUN_ID" --starttime "$SINCE" -n -P \
    --format JobID,Comment,State,ReqMem,MaxRSS,Elapsed,Timelimit >"$WORK/sacct_steps.txt"
"$VENV/bin/python" - "$WORK/sacct_steps.txt" <<'PY'
import re
import sys
from collections import defaultdict

def mb(v):  # sacct sizes: 354160K, 1000M, 2G
    m = re.fullmatch(r"([\d.]+)([KMGT]?)", v or "")
    return float(m.group(1)) * {"K": 1 / 1024, "": 1 / 2**20, "M": 1, "G": 1024, "T": 2**20}[m.group(2)] if m else 0.0

def sec(v):  # [D-]HH:MM:SS
    d, _, hms = v.rpartition("-")
    h, m, s = (["0"] * 3 + hms.split(":"))[-3:]
    return int(d or 0) * 86400 + int(h) * 3600 + int(m) * 60 + float(s)

jobs, peak = {}, defaultdict(float)
for line in open(sys.argv[1]):
    jid, comment, state, req, rss, elapsed, limit = line.rstrip("\n").split("|")
    if "." in jid:
        peak[jid.split(".")[0]] = max(peak[jid.split(".")[0]], mb(rss))
    else:
        rule = re.sub(r"_wildcards_.*", "", comment.removeprefix("rule_"))
        jobs[jid] = (rule, state, mb(req), sec(elapsed), sec(limit))
states = defaultdict(int)
rules = defaultdict(lambda: [0, 0.0, 0.0, 0.0, 0.0])
for jid, (rule, state, req, el, lim) in jobs.items():
    states[state] += 1
    r = rules[rule]
    r[0] += 1; r[1] = max(r[1], req); r[2] = max(r[2], peak[jid]); r[3] = max(r[3], el); r[4] = max(r[4], lim)
print(f"\nsacct: {len(jobs)} jobs: " + ", ".join(f"{n} {s}" for s, n in sorted(states.items())))
print("per rule, from sacct (MaxRSS: the largest step of a job, the in-job snakemake included):")
print(f"  {'rule':22} {'jobs':>4} {'ReqMem':>8} {'MaxRSS':>8} {'Elapsed':>8} {'Timelimit':>9}")
for rule, (n, req, rss, el, lim) in sorted(rules.items()):
    print(f"  {rule:22} {n:4d} {req:7.0f}M {rss:7.0f}M {el:7.0f}s {lim / 60:8.0f}m")
over = [r for r, v in rules.items() if v[2] > v[1] or v[3] > v[4]]
if over:
    sys.exit(f"slurm-check: FAIL: jobs above their request: {', '.join(over)}")
if set(states) != {"COMPLETED"} or not jobs:
    sys.exit("slurm-check: FAIL: not every job COMPLETED")
PY

step "6. compare results/report/metrics.csv"
"$VENV/bin/python" - "$LOCAL_METRICS" "$WORK/slurm/results/report/metrics.csv" <<'EOF'
import sys
import pandas as pd

local, slurm = (pd.read_csv(p, keep_default_na=False, dtype=str) for p in sys.argv[1:3])
timing = [c for c in local.columns if c.endswith("_s") or c in ("s", "seconds", "time", "runtime")]
print(f"local: {sys.argv[1]} ({len(local)} rows)\nslurm: {sys.argv[2]} ({len(slurm)} rows)")
print("timing columns left out:", ", ".join(timing) or "none")
if list(local.columns) != list(slurm.columns):
    sys.exit(f"slurm-check: FAIL: columns differ: {list(local.columns)} vs {list(slurm.columns)}")
cols = [c for c in local.columns if c not in timing]
a, b = local[cols].reset_index(drop=True), slurm[cols].reset_index(drop=True)
if a.shape != b.shape:
    sys.exit(f"slurm-check: FAIL: {a.shape[0]} rows locally, {b.shape[0]} on SLURM")
diff = a.ne(b)
if diff.any().any():
    rows = diff.any(axis=1)
    print(pd.concat({"local": a[rows], "slurm": b[rows]}, axis=1).head(20).to_string())
    sys.exit(f"slurm-check: FAIL: {int(diff.to_numpy().sum())} cells differ in {int(rows.sum())} rows")
print(f"identical: {a.shape[0]} rows x {len(cols)} columns, compared as text")
EOF

step "slurm-check: PASS"
echo "work folder: $WORK"
