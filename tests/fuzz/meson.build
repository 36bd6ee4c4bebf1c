# libFuzzer harnesses (option fuzz, clang): every input a hostile client or
# neighbour controls.  tests/fuzz/run.sh sets up the build dir (clang,
# ASan + UBSan, -Dfuzz=true) and runs them; seed corpora in corpus/NAME.
#   lf_request   render request JSON -> resolve -> small renders; array bodies
#   lf_gridsrc   POST /v1/grids bodies -> load (generators, confined PLOT3D)
#   lf_form      multipart bodies and GET query strings, through libmicrohttpd
#   lf_body      base64 vertex strings and JSON number arrays
#   lf_shm       shared-memory segment headers -> validator -> every read
#   lf_shared    a rank's shared-cells message (multi-block walls) -> read -> packed again
#   lf_plot3d    PLOT3D XYZ/Q files
if cc.get_id() != 'clang'
  error('option fuzz needs clang (CC=clang meson setup ...): see tests/fuzz/run.sh')
endif
fuzz_link = ['-fsanitize=fuzzer']
foreach h : [['lf_request', serve_dep], ['lf_gridsrc', serve_dep], ['lf_form', serve_dep],
             ['lf_body', serve_dep], ['lf_shm', serve_dep], ['lf_plot3d', core_dep],
             ['lf_shared', core_dep]]
  executable(h[0], h[0] + '.c', dependencies : h[1], include_directories : [tests_inc, proto_inc],
    link_args : fuzz_link, implicit_include_directories : false)
endforeach
