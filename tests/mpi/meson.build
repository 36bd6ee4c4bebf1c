# The distributed renderer on one machine: 3 ranks (mpirun --oversubscribe),
# loopback and shared memory only.  Skipped (77) only without MPI.
mpirun_sh = files('mpirun.sh')
if have_mpi
  test_mpi_frame = executable('test_mpi_frame', 'test_mpi_frame.c',
    dependencies : cvrmpi_dep, include_directories : tests_inc)
  test('mpi_frame', find_program('bash'), args : [mpirun_sh, '3', test_mpi_frame],
    env : test_env, suite : 'mpi', timeout : 300, is_parallel : false)
else
  test('mpi_frame', find_program('bash'), args : [mpirun_sh, '3', '--no-mpi'],
    env : test_env, suite : 'mpi', timeout : 30)
endif
if have_mpi
  # a simulator rank's publish into the shared memory of the cvrd rank on its machine
  insitu_pub = executable('insitu_pub', 'insitu_pub.c', dependencies : cvrclient_dep)
  test('mpi_serve', find_program('bash'),
    args : [files('serve.sh'), cvrd, meson.current_build_dir() / 'serve.work', cvrt, insitu_pub],
    env : test_env, suite : 'mpi', timeout : 300, is_parallel : false)
else
  test('mpi_serve', find_program('bash'), args : [files('serve.sh'), 'cvrd', 'none', '--no-mpi'],
    env : test_env, suite : 'mpi', timeout : 30)
endif
# The benchmark (not a test): tests/bench/mpi_bench.sh build prints its table.
if have_mpi
  bench_mpi = executable('bench_mpi', '../bench/bench_mpi.c', dependencies : cvrmpi_dep)
endif
