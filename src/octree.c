/* octree.c - brick octree geometry; see octree.h for the conventions. */
#include "octree.h"
#include "bw.h"

#include <math.h>

static int64_t bricks_along(int64_t n, int b)
{
    return n <= b ? 1 : (n - 1 + (b - 2)) / (b - 1);
}

int oct_layout_init(struct oct_layout *o, const int64_t dims[3],
                    const double spacing[3], int brick)
{
    return oct_layout_init_policy(o, dims, spacing, brick, OCT_HALVE_NARROW);
}

int oct_layout_init_policy(struct oct_layout *o, const int64_t dims[3],
                           const double spacing[3], int brick, enum oct_policy policy)
{
    static const char axis[] = "xyz";
    if (brick < 2 || brick > 4096)
        return bw_error(BW_EARG, "brick size %d: must be in 2..4096", brick);
    for (int a = 0; a < 3; a++) {
        if (dims[a] < 1 || dims[a] > ((int64_t)1 << 31))
            return bw_error(BW_EARG, "dims: %c size %lld must be in 1..2^31",
                            axis[a], (long long)dims[a]);
        if (!(spacing[a] > 0) || !isfinite(spacing[a]))
            return bw_error(BW_EARG, "spacing: %c value %g must be finite and > 0",
                            axis[a], spacing[a]);
        o->dims[a] = dims[a];
        o->spacing[a] = spacing[a];
    }
    o->brick = brick;
    o->policy = policy;

    /* Build from the finest level up, then reverse into root-first order. */
    struct oct_level tmp[OCT_MAX_LEVELS];
    int n = 0;
    int64_t d[3] = {dims[0], dims[1], dims[2]};
    int sh[3] = {0, 0, 0};
    for (;;) {
        if (n == OCT_MAX_LEVELS)
            return bw_error(BW_ERANGE, "dims %lldx%lldx%lld need more than %d levels",
                            (long long)dims[0], (long long)dims[1],
                            (long long)dims[2], OCT_MAX_LEVELS);
        for (int a = 0; a < 3; a++) {
            tmp[n].dims[a] = d[a];
            tmp[n].shift[a] = sh[a];
            tmp[n].nbricks[a] = bricks_along(d[a], brick);
        }
        n++;
        if (d[0] <= brick && d[1] <= brick && d[2] <= brick)
            break;
        /* The narrowest voxel among the axes still longer than one brick
         * (octree.h); OCT_HALVE_ALL halves every axis longer than 1. */
        double wref = INFINITY;
        for (int a = 0; a < 3; a++)
            if (d[a] > brick)
                wref = fmin(wref, ldexp(spacing[a], sh[a]));
        for (int a = 0; a < 3; a++)
            if (d[a] > 1 && (policy == OCT_HALVE_ALL || ldexp(spacing[a], sh[a]) < 2.0 * wref)) {
                d[a] = (d[a] + 1) / 2;
                sh[a]++;
            }
    }
    o->nlevels = n;
    int64_t first = 0;
    for (int l = 0; l < n; l++) {
        o->level[l] = tmp[n - 1 - l];
        struct oct_level *lv = &o->level[l];
        lv->first = first;
        /* Each factor is <= 2^31: test before multiplying. */
        if (lv->nbricks[0] * lv->nbricks[1] > OCT_MAX_BRICKS / lv->nbricks[2] ||
            lv->nbricks[0] * lv->nbricks[1] * lv->nbricks[2] > OCT_MAX_BRICKS - first)
            return bw_error(BW_ERANGE, "dims %lldx%lldx%lld in bricks of %d need "
                            "more than 2^40 bricks", (long long)dims[0],
                            (long long)dims[1], (long long)dims[2], brick);
        lv->count = lv->nbricks[0] * lv->nbricks[1] * lv->nbricks[2];
        first += lv->count;
    }
    o->nbricks = first;
    return 0;
}

int64_t oct_brick_id(const struct oct_layout *o, int level, const int64_t g[3])
{
    if (level < 0 || level >= o->nlevels)
        return -1;
    const struct oct_level *lv = &o->level[level];
    for (int a = 0; a < 3; a++)
        if (g[a] < 0 || g[a] >= lv->nbricks[a])
            return -1;
    return lv->first + (g[2] * lv->nbricks[1] + g[1]) * lv->nbricks[0] + g[0];
}

void oct_brick_coords(const struct oct_layout *o, int64_t id, int *level,
                      int64_t g[3])
{
    int l = 0;
    while (l + 1 < o->nlevels && id >= o->level[l + 1].first)
        l++;
    const struct oct_level *lv = &o->level[l];
    int64_t r = id - lv->first;
    g[0] = r % lv->nbricks[0];
    r /= lv->nbricks[0];
    g[1] = r % lv->nbricks[1];
    g[2] = r / lv->nbricks[1];
    *level = l;
}

void oct_brick_voxels(const struct oct_layout *o, int level, const int64_t g[3],
                      int64_t v0[3], int64_t n[3])
{
    const struct oct_level *lv = &o->level[level];
    for (int a = 0; a < 3; a++) {
        v0[a] = g[a] * (o->brick - 1);
        int64_t end = v0[a] + o->brick;
        if (end > lv->dims[a])
            end = lv->dims[a];
        n[a] = end - v0[a];
    }
}

uint64_t oct_brick_bytes(const struct oct_layout *o, int64_t id, int vsize)
{
    int l;
    int64_t g[3], v0[3], n[3];
    oct_brick_coords(o, id, &l, g);
    oct_brick_voxels(o, l, g, v0, n);
    return (uint64_t)n[0] * (uint64_t)n[1] * (uint64_t)n[2] * (uint64_t)vsize;
}

void oct_level_voxel_size(const struct oct_layout *o, int level, double w[3])
{
    for (int a = 0; a < 3; a++)
        w[a] = ldexp(o->spacing[a], o->level[level].shift[a]);
}

void oct_volume_box(const struct oct_layout *o, double lo[3], double hi[3])
{
    for (int a = 0; a < 3; a++) {
        lo[a] = 0.0;
        hi[a] = (double)o->dims[a] * o->spacing[a];
    }
}

static void clip_to_volume(const struct oct_layout *o, double lo[3], double hi[3])
{
    for (int a = 0; a < 3; a++) {
        double top = (double)o->dims[a] * o->spacing[a];
        if (hi[a] > top)
            hi[a] = top;
        if (lo[a] > top)
            lo[a] = top;
    }
}

void oct_owner_box(const struct oct_layout *o, int64_t id, double lo[3],
                   double hi[3])
{
    int l;
    int64_t g[3];
    double w[3];
    oct_brick_coords(o, id, &l, g);
    oct_level_voxel_size(o, l, w);
    const struct oct_level *lv = &o->level[l];
    for (int a = 0; a < 3; a++) {
        double ulo = g[a] == 0 ? 0.0 : (double)(g[a] * (o->brick - 1)) + 0.5;
        double uhi = g[a] == lv->nbricks[a] - 1
                         ? (double)lv->dims[a]
                         : (double)((g[a] + 1) * (o->brick - 1)) + 0.5;
        lo[a] = ulo * w[a];
        hi[a] = uhi * w[a];
    }
    clip_to_volume(o, lo, hi);
}

void oct_data_box(const struct oct_layout *o, int64_t id, double lo[3],
                  double hi[3])
{
    int l;
    int64_t g[3], v0[3], n[3];
    double w[3];
    oct_brick_coords(o, id, &l, g);
    oct_brick_voxels(o, l, g, v0, n);
    oct_level_voxel_size(o, l, w);
    for (int a = 0; a < 3; a++) {
        lo[a] = (double)v0[a] * w[a];
        hi[a] = (double)(v0[a] + n[a]) * w[a];
    }
    clip_to_volume(o, lo, hi);
}

int oct_children(const struct oct_layout *o, int64_t id, int64_t out[OCT_MAX_CHILDREN])
{
    int l;
    int64_t g[3];
    oct_brick_coords(o, id, &l, g);
    if (l + 1 >= o->nlevels)
        return 0;
    const struct oct_level *lv = &o->level[l], *fine = &o->level[l + 1];
    int64_t lo[3], hi[3];
    for (int a = 0; a < 3; a++) {
        int halved = fine->shift[a] < lv->shift[a];
        lo[a] = halved ? 2 * g[a] : g[a];
        hi[a] = halved ? 2 * g[a] + 1 : g[a];
        if (g[a] == lv->nbricks[a] - 1)
            hi[a] = fine->nbricks[a] - 1;
        if (hi[a] > fine->nbricks[a] - 1)
            hi[a] = fine->nbricks[a] - 1;
    }
    int cnt = 0;
    int64_t c[3];
    for (c[2] = lo[2]; c[2] <= hi[2]; c[2]++)
        for (c[1] = lo[1]; c[1] <= hi[1]; c[1]++)
            for (c[0] = lo[0]; c[0] <= hi[0]; c[0]++)
                out[cnt++] = oct_brick_id(o, l + 1, c);
    return cnt;
}

int64_t oct_parent(const struct oct_layout *o, int64_t id)
{
    int l;
    int64_t g[3];
    oct_brick_coords(o, id, &l, g);
    if (l == 0)
        return -1;
    const struct oct_level *lv = &o->level[l - 1], *fine = &o->level[l];
    for (int a = 0; a < 3; a++) {
        if (fine->shift[a] < lv->shift[a])
            g[a] /= 2;
        if (g[a] > lv->nbricks[a] - 1)
            g[a] = lv->nbricks[a] - 1;
    }
    return oct_brick_id(o, l - 1, g);
}

static uint64_t spread3(uint32_t v)
{
    uint64_t x = v & 0x1fffff;
    x = (x | x << 32) & 0x1f00000000ffffULL;
    x = (x | x << 16) & 0x1f0000ff0000ffULL;
    x = (x | x << 8) & 0x100f00f00f00f00fULL;
    x = (x | x << 4) & 0x10c30c30c30c30c3ULL;
    x = (x | x << 2) & 0x1249249249249249ULL;
    return x;
}

uint64_t oct_morton3(uint32_t x, uint32_t y, uint32_t z)
{
    return spread3(x) | spread3(y) << 1 | spread3(z) << 2;
}
