test_env = environment()
test_env.set('CVR_DATA_DIR', data_dir)
test_env.set('CVR_SOURCE_ROOT', meson.project_source_root())
test_env.set('CVR_BUILD_ROOT', meson.project_build_root())
# Headers shared by the tests: testutil.h (checks, oracles), p3d_synth.h
# (synthetic PLOT3D files), pngdec.h (PNG back to pixels).
tests_inc = include_directories('unit', 'fuzz', 'integration')

subdir('unit')          # C tests of the core, analytic oracles, PLOT3D
subdir('integration')   # cvrd + curl: every endpoint, concurrency, bad input
subdir('client')        # libcvrclient + cvr against a live cvrd
subdir('browser')       # playwright-core + Debian chromium
subdir('install')       # meson install + a simulator built against it
subdir('mpi')           # the distributed renderer under mpirun -n 3
if get_option('fuzz')
  subdir('fuzz')        # libFuzzer harnesses (clang): tests/fuzz/run.sh
endif
