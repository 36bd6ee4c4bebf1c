#!/usr/bin/env bash
# mpi_bench.sh BUILD_DIR [bench_mpi options] - the distributed renderer's
# table: bench_mpi under mpirun with 1, 2 and 3 ranks on this machine
# (tests/bench/bench_mpi.c says what each column is).
set -eu
b=${1:?usage: mpi_bench.sh BUILD_DIR [bench_mpi options]}; shift
here=$(dirname "$0")
for n in 1 2 3; do
  if [ "$n" = 1 ]; then export BENCH_MPI_HEADER=1; else unset BENCH_MPI_HEADER; fi
  CVR_MPI_TEST_TIMEOUT=3600 bash "$here/../mpi/mpirun.sh" "$n" "$b/tests/mpi/bench_mpi" "$@"
done
