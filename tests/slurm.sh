#!/bin/sh
# tests/slurm.sh - the Slurm path of tools/mpirun.sh on a real workload
# manager: a one-node Slurm started here (as root), torn down at the end.
#
# First, with no cluster: tools/mpirun.sh's PoCL threads per rank come from
# the ranks per node (a hostfile's slots, Slurm's tasks per node or node
# count), not from the total rank count (BRICKWALL_LAUNCH_DRY=1, a fake
# nproc of 16 cores).  Then, as root with slurm-wlm and munge installed
# (`make test` installs them; otherwise exit 77 with the reason): munged on
# a socket and key of its own, slurmctld and slurmd with a slurm.conf in a
# scratch folder (NodeName=localhost from `slurmd -C`, ports from the pid),
# and once `sinfo` shows the node idle:
#   - inside `salloc -n 2` tools/mpirun.sh launches `srun --mpi=pmix`
#     (Open MPI dies in MPI_Init_thread under srun without it), PoCL
#     threads = the allocation's cores / ranks per node, -c 2 gives 2;
#   - a 2-rank render under salloc (srun), under salloc with
#     BRICKWALL_LAUNCHER=mpirun (mpirun inside the allocation) and under
#     `sbatch --wait`: tiles byte-identical to a 1-rank run;
#   - a rank killed with SIGKILL under srun: every rank gone within 10 s,
#     srun names the task, tiles whole, stats rows whole (tests/lib/faults.sh).
# Every daemon started is stopped on exit (trap).  Prints PASS/FAIL lines
# and "slurm: N passed, N failed".
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_slurm_XXXXXX) || { echo "FAIL setup: mktemp"; exit 1; }
SLURM_CONF=$T/slurm.conf
daemons=""   # "NAME:PID" of every daemon this script started
# our_pids COMM: the pids of processes named COMM started under this
# script's SLURM_CONF (slurmstepd inherits slurmd's environment).
our_pids() {
  for op_e in /proc/[0-9]*/environ; do
    op_p=${op_e#/proc/}
    op_p=${op_p%/environ}
    [ "$( { cat "/proc/$op_p/comm"; } 2> /dev/null)" = "$1" ] || continue
    { tr '\0' '\n' < "$op_e"; } 2> /dev/null | grep -qx "SLURM_CONF=$SLURM_CONF" && echo "$op_p"
  done
}
# running PID...: those of PID... still running (zombies are not).
running() {
  for rn_p in "$@"; do
    rn_s=$( { cut -d ' ' -f 3 "/proc/$rn_p/stat"; } 2> /dev/null)
    [ -n "$rn_s" ] && [ "$rn_s" != Z ] && printf '%s ' "$rn_p"
  done
}
# stop PID...: SIGTERM, up to 10 s to go, then SIGKILL.
stop() {
  [ $# -gt 0 ] || return 0
  kill "$@" 2> /dev/null
  st_i=0
  while [ $st_i -lt 50 ] && [ -n "$(running "$@")" ]; do
    sleep 0.2
    st_i=$((st_i + 1))
  done
  st_left=$(running "$@")
  [ -n "$st_left" ] && kill -KILL $st_left 2> /dev/null
  return 0
}
# started NAME: records the pid NAME wrote to $T/NAME.pid (up to 5 s).
started() {
  sd_i=0
  while [ ! -s "$T/$1.pid" ] && [ $sd_i -lt 25 ]; do sleep 0.2; sd_i=$((sd_i + 1)); done
  [ -s "$T/$1.pid" ] && daemons="$daemons $1:$(cat "$T/$1.pid")"
}
# stop_daemons: this cluster's jobs cancelled, their steps, slurmd and
# slurmctld stopped, munged last (the others need it to shut down).
stop_daemons() {
  [ -n "$daemons" ] || return 0
  scancel --user=root > /dev/null 2>&1
  i=0
  while [ $i -lt 25 ] && [ -n "$(squeue -h 2> /dev/null)" ]; do sleep 0.2; i=$((i + 1)); done
  for d in slurmd slurmctld munged; do
    for dp in $daemons; do
      [ "${dp%%:*}" = "$d" ] && stop "${dp#*:}"
    done
    [ $d = slurmd ] && stop $(our_pids slurmstepd)
  done
  daemons=""
}
trap 'stop_daemons; rm -rf "$T"' EXIT
trap 'exit 130' INT TERM
. tests/lib/report.sh
REND=$BUILD/brickwall-render
. tests/lib/faults.sh
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}

# ---- PoCL threads per node, no cluster needed --------------------------------------

mkdir -p "$T/bin"
printf '#!/bin/sh\necho 16\n' > "$T/bin/nproc"
chmod +x "$T/bin/nproc"
printf 'nodeA slots=4\nnodeB slots=4   # comment\n\n' > "$T/hosts"
# threads WANT NP [VAR=VALUE...]: the POCL_MAX_PTHREAD_COUNT tools/mpirun.sh
# picks for NP ranks on 16-core nodes, outside any allocation.
threads() {
  th_want=$1 th_np=$2
  shift 2
  th_got=$(env -u HOSTFILE -u SLURM_JOB_ID -u SLURM_CPUS_PER_TASK -u SLURM_NTASKS_PER_NODE \
    -u SLURM_JOB_NUM_NODES -u SLURM_NNODES -u SLURM_CPUS_ON_NODE -u POCL_MAX_PTHREAD_COUNT \
    PATH="$T/bin:$PATH" BRICKWALL_LAUNCH_DRY=1 BRICKWALL_LAUNCHER=mpirun "$@" \
    sh tools/mpirun.sh "$th_np" prog 2>&1 | sed -n 's/^POCL_MAX_PTHREAD_COUNT=\([0-9]*\) .*/\1/p')
  if [ "$th_got" = "$th_want" ]; then
    ok "threads: $th_np ranks $* -> $th_got"
  else
    bad "threads: $th_np ranks $*" "POCL_MAX_PTHREAD_COUNT '$th_got', want $th_want"
  fi
}
threads 16 1
threads 4 4
threads 4 8 HOSTFILE="$T/hosts"                  # 4 a node, not 16 / 8 = 2
threads 4 6 HOSTFILE="$T/hosts"                  # nodeA 4, nodeB 2
threads 16 1 HOSTFILE="$T/hosts"
threads 2 16 HOSTFILE="$T/hosts"                 # oversubscribed: 8 a node
threads 4 8 SLURM_JOB_ID=1 SLURM_JOB_NUM_NODES=2 SLURM_JOB_CPUS_PER_NODE='16(x2)'
threads 8 8 SLURM_JOB_ID=1 SLURM_NTASKS_PER_NODE=2 SLURM_JOB_CPUS_PER_NODE='16(x4)'
threads 3 8 SLURM_JOB_ID=1 SLURM_CPUS_PER_TASK=3 SLURM_JOB_NUM_NODES=1

# ---- a one-node Slurm ---------------------------------------------------------------

skip() {
  echo "slurm: $pass passed, $fail failed"
  [ $fail -eq 0 ] || exit 1
  echo "SKIP: $1"
  exit 77
}
[ "$(id -u)" = 0 ] || skip "not root: slurmctld and slurmd need root to start a test cluster"
if ! command -v slurmctld > /dev/null 2>&1 || ! command -v munged > /dev/null 2>&1; then
  PKGS="slurm-wlm munge" sh tools/install.sh > /dev/null 2>&1
  command -v slurmctld > /dev/null 2>&1 && command -v munged > /dev/null 2>&1 ||
    skip "slurm-wlm and munge are not installed and apt-get could not install them"
fi
export SLURM_CONF
chmod 755 "$T"

# munge: a key and a socket of our own
dd if=/dev/urandom of="$T/munge.key" bs=1024 count=1 2> /dev/null
chmod 600 "$T/munge.key"
if ! munged --force --socket="$T/munge.sock" --key-file="$T/munge.key" \
     --pid-file="$T/munged.pid" --log-file="$T/munged.log" --seed-file="$T/munged.seed"; then
  bad "munged" "did not start: $(tail -n 2 "$T/munged.log" | tr '\n' '|')"
  skip "munged does not start here"
fi
started munged

port=$((20000 + ($$ * 7) % 20000))
node=$(slurmd -C | head -n 1 | sed 's/^NodeName=[^ ]*//; s/ RealMemory=[0-9]*//')
mkdir -p "$T/state" "$T/spool"
cat > "$SLURM_CONF" << EOF
ClusterName=bwtest
SlurmctldHost=localhost
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$T/munge.sock
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
NodeName=localhost NodeAddr=127.0.0.1$node
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -f "$SLURM_CONF" && started slurmctld ||
  bad "slurmctld" "did not start: $(tail -n 3 "$T/slurmctld.log" | tr '\n' '|')"
slurmd -f "$SLURM_CONF" -N localhost && started slurmd ||
  bad "slurmd" "did not start: $(tail -n 3 "$T/slurmd.log" | tr '\n' '|')"
state=""
i=0
while [ $i -lt 100 ]; do
  state=$(sinfo -h -n localhost -o %t 2> /dev/null)
  [ "$state" = idle ] && break
  sleep 0.2
  i=$((i + 1))
done
if [ "$state" != idle ]; then
  bad "cluster" "node state '$state' after 20 s: $(tail -n 3 "$T/slurmctld.log" "$T/slurmd.log" | tr '\n' '|')"
  echo "slurm: $pass passed, $fail failed"
  exit 1
fi
ok "cluster up: node localhost idle after $i polls ($(sinfo -h -o '%c CPUs, partition %P'))"

# ---- the launcher under Slurm ------------------------------------------------------

line=$(timeout 60 salloc -Q -n 2 env BRICKWALL_LAUNCH_DRY=1 sh tools/mpirun.sh 2 prog 2>&1)
want="POCL_MAX_PTHREAD_COUNT=$(( $(sinfo -h -o %c) / 2 > 0 ? $(sinfo -h -o %c) / 2 : 1 )) srun -n 2 --mpi=pmix --kill-on-bad-exit=1 prog"
if srun --mpi=list 2>&1 | grep -q '^[[:space:]]*pmix[[:space:]]*$'; then
  [ "$line" = "$want" ] && ok "salloc -n 2: $line" || bad "salloc -n 2" "got '$line', want '$want'"
else
  echo "NOTE srun offers no pmix here: $(srun --mpi=list 2>&1 | tr '\n' ' ')"
fi
line=$(timeout 60 salloc -Q -n 1 -c 2 env BRICKWALL_LAUNCH_DRY=1 sh tools/mpirun.sh 1 prog 2>&1)
case "$line" in
  POCL_MAX_PTHREAD_COUNT=2\ *) ok "salloc -n 1 -c 2: $line" ;;
  *) bad "salloc -n 1 -c 2" "got '$line', want POCL_MAX_PTHREAD_COUNT=2" ;;
esac

# ---- renders --------------------------------------------------------------------

"$BUILD/brickwall-prep" --synthetic gradient:128 --brick 16 --shards 3 -o "$T/g" --quiet > /dev/null ||
  { bad "prep" "failed"; exit 1; }
R="$REND --store $T/g --wall 2x2 --camera orbit:elevation=20 --tf rainbow --frames 3 --quiet"
timeout 120 $R --out "$T/ref" > "$T/ref.log" 2>&1 || bad "1-rank reference" "$(tail -n 2 "$T/ref.log")"
nref=$(ls "$T/ref" 2> /dev/null | wc -l)
# same NAME DIR LOG RC: DIR holds exactly the reference's files, byte for byte.
same() {
  sm_diff=""
  for sm_f in "$T"/ref/*; do
    cmp -s "$sm_f" "$2/$(basename "$sm_f")" || sm_diff="$sm_diff $(basename "$sm_f")"
  done
  if [ "$4" -ne 0 ]; then
    bad "$1" "exit $4: $(tail -n 3 "$3" | tr '\n' '|')"
  elif [ "$nref" -ne 12 ] || [ -n "$sm_diff" ] || [ "$(ls "$2" | wc -l)" -ne "$nref" ]; then
    bad "$1" "not the 12 tiles of the 1-rank run: differ or missing:$sm_diff"
  else
    ok "$1: the 12 tiles equal the 1-rank run's byte for byte"
  fi
}
timeout 120 salloc -Q -n 2 sh tools/mpirun.sh 2 $R --out "$T/salloc" > "$T/salloc.log" 2>&1
same "salloc -n 2 tools/mpirun.sh 2 (srun)" "$T/salloc" "$T/salloc.log" $?
timeout 120 salloc -Q -n 2 env BRICKWALL_LAUNCHER=mpirun sh tools/mpirun.sh 2 $R \
  --out "$T/salloc_mpirun" > "$T/salloc_mpirun.log" 2>&1
same "salloc -n 2, mpirun inside the allocation" "$T/salloc_mpirun" "$T/salloc_mpirun.log" $?
cat > "$T/job.sh" << EOF
#!/bin/sh
sh tools/mpirun.sh 2 $R --out "$T/sbatch"
EOF
timeout 120 sbatch -Q --wait -n 2 -D "$PWD" -o "$T/sbatch.log" "$T/job.sh" > "$T/sbatch.out" 2>&1
same "sbatch --wait -n 2" "$T/sbatch" "$T/sbatch.log" $?

# ---- a rank killed under srun ----------------------------------------------------

K="$REND --store $T/g --wall 2x2 --camera orbit:elevation=20 --tf rainbow --frames 300 --quiet"
kill_rank "srun np=2 kill rank 1" 2 1 "$T/k" salloc -Q -n 2 sh tools/mpirun.sh 2 $K

stop_daemons
left=$(running $(our_pids slurmctld; our_pids slurmd; our_pids slurmstepd; our_pids munged))
[ -z "$left" ] && ok "every daemon stopped" || bad "every daemon stopped" "still running: $left"
report slurm
