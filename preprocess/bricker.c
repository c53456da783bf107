/* bricker.c - slices in, bricks out, coarser levels on the way; see bricker.h. */
#include "bricker.h"
#include "crc32c.h"

#include <stdlib.h>
#include <string.h>

struct level_state {
    int64_t dims[3];
    int64_t next_z;          /* slices received so far */
    void *pending;           /* even slice awaiting its odd partner */
    int have_pending;
    void *down;              /* coarser slice being produced */
    uint32_t *crc;           /* per brick of the level */
    uint16_t *vmin, *vmax;
    uint8_t *cmin, *cmax;    /* rgba8: 4 per brick */
    uint32_t *lmin, *lmax;   /* rgba8: luminance x 10000 per brick */
    unsigned char **buf;     /* row mode: per brick, its payload so far */
    int64_t count;           /* bricks in the level (buf's length) */
};

struct bricker {
    struct store_writer *w;
    const struct oct_layout *lay;
    int vsize;
    int row_mode;
    int nodata;              /* stored 0 is no data: averages skip it */
    void *plane;             /* one brick z-plane */
    uint8_t *scratch;        /* rgba8: three one-channel planes for
                                downsample_rgba8 */
    struct level_state lv[OCT_MAX_LEVELS];
};

static size_t slice_bytes(const struct oct_level *lv, int vsize)
{
    return (size_t)lv->dims[0] * (size_t)lv->dims[1] * (size_t)vsize;
}

size_t bricker_memory(const struct store_writer *w, enum bw_type type)
{
    const struct oct_layout *lay = store_writer_layout(w);
    int vsize = (int)bw_type_size(type);
    /* a brick plane, and the writer's queue (store.c: 16 MiB) */
    size_t n = (size_t)lay->brick * (size_t)lay->brick * (size_t)vsize + (16u << 20);
    for (int l = 0; l < lay->nlevels; l++) {
        n += 2 * slice_bytes(&lay->level[l], vsize);
        n += (size_t)lay->level[l].count * (type == BW_RGBA8 ? 24 : 8);
    }
    if (type == BW_RGBA8) /* downsample_rgba8's one-channel planes */
        n += 3 * slice_bytes(&lay->level[lay->nlevels - 1], 1);
    return n;
}

size_t bricker_row_memory(const struct store_writer *w, enum bw_type type)
{
    const struct oct_layout *lay = store_writer_layout(w);
    size_t n = 0;
    for (int l = 0; l < lay->nlevels; l++) {
        /* one row of bricks is B slices deep and, with the shared voxels,
         * (B/(B-1))^2 slices wide; plus the first plane of the next row and
         * one brick in flight to the writer */
        double B = lay->brick, deep = B < (double)lay->level[l].dims[2] ? B : (double)lay->level[l].dims[2];
        double wide = B / (B - 1) * B / (B - 1);
        n += (size_t)((double)slice_bytes(&lay->level[l], (int)bw_type_size(type)) * (deep * wide + 1));
        if (l == lay->nlevels - 1)
            n += (size_t)(B * B * B) * bw_type_size(type);
    }
    return n;
}

void bricker_destroy(struct bricker *b)
{
    if (!b)
        return;
    for (int l = 0; l < OCT_MAX_LEVELS; l++) {
        /* the writer (and its layout) may be gone already */
        if (b->lv[l].buf)
            for (int64_t i = 0; i < b->lv[l].count; i++)
                free(b->lv[l].buf[i]);
        free(b->lv[l].buf);
        free(b->lv[l].pending);
        free(b->lv[l].down);
        free(b->lv[l].crc);
        free(b->lv[l].vmin);
        free(b->lv[l].vmax);
        free(b->lv[l].cmin);
        free(b->lv[l].cmax);
        free(b->lv[l].lmin);
        free(b->lv[l].lmax);
    }
    free(b->plane);
    free(b->scratch);
    free(b);
}

struct bricker *bricker_create(struct store_writer *w, enum bw_type type, int row_mode)
{
    struct bricker *b = calloc(1, sizeof *b);
    if (!b)
        goto nomem;
    b->w = w;
    b->lay = store_writer_layout(w);
    b->vsize = (int)bw_type_size(type);
    b->row_mode = row_mode;
    b->nodata = type == BW_U16 && store_writer_meta(w)->nodata;
    b->plane = malloc((size_t)b->lay->brick * (size_t)b->lay->brick * (size_t)b->vsize);
    if (!b->plane)
        goto nomem;
    if (type == BW_RGBA8) {
        const struct oct_level *fin = &b->lay->level[b->lay->nlevels - 1];
        if (!(b->scratch = malloc((size_t)fin->dims[0] * (size_t)fin->dims[1] * 3)))
            goto nomem;
    }
    for (int l = 0; l < b->lay->nlevels; l++) {
        const struct oct_level *ol = &b->lay->level[l];
        struct level_state *s = &b->lv[l];
        memcpy(s->dims, ol->dims, sizeof s->dims);
        s->count = ol->count;
        size_t sb = slice_bytes(ol, b->vsize);
        s->pending = malloc(sb);
        s->crc = calloc((size_t)ol->count, sizeof *s->crc);
        s->vmin = malloc((size_t)ol->count * sizeof *s->vmin);
        s->vmax = calloc((size_t)ol->count, sizeof *s->vmax);
        if (l > 0)
            s->down = malloc(slice_bytes(&b->lay->level[l - 1], b->vsize));
        if (row_mode)
            s->buf = calloc((size_t)ol->count, sizeof *s->buf);
        if (type == BW_RGBA8) {
            s->cmin = malloc((size_t)ol->count * 4);
            s->cmax = calloc((size_t)ol->count, 4);
            s->lmin = malloc((size_t)ol->count * sizeof *s->lmin);
            s->lmax = calloc((size_t)ol->count, sizeof *s->lmax);
            if (!s->cmin || !s->cmax || !s->lmin || !s->lmax)
                goto nomem;
            memset(s->cmin, 0xff, (size_t)ol->count * 4);
            for (int64_t i = 0; i < ol->count; i++)
                s->lmin[i] = UINT32_MAX;
        }
        if (!s->pending || !s->crc || !s->vmin || !s->vmax || (l > 0 && !s->down) ||
            (row_mode && !s->buf))
            goto nomem;
        for (int64_t i = 0; i < ol->count; i++)
            s->vmin[i] = UINT16_MAX;
    }
    return b;
nomem:
    bricker_destroy(b);
    bw_error(BW_ENOMEM, "brickwall-prep: no memory for slice buffers");
    return NULL;
}

/* Averages 2x2(x2) voxels of fine slices a (and bb, or NULL) into the coarse
 * slice out of level l-1.  Axes that the coarser level does not halve take
 * one voxel; at an odd far edge the one remaining voxel is taken.  Rounds to
 * nearest.  Written per row with the edge columns apart, so the interior
 * loop has no branches and vectorises. */
#define DOWNSAMPLE(T)                                                              \
    static void downsample_##T(const T *a, const T *bb, T *out, int64_t fx,        \
                               int64_t fy, int64_t cx, int64_t cy, int sx, int sy) \
    {                                                                              \
        const T *src[2] = {a, bb};                                                 \
        int ns = bb ? 2 : 1;                                                       \
        for (int64_t j = 0; j < cy; j++) {                                         \
            int64_t y0 = sy ? 2 * j : j, y1 = sy && 2 * j + 1 < fy ? 2 * j + 1 : -1; \
            const T *r[4];                                                         \
            int nr = 0;                                                            \
            for (int s = 0; s < ns; s++) {                                         \
                r[nr++] = src[s] + y0 * fx;                                        \
                if (y1 >= 0)                                                       \
                    r[nr++] = src[s] + y1 * fx;                                    \
            }                                                                      \
            T *o = out + j * cx;                                                   \
            int64_t full = sx ? fx / 2 : cx;    /* coarse voxels with 2 (or 1) */  \
            /* cnt = nr * (1|2) is 1, 2, 4 or 8: a shift, not a division */       \
            uint32_t cnt = (uint32_t)nr * (sx ? 2u : 1u), half = cnt / 2;          \
            int sh = __builtin_ctz(cnt), shn = __builtin_ctz((uint32_t)nr);        \
            if (sx) {                                                              \
                for (int64_t i = 0; i < full; i++) {                               \
                    uint32_t sum = 0;                                              \
                    for (int k = 0; k < nr; k++)                                   \
                        sum += (uint32_t)r[k][2 * i] + r[k][2 * i + 1];            \
                    o[i] = (T)((sum + half) >> sh);                                \
                }                                                                  \
                if (full < cx) {              /* odd width: the last alone */      \
                    uint32_t sum = 0;                                              \
                    for (int k = 0; k < nr; k++)                                   \
                        sum += r[k][2 * full];                                     \
                    o[full] = (T)((sum + (uint32_t)nr / 2) >> shn);                \
                }                                                                  \
            } else {                                                               \
                for (int64_t i = 0; i < cx; i++) {                                 \
                    uint32_t sum = 0;                                              \
                    for (int k = 0; k < nr; k++)                                   \
                        sum += r[k][i];                                            \
                    o[i] = (T)((sum + half) >> sh);                                \
                }                                                                  \
            }                                                                      \
        }                                                                          \
    }
DOWNSAMPLE(uint8_t)
DOWNSAMPLE(uint16_t)

/* rgba8: each channel averaged alone, with the same rounding and edge rules
 * as downsample_uint8_t (one channel at a time through a gathered plane). */
static void downsample_rgba8(const uint8_t *a, const uint8_t *bb, uint8_t *out,
                             uint8_t *scratch, int64_t fx, int64_t fy, int64_t cx,
                             int64_t cy, int sx, int sy)
{
    size_t fn = (size_t)fx * (size_t)fy, cn = (size_t)cx * (size_t)cy;
    uint8_t *pa = scratch, *pb = scratch + fn, *po = scratch + 2 * fn;
    for (int c = 0; c < 4; c++) {
        for (size_t i = 0; i < fn; i++) {
            pa[i] = a[4 * i + (size_t)c];
            if (bb)
                pb[i] = bb[4 * i + (size_t)c];
        }
        downsample_uint8_t(pa, bb ? pb : NULL, po, fx, fy, cx, cy, sx, sy);
        for (size_t i = 0; i < cn; i++)
            out[4 * i + (size_t)c] = po[i];
    }
}

/* With no data (stored 0): each coarse voxel is the rounded mean of the
 * valid (non-zero) voxels under it, 0 when there are none; same geometry as
 * downsample_uint16_t.  The mean of values >= 1 is >= 1, so valid stays
 * valid. */
static void downsample_valid16(const uint16_t *a, const uint16_t *bb, uint16_t *out,
                               int64_t fx, int64_t fy, int64_t cx, int64_t cy, int sx,
                               int sy)
{
    const uint16_t *src[2] = {a, bb};
    int ns = bb ? 2 : 1;
    for (int64_t j = 0; j < cy; j++) {
        int64_t yy[2] = {sy ? 2 * j : j, sy && 2 * j + 1 < fy ? 2 * j + 1 : -1};
        for (int64_t i = 0; i < cx; i++) {
            int64_t xx[2] = {sx ? 2 * i : i, sx && 2 * i + 1 < fx ? 2 * i + 1 : -1};
            uint32_t sum = 0, cnt = 0;
            for (int s = 0; s < ns; s++)
                for (int q = 0; q < 2; q++)
                    for (int r = 0; r < 2 && yy[q] >= 0; r++) {
                        uint16_t v;
                        if (xx[r] < 0)
                            continue;
                        v = src[s][yy[q] * fx + xx[r]];
                        sum += v;
                        cnt += v != 0;
                    }
            out[j * cx + i] = cnt ? (uint16_t)((sum + cnt / 2) / cnt) : 0;
        }
    }
}

static void downsample(const struct bricker *b, int l, const void *a, const void *bb,
                       void *out)
{
    const struct oct_level *fine = &b->lay->level[l], *coarse = &b->lay->level[l - 1];
    int sx = coarse->shift[0] > fine->shift[0], sy = coarse->shift[1] > fine->shift[1];
    if (b->vsize == 4)
        downsample_rgba8(a, bb, out, b->scratch, fine->dims[0], fine->dims[1],
                         coarse->dims[0], coarse->dims[1], sx, sy);
    else if (b->nodata)
        downsample_valid16(a, bb, out, fine->dims[0], fine->dims[1], coarse->dims[0],
                           coarse->dims[1], sx, sy);
    else if (b->vsize == 1)
        downsample_uint8_t(a, bb, out, fine->dims[0], fine->dims[1], coarse->dims[0],
                           coarse->dims[1], sx, sy);
    else
        downsample_uint16_t(a, bb, out, fine->dims[0], fine->dims[1], coarse->dims[0],
                            coarse->dims[1], sx, sy);
}

/* Copies row n voxels into dst and widens [*lo, *hi] to their range. */
static void copy_range(void *dst, const void *src, int64_t n, int vsize, uint16_t *lo,
                       uint16_t *hi)
{
    uint16_t mn = *lo, mx = *hi;
    if (vsize == 1) {
        const uint8_t *p = src;
        uint8_t a = mn > 255 ? 255 : (uint8_t)mn, c = (uint8_t)mx;
        for (int64_t x = 0; x < n; x++) {
            a = p[x] < a ? p[x] : a;
            c = p[x] > c ? p[x] : c;
        }
        mn = a;
        mx = c;
    } else {
        const uint16_t *p = src;
        for (int64_t x = 0; x < n; x++) {
            mn = p[x] < mn ? p[x] : mn;
            mx = p[x] > mx ? p[x] : mx;
        }
    }
    memcpy(dst, src, (size_t)n * (size_t)vsize);
    *lo = (uint16_t)mn;
    *hi = (uint16_t)mx;
}

/* rgba8: copies n voxels into dst and widens the channel ranges and the
 * luminance range (x 10000, exact). */
static void copy_range_rgba(void *dst, const void *src, int64_t n, uint8_t cmin[4],
                            uint8_t cmax[4], uint32_t *lmin, uint32_t *lmax)
{
    const uint8_t *p = src;
    uint32_t lo = *lmin, hi = *lmax;
    for (int64_t x = 0; x < n; x++, p += 4) {
        for (int c = 0; c < 4; c++) {
            cmin[c] = p[c] < cmin[c] ? p[c] : cmin[c];
            cmax[c] = p[c] > cmax[c] ? p[c] : cmax[c];
        }
        uint32_t y = store_luminance_e4(p);
        lo = y < lo ? y : lo;
        hi = y > hi ? y : hi;
    }
    memcpy(dst, src, (size_t)n * 4);
    *lmin = lo;
    *lmax = hi;
}

static int level_slice(struct bricker *b, int l, const void *slice);

/* Cuts slice z of level l into the planes of the bricks that contain it. */
static int write_planes(struct bricker *b, int l, int64_t z, const void *slice)
{
    const struct oct_level *ol = &b->lay->level[l];
    struct level_state *s = &b->lv[l];
    int B = b->lay->brick;
    int64_t bz_hi = z / (B - 1), bz_lo = z > 0 ? (z - 1) / (B - 1) : 0;
    if (bz_hi >= ol->nbricks[2])
        bz_hi = ol->nbricks[2] - 1;
    for (int64_t bz = bz_lo; bz <= bz_hi; bz++)
        for (int64_t by = 0; by < ol->nbricks[1]; by++)
            for (int64_t bx = 0; bx < ol->nbricks[0]; bx++) {
                int64_t g[3] = {bx, by, bz}, v0[3], n[3];
                oct_brick_voxels(b->lay, l, g, v0, n);
                if (z < v0[2] || z >= v0[2] + n[2])
                    continue;
                int64_t id = oct_brick_id(b->lay, l, g), k = id - ol->first;
                size_t row = (size_t)n[0] * (size_t)b->vsize, pn = row * (size_t)n[1];
                int last = z == v0[2] + n[2] - 1;
                unsigned char *dst = b->plane;
                if (b->row_mode) {
                    if (!s->buf[k] && !(s->buf[k] = malloc(pn * (size_t)n[2])))
                        return bw_error(BW_ENOMEM, "brickwall-prep: no memory for brick %lld",
                                        (long long)id);
                    dst = s->buf[k] + (size_t)(z - v0[2]) * pn;
                }
                uint16_t lo = s->vmin[k], hi = s->vmax[k];
                for (int64_t y = 0; y < n[1]; y++) {
                    const unsigned char *src = (const unsigned char *)slice +
                        ((size_t)(v0[1] + y) * (size_t)ol->dims[0] + (size_t)v0[0]) * (size_t)b->vsize;
                    if (b->vsize == 4)
                        copy_range_rgba(dst + (size_t)y * row, src, n[0], s->cmin + 4 * k,
                                        s->cmax + 4 * k, &s->lmin[k], &s->lmax[k]);
                    else
                        copy_range(dst + (size_t)y * row, src, n[0], b->vsize, &lo, &hi);
                }
                if (b->vsize == 4) {
                    /* the luminance's [floor, ceil], in 0..255 */
                    lo = (uint16_t)(s->lmin[k] / 10000);
                    hi = (uint16_t)((s->lmax[k] + 9999) / 10000);
                }
                s->vmin[k] = lo;
                s->vmax[k] = hi;
                int rc;
                if (b->row_mode) {
                    if (!last)
                        continue;
                    size_t total = pn * (size_t)n[2];
                    s->crc[k] = crc32c(0, s->buf[k], total);
                    rc = store_writer_put_owned(b->w, id, 0, s->buf[k], total);
                    s->buf[k] = NULL;
                } else {
                    s->crc[k] = crc32c(s->crc[k], dst, pn);
                    rc = store_writer_put(b->w, id, (uint64_t)(z - v0[2]) * pn, dst, pn);
                }
                if (rc < 0)
                    return rc;
                if (last && b->vsize == 4)
                    store_writer_brick_channels(b->w, id, s->cmin + 4 * k, s->cmax + 4 * k);
                if (last)
                    store_writer_brick_done(b->w, id, s->vmin[k], s->vmax[k], s->crc[k]);
            }
    return 0;
}

static int level_slice(struct bricker *b, int l, const void *slice)
{
    struct level_state *s = &b->lv[l];
    int64_t z = s->next_z++;
    int rc = write_planes(b, l, z, slice);
    if (rc < 0 || l == 0)
        return rc;
    const struct oct_level *fine = &b->lay->level[l], *coarse = &b->lay->level[l - 1];
    size_t sb = slice_bytes(fine, b->vsize);
    if (coarse->shift[2] == fine->shift[2]) {        /* z not halved */
        downsample(b, l, slice, NULL, s->down);
        return level_slice(b, l - 1, s->down);
    }
    if (!s->have_pending) {
        if (z == fine->dims[2] - 1) {                /* odd count: last alone */
            downsample(b, l, slice, NULL, s->down);
            return level_slice(b, l - 1, s->down);
        }
        memcpy(s->pending, slice, sb);
        s->have_pending = 1;
        return 0;
    }
    s->have_pending = 0;
    downsample(b, l, s->pending, slice, s->down);
    return level_slice(b, l - 1, s->down);
}

int bricker_slice(struct bricker *b, const void *slice)
{
    int l = b->lay->nlevels - 1;
    if (b->lv[l].next_z >= b->lay->dims[2])
        return bw_error(BW_ERANGE, "brickwall-prep: more than %lld slices",
                        (long long)b->lay->dims[2]);
    int rc = level_slice(b, l, slice);
    /* After each row of bricks, start writing it back, so the final fsync
     * does not wait for the whole store. */
    if (rc == 0 && b->lv[l].next_z % (b->lay->brick - 1) == 0)
        store_writer_writeback(b->w);
    return rc;
}

int bricker_finish(struct bricker *b)
{
    for (int l = 0; l < b->lay->nlevels; l++)
        if (b->lv[l].next_z != b->lay->level[l].dims[2])
            return bw_error(BW_EFORMAT, "brickwall-prep: level %d got %lld of %lld slices",
                            l, (long long)b->lv[l].next_z, (long long)b->lay->level[l].dims[2]);
    return 0;
}
