/* store.c - grids in POSIX shared memory: the id -> segments table, reader
 * references, validated updates, re-attachment at start.
 *
 * A linked list of entries under one mutex (tens of grids).  Each entry owns
 * its blocks' cvr_shm_t (one segment per block, block order) and a
 * reference count (the table holds one, each acquire one more): the
 * mappings go when the count does, so DELETE during a render is safe.
 * Grids refused at start are remembered so a POST of their id can explain
 * the 409 and DELETE can remove them.  The prefix lock is an flock on
 * "{prefix}@lock" ('@' is no id character, so it never collides with a
 * grid).  Every block has its own generation; an update of several blocks
 * is published as a group (cvr_shm_group_publish: block 0's group word)
 * and renders pin all blocks with cvr_shm_read_begin_blocks, so a render
 * sees all of an update or none of it - the daemon's own updates and a
 * simulator's alike.  The lock per grid (pub) adds one thing: an update
 * that pins its new generation for a render (inline vertices) pins the
 * blocks it did not write in the same step, holding it exclusively.
 * Each entry also keeps a few memos of where its blocks' faces are shared
 * (cvr_store_shared), per version of the vertices and set of walls, freed
 * with the entry.
 */
#include "store.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "cvr_shm.h"
#include "log.h"
#include "ident.h"

_Static_assert(CVR_SHM_MAX_FIELDS == CVR_MAX_FIELDS, "shm and core agree on the field count");
_Static_assert(CVR_SHM_NAME_MAX == CVR_FIELD_NAME_MAX, "shm and core agree on field names");

/* The shared face cells (cvr_blocks_shared) of one version of a grid's
 * vertices for one set of wanted faces: per block, the xyz_version of the
 * slot it was found on (proto/cvr_shm.h: the generation that wrote those
 * positions; a field update keeps it), and want. */
typedef struct memo {
    int           refs;                    /* under the entry's memo_mu: its list one, each ref using it one */
    uint64_t      used;                    /* the entry's memo_tick when last found */
    uint64_t      xyz[CVR_MAX_BLOCKS];
    uint8_t       want[CVR_MAX_BLOCKS];
    struct memo  *next;
    cvr_shared_t  sh[];                    /* nblocks, rest bits owned */
} memo_t;

/* Memos kept per grid: a few clients' wall sets on the current vertices. */
#define MEMO_MAX 4

typedef struct entry {
    char             id[CVR_ID_MAX + 1];
    int              nblocks;      /* 0 for a grid refused at start */
    cvr_shm_t      **shm;          /* nblocks segments, in block order */
    char             refused[CVR_SHM_MSG_MAX];
    pthread_rwlock_t pub;          /* see the banner */
    atomic_int       refs;
    pthread_mutex_t  memo_mu;      /* memos, memo_tick, every memo's refs */
    memo_t          *memos;        /* at most MEMO_MAX */
    uint64_t         memo_tick;
    struct entry    *next;
} entry_t;

/* How long a render waits for a simulator's group publish to finish (its
 * generation stores: microseconds) before it takes the blocks as they are. */
#define GROUP_WAIT_MS 1000

struct cvr_store {
    pthread_mutex_t mu;
    char            prefix[100];
    int             lock_fd;
    int             timeout_ms;
    entry_t        *head;
};

/* ---- codes, entries, names --------------------------------------------- */

static int map_shm_error(int rc)
{
    switch (rc) {
    case CVR_SHM_EFORMAT: return CVR_EVERSION;
    case CVR_SHM_ESIZE: return CVR_ESIZE;
    case CVR_SHM_ENONFINITE: return CVR_ENONFINITE;
    case CVR_SHM_EBUSY: return CVR_EBUSY;
    case CVR_SHM_ENOTFOUND: return CVR_ENOTFOUND;
    case CVR_SHM_EEXIST: return CVR_EEXIST;
    case CVR_SHM_ELIMIT: return CVR_ELIMIT;
    case CVR_SHM_ENOSPC: return CVR_ENOMEM;
    case CVR_SHM_EINVAL: return CVR_EINVAL;
    case CVR_SHM_EPERM: return CVR_EFORBIDDEN;
    default: return CVR_EIO;
    }
}

/* The object name of block b of grid id. */
static void shm_name(const cvr_store_t *st, const char *id, int b, char *out, size_t n)
{
    if (cvr_shm_block_name(st->prefix, id, b, out, n)) out[0] = '\0';
}

static void memo_free(memo_t *m, int nblocks)
{
    cvr_shared_free(m->sh, nblocks);
    free(m);
}

/* Drop one reference to m (the list's or a ref's). */
static void memo_unref(entry_t *e, memo_t *m)
{
    pthread_mutex_lock(&e->memo_mu);
    const int last = --m->refs == 0;
    pthread_mutex_unlock(&e->memo_mu);
    if (last) memo_free(m, e->nblocks);
}

static void entry_unref(entry_t *e)
{
    if (atomic_fetch_sub(&e->refs, 1) == 1) {
        while (e->memos) {   /* no ref is left to hold one */
            memo_t *m = e->memos;
            e->memos = m->next;
            memo_free(m, e->nblocks);
        }
        pthread_mutex_destroy(&e->memo_mu);
        for (int b = 0; b < e->nblocks; b++) cvr_shm_unmap(e->shm[b]);
        free(e->shm);
        pthread_rwlock_destroy(&e->pub);
        free(e);
    }
}

/* Under st->mu. */
static entry_t *find_locked(cvr_store_t *st, const char *id)
{
    for (entry_t *e = st->head; e; e = e->next)
        if (!strcmp(e->id, id)) return e;
    return NULL;
}

/* Live entry with a reference taken, or NULL. */
static entry_t *get(cvr_store_t *st, const char *id)
{
    pthread_mutex_lock(&st->mu);
    entry_t *e = find_locked(st, id);
    if (e && !e->nblocks) e = NULL;
    if (e) atomic_fetch_add(&e->refs, 1);
    pthread_mutex_unlock(&st->mu);
    return e;
}

static int not_found(const char *id, cvr_err_t *err)
{
    return cvr_err_set(err, CVR_ENOTFOUND, "id", "no grid '%s'", id);
}

static void insert_locked(cvr_store_t *st, entry_t *e)
{
    entry_t **p = &st->head;
    while (*p && strcmp((*p)->id, e->id) < 0) p = &(*p)->next;
    e->next = *p;
    *p = e;
}

/* An entry owning shm[0..nblocks) (the array too); nblocks 0: refused. */
static entry_t *entry_new(const char *id, int nblocks, cvr_shm_t **shm)
{
    entry_t *e = calloc(1, sizeof *e);
    if (!e) return NULL;
    snprintf(e->id, sizeof e->id, "%s", id);
    e->nblocks = nblocks;
    e->shm = shm;
    pthread_rwlock_init(&e->pub, NULL);
    pthread_mutex_init(&e->memo_mu, NULL);
    atomic_init(&e->refs, 1);
    return e;
}

/* The grid's generation: 1 + the sum over its blocks of (generation - 1). */
static uint64_t grid_generation(const entry_t *e)
{
    uint64_t g = 1;
    for (int b = 0; b < e->nblocks; b++) g += cvr_shm_generation(e->shm[b]) - 1;
    return g;
}

/* ---- open / close ------------------------------------------------------ */

/* Whether the segment `name` belongs to this store as block b of grid id:
 * only a header that says it was created so does.  A daemon whose prefix
 * extends ours ("/cvrd-x-" vs our "/cvrd-") names its grid "foo"
 * "/cvrd-x-foo", which we would otherwise take for our grid "x-foo". */
static int peek_is_ours(const cvr_store_t *st, const char *name, const char *id, int b)
{
    cvr_shm_header_t h;
    return cvr_shm_peek(name, &h, NULL, 0) == 0 && cvr_shm_is_named(&h, st->prefix, id, b);
}

/* "{id}@{b}" (b 1..CVR_MAX_BLOCKS-1): the block number, id copied; else 0. */
static int block_of(const char *rest, char *id, size_t idsz)
{
    const char *at = strchr(rest, '@');
    if (!at || at == rest || (size_t)(at - rest) >= idsz || !at[1] || (at[1] == '0')) return 0;
    long b = 0;
    for (const char *p = at + 1; *p; p++) {
        if (*p < '0' || *p > '9' || b > CVR_MAX_BLOCKS) return 0;
        b = 10 * b + (*p - '0');
    }
    if (b < 1 || b >= CVR_MAX_BLOCKS) return 0;
    memcpy(id, rest, (size_t)(at - rest));
    id[at - rest] = '\0';
    cvr_err_t e;
    return cvr_check_id(id, "id", &e) == 0 ? (int)b : 0;
}

/* Map blocks 1.. of grid id whose block 0 is s0: each must be ours, one of
 * the same count, with block 0's fields.  Returns the array (block 0
 * first) or NULL with why. */
static cvr_shm_t **attach_blocks(cvr_store_t *st, const char *id, cvr_shm_t *s0, char *why, size_t whysz)
{
    const int n = (int)s0->nblocks;
    cvr_shm_t **shm = calloc((size_t)n, sizeof *shm);
    if (!shm) {
        snprintf(why, whysz, "out of memory");
        return NULL;
    }
    shm[0] = s0;
    for (int b = 1; b < n; b++) {
        char name[200], w[CVR_SHM_MSG_MAX];
        shm_name(st, id, b, name, sizeof name);
        int rc = cvr_shm_map(name, &shm[b], w, sizeof w);
        if (!rc && (!cvr_shm_is_named(shm[b]->hdr, st->prefix, id, b) || shm[b]->nblocks != s0->nblocks))
            rc = 1, snprintf(w, sizeof w, "%.160s: not block %d of %d of grid '%s'", name, b, n, id);
        if (!rc) {   /* the same fields, in the same order */
            const uint64_t g0 = cvr_shm_generation(s0), g = cvr_shm_generation(shm[b]);
            uint32_t nf = cvr_shm_slot_nfields(s0, (int)(g0 & 1));
            if (cvr_shm_slot_nfields(shm[b], (int)(g & 1)) != nf ||
                memcmp(shm[b]->hdr->field_names, s0->hdr->field_names, nf * CVR_SHM_NAME_MAX))
                rc = 1, snprintf(w, sizeof w, "%.160s: its fields differ from block 0's", name);
        }
        if (rc) {
            snprintf(why, whysz, "block %d: %.200s", b, w);
            for (int k = 1; k <= b; k++) cvr_shm_unmap(shm[k]);
            free(shm);
            return NULL;
        }
    }
    return shm;
}

/* The names under the prefix, read first: blocks are grouped by grid, and
 * readdir's order is arbitrary. */
typedef struct names {
    char (*v)[256];
    int  n, cap;
} names_t;

static void attach_all(cvr_store_t *st)
{
    DIR *d = opendir(CVR_SHM_DIR);
    if (!d) {
        cvr_log(CVR_LOG_WARN, "cannot scan %s for grids: %s", CVR_SHM_DIR, strerror(errno));
        return;
    }
    const char *pfx = st->prefix + 1;   /* without the leading '/' */
    size_t plen = strlen(pfx);
    names_t nm = { 0 };
    struct dirent *de;
    while ((de = readdir(d))) {
        if (strncmp(de->d_name, pfx, plen) != 0 || strlen(de->d_name) > 250) continue;
        if (nm.n == nm.cap) {
            int cap = nm.cap ? 2 * nm.cap : 64;
            char (*v)[256] = realloc(nm.v, (size_t)cap * sizeof *v);
            if (!v) break;
            nm.v = v, nm.cap = cap;
        }
        snprintf(nm.v[nm.n++], 256, "/%s", de->d_name);
    }
    closedir(d);
    /* Grids: block 0 is the object named as the grid. */
    for (int i = 0; i < nm.n; i++) {
        const char *name = nm.v[i], *id = name + 1 + plen;
        if (!strcmp(id, "@lock")) continue;
        if (cvr_shm_reclaim(st->prefix, name)) {
            cvr_log(CVR_LOG_WARN, "removed %s: a grid creation that never finished (daemon killed)", name);
            continue;
        }
        if (strchr(id, '@')) continue;   /* a block after the first, or not ours: below */
        cvr_err_t e;
        if (cvr_check_id(id, "id", &e) != 0) {
            cvr_log(CVR_LOG_DEBUG, "ignoring shared-memory object %s: '%s' is not a grid id", name, id);
            continue;
        }
        cvr_shm_t *shm = NULL, **blocks = NULL;
        char why[CVR_SHM_MSG_MAX];
        int rc = cvr_shm_map(name, &shm, why, sizeof why);
        int ours = rc == 0 ? cvr_shm_is_named(shm->hdr, st->prefix, id, 0)
                           : rc == CVR_SHM_EFORMAT && peek_is_ours(st, name, id, 0);
        if (!ours) {
            /* Another daemon's grid, or nothing we can tell is ours: it is
             * neither listed nor ever deleted. */
            cvr_log(rc == 0 ? CVR_LOG_DEBUG : CVR_LOG_WARN,
                    "ignoring shared-memory object %s: not a grid of prefix %s%s%s", name, st->prefix,
                    rc ? " - " : "", rc ? why : "");
            cvr_shm_unmap(shm);
            continue;
        }
        if (!rc && !(blocks = attach_blocks(st, id, shm, why, sizeof why))) {
            cvr_shm_unmap(shm);
            rc = CVR_SHM_EFORMAT;
        }
        entry_t *en = entry_new(id, rc ? 0 : (int)shm->nblocks, blocks);
        if (!en) {
            if (blocks)
                for (uint32_t b = 0; b < shm->nblocks; b++) cvr_shm_unmap(blocks[b]);
            free(blocks);
            continue;
        }
        if (rc) {
            snprintf(en->refused, sizeof en->refused, "%s", why);
            cvr_log(CVR_LOG_WARN, "refusing shared-memory segment %s (not mapped; DELETE /v1/grids/%s removes it)",
                    why, id);
        } else {
            for (int b = 0; b < en->nblocks; b++) cvr_shm_recover(blocks[b]);
            if (en->nblocks == 1)
                cvr_log(CVR_LOG_INFO, "re-attached grid '%s' (%s, generation %llu)", id, name,
                        (unsigned long long)grid_generation(en));
            else
                cvr_log(CVR_LOG_INFO, "re-attached grid '%s' (%d blocks, %s..., generation %llu)", id, en->nblocks,
                        name, (unsigned long long)grid_generation(en));
        }
        insert_locked(st, en);
    }
    /* Blocks after the first of no grid here (a creation or deletion the
     * daemon did not finish), or beyond their grid's count: ours by their
     * header, so removed. */
    for (int i = 0; i < nm.n; i++) {
        const char *name = nm.v[i];
        char id[CVR_ID_MAX + 1];
        int b = block_of(name + 1 + plen, id, sizeof id);
        if (!b) continue;
        const entry_t *en = find_locked(st, id);
        if ((en && (b < en->nblocks || !en->nblocks)) || !peek_is_ours(st, name, id, b)) continue;
        if (shm_unlink(name) == 0)
            cvr_log(CVR_LOG_WARN, "removed %s: block %d of grid '%s', which does not have it (a creation or "
                    "deletion that never finished)", name, b, id);
    }
    free(nm.v);
}

int cvr_store_open(const char *prefix, int write_timeout_ms, cvr_store_t **out, cvr_err_t *err)
{
    size_t plen = strlen(prefix);
    if (plen < 2 || plen > 64 || prefix[0] != '/' || strchr(prefix + 1, '/'))
        return cvr_err_set(err, CVR_EINVAL, "shm-prefix",
                           "--shm-prefix '%s' must be '/' followed by 1..63 characters without '/'",
                           prefix);
    for (size_t i = 1; i < plen; i++)
        if ((unsigned char)prefix[i] < 0x21 || prefix[i] == '@')
            return cvr_err_set(err, CVR_EINVAL, "shm-prefix",
                               "--shm-prefix '%s' may not contain spaces, controls or '@'", prefix);
    cvr_store_t *st = calloc(1, sizeof *st);
    if (!st) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    pthread_mutex_init(&st->mu, NULL);
    snprintf(st->prefix, sizeof st->prefix, "%s", prefix);
    st->timeout_ms = write_timeout_ms > 0 ? write_timeout_ms : 20000;
    char lockname[128];
    snprintf(lockname, sizeof lockname, "%s@lock", prefix);
    st->lock_fd = shm_open(lockname, O_RDWR | O_CREAT, 0600);
    if (st->lock_fd < 0) {
        int e = errno;
        pthread_mutex_destroy(&st->mu);
        free(st);
        return cvr_err_set(err, CVR_EIO, "shm-prefix", "cannot create %s: %s", lockname, strerror(e));
    }
    if (flock(st->lock_fd, LOCK_EX | LOCK_NB) != 0) {
        close(st->lock_fd);
        pthread_mutex_destroy(&st->mu);
        free(st);
        return cvr_err_set(err, CVR_EBUSY, "shm-prefix",
                           "another cvrd already serves the shared-memory prefix %s", prefix);
    }
    /* The lock object holds the pid of the daemon serving the prefix
     * (for a person looking at /dev/shm; the flock is what counts). */
    if (ftruncate(st->lock_fd, 0) == 0) dprintf(st->lock_fd, "%d\n", (int)getpid());
    attach_all(st);
    *out = st;
    return 0;
}

void cvr_store_close(cvr_store_t *st)
{
    if (!st) return;
    pthread_mutex_lock(&st->mu);
    entry_t *e = st->head;
    st->head = NULL;
    pthread_mutex_unlock(&st->mu);
    while (e) {
        entry_t *next = e->next;
        entry_unref(e);
        e = next;
    }
    close(st->lock_fd);   /* the lock object stays: it is reused, never data */
    pthread_mutex_destroy(&st->mu);
    free(st);
}

int cvr_store_exists(cvr_store_t *st, const char *id)
{
    pthread_mutex_lock(&st->mu);
    entry_t *e = find_locked(st, id);
    int ok = e && e->nblocks;
    pthread_mutex_unlock(&st->mu);
    return ok;
}

/* ---- create / delete --------------------------------------------------- */

/* 1 if the object called `name` is the file open as fd. */
static int same_object(const char *name, int fd)
{
    char path[256];
    struct stat a, b;
    snprintf(path, sizeof path, "%s%s", CVR_SHM_DIR, name);
    return stat(path, &a) == 0 && fstat(fd, &b) == 0 && a.st_dev == b.st_dev && a.st_ino == b.st_ino;
}

/* One block's arrays for creation: NULL members are zeros / no mask. */
typedef struct block_src {
    int32_t        dims[3];
    const float   *xyz;
    const float   *fields[CVR_MAX_FIELDS];
    const uint8_t *blank;
} block_src_t;

static int create_common(cvr_store_t *st, const char *id, int nblocks, const block_src_t *bs, int nfields,
                         const char (*names)[CVR_FIELD_NAME_MAX], cvr_err_t *err)
{
    char name[200], why[CVR_SHM_MSG_MAX];
    shm_name(st, id, 0, name, sizeof name);
    cvr_shm_t **shm = calloc((size_t)nblocks, sizeof *shm);
    if (!shm) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    pthread_mutex_lock(&st->mu);
    entry_t *old = find_locked(st, id);
    if (old) {
        int rc = old->nblocks ? cvr_err_set(err, CVR_EEXIST, "id", "grid '%s' already exists", id)
                              : cvr_err_set(err, CVR_EEXIST, "id",
                                            "a shared-memory segment %s exists but was refused at start "
                                            "(%s); DELETE /v1/grids/%s removes it",
                                            name, old->refused, id);
        pthread_mutex_unlock(&st->mu);
        free(shm);
        return rc;
    }
    /* Creation happens under the table lock: two POSTs of one id cannot
     * race, and a grid is visible only once complete.  Block 0, the
     * object named as the grid, is made last (and unlinked first on
     * DELETE): a daemon killed in between leaves only blocks of no grid,
     * which the next start removes. */
    int rc = 0, b;
    for (b = nblocks - 1; b >= 0 && !rc; b--) {
        rc = cvr_shm_create(st->prefix, id, b, nblocks, bs[b].dims, nfields, (const char (*)[CVR_SHM_NAME_MAX])names,
                            bs[b].xyz, bs[b].fields, bs[b].blank, &shm[b], why, sizeof why);
        if (rc) shm_name(st, id, b, name, sizeof name);
    }
    if (!rc) {
        entry_t *e = entry_new(id, nblocks, shm);
        if (e) {
            insert_locked(st, e);
            pthread_mutex_unlock(&st->mu);
            return 0;
        }
        rc = CVR_SHM_ESYS;
        snprintf(why, sizeof why, "out of memory");
    }
    for (int k = 0; k < nblocks; k++)   /* the blocks made so far go again */
        if (shm[k]) {
            char nk[200];
            shm_name(st, id, k, nk, sizeof nk);
            cvr_shm_unmap(shm[k]);
            shm_unlink(nk);
        }
    pthread_mutex_unlock(&st->mu);
    free(shm);
    if (rc == CVR_SHM_EEXIST)
        return cvr_err_set(err, CVR_EEXIST, "id", "a shared-memory segment %s already exists (another process?)",
                           name);
    return cvr_err_set(err, map_shm_error(rc), "", "cannot create grid '%s': %s", id, why);
}

int cvr_store_create(cvr_store_t *st, const char *id, const cvr_blocks_t *g, cvr_err_t *err)
{
    char names[CVR_MAX_FIELDS][CVR_FIELD_NAME_MAX];
    memset(names, 0, sizeof names);
    if (g->n < 1 || g->n > CVR_MAX_BLOCKS)
        return cvr_err_set(err, CVR_ELIMIT, "blocks", "%d blocks: a grid has 1..%d (limit max_blocks=%d)", g->n,
                           CVR_MAX_BLOCKS, CVR_MAX_BLOCKS);
    if (g->nfields > CVR_MAX_FIELDS)
        return cvr_err_set(err, CVR_ELIMIT, "fields", "grid has more than max_fields=%d fields", CVR_MAX_FIELDS);
    for (int f = 0; f < g->nfields; f++) snprintf(names[f], sizeof names[f], "%s", g->b[0]->fields[f].name);
    block_src_t *bs = calloc((size_t)g->n, sizeof *bs);
    if (!bs) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    for (int b = 0; b < g->n; b++) {
        const cvr_grid_t *k = g->b[b];
        /* Sources may hold non-finite values (a PLOT3D file with NaN): they
         * are data, and would poison bounds; refuse them as an upload would be. */
        int64_t bad;
        if (!cvr_all_finite(k->xyz, 3 * k->n_vertices, &bad)) {
            free(bs);
            return g->n == 1 ? cvr_err_set(err, CVR_ENONFINITE, "", "vertex coordinate %lld is not finite", (long long)bad)
                             : cvr_err_set(err, CVR_ENONFINITE, "", "block %d: vertex coordinate %lld is not finite", b,
                                           (long long)bad);
        }
        memcpy(bs[b].dims, k->dims, sizeof bs[b].dims);
        bs[b].xyz = k->xyz, bs[b].blank = k->blank;
        for (int f = 0; f < g->nfields; f++) bs[b].fields[f] = k->fields[f].values;
    }
    int rc = create_common(st, id, g->n, bs, g->nfields, (const char (*)[CVR_FIELD_NAME_MAX])names, err);
    free(bs);
    return rc;
}

int cvr_store_create_empty(cvr_store_t *st, const char *id, int nblocks, const int32_t (*dims)[3], int nfields,
                           const char (*names)[CVR_FIELD_NAME_MAX], cvr_err_t *err)
{
    if (nblocks < 1 || nblocks > CVR_MAX_BLOCKS)
        return cvr_err_set(err, CVR_ELIMIT, "blocks", "%d blocks: a grid has 1..%d (limit max_blocks=%d)", nblocks,
                           CVR_MAX_BLOCKS, CVR_MAX_BLOCKS);
    block_src_t *bs = calloc((size_t)nblocks, sizeof *bs);
    if (!bs) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    for (int b = 0; b < nblocks; b++) memcpy(bs[b].dims, dims[b], sizeof bs[b].dims);
    int rc = create_common(st, id, nblocks, bs, nfields, names, err);
    free(bs);
    return rc;
}

int cvr_store_delete(cvr_store_t *st, const char *id, cvr_err_t *err)
{
    pthread_mutex_lock(&st->mu);
    entry_t **p = &st->head;
    while (*p && strcmp((*p)->id, id) != 0) p = &(*p)->next;
    entry_t *e = *p;
    if (!e) {
        pthread_mutex_unlock(&st->mu);
        return not_found(id, err);
    }
    *p = e->next;
    /* Block 0 first: the grid's name goes, then its other blocks.  A name
     * is unlinked only while it still is this grid's object: one that
     * replaced it behind our back (removed and re-created by someone else)
     * is not ours to remove.  A refused grid: whatever blocks of it are
     * there by their headers. */
    int rc = 0, saved = 0;
    char name[200], bad[200] = "";
    const int nb = e->nblocks ? e->nblocks : CVR_MAX_BLOCKS;
    for (int b = 0; b < nb; b++) {
        shm_name(st, id, b, name, sizeof name);
        if (e->nblocks ? same_object(name, e->shm[b]->fd) : peek_is_ours(st, name, id, b)) {
            if (shm_unlink(name) != 0 && errno != ENOENT && !rc) {
                rc = -1, saved = errno;
                snprintf(bad, sizeof bad, "%s", name);
            }
        }
    }
    pthread_mutex_unlock(&st->mu);
    entry_unref(e);   /* unmapped now, or when the last render releases it */
    if (rc) return cvr_err_set(err, CVR_EIO, "", "shm_unlink %s: %s", bad, strerror(saved));
    return 0;
}

/* ---- info -------------------------------------------------------------- */

static uint64_t allocated(const cvr_shm_t *s)
{
    struct stat stt;
    return fstat(s->fd, &stt) == 0 ? (uint64_t)stt.st_blocks * 512u : s->size;
}

static int fill_info(cvr_store_t *st, entry_t *e, cvr_store_info_t *o, cvr_err_t *err)
{
    memset(o, 0, sizeof *o);
    o->blocks = calloc((size_t)e->nblocks, sizeof *o->blocks);
    if (!o->blocks) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    o->nblocks = e->nblocks;
    snprintf(o->id, sizeof o->id, "%s", e->id);
    shm_name(st, e->id, 0, o->shm, sizeof o->shm);
    memcpy(o->dims, e->shm[0]->dims, sizeof o->dims);
    float b6[6] = { INFINITY, -INFINITY, INFINITY, -INFINITY, INFINITY, -INFINITY };
    o->generation = 1;
    /* Every block pinned together (as a render pins them), so the numbers
     * are of one generation of each. */
    int *slots = calloc((size_t)e->nblocks, sizeof *slots);
    uint64_t *gens = calloc((size_t)e->nblocks, sizeof *gens);
    if (!slots || !gens) {
        free(slots), free(gens), free(o->blocks);
        o->blocks = NULL;
        return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    }
    pthread_rwlock_rdlock(&e->pub);
    cvr_shm_read_begin_blocks(e->shm, e->nblocks, slots, gens, GROUP_WAIT_MS);
    pthread_rwlock_unlock(&e->pub);
    for (int b = 0; b < e->nblocks; b++) {
        cvr_shm_t *s = e->shm[b];
        cvr_store_block_info_t *k = &o->blocks[b];
        const uint64_t g = gens[b];
        const int slot = slots[b];
        const cvr_shm_slot_t *sl = &s->hdr->slot[slot];
        shm_name(st, e->id, b, k->shm, sizeof k->shm);
        memcpy(k->dims, s->dims, sizeof k->dims);
        k->n_vertices = s->n_vertices;
        memcpy(k->bounds, sl->bounds, sizeof k->bounds);
        k->generation = g;
        k->has_blank = s->blank_off != 0;
        if (b == 0) {
            o->nfields = (int)cvr_shm_slot_nfields(s, slot);
            for (int f = 0; f < o->nfields; f++) {
                memcpy(o->names[f], s->hdr->field_names[f], CVR_FIELD_NAME_MAX);
                o->names[f][CVR_FIELD_NAME_MAX - 1] = '\0';
                o->ranges[f][0] = INFINITY, o->ranges[f][1] = -INFINITY;
            }
        }
        for (int f = 0; f < o->nfields; f++) {
            o->ranges[f][0] = fminf(o->ranges[f][0], sl->ranges[f][0]);
            o->ranges[f][1] = fmaxf(o->ranges[f][1], sl->ranges[f][1]);
        }
        for (int a = 0; a < 6; a++) b6[a] = a % 2 ? fmaxf(b6[a], sl->bounds[a]) : fminf(b6[a], sl->bounds[a]);
        cvr_shm_read_end(s, slot);
        k->bytes = allocated(s);
        o->generation += g - 1;
        o->n_vertices += k->n_vertices;
        o->bytes += k->bytes;
        o->has_blank |= k->has_blank;
    }
    free(slots), free(gens);
    memcpy(o->bounds, b6, sizeof b6);
    return 0;
}

void cvr_store_info_free(cvr_store_info_t *info)
{
    if (!info) return;
    free(info->blocks);
    info->blocks = NULL;
    info->nblocks = 0;
}

void cvr_store_list_free(cvr_store_info_t *infos, int count)
{
    for (int i = 0; infos && i < count; i++) cvr_store_info_free(&infos[i]);
    free(infos);
}

int cvr_store_info(cvr_store_t *st, const char *id, cvr_store_info_t *out, cvr_err_t *err)
{
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    int rc = fill_info(st, e, out, err);
    entry_unref(e);
    return rc;
}

int cvr_store_list(cvr_store_t *st, cvr_store_info_t **out, int *count, cvr_err_t *err)
{
    pthread_mutex_lock(&st->mu);
    int n = 0;
    for (entry_t *e = st->head; e; e = e->next) n += e->nblocks != 0;
    entry_t **es = calloc((size_t)n + 1, sizeof *es);
    cvr_store_info_t *infos = calloc((size_t)n + 1, sizeof *infos);
    if (!es || !infos) {
        pthread_mutex_unlock(&st->mu);
        free(es);
        free(infos);
        return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    }
    int i = 0;
    for (entry_t *e = st->head; e; e = e->next)
        if (e->nblocks) {
            atomic_fetch_add(&e->refs, 1);
            es[i++] = e;
        }
    pthread_mutex_unlock(&st->mu);
    int rc = 0;
    for (i = 0; i < n; i++) {
        if (!rc) rc = fill_info(st, es[i], &infos[i], err);
        entry_unref(es[i]);
    }
    free(es);
    if (rc) {
        cvr_store_list_free(infos, n);
        return rc;
    }
    *out = infos;
    *count = n;
    return 0;
}

void cvr_store_totals(cvr_store_t *st, int *grids, uint64_t *bytes)
{
    int n = 0;
    uint64_t b = 0;
    pthread_mutex_lock(&st->mu);
    for (entry_t *e = st->head; e; e = e->next) {
        if (!e->nblocks) continue;
        n++;
        for (int k = 0; k < e->nblocks; k++) b += allocated(e->shm[k]);
    }
    pthread_mutex_unlock(&st->mu);
    *grids = n;
    *bytes = b;
}

/* ---- readers ----------------------------------------------------------- */

static void build_view(cvr_shm_t *s, int slot, uint64_t gen, cvr_grid_t *g)
{
    cvr_shm_header_t *h = s->hdr;
    const cvr_shm_slot_t *sl = &h->slot[slot];
    memset(g, 0, sizeof *g);
    memcpy(g->dims, s->dims, sizeof g->dims);
    g->n_vertices = s->n_vertices;
    g->xyz = cvr_shm_slot_xyz(s, slot);
    g->blank = (uint8_t *)cvr_shm_blank(s);
    g->nfields = (int)cvr_shm_slot_nfields(s, slot);
    for (int f = 0; f < g->nfields; f++) {
        memcpy(g->fields[f].name, h->field_names[f], CVR_FIELD_NAME_MAX);
        g->fields[f].name[CVR_FIELD_NAME_MAX - 1] = '\0';
        g->fields[f].values = cvr_shm_slot_field(s, slot, f);
        memcpy(g->fields[f].range, sl->ranges[f], sizeof g->fields[f].range);
    }
    memcpy(g->bounds, sl->bounds, sizeof g->bounds);
    g->generation = gen;
    g->storage = NULL;
}

/* The arrays of a reference to e's blocks.  0 or CVR_ENOMEM. */
static int ref_alloc(cvr_store_ref_t *ref, const entry_t *e, cvr_err_t *err)
{
    memset(ref, 0, sizeof *ref);
    ref->views_ = calloc((size_t)e->nblocks, sizeof *ref->views_);
    ref->ptrs_ = calloc((size_t)e->nblocks, sizeof *ref->ptrs_);
    ref->slots_ = calloc((size_t)e->nblocks, sizeof *ref->slots_);
    if (ref->views_ && ref->ptrs_ && ref->slots_) return 0;
    free(ref->views_), free(ref->ptrs_), free(ref->slots_);
    memset(ref, 0, sizeof *ref);
    return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
}

/* The set of views over the pinned slots (ref->slots_) of every block; the
 * entry reference moves into *ref. */
static void ref_build(cvr_store_ref_t *ref, entry_t *e)
{
    int nf = CVR_MAX_FIELDS;
    uint64_t gen = 1;
    for (int b = 0; b < e->nblocks; b++) {
        const int s = ref->slots_[b];
        build_view(e->shm[b], s, e->shm[b]->hdr->slot[s].generation, &ref->views_[b]);
        ref->ptrs_[b] = &ref->views_[b];
        if (ref->views_[b].nfields < nf) nf = ref->views_[b].nfields;
        gen += ref->views_[b].generation - 1;
    }
    /* Blocks agree on their fields (they are added to all at once); a
     * segment written behind the daemon's back must not make a render
     * index a field one block lacks. */
    for (int b = 0; b < e->nblocks; b++) ref->views_[b].nfields = nf;
    ref->grid = (cvr_blocks_t){ .n = e->nblocks, .b = ref->ptrs_, .owned = 0 };
    cvr_blocks_update(&ref->grid);
    ref->grid.generation = gen;
    ref->entry_ = e;
}

int cvr_store_acquire(cvr_store_t *st, const char *id, cvr_store_ref_t *ref, cvr_err_t *err)
{
    memset(ref, 0, sizeof *ref);
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    int rc = ref_alloc(ref, e, err);
    if (rc) {
        entry_unref(e);
        return rc;
    }
    pthread_rwlock_rdlock(&e->pub);
    cvr_shm_read_begin_blocks(e->shm, e->nblocks, ref->slots_, NULL, GROUP_WAIT_MS);
    pthread_rwlock_unlock(&e->pub);
    ref_build(ref, e);
    return 0;
}

void cvr_store_release(cvr_store_ref_t *ref)
{
    if (!ref || !ref->entry_) return;
    entry_t *e = ref->entry_;
    if (ref->memo_) memo_unref(e, ref->memo_);
    for (int b = 0; b < e->nblocks; b++) cvr_shm_read_end(e->shm[b], ref->slots_[b]);
    free(ref->views_), free(ref->ptrs_), free(ref->slots_);
    memset(ref, 0, sizeof *ref);
    entry_unref(e);
}

/* ---- shared face cells, found once per vertex version -------------------- */

int cvr_store_shared(cvr_store_ref_t *ref, const uint8_t *want, const cvr_shared_t **out, int *found)
{
    entry_t *e = ref->entry_;
    const int n = e->nblocks;
    uint64_t xyz[CVR_MAX_BLOCKS];
    int keep = 1;
    for (int b = 0; b < n; b++) {
        /* the pinned slot's: no writer touches it while the ref holds it */
        xyz[b] = e->shm[b]->hdr->slot[ref->slots_[b]].xyz_version;
        keep &= xyz[b] != 0;   /* 0: not known (a slot a writer died in) - not kept */
    }
    *found = 0;
    if (ref->memo_) memo_unref(e, ref->memo_), ref->memo_ = NULL;
    memo_t *m = NULL;
    pthread_mutex_lock(&e->memo_mu);
    for (m = keep ? e->memos : NULL; m; m = m->next)
        if (!memcmp(m->xyz, xyz, (size_t)n * sizeof *xyz) && !memcmp(m->want, want, (size_t)n)) break;
    if (m) m->refs++, m->used = ++e->memo_tick;
    pthread_mutex_unlock(&e->memo_mu);
    if (!m) {
        /* Found outside the lock (25 ms for a 256^3 grid in blocks): two
         * renders of a new version may both find it; the first one kept stays. */
        m = calloc(1, sizeof *m + (size_t)n * sizeof *m->sh);
        if (!m) return CVR_ENOMEM;
        int rc = cvr_blocks_shared(&ref->grid, want, m->sh);
        if (rc) {
            memo_free(m, n);
            return rc;
        }
        *found = 1;
        memcpy(m->xyz, xyz, (size_t)n * sizeof *xyz);
        memcpy(m->want, want, (size_t)n);
        m->refs = 1;
        memo_t *lru = NULL, *dup = NULL;
        pthread_mutex_lock(&e->memo_mu);
        int count = 0;
        for (memo_t *q = keep ? e->memos : NULL; q; q = q->next) {
            if (!memcmp(q->xyz, xyz, (size_t)n * sizeof *xyz) && !memcmp(q->want, want, (size_t)n)) dup = q;
            if (!lru || q->used < lru->used) lru = q;
            count++;
        }
        if (keep && !dup) {
            m->refs++, m->used = ++e->memo_tick;
            m->next = e->memos, e->memos = m;
            if (count + 1 > MEMO_MAX) {   /* the least recently found goes (freed by its last ref) */
                memo_t **p = &e->memos;
                while (*p != lru) p = &(*p)->next;
                *p = lru->next;
                if (--lru->refs > 0) lru = NULL;
            } else {
                lru = NULL;
            }
        } else {
            lru = NULL;
        }
        pthread_mutex_unlock(&e->memo_mu);
        if (lru) memo_free(lru, n);
    }
    ref->memo_ = m;
    *out = m->sh;
    return 0;
}

/* ---- writers ----------------------------------------------------------- */

/* Blocks [*b0, *b1) an update of `block` (< 0: all) touches, and the values
 * it carries (per vertex: `per`).  0, or CVR_ENOTFOUND (field "block"). */
static int update_range(const entry_t *e, int block, int per, int *b0, int *b1, int64_t *values, cvr_err_t *err)
{
    if (block >= e->nblocks)
        return cvr_err_set(err, CVR_ENOTFOUND, "block", "grid '%s' has no block %d (%d block%s: 0..%d)", e->id,
                           block, e->nblocks, e->nblocks == 1 ? "" : "s", e->nblocks - 1);
    *b0 = block >= 0 ? block : 0;
    *b1 = block >= 0 ? block + 1 : e->nblocks;
    *values = 0;
    for (int b = *b0; b < *b1; b++) *values += per * e->shm[b]->n_vertices;
    return 0;
}

/* Steps 1-2 of the protocol on blocks [b0, b1), in order (writers of one
 * grid lock its blocks in the same order: none waits for another in a
 * cycle).  On failure the blocks begun are given up: nothing changed. */
static int begin_all(cvr_store_t *st, entry_t *e, int b0, int b1, cvr_shm_write_t *w, cvr_err_t *err)
{
    char why[CVR_SHM_MSG_MAX];
    for (int b = b0; b < b1; b++) {
        int rc = cvr_shm_write_begin(e->shm[b], &w[b - b0], st->timeout_ms, why, sizeof why);
        if (rc) {
            for (int k = b0; k < b; k++) cvr_shm_write_abort(&w[k - b0]);
            return e->nblocks == 1 ? cvr_err_set(err, map_shm_error(rc), "", "grid '%s': %s", e->id, why)
                                   : cvr_err_set(err, map_shm_error(rc), "", "grid '%s' block %d: %s", e->id, b, why);
        }
    }
    return 0;
}

/* Step 4 on every block begun, as one group (a render pins all of the new
 * generations or none); with ref, pinning the new generations of all
 * blocks before any other writer of this daemon can publish.  The arrays
 * were checked finite before: a publish fails only if someone else wrote
 * non-finite values into a back slot. */
static int publish_all(cvr_store_t *st, entry_t *e, int b0, int b1, cvr_shm_write_t *w, cvr_store_ref_t *ref,
                       const char *field, uint64_t *generation, cvr_err_t *err)
{
    char why[CVR_SHM_MSG_MAX];
    uint64_t gens[CVR_MAX_BLOCKS];   /* each block's generation as this update leaves it */
    if (ref) {   /* the blocks not written are pinned too, in the same step */
        pthread_rwlock_wrlock(&e->pub);
        for (int b = 0; b < e->nblocks; b++) {
            if (b >= b0 && b < b1) continue;
            ref->slots_[b] = cvr_shm_read_begin(e->shm[b], &gens[b]);
        }
    }
    int rc = cvr_shm_group_publish(e->shm[0], w, b1 - b0, gens + b0, ref ? ref->slots_ + b0 : NULL, st->timeout_ms,
                                   why, sizeof why);
    if (generation && !rc) {
        /* From the generations this publish made, not read back afterwards: a
         * writer beside the daemon (a simulator's shm publish) may already have
         * made the next one, which is not this update's. */
        uint64_t g = 1;
        for (int b = 0; b < e->nblocks; b++)
            g += (b >= b0 && b < b1 ? gens[b] : ref ? gens[b] : cvr_shm_generation(e->shm[b])) - 1;
        *generation = g;
    } else if (generation) {
        *generation = grid_generation(e);
    }
    if (ref) pthread_rwlock_unlock(&e->pub);
    if (rc) {
        if (ref)   /* give back what was pinned */
            for (int b = 0; b < e->nblocks; b++)
                if (b < b0 || b >= b1) cvr_shm_read_end(e->shm[b], ref->slots_[b]);
        return e->nblocks == 1 ? cvr_err_set(err, map_shm_error(rc), field, "grid '%s': %s", e->id, why)
                               : cvr_err_set(err, map_shm_error(rc), field, "grid '%s' blocks %d..%d: %s", e->id, b0,
                                             b1 - 1, why);
    }
    return 0;
}

int cvr_store_put_vertices(cvr_store_t *st, const char *id, int block, const float *xyz, int64_t n_floats,
                           cvr_store_ref_t *ref, uint64_t *generation, cvr_err_t *err)
{
    if (ref) memset(ref, 0, sizeof *ref);
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    int b0 = 0, b1 = 0, rc;
    int64_t want = 0, bad;
    cvr_shm_write_t *w = NULL;
    if ((rc = update_range(e, block, 3, &b0, &b1, &want, err))) goto out;
    /* Validate before touching anything. */
    if (n_floats != want) {
        rc = block >= 0 ? cvr_err_set(err, CVR_ESIZE, "vertices", "%lld floats given; block %d of grid '%s' needs "
                                      "3 x %lld = %lld", (long long)n_floats, block, id, (long long)(want / 3),
                                      (long long)want)
             : e->nblocks == 1
                 ? cvr_err_set(err, CVR_ESIZE, "vertices", "%lld floats given; grid '%s' needs 3 x %lld = %lld",
                               (long long)n_floats, id, (long long)(want / 3), (long long)want)
                 : cvr_err_set(err, CVR_ESIZE, "vertices",
                               "%lld floats given; grid '%s' needs 3 x %lld = %lld (its %d blocks' vertices, "
                               "in block order)", (long long)n_floats, id, (long long)(want / 3), (long long)want,
                               e->nblocks);
        goto out;
    }
    if (!cvr_all_finite(xyz, n_floats, &bad)) {
        rc = cvr_err_set(err, CVR_ENONFINITE, "vertices",
                         "vertex %lld coordinate %c is not finite (NaN or Inf)", (long long)(bad / 3),
                         "xyz"[bad % 3]);
        goto out;
    }
    if (ref && (rc = ref_alloc(ref, e, err))) goto out;
    w = calloc((size_t)(b1 - b0), sizeof *w);
    if (!w) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
        goto out;
    }
    if ((rc = begin_all(st, e, b0, b1, w, err))) goto out;
    for (int b = b0; b < b1; xyz += 3 * e->shm[b]->n_vertices, b++)
        memcpy(cvr_shm_write_xyz(&w[b - b0]), xyz, (size_t)e->shm[b]->n_vertices * 12);
    if ((rc = publish_all(st, e, b0, b1, w, ref, "vertices", generation, err))) goto out;
    free(w);
    if (ref) {
        ref_build(ref, e);
        return 0;   /* the entry reference moves into *ref */
    }
    entry_unref(e);
    return 0;
out:
    free(w);
    if (ref) {
        free(ref->views_), free(ref->ptrs_), free(ref->slots_);
        memset(ref, 0, sizeof *ref);
    }
    entry_unref(e);
    return rc;
}

int cvr_store_put_field(cvr_store_t *st, const char *id, int block, const char *name, const float *v,
                        int64_t n_values, uint64_t *generation, cvr_err_t *err)
{
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    int b0 = 0, b1 = 0, rc;
    int64_t want = 0, bad;
    cvr_shm_write_t *w = NULL;
    char why[CVR_SHM_MSG_MAX];
    if ((rc = update_range(e, block, 1, &b0, &b1, &want, err))) goto out;
    if (n_values != want) {
        char what[48];
        snprintf(what, sizeof what, block >= 0 ? "block %d of grid" : "grid", block);
        rc = cvr_err_set(err, CVR_ESIZE, "values", "%lld values given; %s '%s' has %lld vertices%s", (long long)n_values,
                         what, id, (long long)want, block < 0 && e->nblocks > 1 ? " (all blocks' values, in block order)" : "");
        goto out;
    }
    if (!cvr_all_finite(v, n_values, &bad)) {
        rc = cvr_err_set(err, CVR_ENONFINITE, "values", "value %lld is not finite (NaN or Inf)", (long long)bad);
        goto out;
    }
    w = calloc((size_t)(b1 - b0), sizeof *w);
    if (!w) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
        goto out;
    }
    if ((rc = begin_all(st, e, b0, b1, w, err))) goto out;
    /* The field's index, the same in every block (fields are added to all
     * blocks at once, in one order). */
    int f = -1;
    for (uint32_t i = 0; i < w[0].nfields; i++)
        if (!strncmp(e->shm[b0]->hdr->field_names[i], name, CVR_FIELD_NAME_MAX)) f = (int)i;
    if (f < 0 && block >= 0 && e->nblocks > 1) {
        rc = cvr_err_set(err, CVR_ENOTFOUND, "name",
                         "grid '%s' has no field '%s': a new field is given for every block at once "
                         "(PUT /v1/grids/%s/fields/%s), so that the blocks keep the same fields",
                         id, name, id, name);
    } else if (f < 0) {
        for (int b = b0; b < b1 && !rc; b++) {
            int k = cvr_shm_write_add_field(&w[b - b0], name, why, sizeof why);
            if (k < 0) rc = cvr_err_set(err, map_shm_error(k), "name", "grid '%s': %s", id, why);
            else if (b > b0 && k != f) rc = cvr_err_set(err, CVR_EINTERNAL, "name", "grid '%s': blocks disagree on their fields", id);
            f = k;
        }
    }
    if (rc) {
        for (int b = b0; b < b1; b++) cvr_shm_write_abort(&w[b - b0]);
        goto out;
    }
    for (int b = b0; b < b1; v += e->shm[b]->n_vertices, b++)
        memcpy(cvr_shm_write_field(&w[b - b0], f), v, (size_t)e->shm[b]->n_vertices * sizeof(float));
    rc = publish_all(st, e, b0, b1, w, NULL, "values", generation, err);
out:
    free(w);
    entry_unref(e);
    return rc;
}
