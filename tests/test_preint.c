/*
 * test_preint.c - pre-integrated classification and jittered sampling in
 * the kernel (kernels/render.cl, kernels/shared.h): each kernel form (the
 * packet kernel, the one-pixel buffer kernel, image bricks) against a host
 * implementation of the same per-pixel algorithm, over bricks drawn at two
 * lattice strides so that the per-pixel state carries lengths and values
 * across brick faces; the jitter hash; the checks bwcl_draw makes of the
 * new parameters.  The renderer-level properties (a thin feature caught,
 * convergence, decomposition invariance, wood grain) are in test_render.c.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bw.h"
#include "cl.h"
#include "cl_internal.h"
#include "octree.h"
#include "shared.h"
#include "tf.h"

/* ------------------------------------------------------------------ */
/* A volume cut into bricks, a camera, tables                          */

enum { NX = 23, NY = 19, NZ = 15, BRICK = 7, TW = 40, TH = 32 };
static const double SPACING[3] = {1.0, 1.25, 0.8};

struct hbrick {
    int64_t id, g[3];
    int32_t dims[3];
    double lo[3], hi[3], origin[3];
    uint16_t *vox;
};

struct scene {
    struct oct_layout lay;
    int n;
    struct hbrick *b;        /* front to back for the camera below */
    double eye[3], dir[3], right[3], up[3], tanx, tany;
    struct tf_table t1;      /* the 1D table */
    struct tf_preint t2;     /* its pre-integration table */
};

/* Smooth, with a plateau and a one-voxel spike: the value crosses the TF's
 * thin opacity spike often and steeply. */
static double field(int64_t x, int64_t y, int64_t z)
{
    if (x >= 15 && x <= 17 && y >= 3 && y <= 6 && z >= 5 && z <= 8)
        return 60000.0;
    if (x == 4 && y == 11 && z == 6)
        return 65535.0;
    double f = 32768.0 + 21000.0 * sin(0.45 * x + 0.3) * cos(0.31 * y) +
               9000.0 * cos(0.52 * z + 0.17 * x);
    return f < 0 ? 0 : f > 65535 ? 65535 : f;
}

static void sub3(const double a[3], const double b[3], double c[3])
{
    for (int k = 0; k < 3; k++)
        c[k] = a[k] - b[k];
}

static void unit3(double v[3])
{
    double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int k = 0; k < 3; k++)
        v[k] /= l;
}

static void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

static struct scene *scene_for_sort;

static int64_t brick_rank(const struct hbrick *b)
{
    /* Manhattan distance of the grid index from the eye's (clamped): a
     * visibility order for a grid of boxes */
    const struct scene *s = scene_for_sort;
    int64_t d = 0;
    for (int a = 0; a < 3; a++) {
        int64_t nb = s->lay.level[s->lay.nlevels - 1].nbricks[a];
        int64_t g = (int64_t)floor((s->eye[a] / SPACING[a] - 0.5) / (BRICK - 1));
        g = g < 0 ? 0 : g >= nb ? nb - 1 : g;
        d += llabs(b->g[a] - g);
    }
    return d;
}

static int cmp_bricks(const void *x, const void *y)
{
    const struct hbrick *a = x, *b = y;
    int64_t da = brick_rank(a), db = brick_rank(b);
    if (da != db)
        return da < db ? -1 : 1;
    return a->id < b->id ? -1 : a->id > b->id;
}

/* A TF table of 64 entries over 8000..60000: a low ramp, a thin spike at
 * entry 40 (one entry wide, a few hundred values: thinner than the change
 * between two samples), colours that vary. */
static void make_tables(struct scene *s)
{
    struct tf_table *t = &s->t1;
    t->n = 64;
    t->lo = 8000.0f;
    t->scale = 63.0f / 52000.0f;
    t->rgbl = malloc(4 * 64 * sizeof *t->rgbl);
    assert_non_null(t->rgbl);
    for (int i = 0; i < 64; i++) {
        double u = i / 63.0;
        double a = 0.004 + 0.05 * u * u + (i == 40 ? 0.85 : 0.0);
        t->rgbl[4 * i + 0] = (float)u;
        t->rgbl[4 * i + 1] = (float)(i == 40 ? 1.0 : 0.2 + 0.3 * u);
        t->rgbl[4 * i + 2] = (float)(0.5 + 0.5 * sin(0.7 * i));
        t->rgbl[4 * i + 3] = (float)log1p(-a);
    }
    /* over the data's whole range, wider than the TF's (the hull rule of
     * render.c) */
    assert_int_equal(tf_preint_build(t, 0.0, 65535.0, 96, &s->t2), 0);
}

static struct scene *scene_make(void)
{
    struct scene *s = calloc(1, sizeof *s);
    assert_non_null(s);
    const int64_t dims[3] = {NX, NY, NZ};
    assert_int_equal(oct_layout_init(&s->lay, dims, SPACING, BRICK), 0);
    int lev = s->lay.nlevels - 1;
    const struct oct_level *lv = &s->lay.level[lev];
    s->n = (int)lv->count;
    s->b = calloc((size_t)s->n, sizeof *s->b);
    assert_non_null(s->b);
    for (int i = 0; i < s->n; i++) {
        struct hbrick *b = &s->b[i];
        int l;
        int64_t v0[3], n[3];
        b->id = lv->first + i;
        oct_brick_coords(&s->lay, b->id, &l, b->g);
        oct_brick_voxels(&s->lay, lev, b->g, v0, n);
        oct_owner_box(&s->lay, b->id, b->lo, b->hi);
        for (int a = 0; a < 3; a++) {
            b->dims[a] = (int32_t)n[a];
            b->origin[a] = ((double)v0[a] + 0.5) * SPACING[a];
        }
        b->vox = malloc((size_t)(n[0] * n[1] * n[2]) * sizeof *b->vox);
        assert_non_null(b->vox);
        for (int64_t z = 0; z < n[2]; z++)
            for (int64_t y = 0; y < n[1]; y++)
                for (int64_t x = 0; x < n[0]; x++)
                    b->vox[(z * n[1] + y) * n[0] + x] =
                        (uint16_t)lround(field(v0[0] + x, v0[1] + y, v0[2] + z));
    }
    double at[3] = {0.5 * NX * SPACING[0], 0.5 * NY * SPACING[1], 0.5 * NZ * SPACING[2]};
    double vup[3] = {0.15, 0.1, 1.0};
    s->eye[0] = at[0] - 25.1;
    s->eye[1] = at[1] - 21.7;
    s->eye[2] = at[2] + 17.3;
    sub3(at, s->eye, s->dir);
    unit3(s->dir);
    cross3(s->dir, vup, s->right);
    unit3(s->right);
    cross3(s->right, s->dir, s->up);
    s->tanx = 0.4;
    s->tany = 0.4 * TH / TW;
    scene_for_sort = s;
    qsort(s->b, (size_t)s->n, sizeof *s->b, cmp_bricks);
    make_tables(s);
    return s;
}

static void scene_free(struct scene *s)
{
    for (int i = 0; i < s->n; i++)
        free(s->b[i].vox);
    free(s->b);
    free(s->t1.rgbl);
    tf_preint_free(&s->t2);
    free(s);
}

/* How a tile is drawn: classification, jitter, and whether odd bricks
 * take every second plane of the finest lattice (kstride 2). */
struct mode { int pre, jitter, mixed; };

static const float DZF = 0.45f;   /* finest lattice step */

/* The launch parameters of brick b under mode m. */
static void params_for(const struct scene *s, const struct hbrick *b, struct mode m,
                       bw_brick_params *p)
{
    memset(p, 0, sizeof *p);
    for (int a = 0; a < 3; a++) {
        p->eye[a] = (float)s->eye[a];
        p->dir[a] = (float)s->dir[a];
        p->right[a] = (float)s->right[a];
        p->up[a] = (float)s->up[a];
        p->owner_lo[a] = (float)b->lo[a];
        p->owner_hi[a] = (float)b->hi[a];
        p->origin[a] = (float)b->origin[a];
        p->inv_voxel[a] = (float)(1.0 / SPACING[a]);
        p->dims[a] = b->dims[a];
    }
    p->ndc_sx = (float)(2.0 * s->tanx / TW);
    p->ndc_ax = (float)s->tanx;
    p->ndc_sy = (float)(2.0 * s->tany / TH);
    p->ndc_ay = (float)s->tany;
    int ks = m.mixed && (b->g[0] + b->g[1] + b->g[2]) % 2 ? 2 : 1;
    p->kstride = ks;
    p->dz = DZF * (float)ks;
    p->ratio_scale = p->dz / 0.8f;   /* s0: the smallest spacing */
    p->ert = 0.995f;
    p->classify = m.pre ? BW_CLASSIFY_PRE : BW_CLASSIFY_POST;
    p->jitter = m.jitter ? DZF : 0.0f;
    p->tf_lo = m.pre ? s->t2.lo : s->t1.lo;
    p->tf_scale = m.pre ? s->t2.scale : s->t1.scale;
    p->tf_n = m.pre ? s->t2.n : s->t1.n;
    p->tile_w = p->rect_w = TW;
    p->tile_h = p->rect_h = TH;
    const double box[3] = {NX * SPACING[0], NY * SPACING[1], NZ * SPACING[2]};
    for (int a = 0; a < 3; a++)
        p->outer |= (b->lo[a] <= 0 ? 1 : 0) << (2 * a) | (b->hi[a] >= box[a] ? 2 : 0) << (2 * a);
    /* the brick-local frame (shared.h) of the float ray the host reference
     * evaluates */
    struct bwcl_camera fc;
    for (int a = 0; a < 3; a++) {
        fc.eye[a] = p->eye[a];
        fc.dir[a] = p->dir[a];
        fc.right[a] = p->right[a];
        fc.up[a] = p->up[a];
    }
    fc.ndc_sx = p->ndc_sx;
    fc.ndc_ax = p->ndc_ax;
    fc.ndc_sy = p->ndc_sy;
    fc.ndc_ay = p->ndc_ay;
    bwcl_set_frame(p, &fc, b->origin, SPACING, p->dz);
}

/* ------------------------------------------------------------------ */
/* The host implementation of the per-pixel algorithm, in float        */

static float lerpf(float a, float b, float t) { return a + (b - a) * t; }

static float host_value(const struct hbrick *b, const bw_brick_params *p, const float d[3],
                        float t)
{
    int i0[3], i1[3];
    float f[3];
    for (int a = 0; a < 3; a++) {
        float u = (p->eye[a] + t * d[a] - p->origin[a]) * p->inv_voxel[a];
        float hi = (float)(b->dims[a] - 1);
        u = u < 0.0f ? 0.0f : u > hi ? hi : u;
        float c = floorf(u);
        if (b->dims[a] >= 2) {
            if (c > (float)(b->dims[a] - 2))
                c = (float)(b->dims[a] - 2);
            i0[a] = (int)c;
            i1[a] = i0[a] + 1;
        } else {
            c = 0.0f;
            i0[a] = i1[a] = 0;
        }
        f[a] = u - c;
    }
#define V(x, y, z) (float)b->vox[((size_t)(z) * (size_t)b->dims[1] + (size_t)(y)) * \
                                 (size_t)b->dims[0] + (size_t)(x)]
    float c00 = lerpf(V(i0[0], i0[1], i0[2]), V(i1[0], i0[1], i0[2]), f[0]);
    float c10 = lerpf(V(i0[0], i1[1], i0[2]), V(i1[0], i1[1], i0[2]), f[0]);
    float c01 = lerpf(V(i0[0], i0[1], i1[2]), V(i1[0], i0[1], i1[2]), f[0]);
    float c11 = lerpf(V(i0[0], i1[1], i1[2]), V(i1[0], i1[1], i1[2]), f[0]);
#undef V
    return lerpf(lerpf(c00, c10, f[1]), lerpf(c01, c11, f[1]), f[2]);
}

static float host_index(const bw_brick_params *p, float v)
{
    float x = (v - p->tf_lo) * p->tf_scale, hi = (float)(p->tf_n - 1);
    return x < 0.0f ? 0.0f : x > hi ? hi : x;
}

/* Entry of the 1D table at x, or of the 2D table at (xf, x): clamped
 * indices (the device's padding repeats the last row and column). */
static void host_classify(const struct scene *s, const bw_brick_params *p, float xf,
                          float x, float ent[4])
{
    if (p->classify == BW_CLASSIFY_POST) {
        int e = (int)x, e1 = e + 1 < s->t1.n ? e + 1 : e;
        for (int c = 0; c < 4; c++)
            ent[c] = lerpf(s->t1.rgbl[4 * e + c], s->t1.rgbl[4 * e1 + c], x - (float)e);
        return;
    }
    int n = s->t2.n, ef = (int)xf, eb = (int)x;
    int ef1 = ef + 1 < n ? ef + 1 : ef, eb1 = eb + 1 < n ? eb + 1 : eb;
    const float *r = s->t2.rgbl;
    for (int c = 0; c < 4; c++) {
        float a = lerpf(r[4 * (eb * n + ef) + c], r[4 * (eb * n + ef1) + c], xf - (float)ef);
        float b = lerpf(r[4 * (eb1 * n + ef) + c], r[4 * (eb1 * n + ef1) + c], xf - (float)ef);
        ent[c] = lerpf(a, b, x - (float)eb);
    }
}

static int32_t bits_of(float f)
{
    int32_t i;
    memcpy(&i, &f, sizeof i);
    return i;
}

static float float_of(int32_t i)
{
    float f;
    memcpy(&f, &i, sizeof f);
    return f;
}

/* How often a pre ray's first segment started where an earlier brick (with
 * no sample on the ray) left its start in the state: the path must be
 * taken for the comparison to cover it. */
static int resumed_starts;
/* How often a pre ray ended in a brick with its tail segment. */
static int tails;

/* One brick into tile (float4 per pixel) and state (float4 per pixel). */
static void host_draw(const struct scene *s, const struct hbrick *b, const bw_brick_params *p,
                      float *tile, float *state)
{
    for (int j = 0; j < TH; j++)
        for (int i = 0; i < TW; i++) {
            float *acc = tile + 4 * (j * TW + i), *st = state + 4 * (j * TW + i);
            if (acc[3] >= p->ert)
                continue;
            float X = ((float)(p->tile_x0 + i) + 0.5f) * p->ndc_sx - p->ndc_ax;
            float Y = p->ndc_ay - ((float)(p->tile_y0 + j) + 0.5f) * p->ndc_sy;
            float d[3], tin = -INFINITY, tout = INFINITY;
            int miss = 0;
            for (int a = 0; a < 3; a++) {
                d[a] = p->dir[a] + X * p->right[a] + Y * p->up[a];
                if (d[a] != 0.0f) {
                    float t1 = (p->owner_lo[a] - p->eye[a]) / d[a];
                    float t2 = (p->owner_hi[a] - p->eye[a]) / d[a];
                    tin = fmaxf(tin, fminf(t1, t2));
                    tout = fminf(tout, fmaxf(t1, t2));
                } else if (!(p->eye[a] >= p->owner_lo[a] && p->eye[a] < p->owner_hi[a])) {
                    miss = 1;
                }
            }
            tin = fmaxf(tin, 0.0f);
            if (miss || !(tin < tout))
                continue;
            float jit = p->jitter > 0 ? p->jitter * bw_jitter_frac(p->tile_x0 + i,
                                                                   p->tile_y0 + j) : 0.0f;
            int k0 = (int)ceilf((tin - jit) / p->dz), k1 = (int)ceilf((tout - jit) / p->dz);
            int ks = p->kstride > 0 ? p->kstride : 1;
            int adjacent = st[0] == tin;
            int w0 = adjacent ? k0 * ks - bits_of(st[1]) : ks;
            int pre = p->classify == BW_CLASSIFY_PRE;
            float nst[4] = {adjacent ? tout : -1.0f, st[1], st[2], st[3]};
            if (k1 > k0) {
                nst[0] = tout;
                nst[1] = float_of((k1 - 1) * ks);
            }
            float ratio = p->ratio_scale * sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            float ratio0 = w0 == ks ? ratio : ratio * ((float)w0 / (float)ks);
            float vf = st[2], tnode = st[3];
            if (pre && !(adjacent && bits_of(st[1]) >= 0)) {
                /* no previous sample: the first segment runs from where
                 * the ray starts, here or where the state says */
                tnode = adjacent ? st[3] : tin;
                resumed_starts += adjacent;
                vf = adjacent ? st[2] : host_value(b, p, d, tin);
                ratio0 = ratio * fmaxf(((float)k0 * p->dz + jit - tnode) / p->dz, 0.0f);
                if (k1 <= k0) {
                    nst[0] = tout;
                    nst[1] = float_of(-1);
                    nst[2] = vf;
                    nst[3] = tnode;
                }
            }
            for (int k = k0; k < k1; k++) {
                float v = host_value(b, p, d, (float)k * p->dz + jit), ent[4];
                host_classify(s, p, host_index(p, vf), host_index(p, v), ent);
                float a = bw_corrected_alpha(ent[3], k == k0 ? ratio0 : ratio);
                float w = (1.0f - acc[3]) * a;
                for (int c = 0; c < 3; c++)
                    acc[c] += w * ent[c];
                acc[3] += w;
                vf = v;
                if (acc[3] >= p->ert)
                    break;
            }
            if (k1 > k0) {
                nst[2] = vf;
                nst[3] = tnode = (float)(k1 - 1) * p->dz + jit;
            }
            /* pre: the tail from the last node to where the ray leaves the
             * volume in this brick */
            int exits = 0;
            for (int a = 0; a < 3; a++) {
                int lo_bit = 1 << (2 * a);
                if (d[a] > 0.0f)
                    exits |= (p->outer & (lo_bit << 1)) &&
                             (p->owner_hi[a] - p->eye[a]) / d[a] == tout;
                else if (d[a] < 0.0f)
                    exits |= (p->outer & lo_bit) && (p->owner_lo[a] - p->eye[a]) / d[a] == tout;
            }
            if (pre && exits && acc[3] < p->ert) {
                float vb = host_value(b, p, d, tout), ent[4];
                host_classify(s, p, host_index(p, vf), host_index(p, vb), ent);
                float a = bw_corrected_alpha(ent[3], ratio * fmaxf((tout - tnode) / p->dz, 0.0f));
                float w = (1.0f - acc[3]) * a;
                for (int c = 0; c < 3; c++)
                    acc[c] += w * ent[c];
                acc[3] += w;
                tails++;
            }
            memcpy(st, nst, sizeof nst);
        }
}

static float *host_tile(const struct scene *s, struct mode m)
{
    float *tile = calloc((size_t)TW * TH * 4, sizeof *tile);
    float *state = malloc((size_t)TW * TH * 4 * sizeof *state);
    assert_non_null(tile);
    assert_non_null(state);
    for (int i = 0; i < TW * TH; i++) {
        state[4 * i] = -1.0f;
        state[4 * i + 1] = state[4 * i + 2] = state[4 * i + 3] = 0.0f;
    }
    for (int k = 0; k < s->n; k++) {
        bw_brick_params p;
        params_for(s, &s->b[k], m, &p);
        host_draw(s, &s->b[k], &p, tile, state);
    }
    free(state);
    return tile;
}

/* ------------------------------------------------------------------ */
/* The device                                                          */

static struct {
    int ok;
    char why[512];
    struct bwcl *packet, *pixel, *image;
} G;

/* The tile drawn by cl under mode m (every brick front to back). */
static float *device_tile(struct bwcl *cl, const struct scene *s, struct mode m)
{
    float *tile = malloc((size_t)TW * TH * 4 * sizeof *tile);
    assert_non_null(tile);
    assert_int_equal(bwcl_set_tf(cl, &s->t1), 0);
    assert_int_equal(bwcl_set_preint(cl, &s->t2), 0);
    assert_int_equal(bwcl_tile_begin(cl, TW, TH), 0);
    struct devbrick *db = calloc((size_t)s->n, sizeof *db);
    assert_non_null(db);
    for (int k = 0; k < s->n; k++) {
        bw_brick_params p;
        params_for(s, &s->b[k], m, &p);
        if (bwcl__brick_upload(cl, s->b[k].dims, s->b[k].vox, NULL, &db[k]) < 0 ||
            bwcl_draw(cl, &db[k], &p) < 0)
            fail_msg("brick %d: %s", k, bw_errmsg());
    }
    assert_int_equal(bwcl_tile_read(cl, tile), 0);
    for (int k = 0; k < s->n; k++)
        bwcl__brick_release(&db[k]);
    free(db);
    return tile;
}

static double max_diff(const float *a, const float *b)
{
    double m = 0;
    for (int i = 0; i < TW * TH * 4; i++) {
        double d = fabs((double)a[i] - (double)b[i]);
        if (!(d <= m))
            m = d;   /* NaN too */
    }
    return m;
}

static double alpha_sum(const float *a)
{
    double t = 0;
    for (int i = 0; i < TW * TH; i++)
        t += a[4 * i + 3];
    return t;
}

#define NEED_CL()                                                          \
    do {                                                                   \
        if (!G.ok)                                                         \
            fail_msg("no OpenCL device: %s", G.why);                       \
    } while (0)

/* ------------------------------------------------------------------ */
/* Tests                                                               */

/* The jitter fraction: in [0, 1), spread evenly (mean 1/2, variance 1/12
 * within 1% over 256^2 pixels), no two neighbours alike, x and y not
 * interchangeable, and the same for the same pixel. */
static void test_jitter_frac(void **state)
{
    (void)state;
    double sum = 0, sum2 = 0, lag = 0;
    int same = 0;
    for (int y = 0; y < 256; y++)
        for (int x = 0; x < 256; x++) {
            float f = bw_jitter_frac(x, y);
            assert_true(f >= 0.0f && f < 1.0f);
            assert_true(f == bw_jitter_frac(x, y));
            sum += f;
            sum2 += (double)f * f;
            float g = bw_jitter_frac(x + 1, y);
            same += f == g;
            lag += (f - 0.5) * (g - 0.5);
            if (x != y && f == bw_jitter_frac(y, x))
                same++;
        }
    double n = 256.0 * 256.0, mean = sum / n, var = sum2 / n - mean * mean;
    print_message("jitter: mean %.4f variance %.5f lag-1 correlation %.4f\n", mean, var,
                  lag / n / var);
    assert_true(fabs(mean - 0.5) < 0.005);
    assert_true(fabs(var - 1.0 / 12) < 0.01 / 12);
    assert_true(fabs(lag / n / var) < 0.02);
    assert_int_equal(same, 0);
    assert_true(bw_jitter_frac(1000000, 3) != bw_jitter_frac(3, 1000000));
}

/* Every kernel form against the host, for post and pre, with and without
 * jitter, on one lattice and on two strides mixed brick by brick (the
 * per-pixel state then carries each brick's last index and value to the
 * next).  Bounds: the host differs from the device in rounding only
 * (test_cl.c's 1e-4); image bricks are filtered by the texture path, 2e-3
 * (test_render.c's bound).  And the modes really differ. */
static void test_kernels_match_host(void **state)
{
    (void)state;
    NEED_CL();
    struct scene *s = scene_make();
    float *ref[2][2][2] = {{{NULL}}};
    resumed_starts = tails = 0;
    for (int pre = 0; pre < 2; pre++)
        for (int jit = 0; jit < 2; jit++)
            for (int mixed = 0; mixed < 2; mixed++) {
                struct mode m = {pre, jit, mixed};
                float *h = host_tile(s, m);
                float *pk = device_tile(G.packet, s, m);
                float *px = device_tile(G.pixel, s, m);
                double dp = max_diff(pk, h), dx = max_diff(px, h), di = -1;
                if (G.image) {
                    float *im = device_tile(G.image, s, m);
                    di = max_diff(im, px);
                    free(im);
                }
                print_message("%s%s%s: packet %.2g, one-pixel %.2g vs host; image vs "
                              "buffer %.2g; alpha sum %.1f of %d\n", pre ? "pre" : "post",
                              jit ? " jitter" : "", mixed ? " strides 1+2" : "", dp, dx, di,
                              alpha_sum(h), TW * TH);
                assert_true(dp <= 1e-4);
                assert_true(dx <= 1e-4);
                assert_true(di <= 2e-3);
                /* the picture is neither empty nor opaque */
                assert_true(alpha_sum(h) > 0.2 * TW * TH && alpha_sum(h) < 0.95 * TW * TH);
                ref[pre][jit][mixed] = h;
                free(pk);
                free(px);
            }
    print_message("pre rays resumed from a brick with no sample: %d; tails drawn: %d\n",
                  resumed_starts, tails);
    assert_true(resumed_starts > 0 && tails > 0);
    /* the thin spike between samples: pre sees more of it than post, and
     * jitter moves samples */
    for (int mixed = 0; mixed < 2; mixed++) {
        double dpre = max_diff(ref[1][0][mixed], ref[0][0][mixed]);
        double djit = max_diff(ref[0][1][mixed], ref[0][0][mixed]);
        print_message("strides %s: pre vs post %.3f, jitter vs none %.3f\n",
                      mixed ? "1+2" : "1", dpre, djit);
        assert_true(dpre > 0.02);
        assert_true(djit > 0.02);
    }
    for (int k = 0; k < 8; k++)
        free(ref[k / 4][k / 2 % 2][k % 2]);
    scene_free(s);
}

/* Under a TF that is the same for every value (opacity a per s0), a ray's
 * opacity says what length its samples stand for: post, one nominal step
 * per sample, 1 - (1 - a)^(N dz |d| / s0) for its N samples (none: 0);
 * pre, exactly its path through the volume, entry to exit (its first
 * segment starts at the entry, its last ends at the exit, with or without
 * samples between).  Checked per pixel in double, with and without
 * jitter, skipping rays that meet a face within 1e-3 steps of a sample
 * (rounding may put the sample on either side). */
static void test_constant_tf_lengths(void **state)
{
    (void)state;
    NEED_CL();
    struct scene *s = scene_make();
    const double a = 0.03;
    for (int i = 0; i < s->t1.n; i++) {
        s->t1.rgbl[4 * i + 0] = 0.3f;
        s->t1.rgbl[4 * i + 1] = 0.6f;
        s->t1.rgbl[4 * i + 2] = 0.9f;
        s->t1.rgbl[4 * i + 3] = (float)log1p(-a);
    }
    tf_preint_free(&s->t2);
    assert_int_equal(tf_preint_build(&s->t1, 0.0, 65535.0, 40, &s->t2), 0);
    double box[3] = {NX * SPACING[0], NY * SPACING[1], NZ * SPACING[2]};
    for (int k = 0; k < 4; k++) {
        struct mode m = {k >> 1, k & 1, 0};
        float *img = device_tile(k & 2 ? G.pixel : G.packet, s, m);
        float *img2 = device_tile(k & 2 ? G.packet : G.pixel, s, m);
        double worst = fmax(max_diff(img, img2), 0);
        int checked = 0, skipped = 0;
        for (int j = 0; j < TH; j++)
            for (int i = 0; i < TW; i++) {
                double X = (i + 0.5) * (2.0 * s->tanx / TW) - s->tanx;
                double Y = s->tany - (j + 0.5) * (2.0 * s->tany / TH);
                double d[3], t0 = 0, t1 = INFINITY, len2 = 0;
                for (int q = 0; q < 3; q++) {
                    d[q] = s->dir[q] + X * s->right[q] + Y * s->up[q];
                    double u = (0 - s->eye[q]) / d[q], w = (box[q] - s->eye[q]) / d[q];
                    t0 = fmax(t0, fmin(u, w));
                    t1 = fmin(t1, fmax(u, w));
                    len2 += d[q] * d[q];
                }
                double got = img[4 * (j * TW + i) + 3];
                if (!(t0 < t1)) {
                    assert_true(got == 0);
                    continue;
                }
                double o = m.jitter ? DZF * (double)bw_jitter_frac(i, j) : 0;
                double y0 = (t0 - o) / DZF, y1 = (t1 - o) / DZF;
                if (fabs(y0 - round(y0)) < 1e-3 || fabs(y1 - round(y1)) < 1e-3) {
                    skipped++;
                    continue;
                }
                double kf = ceil(y0), kl = ceil(y1) - 1;
                double steps = m.pre ? (t1 - t0) / DZF : kl - kf + 1;
                double want = -expm1(steps * DZF / 0.8 * sqrt(len2) * log1p(-a));
                if (kl < kf && !m.pre)
                    want = 0;   /* post, no sample on the ray: nothing drawn */
                worst = fmax(worst, fabs(got - want));
                checked++;
            }
        print_message("constant TF, %s%s: %d rays (%d skipped), largest alpha error %.2g\n",
                      m.pre ? "pre" : "post", m.jitter ? " jitter" : "", checked, skipped,
                      worst);
        assert_true(checked > TW * TH / 4 && skipped < checked / 20);
        assert_true(worst <= 1e-5);
        free(img);
        free(img2);
    }
    scene_free(s);
}

/* bwcl_draw refuses what the kernel could not draw: an unknown
 * classification, a pre launch without its table or with another size, a
 * negative or non-finite jitter, a table too small or too large. */
static void test_draw_checks(void **state)
{
    (void)state;
    NEED_CL();
    struct scene *s = scene_make();
    struct bwcl_opts o = {0, BWCL_BUFFER, BW_U16};
    struct bwcl *cl = bwcl_create(&o);
    assert_non_null(cl);
    struct devbrick db;
    assert_int_equal(bwcl__brick_upload(cl, s->b[0].dims, s->b[0].vox, NULL, &db), 0);
    assert_int_equal(bwcl_set_tf(cl, &s->t1), 0);
    assert_int_equal(bwcl_tile_begin(cl, TW, TH), 0);
    bw_brick_params p;
    struct mode pre = {1, 0, 0}, post = {0, 0, 0};
    params_for(s, &s->b[0], pre, &p);
    assert_int_equal(bwcl_draw(cl, &db, &p), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "pre-integration table has 0 entries"));
    assert_int_equal(bwcl_set_preint(cl, &s->t2), 0);
    assert_int_equal(bwcl_draw(cl, &db, &p), 0);
    p.tf_n = s->t1.n;
    assert_int_equal(bwcl_draw(cl, &db, &p), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "params tf_n 64 but the uploaded pre-integration"));
    params_for(s, &s->b[0], post, &p);
    assert_int_equal(bwcl_draw(cl, &db, &p), 0);
    p.classify = 2;
    assert_int_equal(bwcl_draw(cl, &db, &p), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "params classify 2"));
    static const float bad_jitter[] = {-0.1f, INFINITY, NAN};
    for (int k = 0; k < 3; k++) {
        params_for(s, &s->b[0], post, &p);
        p.jitter = bad_jitter[k];
        assert_int_equal(bwcl_draw(cl, &db, &p), -BW_EARG);
        assert_non_null(strstr(bw_errmsg(), "params jitter"));
    }
    struct tf_preint tiny = {1, 0.0f, 1.0f, s->t2.rgbl};
    assert_int_equal(bwcl_set_preint(cl, &tiny), -BW_EARG);
    tiny.n = 5000;
    assert_int_equal(bwcl_set_preint(cl, &tiny), -BW_EARG);
    assert_int_equal(bwcl_set_preint(cl, NULL), -BW_EARG);
    float *tile = malloc((size_t)TW * TH * 4 * sizeof *tile);
    assert_non_null(tile);
    assert_int_equal(bwcl_tile_read(cl, tile), 0);
    free(tile);
    bwcl__brick_release(&db);
    bwcl_destroy(cl);
    scene_free(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_jitter_frac),
        cmocka_unit_test(test_kernels_match_host),
        cmocka_unit_test(test_constant_tf_lengths),
        cmocka_unit_test(test_draw_checks),
    };
    struct bwcl_opts o = {0, BWCL_BUFFER, BW_U16};
    G.packet = bwcl__create_variant(&o, 4, NULL);
    if (G.packet)
        G.pixel = bwcl__create_variant(&o, 0, NULL);
    if (!G.packet || !G.pixel) {
        snprintf(G.why, sizeof G.why, "%s", bw_errmsg());
        if (strncmp(G.why, "no OpenCL", 9) != 0) {
            fprintf(stderr, "test_preint: FAIL: %s\n", G.why);
            return 1;
        }
        /* No device is a failure, unless BRICKWALL_NO_DEVICE=1 says this
         * machine has none (exit 77: run.sh's skip). */
        const char *nd = getenv("BRICKWALL_NO_DEVICE");
        if (nd && strcmp(nd, "1") == 0) {
            printf("test_preint: %s\nSKIP: BRICKWALL_NO_DEVICE=1, no OpenCL device\n", G.why);
            return 77;
        }
        fprintf(stderr, "test_preint: FAIL: %s; install an OpenCL driver, or set "
                        "BRICKWALL_NO_DEVICE=1 on a machine without one\n", G.why);
        return 1;
    }
    G.ok = 1;
    o.bricks = BWCL_IMAGE;
    if (!(G.image = bwcl_create(&o)))
        print_message("image bricks not compared: %s\n", bw_errmsg());
    int rc = cmocka_run_group_tests(tests, NULL, NULL);
    bwcl_destroy(G.packet);
    bwcl_destroy(G.pixel);
    bwcl_destroy(G.image);
    return rc;
}
