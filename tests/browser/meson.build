# browser tests: playwright-core (npm, pinned in package-lock.json) driving
# Debian's chromium headless against a live cvrd.  run.sh installs chromium
# and the npm packages when missing (setup.sh).  Screenshots: build/tests/browser/.
if not get_option('browser_tests').disabled()
  test('browser', find_program('run.sh'),
    args : [cvrd.full_path(), cvr.full_path(), meson.current_build_dir()],
    depends : [cvrd, cvr],
    env : test_env,
    suite : 'browser',
    is_parallel : false,
    timeout : 600)
endif
