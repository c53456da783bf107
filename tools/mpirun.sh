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
# deps: optional srun -- Slurm's, present only on a Slurm cluster
#
# As root Open MPI needs --allow-run-as-root; with more ranks than cores,
# --oversubscribe.  PoCL's threads per rank are capped so that the ranks on a
# node do not oversubscribe its cores (POCL_MAX_PTHREAD_COUNT).
np=$1; shift
# Under Slurm (BRICKWALL_LAUNCHER=srun, or inside an allocation) srun starts
# the ranks; PoCL's threads follow --cpus-per-task.
if [ "${BRICKWALL_LAUNCHER:-}" = srun ] || { [ -n "${SLURM_JOB_ID:-}" ] && [ "${BRICKWALL_LAUNCHER:-}" != mpirun ]; }; then
  export POCL_MAX_PTHREAD_COUNT=${POCL_MAX_PTHREAD_COUNT:-${SLURM_CPUS_PER_TASK:-1}}
  export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}
  exec srun -n "$np" "$@"
fi
cores=$(nproc 2>/dev/null || echo 1)
per=$((cores / np)); [ "$per" -lt 1 ] && per=1
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}
set -- -np "$np" --oversubscribe -x POCL_MAX_PTHREAD_COUNT="${POCL_MAX_PTHREAD_COUNT:-$per}" \
  -x POCL_CACHE_DIR "$@"
for v in BRICKWALL_DEVICE BRICKWALL_NO_PROGRESS_THREAD; do
  eval "[ -n \"\${$v}\" ]" && set -- -x "$v" "$@"
done
[ "$(id -u)" = 0 ] && set -- --allow-run-as-root "$@"
[ -n "$HOSTFILE" ] && set -- --hostfile "$HOSTFILE" "$@"
case "${BRICKWALL_TRANSPORT:-shm}" in
  tcp) set -- --mca btl self,tcp --mca osc pt2pt "$@" ;;
  shm) ;;
  *) echo "tools/mpirun.sh: BRICKWALL_TRANSPORT='$BRICKWALL_TRANSPORT' (want shm or tcp)" >&2; exit 2 ;;
esac
exec mpirun "$@"
