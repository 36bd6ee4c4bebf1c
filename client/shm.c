/* shm.c - the co-located shared-memory writer of cvr_client.h.
 *
 * Placeholder until proto/cvr_shm.h (layout + writer protocol, owned by the
 * daemon) lands: every call fails with CVR_EINVAL and says why.
 */
#include "cvr_client.h"

#include <stdio.h>
#include <string.h>

static int unavailable(cvr_client_error_t *e)
{
    if (e) {
        memset(e, 0, sizeof *e);
        e->code = CVR_EINVAL;
        snprintf(e->name, sizeof e->name, "%s", cvr_errname(CVR_EINVAL));
        snprintf(e->message, sizeof e->message,
                 "shared-memory writer not built: proto/cvr_shm.h has not landed yet");
    }
    return CVR_EINVAL;
}

int cvr_shm_writer_attach(const char *p, const char *id, cvr_shm_writer_t **out, cvr_client_error_t *e)
{
    (void)p, (void)id, (void)out;
    return unavailable(e);
}
void cvr_shm_writer_detach(cvr_shm_writer_t *w) { (void)w; }
void cvr_shm_writer_dims(const cvr_shm_writer_t *w, int32_t d[3]) { (void)w; d[0] = d[1] = d[2] = 0; }
int64_t cvr_shm_writer_n_vertices(const cvr_shm_writer_t *w) { (void)w; return 0; }
uint64_t cvr_shm_writer_generation(const cvr_shm_writer_t *w) { (void)w; return 0; }
int cvr_shm_writer_read_vertices(cvr_shm_writer_t *w, float *xyz, cvr_client_error_t *e)
{
    (void)w, (void)xyz;
    return unavailable(e);
}
int cvr_shm_writer_begin(cvr_shm_writer_t *w, float **xyz, cvr_client_error_t *e)
{
    (void)w, (void)xyz;
    return unavailable(e);
}
int cvr_shm_writer_commit(cvr_shm_writer_t *w, uint64_t *g, cvr_client_error_t *e)
{
    (void)w, (void)g;
    return unavailable(e);
}
void cvr_shm_writer_abort(cvr_shm_writer_t *w) { (void)w; }
int cvr_shm_writer_publish(cvr_shm_writer_t *w, const float *xyz, uint64_t *g, cvr_client_error_t *e)
{
    (void)w, (void)xyz, (void)g;
    return unavailable(e);
}
