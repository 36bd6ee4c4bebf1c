# cvrd: the daemon (serve) and the offline tools (render, info, bench).
cvrd_src = files(
  'main.c',        # subcommand dispatch
  'cmd_render.c',  # cvrd render: request file -> PNG
  'cmd_info.c',    # cvrd info: PLOT3D probe
  'bench.c',       # cvrd bench: paper tables
  'serve.c',       # cvrd serve: the daemon
)
cvrd = executable('cvrd', cvrd_src,
  dependencies : [core_dep, mhd_dep, jansson_dep, png_dep, rt_dep, thread_dep, m_dep],
  include_directories : proto_inc,
  install : true)
