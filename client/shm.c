/* shm.c - the co-located shared-memory writer of cvr_client.h.
 *
 * A thin adapter: the segment layout and the whole reader/writer protocol
 * (writer lock, waiting for back-slot readers, publish) are proto/cvr_shm.c,
 * the same code the daemon runs, so client and daemon cannot disagree.  This
 * file maps names ({prefix}{id}), turns CVR_SHM_E* into CVR_E* codes with a
 * message, and keeps the write in progress between begin and commit.
 */
#include "cvr_client.h"
#include "client_err.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvr_shm.h"

#define WRITE_TIMEOUT_MS 10000   /* a writer waits at most one render; 10 s is "daemon stuck" */

struct cvr_shm_writer {
    cvr_shm_t      *shm;
    cvr_shm_write_t w;
    int             writing;     /* between begin and commit/abort */
    cvr_shm_t      *block0;      /* the grid's block 0 (its group word): shm itself, or mapped when needed */
};

static int code_of(int shm_rc)
{
    switch (shm_rc) {
    case CVR_SHM_ENOTFOUND:  return CVR_ENOTFOUND;
    case CVR_SHM_EFORMAT:    return CVR_EVERSION;
    case CVR_SHM_ESIZE:      return CVR_ESIZE;
    case CVR_SHM_ENONFINITE: return CVR_ENONFINITE;
    case CVR_SHM_EBUSY:      return CVR_EBUSY;
    case CVR_SHM_EEXIST:     return CVR_EEXIST;
    case CVR_SHM_ELIMIT:     return CVR_ELIMIT;
    case CVR_SHM_EINVAL:     return CVR_EINVAL;
    case CVR_SHM_ENOSPC:     return CVR_ENOMEM;
    case CVR_SHM_EPERM:      return CVR_EFORBIDDEN;
    default:                 return CVR_EIO;
    }
}

int cvr_shm_writer_attach_block(const char *prefix, const char *id, int block, cvr_shm_writer_t **out,
                                cvr_client_error_t *err)
{
    if (!prefix || !*prefix) prefix = getenv("CVR_SHM_PREFIX");
    if (!prefix || !*prefix) prefix = CVR_CLIENT_DEFAULT_SHM_PREFIX;
    if (!id || !*id || strchr(id, '/') || strchr(id, '@'))
        return cvrc_set_err(err, CVR_EINVAL, 0, "bad grid id '%s'", id ? id : "");
    if (block < 0 || block >= CVR_MAX_BLOCKS)
        return cvrc_set_err(err, CVR_EINVAL, 0, "block %d outside 0..%d", block, CVR_MAX_BLOCKS - 1);
    char name[256];
    if (cvr_shm_block_name(prefix, id, block, name, sizeof name))
        return cvrc_set_err(err, CVR_EINVAL, 0, "shared-memory name too long");
    int rc = cvr_shm_writer_attach_name(name, out, err);
    if (!rc && (int)(*out)->shm->block != block) {   /* a segment of that name, not that block */
        cvr_shm_writer_detach(*out);
        *out = NULL;
        return cvrc_set_err(err, CVR_EFORMAT, 0, "shared memory %s is not block %d of grid '%s'", name, block, id);
    }
    return rc;
}

int cvr_shm_writer_attach(const char *prefix, const char *id, cvr_shm_writer_t **out,
                          cvr_client_error_t *err)
{
    return cvr_shm_writer_attach_block(prefix, id, 0, out, err);
}

int cvr_shm_writer_attach_name(const char *name, cvr_shm_writer_t **out, cvr_client_error_t *err)
{
    char msg[CVR_SHM_MSG_MAX] = "";
    if (!name || name[0] != '/' || strchr(name + 1, '/'))
        return cvrc_set_err(err, CVR_EINVAL, 0, "bad shared-memory name '%s' (want /NAME)", name ? name : "");
    cvr_shm_writer_t *w = calloc(1, sizeof *w);
    if (!w) return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    int rc = cvr_shm_map(name, &w->shm, msg, sizeof msg);
    if (rc) {
        free(w);
        if (rc == CVR_SHM_ENOTFOUND)
            return cvrc_set_err(err, CVR_ENOTFOUND, 0, "no shared-memory segment %s (is the daemon on this "
                           "machine, with that --shm-prefix?)", name);
        int code = code_of(rc);
        if (rc == CVR_SHM_EFORMAT && !strstr(msg, "version")) code = CVR_EFORMAT;
        return cvrc_set_err(err, code, 0, "shared memory %s: %s", name, msg);
    }
    *out = w;
    return 0;
}

void cvr_shm_writer_detach(cvr_shm_writer_t *w)
{
    if (!w) return;
    if (w->writing) cvr_shm_write_abort(&w->w);
    if (w->block0 != w->shm) cvr_shm_unmap(w->block0);
    cvr_shm_unmap(w->shm);
    free(w);
}

void cvr_shm_writer_dims(const cvr_shm_writer_t *w, int32_t dims[3])
{
    for (int a = 0; a < 3; a++) dims[a] = w->shm->dims[a];
}

int cvr_shm_writer_block(const cvr_shm_writer_t *w, int *nblocks)
{
    if (nblocks) *nblocks = (int)w->shm->nblocks;
    return (int)w->shm->block;
}

int64_t cvr_shm_writer_n_vertices(const cvr_shm_writer_t *w) { return w->shm->n_vertices; }
uint64_t cvr_shm_writer_generation(const cvr_shm_writer_t *w) { return cvr_shm_generation(w->shm); }

int cvr_shm_writer_read_vertices(cvr_shm_writer_t *w, float *xyz, cvr_client_error_t *err)
{
    (void)err;
    uint64_t g;
    int slot = cvr_shm_read_begin(w->shm, &g);   /* a reader reference: the slot cannot change under us */
    memcpy(xyz, cvr_shm_slot_xyz(w->shm, slot), (size_t)w->shm->n_vertices * 12);
    cvr_shm_read_end(w->shm, slot);
    return 0;
}

int cvr_shm_writer_begin(cvr_shm_writer_t *w, float **xyz, cvr_client_error_t *err)
{
    if (w->writing) return cvrc_set_err(err, CVR_EINVAL, 0, "a write is already in progress");
    char msg[CVR_SHM_MSG_MAX] = "";
    int rc = cvr_shm_write_begin(w->shm, &w->w, WRITE_TIMEOUT_MS, msg, sizeof msg);
    if (rc) return cvrc_set_err(err, code_of(rc), 0, "shared memory %s: %s", w->shm->name, msg);
    w->writing = 1;
    *xyz = cvr_shm_write_xyz(&w->w);
    return 0;
}

int cvr_shm_writer_commit(cvr_shm_writer_t *w, uint64_t *generation, cvr_client_error_t *err)
{
    if (!w->writing) return cvrc_set_err(err, CVR_EINVAL, 0, "no write in progress");
    char msg[CVR_SHM_MSG_MAX] = "";
    uint64_t g = 0;
    int rc = cvr_shm_write_publish(&w->w, &g, msg, sizeof msg);   /* releases the lock either way */
    w->writing = 0;
    if (rc) return cvrc_set_err(err, code_of(rc), 0, "shared memory %s: %s", w->shm->name, msg);
    if (generation) *generation = g;
    return 0;
}

void cvr_shm_writer_abort(cvr_shm_writer_t *w)
{
    if (!w || !w->writing) return;
    cvr_shm_write_abort(&w->w);
    w->writing = 0;
}

int cvr_shm_writer_publish(cvr_shm_writer_t *w, const float *xyz, uint64_t *generation,
                           cvr_client_error_t *err)
{
    if (w->writing) return cvrc_set_err(err, CVR_EINVAL, 0, "a write is already in progress");
    char msg[CVR_SHM_MSG_MAX] = "";
    uint64_t g = 0;
    int rc = cvr_shm_publish_vertices(w->shm, xyz, 3 * w->shm->n_vertices, WRITE_TIMEOUT_MS, &g,
                                      msg, sizeof msg);
    if (rc) return cvrc_set_err(err, code_of(rc), 0, "shared memory %s: %s", w->shm->name, msg);
    if (generation) *generation = g;
    return 0;
}

/* The grid's block 0 segment of w (for its group word), mapped on first use. */
static int block0_of(cvr_shm_writer_t *w, cvr_client_error_t *err)
{
    if (w->block0) return 0;
    if (w->shm->block == 0) {
        w->block0 = w->shm;
        return 0;
    }
    const cvr_shm_header_t *h = w->shm->hdr;
    char name[256], msg[CVR_SHM_MSG_MAX] = "";
    if (!memchr(h->prefix, 0, sizeof h->prefix) || !memchr(h->id, 0, sizeof h->id) ||
        cvr_shm_block_name(h->prefix, h->id, 0, name, sizeof name))
        return cvrc_set_err(err, CVR_EFORMAT, 0, "shared memory %s: its header names no grid", w->shm->name);
    cvr_shm_t *s0 = NULL;
    int rc = cvr_shm_map(name, &s0, msg, sizeof msg);
    if (rc) return cvrc_set_err(err, code_of(rc), 0, "shared memory %s (block 0 of %s): %s", name, w->shm->name, msg);
    if (!cvr_shm_is_named(s0->hdr, h->prefix, h->id, 0) || s0->nblocks != w->shm->nblocks) {
        cvr_shm_unmap(s0);
        return cvrc_set_err(err, CVR_EFORMAT, 0, "shared memory %s is not block 0 of the grid of %s", name,
                            w->shm->name);
    }
    w->block0 = s0;
    return 0;
}

int cvr_shm_writer_commit_blocks(cvr_shm_writer_t *const *ws, int n, uint64_t *generations, cvr_client_error_t *err)
{
    if (n < 1 || n > CVR_MAX_BLOCKS || !ws) return cvrc_set_err(err, CVR_EINVAL, 0, "%d writers: want 1..%d", n, CVR_MAX_BLOCKS);
    int rc = 0;
    for (int i = 0; i < n && !rc; i++) {
        const cvr_shm_header_t *a = ws[0]->shm->hdr, *b = ws[i]->shm->hdr;
        if (!ws[i]->writing) rc = cvrc_set_err(err, CVR_EINVAL, 0, "writer %d has no write in progress", i);
        else if (strncmp(a->id, b->id, sizeof a->id) || strncmp(a->prefix, b->prefix, sizeof a->prefix))
            rc = cvrc_set_err(err, CVR_EINVAL, 0, "%s and %s are blocks of different grids", ws[0]->shm->name,
                              ws[i]->shm->name);
        for (int k = 0; k < i && !rc; k++)
            if (ws[k]->shm->block == ws[i]->shm->block)
                rc = cvrc_set_err(err, CVR_EINVAL, 0, "block %u is given twice", ws[i]->shm->block);
    }
    if (!rc && n > 1) rc = block0_of(ws[0], err);
    cvr_shm_write_t *w = rc ? NULL : calloc((size_t)n, sizeof *w);
    if (!rc && !w) rc = cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    if (rc) {   /* nothing published: every write given up */
        for (int i = 0; i < n; i++) cvr_shm_writer_abort(ws[i]);
        return rc;
    }
    for (int i = 0; i < n; i++) w[i] = ws[i]->w, ws[i]->writing = 0;
    char msg[CVR_SHM_MSG_MAX] = "";
    int src = cvr_shm_group_publish(n > 1 ? ws[0]->block0 : NULL, w, n, generations, NULL, WRITE_TIMEOUT_MS, msg,
                                    sizeof msg);
    free(w);
    if (src) return cvrc_set_err(err, code_of(src), 0, "shared memory of grid '%s': %s", ws[0]->shm->hdr->id, msg);
    return 0;
}

int cvr_shm_writer_publish_blocks(cvr_shm_writer_t *const *ws, int n, const float *const *xyz,
                                  uint64_t *generations, cvr_client_error_t *err)
{
    if (n < 1 || n > CVR_MAX_BLOCKS || !ws || !xyz)
        return cvrc_set_err(err, CVR_EINVAL, 0, "%d writers: want 1..%d", n, CVR_MAX_BLOCKS);
    for (int i = 0; i < n; i++) {
        float *back;
        int rc = cvr_shm_writer_begin(ws[i], &back, err);
        if (rc) {
            for (int k = 0; k < i; k++) cvr_shm_writer_abort(ws[k]);
            return rc;
        }
        memcpy(back, xyz[i], (size_t)ws[i]->shm->n_vertices * 12);
    }
    return cvr_shm_writer_commit_blocks(ws, n, generations, err);
}
