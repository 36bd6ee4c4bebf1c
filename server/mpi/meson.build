# libcvrmpi: the distributed renderer (proto/MPI.md), built when the option
# `mpi` finds Open MPI (Debian: libopenmpi-dev).  Without it nothing here is
# compiled and cvrd is the same program.
have_mpi = false
if not get_option('mpi').disabled()
  mpi_dep = dependency('mpi', language : 'c', required : false)
  if not mpi_dep.found()
    mpi_dep = dependency('ompi-c', required : get_option('mpi'))
  endif
  have_mpi = mpi_dep.found()
endif
if have_mpi
  libcvrmpi = static_library('cvrmpi', files(
      'mpi.c',     # the job: start, stop, waits with deadlines, blocks to ranks
      'frame.c',   # one frame: runs exchanged per tile, composited, gathered
      'cluster.c', # cvrd serve --mpi: rank 0's render hook, the other ranks' loop
    ),
    include_directories : include_directories('..'),   # gridsrc.h
    dependencies : [core_dep, mpi_dep, jansson_dep])
  cvrmpi_dep = declare_dependency(link_with : libcvrmpi,
    include_directories : include_directories('.'),
    dependencies : [core_dep, mpi_dep],
    compile_args : ['-DCVR_WITH_MPI=1'])
endif
