# client tests: libcvrclient, the cvr command and the example simulator
# against a live cvrd (test_cvr.sh starts it on a free loopback port with a
# private --shm-prefix and removes the segments afterwards).
test_libclient = executable('test_libclient', 'test_libclient.c',
  dependencies : cvrclient_dep)
test('client', find_program('test_cvr.sh'),
  args : [cvrd.full_path(), cvr.full_path(), example_sim.full_path(),
          test_libclient.full_path(), meson.current_build_dir() / 'work'],
  depends : [cvrd, cvr, example_sim, test_libclient],
  env : test_env,
  suite : 'client',
  is_parallel : false,
  timeout : 600)
