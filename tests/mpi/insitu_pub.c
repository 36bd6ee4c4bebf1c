/* insitu_pub PREFIX ID BLOCK XYZ - a simulator rank's publish: attach to
 * the segment of block BLOCK of grid ID under PREFIX on this machine
 * (libcvrclient cvr_shm_writer_attach_block) and publish the positions in
 * file XYZ (3n little-endian float32, the block's vertex count) as its
 * next generation, printed on success.  Exit 1 with a one-line message. */
#include <stdio.h>
#include <stdlib.h>

#include "cvr_client.h"

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: insitu_pub PREFIX ID BLOCK XYZ\n");
        return 2;
    }
    cvr_client_error_t e;
    cvr_shm_writer_t *w = NULL;
    if (cvr_shm_writer_attach_block(argv[1], argv[2], atoi(argv[3]), &w, &e)) {
        fprintf(stderr, "insitu_pub: attach: %s\n", e.message);
        return 1;
    }
    const int64_t n = cvr_shm_writer_n_vertices(w);
    float *xyz = malloc((size_t)n * 12 + 1);
    FILE *f = fopen(argv[4], "rb");
    size_t got = f && xyz ? fread(xyz, 12, (size_t)n + 1, f) : 0;
    if (f) fclose(f);
    uint64_t gen = 0;
    int rc = 1;
    if (got != (size_t)n) fprintf(stderr, "insitu_pub: %s: %zu vertices, the block has %lld\n", argv[4], got, (long long)n);
    else if (cvr_shm_writer_publish(w, xyz, &gen, &e)) fprintf(stderr, "insitu_pub: publish: %s\n", e.message);
    else rc = 0, printf("%llu\n", (unsigned long long)gen);
    free(xyz);
    cvr_shm_writer_detach(w);
    return rc;
}
