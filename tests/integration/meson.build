# integration tests (suite 'integration'): the request parser and PNG codec
# in C, then cvrd itself driven by curl and by C clients on 127.0.0.1.
test_request = executable('test_request', 'test_request.c',
  dependencies : [serve_dep], implicit_include_directories : false)
test('request', test_request, suite : 'integration', env : test_env, timeout : 60)
