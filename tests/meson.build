test_env = environment()
test_env.set('CVR_DATA_DIR', data_dir)
test_env.set('CVR_SOURCE_ROOT', meson.project_source_root())
test_env.set('CVR_BUILD_ROOT', meson.project_build_root())

subdir('unit')          # C tests of the core, analytic oracles, PLOT3D
subdir('integration')   # cvrd + curl: every endpoint, concurrency, bad input
subdir('client')        # libcvrclient + cvr against a live cvrd
subdir('browser')       # playwright-core + Debian chromium
subdir('install')       # meson install + a simulator built against it
