# Unit tests of the core: analytic oracles, determinism, real data, PLOT3D.
test_render = executable('test_render', 'test_render.c', dependencies : core_dep)
test('render_oracles', test_render, env : test_env, suite : 'unit', timeout : 300)
test_blocks = executable('test_blocks', 'test_blocks.c', dependencies : core_dep)
test('render_blocks', test_blocks, env : test_env, suite : 'unit', timeout : 300)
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
# Optional libFuzzer target (not run by meson test): only where clang links
# -fsanitize=fuzzer.  Compiled straight from the reader's sources so the
# instrumentation covers them.
p3d_clang = find_program('clang', required : false)
p3d_fuzz_src = files('../fuzz/libfuzzer_plot3d.c', '../../server/core/plot3d.c',
                     '../../server/core/grid.c', '../../server/core/blocks.c',
                     '../../proto/cvr_error.c')
if p3d_clang.found() and run_command(p3d_clang, '-fsanitize=fuzzer,address,undefined',
    '-D_GNU_SOURCE', '-I' + meson.project_source_root() / 'server' / 'core',
    '-I' + meson.project_source_root() / 'proto', p3d_fuzz_src,
    '-lm', '-o', '/dev/null', check : false).returncode() == 0
  custom_target('fuzz_plot3d_libfuzzer',
    input : p3d_fuzz_src,
    output : 'fuzz_plot3d_libfuzzer',
    command : [p3d_clang, '-g', '-O1', '-D_GNU_SOURCE', '-fsanitize=fuzzer,address,undefined',
               '-I' + meson.project_source_root() / 'server' / 'core',
               '-I' + meson.project_source_root() / 'proto', '@INPUT@', '-lm',
               '-o', '@OUTPUT@'],
    build_by_default : true)
endif

# proto/PROTOCOL.md is the contract's copy: it must match the contract
# wherever the contract is at hand (skipped in a clone on its own).
test('protocol_copy', find_program('bash'),
  args : [files('protocol_copy.sh'), meson.project_source_root() / 'proto' / 'PROTOCOL.md',
          meson.project_source_root() / '..' / 'shared' / 'spec' / 'PROTOCOL-v1.md'],
  env : test_env, suite : 'unit', timeout : 30)
