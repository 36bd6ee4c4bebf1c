/* cvr_shm.c - the shared-memory grid protocol of cvr_shm.h, compiled into
 * both the daemon and libcvrclient (plain C11 + POSIX, no cvr core).
 *
 * Segment = header | slot 0 arrays | slot 1 arrays | blank mask; each array
 * page-aligned, each slot sized for CVR_SHM_MAX_FIELDS fields.  The file is
 * sparse; only arrays in use get pages (fallocate), so a 16-field
 * reservation costs nothing until a field is added.  Waits are polls with
 * short sleeps (a writer waits for at most one render, tens of ms), bounded
 * by the caller's timeout; nothing here ever blocks forever.
 */
#include "cvr_shm.h"
#include "cvr_finite.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "cvr_clock.h"

static int fail(int code, char *msg, size_t msgsz, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int fail(int code, char *msg, size_t msgsz, const char *fmt, ...)
{
    if (msg && msgsz) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(msg, msgsz, fmt, ap);
        va_end(ap);
    }
    return code;
}

static uint64_t round_up(uint64_t x) { return (x + CVR_SHM_ALIGN - 1) / CVR_SHM_ALIGN * CVR_SHM_ALIGN; }

static uint64_t xyz_bytes(int64_t n) { return round_up((uint64_t)n * 12u); }
static uint64_t field_bytes(int64_t n) { return round_up((uint64_t)n * 4u); }
static uint64_t slot_bytes(int64_t n) { return xyz_bytes(n) + CVR_SHM_MAX_FIELDS * field_bytes(n); }

uint64_t cvr_shm_segment_bytes(int64_t n, int with_blank)
{
    return CVR_SHM_HEADER_BYTES + 2 * slot_bytes(n) + (with_blank ? round_up((uint64_t)n) : 0);
}

/* Sleep a little longer each round: 20 us .. 1 ms. */
static void backoff(int *round)
{
    if (*round < 4) {
        sched_yield();
    } else {
        long us = 20L << (*round - 4 < 6 ? *round - 4 : 6);
        if (us > 1000) us = 1000;
        struct timespec ts = { 0, us * 1000 };
        nanosleep(&ts, NULL);
    }
    (*round)++;
}

static int pid_dead(uint32_t pid)
{
    return pid != 0 && kill((pid_t)pid, 0) != 0 && errno == ESRCH;
}

/* ---- validation and mapping ---------------------------------------------- */

/* 1 if [off, off + len) lies inside [CVR_SHM_HEADER_BYTES, size) and off is
 * page-aligned; written so that no sum can wrap (off may be anything). */
static int array_fits(uint64_t off, uint64_t len, uint64_t size)
{
    return off % CVR_SHM_ALIGN == 0 && off >= CVR_SHM_HEADER_BYTES && off <= size && len <= size - off;
}

int cvr_shm_validate(const cvr_shm_header_t *h, uint64_t file_bytes, char *msg, size_t msgsz)
{
    if (file_bytes < CVR_SHM_HEADER_BYTES)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "%llu bytes is smaller than a cvr header",
                    (unsigned long long)file_bytes);
    if (h->magic != CVR_SHM_MAGIC)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "bad magic 0x%016llx (not a cvr grid segment, or incomplete)",
                    (unsigned long long)h->magic);
    if (h->version != CVR_SHM_VERSION)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "layout version %u, this build speaks %u", h->version,
                    CVR_SHM_VERSION);
    if (h->header_bytes != CVR_SHM_HEADER_BYTES || h->max_fields != CVR_SHM_MAX_FIELDS)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "header of %u bytes / %u fields, expected %u / %d",
                    h->header_bytes, h->max_fields, CVR_SHM_HEADER_BYTES, CVR_SHM_MAX_FIELDS);
    int64_t n = 1;
    for (int a = 0; a < 3; a++) {
        if (h->dims[a] < 2 || h->dims[a] > (1 << 20))
            return fail(CVR_SHM_EFORMAT, msg, msgsz, "dimension %d = %d is implausible", a, h->dims[a]);
        n *= h->dims[a];
        if (n > (INT64_C(1) << 40))
            return fail(CVR_SHM_EFORMAT, msg, msgsz, "dims multiply to more than 2^40 vertices");
    }
    if (n != h->n_vertices)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "vertex count %lld does not match the dims",
                    (long long)h->n_vertices);
    uint64_t want = cvr_shm_segment_bytes(n, h->blank_offset != 0);
    if (h->segment_bytes != want || file_bytes != want)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "size %llu (header says %llu), expected %llu",
                    (unsigned long long)file_bytes, (unsigned long long)h->segment_bytes,
                    (unsigned long long)want);
    for (int s = 0; s < 2; s++) {
        const cvr_shm_slot_t *sl = &h->slot[s];
        if (sl->nfields > CVR_SHM_MAX_FIELDS)
            return fail(CVR_SHM_EFORMAT, msg, msgsz, "slot %d has %u fields", s, sl->nfields);
        if (!array_fits(sl->xyz_offset, (uint64_t)n * 12, want))
            return fail(CVR_SHM_EFORMAT, msg, msgsz, "slot %d xyz offset %llu out of range", s,
                        (unsigned long long)sl->xyz_offset);
        for (int f = 0; f < CVR_SHM_MAX_FIELDS; f++)
            if (!array_fits(sl->field_offset[f], (uint64_t)n * 4, want))
                return fail(CVR_SHM_EFORMAT, msg, msgsz, "slot %d field %d offset %llu out of range", s, f,
                            (unsigned long long)sl->field_offset[f]);
    }
    if (h->blank_offset && !array_fits(h->blank_offset, (uint64_t)n, want))
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "blank mask offset %llu out of range",
                    (unsigned long long)h->blank_offset);
    uint64_t g = atomic_load(&((cvr_shm_header_t *)h)->generation);
    if (g == 0 || h->slot[g & 1].generation != g)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "published generation %llu has no complete slot",
                    (unsigned long long)g);
    if (memchr(h->id, 0, sizeof h->id) == NULL)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "grid id is not terminated");
    if (h->nblocks < 1 || h->nblocks > CVR_SHM_MAX_BLOCKS || h->block >= h->nblocks)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "block %u of %u blocks is implausible", h->block, h->nblocks);
    if (memchr(h->prefix, 0, sizeof h->prefix) == NULL)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "prefix is not terminated");
    for (int f = 0; f < CVR_SHM_MAX_FIELDS; f++)
        if (memchr(h->field_names[f], 0, CVR_SHM_NAME_MAX) == NULL)
            return fail(CVR_SHM_EFORMAT, msg, msgsz, "field name %d is not terminated", f);
    return 0;
}

int cvr_shm_is_named(const cvr_shm_header_t *h, const char *prefix, const char *id, int block)
{
    return memchr(h->prefix, 0, sizeof h->prefix) && memchr(h->id, 0, sizeof h->id) &&
           !strcmp(h->prefix, prefix) && !strcmp(h->id, id) && block >= 0 && h->block == (uint32_t)block;
}

int cvr_shm_block_name(const char *prefix, const char *id, int block, char *out, size_t n)
{
    int k = block ? snprintf(out, n, "%s%s@%d", prefix, id, block) : snprintf(out, n, "%s%s", prefix, id);
    return k < 0 || (size_t)k >= n ? CVR_SHM_EINVAL : 0;
}

/* A handle on a mapping whose header `h` (a private copy, already
 * validated) describes it: the geometry is taken from h, never again from
 * the shared header. */
static cvr_shm_t *handle_new(const char *name, int fd, void *base, size_t size, const cvr_shm_header_t *h)
{
    cvr_shm_t *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    s->hdr = base;
    s->size = size;
    s->fd = fd;
    s->n_vertices = h->n_vertices;
    memcpy(s->dims, h->dims, sizeof s->dims);
    for (int sl = 0; sl < 2; sl++) {
        s->xyz_off[sl] = h->slot[sl].xyz_offset;
        for (int f = 0; f < CVR_SHM_MAX_FIELDS; f++) s->field_off[sl][f] = h->slot[sl].field_offset[f];
    }
    s->blank_off = h->blank_offset;
    s->block = h->block, s->nblocks = h->nblocks;
    pthread_mutex_init(&s->write_mu, NULL);
    snprintf(s->name, sizeof s->name, "%s", name);
    return s;
}

/* The object must be this user's and writable by nobody else: a segment
 * another user can write could be changed under the daemon at any time. */
static int check_owner(const struct stat *st, char *msg, size_t msgsz)
{
    if (st->st_uid != geteuid())
        return fail(CVR_SHM_EPERM, msg, msgsz, "owned by uid %u, not this process's uid %u",
                    (unsigned)st->st_uid, (unsigned)geteuid());
    if (st->st_mode & (S_IWGRP | S_IWOTH))
        return fail(CVR_SHM_EPERM, msg, msgsz, "mode %03o lets other users write it",
                    (unsigned)(st->st_mode & 0777));
    return 0;
}

int cvr_shm_map(const char *name, cvr_shm_t **out, char *msg, size_t msgsz)
{
    int fd = shm_open(name, O_RDWR, 0);
    if (fd < 0)
        return fail(errno == ENOENT ? CVR_SHM_ENOTFOUND : CVR_SHM_ESYS, msg, msgsz, "%s: %s", name,
                    strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0) {
        int e = errno;
        close(fd);
        return fail(CVR_SHM_ESYS, msg, msgsz, "%s: fstat: %s", name, strerror(e));
    }
    char why[CVR_SHM_MSG_MAX];
    int rc = check_owner(&st, why, sizeof why);
    if (rc) {
        close(fd);
        return fail(rc, msg, msgsz, "%s: %s", name, why);
    }
    /* Look at the header alone first: a foreign or truncated file is never
     * mapped in full. */
    cvr_shm_header_t probe;
    ssize_t got = st.st_size >= (off_t)sizeof probe ? pread(fd, &probe, sizeof probe, 0) : 0;
    rc = got == (ssize_t)sizeof probe
             ? cvr_shm_validate(&probe, (uint64_t)st.st_size, why, sizeof why)
             : fail(CVR_SHM_EFORMAT, why, sizeof why, "%lld bytes is smaller than a cvr header",
                    (long long)st.st_size);
    if (rc) {
        close(fd);
        return fail(rc, msg, msgsz, "%s: %s", name, why);
    }
    void *base = mmap(NULL, (size_t)st.st_size, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (base == MAP_FAILED) {
        int e = errno;
        close(fd);
        return fail(CVR_SHM_ESYS, msg, msgsz, "%s: mmap: %s", name, strerror(e));
    }
    /* Validate once more, a private copy of the live header (the file may
     * have changed since the pread); the handle keeps that copy's geometry,
     * so later writes to the shared header cannot redirect any access. */
    memcpy(&probe, base, sizeof probe);
    if ((rc = cvr_shm_validate(&probe, (uint64_t)st.st_size, why, sizeof why))) {
        munmap(base, (size_t)st.st_size);
        close(fd);
        return fail(rc, msg, msgsz, "%s: %s", name, why);
    }
    cvr_shm_t *s = handle_new(name, fd, base, (size_t)st.st_size, &probe);
    if (!s) {
        munmap(base, (size_t)st.st_size);
        close(fd);
        return fail(CVR_SHM_ESYS, msg, msgsz, "%s: out of memory", name);
    }
    *out = s;
    return 0;
}

int cvr_shm_peek(const char *name, cvr_shm_header_t *out, char *msg, size_t msgsz)
{
    int fd = shm_open(name, O_RDONLY, 0);
    if (fd < 0)
        return fail(errno == ENOENT ? CVR_SHM_ENOTFOUND : CVR_SHM_ESYS, msg, msgsz, "%s: %s", name,
                    strerror(errno));
    ssize_t got = pread(fd, out, sizeof *out, 0);
    close(fd);
    if (got != (ssize_t)sizeof *out)
        return fail(CVR_SHM_EFORMAT, msg, msgsz, "%s: smaller than a cvr header", name);
    return 0;
}

void cvr_shm_unmap(cvr_shm_t *s)
{
    if (!s) return;
    munmap(s->hdr, s->size);
    close(s->fd);
    pthread_mutex_destroy(&s->write_mu);
    free(s);
}

/* Reserve real pages for [off, off+len): ENOSPC now instead of SIGBUS on
 * first touch when /dev/shm is full. */
static int reserve(int fd, uint64_t off, uint64_t len, char *msg, size_t msgsz)
{
    int e = posix_fallocate(fd, (off_t)off, (off_t)len);
    if (e == 0) return 0;
    if (e == ENOSPC || e == EFBIG)
        return fail(CVR_SHM_ENOSPC, msg, msgsz, "shared memory full: cannot reserve %llu bytes",
                    (unsigned long long)len);
    if (e == EOPNOTSUPP || e == EINVAL) return 0; /* filesystem without fallocate: best effort */
    return fail(CVR_SHM_ESYS, msg, msgsz, "fallocate: %s", strerror(e));
}

/* The bounds of n finite vertices: each coordinate's first minimum and first
 * maximum in vertex order (of a -0 and a 0 that tie, the first).  Why 16
 * vertices a step, coordinate k % 3 in lane k: the compiler keeps the 48
 * lanes in vector registers; one chain of compares per coordinate was some
 * 14 cycles a vertex (0.14 ms of every 40k-vertex PUT).  Only a zero bound
 * depends on the order (the sign of the first zero), so it is looked up. */
static void bounds_of(const float *xyz, int64_t n, float b[6])
{
    float lo[48], hi[48];
    for (int k = 0; k < 48; k++) lo[k] = INFINITY, hi[k] = -INFINITY;
    int64_t v = 0;
    for (; v + 16 <= n; v += 16)
        for (int k = 0; k < 48; k++) {
            const float x = xyz[3 * v + k];
            lo[k] = x < lo[k] ? x : lo[k];
            hi[k] = x > hi[k] ? x : hi[k];
        }
    for (; v < n; v++)
        for (int a = 0; a < 3; a++) {
            const float x = xyz[3 * v + a];
            lo[a] = x < lo[a] ? x : lo[a];
            hi[a] = x > hi[a] ? x : hi[a];
        }
    for (int a = 0; a < 3; a++) {
        float l = lo[a], h = hi[a];
        for (int k = a + 3; k < 48; k += 3) l = lo[k] < l ? lo[k] : l, h = hi[k] > h ? hi[k] : h;
        for (int64_t i = 0; (l == 0 || h == 0) && i < n; i++)   /* a zero bound: the first zero's sign */
            if (xyz[3 * i + a] == 0) {
                if (l == 0) l = xyz[3 * i + a];
                if (h == 0) h = xyz[3 * i + a];
                break;
            }
        b[2 * a] = l, b[2 * a + 1] = h;
    }
}

static void range_of(const float *v, int64_t n, float r[2])
{
    float lo = INFINITY, hi = -INFINITY;
    for (int64_t i = 0; i < n; i++) {
        lo = v[i] < lo ? v[i] : lo;
        hi = v[i] > hi ? v[i] : hi;
    }
    if (lo > hi) lo = hi = 0;
    r[0] = lo, r[1] = hi;
}

/* "{prefix}@new.{id}[@{block}]": where a segment is built before it gets
 * its name.  '@' is in neither prefixes nor ids, so this is no grid's
 * name, and it starts with the exact prefix followed by '@', so no other
 * prefix's. */
static void temp_name(const char *prefix, const char *id, int block, char *out, size_t n)
{
    if (block) snprintf(out, n, "%s@new.%s@%d", prefix, id, block);
    else snprintf(out, n, "%s@new.%s", prefix, id);
}

/* Give the complete object `tmp` the name `name`: a hard link in the shm
 * directory, which fails if `name` exists, so two creators (or a creator
 * and an existing grid) never clobber one another.  The temporary name is
 * unlinked either way. */
static int link_into_place(const char *tmp, const char *name, char *msg, size_t msgsz)
{
    char from[256], to[256];
    snprintf(from, sizeof from, "%s%s", CVR_SHM_DIR, tmp);
    snprintf(to, sizeof to, "%s%s", CVR_SHM_DIR, name);
    int rc = link(from, to) == 0 ? 0
             : fail(errno == EEXIST ? CVR_SHM_EEXIST : CVR_SHM_ESYS, msg, msgsz, "%s: %s", name,
                    strerror(errno));
    shm_unlink(tmp);
    return rc;
}

int cvr_shm_create(const char *prefix, const char *id, int block, int nblocks, const int32_t dims[3], int nfields,
                   const char (*names)[CVR_SHM_NAME_MAX], const float *xyz,
                   const float *const *fields, const uint8_t *blank, cvr_shm_t **out,
                   char *msg, size_t msgsz)
{
    if (nfields < 0 || nfields > CVR_SHM_MAX_FIELDS)
        return fail(CVR_SHM_ELIMIT, msg, msgsz, "%d fields exceeds the limit max_fields=%d", nfields,
                    CVR_SHM_MAX_FIELDS);
    if (strlen(id) == 0 || strlen(id) > CVR_SHM_ID_MAX || strchr(id, '/') || strchr(id, '@'))
        return fail(CVR_SHM_EINVAL, msg, msgsz, "bad grid id");
    if (prefix[0] != '/' || strlen(prefix) > CVR_SHM_PREFIX_MAX || strchr(prefix + 1, '/') ||
        strchr(prefix, '@'))
        return fail(CVR_SHM_EINVAL, msg, msgsz, "bad prefix");
    if (nblocks < 1 || nblocks > CVR_SHM_MAX_BLOCKS || block < 0 || block >= nblocks)
        return fail(CVR_SHM_EINVAL, msg, msgsz, "bad block %d of %d", block, nblocks);
    int64_t n = 1;
    for (int a = 0; a < 3; a++) {
        if (dims[a] < 2 || dims[a] > (1 << 20)) return fail(CVR_SHM_EINVAL, msg, msgsz, "bad dims");
        n *= dims[a];
    }
    if (n > (INT64_C(1) << 40)) return fail(CVR_SHM_EINVAL, msg, msgsz, "bad dims");
    for (int f = 0; f < nfields; f++)
        if (names[f][0] == '\0' || memchr(names[f], 0, CVR_SHM_NAME_MAX) == NULL)
            return fail(CVR_SHM_EINVAL, msg, msgsz, "bad field name %d", f);

    char name[160], tmp[176];
    cvr_shm_block_name(prefix, id, block, name, sizeof name);
    temp_name(prefix, id, block, tmp, sizeof tmp);
    /* The name taken already: say so before building anything. */
    struct stat est;
    char path[200];
    snprintf(path, sizeof path, "%s%s", CVR_SHM_DIR, name);
    if (lstat(path, &est) == 0) return fail(CVR_SHM_EEXIST, msg, msgsz, "%s: %s", name, strerror(EEXIST));
    uint64_t size = cvr_shm_segment_bytes(n, blank != NULL);
    /* A "@new." object left by a creator that died is stale: the caller
     * serialises creations of one id, so it is never another's work. */
    shm_unlink(tmp);
    int fd = shm_open(tmp, O_RDWR | O_CREAT | O_EXCL, 0600);
    if (fd < 0) return fail(CVR_SHM_ESYS, msg, msgsz, "%s: %s", tmp, strerror(errno));
    int rc = CVR_SHM_ESYS;
    void *base = MAP_FAILED;
    if (ftruncate(fd, (off_t)size) != 0) {
        rc = fail(errno == ENOSPC ? CVR_SHM_ENOSPC : CVR_SHM_ESYS, msg, msgsz, "%s: ftruncate: %s",
                  name, strerror(errno));
        goto fail;
    }
    /* Offsets: slot s at header + s * slot_bytes; blank after both slots. */
    uint64_t off[2][1 + CVR_SHM_MAX_FIELDS];
    for (int s = 0; s < 2; s++) {
        uint64_t o = CVR_SHM_HEADER_BYTES + (uint64_t)s * slot_bytes(n);
        off[s][0] = o;
        o += xyz_bytes(n);
        for (int f = 0; f < CVR_SHM_MAX_FIELDS; f++, o += field_bytes(n)) off[s][1 + f] = o;
        if ((rc = reserve(fd, off[s][0], xyz_bytes(n), msg, msgsz))) goto fail;
        for (int f = 0; f < nfields; f++)
            if ((rc = reserve(fd, off[s][1 + f], field_bytes(n), msg, msgsz))) goto fail;
    }
    uint64_t blank_off = blank ? CVR_SHM_HEADER_BYTES + 2 * slot_bytes(n) : 0;
    if ((rc = reserve(fd, 0, CVR_SHM_HEADER_BYTES, msg, msgsz))) goto fail;
    if (blank && (rc = reserve(fd, blank_off, round_up((uint64_t)n), msg, msgsz))) goto fail;
    base = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (base == MAP_FAILED) {
        rc = fail(CVR_SHM_ESYS, msg, msgsz, "%s: mmap: %s", name, strerror(errno));
        goto fail;
    }
    cvr_shm_header_t *h = base;
    h->version = CVR_SHM_VERSION;
    h->header_bytes = CVR_SHM_HEADER_BYTES;
    h->segment_bytes = size;
    memcpy(h->dims, dims, sizeof h->dims);
    h->max_fields = CVR_SHM_MAX_FIELDS;
    h->n_vertices = n;
    h->blank_offset = blank_off;
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    h->created_unix_ms = (uint64_t)ts.tv_sec * 1000u + (uint64_t)ts.tv_nsec / 1000000u;
    snprintf(h->id, sizeof h->id, "%s", id);
    snprintf(h->prefix, sizeof h->prefix, "%s", prefix);
    h->creator_pid = (uint32_t)getpid();
    h->block = (uint32_t)block, h->nblocks = (uint32_t)nblocks;
    for (int f = 0; f < nfields; f++) memcpy(h->field_names[f], names[f], CVR_SHM_NAME_MAX);
    for (int s = 0; s < 2; s++) {
        h->slot[s].xyz_offset = off[s][0];
        for (int f = 0; f < CVR_SHM_MAX_FIELDS; f++) h->slot[s].field_offset[f] = off[s][1 + f];
    }
    /* Generation 1 in slot 1; slot 0 is dirty (everything stale) so the
     * first update copies what it does not replace. */
    cvr_shm_slot_t *sl = &h->slot[1];
    char *b = base;
    if (xyz) memcpy(b + off[1][0], xyz, (size_t)n * 12);
    bounds_of((const float *)(b + off[1][0]), n, sl->bounds);
    for (int f = 0; f < nfields; f++) {
        if (fields && fields[f]) memcpy(b + off[1][1 + f], fields[f], (size_t)n * 4);
        range_of((const float *)(b + off[1][1 + f]), n, sl->ranges[f]);
        sl->field_version[f] = 1;
    }
    if (blank) memcpy(b + blank_off, blank, (size_t)n);
    sl->xyz_version = 1;
    sl->nfields = (uint32_t)nfields;
    sl->generation = 1;
    h->slot[0].dirty = 1;
    atomic_store(&h->generation, 1);
    atomic_store(&h->reader_pid, (uint32_t)getpid());
    /* The magic goes last: a segment caught half-made is refused, not used. */
    __atomic_store_n(&h->magic, CVR_SHM_MAGIC, __ATOMIC_SEQ_CST);
    cvr_shm_header_t copy;
    memcpy(&copy, h, sizeof copy);
    cvr_shm_t *s = handle_new(name, fd, base, size, &copy);
    if (!s) {
        rc = fail(CVR_SHM_ESYS, msg, msgsz, "out of memory");
        goto fail;
    }
    if ((rc = link_into_place(tmp, name, msg, msgsz))) {
        cvr_shm_unmap(s);
        return rc;
    }
    *out = s;
    return 0;
fail:
    if (base != MAP_FAILED) munmap(base, size);
    close(fd);
    shm_unlink(tmp);
    return rc;
}

int cvr_shm_reclaim(const char *prefix, const char *name)
{
    size_t n = strlen(prefix);
    if (strncmp(name, prefix, n) != 0 || strncmp(name + n, "@new.", 5) != 0) return 0;
    return shm_unlink(name) == 0;
}

/* ---- readers ------------------------------------------------------------- */

int cvr_shm_read_begin(cvr_shm_t *s, uint64_t *generation)
{
    cvr_shm_header_t *h = s->hdr;
    for (;;) {
        uint64_t g = atomic_load(&h->generation);
        int slot = (int)(g & 1);
        atomic_fetch_add(&h->readers[slot], 1);
        if (atomic_load(&h->generation) == g) {
            *generation = g;
            return slot;
        }
        atomic_fetch_sub(&h->readers[slot], 1); /* a publish slipped in: retry */
    }
}

void cvr_shm_read_end(cvr_shm_t *s, int slot)
{
    /* Never below zero, even if a recovery reset the count meanwhile. */
    uint32_t c = atomic_load(&s->hdr->readers[slot]);
    while (c > 0 && !atomic_compare_exchange_weak(&s->hdr->readers[slot], &c, c - 1)) {
    }
}

/* ---- writers ------------------------------------------------------------- */

static int lock_word(cvr_shm_header_t *h, uint32_t me, double deadline, char *msg, size_t msgsz)
{
    int round = 0;
    for (;;) {
        uint32_t cur = 0;
        if (atomic_compare_exchange_strong(&h->writer, &cur, me)) return 0;
        /* Held by our own pid while we hold the process mutex: a stale lock
         * from an earlier process that had our pid.  Held by a dead pid: the
         * writer crashed.  Either way it is taken over. */
        if ((cur == me || pid_dead(cur)) && atomic_compare_exchange_strong(&h->writer, &cur, me))
            return 0;
        if (cvr_now_ms() > deadline)
            return fail(CVR_SHM_EBUSY, msg, msgsz, "write lock held by process %u", cur);
        backoff(&round);
    }
}

int cvr_shm_write_begin(cvr_shm_t *s, cvr_shm_write_t *w, int timeout_ms, char *msg, size_t msgsz)
{
    cvr_shm_header_t *h = s->hdr;
    double deadline = cvr_now_ms() + (timeout_ms > 0 ? timeout_ms : 10000);
    memset(w, 0, sizeof *w);
    pthread_mutex_lock(&s->write_mu);
    int rc = lock_word(h, (uint32_t)getpid(), deadline, msg, msgsz);
    if (rc) {
        pthread_mutex_unlock(&s->write_mu);
        return rc;
    }
    uint64_t g = atomic_load(&h->generation);
    int back = (int)((g + 1) & 1);
    cvr_shm_slot_t *b = &h->slot[back];
    if (b->dirty) {
        /* A writer died (or aborted) here: nothing in the slot can be trusted. */
        b->xyz_version = 0;
        memset(b->field_version, 0, sizeof b->field_version);
    }
    b->dirty = 1;
    int round = 0;
    while (atomic_load(&h->readers[back]) != 0) {
        /* Checked at once and then every few rounds (not after a fixed
         * number of sleeps: on a starved machine those take long). */
        if (round % 16 == 0 && pid_dead(atomic_load(&h->reader_pid))) {
            atomic_store(&h->readers[0], 0); /* the daemon died; its renders are gone */
            atomic_store(&h->readers[1], 0);
            break;
        }
        if (cvr_now_ms() > deadline) {
            atomic_store(&h->writer, 0);
            pthread_mutex_unlock(&s->write_mu);
            return fail(CVR_SHM_EBUSY, msg, msgsz,
                        "a render of generation %llu still holds the back buffer",
                        (unsigned long long)(g - 1));
        }
        backoff(&round);
    }
    w->shm = s;
    w->back = back;
    w->base_generation = g;
    w->nfields = cvr_shm_slot_nfields(s, (int)(g & 1));
    return 0;
}

float *cvr_shm_write_xyz(cvr_shm_write_t *w)
{
    w->xyz_touched = 1;
    return cvr_shm_slot_xyz(w->shm, w->back);
}

float *cvr_shm_write_field(cvr_shm_write_t *w, int f)
{
    if (f < 0 || (uint32_t)f >= w->nfields) return NULL;
    w->fields_touched |= 1u << f;
    return cvr_shm_slot_field(w->shm, w->back, f);
}

int cvr_shm_write_add_field(cvr_shm_write_t *w, const char *name, char *msg, size_t msgsz)
{
    cvr_shm_t *s = w->shm;
    cvr_shm_header_t *h = s->hdr;
    size_t len = strlen(name);
    if (len == 0 || len >= CVR_SHM_NAME_MAX)
        return fail(CVR_SHM_EINVAL, msg, msgsz, "field name must be 1..%d characters", CVR_SHM_NAME_MAX - 1);
    for (uint32_t f = 0; f < w->nfields; f++)
        if (!strcmp(h->field_names[f], name))
            return fail(CVR_SHM_EINVAL, msg, msgsz, "field '%s' exists", name);
    if (w->nfields >= CVR_SHM_MAX_FIELDS)
        return fail(CVR_SHM_ELIMIT, msg, msgsz, "the grid has %d fields, the limit max_fields=%d",
                    CVR_SHM_MAX_FIELDS, CVR_SHM_MAX_FIELDS);
    int f = (int)w->nfields;
    uint64_t len_bytes = field_bytes(s->n_vertices);
    for (int sl = 0; sl < 2; sl++) {
        int rc = reserve(s->fd, s->field_off[sl][f], len_bytes, msg, msgsz);
        if (rc) return rc;
    }
    /* Name index f is read only by generations with nfields > f, none yet. */
    memset(h->field_names[f], 0, CVR_SHM_NAME_MAX);
    memcpy(h->field_names[f], name, len);
    h->slot[w->back].field_version[f] = 0;
    h->slot[w->back ^ 1].field_version[f] = 0;
    w->nfields++;
    return f;
}

static void write_end(cvr_shm_write_t *w)
{
    atomic_store(&w->shm->hdr->writer, 0);
    pthread_mutex_unlock(&w->shm->write_mu);
    w->shm = NULL;
}

void cvr_shm_write_abort(cvr_shm_write_t *w)
{
    if (!w->shm) return;
    /* The slot stays dirty: the next writer treats it as stale. */
    write_end(w);
}

/* Steps 4a-4b: validate the written arrays (a failure aborts the write),
 * bring the rest of the back slot up to date, describe it.  The slot stays
 * dirty and unpublished until commit. */
static int prepare(cvr_shm_write_t *w, char *msg, size_t msgsz)
{
    cvr_shm_t *s = w->shm;
    cvr_shm_header_t *h = s->hdr;
    int64_t n = s->n_vertices;
    int back = w->back, front = back ^ 1;
    cvr_shm_slot_t *B = &h->slot[back], *F = &h->slot[front];
    /* 4a. validate what was written: a failed publish changes nothing. */
    if (w->xyz_touched) {
        int64_t bad = cvr_first_nonfinite(cvr_shm_slot_xyz(s, back), 3 * n);
        if (bad >= 0) {
            cvr_shm_write_abort(w);
            return fail(CVR_SHM_ENONFINITE, msg, msgsz, "vertex coordinate %lld is not finite",
                        (long long)bad);
        }
    }
    for (uint32_t f = 0; f < w->nfields; f++) {
        if (!(w->fields_touched >> f & 1)) continue;
        int64_t bad = cvr_first_nonfinite(cvr_shm_slot_field(s, back, (int)f), n);
        if (bad >= 0) {
            cvr_shm_write_abort(w);
            return fail(CVR_SHM_ENONFINITE, msg, msgsz, "field '%s' value %lld is not finite",
                        h->field_names[f], (long long)bad);
        }
    }
    /* 4b. bring untouched arrays up to date with the front, by version. */
    uint64_t g = w->base_generation + 1;
    if (w->xyz_touched) {
        bounds_of(cvr_shm_slot_xyz(s, back), n, B->bounds);
        B->xyz_version = g;
    } else {
        if (B->xyz_version != F->xyz_version) {
            memcpy(cvr_shm_slot_xyz(s, back), cvr_shm_slot_xyz(s, front), (size_t)n * 12);
            B->xyz_version = F->xyz_version;
        }
        memcpy(B->bounds, F->bounds, sizeof B->bounds);
    }
    for (uint32_t f = 0; f < w->nfields; f++) {
        if (w->fields_touched >> f & 1) {
            range_of(cvr_shm_slot_field(s, back, (int)f), n, B->ranges[f]);
            B->field_version[f] = g;
        } else {
            if (B->field_version[f] != F->field_version[f]) {
                memcpy(cvr_shm_slot_field(s, back, (int)f), cvr_shm_slot_field(s, front, (int)f),
                       (size_t)n * 4);
                B->field_version[f] = F->field_version[f];
            }
            memcpy(B->ranges[f], F->ranges[f], sizeof B->ranges[f]);
        }
    }
    B->nfields = w->nfields;
    B->generation = g;
    return 0;
}

/* Step 4c: publish the prepared slot and unlock. */
static void commit(cvr_shm_write_t *w, uint64_t *generation, int *read_slot)
{
    cvr_shm_t *s = w->shm;
    cvr_shm_header_t *h = s->hdr;
    const int back = w->back;
    const uint64_t g = w->base_generation + 1;
    h->slot[back].dirty = 0;
    /* A reader reference taken before the publication, while we hold the
     * lock, pins exactly generation g for the caller. */
    if (read_slot) {
        atomic_fetch_add(&h->readers[back], 1);
        *read_slot = back;
    }
    /* 4c. publish (seq_cst store: every write above happens before it). */
    atomic_store(&h->generation, g);
    write_end(w);
    if (generation) *generation = g;
}

static int publish(cvr_shm_write_t *w, uint64_t *generation, int *read_slot, char *msg, size_t msgsz)
{
    int rc = prepare(w, msg, msgsz);
    if (rc) return rc;
    commit(w, generation, read_slot);
    return 0;
}

int cvr_shm_write_publish(cvr_shm_write_t *w, uint64_t *generation, char *msg, size_t msgsz)
{
    return publish(w, generation, NULL, msg, msgsz);
}

int cvr_shm_write_publish_read(cvr_shm_write_t *w, uint64_t *generation, int *slot, char *msg,
                               size_t msgsz)
{
    return publish(w, generation, slot, msg, msgsz);
}

int cvr_shm_publish_vertices(cvr_shm_t *s, const float *xyz, int64_t n_floats, int timeout_ms,
                             uint64_t *generation, char *msg, size_t msgsz)
{
    int64_t n = s->n_vertices;
    if (n_floats != 3 * n)
        return fail(CVR_SHM_ESIZE, msg, msgsz, "%lld floats given, the grid needs 3 x %lld = %lld",
                    (long long)n_floats, (long long)n, (long long)(3 * n));
    int64_t bad = cvr_first_nonfinite(xyz, n_floats);
    if (bad >= 0)
        return fail(CVR_SHM_ENONFINITE, msg, msgsz, "vertex coordinate %lld is not finite", (long long)bad);
    cvr_shm_write_t w;
    int rc = cvr_shm_write_begin(s, &w, timeout_ms, msg, msgsz);
    if (rc) return rc;
    memcpy(cvr_shm_write_xyz(&w), xyz, (size_t)n_floats * 4);
    return cvr_shm_write_publish(&w, generation, msg, msgsz);
}

/* ---- groups: several blocks published together ---------------------------- */

int cvr_shm_group_publish(cvr_shm_t *anchor, cvr_shm_write_t *w, int n, uint64_t *generations, int *read_slots,
                          int timeout_ms, char *msg, size_t msgsz)
{
    int rc = 0;
    for (int i = 0; i < n && !rc; i++) {
        const cvr_shm_t *s = w[i].shm;
        if ((rc = prepare(&w[i], msg, msgsz))) {   /* aborted w[i] */
            for (int k = 0; k < n; k++)
                if (k != i) cvr_shm_write_abort(&w[k]);
            if (n > 1 && msg && msgsz) {   /* say which block */
                char m[CVR_SHM_MSG_MAX];
                snprintf(m, sizeof m, "%s", msg);
                snprintf(msg, msgsz, "block %u: %s", s->block, m);
            }
        }
    }
    if (rc) return rc;
    cvr_shm_header_t *h = anchor && n > 1 ? anchor->hdr : NULL;
    if (h) {
        const uint32_t me = (uint32_t)getpid();
        const double deadline = cvr_now_ms() + (timeout_ms > 0 ? timeout_ms : 10000);
        int round = 0;
        for (;;) {
            uint32_t cur = 0;
            if (atomic_compare_exchange_strong(&h->group_writer, &cur, me)) break;
            /* A dead holder's lock is taken over.  Our own pid may be
             * another thread of ours (the lock is held only for the
             * generation stores): wait for it like for anyone else. */
            if (pid_dead(cur) && atomic_compare_exchange_strong(&h->group_writer, &cur, me)) break;
            if (cvr_now_ms() > deadline) {
                for (int k = 0; k < n; k++) cvr_shm_write_abort(&w[k]);
                return fail(CVR_SHM_EBUSY, msg, msgsz, "group lock held by process %u", cur);
            }
            backoff(&round);
        }
        /* A holder that died between its two increments left it odd. */
        if (atomic_load(&h->group_seq) & 1) atomic_fetch_add(&h->group_seq, 1);
        atomic_fetch_add(&h->group_seq, 1);   /* odd: generation stores under way */
    }
    for (int i = 0; i < n; i++)
        commit(&w[i], generations ? &generations[i] : NULL, read_slots ? &read_slots[i] : NULL);
    if (h) {
        atomic_fetch_add(&h->group_seq, 1);   /* even: the group is whole */
        atomic_store(&h->group_writer, 0);
    }
    return 0;
}

int cvr_shm_read_begin_blocks(cvr_shm_t *const *shm, int n, int *slots, uint64_t *generations, int timeout_ms)
{
    cvr_shm_header_t *h = shm[0]->hdr;
    const double deadline = cvr_now_ms() + (timeout_ms > 0 ? timeout_ms : 1000);
    int round = 0, late = 0;
    uint64_t g;
    for (;;) {
        const uint64_t seq = atomic_load(&h->group_seq);
        if (n > 1 && (seq & 1) && !late) {   /* a group publish under way */
            if (pid_dead(atomic_load(&h->group_writer))) late = 1;   /* it will never finish */
            else if (cvr_now_ms() > deadline) late = 1;
            else {
                backoff(&round);
                continue;
            }
        }
        for (int b = 0; b < n; b++) {
            slots[b] = cvr_shm_read_begin(shm[b], &g);
            if (generations) generations[b] = g;
        }
        if (n < 2 || atomic_load(&h->group_seq) == seq) return !late;
        if (late || cvr_now_ms() > deadline) return 0;   /* keep what we have */
        for (int b = 0; b < n; b++) cvr_shm_read_end(shm[b], slots[b]);
        backoff(&round);
    }
}

void cvr_shm_recover(cvr_shm_t *s)
{
    cvr_shm_header_t *h = s->hdr;
    atomic_store(&h->readers[0], 0);
    atomic_store(&h->readers[1], 0);
    uint32_t wpid = atomic_load(&h->writer);
    if (wpid && (wpid == (uint32_t)getpid() || pid_dead(wpid)))
        atomic_compare_exchange_strong(&h->writer, &wpid, 0);
    uint32_t gpid = atomic_load(&h->group_writer);
    if (gpid && (gpid == (uint32_t)getpid() || pid_dead(gpid)))
        atomic_compare_exchange_strong(&h->group_writer, &gpid, 0);
    uint64_t seq = atomic_load(&h->group_seq);
    if ((seq & 1) && !atomic_load(&h->group_writer))   /* left odd by a writer that died */
        atomic_compare_exchange_strong(&h->group_seq, &seq, seq + 1);
    atomic_store(&h->reader_pid, (uint32_t)getpid());
}
