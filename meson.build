# cvr - ray casting of curvilinear grids (Hong & Kaufman), served over HTTP.
# Data path of a render, and where each step lives:
#   request JSON (server/request.c) -> grid snapshot (server/store.c, shm)
#   -> camera / projection / buckets / traversal / compositing (server/core/)
#   -> PNG (server/png.c) -> HTTP response (server/http.c, server/api.c)
project('cvr', 'c',
  version : '0.1.0',
  license : 'MIT',
  meson_version : '>= 0.63',
  default_options : ['c_std=gnu11', 'warning_level=2', 'buildtype=release',
                     'b_ndebug=if-release'])

cc = meson.get_compiler('c')
# The libFuzzer build (tests/fuzz/run.sh): coverage instrumentation everywhere.
if get_option('fuzz')
  add_project_arguments('-fsanitize=fuzzer-no-link', language : 'c')
endif
add_project_arguments('-D_GNU_SOURCE', '-Wno-missing-field-initializers',
                      '-Wno-unused-parameter', language : 'c')
if get_option('buildtype') == 'release'
  add_project_arguments('-O3', language : 'c')
endif
# Why: every phase must compute edge functions and depths bit for bit alike
# (grid seams, watertightness), so no silent contraction into FMAs.
add_project_arguments('-ffp-contract=off', language : 'c')
# The traversal has an AVX2+FMA path; use it when this machine runs it.
simd = get_option('simd')
if simd != 'off'
  simd_probe = '''int main(void) { __builtin_cpu_init();
    return !(__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")
             && __builtin_cpu_supports("bmi2")); }'''
  simd_ok = cc.run(simd_probe, name : 'CPU runs x86-64-v3').returncode() == 0
  v4_probe = '''int main(void) { __builtin_cpu_init();
    return !(__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq")
             && __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw")); }'''
  v4_ok = simd != 'avx2' and simd_ok and cc.run(v4_probe, name : 'CPU runs x86-64-v4').returncode() == 0
  if v4_ok and cc.has_argument('-march=x86-64-v4')
    add_project_arguments('-march=x86-64-v4', language : 'c')
  elif simd_ok and cc.has_argument('-march=x86-64-v3')
    add_project_arguments('-march=x86-64-v3', language : 'c')
  elif simd == 'on'
    error('simd=on but this CPU or compiler lacks x86-64-v3 (AVX2, FMA)')
  endif
endif

m_dep       = cc.find_library('m')
rt_dep      = cc.find_library('rt', required : false)
thread_dep  = dependency('threads')
mhd_dep     = dependency('libmicrohttpd')
jansson_dep = dependency('jansson')
png_dep     = dependency('libpng')
curl_dep    = dependency('libcurl')

proto_inc = include_directories('proto')
data_dir  = get_option('data_dir')
if data_dir == ''
  data_dir = meson.project_source_root() / '..' / 'shared' / 'data'
endif

# Installed: the page in share/cvr/web, where an installed cvrd finds it.
web_install_dir = get_option('prefix') / get_option('datadir') / 'cvr' / 'web'
install_subdir('web', install_dir : get_option('datadir') / 'cvr')

subdir('server/core')   # libcvrcore: the renderer, no HTTP
subdir('server/mpi')    # libcvrmpi: blocks over MPI ranks (option mpi)
subdir('server')        # cvrd: render / info / bench / serve
subdir('client')        # libcvrclient, cvr, example simulator
subdir('dist')          # systemd unit and environment file of cvrd
subdir('tests')
