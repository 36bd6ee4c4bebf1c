/* cvr_limits.h - every limit and numeric default of cvr, in one place.
 *
 * The renderer (grid.h, render.h, tf.h), the request parser, the daemon's
 * options, libcvrclient, the shared-memory layout and the --help texts take
 * their numbers from here; the JSON Schemas in proto/schema/, proto/API.md and
 * proto/DECISIONS.md state the same numbers, and tests/integration/
 * test_proto.c reads the schemas (jansson) and checks them against this
 * header.  Where a type bounds a limit, a _Static_assert sits beside the
 * type (bucket.h, cvr_shm.h) or below.  Header only; anyone may include it.
 */
#ifndef CVR_LIMITS_H
#define CVR_LIMITS_H

#include <stdint.h>

/* ---- grids (PROTOCOL §1, §6) ------------------------------------------- */
#define CVR_ID_MAX                64          /* grid id: 1..64 characters of [A-Za-z0-9_.-] */
#define CVR_MAX_FIELDS            16          /* point fields per grid */
#define CVR_FIELD_NAME_MAX        32          /* field name bytes incl. the NUL: 1..31 characters */
#define CVR_MIN_DIM               2           /* vertices per axis, at least */
#define CVR_MAX_DIM               (1 << 20)   /* vertices per axis, at most */
#define CVR_PATH_LEN_MAX          1023        /* a PLOT3D path in a request, characters */
#define CVR_PLOT3D_MAX_BLOCKS     4096        /* blocks of a multi-block file: "block" is 0..4095 */
#define CVR_MAX_BLOCKS            256         /* blocks of one grid (a shared-memory segment each) */
#define CVR_DEFAULT_MAX_VERTICES  (64LL << 20)  /* offline loads (cvrd render, info, bench): 67M */
#define CVR_SERVE_MAX_VERTICES    (4LL << 20)   /* cvrd serve --max-vertices default: 4,194,304 */
#define CVR_MAX_VERTICES_HARD     (256LL << 20) /* --max-vertices at most: 268,435,456 */
#define CVR_RENDER_MAX_VERTICES   ((1LL << 31) - 1)  /* the renderer refuses larger grids */

/* ---- render requests (PROTOCOL §2, §3, §5) ------------------------------ */
#define CVR_MAX_IMAGE_SIDE        8192        /* width, height: 1..8192 */
#define CVR_MAX_IMAGE_PIXELS      (16 * 1024 * 1024)  /* width * height <= 16,777,216 */
#define CVR_DEFAULT_IMAGE_SIDE    512         /* width, height default */
#define CVR_TILE_SIZE_MIN         4           /* tile_size: 4..256 pixels */
#define CVR_TILE_SIZE_MAX         256         /* (bucket pixel indices are uint16_t: bucket.h) */
#define CVR_TILE_SIZE_DEFAULT     32
#define CVR_TF_MAX_POINTS         1024        /* rgb_points / opacity_points, points each */
#define CVR_PNG_LEVEL_MAX         9           /* png_compression: 0..9 */
#define CVR_PNG_DEFAULT_LEVEL     1
#define CVR_EARLY_TERMINATION_DEFAULT 0.99
#define CVR_MAX_SAMPLES_PER_RAY   4096        /* sample_distance >= grid bounding-box diagonal / 4096 */
#define CVR_HIST_BINS_MAX         1024        /* GET .../histogram?bins=1..1024 */
#define CVR_HIST_BINS_DEFAULT     64

/* ---- the daemon (cvrd serve options) and the command-line tools --------- */
#define CVR_MAX_BODY_DEFAULT      (64LL << 20)  /* --max-body: 67,108,864 bytes */
#define CVR_MAX_BODY_MIN          1024
#define CVR_MAX_BODY_HARD         (16LL << 30)  /* --max-body at most: 16 GiB */
#define CVR_MAX_QUEUE_DEFAULT     16          /* --max-queue: 1..100000 */
#define CVR_MAX_QUEUE_HARD        100000
#define CVR_MAX_CONNECTIONS_DEFAULT 64        /* --max-connections: 1..1000 */
#define CVR_MAX_CONNECTIONS_HARD  1000
#define CVR_MAX_PER_IP_DEFAULT    32          /* --max-connections-per-ip: 0 (no limit)..1000 */
#define CVR_TIMEOUT_DEFAULT_S     30          /* --timeout: 1..86400 seconds */
#define CVR_TIMEOUT_MAX_S         86400
#define CVR_HEADER_TIMEOUT_DEFAULT_S 10       /* --header-timeout: 1..86400 seconds */
#define CVR_BODY_TIMEOUT_DEFAULT_S   60       /* --body-timeout: 1..86400 seconds */
#define CVR_MAX_THREADS           256         /* --threads: 1..256 */
#define CVR_REQUEST_FILE_MAX      (1LL << 30) /* cvrd render REQUEST.json: at most 1 GiB */
#define CVR_BENCH_MAX_VIEWS       64          /* cvrd bench --views: 1..64 */

_Static_assert(CVR_MAX_IMAGE_PIXELS <= INT32_MAX, "pixel indices are int");
_Static_assert((int64_t)CVR_MAX_IMAGE_SIDE * CVR_MAX_IMAGE_SIDE >= CVR_MAX_IMAGE_PIXELS,
               "the pixel limit is the binding one for square images");
_Static_assert(CVR_MAX_DIM <= INT32_MAX, "grid dims are int32_t");
_Static_assert(CVR_MAX_BLOCKS <= CVR_PLOT3D_MAX_BLOCKS && CVR_MAX_BLOCKS <= UINT16_MAX,
               "a grid's blocks are a file's blocks; block indices fit 16 bits");
_Static_assert(CVR_SERVE_MAX_VERTICES <= CVR_MAX_VERTICES_HARD &&
               CVR_DEFAULT_MAX_VERTICES <= CVR_MAX_VERTICES_HARD &&
               CVR_MAX_VERTICES_HARD <= CVR_RENDER_MAX_VERTICES,
               "every accepted grid is one the renderer takes");
_Static_assert(3 * CVR_MAX_VERTICES_HARD * 4 <= SIZE_MAX, "a grid's positions fit in memory sizes");
_Static_assert(CVR_MAX_BODY_DEFAULT >= CVR_MAX_BODY_MIN && CVR_MAX_BODY_DEFAULT <= CVR_MAX_BODY_HARD,
               "--max-body default within its range");

#endif
