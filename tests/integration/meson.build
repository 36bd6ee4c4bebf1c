# integration tests (suite 'integration'): the request parser, PNG codec and
# shared-memory protocol in C, then cvrd itself on 127.0.0.1 driven by curl
# (smoke.sh, badinput.sh) and by C clients (concurrency).  Every daemon the
# tests start uses a private --shm-prefix, removed at the end.
# PNG decoding for the tests (the product only encodes); no server/ on its
# include path, so <png.h> is libpng's.
libpngdec = static_library('pngdec', 'pngdec.c', dependencies : [core_dep, png_dep],
  implicit_include_directories : false)
pngdec_dep = declare_dependency(link_with : libpngdec, dependencies : [core_dep, png_dep])

test_request = executable('test_request', 'test_request.c',
  dependencies : [serve_dep, pngdec_dep], include_directories : tests_inc,
  implicit_include_directories : false)
test('request', test_request, suite : 'integration', env : test_env, timeout : 60)

test_base64 = executable('test_base64', 'test_base64.c',
  dependencies : [serve_dep], include_directories : tests_inc,
  implicit_include_directories : false)
test('base64', test_base64, suite : 'integration', env : test_env, timeout : 60)

test_opt = executable('test_opt', 'test_opt.c', opt_src,
  dependencies : [core_dep], include_directories : [serve_inc, tests_inc],
  implicit_include_directories : false)
test('opt', test_opt, suite : 'integration', env : test_env, timeout : 30)

test_proto = executable('test_proto', 'test_proto.c',
  dependencies : [core_dep, jansson_dep], include_directories : tests_inc,
  implicit_include_directories : false)
test('proto', test_proto, suite : 'integration', env : test_env, timeout : 30)

test_shm = executable('test_shm', 'test_shm.c',
  dependencies : [serve_dep], include_directories : [proto_inc, tests_inc],
  implicit_include_directories : false)
test('shm', test_shm, suite : 'integration', env : test_env, timeout : 120)

cvrt = executable('cvrt', 'cvrt.c',
  dependencies : [serve_dep, pngdec_dep], include_directories : tests_inc,
  implicit_include_directories : false)

bash = find_program('bash')
curl_prog = find_program('curl')   # the scripts drive cvrd with curl: required
test('smoke', bash,
  args : [files('smoke.sh'), cvrd, cvrt, meson.current_build_dir() / 'smoke.work'],
  depends : [cvrd, cvrt], suite : 'integration', env : test_env, timeout : 300,
  is_parallel : false)
test('badinput', bash,
  args : [files('badinput.sh'), cvrd, cvrt, meson.current_build_dir() / 'badinput.work'],
  depends : [cvrd, cvrt], suite : 'integration', env : test_env, timeout : 300,
  is_parallel : false)
# Grids of several blocks through curl, cvr and cvrd render: split renders
# equal the unsplit one, per-block and concatenated uploads, bad input.
test('blocks', bash,
  args : [files('blocks.sh'), cvrd, cvrt, cvr, meson.current_build_dir() / 'blocks.work'],
  depends : [cvrd, cvrt, cvr], suite : 'integration', env : test_env, timeout : 300,
  is_parallel : false)
# Crashes (kill -9 mid-POST, mid-PUT, mid-publish), overlapping prefixes,
# SIGTERM under load.
test('faults', bash,
  args : [files('faults.sh'), cvrd, cvrt, cvr, meson.current_build_dir() / 'faults.work'],
  depends : [cvrd, cvrt, cvr], suite : 'integration', env : test_env, timeout : 300,
  is_parallel : false)
# The libcurl client and cvrd launcher of the C clients (concurrency, bench_http).
libhttpc = static_library('httpc', 'httpc.c',
  dependencies : [curl_dep], include_directories : proto_inc, implicit_include_directories : false)
httpc_dep = declare_dependency(link_with : libhttpc, dependencies : [curl_dep],
  include_directories : [include_directories('.'), proto_inc])
concurrency = executable('concurrency', 'concurrency.c',
  dependencies : [serve_dep, httpc_dep, pngdec_dep], include_directories : [proto_inc, tests_inc],
  implicit_include_directories : false)
test('concurrency', concurrency,
  args : [cvrd, meson.current_build_dir() / 'concurrency.work'],
  depends : [cvrd], suite : 'integration', env : test_env, timeout : 120,
  is_parallel : false)
# Slow clients: 100 connections trickling a head, 8 a body; /healthz and a
# render still answered, every slow connection closed within its deadline.
slowclients = executable('slowclients', 'slowclients.c',
  dependencies : [httpc_dep], implicit_include_directories : false)
test('slowclients', slowclients,
  args : [cvrd, meson.current_build_dir() / 'slowclients.work'],
  depends : [cvrd], suite : 'integration', env : test_env, timeout : 120,
  is_parallel : false)

# What one render may cost the others: the sample bound, fair sharing of
# the workers, cancellation of running tiles on hang-up.
workbound = executable('workbound', 'workbound.c',
  dependencies : [httpc_dep, jansson_dep, m_dep], include_directories : tests_inc,
  implicit_include_directories : false)
test('workbound', workbound,
  args : [cvrd, meson.current_build_dir() / 'workbound.work'],
  depends : [cvrd], suite : 'integration', env : test_env, timeout : 180,
  is_parallel : false)

# The HTTP benchmark (not a test): tests/bench/bench_http.c, built here
# because tests/meson.build does not descend into tests/bench.
bench_http = executable('bench_http', '../bench/bench_http.c',
  dependencies : [httpc_dep, jansson_dep, m_dep], implicit_include_directories : false)
# PNG encoding of real frames: the daemon's levels and libpng/zlib
# candidates, round trips checked (not a test; proto/RENDERING.md):
#   build/tests/integration/bench_png FRAME.png...   (frames from `cvrd render`)
bench_png = executable('bench_png', '../bench/bench_png.c',
  dependencies : [serve_dep, pngdec_dep], include_directories : [proto_inc, tests_inc],
  implicit_include_directories : false)
# Two builds side by side through their daemons (not a test):
#   build/tests/integration/bench_compare --cvrd build/server/cvrd --compare OLD/server/cvrd
bench_compare = executable('bench_compare', '../bench/bench_compare.c',
  dependencies : [httpc_dep, jansson_dep, m_dep], implicit_include_directories : false)
# The benchmarks on the NASA data of the option data_dir (tables on stdout):
#   ninja -C build bench        cvrd bench --data DATA_DIR
#   ninja -C build bench-http   bench_http --cvrd build/server/cvrd --data DATA_DIR
run_target('bench', command : [cvrd, 'bench', '--data', data_dir])
run_target('bench-http', command : [bench_http, '--cvrd', cvrd, '--data', data_dir])
# The load test (tests/bench/load.c): 8 clients, a mixed load with slow
# clients and hang-ups, for 60 s when run by hand:
#   build/tests/integration/load --cvrd build/server/cvrd
# and for 8 s here, checked (every answer as expected, fds not growing; in
# a build without sanitizers, whose allocators keep memory on purpose, RSS
# growing by at most 48 MB: glibc's per-thread arenas hoarding freed images
# grew it by 55-61 MB in 8 s before cvrd limited them, 25-30 MB since).
load = executable('load', '../bench/load.c',
  dependencies : [httpc_dep, m_dep, thread_dep], implicit_include_directories : false)
load_args = ['--cvrd', cvrd, '--seconds', '8', '--work', meson.current_build_dir() / 'load.work', '--check']
if get_option('b_sanitize') == 'none'
  load_args += ['--max-rss-growth', '48']
endif
test('load', load,
  args : load_args,
  depends : [cvrd], suite : 'integration', env : test_env, timeout : 120, is_parallel : false)
