# client: libcvrclient (what a simulator links), the cvr command, and the
# example simulator.  The library is libcurl + jansson only; it reuses the
# core's error table (server/core/error.c) so codes match the daemon's.
client_inc = include_directories('.', '../server/core')
libcvrclient = static_library('cvrclient',
  files('client.c',                # HTTP: grids, uploads, render (libcurl, jansson)
        'shm.c',                   # shared-memory writer: adapter over proto/cvr_shm.c
        '../proto/cvr_shm.c',      # the shm protocol, the same code the daemon runs
        '../server/core/error.c'), # CVR_E* table, cvr_strerror()
  dependencies : [curl_dep, jansson_dep, rt_dep, thread_dep, m_dep],
  include_directories : [client_inc, proto_inc])
cvrclient_dep = declare_dependency(link_with : libcvrclient,
  include_directories : client_inc,
  dependencies : [curl_dep, jansson_dep, rt_dep, thread_dep, m_dep])

cvr = executable('cvr', files('cvr.c', 'sim.c'),
  dependencies : cvrclient_dep,
  install : true)

example_sim = executable('example_sim', files('example_sim.c'),
  dependencies : cvrclient_dep)
