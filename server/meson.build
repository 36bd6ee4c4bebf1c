# cvrd: the daemon (serve) and the offline tools (render, info, bench).
# The daemon's files follow one request:
#   http.c (libmicrohttpd) -> api.c (routing, errors) -> request.c (form.c:
#   multipart / GET; gridsrc.c, confine.c for POST /v1/grids) -> store.c
#   (grids in shared memory, proto/cvr_shm.c) -> core render -> png.c ->
#   http.c; metrics.c, log.c and hangup.c observe from the side.
# libcvrserve holds everything but main/commands/opt, so tests link it too.
serve_src = files(
  'jsonval.c',     # typed jansson accessors, float32 arrays (JSON / base64)
  'ident.c',       # grid ids and field names
  'confine.c',     # path confinement to --data-dir (security boundary)
  'gridsrc.c',     # grid sources: PLOT3D / generator / empty -> cvr_grid_t
  'request.c',     # render request JSON -> structs -> render opts
  'form.c',        # multipart and GET-query forms of a render request
  'png.c',         # libpng encoder to memory
  'http.c',        # libmicrohttpd transport: bodies, limits, responses
  'conns.c',       # open connections: limits per total/address, head and body deadlines
  'hangup.c',      # client hang-up watcher -> render cancel flags
  'api.c',         # routes, auth, errors (the one status table), handlers
  'static.c',      # the web page from --web-dir
  'store.c',       # grids in POSIX shared memory
  'metrics.c',     # Prometheus counters
  'log.c',         # one line per request / event
  '../proto/cvr_shm.c',  # the shared-memory protocol (also in libcvrclient)
)
libcvrserve = static_library('cvrserve', serve_src,
  dependencies : [core_dep, mhd_dep, jansson_dep, png_dep, rt_dep, thread_dep, m_dep],
  include_directories : proto_inc,
  # Off so that <png.h> is libpng's and "png.h" (quote form) is ours.
  implicit_include_directories : false)
serve_inc = include_directories('.')
serve_dep = declare_dependency(link_with : libcvrserve,
  include_directories : serve_inc,
  dependencies : [core_dep, mhd_dep, jansson_dep, png_dep, rt_dep, thread_dep, m_dep])

opt_src = files('opt.c')   # strict option values: whole numbers, WxH, X,Y
cvrd_src = files(
  'main.c',        # subcommand dispatch
  'cmd_render.c',  # cvrd render: request file -> PNG
  'cmd_info.c',    # cvrd info: PLOT3D probe
  'bench.c',       # cvrd bench: paper tables
  'serve.c',       # cvrd serve: options, startup, signals, shutdown
)
cvrd = executable('cvrd', cvrd_src + opt_src,
  dependencies : [serve_dep] + (have_mpi ? [cvrmpi_dep] : []),
  # The page where meson install puts it (top-level meson.build); runs from
  # the build tree pass --web-dir.
  c_args : ['-DCVR_DEFAULT_WEB_DIR="' + web_install_dir + '"'],
  include_directories : proto_inc,
  implicit_include_directories : false,
  install : true)
