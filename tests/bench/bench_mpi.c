/* bench_mpi.c - the distributed renderer's benchmark (not a test): one
 * generated multi-block grid rendered by the ranks of this MPI job, one
 * table row on rank 0.  tests/bench/mpi_bench.sh runs it with 1, 2 and 3
 * ranks and prints the table.
 *
 *   mpirun -n N bench_mpi [--dims D] [--blocks B] [--size WxH] [--frames F] [--threads T]
 *
 * The grid: warped_box of D^3 vertices (default 256: 16.6M cells) split
 * into B x B x B blocks (default 2: 8 blocks); every rank generates it,
 * keeps the blocks cvr_mpi_assign gives it and frees the rest.  F frames
 * (default 7) of a W x H image (default 500x500) under one orbit camera;
 * medians over the frames after the first of: frame time (on rank 0), the
 * phases (max over ranks), bytes sent between ranks per frame (all ranks:
 * runs to other ranks + tiles to rank 0), and each rank's resident memory
 * after the frames (max and sum over ranks; generation peaks excluded: the
 * grid's other blocks are freed first).  "exchange" includes the wait for
 * the slowest rank's runs.  With one rank, a last row: the same frames by
 * cvr_render_blocks alone (no MPI path).
 */
#include <malloc.h>
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "blocks.h"
#include "camera.h"
#include "cvr_mpi.h"
#include "gen.h"
#include "tf.h"
#include "median.h"

static long rss_kb(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (!strncmp(line, "VmRSS:", 6)) kb = atol(line + 6);
    if (f) fclose(f);
    return kb;
}

int main(int argc, char **argv)
{
    /* a fixed threshold: freed blocks go back to the system (RSS is honest) */
    mallopt(M_MMAP_THRESHOLD, 1 << 20);
    cvr_mpi_t *m;
    cvr_err_t err;
    if (cvr_mpi_start(&argc, &argv, 600000, &m, &err)) {
        fprintf(stderr, "bench_mpi: %s\n", err.msg);
        return 1;
    }
    const int me = cvr_mpi_rank(m), N = cvr_mpi_size(m);
    int dims = 256, nb = 2, W = 500, H = 500, frames = 7, threads = 1;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--dims")) dims = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--blocks")) nb = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--size")) sscanf(argv[i + 1], "%dx%d", &W, &H);
        else if (!strcmp(argv[i], "--frames")) frames = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--threads")) threads = atoi(argv[i + 1]);
        else {
            if (me == 0) fprintf(stderr, "bench_mpi: unknown option %s\n", argv[i]);
            cvr_mpi_stop(m);
            return 2;
        }
    }
    if (frames < 2) frames = 2;
    if (frames > 64) frames = 64;
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = go.dims[1] = go.dims[2] = dims;
    go.blocks[0] = go.blocks[1] = go.blocks[2] = nb;
    cvr_blocks_t all;
    if (cvr_generate_blocks("warped_box", &go, &all, &err)) {
        fprintf(stderr, "bench_mpi: rank %d: %s\n", me, err.msg);
        cvr_mpi_stop(m);
        return 1;
    }
    int64_t cells[CVR_MAX_BLOCKS], total_cells = 0, my_cells = 0;
    int owner[CVR_MAX_BLOCKS];
    for (int b = 0; b < all.n; b++) {
        const int32_t *d = all.b[b]->dims;
        cells[b] = (int64_t)(d[0] - 1) * (d[1] - 1) * (d[2] - 1);
        total_cells += cells[b];
    }
    cvr_mpi_assign(all.n, cells, N, owner);
    /* this rank's blocks; the others freed */
    cvr_grid_t *mineb[CVR_MAX_BLOCKS];
    uint32_t index[CVR_MAX_BLOCKS];
    cvr_blocks_t mine = { .b = mineb, .index = index, .nfields = all.nfields };
    float bounds[6], range[2] = { all.ranges[0][0], all.ranges[0][1] };
    memcpy(bounds, all.bounds, sizeof bounds);
    const int nblocks = all.n;
    for (int b = 0; b < all.n; b++) {
        if (owner[b] == me) mineb[mine.n] = all.b[b], index[mine.n++] = (uint32_t)b, my_cells += cells[b];
        else cvr_grid_destroy(all.b[b]);
    }
    free(all.b);
    if (mine.n) cvr_blocks_update(&mine);
    malloc_trim(0);

    cvr_tf_t *tf = malloc(sizeof *tf);
    cvr_tf_init(tf);
    double op[4] = { range[0], 0.0, range[1], 0.6 };
    cvr_tf_set_opacity(tf, op, 2, "op", NULL);
    tf->unit_distance = 0.05;
    cvr_tf_compile(tf, range, NULL);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = W, o.height = H, o.tf = tf, o.field = 0;
    cvr_camera_init(&o.camera);
    cvr_camera_reset(&o.camera, bounds, (double)W / H);
    cvr_camera_azimuth(&o.camera, 30), cvr_camera_elevation(&o.camera, 20);
    cvr_pool_t *pool;
    cvr_pool_create(threads, &pool, NULL);

    double t_total[64], t_render[64], t_exch[64], t_comp[64], t_gather[64], bytes[64], runs[64];
    int n = 0, failed = 0;
    for (int f = 0; f < frames; f++) {
        cvr_image_t im;
        cvr_mpi_frame_stats_t st;
        MPI_Barrier(MPI_COMM_WORLD);
        if (cvr_mpi_frame(m, pool, &mine, bounds, &o, &im, &st, &err)) {
            fprintf(stderr, "bench_mpi: rank %d: frame %d: %s\n", me, f, err.msg);
            failed = 1;
            break;
        }
        cvr_image_free(&im);
        double loc[4] = { st.render_ms, st.exchange_ms, st.composite_ms, st.gather_ms }, mx[4];
        double sums[2] = { (double)st.bytes_sent, (double)st.runs }, tot[2];
        MPI_Reduce(loc, mx, 4, MPI_DOUBLE, MPI_MAX, 0, MPI_COMM_WORLD);
        MPI_Reduce(sums, tot, 2, MPI_DOUBLE, MPI_SUM, 0, MPI_COMM_WORLD);
        if (f == 0) continue;   /* the first frame pays for first touches */
        t_total[n] = st.total_ms, t_render[n] = mx[0], t_exch[n] = mx[1], t_comp[n] = mx[2], t_gather[n] = mx[3];
        bytes[n] = tot[0], runs[n] = tot[1];
        n++;
    }
    /* One rank: the same frames by cvr_render_blocks alone, the baseline
     * the MPI path (runs to itself, merge) is measured against. */
    double t_one[64];
    int n1 = 0;
    for (int f = 0; N == 1 && !failed && f < frames; f++) {
        cvr_image_t im;
        cvr_render_stats_t rs;
        if (cvr_render_blocks(pool, &mine, &o, &im, &rs, &err)) {
            fprintf(stderr, "bench_mpi: one-process render: %s\n", err.msg);
            break;
        }
        cvr_image_free(&im);
        if (f) t_one[n1++] = rs.total_ms;
    }
    long kb = rss_kb(), kbmax = 0, kbsum = 0;
    MPI_Reduce(&kb, &kbmax, 1, MPI_LONG, MPI_MAX, 0, MPI_COMM_WORLD);
    MPI_Reduce(&kb, &kbsum, 1, MPI_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
    long long cmax = 0, c = my_cells;
    MPI_Reduce(&c, &cmax, 1, MPI_LONG_LONG, MPI_MAX, 0, MPI_COMM_WORLD);
    if (me == 0 && !failed) {
        if (getenv("BENCH_MPI_HEADER"))
            printf("| ranks | blocks | cells | image | frame ms | runs ms | exchange ms | composite ms | gather ms |"
                   " runs/frame | MB exchanged/frame | largest rank's cells | RSS per rank MB (max) | RSS all ranks MB |\n"
                   "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        printf("| %d | %d | %.1fM | %dx%d | %.1f | %.1f | %.1f | %.1f | %.1f | %.0f | %.2f | %.1fM | %.0f | %.0f |\n", N,
               nblocks, total_cells / 1e6, W, H, bench_median(t_total, n), bench_median(t_render, n),
               bench_median(t_exch, n), bench_median(t_comp, n), bench_median(t_gather, n), bench_median(runs, n),
               bench_median(bytes, n) / 1e6, cmax / 1e6, kbmax / 1024.0, kbsum / 1024.0);
        if (n1)
            printf("| (no MPI: cvr_render_blocks) | %d | %.1fM | %dx%d | %.1f | | | | | | | | | |\n", nblocks,
                   total_cells / 1e6, W, H, bench_median(t_one, n1));
        fflush(stdout);
    }
    for (int i = 0; i < mine.n; i++) cvr_grid_destroy(mineb[i]);
    free(tf);
    cvr_pool_destroy(pool);
    cvr_mpi_stop(m);
    return failed;
}
