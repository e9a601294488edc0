#!/usr/bin/env bash
# A one-node SLURM cluster on this machine, for testing `himpc ... -m hydra/launcher=submitit_slurm`.
#
#   scripts/slurm_cluster.sh install   # apt-get install slurm-wlm munge (root, Debian) if missing
#   scripts/slurm_cluster.sh up        # munged + slurmctld + slurmd, waits until the node is idle
#   scripts/slurm_cluster.sh env       # prints `export SLURM_CONF=...` for sbatch/squeue/sacct
#   scripts/slurm_cluster.sh status    # sinfo of the cluster, the daemons' pids
#   scripts/slurm_cluster.sh down      # stops the daemons this script started (by pid file)
#
# Everything lives in $HIMPC_SLURM_DIR (default /tmp/himpc-slurm): slurm.conf, the munge key
# and socket, state, spool, logs and pid files; nothing under /etc is read or written, so a
# system SLURM or munge on the same machine is left alone (point clients at this cluster
# with SLURM_CONF, see `env`). One node (this host, all its CPUs), one partition
# ($HIMPC_SLURM_PARTITION, default `himpc`), no accounting (submitit then cannot ask sacct
# for job states; himpc shows that warning once). Must run as root (munged --force,
# slurmd runs the jobs as the submitting user). Ports: $HIMPC_SLURM_PORT (slurmctld,
# default 6817) and the next one (slurmd), on 127.0.0.1.
set -euo pipefail

DIR="${HIMPC_SLURM_DIR:-/tmp/himpc-slurm}"
PARTITION="${HIMPC_SLURM_PARTITION:-himpc}"
PORT="${HIMPC_SLURM_PORT:-6817}"
NODE="$(hostname -s)"
CPUS="$(nproc)"
CONF="$DIR/slurm.conf"
SOCKET="$DIR/munge/munge.socket.2"

die() { echo "slurm_cluster: $*" >&2; exit 1; }

need_root() { [ "$(id -u)" -eq 0 ] || die "must run as root (munged --force, slurmd)"; }

have_packages() { command -v slurmctld >/dev/null && command -v slurmd >/dev/null &&
                  command -v munged >/dev/null && command -v sbatch >/dev/null; }

cmd_install() {
    if have_packages; then echo "slurm_cluster: slurm-wlm and munge already installed"; return; fi
    need_root
    command -v apt-get >/dev/null || die "no apt-get: install slurm-wlm and munge by hand"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurm-wlm munge >/dev/null
    have_packages || die "slurm-wlm/munge installed but slurmctld, slurmd or munged is missing"
}

write_conf() {
    mkdir -p "$DIR/munge" "$DIR/state" "$DIR/spool" "$DIR/log"
    chmod 0700 "$DIR/munge"
    if [ ! -s "$DIR/munge/munge.key" ]; then
        dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none
        chmod 0400 "$DIR/munge/munge.key"
    fi
    cat > "$CONF" <<EOF
# Written by scripts/slurm_cluster.sh: one node, one partition, no accounting.
ClusterName=himpc
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCKET
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=$PARTITION Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
}

# pid of a daemon we started, if its pid file names a live process of that program
live_pid() {
    local file="$DIR/$1.pid" program="$2" pid
    [ -s "$file" ] || return 1
    pid="$(cat "$file")"
    [ -r "/proc/$pid/comm" ] && [ "$(cat "/proc/$pid/comm")" = "$program" ] || return 1
    echo "$pid"
}

cmd_up() {
    need_root
    have_packages || die "slurm-wlm/munge not installed (scripts/slurm_cluster.sh install)"
    write_conf
    export SLURM_CONF="$CONF"
    if ! live_pid munged munged >/dev/null; then
        munged --force --socket="$SOCKET" --key-file="$DIR/munge/munge.key" \
            --pid-file="$DIR/munged.pid" --log-file="$DIR/log/munged.log" \
            --seed-file="$DIR/munge/munged.seed"
    fi
    live_pid slurmctld slurmctld >/dev/null || slurmctld -f "$CONF"
    live_pid slurmd slurmd >/dev/null || slurmd -f "$CONF" -N "$NODE"
    local state=""
    for _ in $(seq 60); do
        state="$(sinfo -h -N -o %T 2>/dev/null | head -1 || true)"
        [ "$state" = "idle" ] && break
        sleep 1
    done
    [ "$state" = "idle" ] || die "node not idle after 60 s (state '$state'); logs in $DIR/log"
    srun -p "$PARTITION" -N1 -n1 true || die "srun failed; logs in $DIR/log"
    echo "slurm_cluster: up: partition $PARTITION, node $NODE ($CPUS CPUs); export SLURM_CONF=$CONF"
}

cmd_down() {
    local name program pid stopped=0
    for name in slurmd slurmctld munged; do
        program="$name"
        if pid="$(live_pid "$name" "$program")"; then
            kill "$pid"
            for _ in $(seq 30); do [ -d "/proc/$pid" ] || break; sleep 0.5; done
            [ -d "/proc/$pid" ] && kill -9 "$pid"
            stopped=$((stopped + 1))
        fi
        rm -f "$DIR/$name.pid"
    done
    echo "slurm_cluster: down ($stopped daemons stopped)"
}

cmd_status() {
    local name pid
    for name in munged slurmctld slurmd; do
        if pid="$(live_pid "$name" "$name")"; then echo "$name: pid $pid"; else echo "$name: not running"; fi
    done
    [ -f "$CONF" ] && SLURM_CONF="$CONF" sinfo 2>/dev/null || true
}

case "${1:-}" in
    install) cmd_install ;;
    up) cmd_up ;;
    down) cmd_down ;;
    status) cmd_status ;;
    env) echo "export SLURM_CONF=$CONF" ;;
    *) echo "usage: $0 install|up|down|status|env" >&2; exit 2 ;;
esac
