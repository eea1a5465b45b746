#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for testing the Slurm engine
# for real. Needs root (Debian's slurm-wlm and munge, no systemd).
#   bash tools/slurm-local.sh start DIR   # install if needed, start, wait until the node is idle
#   bash tools/slurm-local.sh stop DIR    # stop the daemons by their pids
set -euo pipefail
cmd=${1:?start|stop}
dir=$(mkdir -p "${2:?state folder}" && cd "$2" && pwd)

start() {
  if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq slurm-wlm munge >/dev/null
  fi
  mkdir -p "$dir"/{spool,state,log} /run/munge /var/log/munge /var/lib/munge /etc/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge /etc/munge 2>/dev/null || true
  if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    chown munge:munge /etc/munge/munge.key 2>/dev/null || true
    chmod 400 /etc/munge/munge.key
  fi
  chmod 1777 "$dir"  # munged, running as munge, writes its pid file here
  runuser -u munge -- munged --pid-file="$dir/munged.pid" 2>/dev/null \
    || munged --force --pid-file="$dir/munged.pid"
  local host cpus mem
  host=$(hostname -s)
  cpus=$(nproc)
  mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
  cat > "$dir/slurm.conf" <<CONF
ClusterName=tca-test
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmdSpoolDir=$dir/spool
StateSaveLocation=$dir/state
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
  export SLURM_CONF="$dir/slurm.conf"
  slurmctld -c -f "$dir/slurm.conf"
  slurmd -f "$dir/slurm.conf"
  for _ in $(seq 60); do
    if sinfo -h -o '%t' 2>/dev/null | grep -q idle; then
      echo "slurm is up (SLURM_CONF=$dir/slurm.conf)"
      return 0
    fi
    sleep 1
  done
  echo "slurm did not come up; logs in $dir/log" >&2
  sinfo >&2 || true
  return 1
}

stop() {
  local pids=()
  for d in slurmd slurmctld munged; do
    if [ -s "$dir/$d.pid" ]; then
      pids+=("$(cat "$dir/$d.pid")")
      kill "${pids[-1]}" 2>/dev/null || true
    fi
  done
  # Wait until they are gone: slurmctld saves its state on the way out, and
  # the caller may remove the folder next.
  for pid in "${pids[@]}"; do
    for _ in $(seq 100); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
  done
}

"$cmd"
