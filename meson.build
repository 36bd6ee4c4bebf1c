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
add_project_arguments('-D_GNU_SOURCE', '-Wno-missing-field-initializers',
                      '-Wno-unused-parameter', language : 'c')
if get_option('buildtype') == 'release'
  add_project_arguments('-O3', language : 'c')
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

subdir('server/core')   # libcvrcore: the renderer, no HTTP
subdir('server')        # cvrd: render / info / bench / serve
subdir('client')        # libcvrclient, cvr, example simulator
subdir('tests')
