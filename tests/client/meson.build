# client tests: libcvrclient, the cvr command and the example simulator
# against a live cvrd (test_cvr.sh).  The test is registered as soon as
# `cvrd serve` lands on main; until then only the test program is built.
test_libclient = executable('test_libclient', 'test_libclient.c',
  dependencies : cvrclient_dep)
