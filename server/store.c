/* store.c - grids in POSIX shared memory: the id -> segment table, reader
 * references, validated updates, re-attachment at start.
 *
 * A linked list of entries under one mutex (tens of grids).  Each entry owns
 * a cvr_shm_t and a reference count (the table holds one, each acquire one
 * more): the mapping goes when the count does, so DELETE during a render is
 * safe.  Segments refused at start are remembered so a POST of their id can
 * explain the 409 and DELETE can remove them.  The prefix lock is an flock on
 * "{prefix}@lock" ('@' is no id character, so it never collides with a grid).
 */
#include "store.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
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

typedef struct entry {
    char          id[CVR_ID_MAX + 1];
    cvr_shm_t    *shm;          /* NULL for a refused segment */
    char          refused[CVR_SHM_MSG_MAX];
    atomic_int    refs;
    struct entry *next;
} entry_t;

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

static void shm_name(const cvr_store_t *st, const char *id, char *out, size_t n)
{
    snprintf(out, n, "%.64s%.64s", st->prefix, id);
}

static void entry_unref(entry_t *e)
{
    if (atomic_fetch_sub(&e->refs, 1) == 1) {
        cvr_shm_unmap(e->shm);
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
    if (e && !e->shm) e = NULL;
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

static entry_t *entry_new(const char *id, cvr_shm_t *shm)
{
    entry_t *e = calloc(1, sizeof *e);
    if (!e) return NULL;
    snprintf(e->id, sizeof e->id, "%s", id);
    e->shm = shm;
    atomic_init(&e->refs, 1);
    return e;
}

/* ---- open / close ------------------------------------------------------ */

/* Whether the segment `name` (prefix + id) belongs to this store: only a
 * header that says it was created as {our prefix}{id} does.  A daemon
 * whose prefix extends ours ("/cvrd-x-" vs our "/cvrd-") names its grid
 * "foo" "/cvrd-x-foo", which we would otherwise take for our grid "x-foo". */
static int peek_is_ours(const cvr_store_t *st, const char *name, const char *id)
{
    cvr_shm_header_t h;
    return cvr_shm_peek(name, &h, NULL, 0) == 0 && cvr_shm_is_named(&h, st->prefix, id);
}

static void attach_all(cvr_store_t *st)
{
    DIR *d = opendir(CVR_SHM_DIR);
    if (!d) {
        cvr_log(CVR_LOG_WARN, "cannot scan %s for grids: %s", CVR_SHM_DIR, strerror(errno));
        return;
    }
    const char *pfx = st->prefix + 1;   /* without the leading '/' */
    size_t plen = strlen(pfx);
    struct dirent *de;
    while ((de = readdir(d))) {
        if (strncmp(de->d_name, pfx, plen) != 0) continue;
        const char *id = de->d_name + plen;
        char name[CVR_SHM_MSG_MAX + 8];
        snprintf(name, sizeof name, "/%s", de->d_name);
        if (!strcmp(id, "@lock")) continue;
        if (cvr_shm_reclaim(st->prefix, name)) {
            cvr_log(CVR_LOG_WARN, "removed %s: a grid creation that never finished (daemon killed)", name);
            continue;
        }
        cvr_err_t e;
        if (cvr_check_id(id, "id", &e) != 0) {
            cvr_log(CVR_LOG_DEBUG, "ignoring shared-memory object %s: '%s' is not a grid id", name, id);
            continue;
        }
        cvr_shm_t *shm = NULL;
        char why[CVR_SHM_MSG_MAX];
        int rc = cvr_shm_map(name, &shm, why, sizeof why);
        int ours = rc == 0 ? cvr_shm_is_named(shm->hdr, st->prefix, id)
                           : rc == CVR_SHM_EFORMAT && peek_is_ours(st, name, id);
        if (!ours) {
            /* Another daemon's grid, or nothing we can tell is ours: it is
             * neither listed nor ever deleted. */
            cvr_log(rc == 0 ? CVR_LOG_DEBUG : CVR_LOG_WARN,
                    "ignoring shared-memory object %s: not a grid of prefix %s%s%s", name, st->prefix,
                    rc ? " - " : "", rc ? why : "");
            cvr_shm_unmap(shm);
            continue;
        }
        entry_t *en = entry_new(id, rc == 0 ? shm : NULL);
        if (!en) {
            cvr_shm_unmap(shm);
            continue;
        }
        if (rc) {
            snprintf(en->refused, sizeof en->refused, "%s", why);
            cvr_log(CVR_LOG_WARN, "refusing shared-memory segment %s (not mapped; DELETE /v1/grids/%s removes it)",
                    why, id);
        } else {
            cvr_shm_recover(shm);
            cvr_log(CVR_LOG_INFO, "re-attached grid '%s' (%s, generation %llu)", id, name,
                    (unsigned long long)cvr_shm_generation(shm));
        }
        insert_locked(st, en);
    }
    closedir(d);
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
    int ok = e && e->shm;
    pthread_mutex_unlock(&st->mu);
    return ok;
}

/* ---- create / delete --------------------------------------------------- */

static int create_common(cvr_store_t *st, const char *id, const int32_t dims[3], int nfields,
                         const char (*names)[CVR_FIELD_NAME_MAX], const float *xyz,
                         const float *const *fields, const uint8_t *blank, cvr_err_t *err)
{
    char name[200], why[CVR_SHM_MSG_MAX];
    shm_name(st, id, name, sizeof name);
    pthread_mutex_lock(&st->mu);
    entry_t *old = find_locked(st, id);
    if (old) {
        int rc = old->shm ? cvr_err_set(err, CVR_EEXIST, "id", "grid '%s' already exists", id)
                          : cvr_err_set(err, CVR_EEXIST, "id",
                                        "a shared-memory segment %s exists but was refused at start "
                                        "(%s); DELETE /v1/grids/%s removes it",
                                        name, old->refused, id);
        pthread_mutex_unlock(&st->mu);
        return rc;
    }
    /* Creation happens under the table lock: two POSTs of one id cannot
     * race, and a grid is visible only once complete. */
    cvr_shm_t *shm = NULL;
    int rc = cvr_shm_create(st->prefix, id, dims, nfields, (const char (*)[CVR_SHM_NAME_MAX])names, xyz,
                            fields, blank, &shm, why, sizeof why);
    if (rc) {
        pthread_mutex_unlock(&st->mu);
        if (rc == CVR_SHM_EEXIST)
            return cvr_err_set(err, CVR_EEXIST, "id",
                               "a shared-memory segment %s already exists (another process?)", name);
        return cvr_err_set(err, map_shm_error(rc), "", "cannot create grid '%s': %s", id, why);
    }
    entry_t *e = entry_new(id, shm);
    if (!e) {
        cvr_shm_unmap(shm);
        shm_unlink(name);
        pthread_mutex_unlock(&st->mu);
        return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    }
    insert_locked(st, e);
    pthread_mutex_unlock(&st->mu);
    return 0;
}

int cvr_store_create(cvr_store_t *st, const char *id, const cvr_grid_t *g, cvr_err_t *err)
{
    char names[CVR_MAX_FIELDS][CVR_FIELD_NAME_MAX];
    const float *fields[CVR_MAX_FIELDS];
    memset(names, 0, sizeof names);
    if (g->nfields > CVR_MAX_FIELDS)
        return cvr_err_set(err, CVR_ELIMIT, "fields", "grid has more than max_fields=%d fields", CVR_MAX_FIELDS);
    for (int f = 0; f < g->nfields; f++) {
        snprintf(names[f], sizeof names[f], "%s", g->fields[f].name);
        fields[f] = g->fields[f].values;
    }
    /* Sources may hold non-finite values (a PLOT3D file with NaN): they are
     * data, and would poison bounds; refuse them as an upload would be. */
    int64_t bad;
    if (!cvr_all_finite(g->xyz, 3 * g->n_vertices, &bad))
        return cvr_err_set(err, CVR_ENONFINITE, "", "vertex coordinate %lld is not finite", (long long)bad);
    return create_common(st, id, g->dims, g->nfields, (const char (*)[CVR_FIELD_NAME_MAX])names,
                         g->xyz, fields, g->blank, err);
}

int cvr_store_create_empty(cvr_store_t *st, const char *id, const int32_t dims[3], int nfields,
                           const char (*names)[CVR_FIELD_NAME_MAX], cvr_err_t *err)
{
    return create_common(st, id, dims, nfields, names, NULL, NULL, NULL, err);
}

/* 1 if the object called `name` is the file open as fd. */
static int same_object(const char *name, int fd)
{
    char path[256];
    struct stat a, b;
    snprintf(path, sizeof path, "%s%s", CVR_SHM_DIR, name);
    return stat(path, &a) == 0 && fstat(fd, &b) == 0 && a.st_dev == b.st_dev && a.st_ino == b.st_ino;
}

int cvr_store_delete(cvr_store_t *st, const char *id, cvr_err_t *err)
{
    char name[200];
    shm_name(st, id, name, sizeof name);
    pthread_mutex_lock(&st->mu);
    entry_t **p = &st->head;
    while (*p && strcmp((*p)->id, id) != 0) p = &(*p)->next;
    entry_t *e = *p;
    if (!e) {
        pthread_mutex_unlock(&st->mu);
        return not_found(id, err);
    }
    *p = e->next;
    /* Unlink the name only while it still is this grid's object: one that
     * replaced it behind our back (removed and re-created by someone else)
     * is not ours to remove. */
    int rc = 0, saved = 0;
    if (e->shm ? same_object(name, e->shm->fd) : peek_is_ours(st, name, id)) {
        rc = shm_unlink(name);
        saved = errno;
    }
    pthread_mutex_unlock(&st->mu);
    entry_unref(e);   /* unmapped now, or when the last render releases it */
    if (rc != 0 && saved != ENOENT)
        return cvr_err_set(err, CVR_EIO, "", "shm_unlink %s: %s", name, strerror(saved));
    return 0;
}

/* ---- info -------------------------------------------------------------- */

static void fill_info(cvr_store_t *st, entry_t *e, cvr_store_info_t *o)
{
    cvr_shm_t *s = e->shm;
    cvr_shm_header_t *h = s->hdr;
    memset(o, 0, sizeof *o);
    snprintf(o->id, sizeof o->id, "%s", e->id);
    shm_name(st, e->id, o->shm, sizeof o->shm);
    memcpy(o->dims, s->dims, sizeof o->dims);
    o->n_vertices = s->n_vertices;
    o->has_blank = s->blank_off != 0;
    /* Pin the slot while copying its metadata so it is one generation. */
    uint64_t g;
    int slot = cvr_shm_read_begin(s, &g);
    const cvr_shm_slot_t *sl = &h->slot[slot];
    o->generation = g;
    o->nfields = (int)cvr_shm_slot_nfields(s, slot);
    for (int f = 0; f < o->nfields; f++) {
        memcpy(o->names[f], h->field_names[f], CVR_FIELD_NAME_MAX);
        o->names[f][CVR_FIELD_NAME_MAX - 1] = '\0';
        memcpy(o->ranges[f], sl->ranges[f], sizeof o->ranges[f]);
    }
    memcpy(o->bounds, sl->bounds, sizeof o->bounds);
    cvr_shm_read_end(s, slot);
    struct stat stt;
    o->bytes = fstat(s->fd, &stt) == 0 ? (uint64_t)stt.st_blocks * 512u : s->size;
}

int cvr_store_info(cvr_store_t *st, const char *id, cvr_store_info_t *out, cvr_err_t *err)
{
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    fill_info(st, e, out);
    entry_unref(e);
    return 0;
}

int cvr_store_list(cvr_store_t *st, cvr_store_info_t **out, int *count, cvr_err_t *err)
{
    pthread_mutex_lock(&st->mu);
    int n = 0;
    for (entry_t *e = st->head; e; e = e->next) n += e->shm != NULL;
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
        if (e->shm) {
            atomic_fetch_add(&e->refs, 1);
            es[i++] = e;
        }
    pthread_mutex_unlock(&st->mu);
    for (i = 0; i < n; i++) {
        fill_info(st, es[i], &infos[i]);
        entry_unref(es[i]);
    }
    free(es);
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
        if (!e->shm) continue;
        struct stat stt;
        n++;
        b += fstat(e->shm->fd, &stt) == 0 ? (uint64_t)stt.st_blocks * 512u : e->shm->size;
    }
    pthread_mutex_unlock(&st->mu);
    *grids = n;
    *bytes = b;
}

/* ---- readers ----------------------------------------------------------- */

static void build_view(entry_t *e, int slot, uint64_t gen, cvr_grid_t *g)
{
    cvr_shm_t *s = e->shm;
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

int cvr_store_acquire(cvr_store_t *st, const char *id, cvr_store_ref_t *ref, cvr_err_t *err)
{
    memset(ref, 0, sizeof *ref);
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    uint64_t gen;
    int slot = cvr_shm_read_begin(e->shm, &gen);
    build_view(e, slot, gen, &ref->grid);
    ref->entry_ = e;
    ref->slot_ = slot;
    return 0;
}

void cvr_store_release(cvr_store_ref_t *ref)
{
    if (!ref || !ref->entry_) return;
    entry_t *e = ref->entry_;
    cvr_shm_read_end(e->shm, ref->slot_);
    ref->entry_ = NULL;
    entry_unref(e);
}

/* ---- writers ----------------------------------------------------------- */

int cvr_store_put_vertices(cvr_store_t *st, const char *id, const float *xyz, int64_t n_floats,
                           cvr_store_ref_t *ref, uint64_t *generation, cvr_err_t *err)
{
    if (ref) memset(ref, 0, sizeof *ref);
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    cvr_shm_t *s = e->shm;
    int64_t n = s->n_vertices;
    int rc = 0;
    int64_t bad;
    char why[CVR_SHM_MSG_MAX];
    /* Validate before touching anything. */
    if (n_floats != 3 * n) {
        rc = cvr_err_set(err, CVR_ESIZE, "vertices",
                         "%lld floats given; grid '%s' needs 3 x %lld = %lld", (long long)n_floats,
                         id, (long long)n, (long long)(3 * n));
        goto out;
    }
    if (!cvr_all_finite(xyz, n_floats, &bad)) {
        rc = cvr_err_set(err, CVR_ENONFINITE, "vertices",
                         "vertex %lld coordinate %c is not finite (NaN or Inf)", (long long)(bad / 3),
                         "xyz"[bad % 3]);
        goto out;
    }
    cvr_shm_write_t w;
    if ((rc = cvr_shm_write_begin(s, &w, st->timeout_ms, why, sizeof why))) {
        rc = cvr_err_set(err, map_shm_error(rc), "", "grid '%s': %s", id, why);
        goto out;
    }
    memcpy(cvr_shm_write_xyz(&w), xyz, (size_t)n_floats * sizeof(float));
    uint64_t gen;
    int slot;
    rc = ref ? cvr_shm_write_publish_read(&w, &gen, &slot, why, sizeof why)
             : cvr_shm_write_publish(&w, &gen, why, sizeof why);
    if (rc) {
        rc = cvr_err_set(err, map_shm_error(rc), "vertices", "grid '%s': %s", id, why);
        goto out;
    }
    if (generation) *generation = gen;
    if (ref) {
        build_view(e, slot, gen, &ref->grid);
        ref->entry_ = e;
        ref->slot_ = slot;
        return 0;   /* the entry reference moves into *ref */
    }
out:
    entry_unref(e);
    return rc;
}

int cvr_store_put_field(cvr_store_t *st, const char *id, const char *name, const float *v,
                        int64_t n_values, uint64_t *generation, cvr_err_t *err)
{
    entry_t *e = get(st, id);
    if (!e) return not_found(id, err);
    cvr_shm_t *s = e->shm;
    int64_t n = s->n_vertices;
    int rc = 0;
    int64_t bad;
    char why[CVR_SHM_MSG_MAX];
    if (n_values != n) {
        rc = cvr_err_set(err, CVR_ESIZE, "values", "%lld values given; grid '%s' has %lld vertices",
                         (long long)n_values, id, (long long)n);
        goto out;
    }
    if (!cvr_all_finite(v, n, &bad)) {
        rc = cvr_err_set(err, CVR_ENONFINITE, "values", "value %lld is not finite (NaN or Inf)",
                         (long long)bad);
        goto out;
    }
    cvr_shm_write_t w;
    if ((rc = cvr_shm_write_begin(s, &w, st->timeout_ms, why, sizeof why))) {
        rc = cvr_err_set(err, map_shm_error(rc), "", "grid '%s': %s", id, why);
        goto out;
    }
    int f = -1;
    for (uint32_t i = 0; i < w.nfields; i++)
        if (!strncmp(s->hdr->field_names[i], name, CVR_FIELD_NAME_MAX)) f = (int)i;
    if (f < 0 && (f = cvr_shm_write_add_field(&w, name, why, sizeof why)) < 0) {
        int code = map_shm_error(f);
        cvr_shm_write_abort(&w);
        rc = cvr_err_set(err, code, "name", "grid '%s': %s", id, why);
        goto out;
    }
    memcpy(cvr_shm_write_field(&w, f), v, (size_t)n * sizeof(float));
    uint64_t gen;
    if ((rc = cvr_shm_write_publish(&w, &gen, why, sizeof why))) {
        rc = cvr_err_set(err, map_shm_error(rc), "values", "grid '%s': %s", id, why);
        goto out;
    }
    if (generation) *generation = gen;
out:
    entry_unref(e);
    return rc;
}
