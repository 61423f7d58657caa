#!/usr/bin/env bash
# Start a real one-node Slurm cluster on this machine (for CI and the
# integration test tests/test_slurm.py); ci/slurm-down.sh stops it again.
#
#   sudo ci/slurm-up.sh        # installs slurmctld slurmd slurm-client munge if missing
#   sinfo                      # one node, idle
#   ci/slurm-down.sh
#
# Needs root and, when the packages are missing, apt-get (Debian / Ubuntu).
# Without them it changes nothing and exits 3 (callers skip). No systemd is
# needed: munged, slurmctld and slurmd are started directly, their PID files,
# logs, spool and state live in the state dir, and ci/slurm-down.sh stops
# exactly those processes. Running it again while the cluster is up is a no-op.
#
# Environment:
#   LINECAL_SLURM_DIR   state dir (default /tmp/linecal-slurm)
#   LINECAL_SLURM_WAIT  seconds to wait for the node to become idle (default 60)
#
# /etc/slurm/slurm.conf becomes a symlink to the generated config (the
# executor's job step strips SLURM_CONF, so the default path must work); an
# existing file is moved to /etc/slurm/slurm.conf.linecal-backup and put back
# by ci/slurm-down.sh.
set -euo pipefail

STATE=${LINECAL_SLURM_DIR:-/tmp/linecal-slurm}
WAIT=${LINECAL_SLURM_WAIT:-60}
ETC_CONF=/etc/slurm/slurm.conf
BACKUP=/etc/slurm/slurm.conf.linecal-backup
PACKAGES=(slurmctld slurmd slurm-client munge)
export PATH="$PATH:/usr/sbin:/sbin"

say() { echo "slurm-up: $*" >&2; }
skip() { say "skipped: $*"; exit 3; }
die() { say "error: $*"; exit 1; }

# --- preconditions: root; packages present or installable ---------------------
[[ $(id -u) -eq 0 ]] || skip "must run as root (slurmd, munged and /etc/slurm need it); try: sudo $0"

have_all() {
    local b
    for b in slurmctld slurmd sinfo squeue sbatch munged munge unmunge; do
        command -v "$b" >/dev/null 2>&1 || return 1
    done
}

if ! have_all; then
    command -v apt-get >/dev/null 2>&1 ||
        skip "Slurm/munge are not installed and there is no apt-get to install them (need: ${PACKAGES[*]})"
    say "installing ${PACKAGES[*]} with apt-get"
    # Keep the packages' init scripts / units from starting daemons during the
    # install (they would run without our config and outside our PID files).
    made_policy=""
    if [[ ! -e /usr/sbin/policy-rc.d ]]; then
        printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
        chmod 755 /usr/sbin/policy-rc.d
        made_policy=yes
    fi
    install_pkgs() {
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
    }
    rc=0
    install_pkgs >"/tmp/linecal-slurm-apt.log" 2>&1 ||
        { apt-get update -q >>"/tmp/linecal-slurm-apt.log" 2>&1 && install_pkgs >>"/tmp/linecal-slurm-apt.log" 2>&1; } ||
        rc=$?
    [[ -n $made_policy ]] && rm -f /usr/sbin/policy-rc.d
    if [[ $rc -ne 0 ]]; then
        tail -n 30 /tmp/linecal-slurm-apt.log >&2
        die "apt-get install ${PACKAGES[*]} failed (log: /tmp/linecal-slurm-apt.log)"
    fi
    have_all || die "installed ${PACKAGES[*]} but some commands are still missing"
fi

# --- helpers ------------------------------------------------------------------
# pid_alive FILE NAME: the PID in FILE is running and is the program NAME.
pid_alive() {
    local pid
    [[ -s $1 ]] || return 1
    pid=$(<"$1")
    [[ $pid =~ ^[0-9]+$ ]] || return 1
    [[ $(cat "/proc/$pid/comm" 2>/dev/null) == "$2" ]]
}

node_idle() {
    local state
    state=$(sinfo --noheader --nodes="$NODE" --format=%t 2>/dev/null) || return 1
    [[ $state == idle ]]
}

NODE=$(hostname -s)

show_logs() {
    local f
    for f in "$STATE"/munge/munged.log "$STATE"/slurmctld.log "$STATE"/slurmd.log; do
        [[ -f $f ]] || continue
        echo "----- $f (last 40 lines) -----" >&2
        tail -n 40 "$f" >&2
    done
    sinfo >&2 || true
}

# --- already up? ----------------------------------------------------------------
if [[ -f $STATE/up ]] &&
    pid_alive "$STATE/slurmctld.pid" slurmctld && pid_alive "$STATE/slurmd.pid" slurmd &&
    [[ $(readlink "$ETC_CONF" 2>/dev/null) == "$STATE/slurm.conf" ]]; then
    if node_idle || [[ $(sinfo --noheader --nodes="$NODE" --format=%t 2>/dev/null) =~ ^(mix|alloc|comp) ]]; then
        say "already up (state dir $STATE); nothing to do"
        exit 0
    fi
fi

# Someone else's Slurm daemons would clash with ours (ports, node name).
for d in slurmctld slurmd; do
    for pid in $(pgrep -x "$d" || true); do
        if ! { [[ -s $STATE/$d.pid ]] && [[ $(<"$STATE/$d.pid") == "$pid" ]]; }; then
            die "a $d not started by this script is running (PID $pid); stop it first"
        fi
    done
done

mkdir -p "$STATE"/state "$STATE"/spool
chmod 755 "$STATE"

# --- munge ------------------------------------------------------------------------
KEY=/etc/munge/munge.key
if [[ ! -s $KEY ]]; then
    say "creating munge key $KEY"
    install -d -o munge -g munge -m 0700 /etc/munge
    if command -v mungekey >/dev/null 2>&1; then
        mungekey --create --keyfile="$KEY"
    else
        dd if=/dev/urandom of="$KEY" bs=1024 count=1 status=none
    fi
    chown munge:munge "$KEY"
    chmod 0400 "$KEY"
fi

install -d -o munge -g munge -m 0755 /run/munge
install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
install -d -o munge -g munge -m 0755 "$STATE/munge"

if pid_alive "$STATE/munge/munged.pid" munged; then
    say "munged already running (PID $(<"$STATE/munge/munged.pid"))"
elif munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    # A munged we did not start (e.g. the system's): use it, never stop it.
    say "using the munged already running on this machine"
else
    say "starting munged"
    runuser -u munge -- munged --pid-file="$STATE/munge/munged.pid" \
        --log-file="$STATE/munge/munged.log" ||
        { show_logs; die "munged did not start"; }
    for _ in $(seq 50); do
        munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break
        sleep 0.1
    done
    munge -n | unmunge >/dev/null || { show_logs; die "munge does not work"; }
fi

# --- slurm.conf ----------------------------------------------------------------------
# The node line comes from the hardware slurmd sees (CPUs, sockets, cores,
# RealMemory); the node name must be `hostname -s`.
node_line=$(slurmd -C | sed -n '/^NodeName=/p' | head -n 1)
[[ $node_line == "NodeName=$NODE "* ]] ||
    die "slurmd -C reports '$node_line', expected NodeName=$NODE"

cat >"$STATE/slurm.conf.new" <<CONF
# Generated by linecal ci/slurm-up.sh: a one-node test cluster. Do not edit.
ClusterName=linecal
SlurmctldHost=$NODE
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CryptoType=crypto/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
# No slurmdbd: no accounting, so sacct has nothing to say; the Snakemake
# profile uses squeue, which sees finished jobs for MinJobAge seconds.
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MinJobAge=300
ReturnToService=2
StateSaveLocation=$STATE/state
SlurmdSpoolDir=$STATE/spool
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# No mail on this test cluster (an unset MailProg only logs an error).
MailProg=/bin/true
$node_line State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
mv "$STATE/slurm.conf.new" "$STATE/slurm.conf"

mkdir -p /etc/slurm
if [[ -L $ETC_CONF && $(readlink "$ETC_CONF") == "$STATE/slurm.conf" ]]; then
    :
else
    if [[ -e $ETC_CONF || -L $ETC_CONF ]]; then
        [[ -e $BACKUP || -L $BACKUP ]] && die "$ETC_CONF exists and so does $BACKUP; sort them out by hand"
        say "moving the existing $ETC_CONF to $BACKUP (ci/slurm-down.sh restores it)"
        mv "$ETC_CONF" "$BACKUP"
    fi
    ln -s "$STATE/slurm.conf" "$ETC_CONF"
fi
touch "$STATE/up"

# --- daemons -------------------------------------------------------------------------
if ! pid_alive "$STATE/slurmctld.pid" slurmctld; then
    say "starting slurmctld"
    rm -f "$STATE/slurmctld.pid"
    slurmctld -c -f "$STATE/slurm.conf" || { show_logs; die "slurmctld did not start"; }
fi
if ! pid_alive "$STATE/slurmd.pid" slurmd; then
    say "starting slurmd"
    rm -f "$STATE/slurmd.pid"
    slurmd -f "$STATE/slurm.conf" || { show_logs; die "slurmd did not start"; }
fi

say "waiting up to ${WAIT}s for node $NODE to be idle"
deadline=$((SECONDS + WAIT))
until node_idle; do
    if ((SECONDS >= deadline)); then
        show_logs
        die "node $NODE not idle after ${WAIT}s (see the logs above; ci/slurm-down.sh cleans up)"
    fi
    sleep 1
done
say "up: $(sinfo --noheader --format='%P %D %t %c CPUs %m MB' | head -n 1) (state dir $STATE)"
