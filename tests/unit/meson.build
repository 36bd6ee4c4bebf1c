# Unit tests of the core: analytic oracles, determinism (lead), PLOT3D (p3d).
test_render = executable('test_render', 'test_render.c', dependencies : core_dep)
test('render_oracles', test_render, env : test_env, suite : 'unit', timeout : 300)

# plot3d
