/* bucket.c - the entry phase (Hong & Kaufman §2.1), in parallel.
 *
 * Bin jobs (one per slice of grid planes) find the exterior faces — grid
 * boundary faces of live cells, and faces between live cells and IBLANK
 * holes — keep the triangles that face the eye (front-facing: their
 * outward normal points at the eye; back faces are exits, which the
 * traversal finds itself), and append each to the tiles its screen
 * bounding box touches; with the eye near or inside the grid they also bin
 * the near-plane caps.  Each bin job keeps its own per-tile lists, so no
 * job waits for another.  Then each tile job scan-converts the triangles
 * of its tile into (depth, scalar, cell, triangle) tuples per pixel and
 * sorts every pixel's bucket by depth.  Buckets live only for the tile.
 */
#include "bucket.h"

#include <math.h>
#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif
#if defined(__AVX512F__) && defined(__AVX512VL__) && defined(__AVX512BW__) && defined(__AVX512DQ__)
#define RASTER16 1
#define NL16     16
#else
#define RASTER16 0
#endif
#include <stdlib.h>
#include <string.h>

#include "clip.h"

/* ---- growable (tile, ref) list of one bin job ------------------------- */
typedef struct pairs {
    uint32_t *tile;
    uint64_t *ref;
    size_t    n, cap;
} pairs_t;

static int pairs_push(pairs_t *p, uint32_t tile, uint64_t ref)
{
    if (p->n == p->cap) {
        size_t cap = p->cap ? 2 * p->cap : 1024;
        uint32_t *t = realloc(p->tile, cap * sizeof *t);
        if (t) p->tile = t;
        uint64_t *r = realloc(p->ref, cap * sizeof *r);
        if (r) p->ref = r;
        if (!t || !r) return CVR_ENOMEM;
        p->cap = cap;
    }
    p->tile[p->n] = tile;
    p->ref[p->n] = ref;
    p->n++;
    return 0;
}

static void pairs_free(pairs_t *p)
{
    free(p->tile);
    free(p->ref);
}

/* Pixel range [lo, hi] whose perturbed centres can lie inside a shape with
 * fixed-point extent [mn, mx]: a centre c is strictly inside only if some
 * vertex has X > c and some has X <= c. */
static inline void px_range(int32_t mn, int32_t mx, int bits, int size, int *lo, int *hi)
{
    int64_t l = -((-(int64_t)mn) >> bits), h = ((int64_t)mx - 1) >> bits;
    if (l < 0) l = 0;
    if (h > size - 1) h = size - 1;
    *lo = (int)l, *hi = (int)h;
}

/* The pixels of the sub-pixel box bb (x min, x max, y min, y max) inside the
 * tile at (x0, y0) of w x h: columns xa..xb, rows ya..yb (empty if a > b). */
static inline void tile_px_box(const cvr_rctx_t *rc, const int32_t bb[4], int x0, int y0, int w, int h, int *xa,
                               int *xb, int *ya, int *yb)
{
    px_range(bb[0], bb[1], rc->view.sub_bits, rc->view.width, xa, xb);
    px_range(bb[2], bb[3], rc->view.sub_bits, rc->view.height, ya, yb);
    if (*xa < x0) *xa = x0;
    if (*xb > x0 + w - 1) *xb = x0 + w - 1;
    if (*ya < y0) *ya = y0;
    if (*yb > y0 + h - 1) *yb = y0 + h - 1;
}

static int bin_bbox(const cvr_rctx_t *rc, pairs_t *p, const int32_t bb[4], uint64_t ref)
{
    int x0, x1, y0, y1;
    px_range(bb[0], bb[1], rc->view.sub_bits, rc->view.width, &x0, &x1);
    px_range(bb[2], bb[3], rc->view.sub_bits, rc->view.height, &y0, &y1);
    if (x0 > x1 || y0 > y1) return 0;
    for (int ty = y0 / rc->ts; ty <= y1 / rc->ts; ty++)
        for (int tx = x0 / rc->ts; tx <= x1 / rc->ts; tx++)
            if (pairs_push(p, (uint32_t)(ty * rc->tx + tx), ref)) return CVR_ENOMEM;
    return 0;
}

/* Handedness of cell `base` seen from face f: +1 when the cell maps index
 * space with positive orientation near that face (its outward normal is
 * CVR_FACE_OUT[f] times the spec-order normal), -1 when mirrored. */
static int handedness(const cvr_rctx_t *rc, int64_t base, int f)
{
    const float *xyz = rc->g->xyz;
    double cc[3] = { 0, 0, 0 }, fc[3] = { 0, 0, 0 }, p[4][3];
    for (int c = 0; c < 8; c++)
        for (int a = 0; a < 3; a++) cc[a] += 0.125 * xyz[3 * (base + rc->off[c]) + a];
    const int corner[4] = { CVR_TRI[2 * f][0], CVR_TRI[2 * f][1], CVR_TRI[2 * f][2], CVR_TRI[2 * f + 1][2] };
    for (int q = 0; q < 4; q++)
        for (int a = 0; a < 3; a++) {
            p[q][a] = xyz[3 * (base + rc->off[corner[q]]) + a];
            fc[a] += 0.25 * p[q][a];
        }
    double d1[3], d2[3];   /* diagonals p00->p11 and p10->p01 */
    for (int a = 0; a < 3; a++) d1[a] = p[2][a] - p[0][a], d2[a] = p[3][a] - p[1][a];
    double n[3] = { d1[1] * d2[2] - d1[2] * d2[1], d1[2] * d2[0] - d1[0] * d2[2], d1[0] * d2[1] - d1[1] * d2[0] };
    double dot = n[0] * (fc[0] - cc[0]) + n[1] * (fc[1] - cc[1]) + n[2] * (fc[2] - cc[2]);
    int h = (dot > 0) - (dot < 0);
    return h == 0 ? 1 : h * CVR_FACE_OUT[f];
}

static inline int pv_valid(const cvr_pvert_t *v) { return v->X != CVR_PV_INVALID; }

/* Bin the front-facing triangles of exterior face f of live cell base. */
static int bin_face(const cvr_rctx_t *rc, cvr_binjob_t *bj, pairs_t *p, int64_t base, int f)
{
    int h = handedness(rc, base, f);
    for (int half = 0; half < 2; half++) {
        int t = 2 * f + half;
        const uint8_t *tc = CVR_TRI[t];
        int64_t vid[3] = { base + rc->off[tc[0]], base + rc->off[tc[1]], base + rc->off[tc[2]] };
        const cvr_pvert_t *a = &rc->pv[vid[0]], *b = &rc->pv[vid[1]], *c = &rc->pv[vid[2]];
        int nv = pv_valid(a) + pv_valid(b) + pv_valid(c), o2d;
        int32_t bb[4];
        if (nv == 0) continue;
        if (nv == 3) {
            int64_t area = ((int64_t)b->X - a->X) * ((int64_t)c->Y - a->Y) -
                           ((int64_t)b->Y - a->Y) * ((int64_t)c->X - a->X);
            if (area == 0) continue;   /* edge-on: no perturbed centre is inside */
            o2d = area > 0 ? 1 : -1;
            bb[0] = a->X < b->X ? (a->X < c->X ? a->X : c->X) : (b->X < c->X ? b->X : c->X);
            bb[1] = a->X > b->X ? (a->X > c->X ? a->X : c->X) : (b->X > c->X ? b->X : c->X);
            bb[2] = a->Y < b->Y ? (a->Y < c->Y ? a->Y : c->Y) : (b->Y < c->Y ? b->Y : c->Y);
            bb[3] = a->Y > b->Y ? (a->Y > c->Y ? a->Y : c->Y) : (b->Y > c->Y ? b->Y : c->Y);
        } else if (!cvr_clip_tri_bbox(rc, NULL, vid, bb, &o2d)) {
            continue;
        }
        /* Front-facing: screen winding (y down) is clockwise for an outward
         * normal pointing at the eye, i.e. o2d * winding * handedness < 0. */
        if (o2d * CVR_FACE_OUT[f] * h > 0) continue;
        bj->n_front++;
        if (bin_bbox(rc, p, bb, (uint64_t)base << 4 | (uint64_t)t)) return CVR_ENOMEM;
    }
    return 0;
}

static int bin_plane(const cvr_rctx_t *rc, cvr_binjob_t *bj, pairs_t *p, const cvr_binitem_t *it)
{
    const int n[3] = { rc->ni, rc->nj, rc->nk };
    const int64_t stride[3] = { 1, rc->sj, rc->sk };
    const int a = it->axis, b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
    const int pl = it->plane;
    const int has_lo = pl >= 1, has_up = pl <= n[a] - 2;
    for (int uc = it->row0; uc < it->row1; uc++)
        for (int ub = 0; ub < n[b] - 1; ub++) {
            int64_t base_up = (int64_t)ub * stride[b] + (int64_t)uc * stride[c] + (int64_t)pl * stride[a];
            int64_t base_lo = base_up - stride[a];
            int live_lo = has_lo && cvr_cell_live(rc, base_lo);
            int live_up = has_up && cvr_cell_live(rc, base_up);
            if (live_lo == live_up) continue;
            int rcode = live_up ? bin_face(rc, bj, p, base_up, 2 * a) : bin_face(rc, bj, p, base_lo, 2 * a + 1);
            if (rcode) return rcode;
        }
    return 0;
}

/* Cells of k-slabs [row0,row1) that the near plane cuts. */
static int bin_caps(const cvr_rctx_t *rc, pairs_t *p, const cvr_binitem_t *it)
{
    for (int k = it->row0; k < it->row1; k++)
        for (int j = 0; j < rc->nj - 1; j++)
            for (int i = 0; i < rc->ni - 1; i++) {
                int64_t base = i + j * rc->sj + k * rc->sk;
                int nv = 0;
                for (int c = 0; c < 8; c++) nv += pv_valid(&rc->pv[base + rc->off[c]]);
                if (nv == 0 || nv == 8 || !cvr_cell_live(rc, base)) continue;
                int32_t bb[4];
                if (!cvr_cap_bbox(rc, NULL, base, bb)) continue;
                if (bin_bbox(rc, p, bb, (uint64_t)base)) return CVR_ENOMEM;
            }
    return 0;
}

/* CSR by tile of a pair list. */
static int to_csr(const cvr_rctx_t *rc, const pairs_t *p, uint32_t **start, void **items, int wide)
{
    uint32_t *st = calloc((size_t)rc->ntiles + 1, sizeof *st);
    void *it = malloc((p->n ? p->n : 1) * (wide ? sizeof(uint64_t) : sizeof(uint32_t)));
    if (!st || !it) {
        free(st);
        free(it);
        return CVR_ENOMEM;
    }
    for (size_t i = 0; i < p->n; i++) st[p->tile[i] + 1]++;
    for (int t = 0; t < rc->ntiles; t++) st[t + 1] += st[t];
    uint32_t *fill = malloc(((size_t)rc->ntiles + 1) * sizeof *fill);
    if (!fill) {
        free(st);
        free(it);
        return CVR_ENOMEM;
    }
    memcpy(fill, st, ((size_t)rc->ntiles + 1) * sizeof *fill);
    for (size_t i = 0; i < p->n; i++) {
        uint32_t at = fill[p->tile[i]]++;
        if (wide) ((uint64_t *)it)[at] = p->ref[i];
        else ((uint32_t *)it)[at] = (uint32_t)p->ref[i];
    }
    free(fill);
    *start = st;
    *items = it;
    return 0;
}

void cvr_bin_job(void *ctx, int job, int worker)
{
    cvr_rctx_t *rc = ctx;
    cvr_binjob_t *bj = &rc->bj[job];
    double t0 = cvr_now_ms();
    pairs_t tri = { 0 }, cap = { 0 };
    int rcode = 0;
    for (int i = bj->item0; i < bj->item1 && !rcode; i++) {
        const cvr_binitem_t *it = &rc->items[i];
        rcode = it->axis < 3 ? bin_plane(rc, bj, &tri, it) : bin_caps(rc, &cap, it);
    }
    if (!rcode) rcode = to_csr(rc, &tri, &bj->tri_start, (void **)&bj->tri, 1);
    if (!rcode && rc->need_clip) rcode = to_csr(rc, &cap, &bj->cap_start, (void **)&bj->cap, 0);
    pairs_free(&tri);
    pairs_free(&cap);
    bj->rc = rcode;
    rc->wst[worker].t_entry += cvr_now_ms() - t0;
}

/* ---- per-tile buckets ---------------------------------------------------- */

/* Room for `more` entries past ws->nent (ent and sorted grow together).
 * Returns 0 or CVR_ENOMEM. */
static int ent_reserve(cvr_wscratch_t *ws, size_t more)
{
    if (CVR_LIKELY(ws->nent + more <= ws->ent_cap)) return 0;
    size_t cap = ws->ent_cap ? 2 * ws->ent_cap : 4096;
    while (cap < ws->nent + more) cap *= 2;
    cvr_bentry_t *e = realloc(ws->ent, cap * sizeof *e);
    if (!e) return CVR_ENOMEM;
    ws->ent = e;
    cvr_bentry_t *s2 = realloc(ws->sorted, cap * sizeof *s2);
    if (!s2) return CVR_ENOMEM;
    ws->sorted = s2;
    ws->bytes += (cap - ws->ent_cap) * 2 * sizeof *e;
    ws->ent_cap = cap;
    return 0;
}

static int push_entry(cvr_wscratch_t *ws, float z, float s, int64_t base, int local, int o_in, int pix)
{
    if (CVR_UNLIKELY(ws->nent == ws->ent_cap) && ent_reserve(ws, 1)) return CVR_ENOMEM;
    cvr_bentry_t *e = &ws->ent[ws->nent++];
    e->z = z, e->s = s, e->base = (uint32_t)base, e->local = (uint8_t)local, e->o_in = (int8_t)o_in;
    e->pix = (uint16_t)pix;
    return 0;
}

#if RASTER16
/* The lanes' layout over a pixel box bw x bh: 2^lw columns by 16 >> lw
 * rows (16x1 to 1x16), whichever takes the fewest blocks; each lane's
 * column and row in the block (ldx, ldy).  Returns lw. */
static inline int lane_layout(int bw, int bh, __m512i *ldx, __m512i *ldy)
{
    int lw = 4, best = ((bw + 15) >> 4) * bh;
    for (int l = 3; l >= 0; l--) {
        const int rows = 16 >> l, n = ((bw + (1 << l) - 1) >> l) * ((bh + rows - 1) / rows);
        if (n < best) best = n, lw = l;
    }
    const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    *ldx = _mm512_and_si512(lane, _mm512_set1_epi32((1 << lw) - 1));
    *ldy = _mm512_srli_epi32(lane, (unsigned)lw);
    return lw;
}

/* The hits of a block of 16 pixels (lanes `hits`) as bucket entries, in
 * lane order: depth and scalar by cvr_interp's arithmetic from the corner
 * weights l0..l2 (|E| of the edges opposite corners a, b, c) and the
 * corners' depth terms q and scalars s, then (z, s, base, word 3 | pixel
 * << 16) interleaved into 16-byte entries (raster_tri16, raster_face16, below).
 * Returns 0 or CVR_ENOMEM. */
static inline __attribute__((always_inline)) int emit16(cvr_wscratch_t *ws, int parallel, __m512 l0, __m512 l1,
                                                        __m512 l2, __m512 qa, __m512 qb, __m512 qc, __m512 sa,
                                                        __m512 sb, __m512 sc, __m512i xv, __m512i yv, int x0, int y0,
                                                        int w, __m512i w3lo, __m512i basev,
                                                        __mmask16 hits)
{
    __m512 z, s;
    if (parallel) {
        const __m512 inv = _mm512_div_ps(_mm512_set1_ps(1.0f), _mm512_add_ps(_mm512_add_ps(l0, l1), l2));
        s = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(l0, sa), _mm512_mul_ps(l1, sb)), _mm512_mul_ps(l2, sc)),
                          inv);
        z = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(l0, qa), _mm512_mul_ps(l1, qb)), _mm512_mul_ps(l2, qc)),
                          inv);
    } else {
        const __m512 w0 = _mm512_mul_ps(l0, qa), w1 = _mm512_mul_ps(l1, qb), w2 = _mm512_mul_ps(l2, qc);
        const __m512 inv = _mm512_div_ps(_mm512_set1_ps(1.0f), _mm512_add_ps(_mm512_add_ps(w0, w1), w2));
        s = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(w0, sa), _mm512_mul_ps(w1, sb)), _mm512_mul_ps(w2, sc)),
                          inv);
        z = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(l0, l1), l2), inv);
    }
    const __m512i pix = _mm512_add_epi32(_mm512_mullo_epi32(_mm512_sub_epi32(yv, _mm512_set1_epi32(y0)), _mm512_set1_epi32(w)),
                                         _mm512_sub_epi32(xv, _mm512_set1_epi32(x0)));
    const __m512i w3 = _mm512_or_si512(w3lo, _mm512_slli_epi32(pix, 16));
    /* compress the hits to lanes 0..n-1, then interleave (z, s, base,
     * word 3) into 16-byte entries; the hits' lanes 0..15 go to the lanes
     * that the interleave takes entry by entry (a 4x4 transpose of lane
     * numbers) */
    const __m512i tr = _mm512_setr_epi32(0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15);
    const int n = __builtin_popcount(hits);
    if (ent_reserve(ws, 16)) return CVR_ENOMEM;
    const __m512 zc = _mm512_permutexvar_ps(tr, _mm512_maskz_compress_ps(hits, z));
    const __m512 scv = _mm512_permutexvar_ps(tr, _mm512_maskz_compress_ps(hits, s));
    const __m512i wc = _mm512_permutexvar_epi32(tr, _mm512_maskz_compress_epi32(hits, w3));
    const __m512 zs_lo = _mm512_unpacklo_ps(zc, scv), zs_hi = _mm512_unpackhi_ps(zc, scv);
    const __m512 bw_lo = _mm512_castsi512_ps(_mm512_unpacklo_epi32(basev, wc));
    const __m512 bw_hi = _mm512_castsi512_ps(_mm512_unpackhi_epi32(basev, wc));
    float *out = (float *)(ws->ent + ws->nent);
    _mm512_storeu_pd((double *)out, _mm512_unpacklo_pd(_mm512_castps_pd(zs_lo), _mm512_castps_pd(bw_lo)));
    if (n > 4) _mm512_storeu_pd((double *)(out + 16), _mm512_unpackhi_pd(_mm512_castps_pd(zs_lo), _mm512_castps_pd(bw_lo)));
    if (n > 8) _mm512_storeu_pd((double *)(out + 32), _mm512_unpacklo_pd(_mm512_castps_pd(zs_hi), _mm512_castps_pd(bw_hi)));
    if (n > 12) _mm512_storeu_pd((double *)(out + 48), _mm512_unpackhi_pd(_mm512_castps_pd(zs_hi), _mm512_castps_pd(bw_hi)));
    ws->nent += (size_t)n;
    return 0;
}

/* ---- sixteen pixels at once (AVX-512) -----------------------------------
 * The lanes cover a block of the triangle's pixel box: 16 columns of one
 * row, 8 of two rows, 4 of four, 2 of eight or 1 of 16, whichever takes
 * the fewest blocks (most front triangles are a few pixels across).  Each lane does exactly
 * the float arithmetic of cvr_edge_eval and cvr_interp (the same
 * operations in the same order, -ffp-contract=off), with the exact int64
 * sign where the float is unsure, so every decision, depth and scalar is
 * the scalar path's; the hits leave as whole entries, compressed and
 * interleaved in registers (their order in ws->ent does not matter: the
 * buckets are sorted by pixel and then by (depth, cell, triangle)). */
static int raster_tri16(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_pvert_t *P[3], const int64_t id[3],
                        int64_t base, int t, int xa, int xb, int ya, int yb, int x0, int y0, int w)
{
    const int bw = xb - xa + 1, bh = yb - ya + 1;
    __m512i ldx, ldy;
    const int lw = lane_layout(bw, bh, &ldx, &ldy), cols = 1 << lw, rows = 16 >> lw;
    const int sb = rc->view.sub_bits;
    int eu[3], ev[3], flip[3];
    for (int e = 0; e < 3; e++) {
        int u = e, v = (e + 1) % 3;
        flip[e] = id[u] > id[v];
        if (flip[e]) { const int tmp = u; u = v; v = tmp; }
        eu[e] = u, ev[e] = v;
    }
    __m512i VX[3], VY[3];
    for (int c = 0; c < 3; c++) VX[c] = _mm512_set1_epi32(P[c]->X), VY[c] = _mm512_set1_epi32(P[c]->Y);
    const __m512 absm = _mm512_castsi512_ps(_mm512_set1_epi32(0x7fffffff));
    const __m512 eps = _mm512_set1_ps(0x1p-20f);
    const __m512 qa = _mm512_set1_ps(P[0]->q), qb = _mm512_set1_ps(P[1]->q), qc = _mm512_set1_ps(P[2]->q);
    const __m512 sa = _mm512_set1_ps(P[0]->s), sbv = _mm512_set1_ps(P[1]->s), sc = _mm512_set1_ps(P[2]->s);
    const int parallel = rc->view.parallel;
    /* entry word 3: local | o_in << 8 | pix << 16; o_in = o2d * CVR_FACE_OUT */
    const int o_face = CVR_FACE_OUT[t >> 1];
    const __m512i w3p = _mm512_set1_epi32(t | (int)(uint8_t)(int8_t)o_face << 8);
    const __m512i w3n = _mm512_set1_epi32(t | (int)(uint8_t)(int8_t)-o_face << 8);
    const __m512i basev = _mm512_set1_epi32((int32_t)(uint32_t)base);
    for (int ys = ya; ys <= yb; ys += rows)
        for (int xs = xa; xs <= xb; xs += cols) {
            const __m512i xv = _mm512_add_epi32(_mm512_set1_epi32(xs), ldx);
            const __m512i yv = _mm512_add_epi32(_mm512_set1_epi32(ys), ldy);
            const __mmask16 valid = _mm512_cmple_epi32_mask(xv, _mm512_set1_epi32(xb)) &
                                    _mm512_cmple_epi32_mask(yv, _mm512_set1_epi32(yb));
            const __m512i px = _mm512_slli_epi32(xv, (unsigned)sb), py = _mm512_slli_epi32(yv, (unsigned)sb);
            __m512 E[3];
            __mmask16 pos[3], neg[3];
            for (int e = 0; e < 3; e++) {
                const int u = eu[e], v = ev[e];
                const __m512i ixu = _mm512_sub_epi32(VX[u], px), iyu = _mm512_sub_epi32(VY[u], py);
                const __m512i ixv = _mm512_sub_epi32(VX[v], px), iyv = _mm512_sub_epi32(VY[v], py);
                const __m512 fxu = _mm512_cvtepi32_ps(ixu), fyu = _mm512_cvtepi32_ps(iyu);
                const __m512 fxv = _mm512_cvtepi32_ps(ixv), fyv = _mm512_cvtepi32_ps(iyv);
                const __m512 Ee = _mm512_fmsub_ps(fxu, fyv, _mm512_mul_ps(fyu, fxv));
                const __m512 bound = _mm512_mul_ps(
                    _mm512_mul_ps(_mm512_add_ps(_mm512_and_ps(fxu, absm), _mm512_and_ps(fyu, absm)),
                                  _mm512_add_ps(_mm512_and_ps(fxv, absm), _mm512_and_ps(fyv, absm))),
                    eps);
                __mmask16 p = _mm512_cmp_ps_mask(Ee, bound, _CMP_GT_OQ);
                __mmask16 n = _mm512_cmp_ps_mask(Ee, _mm512_sub_ps(_mm512_setzero_ps(), bound), _CMP_LT_OQ);
                unsigned unsure = (unsigned)(~(p | n) & valid);
                if (CVR_UNLIKELY(unsure)) {   /* near a tie: exact */
                    int32_t dxu[16], dyu[16], dxv[16], dyv[16];
                    _mm512_storeu_si512(dxu, ixu), _mm512_storeu_si512(dyu, iyu);
                    _mm512_storeu_si512(dxv, ixv), _mm512_storeu_si512(dyv, iyv);
                    for (; unsure; unsure &= unsure - 1) {
                        const int k = __builtin_ctz(unsure);
                        int64_t val;
                        const int sg = cvr_edge_sign(dxu[k], dyu[k], dxv[k], dyv[k], &val);
                        p |= (__mmask16)((sg > 0) << k), n |= (__mmask16)((sg < 0) << k);
                    }
                }
                if (flip[e]) {
                    const __mmask16 tmp = p;
                    p = n, n = tmp;
                    E[e] = _mm512_sub_ps(_mm512_setzero_ps(), Ee);
                } else {
                    E[e] = Ee;
                }
                pos[e] = p, neg[e] = n;
            }
            const __mmask16 hitp = pos[0] & pos[1] & pos[2] & valid, hitn = neg[0] & neg[1] & neg[2] & valid;
            const __mmask16 hits = hitp | hitn;
            if (!hits) continue;
            /* cvr_interp, lane by lane: corner weights |E1|, |E2|, |E0| */
            const __m512 l0 = _mm512_and_ps(E[1], absm), l1 = _mm512_and_ps(E[2], absm), l2 = _mm512_and_ps(E[0], absm);
            if (emit16(ws, parallel, l0, l1, l2, qa, qb, qc, sa, sbv, sc, xv, yv, x0, y0, w,
                       _mm512_mask_mov_epi32(w3n, hitp, w3p), basev, hits))
                return CVR_ENOMEM;
        }
    return 0;
}
/* Both triangles of face f of cell base, unclipped, both of orientation
 * o2d (bin_face bins front faces only, so both wind alike; the caller
 * checks), with pixels box[k] in the tile.  A pixel centre inside one of
 * them is on that one's side of their shared edge p00-p11 (a centre
 * inside a triangle has all three edge functions of its orientation; the
 * shared edge's is one function, of opposite signs in the two), so each
 * lane tests one triangle, the one on its side: three edge functions a
 * block (raster_tri16 would take three for each triangle, over boxes that
 * are mostly one).  Every lane's operations are raster_tri16's for its
 * triangle, operand for operand; a pixel gets at most one entry of the
 * face, so the order of the hits in ws->ent is each pixel's as before. */
static int raster_face16(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int64_t base, int f, int o2d, const int box[2][4],
                         int x0, int y0, int w)
{
    /* slots: p00 p10 p11 p01 = a b c d; triangle 2f = (a, b, c), 2f + 1 = (a, c, d) */
    const uint8_t *ta = CVR_TRI[2 * f];
    const int id[4] = { ta[0], ta[1], ta[2], CVR_TRI[2 * f + 1][2] };
    const cvr_pvert_t *V[4];
    for (int k = 0; k < 4; k++) V[k] = &rc->pv[base + rc->off[id[k]]];
    const int xa = box[0][0] < box[1][0] ? box[0][0] : box[1][0], xb = box[0][1] > box[1][1] ? box[0][1] : box[1][1];
    const int ya = box[0][2] < box[1][2] ? box[0][2] : box[1][2], yb = box[0][3] > box[1][3] ? box[0][3] : box[1][3];
    const int bw = xb - xa + 1, bh = yb - ya + 1;
    __m512i ldx, ldy;
    const int lw = lane_layout(bw, bh, &ldx, &ldy), cols = 1 << lw, rows = 16 >> lw;
    const int sb = rc->view.sub_bits;
    /* the edges, each from its lower-numbered corner (canonical): D the
     * shared one; X triangle 2f's a->b or 2f + 1's d->a, Y its b->c or
     * c->d; fl*: the triangle's cyclic edge runs against the canonical */
    enum { D, XA, XB, YA, YB, NE };
    static const int EU[NE] = { 2, 0, 3, 1, 2 }, EV[NE] = { 0, 1, 0, 2, 3 };   /* cyclic u -> v, slots */
    __m512i UX[NE], UY[NE], WX[NE], WY[NE];
    int fl[NE];
    for (int e = 0; e < NE; e++) {
        int u = EU[e], v = EV[e];
        fl[e] = id[u] > id[v];
        if (fl[e]) { const int tmp = u; u = v; v = tmp; }
        UX[e] = _mm512_set1_epi32(V[u]->X), UY[e] = _mm512_set1_epi32(V[u]->Y);
        WX[e] = _mm512_set1_epi32(V[v]->X), WY[e] = _mm512_set1_epi32(V[v]->Y);
    }
    /* D runs c->a in 2f and a->c in 2f + 1: its flips are opposite */
    const __mmask16 fDA = fl[D] ? 0xffff : 0, fXA = fl[XA] ? 0xffff : 0, fXB = fl[XB] ? 0xffff : 0;
    const __mmask16 fYA = fl[YA] ? 0xffff : 0, fYB = fl[YB] ? 0xffff : 0;
    const __m512 absm = _mm512_castsi512_ps(_mm512_set1_epi32(0x7fffffff));
    const __m512 eps = _mm512_set1_ps(0x1p-20f);
    const int parallel = rc->view.parallel;
    const __m512 qa = _mm512_set1_ps(V[0]->q), qbA = _mm512_set1_ps(V[1]->q), qc = _mm512_set1_ps(V[2]->q);
    const __m512 qd = _mm512_set1_ps(V[3]->q);
    const __m512 sa = _mm512_set1_ps(V[0]->s), sbA = _mm512_set1_ps(V[1]->s), sc = _mm512_set1_ps(V[2]->s);
    const __m512 sd = _mm512_set1_ps(V[3]->s);
    /* entry word 3: local | o_in << 8 | pix << 16; o_in = o2d * CVR_FACE_OUT */
    const int t = 2 * f, o_face = CVR_FACE_OUT[f];
    const __m512i w3pA = _mm512_set1_epi32(t | (int)(uint8_t)(int8_t)o_face << 8);
    const __m512i w3nA = _mm512_set1_epi32(t | (int)(uint8_t)(int8_t)-o_face << 8);
    const __m512i one = _mm512_set1_epi32(1);
    const __m512i basev = _mm512_set1_epi32((int32_t)(uint32_t)base);
    for (int ys = ya; ys <= yb; ys += rows)
        for (int xs = xa; xs <= xb; xs += cols) {
            const __m512i xv = _mm512_add_epi32(_mm512_set1_epi32(xs), ldx);
            const __m512i yv = _mm512_add_epi32(_mm512_set1_epi32(ys), ldy);
            const __m512i px = _mm512_slli_epi32(xv, (unsigned)sb), py = _mm512_slli_epi32(yv, (unsigned)sb);
            __mmask16 valid[2];
            for (int k = 0; k < 2; k++)
                valid[k] = _mm512_cmpge_epi32_mask(xv, _mm512_set1_epi32(box[k][0])) &
                           _mm512_cmple_epi32_mask(xv, _mm512_set1_epi32(box[k][1])) &
                           _mm512_cmpge_epi32_mask(yv, _mm512_set1_epi32(box[k][2])) &
                           _mm512_cmple_epi32_mask(yv, _mm512_set1_epi32(box[k][3]));
            const __mmask16 anyv = valid[0] | valid[1];
            if (!anyv) continue;
            /* one canonical edge (vertices u, w per lane): its float value and exact sign masks */
#define EDGE(ux, uy, wx, wy, Eo, po, no)                                                                        \
    do {                                                                                                        \
        const __m512i ixu = _mm512_sub_epi32(ux, px), iyu = _mm512_sub_epi32(uy, py);                           \
        const __m512i ixv = _mm512_sub_epi32(wx, px), iyv = _mm512_sub_epi32(wy, py);                           \
        const __m512 fxu = _mm512_cvtepi32_ps(ixu), fyu = _mm512_cvtepi32_ps(iyu);                              \
        const __m512 fxv = _mm512_cvtepi32_ps(ixv), fyv = _mm512_cvtepi32_ps(iyv);                              \
        const __m512 Ee = _mm512_fmsub_ps(fxu, fyv, _mm512_mul_ps(fyu, fxv));                                   \
        const __m512 bound = _mm512_mul_ps(                                                                     \
            _mm512_mul_ps(_mm512_add_ps(_mm512_and_ps(fxu, absm), _mm512_and_ps(fyu, absm)),                    \
                          _mm512_add_ps(_mm512_and_ps(fxv, absm), _mm512_and_ps(fyv, absm))),                   \
            eps);                                                                                               \
        __mmask16 p_ = _mm512_cmp_ps_mask(Ee, bound, _CMP_GT_OQ);                                               \
        __mmask16 n_ = _mm512_cmp_ps_mask(Ee, _mm512_sub_ps(_mm512_setzero_ps(), bound), _CMP_LT_OQ);          \
        unsigned unsure = (unsigned)(~(p_ | n_) & anyv);                                                        \
        if (CVR_UNLIKELY(unsure)) { /* near a tie: exact */                                                     \
            int32_t dxu[16], dyu[16], dxv[16], dyv[16];                                                         \
            _mm512_storeu_si512(dxu, ixu), _mm512_storeu_si512(dyu, iyu);                                       \
            _mm512_storeu_si512(dxv, ixv), _mm512_storeu_si512(dyv, iyv);                                       \
            for (; unsure; unsure &= unsure - 1) {                                                              \
                const int k = __builtin_ctz(unsure);                                                            \
                int64_t val;                                                                                    \
                const int sg = cvr_edge_sign(dxu[k], dyu[k], dxv[k], dyv[k], &val);                             \
                p_ |= (__mmask16)((sg > 0) << k), n_ |= (__mmask16)((sg < 0) << k);                             \
            }                                                                                                   \
        }                                                                                                       \
        Eo = Ee, po = p_, no = n_;                                                                              \
    } while (0)
            __m512 ED, EX, EY;
            __mmask16 pD, nD, pX, nX, pY, nY;
            EDGE(UX[D], UY[D], WX[D], WY[D], ED, pD, nD);
            /* the lanes of triangle 2f: the shared edge, as 2f runs it, of sign o2d */
            const __mmask16 A = o2d > 0 ? (__mmask16)((pD & ~fDA) | (nD & fDA)) : (__mmask16)((nD & ~fDA) | (pD & fDA));
            EDGE(_mm512_mask_mov_epi32(UX[XB], A, UX[XA]), _mm512_mask_mov_epi32(UY[XB], A, UY[XA]),
                 _mm512_mask_mov_epi32(WX[XB], A, WX[XA]), _mm512_mask_mov_epi32(WY[XB], A, WY[XA]), EX, pX, nX);
            EDGE(_mm512_mask_mov_epi32(UX[YB], A, UX[YA]), _mm512_mask_mov_epi32(UY[YB], A, UY[YA]),
                 _mm512_mask_mov_epi32(WX[YB], A, WX[YA]), _mm512_mask_mov_epi32(WY[YB], A, WY[YA]), EY, pY, nY);
#undef EDGE
            /* signs along each lane's triangle's cycle */
            const __mmask16 fD = (A & fDA) | (~A & ~fDA), fX = (A & fXA) | (~A & fXB), fY = (A & fYA) | (~A & fYB);
            const __mmask16 posD = (pD & ~fD) | (nD & fD), negD = (nD & ~fD) | (pD & fD);
            const __mmask16 posX = (pX & ~fX) | (nX & fX), negX = (nX & ~fX) | (pX & fX);
            const __mmask16 posY = (pY & ~fY) | (nY & fY), negY = (nY & ~fY) | (pY & fY);
            const __mmask16 vk = (A & valid[0]) | (~A & valid[1]);
            const __mmask16 hitp = posD & posX & posY & vk, hitn = negD & negX & negY & vk;
            const __mmask16 hits = hitp | hitn;
            if (!hits) continue;
            /* cvr_interp, lane by lane: corner weights |E1|, |E2|, |E0| of
             * (a, b, c) = (|Y|, |D|, |X|) in 2f, of (a, c, d) = (|Y|, |X|, |D|) in 2f + 1 */
            const __m512 aX = _mm512_and_ps(EX, absm), aD = _mm512_and_ps(ED, absm);
            const __m512 l0 = _mm512_and_ps(EY, absm), l1 = _mm512_mask_mov_ps(aX, A, aD), l2 = _mm512_mask_mov_ps(aD, A, aX);
            const __m512 qb = _mm512_mask_mov_ps(qc, A, qbA), qcc = _mm512_mask_mov_ps(qd, A, qc);
            const __m512 sbv = _mm512_mask_mov_ps(sc, A, sbA), scc = _mm512_mask_mov_ps(sd, A, sc);
            /* 2f + 1's lanes: local t + 1 */
            const __m512i w3t = _mm512_mask_add_epi32(_mm512_mask_mov_epi32(w3nA, hitp, w3pA), (__mmask16)~A,
                                                      _mm512_mask_mov_epi32(w3nA, hitp, w3pA), one);
            if (emit16(ws, parallel, l0, l1, l2, qa, qb, qcc, sa, sbv, scc, xv, yv, x0, y0, w, w3t, basev, hits))
                return CVR_ENOMEM;
        }
    return 0;
}
#endif

static int raster_tri(const cvr_rctx_t *rc, cvr_wscratch_t *ws, uint64_t ref, int x0, int y0, int w, int h)
{
    int64_t base = (int64_t)(ref >> 4);
    int t = (int)(ref & 15);
    const uint8_t *tc = CVR_TRI[t];
    int64_t vid[3] = { base + rc->off[tc[0]], base + rc->off[tc[1]], base + rc->off[tc[2]] };
    const cvr_pvert_t *a = &rc->pv[vid[0]], *b = &rc->pv[vid[1]], *c = &rc->pv[vid[2]];
    const int o_face = CVR_FACE_OUT[t >> 1];
    int clipped = !(pv_valid(a) && pv_valid(b) && pv_valid(c));
    int32_t bb[4];
    int o2d, xa, xb, ya, yb;
    if (clipped) {
        if (!cvr_clip_tri_bbox(rc, ws->clip, vid, bb, &o2d)) return 0;
    } else {
        bb[0] = a->X < b->X ? (a->X < c->X ? a->X : c->X) : (b->X < c->X ? b->X : c->X);
        bb[1] = a->X > b->X ? (a->X > c->X ? a->X : c->X) : (b->X > c->X ? b->X : c->X);
        bb[2] = a->Y < b->Y ? (a->Y < c->Y ? a->Y : c->Y) : (b->Y < c->Y ? b->Y : c->Y);
        bb[3] = a->Y > b->Y ? (a->Y > c->Y ? a->Y : c->Y) : (b->Y > c->Y ? b->Y : c->Y);
    }
    tile_px_box(rc, bb, x0, y0, w, h, &xa, &xb, &ya, &yb);
    const int parallel = rc->view.parallel;
    const int64_t id[3] = { tc[0], tc[1], tc[2] };
#if RASTER16
    if (!clipped && !rc->scalar) {   /* (rc->scalar: the per-pixel code below, for the tests) */
        if (xa > xb || ya > yb) return 0;
        const cvr_pvert_t *P[3] = { a, b, c };
        return raster_tri16(rc, ws, P, id, base, t, xa, xb, ya, yb, x0, y0, w);
    }
#elif defined(__AVX2__) && defined(__FMA__)
    if (!clipped && !rc->scalar) {   /* (rc->scalar: the per-pixel code below, for the tests) */
        /* Eight pixels of a row at once, with exactly the arithmetic of
         * cvr_tri_test3 (same canonical edges, same float formula, exact
         * int64 where the float is unsure), so every decision and every
         * depth equals the traversal's. */
        const cvr_pvert_t *P[3] = { a, b, c };
        int eu[3], ev[3];
        float efl[3];   /* -1 where the cyclic edge runs against its canonical direction */
        for (int e = 0; e < 3; e++) {
            int u = e, v = (e + 1) % 3;
            efl[e] = 1.0f;
            if (id[u] > id[v]) { int tmp = u; u = v; v = tmp; efl[e] = -1.0f; }
            eu[e] = u, ev[e] = v;
        }
        const int sb = rc->view.sub_bits;
        const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        const __m256 absm = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
        for (int y = ya; y <= yb; y++) {
            const int32_t py = y << sb;
            for (int xs = xa; xs <= xb; xs += 8) {
                const __m256i pxv = _mm256_slli_epi32(_mm256_add_epi32(_mm256_set1_epi32(xs), lane), sb);
                __m256 E[3];
                int pos[3], neg[3];
                for (int e = 0; e < 3; e++) {
                    const cvr_pvert_t *U = P[eu[e]], *V = P[ev[e]];
                    const __m256 xu = _mm256_cvtepi32_ps(_mm256_sub_epi32(_mm256_set1_epi32(U->X), pxv));
                    const __m256 xv = _mm256_cvtepi32_ps(_mm256_sub_epi32(_mm256_set1_epi32(V->X), pxv));
                    const __m256 yu = _mm256_set1_ps((float)(U->Y - py)), yv = _mm256_set1_ps((float)(V->Y - py));
                    const __m256 Ee = _mm256_fmsub_ps(xu, yv, _mm256_mul_ps(yu, xv));
                    const __m256 bound = _mm256_mul_ps(
                        _mm256_mul_ps(_mm256_add_ps(_mm256_and_ps(xu, absm), _mm256_and_ps(yu, absm)),
                                      _mm256_add_ps(_mm256_and_ps(xv, absm), _mm256_and_ps(yv, absm))),
                        _mm256_set1_ps(0x1p-20f));
                    E[e] = _mm256_mul_ps(Ee, _mm256_set1_ps(efl[e]));
                    int p = _mm256_movemask_ps(_mm256_cmp_ps(Ee, bound, _CMP_GT_OQ));
                    int n = _mm256_movemask_ps(_mm256_cmp_ps(Ee, _mm256_sub_ps(_mm256_setzero_ps(), bound), _CMP_LT_OQ));
                    int unsure = ~(p | n) & 0xff;
                    for (; unsure; unsure &= unsure - 1) {   /* near a tie: exact */
                        const int k = __builtin_ctz(unsure);
                        const int32_t px = (xs + k) << sb;
                        int64_t val;
                        const int sg = cvr_edge_sign(U->X - px, U->Y - py, V->X - px, V->Y - py, &val);
                        p |= (sg > 0) << k, n |= (sg < 0) << k;
                    }
                    if (efl[e] < 0) { const int tmp = p; p = n; n = tmp; }
                    pos[e] = p, neg[e] = n;
                }
                int hitp = pos[0] & pos[1] & pos[2], hitn = neg[0] & neg[1] & neg[2];
                const int valid = xb - xs >= 7 ? 0xff : (1 << (xb - xs + 1)) - 1;
                int hits = (hitp | hitn) & valid;
                if (!hits) continue;
                float ev0[8], ev1[8], ev2[8];
                _mm256_storeu_ps(ev0, E[0]);
                _mm256_storeu_ps(ev1, E[1]);
                _mm256_storeu_ps(ev2, E[2]);
                for (; hits; hits &= hits - 1) {
                    const int k = __builtin_ctz(hits), x = xs + k;
                    const float l[3] = { __builtin_fabsf(ev1[k]), __builtin_fabsf(ev2[k]), __builtin_fabsf(ev0[k]) };
                    float sf;
                    const float z = cvr_interp(parallel, l, a, b, c, &sf);
                    o2d = (hitp >> k) & 1 ? 1 : -1;
                    if (push_entry(ws, z, sf, base, t, o2d * o_face, (y - y0) * w + (x - x0))) return CVR_ENOMEM;
                }
            }
        }
        return 0;
    }
#endif
    for (int y = ya; y <= yb; y++)
        for (int x = xa; x <= xb; x++) {
            double z, s;
            if (clipped) {
                if (!cvr_clip_tri_test(rc, ws->clip, vid, x, y, &z, &s, &o2d)) continue;
            } else {
                const int32_t px = x << rc->view.sub_bits, py = y << rc->view.sub_bits;
                const int32_t dx[3] = { a->X - px, b->X - px, c->X - px };
                const int32_t dy[3] = { a->Y - py, b->Y - py, c->Y - py };
                cvr_tri_hit_t hit;
                if (!cvr_tri_test3(dx, dy, id, &hit)) continue;
                o2d = hit.o2d;
                float sf;
                z = cvr_interp(parallel, hit.l, a, b, c, &sf);
                s = sf;
            }
            if (push_entry(ws, (float)z, (float)s, base, t, o2d * o_face, (y - y0) * w + (x - x0)))
                return CVR_ENOMEM;
        }
    return 0;
}

/* Both triangles of one face, binned to the tile as refs ref (its even
 * triangle) and ref + 1: in one pass where both are unclipped, wind alike
 * and have pixels here (raster_face16), else as raster_tri does each. */
static int raster_pair(const cvr_rctx_t *rc, cvr_wscratch_t *ws, uint64_t ref, int x0, int y0, int w, int h)
{
#if RASTER16
    if (!rc->scalar) {
        const int64_t base = (int64_t)(ref >> 4);
        const int t = (int)(ref & 15);
        int box[2][4], o2d[2] = { 0, 0 }, unclipped = 1;
        for (int k = 0; k < 2 && unclipped; k++) {
            const uint8_t *tc = CVR_TRI[t + k];
            const cvr_pvert_t *a = &rc->pv[base + rc->off[tc[0]]], *b = &rc->pv[base + rc->off[tc[1]]],
                              *c = &rc->pv[base + rc->off[tc[2]]];
            unclipped = pv_valid(a) && pv_valid(b) && pv_valid(c);
            const int64_t area = ((int64_t)b->X - a->X) * ((int64_t)c->Y - a->Y) -
                                 ((int64_t)b->Y - a->Y) * ((int64_t)c->X - a->X);
            o2d[k] = (area > 0) - (area < 0);
            const int32_t bb[4] = {
                a->X < b->X ? (a->X < c->X ? a->X : c->X) : (b->X < c->X ? b->X : c->X),
                a->X > b->X ? (a->X > c->X ? a->X : c->X) : (b->X > c->X ? b->X : c->X),
                a->Y < b->Y ? (a->Y < c->Y ? a->Y : c->Y) : (b->Y < c->Y ? b->Y : c->Y),
                a->Y > b->Y ? (a->Y > c->Y ? a->Y : c->Y) : (b->Y > c->Y ? b->Y : c->Y),
            };
            tile_px_box(rc, bb, x0, y0, w, h, &box[k][0], &box[k][1], &box[k][2], &box[k][3]);
        }
        if (unclipped && o2d[0] != 0 && o2d[0] == o2d[1] && box[0][0] <= box[0][1] && box[0][2] <= box[0][3] &&
            box[1][0] <= box[1][1] && box[1][2] <= box[1][3])
            return raster_face16(rc, ws, base, t >> 1, o2d[0], box, x0, y0, w);
    }
#endif
    if (raster_tri(rc, ws, ref, x0, y0, w, h)) return CVR_ENOMEM;
    return raster_tri(rc, ws, ref + 1, x0, y0, w, h);
}

static int raster_cap(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int64_t base, int x0, int y0, int w, int h)
{
    int32_t bb[4];
    int xa, xb, ya, yb;
    if (!cvr_cap_bbox(rc, ws->clip, base, bb)) return 0;
    tile_px_box(rc, bb, x0, y0, w, h, &xa, &xb, &ya, &yb);
    for (int y = ya; y <= yb; y++)
        for (int x = xa; x <= xb; x++) {
            float s;
            if (!cvr_cap_test(rc, ws->clip, base, x, y, &s)) continue;
            if (push_entry(ws, (float)rc->view.z_near, s, base, CVR_ENTRY_CAP, 0, (y - y0) * w + (x - x0)))
                return CVR_ENOMEM;
        }
    return 0;
}

static inline int entry_less(const cvr_bentry_t *p, const cvr_bentry_t *q)
{
    if (p->z != q->z) return p->z < q->z;
    if (p->base != q->base) return p->base < q->base;
    return p->local < q->local;
}

/* Insertion sort of the entries [e, end) by entry_less. */
static void bucket_sort(cvr_bentry_t *e, cvr_bentry_t *end)
{
    const int n = (int)(end - e);
    for (int i = 1; i < n; i++) {
        cvr_bentry_t v = e[i];
        int j = i - 1;
        while (j >= 0 && entry_less(&v, &e[j])) {
            e[j + 1] = e[j];
            j--;
        }
        e[j + 1] = v;
    }
}

int cvr_tile_buckets(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int tile, int x0, int y0, int w, int h)
{
    ws->nent = 0;
    for (int b = 0; b < rc->nbj; b++) {
        const cvr_binjob_t *bj = &rc->bj[b];
        /* a face's two triangles are neighbours in the list (bin_face) */
        const uint32_t end = bj->tri_start[tile + 1];
        for (uint32_t r = bj->tri_start[tile]; r < end; r++) {
            const uint64_t ref = bj->tri[r];
            if (!(ref & 1) && r + 1 < end && bj->tri[r + 1] == ref + 1) {
                if (raster_pair(rc, ws, ref, x0, y0, w, h)) return CVR_ENOMEM;
                r++;
            } else if (raster_tri(rc, ws, ref, x0, y0, w, h)) {
                return CVR_ENOMEM;
            }
        }
        if (bj->cap_start)
            for (uint32_t r = bj->cap_start[tile]; r < bj->cap_start[tile + 1]; r++)
                if (raster_cap(rc, ws, bj->cap[r], x0, y0, w, h)) return CVR_ENOMEM;
    }
    if (!ws->nent) return 0;   /* no ray to cast (most tiles of most blocks of many) */
    /* Counting sort by pixel, then insertion sort of each bucket by depth
     * (ties by cell and triangle, so the order never depends on tiling).
     * The counts go two ahead (pixel p's at st[p + 2]), so that after the
     * prefix sum st[p + 1] is where p's bucket starts, the scatter moves it
     * to where p + 1's starts, and st[0..npix] are the buckets' starts. */
    const int npix = w * h;
    uint32_t *st = ws->pix_start;   /* npix + 2 (scratch_get) */
    memset(st, 0, ((size_t)npix + 2) * sizeof *st);
    for (size_t i = 0; i < ws->nent; i++) st[ws->ent[i].pix + 2]++;
#if RASTER16
    {   /* prefix sum, 16 at a time: in-register scan plus the carry */
        const __m512i zero = _mm512_setzero_si512(), last = _mm512_set1_epi32(NL16 - 1);
        __m512i carry = zero;
        for (int p = 0; p < npix + 2; p += NL16) {
            const __mmask16 in = (__mmask16)(npix + 2 - p >= NL16 ? 0xffffu : (1u << (npix + 2 - p)) - 1);
            __m512i x = _mm512_maskz_loadu_epi32(in, st + p);
            x = _mm512_add_epi32(x, _mm512_alignr_epi32(x, zero, 15));
            x = _mm512_add_epi32(x, _mm512_alignr_epi32(x, zero, 14));
            x = _mm512_add_epi32(x, _mm512_alignr_epi32(x, zero, 12));
            x = _mm512_add_epi32(x, _mm512_alignr_epi32(x, zero, 8));
            x = _mm512_add_epi32(x, carry);
            _mm512_mask_storeu_epi32(st + p, in, x);
            carry = _mm512_permutexvar_epi32(last, x);
        }
    }
#else
    for (int p = 2; p < npix + 2; p++) st[p] += st[p - 1];
#endif
    for (size_t i = 0; i < ws->nent; i++) {
        uint32_t at = st[ws->ent[i].pix + 1]++;
        ws->sorted[at] = ws->ent[i];
    }
#if RASTER16
    /* the buckets of two or more, found 16 pixels at a time */
    for (int p0 = 0; p0 < npix; p0 += NL16) {
        const __mmask16 in = (__mmask16)(npix - p0 >= NL16 ? 0xffffu : (1u << (npix - p0)) - 1);
        const __m512i a = _mm512_maskz_loadu_epi32(in, st + p0), b = _mm512_maskz_loadu_epi32(in, st + p0 + 1);
        for (unsigned m = _mm512_mask_cmpgt_epu32_mask(in, _mm512_sub_epi32(b, a), _mm512_set1_epi32(1)); m;
             m &= m - 1)
            bucket_sort(ws->sorted + st[p0 + __builtin_ctz(m)], ws->sorted + st[p0 + __builtin_ctz(m) + 1]);
    }
#else
    for (int p = 0; p < npix; p++)
        if (st[p + 1] - st[p] >= 2) bucket_sort(ws->sorted + st[p], ws->sorted + st[p + 1]);
#endif
    return 0;
}
