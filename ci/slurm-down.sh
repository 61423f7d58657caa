#!/usr/bin/env bash
# Stop the one-node Slurm cluster ci/slurm-up.sh started: exactly the daemons
# whose PID files are in the state dir (slurmd, slurmctld, then munged if up
# started it), and put back the /etc/slurm/slurm.conf it replaced. When the
# cluster is not up this is a no-op. Logs stay in the state dir.
#
# Environment: LINECAL_SLURM_DIR (default /tmp/linecal-slurm), as for up.
set -euo pipefail

STATE=${LINECAL_SLURM_DIR:-/tmp/linecal-slurm}
ETC_CONF=/etc/slurm/slurm.conf
BACKUP=/etc/slurm/slurm.conf.linecal-backup

say() { echo "slurm-down: $*" >&2; }

# stop FILE NAME: stop the process in pid FILE if it is the program NAME.
stop() {
    local file=$1 name=$2 pid
    [[ -s $file ]] || return 0
    pid=$(<"$file")
    if [[ $pid =~ ^[0-9]+$ && $(cat "/proc/$pid/comm" 2>/dev/null) == "$name" ]]; then
        say "stopping $name (PID $pid)"
        kill -TERM "$pid" 2>/dev/null || true
        for _ in $(seq 150); do
            [[ -e /proc/$pid ]] || break
            sleep 0.2
        done
        if [[ -e /proc/$pid ]]; then
            say "$name (PID $pid) still running after 30 s: SIGKILL"
            kill -KILL "$pid" 2>/dev/null || true
            for _ in $(seq 50); do
                [[ -e /proc/$pid ]] || break
                sleep 0.1
            done
        fi
    fi
    rm -f "$file"
}

if [[ ! -d $STATE ]]; then
    say "not up (no state dir $STATE); nothing to do"
    exit 0
fi
if [[ $(id -u) -ne 0 ]]; then
    say "must run as root"
    exit 3
fi

stop "$STATE/slurmd.pid" slurmd
stop "$STATE/slurmctld.pid" slurmctld
stop "$STATE/munge/munged.pid" munged

if [[ -L $ETC_CONF && $(readlink "$ETC_CONF") == "$STATE/slurm.conf" ]]; then
    rm -f "$ETC_CONF"
    if [[ -e $BACKUP || -L $BACKUP ]]; then
        mv "$BACKUP" "$ETC_CONF"
        say "restored the original $ETC_CONF"
    fi
fi
if [[ -f $STATE/up ]]; then
    rm -f "$STATE/up"
    say "down (logs kept in $STATE)"
else
    say "not up; nothing to do"
fi
