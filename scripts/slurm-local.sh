#!/usr/bin/env bash
# A real single-node SLURM cluster on this machine, for the cluster tests (tests/test_slurm.py) and trials
# of profiles/slurm: `scripts/slurm-local.sh start` installs slurm-wlm and munge from the distribution's
# packages if they are missing, writes /etc/slurm/slurm.conf for this one node and starts munged, slurmctld
# and slurmd; `scripts/slurm-local.sh stop` stops them again. Needs root and apt-get (Debian, no systemd).
# Memory limits are enforced through cgroups (v1 or v2) so a job over its mem_mb ends OUT_OF_MEMORY;
# every finished job's record (id, name, state, ...) is appended to /var/log/slurm/jobcomp.txt.
# Exit status 3: SLURM cannot be started here (the reason on stderr).
set -euo pipefail
MARK="# written by bonepipe scripts/slurm-local.sh"
CONF=/etc/slurm/slurm.conf
JOBCOMP=/var/log/slurm/jobcomp.txt

cannot() { echo "slurm-local: cannot start SLURM here: $*" >&2; exit 3; }

stop_pid() {  # stop_pid PIDFILE: the daemon whose pid it holds, waiting until it has gone
  local f="$1" pid
  [ -f "$f" ] || return 0
  pid="$(cat "$f")"
  if kill "$pid" 2>/dev/null; then
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
  fi
  rm -f "$f"
}

stop() {
  stop_pid /run/slurm/slurmd.pid
  stop_pid /run/slurm/slurmctld.pid
  stop_pid /run/munge/munged.pid
}

start() {
  [ "$(id -u)" = 0 ] || cannot "not root"
  if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    command -v apt-get >/dev/null || cannot "no slurmctld/munged and no apt-get to install them"
    echo "slurm-local: installing slurm-wlm and munge" >&2
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge; } >/dev/null \
      || cannot "apt-get install slurm-wlm munge failed"
  fi
  if [ -f "$CONF" ] && ! grep -qF "$MARK" "$CONF"; then
    cannot "$CONF exists and was not written by this script (a real cluster's? leaving it alone)"
  fi
  local node cpus mem cgroup_plugin
  node="$(hostname -s)"
  cpus="$(nproc)"
  mem=$(( $(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo) - 1024 ))
  if [ -f /sys/fs/cgroup/cgroup.controllers ] && grep -qw memory /sys/fs/cgroup/cgroup.controllers; then
    cgroup_plugin=cgroup/v2
  elif [ -d /sys/fs/cgroup/memory ]; then
    cgroup_plugin=cgroup/v1
  else
    cannot "no cgroup memory controller (memory limits could not be enforced)"
  fi
  install -d -o munge -g munge -m 755 /run/munge
  install -d -o munge -g munge -m 700 /var/log/munge /var/lib/munge /etc/munge
  [ -f /etc/munge/munge.key ] || { dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null;
    chown munge:munge /etc/munge/munge.key; chmod 400 /etc/munge/munge.key; }
  install -d -o slurm -g slurm /run/slurm /var/lib/slurm /var/lib/slurm/slurmctld /var/lib/slurm/slurmd /var/log/slurm
  install -d /etc/slurm
  cat > "$CONF" <<EOF
$MARK
ClusterName=localcluster
SlurmctldHost=localhost
SlurmUser=slurm
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=/var/lib/slurm/slurmctld
SlurmdSpoolDir=/var/lib/slurm/slurmd
SlurmctldPidFile=/run/slurm/slurmctld.pid
SlurmdPidFile=/run/slurm/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/cgroup
TaskPlugin=task/cgroup
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$JOBCOMP
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
EnforcePartLimits=ALL
MinJobAge=300
MpiDefault=none
SwitchType=switch/none
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
  cat > /etc/slurm/cgroup.conf <<EOF
$MARK
CgroupPlugin=$cgroup_plugin
ConstrainCores=no
ConstrainRAMSpace=yes
ConstrainSwapSpace=yes
AllowedSwapSpace=0
EOF
  stop  # a previous start's daemons, if any
  su -s /bin/sh munge -c "/usr/sbin/munged --pid-file=/run/munge/munged.pid" || cannot "munged did not start"
  /usr/sbin/slurmctld || cannot "slurmctld did not start (see /var/log/slurm/slurmctld.log)"
  /usr/sbin/slurmd || cannot "slurmd did not start (see /var/log/slurm/slurmd.log)"
  for _ in $(seq 60); do
    case "$(sinfo -h -n "$node" -o %t 2>/dev/null)" in
      idle*) echo "slurm-local: node $node up ($cpus CPUs, $mem MB, $cgroup_plugin); job records in $JOBCOMP" >&2
             return 0 ;;
    esac
    sleep 0.5
  done
  cannot "node $node did not come up: $(sinfo -h -o '%t %E' 2>&1 | head -1)"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
