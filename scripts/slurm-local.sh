#!/usr/bin/env bash
# A real one-node Slurm on this machine, for the tests marked `slurm` (tests/sweep/test_slurm.py):
#
#   scripts/slurm-local.sh up     # install Debian's packages if missing, start everything, wait for the node
#   scripts/slurm-local.sh down   # stop everything `up` started
#
# munged, MariaDB (for slurmdbd: `sacct`, which submitit polls for job states, needs accounting),
# slurmdbd, slurmctld and slurmd, with a partition `debug` of this machine's cores. Everything lives
# in $SLURM_LOCAL_DIR (default /tmp/densepolicy-slurm); clients find the cluster through
# SLURM_CONF=$SLURM_LOCAL_DIR/slurm.conf. Run as root (as CI does): the daemons and the jobs run as root.
set -euo pipefail

DIR=${SLURM_LOCAL_DIR:-/tmp/densepolicy-slurm}
PACKAGES=(slurm-wlm slurmdbd munge mariadb-server)
export SLURM_CONF=$DIR/slurm.conf

log() { echo "slurm-local: $*" >&2; }
fail() { log "$*"; for f in "$DIR"/*.log; do [ -f "$f" ] && { log "--- $f"; tail -n 20 "$f" >&2; }; done; exit 1; }

install() {
    local missing=0
    for command in slurmctld slurmd slurmdbd munged mariadbd sacct; do
        command -v "$command" >/dev/null || missing=1
    done
    [ "$missing" = 0 ] && return
    log "installing ${PACKAGES[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q "${PACKAGES[@]}" >/dev/null || { apt-get update -q >/dev/null && apt-get install -y -q "${PACKAGES[@]}" >/dev/null; }
}

write_configs() {
    local cpus memory node
    cpus=$(nproc)
    memory=$(($(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024))
    node=$(hostname -s)
    cat >"$DIR/slurm.conf" <<EOF
ClusterName=densepolicy
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/slurmctld.log
SlurmdLogFile=$DIR/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
MpiDefault=none
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=127.0.0.1
JobAcctGatherType=jobacct_gather/none
# Finished jobs stay visible to scontrol for a while, and the scheduler looks often: short tests.
MinJobAge=300
SchedulerParameters=sched_interval=2
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
    cat >"$DIR/slurmdbd.conf" <<EOF
AuthType=auth/munge
DbdHost=$node
DbdAddr=127.0.0.1
SlurmUser=root
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=slurm
StoragePass=slurm
StorageLoc=slurm_acct_db
PidFile=$DIR/slurmdbd.pid
LogFile=$DIR/slurmdbd.log
EOF
    chmod 600 "$DIR/slurmdbd.conf"
}

wait_for() {  # wait_for SECONDS DESCRIPTION COMMAND...
    local seconds=$1 what=$2
    shift 2
    for _ in $(seq "$seconds"); do
        "$@" >/dev/null 2>&1 && return 0
        sleep 1
    done
    fail "$what did not come up in $seconds s"
}

node_idle() { [ "$(sinfo -h -o %T 2>/dev/null | head -n 1)" = idle ]; }

up() {
    [ "$(id -u)" = 0 ] || fail "run as root (the daemons and the test jobs run as root)"
    install
    if [ -f "$DIR/slurmctld.pid" ] && node_idle; then
        log "already up ($SLURM_CONF)"
        return
    fi
    mkdir -p "$DIR/state" "$DIR/spool" /run/munge /run/mysqld
    write_configs
    [ -f /etc/munge/munge.key ] || mungekey --create >/dev/null
    chown munge:munge /run/munge /etc/munge/munge.key
    # munged runs as munge, so its pid file lives in its own /run/munge; a munged already running is used.
    pgrep -x munged >/dev/null || runuser -u munge -- /usr/sbin/munged --pid-file=/run/munge/slurm-local.pid \
        || fail "munged did not start"
    if [ ! -d "$DIR/mysql" ]; then
        mariadb-install-db --user=root --datadir="$DIR/mysql" --auth-root-authentication-method=socket >/dev/null 2>&1 \
            || fail "mariadb-install-db failed"
    fi
    (mariadbd --user=root --datadir="$DIR/mysql" --socket=/run/mysqld/mysqld.sock --skip-networking \
        --pid-file="$DIR/mariadb.pid" --log-error="$DIR/mariadb.log" >>"$DIR/mariadb.log" 2>&1 &)
    wait_for 60 "MariaDB" mariadb -S /run/mysqld/mysqld.sock -e "SELECT 1"
    mariadb -S /run/mysqld/mysqld.sock -e "CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY 'slurm';
        GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost';"
    slurmdbd || fail "slurmdbd did not start"
    wait_for 60 "slurmdbd" sacctmgr -n list cluster
    sacctmgr -i -Q add cluster densepolicy >/dev/null 2>&1 || true
    slurmctld || fail "slurmctld did not start"
    slurmd || fail "slurmd did not start"
    wait_for 90 "the node (sinfo: idle)" node_idle
    log "up: partition debug, $(nproc) CPUs on $(hostname -s); export SLURM_CONF=$SLURM_CONF"
}

stop_pid() {  # stop_pid NAME PIDFILE
    local pid
    [ -f "$2" ] || return 0
    pid=$(cat "$2")
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 30); do kill -0 "$pid" 2>/dev/null || break; sleep 1; done
    kill -9 "$pid" 2>/dev/null || true
    rm -f "$2"
}

down() {
    scancel --user=root 2>/dev/null || true
    stop_pid slurmd "$DIR/slurmd.pid"
    stop_pid slurmctld "$DIR/slurmctld.pid"
    stop_pid slurmdbd "$DIR/slurmdbd.pid"
    stop_pid mariadbd "$DIR/mariadb.pid"
    stop_pid munged /run/munge/slurm-local.pid
    log "down"
}

case "${1:-}" in
    up) mkdir -p "$DIR"; up ;;
    down) down ;;
    *) echo "usage: $0 up|down" >&2; exit 2 ;;
esac
