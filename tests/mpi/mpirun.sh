#!/usr/bin/env bash
# mpirun.sh NRANKS PROGRAM [ARGS...] - run an MPI test program on this
# machine only: NRANKS ranks (oversubscribed: CI has 2 cores), shared
# memory and loopback transports, bounded in time.  Exit 77 (skipped) only
# when MPI is not installed.
set -u
n=$1; shift
if [ "$1" = "--no-mpi" ]; then
  echo "SKIP: cvr was built without MPI (install libopenmpi-dev openmpi-bin, then reconfigure)"; exit 77
fi
if ! command -v mpirun >/dev/null 2>&1; then
  echo "SKIP: mpirun not found (install openmpi-bin)"; exit 77
fi
root=()
[ "$(id -u)" -eq 0 ] && root=(--allow-run-as-root)
# Loopback only: shared memory between the ranks, the runtime's own wiring on lo.
export OMPI_MCA_btl=self,vader OMPI_MCA_oob_tcp_if_include=lo OMPI_MCA_btl_tcp_if_include=lo
# Containers often forbid the cross-memory-attach single copy (ptrace).
export OMPI_MCA_btl_vader_single_copy_mechanism=none
export OMPI_MCA_rmaps_base_oversubscribe=1 OMPI_MCA_hwloc_base_binding_policy=none
exec timeout -k 5 ${CVR_MPI_TEST_TIMEOUT:-240} mpirun "${root[@]}" --oversubscribe -n "$n" "$@"
