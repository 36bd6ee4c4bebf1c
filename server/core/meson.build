# libcvrcore: grid sources, camera, transfer function, the Hong-Kaufman
# ray caster and its worker pool.  No HTTP, no JSON, no PNG in here.
core_src = files(
  '../../proto/cvr_error.c',  # error codes (the protocol's X-macro table)
  '../../proto/cvr_file.c',   # bounded whole-file reads
  'grid.c',      # grid model, bounds, ranges
  'blocks.c',    # multi-block grids: sets of blocks, splitting
  'plot3d.c',    # PLOT3D reader and probe
  'gen.c',       # built-in generators (demo grids, fixtures)
  'camera.c',    # VTK camera, ResetCamera, azimuth/elevation/zoom
  'tf.c',        # transfer functions
  'preint.c',    # exact segment integrals: TF pieces, Q table
  'presets.c',   # ParaView colour presets (data)
  'pool.c',      # worker pool, round-robin batches
  'project.c',   # per-frame vertex projection
  'gradient.c',  # per-frame vertex gradients (shading)
  'bucket.c',    # exterior triangles -> tiles -> per-pixel entry buckets
  'traverse.c',  # cell-to-cell ray traversal
  'compose.c',   # segment compositing
  'runs.c',      # multi-block: runs sorted and merged per pixel
  'image.c',     # RGBA buffers
  'clip.c',      # near-plane clipping: clipped triangles, caps
  'render.c',    # stages, tiles, stats
)
libcvrcore = static_library('cvrcore', core_src,
  dependencies : [m_dep, thread_dep],
  include_directories : proto_inc)
core_inc = include_directories('.')
core_dep = declare_dependency(link_with : libcvrcore,
  include_directories : [core_inc, proto_inc],
  dependencies : [m_dep, thread_dep])
