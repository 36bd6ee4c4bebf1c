# Unit tests of the core: analytic oracles, determinism, real data, PLOT3D.
test_render = executable('test_render', 'test_render.c', dependencies : core_dep)
test('render_oracles', test_render, env : test_env, suite : 'unit', timeout : 300)
test_blocks = executable('test_blocks', 'test_blocks.c', dependencies : core_dep)
test('render_blocks', test_blocks, env : test_env, suite : 'unit', timeout : 300)
test_cancel = executable('test_cancel', 'test_cancel.c', dependencies : core_dep)
test('render_cancel', test_cancel, env : test_env, suite : 'unit', timeout : 120)
test_preint = executable('test_preint', 'test_preint.c', dependencies : core_dep)
test('preint', test_preint, env : test_env, suite : 'unit', timeout : 300)
test_shading = executable('test_shading', 'test_shading.c', dependencies : core_dep)
test('shading', test_shading, env : test_env, suite : 'unit', timeout : 300)
test_realdata = executable('test_realdata', 'test_realdata.c', dependencies : core_dep)
test('render_realdata', test_realdata, env : test_env, suite : 'unit', timeout : 600)

# The PLOT3D reader against the NASA data ($CVR_DATA_DIR), every synthetic encoding
# and malformed files; then a bounded deterministic mutation fuzz run.
test_plot3d = executable('test_plot3d', 'test_plot3d.c', dependencies : core_dep,
  include_directories : tests_inc)
test('plot3d', test_plot3d, env : test_env, suite : 'unit', timeout : 300,
  depends : cvrd)   # it also runs `cvrd info`
fuzz_plot3d = executable('fuzz_plot3d', files('../fuzz/fuzz_plot3d.c'),
  dependencies : core_dep)
test('plot3d-fuzz', fuzz_plot3d, env : test_env, suite : 'fuzz', timeout : 120)
# proto/PROTOCOL.md is the contract's copy: it must match the contract
# wherever the contract is at hand (skipped in a clone on its own).
test('protocol_copy', find_program('bash'),
  args : [files('protocol_copy.sh'), meson.project_source_root() / 'proto' / 'PROTOCOL.md',
          meson.project_source_root() / '..' / 'shared' / 'spec' / 'PROTOCOL-v1.md'],
  env : test_env, suite : 'unit', timeout : 30)
