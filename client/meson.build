# client: libcvrclient (what a simulator links), the cvr command, and the
# example simulator.  The library is libcurl + jansson only, built from
# client/ and proto/ (the error table and the shm protocol the daemon runs).
client_inc = include_directories('.')
# Installed static and shared (ABI version = soversion); the programs here
# link the static one, so the build tree needs no library path.
libcvrclient = both_libraries('cvrclient',
  files('client.c',                # HTTP: grids, uploads, render (libcurl, jansson)
        'shm.c',                   # shared-memory writer: adapter over proto/cvr_shm.c
        '../proto/cvr_shm.c',      # the shm protocol, the same code the daemon runs
        '../proto/cvr_error.c'),   # CVR_E* table: codes, statuses, cvr_strerror()
  dependencies : [curl_dep, jansson_dep, rt_dep, thread_dep, m_dep],
  include_directories : [client_inc, proto_inc],
  version : meson.project_version(), soversion : '0',
  # The shared library exports the public headers' functions only.
  link_args : ['-Wl,--version-script=' + meson.current_source_dir() / 'libcvrclient.map'],
  link_depends : files('libcvrclient.map'),
  install : true)
# The public headers: cvr_client.h and what it includes, in include/cvr/.
install_headers('cvr_client.h', '../proto/cvr_error.h', '../proto/cvr_limits.h', subdir : 'cvr')
import('pkgconfig').generate(libcvrclient,
  name : 'cvrclient',
  description : 'Client library of cvrd, the curvilinear-grid volume renderer (HTTP and shared memory)',
  subdirs : 'cvr')
cvrclient_dep = declare_dependency(link_with : libcvrclient.get_static_lib(),
  include_directories : [client_inc, proto_inc],
  dependencies : [curl_dep, jansson_dep, rt_dep, thread_dep, m_dep])

cvr = executable('cvr', files('cvr.c', 'sim.c',
                              '../proto/cvr_file.c'),   # bounded reads of request / TF files
  dependencies : cvrclient_dep,
  install : true)

example_sim = executable('example_sim', files('example_sim.c'),
  dependencies : cvrclient_dep)
