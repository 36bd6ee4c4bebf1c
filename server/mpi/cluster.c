/* cluster.c - cvrd serve --mpi (cluster.h): rank 0's render hook, the
 * other ranks' frame loop, the blocks they hold.
 *
 * Every exchange starts with one command from rank 0 (MPI_Ibcast of a
 * fixed cmd_t, ~30 KB): a frame (grid id, block dims and generations, the
 * render options and compiled transfer function as bytes, which blocks
 * rank 0 sends now), a load (a grid just made from PLOT3D files: the
 * owners read their blocks themselves), a forget (grid deleted) or quit.  Rank 0 remembers
 * which generation of each block it sent to which owner; an owner keeps
 * its blocks' positions, the rendered field and IBLANK (not the other
 * fields: a frame of another field sends the block again).  So an upload
 * to rank 0 (PUT, shared memory) reaches the owner with the next frame.
 * The idle wait for a command has no deadline (the daemon may be idle for
 * days); everything after it has the frame's.
 */
#include "mpi_int.h"

#include "cluster.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sys/mman.h>
#include <unistd.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvr_clock.h"
#include "cvr_shm.h"
#include "plot3d.h"

enum { CMD_FRAME = 1, CMD_FORGET = 2, CMD_QUIT = 3, CMD_LOAD = 4 };
#define ALL_FIELDS (-2)   /* held.field of a copy read from the file: every field, the grid's order */
#define CMD_MAGIC 0x31525643u   /* "CVR1" */
#define ID_MAX 80

typedef struct cmd {
    uint32_t          magic, kind;
    uint64_t          epoch;                      /* rank 0's count of forgets when the command was made */
    char              id[ID_MAX];
    uint32_t          nblocks;
    int32_t           field;                      /* the grid's field rendered, -1: none */
    char              field_name[CVR_FIELD_NAME_MAX];
    cvr_render_opts_t opts;                       /* pointers cleared */
    cvr_tf_t          tf;                         /* compiled */
    int32_t           dims[CVR_MAX_BLOCKS][3];
    uint64_t          gen[CVR_MAX_BLOCKS];        /* each block's generation on rank 0 */
    uint8_t           ship[CVR_MAX_BLOCKS];       /* 1: rank 0 sends the block to its owner now */
    uint8_t           blank[CVR_MAX_BLOCKS];      /* the block has an IBLANK mask */
    /* CMD_LOAD: block b is block in_file[b] of file file_of[b] (-1: not
     * read from a file) of the nfiles cvr_grid_file_t that follow. */
    uint32_t          nfiles;
    int64_t           max_vertices;
    int16_t           file_of[CVR_MAX_BLOCKS];
    int32_t           in_file[CVR_MAX_BLOCKS];
    /* CMD_FRAME with walls: the bytes of the blocks' shared face cells
     * (cvr_shared_pack) broadcast after the command */
    uint64_t          shared_bytes;
} cmd_t;

/* A block some rank holds: on rank 0 what it sent to the owner (g NULL), on
 * an owner its copy. */
typedef struct held {
    char        id[ID_MAX];
    int         block, owner;
    uint64_t    gen;
    int32_t     field;
    uint64_t    epoch;   /* the frame's epoch when it was sent */
    cvr_grid_t *g;
    cvr_shm_t  *seg;     /* an owner's segment of the block on its machine (in situ), or NULL */
    uint64_t    taken;   /* the segment's generation g holds */
    int         no_seg;  /* creating the segment failed once: not tried again */
} held_t;

/* Rank 0: grid `id` was last deleted at epoch `epoch`. */
typedef struct gone {
    char     id[ID_MAX];
    uint64_t epoch;
} gone_t;

struct cvr_cluster {
    cvr_mpi_t      *m;
    cvr_pool_t     *pool;
    pthread_mutex_t lock;   /* rank 0: one exchange at a time (MPI_THREAD_SERIALIZED) */
    pthread_mutex_t table;  /* rank 0: held, gone, epoch (a delete does not wait for a frame) */
    held_t         *held;
    int             nheld, cap;
    gone_t         *gone;
    int             ngone;
    uint64_t        epoch;
    cmd_t          *cmd;
    /* with walls (surfaces): where each block's boundary is shared in the
     * whole grid (found on rank 0, broadcast after the command as bytes,
     * wire, which shared_all's rest bits point into, on every rank), and
     * the same of the blocks this rank renders */
    cvr_shared_t    shared_all[CVR_MAX_BLOCKS], shared[CVR_MAX_BLOCKS];
    uint8_t        *wire;
    size_t          wire_cap;
    cvr_grid_t     *views;   /* ranks 1..: one field of a copy read from the file, per block of a frame */
    char            shm_prefix[CVR_SHM_PREFIX_MAX + 1];   /* ranks 1..: their blocks' segments ("": none) */
    /* rank 0, for GET /metrics (under table) */
    uint64_t        blocks_sent, bytes_sent, *blocks_read;   /* blocks_read: per rank */
};

int cvr_cluster_create(cvr_mpi_t *m, cvr_pool_t *pool, cvr_cluster_t **out, cvr_err_t *err)
{
    cvr_cluster_t *c = calloc(1, sizeof *c);
    cmd_t *cmd = aligned_alloc(64, (sizeof *cmd + 63) / 64 * 64);
    cvr_grid_t *views = calloc(CVR_MAX_BLOCKS, sizeof *views);
    uint64_t *nread = calloc((size_t)cvr_mpi_size(m), sizeof *nread);
    if (!c || !cmd || !views || !nread) {
        free(c), free(cmd), free(views), free(nread);
        return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    }
    c->m = m, c->pool = pool, c->cmd = cmd, c->views = views, c->blocks_read = nread;
    pthread_mutex_init(&c->lock, NULL);
    pthread_mutex_init(&c->table, NULL);
    *out = c;
    return 0;
}

static void drop(cvr_cluster_t *c, int i)
{
    held_t *h = &c->held[i];
    if (h->seg) {   /* this rank made it */
        char name[256];
        if (!cvr_shm_block_name(c->shm_prefix, h->id, h->block, name, sizeof name)) shm_unlink(name);
        cvr_shm_unmap(h->seg);
    }
    cvr_grid_destroy(c->held[i].g);
    c->held[i] = c->held[--c->nheld];
}

void cvr_cluster_destroy(cvr_cluster_t *c)
{
    if (!c) return;
    while (c->nheld) drop(c, c->nheld - 1);
    free(c->held);
    free(c->gone);
    free(c->cmd);
    free(c->wire);
    free(c->views);
    free(c->blocks_read);
    pthread_mutex_destroy(&c->lock);
    pthread_mutex_destroy(&c->table);
    free(c);
}

static held_t *find(cvr_cluster_t *c, const char *id, int block)
{
    for (int i = 0; i < c->nheld; i++)
        if (c->held[i].block == block && !strcmp(c->held[i].id, id)) return &c->held[i];
    return NULL;
}

/* The entry for (id, block), added if new; NULL when out of memory. */
static held_t *slot(cvr_cluster_t *c, const char *id, int block)
{
    held_t *h = find(c, id, block);
    if (h) return h;
    if (c->nheld == c->cap) {
        int cap = c->cap ? 2 * c->cap : 16;
        held_t *n = realloc(c->held, (size_t)cap * sizeof *n);
        if (!n) return NULL;
        c->held = n, c->cap = cap;
    }
    h = &c->held[c->nheld++];
    memset(h, 0, sizeof *h);
    snprintf(h->id, sizeof h->id, "%s", id);
    h->block = block;
    return h;
}

static void owners(const cmd_t *cmd, int nranks, int *owner)
{
    int64_t cells[CVR_MAX_BLOCKS];
    for (uint32_t b = 0; b < cmd->nblocks; b++)
        cells[b] = (int64_t)(cmd->dims[b][0] - 1) * (cmd->dims[b][1] - 1) * (cmd->dims[b][2] - 1);
    cvr_mpi_assign((int)cmd->nblocks, cells, nranks, owner);
}

static uint64_t gone_epoch(const cvr_cluster_t *c, const char *id)
{
    for (int i = 0; i < c->ngone; i++)
        if (!strcmp(c->gone[i].id, id)) return c->gone[i].epoch;
    return 0;
}

/* Broadcast c->cmd from rank 0 (deadline INFINITY: an owner's idle wait). */
static int bcast_cmd(cvr_cluster_t *c, double deadline, cvr_err_t *err)
{
    MPI_Request rq;
    int e = MPI_Ibcast(c->cmd, (int)sizeof *c->cmd, MPI_BYTE, 0, c->m->comm, &rq);
    if (e != MPI_SUCCESS) return cvr_mpi_fail(c->m, e, "MPI_Ibcast of a command", err);
    return cvr_mpi_wait(c->m, &rq, deadline, "the broadcast of a render", err);
}

/* The most bytes of shared face cells a frame of these blocks sends. */
static size_t shared_max(const cmd_t *cmd)
{
    const size_t z = cvr_shared_packed_max((int)cmd->nblocks, (const int32_t(*)[3])cmd->dims);
    return z < INT32_MAX ? z : INT32_MAX;
}

/* c->wire holds at least n bytes.  0, or -1 (no memory). */
static int wire_room(cvr_cluster_t *c, size_t n)
{
    if (n <= c->wire_cap) return 0;
    uint8_t *w = realloc(c->wire, n);
    if (!w) return -1;
    c->wire = w, c->wire_cap = n;
    return 0;
}

/* With walls, a frame's command is followed by the shared face cells of
 * the grid's blocks (cmd->shared_bytes of cvr_shared_pack, in c->wire on
 * rank 0), read on every rank into c->shared_all.  A length beyond what
 * such blocks can pack to, or bytes that are not theirs, take the job
 * down (cannot happen between ranks of one build). */
static int bcast_shared(cvr_cluster_t *c, double deadline, cvr_err_t *err)
{
    const cmd_t *cmd = c->cmd;
    if (cmd->opts.nsurfaces <= 0) return 0;
    cvr_mpi_t *m = c->m;
    const size_t len = (size_t)cmd->shared_bytes;
    if (cmd->shared_bytes > shared_max(cmd) || wire_room(c, len ? len : 1)) {
        m->down = 1;
        snprintf(m->why, sizeof m->why, "rank %d: %llu bytes of shared faces for %u blocks: refused", m->rank,
                 (unsigned long long)cmd->shared_bytes, cmd->nblocks);
        return cvr_err_set(err, CVR_EIO, "", "the distributed renderer is down: %s", m->why);
    }
    MPI_Request rq;
    int e = MPI_Ibcast(c->wire, (int)len, MPI_BYTE, 0, m->comm, &rq);
    if (e != MPI_SUCCESS) return cvr_mpi_fail(m, e, "MPI_Ibcast of the shared faces", err);
    int rc = cvr_mpi_wait(m, &rq, deadline, "the broadcast of the shared faces", err);
    if (!rc && cvr_shared_unpack(c->wire, len, (int)cmd->nblocks, (const int32_t(*)[3])cmd->dims, c->shared_all)) {
        m->down = 1;
        snprintf(m->why, sizeof m->why, "rank %d: the shared faces of a frame do not fit its blocks", m->rank);
        rc = cvr_err_set(err, CVR_EIO, "", "the distributed renderer is down: %s", m->why);
    }
    return rc;
}

/* The parts of block b that travel: positions, the field, the mask. */
static int block_msgs(cvr_grid_t *g, int b, int field, MPI_Comm comm, int peer, int send, MPI_Request rq[3], int *nrq)
{
    *nrq = 0;
    const int tag = 4 * b;
    int e = send ? MPI_Isend(g->xyz, (int)(3 * g->n_vertices), MPI_FLOAT, peer, tag, comm, &rq[(*nrq)++])
                 : MPI_Irecv(g->xyz, (int)(3 * g->n_vertices), MPI_FLOAT, peer, tag, comm, &rq[(*nrq)++]);
    if (e == MPI_SUCCESS && field >= 0)
        e = send ? MPI_Isend(g->fields[field].values, (int)g->n_vertices, MPI_FLOAT, peer, tag + 1, comm, &rq[(*nrq)++])
                 : MPI_Irecv(g->fields[field].values, (int)g->n_vertices, MPI_FLOAT, peer, tag + 1, comm, &rq[(*nrq)++]);
    if (e == MPI_SUCCESS && g->blank)
        e = send ? MPI_Isend(g->blank, (int)g->n_vertices, MPI_BYTE, peer, tag + 2, comm, &rq[(*nrq)++])
                 : MPI_Irecv(g->blank, (int)g->n_vertices, MPI_BYTE, peer, tag + 2, comm, &rq[(*nrq)++]);
    return e;
}

/* The whole grid's bounds from every rank's blocks (MPI_Iallreduce, on
 * every rank of a frame): a block moved in situ on its owner's machine
 * moves them for everyone, so the view is the one-process view of the
 * blocks as they are. */
static int whole_bounds(cvr_cluster_t *c, const cvr_blocks_t *mine, double deadline, float out[6], cvr_err_t *err)
{
    float v[6] = { INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY };   /* min, -max per axis */
    for (int b = 0; b < mine->n; b++)
        for (int a = 0; a < 3; a++) {
            v[2 * a] = fminf(v[2 * a], mine->b[b]->bounds[2 * a]);
            v[2 * a + 1] = fminf(v[2 * a + 1], -mine->b[b]->bounds[2 * a + 1]);
        }
    MPI_Request rq;
    int e = MPI_Iallreduce(MPI_IN_PLACE, v, 6, MPI_FLOAT, MPI_MIN, c->m->comm, &rq);
    if (e != MPI_SUCCESS) return cvr_mpi_fail(c->m, e, "MPI_Iallreduce of the bounds", err);
    int rc = cvr_mpi_wait(c->m, &rq, deadline, "the grid's bounds", err);
    for (int a = 0; !rc && a < 3; a++) out[2 * a] = v[2 * a], out[2 * a + 1] = -v[2 * a + 1];
    return rc;
}

/* ---- rank 0 ------------------------------------------------------------------ */
int cvr_cluster_render(void *ctx, const char *id, const cvr_blocks_t *grid, const cvr_render_opts_t *o,
                       cvr_image_t *image, cvr_render_stats_t *st, cvr_err_t *err)
{
    cvr_cluster_t *c = ctx;
    cvr_mpi_t *m = c->m;
    memset(image, 0, sizeof *image);
    /* One block, or one rank: the one-process render, bit for bit the same. */
    if (grid->n == 1 || m->size == 1) return cvr_render_blocks(c->pool, grid, o, image, st, err);
    if (strlen(id) >= ID_MAX) return cvr_err_set(err, CVR_EINVAL, "grid", "grid id too long for the cluster");
    if (o->field < -1 || o->field >= grid->nfields || !o->tf)
        return cvr_err_set(err, CVR_EINVAL, "field", "field index %d out of range", o->field);
    for (int b = 0; b < grid->n; b++)
        if (3 * grid->b[b]->n_vertices > INT32_MAX)
            return cvr_err_set(err, CVR_ELIMIT, "grid", "block %d of %lld vertices is too large to send between ranks",
                               b, (long long)grid->b[b]->n_vertices);
    pthread_mutex_lock(&c->lock);
    const double t0 = cvr_now_ms(), deadline = t0 + m->timeout_ms;
    int rc = 0;
    if (m->down) {
        rc = cvr_err_set(err, CVR_EIO, "", "the distributed renderer is down: %s", m->why);
        goto out;
    }
    cmd_t *cmd = c->cmd;
    memset(cmd, 0, sizeof *cmd);
    cmd->magic = CMD_MAGIC, cmd->kind = CMD_FRAME;
    snprintf(cmd->id, sizeof cmd->id, "%s", id);
    cmd->nblocks = (uint32_t)grid->n;
    cmd->field = o->field;
    if (o->field >= 0) snprintf(cmd->field_name, sizeof cmd->field_name, "%s", grid->b[0]->fields[o->field].name);
    cmd->opts = *o;
    cmd->opts.tf = NULL, cmd->opts.cancel = NULL, cmd->opts.trace = NULL, cmd->opts.on_segment = NULL;
    cmd->opts.on_segment_arg = NULL, cmd->opts.view_bounds = NULL, cmd->opts.run_sink = NULL;
    cmd->opts.run_sink_arg = NULL, cmd->opts.trace_x = cmd->opts.trace_y = -1;
    cmd->opts.shared_faces = NULL, cmd->opts.on_rows = NULL, cmd->opts.on_rows_arg = NULL;
    cmd->opts.field = o->field >= 0 ? 0 : -1;   /* an owner's copy holds the one field */
    cmd->tf = *o->tf;
    int owner[CVR_MAX_BLOCKS];
    for (int b = 0; b < grid->n; b++) {
        memcpy(cmd->dims[b], grid->b[b]->dims, sizeof cmd->dims[b]);
        cmd->gen[b] = grid->b[b]->generation;
        cmd->blank[b] = grid->b[b]->blank != NULL;
    }
    /* a face one block shares with a block of another rank is no wall
     * either: the shared cells (the daemon's, kept per grid version, or
     * found here) go to every rank as bytes */
    if (o->nsurfaces > 0) {
        cvr_shared_t *own = NULL;
        const cvr_shared_t *sh = o->shared_faces;
        if (!sh) {
            uint8_t want[CVR_MAX_BLOCKS];
            cvr_surfaces_want(grid, o, want);
            own = calloc((size_t)grid->n, sizeof *own);
            rc = own ? cvr_blocks_shared(grid, want, own) : CVR_ENOMEM;
            sh = own;
        }
        const size_t len = rc ? 0 : cvr_shared_packed_size(sh, grid->n, (const int32_t(*)[3])cmd->dims);
        if (!rc && len > shared_max(cmd))
            rc = cvr_err_set(err, CVR_ELIMIT, "surfaces", "the shared faces (%zu bytes) are too large to send between "
                             "ranks", len);
        else if (!rc && wire_room(c, len ? len : 1))
            rc = CVR_ENOMEM;
        if (!rc) cvr_shared_pack(sh, grid->n, (const int32_t(*)[3])cmd->dims, c->wire);
        cmd->shared_bytes = len;
        cvr_shared_free(own, own ? grid->n : 0);
        free(own);
        if (rc == CVR_ENOMEM) cvr_err_set(err, rc, "", "out of memory (shared faces)");
        if (rc) goto out;
    }
    owners(cmd, m->size, owner);
    pthread_mutex_lock(&c->table);
    cmd->epoch = c->epoch;
    const uint64_t gone_at = gone_epoch(c, id);
    for (int b = 0; b < grid->n; b++) {
        if (owner[b] == 0) continue;
        const held_t *h = find(c, id, b);
        cmd->ship[b] = !h || h->gen != cmd->gen[b] || (h->field != o->field && h->field != ALL_FIELDS) ||
                       h->owner != owner[b] || h->epoch < gone_at;
    }
    pthread_mutex_unlock(&c->table);
    if ((rc = bcast_cmd(c, deadline, err)) || (rc = bcast_shared(c, deadline, err))) goto out;
    /* the blocks whose owners hold an older generation */
    for (int b = 0; b < grid->n; b++) {
        if (!cmd->ship[b]) continue;
        MPI_Request rq[3];
        int nrq, e = block_msgs(grid->b[b], b, o->field, m->comm, owner[b], 1, rq, &nrq);
        if (e != MPI_SUCCESS) {
            rc = cvr_mpi_fail(m, e, "MPI_Isend of a block", err);
            goto out;
        }
        for (int i = 0; i < nrq; i++)
            if ((rc = cvr_mpi_wait(m, &rq[i], deadline, "sending a block to its owner", err))) goto out;
        pthread_mutex_lock(&c->table);
        held_t *h = slot(c, id, b);
        if (h) h->gen = cmd->gen[b], h->field = o->field, h->owner = owner[b], h->epoch = cmd->epoch;
        c->blocks_sent++;
        c->bytes_sent += (uint64_t)grid->b[b]->n_vertices * (12 + (o->field >= 0 ? 4 : 0) + (grid->b[b]->blank ? 1 : 0));
        pthread_mutex_unlock(&c->table);
    }
    const double t_ship = cvr_now_ms() - t0;
    /* rank 0's own blocks: views into the pinned grid */
    cvr_grid_t *mineb[CVR_MAX_BLOCKS];
    uint32_t index[CVR_MAX_BLOCKS];
    cvr_blocks_t mine = { .b = mineb, .index = index, .nfields = grid->nfields };
    cvr_shared_t *shared = c->shared;
    for (int b = 0; b < grid->n; b++)
        if (owner[b] == 0) mineb[mine.n] = grid->b[b], shared[mine.n] = c->shared_all[b], index[mine.n++] = (uint32_t)b;
    if (mine.n) cvr_blocks_update(&mine);
    cvr_render_opts_t lo = *o;
    lo.shared_faces = shared;
    float bounds[6];
    if ((rc = whole_bounds(c, &mine, deadline, bounds, err))) goto out;
    cvr_mpi_frame_stats_t fs;
    rc = cvr_mpi_frame(m, c->pool, &mine, bounds, &lo, image, &fs, err);
    if (!rc && st) {
        memset(st, 0, sizeof *st);
        st->lost_x = st->lost_y = -1;
        st->entry_ms = t_ship;
        st->traversal_ms = fs.render_ms;
        st->composite_ms = fs.exchange_ms + fs.composite_ms + fs.gather_ms;
        st->total_ms = cvr_now_ms() - t0;
        st->rays = (uint64_t)o->width * o->height;
        st->bytes = fs.bytes_peak;
        st->workers = cvr_pool_size(c->pool);
    }
out:
    pthread_mutex_unlock(&c->lock);
    return rc;
}

/* Rank 0, a grid just created from PLOT3D files: the owners of its other
 * blocks read them from the same files (a shared file system), then say
 * which they could read; those are never sent.  A block an owner could
 * not read (another file system, the file changed) is sent by the first
 * frame that needs it, as for a grid made any other way. */
void cvr_cluster_created(void *ctx, const char *id, const cvr_blocks_t *grid, const cvr_grid_files_t *files)
{
    cvr_cluster_t *c = ctx;
    cvr_mpi_t *m = c->m;
    if (m->size == 1 || grid->n < 2 || !files || files->nfiles < 1 || files->nblocks != grid->n ||
        strlen(id) >= ID_MAX)
        return;
    pthread_mutex_lock(&c->lock);
    cmd_t *cmd = c->cmd;
    memset(cmd, 0, sizeof *cmd);
    cmd->magic = CMD_MAGIC, cmd->kind = CMD_LOAD;
    snprintf(cmd->id, sizeof cmd->id, "%s", id);
    cmd->nblocks = (uint32_t)grid->n;
    cmd->nfiles = (uint32_t)files->nfiles;
    cmd->max_vertices = cvr_blocks_vertices(grid);
    for (int b = 0; b < grid->n; b++) memcpy(cmd->dims[b], grid->b[b]->dims, sizeof cmd->dims[b]);
    int owner[CVR_MAX_BLOCKS], remote = 0;
    owners(cmd, m->size, owner);
    for (int b = 0; b < grid->n; b++) {
        cmd->gen[b] = 1;   /* a created block's first generation (store.h) */
        cmd->file_of[b] = (int16_t)(owner[b] ? files->file_of[b] : -1);
        cmd->in_file[b] = files->block_in_file[b];
        remote += cmd->file_of[b] >= 0;
    }
    uint8_t *got = remote && !m->down ? calloc((size_t)m->size, CVR_MAX_BLOCKS) : NULL;
    if (!got) goto out;
    pthread_mutex_lock(&c->table);
    cmd->epoch = c->epoch;
    pthread_mutex_unlock(&c->table);
    const double deadline = cvr_now_ms() + m->timeout_ms;
    cvr_err_t e = { 0 };
    MPI_Request rq;
    uint8_t none[CVR_MAX_BLOCKS] = { 0 };
    int rc = bcast_cmd(c, deadline, &e), x;
    if (!rc && (x = MPI_Ibcast(files->file, (int)(cmd->nfiles * sizeof *files->file), MPI_BYTE, 0, m->comm, &rq)))
        rc = cvr_mpi_fail(m, x, "MPI_Ibcast of the files of a grid", &e);
    else if (!rc)
        rc = cvr_mpi_wait(m, &rq, deadline, "the broadcast of a grid's files", &e);
    if (!rc && (x = MPI_Igather(none, CVR_MAX_BLOCKS, MPI_BYTE, got, CVR_MAX_BLOCKS, MPI_BYTE, 0, m->comm, &rq)))
        rc = cvr_mpi_fail(m, x, "MPI_Igather of the blocks read", &e);
    else if (!rc)
        rc = cvr_mpi_wait(m, &rq, deadline, "the ranks reading their blocks", &e);
    if (rc) {
        fprintf(stderr, "cvrd: grid '%s': the ranks could not read their blocks: %s\n", id, e.msg);
        goto out;
    }
    pthread_mutex_lock(&c->table);
    int nread = 0;
    for (int b = 0; b < grid->n; b++) {
        if (cmd->file_of[b] < 0 || !got[(size_t)owner[b] * CVR_MAX_BLOCKS + (size_t)b]) continue;
        held_t *h = slot(c, id, b);
        if (!h) continue;   /* no memory for the record: the block is sent */
        h->gen = cmd->gen[b], h->field = ALL_FIELDS, h->owner = owner[b], h->epoch = cmd->epoch;
        c->blocks_read[owner[b]]++;
        nread++;
    }
    pthread_mutex_unlock(&c->table);
    if (nread < remote)
        fprintf(stderr, "cvrd: grid '%s': %d of %d blocks were not read by their ranks (rank 0 sends them)\n", id,
                remote - nread, remote);
out:
    free(got);
    pthread_mutex_unlock(&c->lock);
}

char *cvr_cluster_metrics(void *ctx)
{
    cvr_cluster_t *c = ctx;
    size_t cap = 1024 + 48 * (size_t)c->m->size, len = 0;
    char *t = malloc(cap);
    if (!t) return NULL;
    pthread_mutex_lock(&c->table);
    len += (size_t)snprintf(t + len, cap - len,
        "# HELP cvrd_mpi_ranks Ranks of the MPI job\n# TYPE cvrd_mpi_ranks gauge\ncvrd_mpi_ranks %d\n"
        "# HELP cvrd_mpi_down 1 once a rank stopped answering (multi-block renders fail)\n"
        "# TYPE cvrd_mpi_down gauge\ncvrd_mpi_down %d\n"
        "# HELP cvrd_mpi_blocks_sent_total Blocks rank 0 sent to the ranks that own them\n"
        "# TYPE cvrd_mpi_blocks_sent_total counter\ncvrd_mpi_blocks_sent_total %llu\n"
        "# HELP cvrd_mpi_block_bytes_sent_total Bytes of the blocks sent (positions, the rendered field, IBLANK)\n"
        "# TYPE cvrd_mpi_block_bytes_sent_total counter\ncvrd_mpi_block_bytes_sent_total %llu\n"
        "# HELP cvrd_mpi_blocks_read_total Blocks a rank read from PLOT3D files itself\n"
        "# TYPE cvrd_mpi_blocks_read_total counter\n",
        c->m->size, c->m->down, (unsigned long long)c->blocks_sent, (unsigned long long)c->bytes_sent);
    for (int r = 1; r < c->m->size && len < cap; r++)
        len += (size_t)snprintf(t + len, cap - len, "cvrd_mpi_blocks_read_total{rank=\"%d\"} %llu\n", r,
                                (unsigned long long)c->blocks_read[r]);
    pthread_mutex_unlock(&c->table);
    return t;
}

static void send_simple(cvr_cluster_t *c, uint32_t kind, const char *id, uint64_t epoch)
{
    cvr_err_t e;
    pthread_mutex_lock(&c->lock);
    if (!c->m->down && c->m->size > 1) {
        memset(c->cmd, 0, sizeof *c->cmd);
        c->cmd->magic = CMD_MAGIC, c->cmd->kind = kind, c->cmd->epoch = epoch;
        snprintf(c->cmd->id, sizeof c->cmd->id, "%s", id ? id : "");
        if (bcast_cmd(c, cvr_now_ms() + c->m->timeout_ms, &e)) fprintf(stderr, "cvrd: %s\n", e.msg);
    }
    pthread_mutex_unlock(&c->lock);
}

/* Why epochs: a frame in flight may still send the deleted grid's blocks
 * and record them after this; a frame made at or after epoch e never
 * trusts a record older than e, and an owner drops on FORGET(e) only the
 * copies of frames before e (not those of a new grid of the same id that
 * a later frame already sent). */
void cvr_cluster_forget(void *ctx, const char *id)
{
    cvr_cluster_t *c = ctx;
    if (strlen(id) >= ID_MAX) return;
    pthread_mutex_lock(&c->table);
    uint64_t e = ++c->epoch;
    int i = 0;
    while (i < c->ngone && strcmp(c->gone[i].id, id)) i++;
    if (i == c->ngone) {
        gone_t *n = realloc(c->gone, ((size_t)c->ngone + 1) * sizeof *n);
        if (n) c->gone = n, memset(&n[i], 0, sizeof n[i]), snprintf(n[i].id, sizeof n[i].id, "%s", id), c->ngone++;
    }
    if (i < c->ngone) c->gone[i].epoch = e;
    else   /* no memory for the record: forget every grid */
        while (c->nheld) drop(c, c->nheld - 1);
    for (int j = c->nheld - 1; j >= 0; j--)
        if (!strcmp(c->held[j].id, id)) drop(c, j);
    pthread_mutex_unlock(&c->table);
    send_simple(c, CMD_FORGET, id, e);
}

void cvr_cluster_quit(cvr_cluster_t *c)
{
    if (c) send_simple(c, CMD_QUIT, NULL, 0);
}

/* ---- ranks 1.. --------------------------------------------------------------- */

int cvr_cluster_set_shm_prefix(cvr_cluster_t *c, const char *prefix, cvr_err_t *err)
{
    const size_t n = strlen(prefix);
    if (n < 2 || n > CVR_SHM_PREFIX_MAX || prefix[0] != '/' || strchr(prefix + 1, '/') || strchr(prefix, '@'))
        return cvr_err_set(err, CVR_EINVAL, "shm-prefix", "shared-memory prefix '%s' must be '/' and 1..%d characters "
                           "without '/' or '@'", prefix, CVR_SHM_PREFIX_MAX - 1);
    snprintf(c->shm_prefix, sizeof c->shm_prefix, "%s", prefix);
    return 0;
}

/* In situ: the segment {prefix}{id}@{b} of a block this rank holds, made
 * from its copy (generation 1), so a simulator on this machine can publish
 * the block's vertices there.  An object of that name already there (rank
 * 0's own store on the same machine and prefix) is left alone: this rank
 * then has no segment of the block. */
static void make_segment(cvr_cluster_t *c, held_t *h, uint32_t nblocks)
{
    if (!c->shm_prefix[0] || h->seg || h->no_seg) return;
    const cvr_grid_t *g = h->g;
    char names[CVR_MAX_FIELDS][CVR_SHM_NAME_MAX];
    const float *fields[CVR_MAX_FIELDS];
    for (int f = 0; f < g->nfields; f++) {
        snprintf(names[f], sizeof names[f], "%s", g->fields[f].name);
        fields[f] = g->fields[f].values;
    }
    char msg[256], name[256];
    int rc = cvr_shm_create(c->shm_prefix, h->id, h->block, (int)nblocks, g->dims, g->nfields,
                            (const char (*)[CVR_SHM_NAME_MAX])names, g->xyz, fields, g->blank, &h->seg, msg, sizeof msg);
    cvr_shm_header_t hd;
    if (rc == CVR_SHM_EEXIST && !cvr_shm_block_name(c->shm_prefix, h->id, h->block, name, sizeof name) &&
        !cvr_shm_peek(name, &hd, NULL, 0) && hd.reader_pid && kill((pid_t)hd.reader_pid, 0) && errno == ESRCH) {
        /* left by a rank of an earlier job that was ended (its process is gone): ours to replace */
        shm_unlink(name);
        rc = cvr_shm_create(c->shm_prefix, h->id, h->block, (int)nblocks, g->dims, g->nfields,
                            (const char (*)[CVR_SHM_NAME_MAX])names, g->xyz, fields, g->blank, &h->seg, msg, sizeof msg);
    }
    if (rc) {
        fprintf(stderr, "cvrd: rank %d: no segment of block %d of grid '%s' on this machine: %s\n", c->m->rank,
                h->block, h->id, msg);
        h->seg = NULL, h->no_seg = 1;
        return;
    }
    h->taken = cvr_shm_generation(h->seg);
}

/* A copy that changed (sent by rank 0) is published into the segment too,
 * so the segment always shows what this rank renders. */
static void publish_copy(cvr_cluster_t *c, held_t *h)
{
    if (!h->seg) return;
    char msg[256];
    uint64_t gen;
    if (cvr_shm_publish_vertices(h->seg, h->g->xyz, 3 * h->g->n_vertices, c->m->timeout_ms, &gen, msg, sizeof msg))
        fprintf(stderr, "cvrd: rank %d: block %d of grid '%s': %s\n", c->m->rank, h->block, h->id, msg);
    else
        h->taken = gen;
}

/* Before a frame: a newer generation in the block's segment (a simulator
 * published there) becomes the copy's positions. */
static void take_segment(held_t *h)
{
    if (!h->seg || cvr_shm_generation(h->seg) == h->taken) return;
    uint64_t gen;
    const int slot = cvr_shm_read_begin(h->seg, &gen);
    memcpy(h->g->xyz, cvr_shm_slot_xyz(h->seg, slot), (size_t)h->g->n_vertices * 3 * sizeof(float));
    cvr_shm_read_end(h->seg, slot);
    cvr_grid_update_bounds(h->g);
    h->taken = gen;
}

/* Receive the shipped blocks this rank owns into new copies.  0, or
 * CVR_EIO (the job is down). */
static int receive_blocks(cvr_cluster_t *c, const cmd_t *cmd, const int *owner, double deadline, cvr_err_t *err)
{
    cvr_mpi_t *m = c->m;
    for (uint32_t b = 0; b < cmd->nblocks; b++) {
        if (owner[b] != m->rank || !cmd->ship[b]) continue;
        const char *names[1] = { cmd->field_name };
        cvr_grid_t *g = NULL;
        held_t *h = slot(c, cmd->id, (int)b);
        if (!h || cvr_grid_create(cmd->dims[b], cmd->field >= 0 ? 1 : 0, names, cmd->blank[b], &g, err)) {
            /* Rank 0 is sending it: without room for it the job cannot go on. */
            char why[160];
            snprintf(why, sizeof why, "rank %d: no memory for block %u of %s", m->rank, b, cmd->id);
            fprintf(stderr, "cvrd: %s\n", why);
            return cvr_mpi_fail(m, MPI_ERR_NO_MEM, "receiving a block", err);
        }
        MPI_Request rq[3];
        int nrq, e = block_msgs(g, (int)b, cmd->field >= 0 ? 0 : -1, m->comm, 0, 0, rq, &nrq);
        if (e != MPI_SUCCESS) {
            cvr_grid_destroy(g);
            return cvr_mpi_fail(m, e, "MPI_Irecv of a block", err);
        }
        for (int i = 0; i < nrq; i++)
            if (cvr_mpi_wait(m, &rq[i], deadline, "receiving a block from rank 0", err)) {
                /* the others are still in flight: leak g rather than free memory MPI may write */
                return CVR_EIO;
            }
        g->generation = cmd->gen[b];
        cvr_grid_update_bounds(g);
        if (cmd->field >= 0) cvr_grid_update_range(g, 0);
        cvr_grid_destroy(h->g);
        h->g = g, h->gen = cmd->gen[b], h->field = cmd->field, h->owner = m->rank, h->epoch = cmd->epoch;
        if (h->seg) publish_copy(c, h);
        else make_segment(c, h, cmd->nblocks);
    }
    return 0;
}

/* CMD_LOAD: read this rank's blocks of the grid from its files, then tell
 * rank 0 which it read.  0, or CVR_EIO (the job is down). */
static int read_blocks(cvr_cluster_t *c, cvr_err_t *err)
{
    cvr_mpi_t *m = c->m;
    const cmd_t *cmd = c->cmd;
    const double deadline = cvr_now_ms() + m->timeout_ms;
    const uint32_t nf = cmd->nfiles <= CVR_MAX_BLOCKS ? cmd->nfiles : 0;   /* more cannot happen: same build */
    cvr_grid_file_t *files = calloc(nf ? nf : 1, sizeof *files);
    if (!files) return cvr_mpi_fail(m, MPI_ERR_NO_MEM, "receiving the files of a grid", err);
    MPI_Request rq;
    int x = MPI_Ibcast(files, (int)(nf * sizeof *files), MPI_BYTE, 0, m->comm, &rq);
    int rc = x ? cvr_mpi_fail(m, x, "MPI_Ibcast of the files of a grid", err)
               : cvr_mpi_wait(m, &rq, deadline, "the broadcast of a grid's files", err);
    if (rc) {
        free(files);
        return rc;
    }
    int owner[CVR_MAX_BLOCKS];
    uint8_t got[CVR_MAX_BLOCKS] = { 0 };
    owners(cmd, m->size, owner);
    for (uint32_t f = 0; f < nf; f++) {
        int want[CVR_MAX_BLOCKS], at[CVR_MAX_BLOCKS], n = 0;
        for (uint32_t b = 0; b < cmd->nblocks; b++)
            if (owner[b] == m->rank && cmd->file_of[b] == (int)f) want[n] = cmd->in_file[b], at[n++] = (int)b;
        if (!n) continue;
        files[f].xyz[PATH_MAX - 1] = files[f].q[PATH_MAX - 1] = 0;
        cvr_plot3d_opts_t o = { .block = CVR_PLOT3D_ALL_BLOCKS, .iblank = files[f].iblank,
                                .max_vertices = cmd->max_vertices };
        cvr_blocks_t set;
        cvr_err_t e = { 0 };
        if (cvr_plot3d_load_chosen(files[f].xyz, files[f].q[0] ? files[f].q : NULL, &o, want, n, &set, &e)) {
            fprintf(stderr, "cvrd: rank %d: grid '%s': %s (rank 0 sends its blocks)\n", m->rank, cmd->id, e.msg);
            continue;
        }
        for (int i = 0; i < n; i++) {
            const int b = at[i];
            cvr_grid_t *g = set.b[i];
            held_t *h = memcmp(g->dims, cmd->dims[b], sizeof g->dims) ? NULL : slot(c, cmd->id, b);
            if (!h) {
                fprintf(stderr, "cvrd: rank %d: grid '%s': block %d of %s is not rank 0's block %d (rank 0 sends it)\n",
                        m->rank, cmd->id, want[i], files[f].xyz, b);
                continue;   /* destroyed with the set */
            }
            g->generation = cmd->gen[b];
            cvr_grid_destroy(h->g);
            h->g = g, h->gen = cmd->gen[b], h->field = ALL_FIELDS, h->owner = m->rank, h->epoch = cmd->epoch;
            set.b[i] = NULL;   /* the copy's now */
            got[b] = 1;
            if (h->seg) publish_copy(c, h);
            else make_segment(c, h, cmd->nblocks);
        }
        for (int i = 0; i < n; i++) cvr_grid_destroy(set.b[i]);
        set.owned = 0;
        cvr_blocks_free(&set);
    }
    free(files);
    x = MPI_Igather(got, CVR_MAX_BLOCKS, MPI_BYTE, NULL, CVR_MAX_BLOCKS, MPI_BYTE, 0, m->comm, &rq);
    return x ? cvr_mpi_fail(m, x, "MPI_Igather of the blocks read", err)
             : cvr_mpi_wait(m, &rq, deadline, "telling rank 0 the blocks read", err);
}

/* The job is down on this rank: rank 0 decides when it ends (MPI_Abort at
 * its shutdown, which ends every rank).  Leaving earlier would make
 * mpirun end the job at once, rank 0's HTTP service with it. */
static int wait_for_the_end(cvr_cluster_t *c)
{
    fprintf(stderr, "cvrd: rank %d: the distributed renderer is down (%s); waiting for rank 0 to end the job\n",
            c->m->rank, c->m->why);
    signal(SIGTERM, SIG_DFL);
    for (;;) pause();
    return CVR_EIO;
}

int cvr_cluster_serve(cvr_cluster_t *c)
{
    cvr_mpi_t *m = c->m;
    signal(SIGINT, SIG_IGN);
    signal(SIGTERM, SIG_IGN);
    cmd_t *cmd = c->cmd;
    for (;;) {
        cvr_err_t err = { 0 };
        if (bcast_cmd(c, INFINITY, &err)) return wait_for_the_end(c);
        if (cmd->magic != CMD_MAGIC) {
            fprintf(stderr, "cvrd: rank %d: a command from rank 0 of another build (magic %08x)\n", m->rank, cmd->magic);
            m->down = 1;
            snprintf(m->why, sizeof m->why, "rank %d got a command of another build", m->rank);
            return wait_for_the_end(c);
        }
        cmd->id[ID_MAX - 1] = 0;
        if (cmd->kind == CMD_QUIT) return 0;
        if (cmd->kind == CMD_LOAD) {
            if (read_blocks(c, &err)) return wait_for_the_end(c);
            continue;
        }
        if (cmd->kind == CMD_FORGET) {
            for (int i = c->nheld - 1; i >= 0; i--)
                if (!strcmp(c->held[i].id, cmd->id) && c->held[i].epoch < cmd->epoch) drop(c, i);
            continue;
        }
        const double deadline = cvr_now_ms() + m->timeout_ms;
        int owner[CVR_MAX_BLOCKS];
        if (cmd->nblocks < 1 || cmd->nblocks > CVR_MAX_BLOCKS) cmd->nblocks = 1;   /* cannot happen: same build */
        owners(cmd, m->size, owner);
        if (bcast_shared(c, deadline, &err) || receive_blocks(c, cmd, owner, deadline, &err))
            return wait_for_the_end(c);
        cvr_grid_t *mineb[CVR_MAX_BLOCKS];
        uint32_t index[CVR_MAX_BLOCKS];
        cvr_blocks_t mine = { .b = mineb, .index = index, .nfields = cmd->field >= 0 ? 1 : 0 };
        cvr_shared_t *shared = c->shared;
        int missing = 0;
        for (uint32_t b = 0; b < cmd->nblocks; b++) {
            if (owner[b] != m->rank) continue;
            held_t *h = find(c, cmd->id, (int)b);
            if (!h || !h->g || h->gen != cmd->gen[b] || (h->field != cmd->field && h->field != ALL_FIELDS)) {
                missing = 1;
                continue;
            }
            take_segment(h);
            cvr_grid_t *g = h->g;
            if (h->field == ALL_FIELDS) {   /* the frame's field as field 0, as a sent copy holds it */
                g = &c->views[mine.n];
                *g = *h->g;
                g->storage = NULL;
                g->nfields = cmd->field >= 0 ? 1 : 0;
                if (cmd->field >= 0 && cmd->field < h->g->nfields) g->fields[0] = h->g->fields[cmd->field];
                else if (cmd->field >= 0) missing = 1;
            }
            mineb[mine.n] = g, shared[mine.n] = c->shared_all[b], index[mine.n++] = b;
        }
        if (mine.n) cvr_blocks_update(&mine);
        cvr_render_opts_t o = cmd->opts;
        o.tf = &cmd->tf;
        o.shared_faces = shared;
        float bounds[6];
        if (whole_bounds(c, &mine, deadline, bounds, &err)) return wait_for_the_end(c);
        cvr_image_t none;
        int rc = cvr_mpi_frame(m, c->pool, missing ? NULL : &mine, bounds, &o, &none, NULL, &err);
        cvr_image_free(&none);
        if (rc && m->down) return wait_for_the_end(c);
        if (rc) fprintf(stderr, "cvrd: rank %d: a frame of %s failed: %s\n", m->rank, cmd->id, err.msg);
    }
}
