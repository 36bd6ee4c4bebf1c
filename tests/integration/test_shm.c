/* test_shm.c - the shared-memory protocol of proto/cvr_shm.h, without the
 * daemon: creation and validation (refusing foreign, old and truncated
 * segments), reader pinning, publication, failed publishes changing
 * nothing, per-array versions (a vertex-only stream never copies fields),
 * field addition, a dead writer's lock and a dead daemon's reader counts
 * being taken over, and a torture run: one writer publishing thousands of
 * generations while reader threads check that every snapshot is whole;
 * groups (several blocks published together): all or nothing, readers wait
 * for a group under way (bounded, not for a dead writer), recovery, and a
 * torture run in which no pinned set of blocks mixes two steps.
 */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "cvr_shm.h"
#include "testutil.h"

static char g_prefix[64];
static char *name_of(const char *id)
{
    static char buf[8][128];
    static int k;
    char *b = buf[k++ % 8];
    snprintf(b, 128, "%s%s", g_prefix, id);
    return b;
}

static const int32_t DIMS[3] = { 8, 6, 5 };
#define NV (8 * 6 * 5)
static char NAMES[2][CVR_SHM_NAME_MAX] = { "rho", "temp" };

static cvr_shm_t *make(const char *id, float xyz_val, float f0, float f1)
{
    static float xyz[3 * NV], a[NV], b[NV];
    for (int i = 0; i < 3 * NV; i++) xyz[i] = xyz_val + (float)(i % 3);
    for (int i = 0; i < NV; i++) a[i] = f0 + (float)i, b[i] = f1;
    const float *fields[2] = { a, b };
    cvr_shm_t *s = NULL;
    char msg[256];
    int rc = cvr_shm_create(g_prefix, id, 0, 1, DIMS, 2, (const char (*)[CVR_SHM_NAME_MAX])NAMES, xyz,
                            fields, NULL, &s, msg, sizeof msg);
    TU_CHECK(rc == 0, "create %s: %s", id, msg);
    return s;
}

static void test_create_and_validate(void)
{
    cvr_shm_t *s = make("a", 0, 10, 7);
    if (!s) return;
    char msg[256];
    cvr_shm_t *dup = NULL;
    TU_CHECK(cvr_shm_create(g_prefix, "a", 0, 1, DIMS, 0, NULL, NULL, NULL, NULL, &dup, msg, sizeof msg) ==
              CVR_SHM_EEXIST, "create twice -> EEXIST");
    cvr_shm_t *m = NULL;
    TU_CHECK(cvr_shm_map(name_of("a"), &m, msg, sizeof msg) == 0, "map: %s", msg);
    if (!m) return;
    TU_CHECK(m->hdr->n_vertices == NV && m->hdr->dims[2] == 5 && !strcmp(m->hdr->id, "a"), "header");
    TU_CHECK(m->size == cvr_shm_segment_bytes(NV, 0), "size");
    uint64_t g;
    int slot = cvr_shm_read_begin(m, &g);
    TU_CHECK(g == 1 && slot == 1, "generation 1 in slot 1 (got %llu, %d)", (unsigned long long)g, slot);
    const cvr_shm_slot_t *sl = &m->hdr->slot[slot];
    TU_CHECK(sl->nfields == 2 && !strcmp(m->hdr->field_names[1], "temp"), "fields");
    TU_CHECK(sl->bounds[0] == 0 && sl->bounds[1] == 0 && sl->bounds[3] == 1 && sl->bounds[5] == 2, "bounds");
    TU_CHECK(sl->ranges[0][0] == 10 && sl->ranges[0][1] == 10 + NV - 1 && sl->ranges[1][0] == 7, "ranges");
    TU_CHECK(cvr_shm_slot_field(m, slot, 0)[5] == 15, "field data");
    TU_CHECK(atomic_load(&m->hdr->readers[1]) == 1, "reader counted");
    cvr_shm_read_end(m, slot);
    TU_CHECK(atomic_load(&m->hdr->readers[1]) == 0, "reader released");
    cvr_shm_read_end(m, slot);
    TU_CHECK(atomic_load(&m->hdr->readers[1]) == 0, "read_end never goes below 0");
    cvr_shm_unmap(m);
    cvr_shm_unmap(s);

    /* Refusals: not ours, another version, wrong size, too small, half made. */
    struct { const char *id; int what; } bad[] = { { "magic", 0 }, { "version", 1 }, { "size", 2 },
                                                    { "tiny", 3 }, { "half", 4 } };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        cvr_shm_t *t = make(bad[i].id, 0, 0, 0);
        if (!t) continue;
        if (bad[i].what == 0) t->hdr->magic ^= 1;
        if (bad[i].what == 1) t->hdr->version = CVR_SHM_VERSION + 1;
        if (bad[i].what == 2) TU_CHECK(ftruncate(t->fd, (off_t)t->size + 4096) == 0, "grow");
        if (bad[i].what == 3) TU_CHECK(ftruncate(t->fd, 100) == 0, "shrink");
        if (bad[i].what == 4) t->hdr->magic = 0;
        cvr_shm_unmap(t);   /* munmap never touches the pages, even past EOF */
        cvr_shm_t *r = NULL;
        int rc = cvr_shm_map(name_of(bad[i].id), &r, msg, sizeof msg);
        TU_CHECK(rc == CVR_SHM_EFORMAT && r == NULL, "%s segment refused (rc %d: %s)", bad[i].id, rc, msg);
        shm_unlink(name_of(bad[i].id));
    }
    cvr_shm_t *r = NULL;
    TU_CHECK(cvr_shm_map(name_of("none"), &r, msg, sizeof msg) == CVR_SHM_ENOTFOUND, "missing -> ENOTFOUND");
}

static void test_publish(void)
{
    cvr_shm_t *s = make("p", 0, 1, 2);
    if (!s) return;
    char msg[256];
    float xyz[3 * NV];
    for (int i = 0; i < 3 * NV; i++) xyz[i] = 5.0f + (float)(i % 3);
    uint64_t g = 0;
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == 0 && g == 2, "publish 2: %s", msg);
    uint64_t rg;
    int slot = cvr_shm_read_begin(s, &rg);
    TU_CHECK(rg == 2 && slot == 0, "generation 2 in slot 0");
    TU_CHECK(cvr_shm_slot_xyz(s, slot)[3] == 5 && s->hdr->slot[slot].bounds[0] == 5 && s->hdr->slot[slot].bounds[5] == 7,
             "new xyz and bounds");
    TU_CHECK(cvr_shm_slot_field(s, slot, 0)[7] == 8 && cvr_shm_slot_field(s, slot, 1)[0] == 2, "fields copied into the new slot");
    TU_CHECK(s->hdr->slot[slot].ranges[0][0] == 1 && s->hdr->slot[slot].nfields == 2, "ranges copied");
    cvr_shm_read_end(s, slot);

    /* Wrong length, NaN: nothing changes. */
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV - 1, 1000, &g, msg, sizeof msg) == CVR_SHM_ESIZE, "ESIZE");
    xyz[17] = NAN;
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == CVR_SHM_ENONFINITE, "ENONFINITE");
    /* NaN written in place: the publish aborts, the slot stays dirty. */
    cvr_shm_write_t w;
    TU_CHECK(cvr_shm_write_begin(s, &w, 1000, msg, sizeof msg) == 0, "begin");
    float *bx = cvr_shm_write_xyz(&w);
    memset(bx, 0xff, 3 * NV * sizeof(float)); /* NaNs, and the old content is gone */
    memset(cvr_shm_slot_field(s, w.back, 1), 0, NV * sizeof(float)); /* a writer that died mid-way */
    TU_CHECK(cvr_shm_write_publish(&w, &g, msg, sizeof msg) == CVR_SHM_ENONFINITE, "in-place NaN refused");
    TU_CHECK(cvr_shm_generation(s) == 2 && atomic_load(&s->hdr->writer) == 0, "nothing published, lock free");
    /* The next publish repairs the dirty slot from the front. */
    xyz[17] = 1;
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == 0 && g == 3, "publish 3");
    slot = cvr_shm_read_begin(s, &rg);
    TU_CHECK(slot == 1 && cvr_shm_slot_field(s, slot, 1)[3] == 2 && cvr_shm_slot_field(s, slot, 0)[3] == 4,
             "stale fields copied into the dirty slot");
    cvr_shm_read_end(s, slot);

    /* Versions: with both slots in sync, a vertex-only publish copies no
     * field.  A marker planted in the back slot's field proves it. */
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == 0 && g == 4, "publish 4");
    int back = (int)((g + 1) & 1);
    TU_CHECK(s->hdr->slot[back].field_version[0] == s->hdr->slot[back ^ 1].field_version[0], "versions in sync");
    cvr_shm_slot_field(s, back, 0)[0] = 12345.0f;
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == 0 && g == 5, "publish 5");
    TU_CHECK(cvr_shm_slot_field(s, back, 0)[0] == 12345.0f, "field not copied by a vertex-only publish");
    cvr_shm_slot_field(s, back, 0)[0] = 1.0f;

    /* Fields: replace one, add one, limits. */
    TU_CHECK(cvr_shm_write_begin(s, &w, 1000, msg, sizeof msg) == 0, "begin");
    float *f1 = cvr_shm_write_field(&w, 1);
    for (int i = 0; i < NV; i++) f1[i] = -3.0f;
    int nf = cvr_shm_write_add_field(&w, "new", msg, sizeof msg);
    TU_CHECK(nf == 2, "add field -> index 2 (%d: %s)", nf, msg);
    TU_CHECK(cvr_shm_write_add_field(&w, "temp", msg, sizeof msg) == CVR_SHM_EINVAL, "duplicate name refused");
    float *f2 = cvr_shm_write_field(&w, 2);
    for (int i = 0; i < NV; i++) f2[i] = (float)i * 0.5f;
    TU_CHECK(cvr_shm_write_publish(&w, &g, msg, sizeof msg) == 0 && g == 6, "publish 6: %s", msg);
    slot = cvr_shm_read_begin(s, &rg);
    const cvr_shm_slot_t *sl = &s->hdr->slot[slot];
    TU_CHECK(sl->nfields == 3 && !strcmp(s->hdr->field_names[2], "new") && sl->ranges[2][1] == (NV - 1) * 0.5f &&
              sl->ranges[1][0] == -3 && cvr_shm_slot_xyz(s, slot)[17] == 1,
             "replaced + added fields published with ranges, xyz kept");
    cvr_shm_read_end(s, slot);
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == 0, "publish 7");
    slot = cvr_shm_read_begin(s, &rg);
    TU_CHECK(s->hdr->slot[slot].nfields == 3 && cvr_shm_slot_field(s, slot, 2)[4] == 2.0f &&
              cvr_shm_slot_field(s, slot, 1)[4] == -3.0f,
             "the added field follows into the other slot");
    cvr_shm_read_end(s, slot);
    TU_CHECK(cvr_shm_write_begin(s, &w, 1000, msg, sizeof msg) == 0, "begin");
    int rc = 0;
    for (int k = 0; k < 20 && rc >= 0; k++) {
        char nm[16];
        snprintf(nm, sizeof nm, "x%d", k);
        rc = cvr_shm_write_add_field(&w, nm, msg, sizeof msg);
    }
    TU_CHECK(rc == CVR_SHM_ELIMIT && strstr(msg, "max_fields"), "17th field -> ELIMIT naming max_fields");
    cvr_shm_write_abort(&w);
    TU_CHECK(atomic_load(&s->hdr->writer) == 0, "abort frees the lock");
    cvr_shm_unmap(s);
}

static void test_pinning(void)
{
    cvr_shm_t *s = make("pin", 0, 0, 0);
    if (!s) return;
    char msg[256];
    float xyz[3 * NV];
    for (int i = 0; i < 3 * NV; i++) xyz[i] = 1;
    uint64_t g, pg;
    int pinned = cvr_shm_read_begin(s, &pg);   /* a render on generation 1 */
    float before = cvr_shm_slot_xyz(s, pinned)[0];
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 200, &g, msg, sizeof msg) == 0 && g == 2,
             "publishing the other slot does not wait for the render");
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    int rc = cvr_shm_publish_vertices(s, xyz, 3 * NV, 200, &g, msg, sizeof msg);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double ms = (t1.tv_sec - t0.tv_sec) * 1e3 + (t1.tv_nsec - t0.tv_nsec) * 1e-6;
    TU_CHECK(rc == CVR_SHM_EBUSY && ms >= 150 && ms < 2000, "the pinned slot is not overwritten: EBUSY after %.0f ms", ms);
    TU_CHECK(cvr_shm_slot_xyz(s, pinned)[0] == before && cvr_shm_generation(s) == 2, "pinned generation intact");
    cvr_shm_read_end(s, pinned);
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 200, &g, msg, sizeof msg) == 0 && g == 3, "released: publish 3");

    /* publish_read pins exactly the generation it created. */
    cvr_shm_write_t w;
    TU_CHECK(cvr_shm_write_begin(s, &w, 200, msg, sizeof msg) == 0, "begin");
    memcpy(cvr_shm_write_xyz(&w), xyz, sizeof xyz);
    int slot;
    TU_CHECK(cvr_shm_write_publish_read(&w, &g, &slot, msg, sizeof msg) == 0 && g == 4 && slot == 0 &&
              atomic_load(&s->hdr->readers[0]) == 1,
             "publish_read: generation 4 pinned");
    cvr_shm_read_end(s, slot);

    /* A dead writer's lock is taken over; a dead daemon's readers are void. */
    pid_t child = fork();
    if (child == 0) {
        cvr_shm_write_t cw;
        char m2[256];
        if (cvr_shm_write_begin(s, &cw, 200, m2, sizeof m2) != 0) _exit(3);
        memset(cvr_shm_write_xyz(&cw), 0, sizeof xyz); /* half-written, never published */
        _exit(0);                                      /* dies holding the lock */
    }
    int st;
    waitpid(child, &st, 0);
    TU_CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0, "child took the lock");
    TU_CHECK(atomic_load(&s->hdr->writer) == (uint32_t)child, "lock word holds the dead pid");
    xyz[0] = 42;
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 2000, &g, msg, sizeof msg) == 0 && g == 5,
             "dead writer's lock taken over: %s", msg);
    slot = cvr_shm_read_begin(s, &pg);
    TU_CHECK(cvr_shm_slot_xyz(s, slot)[0] == 42 && cvr_shm_slot_xyz(s, slot)[1] == 1, "published data whole");
    cvr_shm_read_end(s, slot);

    child = fork();
    if (child == 0) _exit(0);
    waitpid(child, &st, 0);
    atomic_store(&s->hdr->reader_pid, (uint32_t)child);
    atomic_store(&s->hdr->readers[(g + 1) & 1], 3);   /* renders of a daemon that crashed */
    TU_CHECK(cvr_shm_publish_vertices(s, xyz, 3 * NV, 3000, &g, msg, sizeof msg) == 0 && g == 6,
             "a dead daemon's reader counts do not block the writer: %s", msg);
    atomic_store(&s->hdr->readers[0], 7);
    atomic_store(&s->hdr->writer, (uint32_t)child);
    cvr_shm_recover(s);
    TU_CHECK(atomic_load(&s->hdr->readers[0]) == 0 && atomic_load(&s->hdr->writer) == 0 &&
              atomic_load(&s->hdr->reader_pid) == (uint32_t)getpid(),
             "recover resets readers and a dead writer");
    cvr_shm_unmap(s);
}

/* ---- torture: whole snapshots only ------------------------------------- */

typedef struct torture {
    cvr_shm_t  *s;
    atomic_int  stop;
    atomic_long reads, torn, backwards;
    atomic_long per_reader[3];
} torture_t;

typedef struct reader_arg {
    torture_t *t;
    int        k;
} reader_arg_t;

static void *reader(void *arg)
{
    reader_arg_t *ra = arg;
    torture_t *t = ra->t;
    uint64_t last = 0;
    while (!atomic_load(&t->stop)) {
        uint64_t g;
        int slot = cvr_shm_read_begin(t->s, &g);
        const float *x = cvr_shm_slot_xyz(t->s, slot);
        const float *f = cvr_shm_slot_field(t->s, slot, 0);
        float want = (float)g;
        long bad = 0;
        for (int i = 0; i < 3 * NV; i++) bad += x[i] != want;
        for (int i = 0; i < NV; i++) bad += f[i] != 1.0f;
        bad += t->s->hdr->slot[slot].bounds[0] != want || t->s->hdr->slot[slot].generation != g;
        cvr_shm_read_end(t->s, slot);
        if (bad) atomic_fetch_add(&t->torn, 1);
        if (g < last) atomic_fetch_add(&t->backwards, 1);
        last = g;
        atomic_fetch_add(&t->reads, 1);
        atomic_fetch_add(&t->per_reader[ra->k], 1);
    }
    return NULL;
}

static double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* The writer publishes until it has done WANT_PUBLISHES and every reader
 * has made MIN_READS whole reads while it was publishing - however the
 * machine schedules the threads - or until TORTURE_MAX_S passes.  Then at
 * least MIN_PUBLISHES (a writer that waits for readers on a starved or
 * sanitized machine: seen 29 in 30 s at nice 19 beside a busy loop on one
 * core, 3000 in 1 s normally) and MIN_READS per reader must have happened. */
#define WANT_PUBLISHES 3000
#define MIN_PUBLISHES  20
#define MIN_READS      300
#define ENOUGH_S       5.0    /* past this, MIN_PUBLISHES will do (sanitized builds) */
#define TORTURE_MAX_S  30.0

static void test_torture(void)
{
    torture_t t = { .s = make("tort", 1, 1, 1) };
    if (!t.s) return;
    /* Generations 2 and 3 set the invariant the readers check: every xyz
     * value equals the generation, field 0 is all ones. */
    char msg[256];
    static float xyz[3 * NV];
    uint64_t g = 1;
    for (int i = 0; i < 3 * NV; i++) xyz[i] = 2;
    TU_CHECK(cvr_shm_publish_vertices(t.s, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == 0 && g == 2, "start");
    float *f = NULL;
    cvr_shm_write_t w;
    TU_CHECK(cvr_shm_write_begin(t.s, &w, 1000, msg, sizeof msg) == 0, "begin");
    f = cvr_shm_write_field(&w, 0);
    for (int i = 0; i < NV; i++) f[i] = 1;
    for (int i = 0; i < 3 * NV; i++) cvr_shm_write_xyz(&w)[i] = 3;
    TU_CHECK(cvr_shm_write_publish(&w, &g, msg, sizeof msg) == 0 && g == 3, "gen 3");
    pthread_t th[3];
    reader_arg_t ra[3];
    for (int i = 0; i < 3; i++) {
        ra[i] = (reader_arg_t){ &t, i };
        pthread_create(&th[i], NULL, reader, &ra[i]);
    }
    int busy = 0, busy_changed = 0, n = 0;
    double t0 = mono_s();
    for (;;) {
        long least = atomic_load(&t.per_reader[0]);
        for (int i = 1; i < 3; i++)
            if (atomic_load(&t.per_reader[i]) < least) least = atomic_load(&t.per_reader[i]);
        double el = mono_s() - t0;
        if (least >= MIN_READS && (n >= WANT_PUBLISHES || (n >= MIN_PUBLISHES && el > ENOUGH_S))) break;
        if (el > TORTURE_MAX_S) break;
        /* A reader descheduled while it holds the back slot makes the
         * writer give up after its timeout (EBUSY): legitimate on a starved
         * machine, and it must change nothing. */
        uint64_t before = cvr_shm_generation(t.s);
        cvr_shm_write_t ww;
        if (cvr_shm_write_begin(t.s, &ww, 2000, msg, sizeof msg) != 0) {
            busy++;
            busy_changed += cvr_shm_generation(t.s) != before;
            continue;
        }
        float v = (float)(ww.base_generation + 1);
        float *x = cvr_shm_write_xyz(&ww);
        for (int i = 0; i < 3 * NV; i++) x[i] = v;
        if (cvr_shm_write_publish(&ww, &g, msg, sizeof msg) != 0) {
            TU_CHECK(0, "publish %d: %s", n, msg);
            break;
        }
        n++;
    }
    atomic_store(&t.stop, 1);
    for (int i = 0; i < 3; i++) pthread_join(th[i], NULL);
    TU_CHECK(busy_changed == 0, "a write that timed out changed nothing (%d of %d timed out)", busy_changed, busy);
    TU_CHECK(g == 3 + (uint64_t)n && n >= MIN_PUBLISHES, "%d generations published (at %llu)", n,
             (unsigned long long)g);
    for (int i = 0; i < 3; i++)
        TU_CHECK(atomic_load(&t.per_reader[i]) >= MIN_READS,
                 "reader %d made %ld whole reads during the publishing (>= %d within %.0f s)", i,
                 atomic_load(&t.per_reader[i]), MIN_READS, TORTURE_MAX_S);
    TU_CHECK(atomic_load(&t.torn) == 0, "no torn snapshot (%ld)", atomic_load(&t.torn));
    TU_CHECK(atomic_load(&t.backwards) == 0, "generations never go backwards (%ld)", atomic_load(&t.backwards));
    TU_CHECK(atomic_load(&t.s->hdr->readers[0]) == 0 && atomic_load(&t.s->hdr->readers[1]) == 0, "no reader left");
    printf("torture: %d publishes (%d writes timed out), %ld whole reads in %.1f s\n", n, busy,
           atomic_load(&t.reads), mono_s() - t0);
    cvr_shm_unmap(t.s);
}

/* ---- groups: several blocks published together -------------------------- */

#define GB 3   /* blocks of the group grid "grp" */

static int make_group(cvr_shm_t *b[GB])
{
    char msg[256];
    for (int k = GB - 1; k >= 0; k--) {
        b[k] = NULL;
        if (cvr_shm_create(g_prefix, "grp", k, GB, DIMS, 2, (const char (*)[CVR_SHM_NAME_MAX])NAMES, NULL, NULL,
                           NULL, &b[k], msg, sizeof msg)) {
            TU_CHECK(0, "create block %d: %s", k, msg);
            return -1;
        }
    }
    return 0;
}

/* Begin a write of every block with all xyz = v (block k: NaN at vertex 5
 * when k == nan_block). */
static int begin_group(cvr_shm_t *b[GB], cvr_shm_write_t w[GB], float v, int nan_block)
{
    char msg[256];
    for (int k = 0; k < GB; k++) {
        if (cvr_shm_write_begin(b[k], &w[k], 2000, msg, sizeof msg)) {
            for (int j = 0; j < k; j++) cvr_shm_write_abort(&w[j]);
            return -1;
        }
        float *x = cvr_shm_write_xyz(&w[k]);
        for (int i = 0; i < 3 * NV; i++) x[i] = v;
        if (k == nan_block) x[5] = NAN;
    }
    return 0;
}

typedef struct group_torture {
    cvr_shm_t  *b[GB];
    atomic_int  stop;
    atomic_long reads, torn;
} group_torture_t;

static void *group_reader(void *arg)
{
    group_torture_t *t = arg;
    while (!atomic_load(&t->stop)) {
        int slots[GB];
        uint64_t gens[GB];
        int whole = cvr_shm_read_begin_blocks(t->b, GB, slots, gens, 5000);
        float v0 = cvr_shm_slot_xyz(t->b[0], slots[0])[0];
        int torn = !whole;
        for (int k = 1; k < GB; k++) torn |= cvr_shm_slot_xyz(t->b[k], slots[k])[3 * NV - 1] != v0;
        for (int k = 0; k < GB; k++) cvr_shm_read_end(t->b[k], slots[k]);
        atomic_fetch_add(&t->torn, torn);
        atomic_fetch_add(&t->reads, 1);
    }
    return NULL;
}

static void test_groups(void)
{
    cvr_shm_t *b[GB];
    if (make_group(b)) return;
    char msg[256];
    cvr_shm_header_t *h0 = b[0]->hdr;
    TU_CHECK(b[2]->block == 2 && b[2]->nblocks == GB && !strcmp(b[2]->name, name_of("grp@2")), "block 2 is grp@2");
    cvr_shm_write_t w[GB];
    uint64_t gens[GB];
    int slots[GB];

    /* A group: every block one generation on, the group word even again. */
    TU_CHECK(begin_group(b, w, 2, -1) == 0, "begin group");
    TU_CHECK(cvr_shm_group_publish(b[0], w, GB, gens, NULL, 1000, msg, sizeof msg) == 0, "group publish: %s", msg);
    TU_CHECK(gens[0] == 2 && gens[2] == 2 && cvr_shm_generation(b[1]) == 2, "every block at generation 2");
    TU_CHECK(atomic_load(&h0->group_seq) == 2 && atomic_load(&h0->group_writer) == 0, "group word: seq 2, free");
    TU_CHECK(cvr_shm_read_begin_blocks(b, GB, slots, gens, 100) == 1 && gens[1] == 2 &&
             cvr_shm_slot_xyz(b[2], slots[2])[7] == 2, "readers pin the group");
    for (int k = 0; k < GB; k++) cvr_shm_read_end(b[k], slots[k]);

    /* A NaN in block 1: nothing of the group published, every lock free. */
    TU_CHECK(begin_group(b, w, 3, 1) == 0, "begin group 2");
    TU_CHECK(cvr_shm_group_publish(b[0], w, GB, NULL, NULL, 1000, msg, sizeof msg) == CVR_SHM_ENONFINITE,
             "a NaN in one block fails the group");
    int locked = 0;
    for (int k = 0; k < GB; k++) locked += atomic_load(&b[k]->hdr->writer) != 0 || cvr_shm_generation(b[k]) != 2;
    TU_CHECK(locked == 0 && atomic_load(&h0->group_seq) == 2, "nothing published, no lock held");

    /* A group under way (odd, a live writer): readers wait, then give up
     * and take the blocks as they are - no render stalls for long. */
    atomic_store(&h0->group_seq, 3);
    atomic_store(&h0->group_writer, (uint32_t)getpid());
    double t0 = mono_s();
    int whole = cvr_shm_read_begin_blocks(b, GB, slots, gens, 150);
    double waited = mono_s() - t0;
    for (int k = 0; k < GB; k++) cvr_shm_read_end(b[k], slots[k]);
    TU_CHECK(whole == 0 && waited >= 0.14 && waited < 5, "a live group writer is waited for, bounded (%.3f s)", waited);
    /* Its holder dead: not waited for; the next group writer and the
     * daemon's recovery make the word even again. */
    pid_t child = fork();
    if (child == 0) _exit(0);
    int st;
    waitpid(child, &st, 0);
    atomic_store(&h0->group_writer, (uint32_t)child);
    t0 = mono_s();
    whole = cvr_shm_read_begin_blocks(b, GB, slots, gens, 5000);
    waited = mono_s() - t0;
    for (int k = 0; k < GB; k++) cvr_shm_read_end(b[k], slots[k]);
    TU_CHECK(whole == 0 && waited < 1, "a dead group writer is not waited for (%.3f s)", waited);
    TU_CHECK(begin_group(b, w, 4, -1) == 0 &&
             cvr_shm_group_publish(b[0], w, GB, gens, NULL, 1000, msg, sizeof msg) == 0 && gens[1] == 3,
             "a dead group writer's lock taken over: %s", msg);
    TU_CHECK(atomic_load(&h0->group_seq) == 6 && atomic_load(&h0->group_writer) == 0, "seq made even, then one group");
    atomic_store(&h0->group_seq, 7);
    atomic_store(&h0->group_writer, (uint32_t)child);
    cvr_shm_recover(b[0]);
    TU_CHECK(atomic_load(&h0->group_seq) == 8 && atomic_load(&h0->group_writer) == 0, "recovery: seq even, lock free");
    TU_CHECK(cvr_shm_read_begin_blocks(b, GB, slots, gens, 100) == 1, "whole again");
    for (int k = 0; k < GB; k++) cvr_shm_read_end(b[k], slots[k]);

    /* Torture: this thread publishes groups (every value of every
     * block = the step) while reader threads check that a pinned set
     * never mixes two steps. */
    group_torture_t t = { .b = { b[0], b[1], b[2] } };
    pthread_t th[2];
    for (int i = 0; i < 2; i++) pthread_create(&th[i], NULL, group_reader, &t);
    int steps = 0, busy = 0;
    t0 = mono_s();
    while ((steps < 2000 || atomic_load(&t.reads) < 300) && mono_s() - t0 < TORTURE_MAX_S) {
        if (begin_group(b, w, (float)(10 + steps), -1)) {
            busy++;
            continue;
        }
        if (cvr_shm_group_publish(b[0], w, GB, NULL, NULL, 2000, msg, sizeof msg)) {
            TU_CHECK(0, "group step %d: %s", steps, msg);
            break;
        }
        steps++;
    }
    atomic_store(&t.stop, 1);
    for (int i = 0; i < 2; i++) pthread_join(th[i], NULL);
    TU_CHECK(steps >= MIN_PUBLISHES && atomic_load(&t.reads) >= MIN_READS, "%d groups, %ld reads", steps,
             atomic_load(&t.reads));
    TU_CHECK(atomic_load(&t.torn) == 0, "no read saw two steps of the blocks (%ld of %ld)", atomic_load(&t.torn),
             atomic_load(&t.reads));
    printf("groups: %d group publishes (%d writes timed out), %ld whole reads in %.1f s\n", steps, busy,
           atomic_load(&t.reads), mono_s() - t0);
    for (int k = 0; k < GB; k++) cvr_shm_unmap(b[k]);
    shm_unlink(name_of("grp"));
    shm_unlink(name_of("grp@1"));
    shm_unlink(name_of("grp@2"));
}

/* ---- hostile segments: a neighbour that wrote the header ---------------- */

/* Map segment `id` writable behind the library's back, as another process
 * of the same user would (the "hostile neighbour"). */
static cvr_shm_header_t *raw_map(const char *id, size_t *size)
{
    int fd = shm_open(name_of(id), O_RDWR, 0);
    if (fd < 0) return NULL;
    struct stat st;
    fstat(fd, &st);
    void *p = mmap(NULL, (size_t)st.st_size, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    close(fd);
    *size = (size_t)st.st_size;
    return p == MAP_FAILED ? NULL : p;
}

static void test_hostile(void)
{
    char msg[256];
    /* Offsets chosen so that offset + length wraps past 2^64 to a small
     * number (a 16^3 grid: xyz is 48 KiB, so 2^64 - 4096 + 48 Ki = 44 Ki):
     * each must be refused, never mapped - the pointer would be 4 KiB
     * before the mapping. */
    const uint64_t wrap = UINT64_MAX - 4095;   /* page-aligned, 2^64 - 4096 */
    const int32_t big[3] = { 16, 16, 16 };
    for (int what = 0; what < 4; what++) {
        cvr_shm_t *t = NULL;
        shm_unlink(name_of("wrap"));
        TU_CHECK(cvr_shm_create(g_prefix, "wrap", 0, 1, big, 1, (const char (*)[CVR_SHM_NAME_MAX])NAMES, NULL, NULL,
                                NULL, &t, msg, sizeof msg) == 0, "create wrap: %s", msg);
        if (!t) return;
        if (what == 0) t->hdr->slot[0].xyz_offset = wrap;
        if (what == 1) t->hdr->slot[1].field_offset[3] = wrap;
        if (what == 2) t->hdr->slot[1].xyz_offset = t->size;   /* at the end: no room for the array */
        if (what == 3) t->hdr->slot[0].field_offset[0] = wrap - 4096;
        cvr_shm_unmap(t);
        cvr_shm_t *r = NULL;
        int rc = cvr_shm_map(name_of("wrap"), &r, msg, sizeof msg);
        TU_CHECK(rc == CVR_SHM_EFORMAT && r == NULL && strstr(msg, "out of range"),
                 "array offset case %d (wraps or overruns) refused (rc %d: %s)", what, rc, msg);
        cvr_shm_unmap(r);
        shm_unlink(name_of("wrap"));
    }

    /* After validation, rewriting the header changes nothing the handle
     * reads or writes through: offsets and vertex count were copied. */
    cvr_shm_t *s = make("snap", 0, 3, 4);
    if (!s) return;
    cvr_shm_t *m = NULL;
    TU_CHECK(cvr_shm_map(name_of("snap"), &m, msg, sizeof msg) == 0, "map: %s", msg);
    size_t sz = 0;
    cvr_shm_header_t *h = raw_map("snap", &sz);
    TU_CHECK(m && h, "raw mapping");
    if (m && h) {
        const float *x0 = cvr_shm_slot_xyz(m, 1), *f0 = cvr_shm_slot_field(m, 1, 0);
        h->slot[1].xyz_offset = wrap;
        h->slot[1].field_offset[0] = wrap;
        h->slot[1].nfields = 1000;
        h->n_vertices = INT64_C(1) << 40;
        h->dims[0] = 1 << 20;
        TU_CHECK(cvr_shm_slot_xyz(m, 1) == x0 && cvr_shm_slot_field(m, 1, 0) == f0,
                 "array pointers are the validated ones after the header was rewritten");
        TU_CHECK(m->n_vertices == NV && m->dims[0] == DIMS[0], "vertex count and dims are the validated ones");
        TU_CHECK(cvr_shm_slot_nfields(m, 1) == CVR_SHM_MAX_FIELDS, "a field count over 16 is read as 16");
        TU_CHECK(cvr_shm_slot_xyz(m, 1)[3] == 0 && cvr_shm_slot_field(m, 1, 0)[2] == 5,
                 "reads still see this segment's own data");
        float xyz[3 * NV] = { 0 };
        uint64_t g;
        TU_CHECK(cvr_shm_publish_vertices(m, xyz, 3 * NV, 1000, &g, msg, sizeof msg) == 0,
                 "a publish writes inside the mapping: %s", msg);
        munmap(h, sz);
    }
    cvr_shm_unmap(m);
    cvr_shm_unmap(s);

    /* Owner and mode: writable by others, or another user's, is refused. */
    s = make("perm", 0, 0, 0);
    if (!s) return;
    TU_CHECK(fchmod(s->fd, 0622) == 0, "chmod");
    cvr_shm_t *r = NULL;
    int rc = cvr_shm_map(name_of("perm"), &r, msg, sizeof msg);
    TU_CHECK(rc == CVR_SHM_EPERM && !r && strstr(msg, "other users"), "group/other-writable refused (rc %d: %s)",
             rc, msg);
    cvr_shm_unmap(r);
    r = NULL;
    TU_CHECK(fchmod(s->fd, 0600) == 0, "chmod back");
    if (geteuid() == 0) {
        TU_CHECK(fchown(s->fd, 65534, 65534) == 0, "chown to nobody");
        rc = cvr_shm_map(name_of("perm"), &r, msg, sizeof msg);
        TU_CHECK(rc == CVR_SHM_EPERM && !r && strstr(msg, "owned by uid 65534"), "another user's refused (rc %d: %s)",
                 rc, msg);
        cvr_shm_unmap(r);
    } else {
        printf("note: not root, the other-owner case needs chown and is checked under root (CI)\n");
    }
    cvr_shm_unmap(s);
    shm_unlink(name_of("perm"));
}

/* ---- names: whose segment is it, and creation never shows half a grid ---- */

static void test_names(void)
{
    char msg[256], p2[96];
    /* A neighbour whose prefix extends ours: its grid "foo" is our "x-foo"
     * by name, but not by header. */
    snprintf(p2, sizeof p2, "%sx-", g_prefix);
    cvr_shm_t *s = NULL;
    int rc = cvr_shm_create(p2, "foo", 0, 1, DIMS, 0, NULL, NULL, NULL, NULL, &s, msg, sizeof msg);
    TU_CHECK(rc == 0, "create %sfoo: %s", p2, msg);
    if (!s) return;
    TU_CHECK(!strcmp(s->name, name_of("x-foo")), "the same object name as our x-foo");
    TU_CHECK(cvr_shm_is_named(s->hdr, p2, "foo", 0) && !cvr_shm_is_named(s->hdr, g_prefix, "x-foo", 0),
             "the header tells the two apart");
    cvr_shm_header_t h;
    TU_CHECK(cvr_shm_peek(name_of("x-foo"), &h, msg, sizeof msg) == 0 && !strcmp(h.prefix, p2) &&
              h.creator_pid == (uint32_t)getpid(),
             "peek reads prefix and creator");
    cvr_shm_unmap(s);
    shm_unlink(name_of("x-foo"));

    /* A creator killed midway left its "@new." object: creation of that
     * id still works, and start-up reclaims it. */
    char tmp[128];
    snprintf(tmp, sizeof tmp, "%s@new.half", g_prefix);
    int fd = shm_open(tmp, O_RDWR | O_CREAT | O_EXCL, 0600);
    TU_CHECK(fd >= 0 && ftruncate(fd, 4096) == 0, "a leftover half-made object");
    if (fd >= 0) close(fd);
    TU_CHECK(cvr_shm_reclaim(p2, tmp) == 0, "not reclaimed by another prefix");
    TU_CHECK(cvr_shm_reclaim(g_prefix, name_of("half")) == 0, "a grid's own name is never reclaimed");
    TU_CHECK(cvr_shm_reclaim(g_prefix, tmp) == 1 && shm_open(tmp, O_RDONLY, 0) < 0, "reclaimed by its prefix");
    fd = shm_open(tmp, O_RDWR | O_CREAT | O_EXCL, 0600);
    if (fd >= 0) close(fd);
    s = make("half", 0, 0, 0);
    TU_CHECK(s != NULL && shm_open(tmp, O_RDONLY, 0) < 0, "creation over a stale @new. object");
    cvr_shm_unmap(s);
    /* The name shows a segment only when it is whole: during creation it
     * does not exist; after, it validates. */
    cvr_shm_t *m = NULL;
    TU_CHECK(cvr_shm_map(name_of("half"), &m, msg, sizeof msg) == 0, "whole after creation: %s", msg);
    cvr_shm_unmap(m);
    shm_unlink(name_of("half"));
}

int main(void)
{
    snprintf(g_prefix, sizeof g_prefix, "/cvrd-shmtest-%d-", (int)getpid());
    test_create_and_validate();
    test_publish();
    test_pinning();
    test_hostile();
    test_names();
    test_torture();
    test_groups();
    const char *ids[] = { "a", "p", "pin", "tort", "magic", "version", "size", "tiny", "half", "wrap", "snap", "perm", "x-foo", "grp", "grp@1", "grp@2" };
    for (size_t i = 0; i < sizeof ids / sizeof ids[0]; i++) shm_unlink(name_of(ids[i]));
    return tu_summary("test_shm");
}
