#!/bin/sh
# tools/mpirun.sh NP PROGRAM ARGS... - launches PROGRAM on NP ranks with the
# Open MPI settings each transport needs.
#
#   BRICKWALL_TRANSPORT=shm (default)  one node: shared-memory BTL; the
#                                      default one-sided component works
#   BRICKWALL_TRANSPORT=tcp            Ethernet cluster: TCP only.  The default
#                                      one-sided component refuses windows over
#                                      TCP (MPI_ERR_WIN), so osc pt2pt is used,
#                                      and brickwall's progress thread keeps
#                                      Gets moving while ranks render.
#   HOSTFILE=hosts                     Open MPI hostfile ("node slots=4" lines)
#   BRICKWALL_LAUNCHER=srun            Slurm: srun -n NP (the default inside an
#                                      allocation; BRICKWALL_LAUNCHER=mpirun
#                                      keeps mpirun there)
#   BRICKWALL_SRUN_MPI=NAME            srun's --mpi plugin (default: pmix when
#                                      `srun --mpi=list` offers it, else pmi2
#                                      when offered and Open MPI has its s2
#                                      component, else mpirun runs inside the
#                                      allocation)
#   BRICKWALL_LAUNCH_DRY=1             print "POCL_MAX_PTHREAD_COUNT=N" and the
#                                      launch command on stdout, run nothing
# deps: optional srun ompi_info -- Slurm's and Open MPI's, srun only on a Slurm cluster
#
# Open MPI 4 needs the PMI the ranks were launched with: under `srun` without
# --mpi=pmix, MPI_Init_thread dies ("OMPI was not built with SLURM's PMI
# support").  srun gets --kill-on-bad-exit=1, so a rank that dies (killed,
# crashed, non-zero exit) takes the whole step down instead of leaving the
# others waiting on it; mpirun does that by itself.
#
# As root Open MPI needs --allow-run-as-root; with more ranks than cores,
# --oversubscribe.  PoCL's threads per rank are capped so that the ranks on a
# node do not oversubscribe its cores (POCL_MAX_PTHREAD_COUNT = cores / ranks
# per node; the ranks per node come from the hostfile's slots, from Slurm's
# SLURM_NTASKS_PER_NODE or the allocation's node count, or are NP on one
# node; SLURM_CPUS_PER_TASK, where set, is the answer itself).
np=$1; shift
case "$np" in
  ''|*[!0-9]*|0) echo "tools/mpirun.sh: NP '$np' is not a positive rank count" >&2; exit 2 ;;
esac
cores=$(nproc 2>/dev/null || echo 1)
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}

# slurm_cores: the cores Slurm gives this job on a node.
slurm_cores() {
  if [ -n "${SLURM_CPUS_ON_NODE:-}" ]; then
    echo "$SLURM_CPUS_ON_NODE"
  elif [ -n "${SLURM_JOB_CPUS_PER_NODE:-}" ]; then
    # "4(x3),2": the first node's count
    echo "${SLURM_JOB_CPUS_PER_NODE%%[!0-9]*}"
  else
    echo "$cores"
  fi
}

# per_node: how many of the NP ranks share the busiest node.
per_node() {
  if [ -n "${HOSTFILE:-}" ]; then
    # Open MPI fills each host's slots in hostfile order; a host without
    # slots= has as many as this node has cores; with more ranks than slots
    # (--oversubscribe) the ranks spread in proportion to the slots.
    awk -v np="$np" -v cores="$cores" '
      { sub(/#.*/, "") }
      NF == 0 { next }
      { s = 0
        for (i = 2; i <= NF; i++) if ($i ~ /^slots=/) s = substr($i, 7) + 0
        if (s <= 0) s = cores
        if (!($1 in slots)) order[++n] = $1
        slots[$1] += s; total += s }
      END {
        max = 0; left = np
        for (i = 1; i <= n; i++) {
          s = slots[order[i]]
          if (total >= np) { k = s < left ? s : left; left -= k }
          else k = int((np * s + total - 1) / total)
          if (k > max) max = k
        }
        print (max > 0 ? max : np)
      }' "$HOSTFILE"
  elif [ -n "${SLURM_NTASKS_PER_NODE:-}" ]; then
    echo "${SLURM_NTASKS_PER_NODE%%[!0-9]*}"
  elif [ -n "${SLURM_JOB_NUM_NODES:-${SLURM_NNODES:-}}" ]; then
    nn=${SLURM_JOB_NUM_NODES:-$SLURM_NNODES}
    echo $(( (np + nn - 1) / nn ))
  else
    echo "$np"
  fi
}

# threads: PoCL threads per rank (at least 1).
threads() {
  if [ -n "${SLURM_JOB_ID:-}" ] && [ -n "${SLURM_CPUS_PER_TASK:-}" ]; then
    echo "$SLURM_CPUS_PER_TASK"
    return
  fi
  c=$cores
  [ -n "${SLURM_JOB_ID:-}" ] && c=$(slurm_cores)
  r=$(per_node)
  [ "${r:-0}" -gt 0 ] 2>/dev/null || r=$np
  t=$((c / r))
  [ "$t" -lt 1 ] && t=1
  echo "$t"
}

# srun_mpi: the --mpi plugin srun should use, or nothing when none fits.
srun_mpi() {
  if [ -n "${BRICKWALL_SRUN_MPI:-}" ]; then
    echo "$BRICKWALL_SRUN_MPI"
    return
  fi
  list=$(srun --mpi=list 2>&1)
  if printf '%s\n' "$list" | grep -q '^[[:space:]]*pmix[[:space:]]*$'; then
    echo pmix
  elif printf '%s\n' "$list" | grep -q '^[[:space:]]*pmi2[[:space:]]*$' &&
       { ! command -v ompi_info > /dev/null 2>&1 ||
         ompi_info --parsable 2> /dev/null | grep -q '^mca:pmix:s2:'; }; then
    echo pmi2
  fi
}

export POCL_MAX_PTHREAD_COUNT=${POCL_MAX_PTHREAD_COUNT:-$(threads)}

if [ "${BRICKWALL_LAUNCHER:-}" = srun ] || { [ -n "${SLURM_JOB_ID:-}" ] && [ "${BRICKWALL_LAUNCHER:-}" != mpirun ]; }; then
  mpi=$(srun_mpi)
  if [ -n "$mpi" ]; then
    set -- srun -n "$np" --mpi="$mpi" --kill-on-bad-exit=1 "$@"
    if [ "${BRICKWALL_LAUNCH_DRY:-}" = 1 ]; then
      echo "POCL_MAX_PTHREAD_COUNT=$POCL_MAX_PTHREAD_COUNT $*"
      exit 0
    fi
    exec "$@"
  fi
  echo "tools/mpirun.sh: srun offers no PMI this MPI speaks ($(srun --mpi=list 2>&1 | tr -s ' \n\t' ' ')); using mpirun inside the allocation" >&2
fi

set -- -np "$np" --oversubscribe -x POCL_MAX_PTHREAD_COUNT -x POCL_CACHE_DIR "$@"
for v in BRICKWALL_DEVICE BRICKWALL_NO_PROGRESS_THREAD; do
  eval "[ -n \"\${$v}\" ]" && set -- -x "$v" "$@"
done
[ "$(id -u)" = 0 ] && set -- --allow-run-as-root "$@"
[ -n "${HOSTFILE:-}" ] && set -- --hostfile "$HOSTFILE" "$@"
case "${BRICKWALL_TRANSPORT:-shm}" in
  tcp) set -- --mca btl self,tcp --mca osc pt2pt "$@" ;;
  shm) ;;
  *) echo "tools/mpirun.sh: BRICKWALL_TRANSPORT='$BRICKWALL_TRANSPORT' (want shm or tcp)" >&2; exit 2 ;;
esac
if [ "${BRICKWALL_LAUNCH_DRY:-}" = 1 ]; then
  echo "POCL_MAX_PTHREAD_COUNT=$POCL_MAX_PTHREAD_COUNT mpirun $*"
  exit 0
fi
exec mpirun "$@"
