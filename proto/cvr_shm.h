/* cvr_shm.h - layout and protocol of a grid's POSIX shared-memory segments,
 * shared by the daemon (server/store.c) and libcvrclient; both compile
 * proto/cvr_shm.c, so there is one implementation of the protocol.
 *
 * One segment per block of a grid: block 0 named {prefix}{id} (default
 * prefix "/cvrd-"), block b >= 1 {prefix}{id}@{b}; a single-block grid is
 * the one segment {prefix}{id}.  A segment is a 4096-byte header, then two
 * slots ("double buffering"), each holding xyz and room for
 * CVR_SHM_MAX_FIELDS fields, then an optional blank mask.  Each block's
 * segment has its own generation and writer lock, so a simulator process
 * publishes its block with no regard for the others.
 * Generation g lives in slot (g & 1); publishing g+1 is one atomic store.
 * Little-endian, x86-64/aarch64 layout; every offset is fixed and checked
 * by _Static_assert below.  Protocol: proto/SHM.md and the comments here.
 */
#ifndef CVR_SHM_H
#define CVR_SHM_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "cvr_limits.h"

#define CVR_SHM_MAGIC        0x0064697267727663ull  /* "cvrgrid\0" as a little-endian u64 */
#define CVR_SHM_VERSION      3u                     /* layout version; bump on any change */
#define CVR_SHM_HEADER_BYTES 4096u                  /* sizeof(cvr_shm_header_t) */
#define CVR_SHM_ALIGN        4096u                  /* every array starts on a page */
#define CVR_SHM_MAX_FIELDS   16                     /* fields per grid */
#define CVR_SHM_NAME_MAX     32                     /* field name bytes incl. NUL */
#define CVR_SHM_ID_MAX       64                     /* grid id chars, [A-Za-z0-9_.-] */
#define CVR_SHM_PREFIX_MAX   64                     /* object prefix chars, "/cvrd-" */
#define CVR_SHM_MAX_BLOCKS   256                    /* segments (blocks) per grid */
#define CVR_SHM_DIR          "/dev/shm"             /* where shm_open's objects live (Linux) */
/* The layout holds exactly the protocol's limits; changing a limit changes
 * the layout (and CVR_SHM_VERSION). */
_Static_assert(CVR_SHM_MAX_FIELDS == CVR_MAX_FIELDS, "shm field slots = the field limit");
_Static_assert(CVR_SHM_NAME_MAX == CVR_FIELD_NAME_MAX, "shm field names = the name limit");
_Static_assert(CVR_SHM_ID_MAX == CVR_ID_MAX, "shm grid id = the id limit");
_Static_assert(CVR_SHM_MAX_BLOCKS == CVR_MAX_BLOCKS, "shm blocks = the block limit");

/* ---- layout ------------------------------------------------------------ */

/* One buffer of a whole generation.  Written only by the writer holding the
 * lock, and only while no reader holds the slot; read by renders after they
 * took a reader reference on it. */
typedef struct cvr_shm_slot {
    uint64_t generation;                      /*   0 generation held; 0 = never written */
    uint32_t nfields;                         /*   8 fields valid in this slot, <= 16 */
    uint32_t dirty;                           /*  12 1 while a writer fills it (or died in it) */
    float    bounds[6];                       /*  16 xmin xmax ymin ymax zmin zmax of xyz */
    float    ranges[CVR_SHM_MAX_FIELDS][2];   /*  40 per field [min, max] of finite values */
    uint64_t xyz_version;                     /* 168 generation that last wrote xyz here */
    uint64_t field_version[CVR_SHM_MAX_FIELDS]; /* 176 same, per field; 0 = stale */
    uint64_t xyz_offset;                      /* 304 bytes from segment start, 12 * n */
    uint64_t field_offset[CVR_SHM_MAX_FIELDS];/* 312 bytes from segment start, 4 * n each */
    uint8_t  reserved[72];                    /* 440 zero */
} cvr_shm_slot_t;                             /* 512 bytes */

typedef struct cvr_shm_header {
    uint64_t magic;                           /*    0 CVR_SHM_MAGIC, stored last at creation */
    uint32_t version;                         /*    8 CVR_SHM_VERSION */
    uint32_t header_bytes;                    /*   12 CVR_SHM_HEADER_BYTES */
    uint64_t segment_bytes;                   /*   16 total size == file size */
    int32_t  dims[3];                         /*   24 ni nj nk, each 2..2^20 */
    uint32_t max_fields;                      /*   36 CVR_SHM_MAX_FIELDS */
    int64_t  n_vertices;                      /*   40 ni*nj*nk */
    uint64_t blank_offset;                    /*   48 0 = no blank mask, else n bytes (1 live) */
    uint64_t created_unix_ms;                 /*   56 CLOCK_REALTIME at creation */
    char     id[72];                          /*   64 grid id, NUL-terminated */
    char     field_names[CVR_SHM_MAX_FIELDS][CVR_SHM_NAME_MAX]; /* 136 index f valid if f < slot.nfields */
    uint8_t  pad0[56];                        /*  648 zero; atomics start on a cache line */
    _Atomic uint64_t generation;              /*  704 published generation; front slot = g & 1 */
    _Atomic uint32_t writer;                  /*  712 pid holding the write lock; 0 = free */
    _Atomic uint32_t readers[2];              /*  716 renders holding slot 0 / slot 1 */
    _Atomic uint32_t reader_pid;              /*  724 pid of the daemon whose renders are readers */
    uint8_t  pad1[40];                        /*  728 zero */
    cvr_shm_slot_t slot[2];                   /*  768 */
    char     prefix[72];                      /* 1792 object prefix it was created under, NUL-terminated:
                                                        the segment is {prefix}{id} and nothing else */
    uint32_t creator_pid;                     /* 1864 the daemon that created it (diagnostics) */
    uint32_t block;                           /* 1868 this segment is block `block` of the grid, < nblocks */
    uint32_t nblocks;                         /* 1872 blocks of the grid, 1..CVR_SHM_MAX_BLOCKS */
    _Atomic uint32_t group_writer;            /* 1876 block 0 only: pid publishing several blocks; 0 = free */
    _Atomic uint64_t group_seq;               /* 1880 block 0 only: odd while it does (see "groups") */
    uint8_t  reserved[CVR_SHM_HEADER_BYTES - 1888]; /* 1888 zero */
} cvr_shm_header_t;                           /* 4096 bytes */

_Static_assert(sizeof(cvr_shm_slot_t) == 512, "slot layout");
_Static_assert(offsetof(cvr_shm_slot_t, xyz_version) == 168, "slot layout");
_Static_assert(offsetof(cvr_shm_slot_t, xyz_offset) == 304, "slot layout");
_Static_assert(offsetof(cvr_shm_slot_t, field_offset) == 312, "slot layout");
_Static_assert(offsetof(cvr_shm_header_t, dims) == 24, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, id) == 64, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, field_names) == 136, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, generation) == 704, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, writer) == 712, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, readers) == 716, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, reader_pid) == 724, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, slot) == 768, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, prefix) == 1792, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, creator_pid) == 1864, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, block) == 1868, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, nblocks) == 1872, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, group_writer) == 1876, "header layout");
_Static_assert(offsetof(cvr_shm_header_t, group_seq) == 1880, "header layout");
_Static_assert(sizeof(cvr_shm_header_t) == CVR_SHM_HEADER_BYTES, "header layout");
_Static_assert(ATOMIC_LLONG_LOCK_FREE == 2 && ATOMIC_INT_LOCK_FREE == 2,
               "the protocol needs lock-free 32- and 64-bit atomics in shared memory");

/* ---- protocol ------------------------------------------------------------
 * Readers (renders, in the daemon):
 *   g = generation; s = g & 1; readers[s]++; if generation != g: readers[s]--,
 *   retry.  Read slot s for as long as needed; readers[s]-- at the end.
 * Writer (daemon upload, or a co-located simulator through libcvrclient):
 *   1. lock: CAS writer 0 -> own pid.  A holder whose pid no longer exists
 *      (kill(pid, 0) == ESRCH) is dead: its lock is taken over.  Threads of
 *      one process are serialised by the process-local mutex in cvr_shm_t.
 *   2. back = (generation + 1) & 1; set slot[back].dirty = 1 (a slot found
 *      dirty is from a writer that died: all its versions are treated stale);
 *      wait until readers[back] == 0 - at most one render, the last one
 *      started on the previous generation.  If reader_pid is dead (daemon
 *      crashed), its reader counts are void and are reset.
 *   3. write the new arrays into slot[back] (xyz and/or fields).
 *   4. publish: check the written arrays are finite (else abort: nothing is
 *      published, the slot stays dirty, the lock is released); copy every
 *      array that was not written and whose version differs from the front
 *      slot's (so a vertex-only stream never copies fields); recompute bounds
 *      (if xyz was written) and ranges (of written fields), else copy them;
 *      set versions, nfields, generation; dirty = 0; store generation + 1
 *      (seq_cst: this is the publication); release the lock.
 * A publish therefore always updates bounds and field ranges: GET /v1/grids
 * shows them for the new generation with no daemon involvement.
 *
 * Groups (a grid of several blocks, one segment each): every block's
 * generation is its own, so a writer of one block publishes it alone.  A
 * writer of several blocks that must be seen together (one simulation step
 * of every block) takes every block through steps 1-3, then:
 *   4a-4b of every block (validate, copy, bounds and ranges; a failure
 *   aborts them all: nothing published); lock block 0's group_writer (CAS
 *   0 -> own pid, a dead holder taken over; group_seq left odd by one is
 *   made even); group_seq++ (odd); 4c of every block (the generation
 *   stores); group_seq++ (even); unlock.
 * Readers of several blocks (a render): s = group_seq; while s is odd and
 * its writer lives, wait (bounded); pin every block as above; if group_seq
 * != s, unpin all and retry.  The pinned blocks then hold all of every
 * group publish or none of it.  The group lock is held only for the
 * generation stores (no waits inside), so it orders nothing else.
 * Segments are created and deleted only by the daemon (POST/DELETE
 * /v1/grids); clients map existing ones. */

enum {
    CVR_SHM_OK         = 0,
    CVR_SHM_ESYS       = -1,  /* a system call failed (message has errno text) */
    CVR_SHM_EFORMAT    = -2,  /* not a cvr segment, wrong version or size */
    CVR_SHM_ESIZE      = -3,  /* array length does not match the grid */
    CVR_SHM_ENONFINITE = -4,  /* NaN or Inf in an array being published */
    CVR_SHM_EBUSY      = -5,  /* writer lock or back-slot readers not free in time */
    CVR_SHM_ENOTFOUND  = -6,  /* no such segment */
    CVR_SHM_EEXIST     = -7,  /* segment exists (create) */
    CVR_SHM_ELIMIT     = -8,  /* too many fields */
    CVR_SHM_ENOSPC     = -9,  /* shared memory (/dev/shm) full */
    CVR_SHM_EINVAL     = -10, /* bad argument */
    CVR_SHM_EPERM      = -11, /* owned by another user, or writable by others */
};

#define CVR_SHM_MSG_MAX 256

/* A process-local handle on a mapped segment.  The geometry (vertex count,
 * dims, array offsets) is copied out of the header once, when the segment
 * is validated: every array access goes through these copies, so another
 * process writing the header later cannot point reads or writes outside
 * the mapping. */
typedef struct cvr_shm {
    cvr_shm_header_t *hdr;        /* the mapping (segment start) */
    size_t            size;       /* mapped bytes == hdr->segment_bytes */
    int               fd;         /* kept open for fallocate (new fields) */
    pthread_mutex_t   write_mu;   /* serialises this process's writers */
    char              name[160];  /* shm object name, "/cvrd-bluntfin", "/cvrd-wing@2" */
    int64_t           n_vertices; /* validated copies of the header's geometry */
    int32_t           dims[3];
    uint64_t          xyz_off[2];
    uint64_t          field_off[2][CVR_SHM_MAX_FIELDS];
    uint64_t          blank_off;  /* 0: no mask */
    uint32_t          block, nblocks;  /* which block of how many */
} cvr_shm_t;

/* A write in progress (between cvr_shm_write_begin and publish/abort). */
typedef struct cvr_shm_write {
    cvr_shm_t *shm;
    int        back;              /* slot being written */
    uint64_t   base_generation;   /* generation published when the write began */
    uint32_t   nfields;           /* fields the new generation will have */
    int        xyz_touched;
    uint32_t   fields_touched;    /* bit f: field f written */
} cvr_shm_write_t;

/* ---- mapping ------------------------------------------------------------ */

/* Bytes of a segment for n vertices (with/without blank mask). */
uint64_t cvr_shm_segment_bytes(int64_t n_vertices, int with_blank);

/* Check a header against the size of its file: magic, version, header size,
 * dims, every array inside the segment (no arithmetic that can wrap),
 * terminated strings.  0 or CVR_SHM_EFORMAT with msg. */
int cvr_shm_validate(const cvr_shm_header_t *h, uint64_t file_bytes, char *msg, size_t msgsz);

/* Map an existing segment read-write after validating it (a wrong magic,
 * version or size is refused before the full mapping is made).  The object
 * must belong to this process's user and be writable by nobody else
 * (CVR_SHM_EPERM otherwise).  Returns 0 and *out (cvr_shm_unmap frees), or
 * a negative CVR_SHM_E* with msg. */
int cvr_shm_map(const char *name, cvr_shm_t **out, char *msg, size_t msgsz);
void cvr_shm_unmap(cvr_shm_t *s);   /* NULL is a no-op; the segment stays */

/* Read the header of segment `name` without mapping or validating it (the
 * daemon asks whose a refused segment is).  0, or CVR_SHM_ENOTFOUND /
 * CVR_SHM_EFORMAT (shorter than a header) / CVR_SHM_ESYS. */
int cvr_shm_peek(const char *name, cvr_shm_header_t *out, char *msg, size_t msgsz);

/* 1 if h says it was created as block `block` of grid {prefix}{id} (both
 * strings NUL-terminated in the header and equal), else 0.  How a daemon
 * tells its own segments from another daemon's whose prefix extends its
 * own ("/cvrd-" vs "/cvrd-x-"). */
int cvr_shm_is_named(const cvr_shm_header_t *h, const char *prefix, const char *id, int block);

/* The object name of block `block` of grid `id`: "{prefix}{id}" for block
 * 0, "{prefix}{id}@{block}" after ('@' is in no id, so no grid is called
 * that).  Returns 0, or CVR_SHM_EINVAL when it does not fit n bytes. */
int cvr_shm_block_name(const char *prefix, const char *id, int block, char *out, size_t n);

/* Create the segment of block `block` (of nblocks, 1..CVR_SHM_MAX_BLOCKS)
 * of grid {prefix}{id} (named by cvr_shm_block_name) and publish generation 1 from
 * xyz (3n floats; NULL: zeros), fields[f] (n floats each; NULL or a NULL
 * entry: zeros) and blank (n bytes; NULL: no mask).  The sparse file is
 * sized for all fields; pages for the arrays in use are reserved with
 * fallocate so a full /dev/shm is CVR_SHM_ENOSPC here, never SIGBUS later.
 * The segment is built whole under the name {prefix}@new.{id}[@{block}] and then
 * hard-linked to its own name (which fails if that exists: CVR_SHM_EEXIST),
 * so the name never shows a half-made grid; a creator killed midway leaves
 * only the "@new." object, which cvr_shm_reclaim removes.  On failure
 * nothing is left behind. */
int cvr_shm_create(const char *prefix, const char *id, int block, int nblocks, const int32_t dims[3], int nfields,
                   const char (*names)[CVR_SHM_NAME_MAX], const float *xyz,
                   const float *const *fields, const uint8_t *blank, cvr_shm_t **out,
                   char *msg, size_t msgsz);

/* ---- reading (daemon renders) ------------------------------------------- */

/* Take a reader reference on the front slot: returns the slot index and
 * *generation.  Never blocks.  Pair with cvr_shm_read_end. */
int  cvr_shm_read_begin(cvr_shm_t *s, uint64_t *generation);
void cvr_shm_read_end(cvr_shm_t *s, int slot);

/* Arrays of a slot, at the offsets validated when the segment was mapped. */
static inline float *cvr_shm_slot_xyz(const cvr_shm_t *s, int slot)
{
    return (float *)((char *)s->hdr + s->xyz_off[slot & 1]);
}
static inline float *cvr_shm_slot_field(const cvr_shm_t *s, int slot, int f)
{
    return (float *)((char *)s->hdr + s->field_off[slot & 1][(unsigned)f % CVR_SHM_MAX_FIELDS]);
}
static inline const uint8_t *cvr_shm_blank(const cvr_shm_t *s)
{
    return s->blank_off ? (const uint8_t *)s->hdr + s->blank_off : NULL;
}
/* A slot's field count, never more than the arrays there are (the header
 * is shared memory: another process may have written anything there). */
static inline uint32_t cvr_shm_slot_nfields(const cvr_shm_t *s, int slot)
{
    uint32_t n = s->hdr->slot[slot & 1].nfields;
    return n < CVR_SHM_MAX_FIELDS ? n : CVR_SHM_MAX_FIELDS;
}
static inline uint64_t cvr_shm_generation(const cvr_shm_t *s)
{
    return atomic_load(&s->hdr->generation);
}

/* ---- writing (daemon uploads, simulators) ------------------------------- */

/* Steps 1-2 of the protocol: take the lock and wait for the back slot.
 * timeout_ms bounds the whole wait (<= 0: 10 s).  Returns 0 with *w ready,
 * or CVR_SHM_EBUSY (lock held by a live process / a render did not finish in
 * time) with nothing changed. */
int cvr_shm_write_begin(cvr_shm_t *s, cvr_shm_write_t *w, int timeout_ms, char *msg, size_t msgsz);

/* The back slot's xyz (3n floats) / field f (n floats), to be filled; the
 * array is marked written.  Contents on return are unspecified (stale). */
float *cvr_shm_write_xyz(cvr_shm_write_t *w);
float *cvr_shm_write_field(cvr_shm_write_t *w, int f);

/* Add a field named `name` to the new generation (daemon: PUT fields/NEW);
 * returns its index (to pass to cvr_shm_write_field), or CVR_SHM_ELIMIT /
 * CVR_SHM_ENOSPC / CVR_SHM_EINVAL. */
int cvr_shm_write_add_field(cvr_shm_write_t *w, const char *name, char *msg, size_t msgsz);

/* Step 4: validate, publish, unlock.  Returns 0 and *generation (the new
 * one), or CVR_SHM_ENONFINITE with nothing published (write aborted). */
int cvr_shm_write_publish(cvr_shm_write_t *w, uint64_t *generation, char *msg, size_t msgsz);

/* Same, and take a reader reference on the new generation before the lock
 * is released (*slot; pair with cvr_shm_read_end): a render with inline
 * vertices renders exactly the generation it created. */
int cvr_shm_write_publish_read(cvr_shm_write_t *w, uint64_t *generation, int *slot, char *msg,
                               size_t msgsz);

/* Give up a write: nothing is published, the lock is released. */
void cvr_shm_write_abort(cvr_shm_write_t *w);

/* Convenience: the whole protocol for new vertex positions (3n floats),
 * validated before anything is touched. */
int cvr_shm_publish_vertices(cvr_shm_t *s, const float *xyz, int64_t n_floats, int timeout_ms,
                             uint64_t *generation, char *msg, size_t msgsz);

/* Publish the n writes w[0..n) (begun on blocks of one grid, each with
 * cvr_shm_write_begin) as one group (see "Groups" above); anchor is the
 * grid's block 0 segment (it may be one of them; NULL or n == 1: plain
 * publishes).  generations[i] (NULL: not wanted) receives each block's new
 * generation; with read_slots non-NULL a reader reference on each new
 * generation is taken first, as cvr_shm_write_publish_read does.  Returns
 * 0, or CVR_SHM_ENONFINITE / CVR_SHM_EBUSY (the group lock not free within
 * timeout_ms) with nothing published and every write aborted. */
int cvr_shm_group_publish(cvr_shm_t *anchor, cvr_shm_write_t *w, int n, uint64_t *generations, int *read_slots,
                          int timeout_ms, char *msg, size_t msgsz);

/* Pin the front slots of the n blocks shm[0..n) of one grid (shm[0] its
 * block 0) so that no group publish is seen in part: slots[b] (pair each
 * with cvr_shm_read_end), generations[b].  Waits while a group publish is
 * under way, at most timeout_ms in all: then it takes the blocks as they
 * are (a writer stopped in the middle of its generation stores cannot
 * stall renders).  Returns 1 if the set is consistent, 0 if it gave up. */
int cvr_shm_read_begin_blocks(cvr_shm_t *const *shm, int n, int *slots, uint64_t *generations, int timeout_ms);

/* Daemon start-up: clear reader counts left by a crashed daemon and a lock
 * held by a dead process (the group lock too, and a group_seq it left odd);
 * record this process as the reader owner. */
void cvr_shm_recover(cvr_shm_t *s);

/* Daemon start-up (holding the prefix lock): if `name` is a "@new." object
 * of `prefix` (a creation that never finished), unlink it and return 1;
 * else 0. */
int cvr_shm_reclaim(const char *prefix, const char *name);

#endif
