# install: meson install into a DESTDIR, then a simulator built against the
# installed libcvrclient via pkg-config (install.sh says what is checked).
# Not run under the sanitizers (.ci/test): an installed ASan library would need
# the ASan runtime in every program that links it.
prefix = get_option('prefix')
test('install', find_program('bash'),
  args : [files('install.sh'), meson.project_build_root(), meson.current_build_dir() / 'work',
          cc.cmd_array()[0], meson.project_source_root() / 'client' / 'example_sim.c',
          prefix, prefix / get_option('bindir'), prefix / get_option('libdir'),
          prefix / get_option('includedir'), prefix / get_option('datadir'),
          prefix / get_option('sysconfdir')],
  depends : [cvrd, cvr, libcvrclient],
  suite : 'install', timeout : 120, is_parallel : false)
