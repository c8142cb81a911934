#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, from Debian's packages (slurm-wlm, munge), for the
# end-to-end array check (deploy/slurm/test-array.sh). Runs as root; needs no systemd and no
# cgroups (proctrack/linuxproc, task/none, no accounting), so it starts in a plain container.
#
#   deploy/slurm/local-cluster.sh [start]   install if missing, start munged, slurmctld, slurmd;
#                                           wait until the node is idle (idempotent)
#   deploy/slurm/local-cluster.sh stop      stop the daemons this script started
#   deploy/slurm/local-cluster.sh env       print `export SLURM_CONF=...` for the client commands
#
# Env: SLURM_STATE (the state folder: slurm.conf, spool, logs, pid files; default
# /tmp/grasp-slurm), SLURM_START_TIMEOUT (seconds to wait for the idle node, default 120).
# The configuration lives in $SLURM_STATE, not /etc/slurm: the client commands (sinfo, sbatch,
# squeue, scontrol) find it through SLURM_CONF, which `env` prints. munged runs with Debian's
# key and socket (/etc/munge/munge.key, /run/munge), the defaults Slurm's auth/munge expects.
set -euo pipefail
state=${SLURM_STATE:-/tmp/grasp-slurm}
timeout=${SLURM_START_TIMEOUT:-120}
conf=$state/slurm.conf
export SLURM_CONF=$conf

log() { echo "local-cluster: $*" >&2; }
die() { log "$*"; exit 1; }

# True if the pid file names a live process whose command is $2.
running() {
  local pid
  [[ -s $1 ]] || return 1
  pid=$(cat "$1")
  [[ -d /proc/$pid ]] && [[ "$(cat "/proc/$pid/comm" 2>/dev/null)" == "$2" ]]
}

install() {
  if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null \
    && command -v sbatch >/dev/null; then
    return
  fi
  [[ $(id -u) == 0 ]] || die "installing slurm-wlm needs root"
  log "installing slurm-wlm and munge (apt-get)"
  # No daemon may start during the install: there is no slurm.conf in /etc, and no init system.
  local policy=/usr/sbin/policy-rc.d made_policy=0
  if [[ ! -e $policy ]]; then
    printf '#!/bin/sh\nexit 101\n' >"$policy" && chmod +x "$policy" && made_policy=1
  fi
  local rc=0
  { DEBIAN_FRONTEND=noninteractive apt-get update -qq \
      && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurm-wlm munge >/dev/null; } || rc=$?
  [[ $made_policy == 1 ]] && rm -f "$policy"
  [[ $rc == 0 ]] || die "apt-get install slurm-wlm munge failed ($rc)"
}

write_conf() {
  mkdir -p "$state/ctld" "$state/spool" "$state/log"
  # The node as slurmd sees this machine (CPUs, sockets, cores, threads, RealMemory), so that
  # slurmctld does not drain it for a configuration that differs from the hardware.
  local hw
  hw=$(slurmd -C | head -1 | sed 's/^NodeName=[^ ]* //')
  [[ $hw == *CPUs=* ]] || die "slurmd -C printed no node line"
  local next=$conf.new
  cat >"$next" <<EOF
# Written by deploy/slurm/local-cluster.sh: a one-node cluster on localhost.
ClusterName=grasp-local
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
SlurmctldPort=6817
SlurmdPort=6818
StateSaveLocation=$state/ctld
SlurmdSpoolDir=$state/spool
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd.pid
SlurmctldLogFile=$state/log/slurmctld.log
SlurmdLogFile=$state/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# No cgroups, no systemd: processes tracked by their parent pids, no task containment.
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
# A job whose dependency can never be met (afterok on a failed array) is cancelled, not left
# pending; finished jobs stay visible to scontrol for 10 minutes.
DependencyParameters=kill_invalid_depend
MinJobAge=600
ReturnToService=2
SlurmdParameters=config_overrides
SlurmdTimeout=300
InactiveLimit=0
KillWait=10
NodeName=localhost NodeAddr=127.0.0.1 $hw State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
  if [[ -f $conf ]] && cmp -s "$next" "$conf"; then
    rm -f "$next"
    return 1 # unchanged
  fi
  mv "$next" "$conf"
  return 0
}

start_munge() {
  if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
    return
  fi
  [[ -s /etc/munge/munge.key ]] || {
    log "creating /etc/munge/munge.key"
    if command -v mungekey >/dev/null; then mungekey --create --force; else
      dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 2>/dev/null; fi
    chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
  }
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge
  log "starting munged"
  runuser -u munge -- /usr/sbin/munged
  touch "$state/munged.ours" # `stop` stops only a munged this script started
  for _ in $(seq 50); do
    munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1 && return
    sleep 0.1
  done
  die "munged did not answer (see /var/log/munge/munged.log)"
}

node_state() { sinfo -h -N -n localhost -o '%T' 2>/dev/null | head -1; }

start() {
  local t0=$SECONDS
  install
  log "installed: $((SECONDS - t0)) s"
  t0=$SECONDS
  local changed=0
  write_conf && changed=1
  start_munge
  if [[ $changed == 1 ]]; then
    # A new configuration: restart whatever runs with the old one.
    if running "$state/slurmctld.pid" slurmctld || running "$state/slurmd.pid" slurmd; then
      log "slurm.conf changed: restarting the daemons"
      stop_slurm
    fi
  fi
  if ! running "$state/slurmctld.pid" slurmctld; then
    log "starting slurmctld"
    slurmctld -f "$conf" || die "slurmctld failed to start: $(tail -5 "$state/log/slurmctld.log" 2>/dev/null)"
  fi
  if ! running "$state/slurmd.pid" slurmd; then
    log "starting slurmd"
    slurmd -f "$conf" || die "slurmd failed to start: $(tail -5 "$state/log/slurmd.log" 2>/dev/null)"
  fi
  local s=""
  for _ in $(seq $((timeout * 2))); do
    s=$(node_state)
    case $s in
      idle | mixed | allocated) break ;;
      down* | drain* | fail*)
        # A node left down by an earlier run of the daemons: return it to service.
        scontrol update NodeName=localhost State=RESUME 2>/dev/null || true ;;
    esac
    running "$state/slurmd.pid" slurmd || die "slurmd exited: $(tail -5 "$state/log/slurmd.log" 2>/dev/null)"
    running "$state/slurmctld.pid" slurmctld || die "slurmctld exited: $(tail -5 "$state/log/slurmctld.log" 2>/dev/null)"
    sleep 0.5
  done
  case $s in
    idle | mixed | allocated) ;;
    *) die "the node is '$s' after ${timeout}s (logs: $state/log/)" ;;
  esac
  log "up in $((SECONDS - t0)) s: node localhost $s ($(nproc) CPUs); export SLURM_CONF=$conf"
}

# Stops a daemon by its pid file and waits for it to exit.
stop_one() {
  local pidfile=$1 name=$2 pid
  running "$pidfile" "$name" || { rm -f "$pidfile"; return 0; }
  pid=$(cat "$pidfile")
  kill "$pid"
  for _ in $(seq 100); do
    [[ -d /proc/$pid ]] || { rm -f "$pidfile"; return 0; }
    sleep 0.1
  done
  log "$name ($pid) did not stop in 10s: SIGKILL"
  kill -9 "$pid" 2>/dev/null || true
  rm -f "$pidfile"
}

stop_slurm() {
  stop_one "$state/slurmd.pid" slurmd
  stop_one "$state/slurmctld.pid" slurmctld
}

stop() {
  stop_slurm
  # munged: stopped only if this script started it (a munged that was running before is kept).
  local pid
  pid=$(cat /run/munge/munged.pid 2>/dev/null || true)
  if [[ -f $state/munged.ours && -n $pid && -d /proc/$pid && "$(cat "/proc/$pid/comm" 2>/dev/null)" == munged ]]; then
    kill "$pid"
    for _ in $(seq 50); do [[ -d /proc/$pid ]] || break; sleep 0.1; done
  fi
  rm -f "$state/munged.ours"
  log "stopped"
}

case ${1:-start} in
  start) start ;;
  stop) stop ;;
  env) echo "export SLURM_CONF=$conf" ;;
  *) echo "usage: $0 [start|stop|env]" >&2; exit 2 ;;
esac
