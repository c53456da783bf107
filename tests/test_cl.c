/*
 * test_cl.c - the OpenCL box: the ray-marching kernel against a host
 * implementation of the same per-pixel algorithm, the seam-free invariant
 * (bricked == monolithic), image vs buffer bricks, early ray termination,
 * edge cases, device selection errors, and the device brick cache.
 *
 * Without an OpenCL platform or device every test is skipped (and says why).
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
#include "devcache.h"
#include "octree.h"
#include "shared.h"
#include "store.h"
#include "tf.h"

/* ------------------------------------------------------------------ */
/* Host volume and its bricks                                          */

struct hbrick {
    int64_t id, g[3];
    int32_t dims[3];
    double lo[3], hi[3];    /* owner box */
    double origin[3];       /* centre of the brick's voxel 0 */
    void *payload;
};

struct bset {
    struct oct_layout lay;
    enum bw_type type;
    int n;
    struct hbrick *b;
};

struct vol {
    int64_t dims[3];
    double spacing[3];
    enum bw_type type;
    void *data;
};

/* A smooth field plus sharp features: a saturated block, a zero plane and
 * a single-voxel spike, in 0..65535. */
static double field(int64_t x, int64_t y, int64_t z)
{
    if (x >= 12 && x <= 14 && y >= 3 && y <= 5 && z >= 6 && z <= 8)
        return 65535.0;
    if (x == 5)
        return 0.0;
    if (x == 3 && y == 12 && z == 4)
        return 65535.0;
    double f = 30000.0 + 18000.0 * sin(0.37 * x + 0.2) * cos(0.29 * y) +
               9000.0 * cos(0.41 * z + 0.13 * x);
    return f < 0 ? 0 : f > 65535 ? 65535 : f;
}

static void vol_make(struct vol *v, int64_t nx, int64_t ny, int64_t nz,
                     double sx, double sy, double sz, enum bw_type type)
{
    v->dims[0] = nx, v->dims[1] = ny, v->dims[2] = nz;
    v->spacing[0] = sx, v->spacing[1] = sy, v->spacing[2] = sz;
    v->type = type;
    size_t n = (size_t)(nx * ny * nz);
    v->data = malloc(n * bw_type_size(type));
    assert_non_null(v->data);
    for (int64_t z = 0; z < nz; z++)
        for (int64_t y = 0; y < ny; y++)
            for (int64_t x = 0; x < nx; x++) {
                size_t i = (size_t)((z * ny + y) * nx + x);
                double f = field(x, y, z);
                if (type == BW_RGBA8) {
                    /* four channels of unlike structure (shifted fields) */
                    for (int c = 0; c < 4; c++)
                        ((uint8_t *)v->data)[4 * i + (size_t)c] = (uint8_t)lround(
                            field(x + 3 * c, y + (c == 2 ? 5 : c), z + c) * 255.0 / 65535.0);
                } else if (type == BW_U8)
                    ((uint8_t *)v->data)[i] = (uint8_t)lround(f * 255.0 / 65535.0);
                else
                    ((uint16_t *)v->data)[i] = (uint16_t)lround(f);
            }
}

/* Cuts the finest level of v into bricks of edge B sharing boundary voxels. */
static void set_make(struct bset *s, const struct vol *v, int B)
{
    size_t vs = bw_type_size(v->type);
    assert_int_equal(oct_layout_init(&s->lay, v->dims, v->spacing, B), 0);
    int lev = s->lay.nlevels - 1;
    const struct oct_level *lv = &s->lay.level[lev];
    s->type = v->type;
    s->n = (int)lv->count;
    s->b = calloc((size_t)s->n, sizeof *s->b);
    assert_non_null(s->b);
    for (int i = 0; i < s->n; i++) {
        struct hbrick *b = &s->b[i];
        int l;
        int64_t v0[3], n[3];
        b->id = lv->first + i;
        oct_brick_coords(&s->lay, b->id, &l, b->g);
        assert_int_equal(l, lev);
        oct_brick_voxels(&s->lay, lev, b->g, v0, n);
        oct_owner_box(&s->lay, b->id, b->lo, b->hi);
        for (int a = 0; a < 3; a++) {
            b->dims[a] = (int32_t)n[a];
            b->origin[a] = ((double)v0[a] + 0.5) * v->spacing[a];
        }
        b->payload = malloc((size_t)(n[0] * n[1] * n[2]) * vs);
        assert_non_null(b->payload);
        for (int64_t z = 0; z < n[2]; z++)
            for (int64_t y = 0; y < n[1]; y++) {
                size_t src = (size_t)(((v0[2] + z) * v->dims[1] + v0[1] + y) *
                                      v->dims[0] + v0[0]);
                size_t dst = (size_t)((z * n[1] + y) * n[0]);
                memcpy((char *)b->payload + dst * vs,
                       (const char *)v->data + src * vs, (size_t)n[0] * vs);
            }
    }
}

static void set_free(struct bset *s)
{
    for (int i = 0; i < s->n; i++)
        free(s->b[i].payload);
    free(s->b);
}

/* ------------------------------------------------------------------ */
/* Camera, transfer function, launch parameters                        */

struct cam {
    double eye[3], dir[3], right[3], up[3];
    double tanx, tany;      /* half extents of the canvas at depth 1 */
    int W, H;               /* canvas pixels */
};

static void normalize3(double v[3])
{
    double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int a = 0; a < 3; a++)
        v[a] /= l;
}

static void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

static void cam_look(struct cam *c, const double eye[3], const double at[3],
                     const double vup[3], double tanx, int W, int H)
{
    for (int a = 0; a < 3; a++) {
        c->eye[a] = eye[a];
        c->dir[a] = at[a] - eye[a];
    }
    normalize3(c->dir);
    cross3(c->dir, vup, c->right);
    normalize3(c->right);
    cross3(c->right, c->dir, c->up);
    c->tanx = tanx;
    c->tany = tanx * H / W;
    c->W = W;
    c->H = H;
}

/* The standard oblique view of the 20x17x13 test volume. */
static void cam_oblique(struct cam *c, const struct vol *v, int W, int H)
{
    double at[3], eye[3], vup[3] = {0.1, 0.2, 1.0};
    for (int a = 0; a < 3; a++)
        at[a] = 0.5 * (double)v->dims[a] * v->spacing[a];
    eye[0] = at[0] - 27.3;
    eye[1] = at[1] - 19.1;
    eye[2] = at[2] + 23.7;
    cam_look(c, eye, at, vup, 0.36, W, H);
}

static struct tf_table tf_ramp(enum bw_type type)
{
    struct tf_table t;
    t.n = 64;
    t.rgbl = malloc(4 * 64 * sizeof *t.rgbl);
    assert_non_null(t.rgbl);
    for (int i = 0; i < 64; i++) {
        double s = i / 63.0;
        double a = 0.002 + 0.08 * s * s;
        t.rgbl[4 * i + 0] = (float)s;
        t.rgbl[4 * i + 1] = (float)(1.0 - s);
        t.rgbl[4 * i + 2] = (float)(0.5 + 0.5 * sin(i));
        t.rgbl[4 * i + 3] = (float)log1p(-a);
    }
    /* A window narrower than the data so both clamps are exercised. */
    double lo = 10000.0, hi = 50000.0;
    if (type == BW_U8) {
        lo *= 255.0 / 65535.0;
        hi *= 255.0 / 65535.0;
    }
    t.lo = (float)lo;
    t.scale = (float)(63.0 / (hi - lo));
    return t;
}

/* A table of n equal entries. */
static struct tf_table tf_const(int n, float r, float g, float b, float L)
{
    struct tf_table t;
    t.n = n;
    t.rgbl = malloc(4 * (size_t)n * sizeof *t.rgbl);
    assert_non_null(t.rgbl);
    for (int i = 0; i < n; i++) {
        t.rgbl[4 * i + 0] = r;
        t.rgbl[4 * i + 1] = g;
        t.rgbl[4 * i + 2] = b;
        t.rgbl[4 * i + 3] = L;
    }
    t.lo = 0.0f;
    t.scale = 1.0f / 1024.0f;
    return t;
}

struct look {
    float dz, ratio_scale, ert;
};

static const struct look LOOK = {0.4f, 0.5f, 0.98f};

/* Parameters shared by every brick of one tile of the canvas. */
static void params_base(bw_brick_params *p, const struct cam *c,
                        const struct tf_table *t, struct look lk, int tx0,
                        int ty0, int tw, int th)
{
    memset(p, 0, sizeof *p);
    for (int a = 0; a < 3; a++) {
        p->eye[a] = (float)c->eye[a];
        p->dir[a] = (float)c->dir[a];
        p->right[a] = (float)c->right[a];
        p->up[a] = (float)c->up[a];
    }
    p->ndc_sx = (float)(2.0 * c->tanx / c->W);
    p->ndc_ax = (float)c->tanx;
    p->ndc_sy = (float)(2.0 * c->tany / c->H);
    p->ndc_ay = (float)c->tany;
    p->dz = lk.dz;
    p->ratio_scale = lk.ratio_scale;
    p->ert = lk.ert;
    p->tf_lo = t->lo;
    p->tf_scale = t->scale;
    p->tf_n = t->n;
    p->tile_x0 = tx0;
    p->tile_y0 = ty0;
    p->tile_w = tw;
    p->tile_h = th;
    p->rect_x0 = 0;
    p->rect_y0 = 0;
    p->rect_w = tw;
    p->rect_h = th;
}

/* The brick-local frame (shared.h) of the ray p's float camera fields
 * define, as the host reference (ref_draw) evaluates it: the tests here
 * adjust those fields directly, so the frame follows them, not the cam. */
static void params_frame(bw_brick_params *p, const double origin[3],
                         const double voxel[3])
{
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
    bwcl_set_frame(p, &fc, origin, voxel, p->dz);
}

/* Brick b's fields; the launch fields (camera, dz, rectangle) must be final. */
static void params_brick(bw_brick_params *p, const struct bset *s,
                         const struct hbrick *b)
{
    for (int a = 0; a < 3; a++) {
        p->owner_lo[a] = (float)b->lo[a];
        p->owner_hi[a] = (float)b->hi[a];
        p->origin[a] = (float)b->origin[a];
        p->inv_voxel[a] = (float)(1.0 / s->lay.spacing[a]);
        p->dims[a] = b->dims[a];
    }
    params_frame(p, b->origin, s->lay.spacing);
}

/*
 * Front-to-back order: bricks sorted by the Manhattan distance of their grid
 * index from the eye's brick index (clamped into the grid).  This is a valid
 * visibility order for a regular (rectilinear) grid of boxes: along any ray
 * leaving the eye, each axis' index moves monotonically away from the eye's
 * index, and every brick crossing changes one index by one, so the distance
 * strictly grows along the ray; a brick can only occlude bricks further away.
 */
static const struct cam *order_cam;
static const struct bset *order_set;

static int64_t eye_index(int a)
{
    const struct bset *s = order_set;
    int B = s->lay.brick;
    int64_t nb = s->lay.level[s->lay.nlevels - 1].nbricks[a];
    double u = order_cam->eye[a] / s->lay.spacing[a] - 0.5;
    int64_t g = (int64_t)floor(u / (B - 1));
    return g < 0 ? 0 : g >= nb ? nb - 1 : g;
}

static int64_t manhattan(const struct hbrick *b)
{
    int64_t d = 0;
    for (int a = 0; a < 3; a++)
        d += llabs(b->g[a] - eye_index(a));
    return d;
}

static int cmp_order(const void *x, const void *y)
{
    const struct hbrick *a = *(const struct hbrick *const *)x;
    const struct hbrick *b = *(const struct hbrick *const *)y;
    int64_t da = manhattan(a), db = manhattan(b);
    if (da != db)
        return da < db ? -1 : 1;
    return a->id < b->id ? -1 : a->id > b->id;
}

static const struct hbrick **order_bricks(const struct bset *s,
                                          const struct cam *c)
{
    const struct hbrick **o = malloc((size_t)s->n * sizeof *o);
    assert_non_null(o);
    for (int i = 0; i < s->n; i++)
        o[i] = &s->b[i];
    order_cam = c;
    order_set = s;
    qsort(o, (size_t)s->n, sizeof *o, cmp_order);
    return o;
}

/* ------------------------------------------------------------------ */
/* Host implementation of the kernel's per-pixel algorithm, in float   */

/* Voxel (x, y, z) of b; rgba8: channel ch_sel of it. */
static int ch_sel;

static float ref_voxel(const struct hbrick *b, enum bw_type ty, int x, int y,
                       int z)
{
    size_t i = ((size_t)z * (size_t)b->dims[1] + (size_t)y) *
               (size_t)b->dims[0] + (size_t)x;
    if (ty == BW_RGBA8)
        return (float)((const uint8_t *)b->payload)[4 * i + (size_t)ch_sel];
    return ty == BW_U8 ? (float)((const uint8_t *)b->payload)[i]
                       : (float)((const uint16_t *)b->payload)[i];
}

static float lerpf(float a, float b, float t) { return a + (b - a) * t; }

static float ref_trilinear(const struct hbrick *b, enum bw_type ty,
                           const float u[3])
{
    int i0[3], i1[3];
    float f[3];
    for (int a = 0; a < 3; a++) {
        float c = floorf(u[a]);
        if (b->dims[a] >= 2) {
            if (c > (float)(b->dims[a] - 2))
                c = (float)(b->dims[a] - 2);
            i0[a] = (int)c;
            i1[a] = i0[a] + 1;
        } else {
            c = 0.0f;
            i0[a] = i1[a] = 0;
        }
        f[a] = u[a] - c;
    }
    float c00 = lerpf(ref_voxel(b, ty, i0[0], i0[1], i0[2]),
                      ref_voxel(b, ty, i1[0], i0[1], i0[2]), f[0]);
    float c10 = lerpf(ref_voxel(b, ty, i0[0], i1[1], i0[2]),
                      ref_voxel(b, ty, i1[0], i1[1], i0[2]), f[0]);
    float c01 = lerpf(ref_voxel(b, ty, i0[0], i0[1], i1[2]),
                      ref_voxel(b, ty, i1[0], i0[1], i1[2]), f[0]);
    float c11 = lerpf(ref_voxel(b, ty, i0[0], i1[1], i1[2]),
                      ref_voxel(b, ty, i1[0], i1[1], i1[2]), f[0]);
    return lerpf(lerpf(c00, c10, f[1]), lerpf(c01, c11, f[1]), f[2]);
}

static void ref_draw(float *tile, const struct hbrick *b, enum bw_type ty,
                     const bw_brick_params *p, const struct tf_table *t)
{
    for (int gy = 0; gy < p->rect_h; gy++)
        for (int gx = 0; gx < p->rect_w; gx++) {
            int i = p->rect_x0 + gx, j = p->rect_y0 + gy;
            if (i < 0 || j < 0 || i >= p->tile_w || j >= p->tile_h)
                continue;
            float *acc = tile + 4 * ((size_t)j * (size_t)p->tile_w + (size_t)i);
            if (acc[3] >= p->ert)
                continue;
            float X = ((float)(p->tile_x0 + i) + 0.5f) * p->ndc_sx - p->ndc_ax;
            float Y = p->ndc_ay - ((float)(p->tile_y0 + j) + 0.5f) * p->ndc_sy;
            float d[3];
            for (int a = 0; a < 3; a++)
                d[a] = p->dir[a] + X * p->right[a] + Y * p->up[a];
            float tin = -INFINITY, tout = INFINITY;
            int miss = 0;
            for (int a = 0; a < 3; a++) {
                if (d[a] != 0.0f) {
                    float t1 = (p->owner_lo[a] - p->eye[a]) / d[a];
                    float t2 = (p->owner_hi[a] - p->eye[a]) / d[a];
                    tin = fmaxf(tin, fminf(t1, t2));
                    tout = fminf(tout, fmaxf(t1, t2));
                } else if (!(p->eye[a] >= p->owner_lo[a] &&
                             p->eye[a] < p->owner_hi[a])) {
                    miss = 1;
                }
            }
            tin = fmaxf(tin, 0.0f);
            if (miss || !(tin < tout))
                continue;
            float ratio = p->ratio_scale *
                          sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            int k0 = (int)ceilf(tin / p->dz), k1 = (int)ceilf(tout / p->dz);
            for (int k = k0; k < k1; k++) {
                float tt = (float)k * p->dz, u[3];
                for (int a = 0; a < 3; a++) {
                    u[a] = (p->eye[a] + tt * d[a] - p->origin[a]) *
                           p->inv_voxel[a];
                    float hi = (float)(p->dims[a] - 1);
                    u[a] = u[a] < 0.0f ? 0.0f : u[a] > hi ? hi : u[a];
                }
                float v, rgb[3] = {0, 0, 0};
                if (ty == BW_RGBA8) {
                    /* colour from the data, the TF's opacity from w . rgba */
                    v = 0.0f;
                    for (ch_sel = 0; ch_sel < 4; ch_sel++) {
                        float cv = ref_trilinear(b, ty, u);
                        v += p->scalar_w[ch_sel] * cv;
                        if (ch_sel < 3)
                            rgb[ch_sel] = cv / 255.0f;
                    }
                } else {
                    v = ref_trilinear(b, ty, u);
                }
                float x = (v - p->tf_lo) * p->tf_scale;
                float xmax = (float)(t->n - 1);
                x = x < 0.0f ? 0.0f : x > xmax ? xmax : x;
                int e = (int)floorf(x);
                int e1 = e + 1 < t->n ? e + 1 : t->n - 1;
                float f = x - (float)e, ent[4];
                for (int c = 0; c < 4; c++)
                    ent[c] = lerpf(t->rgbl[4 * e + c], t->rgbl[4 * e1 + c], f);
                float al = bw_corrected_alpha(ent[3], ratio);
                float w = (1.0f - acc[3]) * al;
                for (int c = 0; c < 3; c++)
                    acc[c] += w * (ty == BW_RGBA8 ? rgb[c] : ent[c]);
                acc[3] += w;
                if (acc[3] >= p->ert)
                    break;
            }
        }
}

/* ------------------------------------------------------------------ */
/* Drawing a whole brick set into one tile                             */

struct env {
    int ok, img_ok;
    char why[512], img_why[512];
    struct bwcl *u16buf, *u16img, *u8buf, *u8img;
};
static struct env G;

/* main() runs no test without a device (it fails, or exits 77 under
 * BRICKWALL_NO_DEVICE=1), so here a missing device is a failure. */
#define NEED_CL()                                                          \
    do {                                                                   \
        if (!G.ok)                                                         \
            fail_msg("no OpenCL device: %s", G.why);                       \
    } while (0)

#define NEED_IMAGES()                                                      \
    do {                                                                   \
        if (!G.img_ok) {                                                   \
            print_message("skipped (images): %s\n", G.img_why);            \
            skip();                                                        \
        }                                                                  \
    } while (0)

static struct bwcl *ctx_for(enum bw_type ty, int images)
{
    if (ty == BW_U8)
        return images ? G.u8img : G.u8buf;
    return images ? G.u16img : G.u16buf;
}

/* Draws every brick of s front to back into a tile of base's size and reads
 * it into out.  Each brick is drawn over base's rectangle cut into nsplit x
 * nsplit sub-rectangles. */
static void gpu_draw_split(struct bwcl *cl, const struct bset *s,
                           const struct cam *c, const struct tf_table *t,
                           const bw_brick_params *base, int nsplit, float *out)
{
    const struct hbrick **o = order_bricks(s, c);
    struct devcache *dc = devcache_create(cl, (size_t)1 << 30);
    assert_non_null(dc);
    assert_int_equal(bwcl_set_tf(cl, t), 0);
    assert_int_equal(bwcl_tile_begin(cl, base->tile_w, base->tile_h), 0);
    for (int i = 0; i < s->n; i++) {
        const struct devbrick *db;
        bw_brick_params p = *base;
        params_brick(&p, s, o[i]);
        int rc = devcache_get(dc, o[i]->id, o[i]->dims, o[i]->payload, &db);
        if (rc < 0)
            fail_msg("devcache_get: %s", bw_errmsg());
        for (int sy = 0; sy < nsplit; sy++)
            for (int sx = 0; sx < nsplit; sx++) {
                int x0 = base->rect_x0 + base->rect_w * sx / nsplit;
                int x1 = base->rect_x0 + base->rect_w * (sx + 1) / nsplit;
                int y0 = base->rect_y0 + base->rect_h * sy / nsplit;
                int y1 = base->rect_y0 + base->rect_h * (sy + 1) / nsplit;
                p.rect_x0 = x0;
                p.rect_y0 = y0;
                p.rect_w = x1 - x0;
                p.rect_h = y1 - y0;
                rc = bwcl_draw(cl, db, &p);
                if (rc < 0)
                    fail_msg("bwcl_draw: %s", bw_errmsg());
            }
    }
    assert_int_equal(bwcl_tile_read(cl, out), 0);
    devcache_destroy(dc);
    free(o);
}

static void gpu_draw(struct bwcl *cl, const struct bset *s,
                     const struct cam *c, const struct tf_table *t,
                     const bw_brick_params *base, float *out)
{
    gpu_draw_split(cl, s, c, t, base, 1, out);
}

static void host_draw(const struct bset *s, const struct cam *c,
                      const struct tf_table *t, const bw_brick_params *base,
                      float *out)
{
    const struct hbrick **o = order_bricks(s, c);
    memset(out, 0, (size_t)base->tile_w * (size_t)base->tile_h * 4 *
                       sizeof *out);
    for (int i = 0; i < s->n; i++) {
        bw_brick_params p = *base;
        params_brick(&p, s, o[i]);
        ref_draw(out, o[i], s->type, &p, t);
    }
    free(o);
}

static double max_diff(const float *a, const float *b, size_t n)
{
    double m = 0;
    for (size_t i = 0; i < n; i++) {
        double d = fabs((double)a[i] - (double)b[i]);
        if (!(d <= m))
            m = d;  /* also catches NaN */
    }
    return m;
}

/* Fraction of pixels with alpha above a. */
static double frac_alpha_above(const float *img, size_t npix, float a)
{
    size_t n = 0;
    for (size_t i = 0; i < npix; i++)
        n += img[4 * i + 3] > a;
    return (double)n / (double)npix;
}

static float *tile_alloc(int w, int h)
{
    float *p = calloc((size_t)w * (size_t)h * 4, sizeof *p);
    assert_non_null(p);
    return p;
}

/* ------------------------------------------------------------------ */
/* Tests                                                               */

enum { TW = 48, TH = 40 };

static void kernel_vs_host(enum bw_type ty, int B)
{
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, ty);
    set_make(&s, &v, B);
    cam_oblique(&c, &v, TW, TH);
    struct tf_table t = tf_ramp(ty);
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    float *g = tile_alloc(TW, TH), *h = tile_alloc(TW, TH);
    gpu_draw(ctx_for(ty, 0), &s, &c, &t, &base, g);
    host_draw(&s, &c, &t, &base, h);
    double d = max_diff(g, h, (size_t)TW * TH * 4);
    print_message("kernel vs host (%s, B=%d, %d bricks): max |diff| %.3g\n",
                  bw_type_name(ty), B, s.n, d);
    assert_true(d <= 3e-5);   /* measured 3.2e-6 at most */
    /* The view must really show the volume, not all-empty or all-opaque. */
    assert_true(frac_alpha_above(h, (size_t)TW * TH, 0.05f) > 0.3);
    assert_true(frac_alpha_above(h, (size_t)TW * TH, 0.97f) < 0.9);
    free(g);
    free(h);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

static void test_kernel_matches_host(void **state)
{
    (void)state;
    NEED_CL();
    kernel_vs_host(BW_U16, 8);
    kernel_vs_host(BW_U8, 8);
    kernel_vs_host(BW_U16, 5);
}

static void test_bricked_equals_monolithic(void **state)
{
    (void)state;
    NEED_CL();
    static const enum bw_type types[] = {BW_U16, BW_U8};
    for (int ti = 0; ti < 2; ti++) {
        enum bw_type ty = types[ti];
        struct vol v;
        struct cam c;
        bw_brick_params base;
        vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, ty);
        cam_oblique(&c, &v, TW, TH);
        struct tf_table t = tf_ramp(ty);
        params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
        float *mono = tile_alloc(TW, TH), *img = tile_alloc(TW, TH);
        struct bset s;
        set_make(&s, &v, 32);
        assert_int_equal(s.n, 1);
        gpu_draw(ctx_for(ty, 0), &s, &c, &t, &base, mono);
        set_free(&s);
        static const int sizes[] = {8, 16, 5, 2};
        for (int k = 0; k < 4; k++) {
            set_make(&s, &v, sizes[k]);
            gpu_draw(ctx_for(ty, 0), &s, &c, &t, &base, img);
            double d = max_diff(mono, img, (size_t)TW * TH * 4);
            print_message("bricked B=%d (%d bricks) vs monolithic (%s): max "
                          "|diff| %.3g\n", sizes[k], s.n, bw_type_name(ty), d);
            assert_true(d <= 1e-5);
            set_free(&s);
        }
        free(mono);
        free(img);
        free(t.rgbl);
        free(v.data);
    }
}

/* A canvas drawn as one tile, as four tiles, and with every brick launched
 * over 3x3 sub-rectangles gives the same pixels. */
static void test_tiles_and_rects(void **state)
{
    (void)state;
    NEED_CL();
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    set_make(&s, &v, 8);
    cam_oblique(&c, &v, TW, TH);
    struct tf_table t = tf_ramp(BW_U16);
    struct bwcl *cl = ctx_for(BW_U16, 0);
    float *full = tile_alloc(TW, TH), *split = tile_alloc(TW, TH);
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    gpu_draw(cl, &s, &c, &t, &base, full);

    gpu_draw_split(cl, &s, &c, &t, &base, 3, split);
    assert_true(max_diff(full, split, (size_t)TW * TH * 4) <= 1e-6);

    /* Tiles of 29x23 and the remainders, at their canvas offsets. */
    static const int xs[] = {0, 29, TW}, ys[] = {0, 23, TH};
    for (int ty = 0; ty < 2; ty++)
        for (int tx = 0; tx < 2; tx++) {
            int w = xs[tx + 1] - xs[tx], h = ys[ty + 1] - ys[ty];
            float *part = tile_alloc(w, h);
            params_base(&base, &c, &t, LOOK, xs[tx], ys[ty], w, h);
            gpu_draw(cl, &s, &c, &t, &base, part);
            for (int j = 0; j < h; j++)
                for (int i = 0; i < w; i++)
                    for (int k = 0; k < 4; k++) {
                        float a = part[4 * (j * w + i) + k];
                        float b = full[4 * ((ys[ty] + j) * TW + xs[tx] + i) + k];
                        assert_true(fabsf(a - b) <= 1e-6f);
                    }
            free(part);
        }

    /* A rectangle hanging over every tile edge draws just the tile, also
     * cut into pieces some of which lie wholly outside it. */
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    base.rect_x0 = -27;
    base.rect_y0 = -23;
    base.rect_w = TW + 50;
    base.rect_h = TH + 49;
    gpu_draw(cl, &s, &c, &t, &base, split);
    assert_true(max_diff(full, split, (size_t)TW * TH * 4) <= 1e-6);
    gpu_draw_split(cl, &s, &c, &t, &base, 4, split);
    assert_true(max_diff(full, split, (size_t)TW * TH * 4) <= 1e-6);
    /* A rectangle covering the left half draws exactly that half. */
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    base.rect_w = TW / 2;
    gpu_draw(cl, &s, &c, &t, &base, split);
    for (int j = 0; j < TH; j++)
        for (int i = 0; i < TW; i++)
            for (int k = 0; k < 4; k++) {
                float want = i < TW / 2 ? full[4 * (j * TW + i) + k] : 0.0f;
                assert_true(fabsf(split[4 * (j * TW + i) + k] - want) <= 1e-6f);
            }

    free(full);
    free(split);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

static void test_image_equals_buffer(void **state)
{
    (void)state;
    NEED_CL();
    NEED_IMAGES();
    static const enum bw_type types[] = {BW_U16, BW_U8};
    for (int ti = 0; ti < 2; ti++) {
        enum bw_type ty = types[ti];
        struct vol v;
        struct bset s;
        struct cam c;
        bw_brick_params base;
        vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, ty);
        set_make(&s, &v, 8);
        cam_oblique(&c, &v, TW, TH);
        struct tf_table t = tf_ramp(ty);
        params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
        float *a = tile_alloc(TW, TH), *b = tile_alloc(TW, TH);
        assert_true(bwcl_uses_images(ctx_for(ty, 1)));
        assert_false(bwcl_uses_images(ctx_for(ty, 0)));
        gpu_draw(ctx_for(ty, 0), &s, &c, &t, &base, a);
        gpu_draw(ctx_for(ty, 1), &s, &c, &t, &base, b);
        double d = max_diff(a, b, (size_t)TW * TH * 4);
        print_message("image vs buffer (%s): max |diff| %.3g\n",
                      bw_type_name(ty), d);
        /* measured 6.9e-7 on PoCL (both in float); a GPU's 8-bit texture
         * weights are tools/gpu_check.sh's business */
        assert_true(d <= 6e-6);
        assert_true(frac_alpha_above(b, (size_t)TW * TH, 0.05f) > 0.3);
        free(a);
        free(b);
        free(t.rgbl);
        set_free(&s);
        free(v.data);
    }
}

/* A context for voxel type ty on device 0 running buffer kernel variant
 * packet_w (0: one pixel per work item), built with extra options opts;
 * the caller destroys it. */
static struct bwcl *variant_ctx(enum bw_type ty, int packet_w,
                                const char *opts)
{
    struct bwcl_opts o = {0, BWCL_BUFFER, ty};
    struct bwcl *cl = bwcl__create_variant(&o, packet_w, opts);
    if (!cl)
        fail_msg("bwcl__create_variant(%d, %s): %s", packet_w,
                 opts ? opts : "no options", bw_errmsg());
    assert_int_equal(bwcl__packet_width(cl), packet_w);
    return cl;
}

/* The packet kernel against the one-pixel kernel, both on buffer bricks:
 * the same samples, rounding aside.  Its variants give the same bits as
 * the default 4x4 packets: other packet shapes (a pixel sits in another
 * lane, its operations are the same) and lane-by-lane loads instead of
 * gathers.  The bricks are drawn over 3x3 sub-rectangles, so packets
 * straddle rectangle edges everywhere. */
static void test_packet_kernel(void **state)
{
    (void)state;
    NEED_CL();
    static const struct {
        enum bw_type ty;
        int packet_w;
        const char *opts;
    } var[] = {
        {BW_U16, 1, NULL}, {BW_U16, 16, NULL},
        {BW_U16, 8, "-DBW_NO_X86_GATHER"}, {BW_U8, 2, "-DBW_NO_X86_GATHER"},
    };
    const int nvar = (int)(sizeof var / sizeof var[0]);
    static const enum bw_type types[] = {BW_U16, BW_U8};
    for (int ti = 0; ti < 2; ti++) {
        enum bw_type ty = types[ti];
        struct vol v;
        struct bset s;
        struct cam c;
        bw_brick_params base;
        vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, ty);
        set_make(&s, &v, 5);
        cam_oblique(&c, &v, TW, TH);
        struct tf_table t = tf_ramp(ty);
        params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
        float *pk = tile_alloc(TW, TH), *one = tile_alloc(TW, TH);
        float *h = tile_alloc(TW, TH);
        struct bwcl *cl = variant_ctx(ty, 4, NULL);
        gpu_draw_split(cl, &s, &c, &t, &base, 3, pk);
        bwcl_destroy(cl);
        cl = variant_ctx(ty, 0, NULL);
        gpu_draw(cl, &s, &c, &t, &base, one);
        bwcl_destroy(cl);
        host_draw(&s, &c, &t, &base, h);
        double d = max_diff(pk, one, (size_t)TW * TH * 4);
        print_message("packet vs one-pixel kernel (%s): max |diff| %.3g, "
                      "vs host %.3g\n", bw_type_name(ty), d,
                      max_diff(pk, h, (size_t)TW * TH * 4));
        assert_true(d <= 1.5e-6);   /* measured 1.8e-7 */
        assert_true(max_diff(pk, h, (size_t)TW * TH * 4) <= 3e-5);   /* 3.2e-6 */
        assert_true(frac_alpha_above(pk, (size_t)TW * TH, 0.05f) > 0.3);
        for (int k = 0; k < nvar; k++) {
            if (var[k].ty != ty)
                continue;
            cl = variant_ctx(ty, var[k].packet_w, var[k].opts);
            gpu_draw(cl, &s, &c, &t, &base, one);
            bwcl_destroy(cl);
            assert_memory_equal(pk, one, (size_t)TW * TH * 4 * sizeof *pk);
        }
        free(pk);
        free(one);
        free(h);
        free(t.rgbl);
        set_free(&s);
        free(v.data);
    }
    struct bwcl_opts o = {0, BWCL_BUFFER, BW_U16};
    assert_null(bwcl__create_variant(&o, 3, NULL));
    assert_non_null(strstr(bw_errmsg(), "packet width 3"));
    assert_null(bwcl__create_variant(&o, 32, NULL));
    assert_null(bwcl__create_variant(&o, -2, NULL));
}

/* rgba8 bricks, every kernel form against the host: the packet kernel
 * (gathers and lane by lane, two packet shapes), the one-pixel buffer
 * kernel and the CL_RGBA image kernel, with the TF's opacity read from
 * luminance and from each channel in turn; the colour must be the data's
 * (the table's colour is a ramp the data's is not). */
static void test_colour_kernels(void **state)
{
    (void)state;
    NEED_CL();
    static const struct { int packet_w; const char *opts; int images; } var[] = {
        {4, NULL, 0}, {4, "-DBW_NO_X86_GATHER", 0}, {8, NULL, 0}, {0, NULL, 0},
        {0, NULL, 1},
    };
    enum { NSC = STORE_A + 1 };
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base[NSC];
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_RGBA8);
    set_make(&s, &v, 5);
    cam_oblique(&c, &v, TW, TH);
    struct tf_table t = tf_ramp(BW_U8);
    float *g = tile_alloc(TW, TH), *h[NSC];
    for (int sc = 0; sc < NSC; sc++) {
        params_base(&base[sc], &c, &t, LOOK, 0, 0, TW, TH);
        store_scalar_weights((enum store_scalar)sc, base[sc].scalar_w);
        h[sc] = tile_alloc(TW, TH);
        host_draw(&s, &c, &t, &base[sc], h[sc]);
        assert_true(frac_alpha_above(h[sc], (size_t)TW * TH, 0.05f) > 0.3);
        if (sc > 0)   /* another scalar, another picture */
            assert_true(max_diff(h[0], h[sc], (size_t)TW * TH * 4) > 0.05);
    }
    for (size_t k = 0; k < sizeof var / sizeof var[0]; k++) {
        struct bwcl *cl;
        if (var[k].images) {
            if (!G.img_ok)
                continue;
            struct bwcl_opts o = {0, BWCL_IMAGE, BW_RGBA8};
            cl = bwcl_create(&o);
            if (!cl)
                fail_msg("bwcl_create (rgba8 images): %s", bw_errmsg());
            assert_true(bwcl_uses_images(cl));
        } else {
            cl = variant_ctx(BW_RGBA8, var[k].packet_w, var[k].opts);
        }
        for (int sc = 0; sc < NSC; sc++) {
            gpu_draw_split(cl, &s, &c, &t, &base[sc], 3, g);
            double d = max_diff(g, h[sc], (size_t)TW * TH * 4);
            print_message("rgba8 %s, %s kernel%s: max |diff| vs host %.3g\n",
                          store_scalar_name((enum store_scalar)sc),
                          var[k].images ? "image" : var[k].packet_w ? "packet" : "one-pixel",
                          var[k].opts ? " (no gathers)" : "", d);
            assert_true(d <= (var[k].images ? 2e-3 : 1e-4));
        }
        bwcl_destroy(cl);
    }
    free(g);
    for (int sc = 0; sc < NSC; sc++)
        free(h[sc]);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

/* Volumes one voxel thick along an axis (and a single column): there the
 * neighbour step is 0, and along x the packet kernel's voxel pair reaches
 * past the voxel, into the next row or the padding after the brick, with
 * weight exactly 0. */
static void test_thin_volumes(void **state)
{
    (void)state;
    NEED_CL();
    static const int64_t dims[][3] = {
        {1, 17, 13}, {20, 1, 13}, {20, 17, 1}, {1, 1, 9},
    };
    static const enum bw_type types[] = {BW_U16, BW_U8};
    for (int ti = 0; ti < 2; ti++)
        for (int k = 0; k < 4; k++) {
            enum bw_type ty = types[ti];
            struct vol v;
            struct bset s;
            struct cam c;
            bw_brick_params base;
            vol_make(&v, dims[k][0], dims[k][1], dims[k][2], 1.0, 1.25, 0.8,
                     ty);
            set_make(&s, &v, 8);
            cam_oblique(&c, &v, TW, TH);
            struct tf_table t = tf_ramp(ty);
            params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
            float *g = tile_alloc(TW, TH), *h = tile_alloc(TW, TH);
            gpu_draw(ctx_for(ty, 0), &s, &c, &t, &base, g);
            host_draw(&s, &c, &t, &base, h);
            double d = max_diff(g, h, (size_t)TW * TH * 4);
            double hit = frac_alpha_above(h, (size_t)TW * TH, 1e-3f);
            print_message("%lldx%lldx%lld (%s, %d bricks): kernel vs host "
                          "%.3g, %.0f%% of pixels drawn\n",
                          (long long)dims[k][0], (long long)dims[k][1],
                          (long long)dims[k][2], bw_type_name(ty), s.n, d,
                          100.0 * hit);
            assert_true(d <= 3e-5);   /* measured 3.1e-6 at most */
            assert_true(hit > 0.004);   /* the column: about 20 pixels */
            free(g);
            free(h);
            free(t.rgbl);
            set_free(&s);
            free(v.data);
        }
}

/* Early ray termination, checked against closed forms.  With every sample
 * of opacity a_r = 1 - 0.5^r (r = the ray's ratio) and colour c, the pixel
 * after n samples is A = 1 - 0.5^(r n), rgb = A c; the ray stops at the
 * first n with A >= ert. */
static void test_ert(void **state)
{
    (void)state;
    NEED_CL();
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base;
    const float col[3] = {0.2f, 0.6f, 0.9f};
    const struct look lk = {0.4f, 0.5f, 0.9f};
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    set_make(&s, &v, 8);
    cam_oblique(&c, &v, TW, TH);
    struct tf_table t = tf_const(8, col[0], col[1], col[2], (float)log1p(-0.5));
    params_base(&base, &c, &t, lk, 0, 0, TW, TH);
    float *g = tile_alloc(TW, TH), *again = tile_alloc(TW, TH);
    struct bwcl *cl = ctx_for(BW_U16, 0);
    gpu_draw(cl, &s, &c, &t, &base, g);
    int saturated = 0;
    for (int j = 0; j < TH; j++)
        for (int i = 0; i < TW; i++) {
            const float *px = g + 4 * (j * TW + i);
            double X = (i + 0.5) * base.ndc_sx - base.ndc_ax;
            double Y = base.ndc_ay - (j + 0.5) * base.ndc_sy, len2 = 0;
            for (int a = 0; a < 3; a++) {
                double d = c.dir[a] + X * c.right[a] + Y * c.up[a];
                len2 += d * d;
            }
            double r = lk.ratio_scale * sqrt(len2);
            double need = ceil(log(1.0 - lk.ert) / (r * log(0.5)) - 1e-9);
            double n = px[3] < 1.0f ? log(1.0 - px[3]) / (r * log(0.5)) : 0;
            assert_true(fabs(n - round(n)) < 1e-3);   /* whole samples */
            if (px[3] >= lk.ert) {
                saturated++;
                assert_true(fabs(round(n) - need) < 0.5); /* stopped at once */
            } else {
                assert_true(round(n) < need);
            }
            for (int k = 0; k < 3; k++)
                assert_true(fabsf(px[k] - px[3] * col[k]) <= 1e-5f);
        }
    print_message("ERT: %d of %d pixels saturated\n", saturated, TW * TH);
    assert_true(saturated > TW * TH / 4);

    /* Fully opaque: the first sample decides the pixel, alpha is exactly 1,
     * and drawing every brick once more changes nothing. */
    free(t.rgbl);
    t = tf_ramp(BW_U16);
    for (int i = 0; i < t.n; i++)
        t.rgbl[4 * i + 3] = (float)TF_LMIN;
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    float *h = tile_alloc(TW, TH);
    gpu_draw(cl, &s, &c, &t, &base, g);
    host_draw(&s, &c, &t, &base, h);
    assert_true(max_diff(g, h, (size_t)TW * TH * 4) <= 1e-4);
    int opaque = 0;
    for (int i = 0; i < TW * TH; i++) {
        assert_true(g[4 * i + 3] == 0.0f || g[4 * i + 3] == 1.0f);
        opaque += g[4 * i + 3] == 1.0f;
    }
    assert_true(opaque > TW * TH / 4);
    /* Second pass on the same tile, without clearing it. */
    const struct hbrick **o = order_bricks(&s, &c);
    struct devcache *dc = devcache_create(cl, (size_t)1 << 30);
    assert_non_null(dc);
    for (int i = 0; i < s.n; i++) {
        const struct devbrick *db;
        bw_brick_params p = base;
        params_brick(&p, &s, o[i]);
        assert_int_equal(devcache_get(dc, o[i]->id, o[i]->dims, o[i]->payload,
                                      &db), 0);
        assert_int_equal(bwcl_draw(cl, db, &p), 0);
    }
    assert_int_equal(bwcl_tile_read(cl, again), 0);
    for (int i = 0; i < TW * TH; i++)
        if (g[4 * i + 3] == 1.0f)
            assert_memory_equal(g + 4 * i, again + 4 * i, 4 * sizeof(float));
    devcache_destroy(dc);
    free(o);
    free(h);
    free(g);
    free(again);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

/* The kernel's opacity correction against -expm1(ratio * L) in double, from
 * tiny to saturating opacities (alpha 1e-7 to 1 - 1e-6 per s0, and beyond)
 * and over ratios 1e-3..1e3 (sampling 64 to 1/8 among them): one sample of
 * a one-voxel volume, a table of equal entries, one pixel whose ray runs
 * along +z (|d| = 1); for the default kernel and the one-pixel one.
 * Expected: alpha within 4e-7 relative, and 1 - alpha within a float step
 * (6e-8) plus that relative error, so an almost opaque sample still passes
 * on the light it leaves. */
static void test_alpha_accuracy(void **state)
{
    (void)state;
    NEED_CL();
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base;
    v.dims[0] = v.dims[1] = v.dims[2] = 1;
    v.spacing[0] = v.spacing[1] = v.spacing[2] = 2.0;
    v.type = BW_U16;
    uint16_t one = 1234;
    v.data = &one;
    set_make(&s, &v, 8);
    memset(&c, 0, sizeof c);
    c.eye[0] = c.eye[1] = 1.0;
    c.eye[2] = -10.0;
    c.dir[2] = 1.0;
    c.right[0] = 1.0;
    c.up[1] = 1.0;
    c.W = c.H = 1;
    static const double Ls[] = {0.0, -1e-30, -3e-12, -1e-9, -2.5e-7, -1e-5,
                                -3e-4, -0.01, -0.2, -0.3465, -0.3467, -0.5,
                                -0.69314718, -1.0, -2.0, -4.4, -9.0, -17.0,
                                -30.0, -100.0, TF_LMIN,
                                /* alpha 1e-7 and 1 - 1e-6 per s0 */
                                -1.00000005e-7, -13.815510557964274};
    /* sample lengths from sampling 64 (1/64 of s0) to 1/8 (8 s0), and
     * beyond */
    static const float ratios[] = {1.0f, 0.37f, 3.3f, 1e-3f, 1e3f, 0.015625f, 0.125f, 8.0f,
                                   64.0f};
    struct bwcl *cls[2] = {ctx_for(BW_U16, 0), variant_ctx(BW_U16, 0, NULL)};
    for (int ci = 0; ci < 2; ci++) {
        double worst = 0;
        for (size_t ri = 0; ri < sizeof ratios / sizeof ratios[0]; ri++)
            for (size_t li = 0; li < sizeof Ls / sizeof Ls[0]; li++) {
                struct tf_table t = tf_const(2, 0.25f, 0.5f, 1.0f,
                                             (float)Ls[li]);
                float px[4];
                params_base(&base, &c, &t, LOOK, 0, 0, 1, 1);
                base.ndc_sx = base.ndc_sy = 1.0f / 64.0f;
                base.ndc_ax = base.ndc_ay = 0.5f / 64.0f;
                base.dz = 1.5f;  /* t in [10, 12): the one sample k = 7 */
                base.ratio_scale = ratios[ri];
                gpu_draw(cls[ci], &s, &c, &t, &base, px);
                float x = ratios[ri] * (float)Ls[li];  /* as the kernel */
                double want = -expm1((double)x);
                double rel = want > 0 ? fabs(px[3] - want) / want
                                      : fabs(px[3]);
                if (rel > worst)
                    worst = rel;
                assert_true(rel <= 4e-7);
                assert_true(fabs(px[2] - px[3]) <= 1e-7 * px[3]);
                /* near 1 the transparency left, 1 - alpha, is what
                 * compositing uses: exact to a float step there (2^-24) */
                assert_true(fabs((1.0 - px[3]) - exp((double)x)) <= 6e-8 + 4e-7 * exp((double)x));
                free(t.rgbl);
            }
        print_message("opacity correction (packet width %d): worst relative "
                      "error %.3g\n", bwcl__packet_width(cls[ci]), worst);
    }
    bwcl_destroy(cls[1]);
    set_free(&s);
}

/* One pixel as a 1x1 tile at its canvas offset equals that pixel of the
 * whole canvas. */
static void test_one_pixel_tile(void **state)
{
    (void)state;
    NEED_CL();
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    set_make(&s, &v, 8);
    cam_oblique(&c, &v, TW, TH);
    struct tf_table t = tf_ramp(BW_U16);
    float *full = tile_alloc(TW, TH), one[4];
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    gpu_draw(ctx_for(BW_U16, 0), &s, &c, &t, &base, full);
    static const int px[][2] = {{23, 17}, {0, 0}, {TW - 1, TH - 1}, {30, 12}};
    for (int k = 0; k < 4; k++) {
        params_base(&base, &c, &t, LOOK, px[k][0], px[k][1], 1, 1);
        gpu_draw(ctx_for(BW_U16, 0), &s, &c, &t, &base, one);
        const float *want = full + 4 * (px[k][1] * TW + px[k][0]);
        for (int ch = 0; ch < 4; ch++)
            assert_true(fabsf(one[ch] - want[ch]) <= 1e-6f);
    }
    assert_true(full[4 * (17 * TW + 23) + 3] > 0.05f);
    free(full);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

/* A 1x1x1 volume: one constant value, so every sample has the same colour
 * c and opacity; the pixel is rgb = A c with A = 1 - (1-a_r)^n. */
static void test_one_voxel_volume(void **state)
{
    (void)state;
    NEED_CL();
    for (int images = 0; images < 1 + G.img_ok; images++) {
        struct vol v;
        struct bset s;
        struct cam c;
        bw_brick_params base;
        v.dims[0] = v.dims[1] = v.dims[2] = 1;
        v.spacing[0] = v.spacing[1] = v.spacing[2] = 2.0;
        v.type = BW_U16;
        uint16_t one = 40000;
        v.data = &one;
        set_make(&s, &v, 8);
        assert_int_equal(s.n, 1);
        double at[3] = {1, 1, 1}, eye[3] = {-3.1, -2.3, 4.4};
        double vup[3] = {0, 0, 1};
        cam_look(&c, eye, at, vup, 0.3, 16, 12);
        struct tf_table t = tf_ramp(BW_U16);
        params_base(&base, &c, &t, LOOK, 0, 0, 16, 12);
        base.dz = 0.05f;
        base.ert = 1.0f;   /* count every sample */
        float *g = tile_alloc(16, 12), *h = tile_alloc(16, 12);
        gpu_draw(ctx_for(BW_U16, images), &s, &c, &t, &base, g);
        host_draw(&s, &c, &t, &base, h);
        assert_true(max_diff(g, h, 16 * 12 * 4) <= 1e-4);
        /* The colour of value 40000 under the ramp's table. */
        double x = (40000.0 - t.lo) * t.scale;
        int e = (int)floor(x);
        double f = x - e, col[4];
        for (int k = 0; k < 4; k++)
            col[k] = t.rgbl[4 * e + k] +
                     (t.rgbl[4 * e + 4 + k] - t.rgbl[4 * e + k]) * f;
        /* Each pixel's sample count, from its alpha, against the count of
         * lattice points k*dz in the ray's passage through the box,
         * computed here in double. */
        int hit = 0, exact = 0;
        for (int j = 0; j < 12; j++)
            for (int i = 0; i < 16; i++) {
                const float *px = g + 4 * (j * 16 + i);
                for (int k = 0; k < 3; k++)
                    assert_true(fabs(px[k] - px[3] * col[k]) <= 2e-5);
                double X = (i + 0.5) * base.ndc_sx - base.ndc_ax;
                double Y = base.ndc_ay - (j + 0.5) * base.ndc_sy, d[3];
                double len = 0, tnear = 0, tfar = INFINITY;
                for (int a = 0; a < 3; a++) {
                    d[a] = c.dir[a] + X * c.right[a] + Y * c.up[a];
                    len += d[a] * d[a];
                    double t1 = (0.0 - eye[a]) / d[a], t2 = (2.0 - eye[a]) / d[a];
                    tnear = fmax(tnear, fmin(t1, t2));
                    tfar = fmin(tfar, fmax(t1, t2));
                }
                double want = tnear < tfar ? ceil(tfar / base.dz) -
                                             ceil(tnear / base.dz) : 0;
                double ar = -expm1(base.ratio_scale * sqrt(len) * col[3]);
                double n = log1p(-(double)px[3]) / log1p(-ar);
                assert_true(fabs(n - round(n)) < 1e-2);
                assert_true(fabs(n - want) <= 1.0);
                exact += fabs(n - want) < 0.5;
                hit += px[3] > 0.0f;
            }
        print_message("1x1x1 (%s): %d pixels hit, %d of 192 sample counts "
                      "exact\n", images ? "image" : "buffer", hit, exact);
        assert_true(hit > 40);
        assert_true(exact >= 180);
        free(g);
        free(h);
        free(t.rgbl);
        set_free(&s);
    }
}

/* The centre ray runs along +z exactly on the edge shared by four bricks
 * (x = 7.5 voxels, y = 7.5 voxels): it must be drawn once, by one brick. */
static void test_axis_ray_on_face(void **state)
{
    (void)state;
    NEED_CL();
    struct vol v;
    struct cam c;
    bw_brick_params base;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    memset(&c, 0, sizeof c);
    c.eye[0] = 7.5;
    c.eye[1] = 7.5 * 1.25;
    c.eye[2] = -5.0;
    c.dir[2] = 1.0;
    c.right[0] = -1.0;
    c.up[1] = 1.0;
    c.W = c.H = 9;
    struct tf_table t = tf_ramp(BW_U16);
    params_base(&base, &c, &t, LOOK, 0, 0, 9, 9);
    /* The z faces between bricks (z = 7.5 * 0.8 = 6) sit at t = 11 for
     * every pixel (d.z = 1): with dz = 0.5 a sample lies exactly on them,
     * so the half-open ownership is what decides who draws it. */
    base.dz = 0.5f;
    /* Powers of two: the centre pixel (4.5) gets X = Y = 0 exactly. */
    base.ndc_sx = base.ndc_sy = 1.0f / 64.0f;
    base.ndc_ax = base.ndc_ay = 4.5f / 64.0f;
    float *mono = tile_alloc(9, 9), *brk = tile_alloc(9, 9);
    float *h = tile_alloc(9, 9);
    struct bset s;
    set_make(&s, &v, 32);
    gpu_draw(ctx_for(BW_U16, 0), &s, &c, &t, &base, mono);
    host_draw(&s, &c, &t, &base, h);
    assert_true(max_diff(mono, h, 9 * 9 * 4) <= 1e-4);
    set_free(&s);
    set_make(&s, &v, 8);
    assert_true(s.b[1].lo[0] == 7.5 && s.b[3].lo[1] == 7.5 * 1.25);
    gpu_draw(ctx_for(BW_U16, 0), &s, &c, &t, &base, brk);
    double d = max_diff(mono, brk, 9 * 9 * 4);
    print_message("axis ray on a brick edge: bricked vs mono %.3g, centre "
                  "alpha %.4f\n", d, mono[4 * (4 * 9 + 4) + 3]);
    assert_true(d <= 5e-7);   /* measured 5.2e-8 */
    assert_true(mono[4 * (4 * 9 + 4) + 3] > 0.05f);
    /* The bricks on one side of the face alone do not draw the centre. */
    float *left = tile_alloc(9, 9);
    struct bwcl *cl = ctx_for(BW_U16, 0);
    struct devcache *dc = devcache_create(cl, (size_t)1 << 30);
    assert_non_null(dc);
    assert_int_equal(bwcl_set_tf(cl, &t), 0);
    assert_int_equal(bwcl_tile_begin(cl, 9, 9), 0);
    int drawn = 0;
    for (int i = 0; i < s.n; i++) {
        if (s.b[i].g[0] != 0 && s.b[i].g[1] != 0)
            continue;   /* skip the bricks with x >= 7.5 and y >= 9.375 */
        const struct devbrick *db;
        bw_brick_params p = base;
        params_brick(&p, &s, &s.b[i]);
        assert_int_equal(devcache_get(dc, s.b[i].id, s.b[i].dims,
                                      s.b[i].payload, &db), 0);
        assert_int_equal(bwcl_draw(cl, db, &p), 0);
        drawn++;
    }
    assert_int_equal(bwcl_tile_read(cl, left), 0);
    assert_true(drawn > 0 && drawn < s.n);
    assert_true(left[4 * (4 * 9 + 4) + 3] == 0.0f);
    devcache_destroy(dc);
    free(left);
    free(mono);
    free(brk);
    free(h);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

static void test_looking_away(void **state)
{
    (void)state;
    NEED_CL();
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    set_make(&s, &v, 8);
    cam_oblique(&c, &v, TW, TH);
    for (int a = 0; a < 3; a++) {
        c.dir[a] = -c.dir[a];
        c.right[a] = -c.right[a];
    }
    struct tf_table t = tf_ramp(BW_U16);
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    float *g = tile_alloc(TW, TH), *zero = tile_alloc(TW, TH);
    for (int images = 0; images < 1 + G.img_ok; images++) {
        gpu_draw(ctx_for(BW_U16, images), &s, &c, &t, &base, g);
        assert_memory_equal(g, zero, (size_t)TW * TH * 4 * sizeof *g);
    }
    free(g);
    free(zero);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

static void test_empty_rect(void **state)
{
    (void)state;
    NEED_CL();
    struct vol v;
    struct bset s;
    struct cam c;
    bw_brick_params base;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    set_make(&s, &v, 32);
    cam_oblique(&c, &v, TW, TH);
    struct tf_table t = tf_ramp(BW_U16);
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    struct bwcl *cl = ctx_for(BW_U16, 0);
    float *a = tile_alloc(TW, TH), *b = tile_alloc(TW, TH);
    gpu_draw(cl, &s, &c, &t, &base, a);
    struct devcache *dc = devcache_create(cl, (size_t)1 << 20);
    assert_non_null(dc);
    const struct devbrick *db;
    assert_int_equal(devcache_get(dc, s.b[0].id, s.b[0].dims, s.b[0].payload,
                                  &db), 0);
    /* The tile of gpu_draw is still current: no-op draws leave it alone. */
    static const int rects[][4] = {
        {0, 0, 0, TH}, {0, 0, TW, 0}, {0, 0, -3, 5}, {5, 5, 4, -1},
        {TW, 0, 10, TH}, {0, TH, TW, 4}, {-10, 0, 10, TH}, {0, -4, TW, 4},
    };
    for (int k = 0; k < 8; k++) {
        bw_brick_params p = base;
        params_brick(&p, &s, &s.b[0]);
        p.ert = 2.0f;   /* would draw over every pixel if it ran */
        p.rect_x0 = rects[k][0];
        p.rect_y0 = rects[k][1];
        p.rect_w = rects[k][2];
        p.rect_h = rects[k][3];
        assert_int_equal(bwcl_draw(cl, db, &p), 0);
    }
    assert_int_equal(bwcl_tile_read(cl, b), 0);
    assert_memory_equal(a, b, (size_t)TW * TH * 4 * sizeof *a);
    devcache_destroy(dc);
    free(a);
    free(b);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

static void test_draw_checks(void **state)
{
    (void)state;
    NEED_CL();
    struct bwcl *cl = ctx_for(BW_U16, 0);
    struct tf_table t = tf_ramp(BW_U16);
    struct cam c;
    struct vol v;
    struct bset s;
    bw_brick_params base;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    set_make(&s, &v, 8);
    cam_oblique(&c, &v, TW, TH);
    assert_int_equal(bwcl_set_tf(cl, &t), 0);
    assert_int_equal(bwcl_tile_begin(cl, TW, TH), 0);
    struct devcache *dc = devcache_create(cl, (size_t)1 << 20);
    assert_non_null(dc);
    const struct devbrick *db;
    assert_int_equal(devcache_get(dc, s.b[0].id, s.b[0].dims, s.b[0].payload,
                                  &db), 0);
    bw_brick_params p;
    params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
    params_brick(&base, &s, &s.b[0]);

    p = base;
    p.dims[1]++;
    assert_int_equal(bwcl_draw(cl, db, &p), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "dims"));
    p = base;
    p.tile_w = TW + 1;
    assert_int_equal(bwcl_draw(cl, db, &p), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "tile"));
    p = base;
    p.tf_n = 65;
    assert_int_equal(bwcl_draw(cl, db, &p), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "tf_n 65"));
    assert_int_equal(bwcl_draw(cl, db, &base), 0);

    assert_int_equal(bwcl_tile_begin(cl, 0, 5), -BW_EARG);
    assert_int_equal(bwcl_tile_begin(cl, 5, -1), -BW_EARG);
    struct tf_table bad = {0, 0.0f, 1.0f, NULL};
    assert_int_equal(bwcl_set_tf(cl, &bad), -BW_EARG);
    devcache_destroy(dc);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

static void test_create_errors(void **state)
{
    (void)state;
    NEED_CL();
    struct bwcl_opts o = {-1, BWCL_AUTO, BW_U16};
    const char *old = getenv("BRICKWALL_DEVICE");
    char *saved = old ? strdup(old) : NULL;

    static const char *bad[] = {"abc", "-1", "1x", "99999999999", " "};
    for (int k = 0; k < 5; k++) {
        setenv("BRICKWALL_DEVICE", bad[k], 1);
        assert_null(bwcl_create(&o));
        assert_non_null(strstr(bw_errmsg(), "BRICKWALL_DEVICE"));
        char quoted[64];
        snprintf(quoted, sizeof quoted, "'%s'", bad[k]);
        assert_non_null(strstr(bw_errmsg(), quoted));
    }
    setenv("BRICKWALL_DEVICE", "57", 1);
    assert_null(bwcl_create(&o));
    assert_non_null(strstr(bw_errmsg(), "BRICKWALL_DEVICE"));
    assert_non_null(strstr(bw_errmsg(), "57"));
    setenv("BRICKWALL_DEVICE", "0", 1);
    struct bwcl *cl = bwcl_create(&o);
    assert_non_null(cl);
    /* AUTO: buffers on a CPU device, images otherwise. */
    assert_int_equal(bwcl_uses_images(cl), !bwcl_is_cpu(cl));
    print_message("device 0: '%s' (%s, %s bricks)\n", bwcl_device_name(cl),
                  bwcl_is_cpu(cl) ? "CPU" : "not CPU",
                  bwcl_uses_images(cl) ? "image" : "buffer");
    bwcl_destroy(cl);
    if (saved) {
        setenv("BRICKWALL_DEVICE", saved, 1);
        free(saved);
    } else {
        unsetenv("BRICKWALL_DEVICE");
    }

    struct bwcl_opts o2 = {12345, BWCL_BUFFER, BW_U16};
    assert_null(bwcl_create(&o2));
    assert_non_null(strstr(bw_errmsg(), "12345"));
    struct bwcl_opts o3 = {0, BWCL_BUFFER, BW_F32};
    assert_null(bwcl_create(&o3));
    assert_non_null(strstr(bw_errmsg(), "f32"));
    struct bwcl_opts o4 = {-2, BWCL_BUFFER, BW_U16};
    assert_null(bwcl_create(&o4));
    assert_non_null(strstr(bw_errmsg(), "-2"));
    bwcl_destroy(NULL);
}

/* ------------------------------------------------------------------ */
/* Device cache                                                        */

struct dc_step {
    int64_t id;
    int hit;                /* expected */
    int64_t resident[4];    /* expected residents afterwards, -1 ends */
};

static void test_devcache_lru(void **state)
{
    (void)state;
    NEED_CL();
    struct bwcl *cl = ctx_for(BW_U16, 0);
    const int32_t dims[3] = {4, 4, 4};   /* 128 bytes of u16 */
    uint16_t payload[64];
    for (int i = 0; i < 64; i++)
        payload[i] = (uint16_t)(i * 1000);
    struct devcache *c = devcache_create(cl, 3 * 128);
    assert_non_null(c);
    static const struct dc_step steps[] = {
        {1, 0, {1, -1}},
        {2, 0, {1, 2, -1}},
        {3, 0, {1, 2, 3, -1}},
        {1, 1, {1, 2, 3, -1}},     /* LRU now 2, 3, 1 */
        {4, 0, {1, 3, 4, -1}},     /* evicts 2 */
        {2, 0, {1, 4, 2, -1}},     /* evicts 3 */
        {2, 1, {1, 4, 2, -1}},
        {3, 0, {4, 2, 3, -1}},     /* evicts 1 */
        {4, 1, {4, 2, 3, -1}},
        {5, 0, {4, 3, 5, -1}},     /* evicts 2 */
    };
    const int nsteps = (int)(sizeof steps / sizeof steps[0]);
    uint64_t hits = 0, misses = 0;
    for (int k = 0; k < nsteps; k++) {
        const struct devbrick *b = NULL;
        devcache_frame_begin(c);   /* a frame per get: the order is LRU */
        assert_int_equal(devcache_contains(c, steps[k].id), steps[k].hit);
        assert_int_equal(devcache_get(c, steps[k].id, dims,
                                      steps[k].hit ? NULL : payload, &b), 0);
        assert_non_null(b);
        hits += steps[k].hit;
        misses += !steps[k].hit;
        int nres = 0;
        for (int r = 0; steps[k].resident[r] >= 0; r++, nres++)
            assert_true(devcache_contains(c, steps[k].resident[r]));
        for (int64_t id = 1; id <= 5; id++) {
            int want = 0;
            for (int r = 0; r < nres; r++)
                want |= steps[k].resident[r] == id;
            assert_int_equal(devcache_contains(c, id), want);
        }
    }
    struct devcache_stats st;
    devcache_get_stats(c, &st);
    assert_int_equal(st.hits, hits);
    assert_int_equal(st.misses, misses);
    assert_int_equal(st.hits, 3);
    assert_int_equal(st.misses, 7);
    assert_int_equal(st.evictions, 4);
    assert_int_equal(st.bytes_uploaded, 7 * 128);
    assert_int_equal(st.bytes, 3 * 128);
    assert_int_equal(st.peak_bytes, 3 * 128);
    assert_int_equal(st.budget, 3 * 128);
    assert_true(st.upload_seconds > 0 && st.upload_seconds < 1);

    /* Not resident and no payload; a brick bigger than the budget. */
    const struct devbrick *b;
    assert_int_equal(devcache_get(c, 9, dims, NULL, &b), -BW_EARG);
    const int32_t big[3] = {8, 4, 7};    /* 448 bytes > 384 */
    uint16_t bigp[224] = {0};
    assert_int_equal(devcache_get(c, 10, big, bigp, &b), -BW_ENOMEM);
    assert_non_null(strstr(bw_errmsg(), "448"));
    assert_non_null(strstr(bw_errmsg(), "384"));
    /* A resident id asked for with other dims is refused. */
    const int32_t other[3] = {4, 4, 2};
    assert_int_equal(devcache_get(c, 4, other, payload, &b), -BW_EARG);
    devcache_get_stats(c, &st);
    assert_int_equal(st.evictions, 4);   /* the failures evicted nothing */
    assert_int_equal(st.bytes, 3 * 128);
    devcache_destroy(c);
    devcache_destroy(NULL);
}

/* Eviction in the replacement order with a frame per get (LRU), bricks of
 * two sizes; a budget of one brick drops the previous brick every time. */
static void test_devcache_sizes(void **state)
{
    (void)state;
    NEED_CL();
    struct bwcl *cl = ctx_for(BW_U16, 0);
    const int32_t small[3] = {4, 4, 4};  /* 128 bytes */
    const int32_t large[3] = {8, 4, 4};  /* 256 bytes */
    uint16_t p[128] = {0};
    const struct devbrick *b;
    struct devcache_stats st;

    /* Budget 400: A, B resident (256); get A (hit); C (256) must evict B,
     * the least recent. */
    struct devcache *c = devcache_create(cl, 400);
    assert_non_null(c);
    devcache_frame_begin(c);
    assert_int_equal(devcache_get(c, 1, small, p, &b), 0);
    devcache_frame_begin(c);
    assert_int_equal(devcache_get(c, 2, small, p, &b), 0);
    devcache_frame_begin(c);
    assert_int_equal(devcache_get(c, 1, small, NULL, &b), 0);
    devcache_frame_begin(c);
    assert_int_equal(devcache_get(c, 3, large, p, &b), 0);
    assert_true(devcache_contains(c, 1));
    assert_false(devcache_contains(c, 2));
    assert_true(devcache_contains(c, 3));
    /* D (256): A goes first (least recent), then C. */
    devcache_frame_begin(c);
    assert_int_equal(devcache_get(c, 4, large, p, &b), 0);
    assert_false(devcache_contains(c, 1));
    assert_false(devcache_contains(c, 3));
    assert_true(devcache_contains(c, 4));
    devcache_get_stats(c, &st);
    assert_int_equal(st.evictions, 3);
    assert_int_equal(st.bytes, 256);
    assert_true(st.peak_bytes <= 400);
    devcache_destroy(c);

    /* A budget of one large brick: each get must drop the previous one. */
    c = devcache_create(cl, 256);
    assert_non_null(c);
    for (int64_t id = 0; id < 4; id++) {
        assert_int_equal(devcache_get(c, id, large, p, &b), 0);
        assert_true(devcache_contains(c, id));
        assert_false(devcache_contains(c, id - 1));
    }
    devcache_get_stats(c, &st);
    assert_int_equal(st.misses, 4);
    assert_int_equal(st.evictions, 3);
    assert_int_equal(st.peak_bytes, 256);
    devcache_destroy(c);
}

/* ------------------------------------------------------------------ */
/* Device cache: scan resistance and the hard budget, on the device    */

/* What the device really holds for a cache of brick set s: the resident
 * bytes plus those of released bricks whose launches have not finished
 * (end[i]: launches queued after brick i's last draw; 0 when none can be
 * pending).  Also checks the cache's invariants. */
static size_t held_bytes(struct bwcl *cl, struct devcache *dc, const struct bset *s,
                         uint64_t *end, size_t vbytes)
{
    struct devcache_stats st;
    if (devcache_check(dc) != 0)
        fail_msg("devcache_check: %s", bw_errmsg());
    devcache_get_stats(dc, &st);
    size_t held = st.bytes;
    for (int i = 0; i < s->n; i++) {
        if (end[i] == 0 || devcache_contains(dc, s->b[i].id))
            continue;
        int rc = bwcl__launches_done(cl, end[i]);
        assert_true(rc >= 0);
        if (rc == 1)
            end[i] = 0;
        else
            held += (size_t)s->b[i].dims[0] * (size_t)s->b[i].dims[1] *
                    (size_t)s->b[i].dims[2] * vbytes;
    }
    return held;
}

/* Draws brick set s front to back through dc (devcache_contains, then a
 * get with or without the payload, as the renderer does) into a tile of
 * base's size; after every get the device may hold no more than the budget.
 * Returns the bytes that hit; *asked gets all bytes drawn. */
static size_t cached_draw(struct bwcl *cl, struct devcache *dc, const struct bset *s,
                          const struct cam *c, const bw_brick_params *base, uint64_t *end,
                          size_t *asked, float *out)
{
    const struct hbrick **o = order_bricks(s, c);
    size_t vbytes = bw_type_size(s->type), hit = 0;
    struct devcache_stats st;
    devcache_get_stats(dc, &st);
    *asked = 0;
    assert_int_equal(bwcl_tile_begin(cl, base->tile_w, base->tile_h), 0);
    for (int i = 0; i < s->n; i++) {
        const struct devbrick *db;
        bw_brick_params p = *base;
        params_brick(&p, s, o[i]);
        int resident = devcache_contains(dc, o[i]->id);
        int rc = devcache_get(dc, o[i]->id, o[i]->dims, resident ? NULL : o[i]->payload, &db);
        if (rc < 0)
            fail_msg("devcache_get: %s", bw_errmsg());
        size_t bytes = (size_t)o[i]->dims[0] * (size_t)o[i]->dims[1] *
                       (size_t)o[i]->dims[2] * vbytes;
        *asked += bytes;
        hit += resident ? bytes : 0;
        size_t held = held_bytes(cl, dc, s, end, vbytes);
        if (held > st.budget)
            fail_msg("after brick %lld: the device holds %zu bytes of bricks, budget %zu",
                     (long long)o[i]->id, held, st.budget);
        assert_int_equal(bwcl_draw(cl, db, &p), 0);
        end[o[i] - s->b] = bwcl__launches(cl);
    }
    assert_int_equal(bwcl_tile_read(cl, out), 0);
    free(o);
    return hit;
}

/* Many frames of an orbit in steps of 3.4 degrees past the volume's side
 * (so the eye's brick column and the walk's order change) over small
 * bricks, budget 0.6 of the bricks: after the first frame each frame hits at least 0.6 - 0.1 of
 * its bytes (plain LRU: 0), the device never holds more than the budget,
 * and every picture equals the one drawn with room for everything. */
static void test_devcache_scan_frames(void **state)
{
    (void)state;
    NEED_CL();
    enum { FRAMES = 10 };
    struct bwcl *cl = ctx_for(BW_U16, 0);
    struct vol v;
    struct bset s;
    vol_make(&v, 20, 17, 13, 1.0, 1.25, 0.8, BW_U16);
    set_make(&s, &v, 4);
    struct tf_table t = tf_ramp(BW_U16);
    assert_int_equal(bwcl_set_tf(cl, &t), 0);
    size_t wbytes = 0;
    for (int i = 0; i < s.n; i++)
        wbytes += (size_t)s.b[i].dims[0] * s.b[i].dims[1] * s.b[i].dims[2] * 2;
    size_t budget = wbytes * 6 / 10;
    struct devcache *dc = devcache_create(cl, budget);
    assert_non_null(dc);
    uint64_t *end = calloc((size_t)s.n, sizeof *end);
    float *got = tile_alloc(TW, TH), *want = tile_alloc(TW, TH);
    assert_non_null(end);
    double worst = 1.0;
    for (int f = 0; f < FRAMES; f++) {
        struct cam c;
        double at[3], eye[3], vup[3] = {0, 0, 1}, az = 1.2 + 0.06 * f;
        for (int a = 0; a < 3; a++)
            at[a] = 0.5 * (double)v.dims[a] * v.spacing[a];
        eye[0] = at[0] + 40 * cos(az);
        eye[1] = at[1] - 40 * sin(az);
        eye[2] = at[2] + 18;
        cam_look(&c, eye, at, vup, 0.36, TW, TH);
        bw_brick_params base;
        params_base(&base, &c, &t, LOOK, 0, 0, TW, TH);
        gpu_draw(cl, &s, &c, &t, &base, want);
        size_t asked;
        devcache_frame_begin(dc);
        size_t hit = cached_draw(cl, dc, &s, &c, &base, end, &asked, got);
        assert_memory_equal(got, want, (size_t)TW * TH * 4 * sizeof *got);
        double rate = (double)hit / (double)asked;
        print_message("devcache frame %d: %d bricks, hit %.3f of %zu bytes (budget %zu)\n", f,
                      s.n, rate, asked, budget);
        if (f > 0 && rate < worst)
            worst = rate;
    }
    double goal = (double)budget / (double)wbytes - 0.1;
    print_message("devcache scan: worst frame after the first %.3f, goal %.3f\n", worst, goal);
    assert_true(worst >= goal);
    struct devcache_stats st;
    devcache_get_stats(dc, &st);
    assert_int_equal(st.frame, FRAMES);
    assert_true(st.peak_bytes <= budget);
    assert_true(st.evictions > 0);
    devcache_destroy(dc);
    free(end);
    free(got);
    free(want);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

/* Slow launches (a big tile, no early termination, fine steps) over 8
 * bricks with room for 3: eviction meets bricks whose launches are still
 * queued.  It must wait for them: the device never holds more than the
 * budget, some eviction waited, and the pictures equal the ones drawn with
 * room for everything. */
static void test_devcache_inflight_eviction(void **state)
{
    (void)state;
    NEED_CL();
    enum { W = 160, H = 128 };
    struct bwcl *cl = ctx_for(BW_U16, 0);
    struct vol v;
    struct bset s;
    struct cam c;
    vol_make(&v, 65, 65, 65, 1.0, 1.0, 1.0, BW_U16);
    set_make(&s, &v, 33);
    assert_int_equal(s.n, 8);
    double at[3] = {32.5, 32.5, 32.5}, eye[3] = {32.5 + 70, 32.5 - 90, 32.5 + 60};
    double vup[3] = {0, 0, 1};
    cam_look(&c, eye, at, vup, 0.3, W, H);
    struct tf_table t = tf_ramp(BW_U16);
    for (int i = 0; i < t.n; i++)   /* faint: every ray runs through */
        t.rgbl[4 * i + 3] = (float)log1p(-0.002);
    assert_int_equal(bwcl_set_tf(cl, &t), 0);
    const struct look slow = {0.05f, 0.05f, 2.0f};
    bw_brick_params base;
    params_base(&base, &c, &t, slow, 0, 0, W, H);
    size_t brick = 33 * 33 * 33 * 2;
    struct devcache *dc = devcache_create(cl, 3 * brick);
    assert_non_null(dc);
    uint64_t end[8] = {0};
    float *got = tile_alloc(W, H), *want = tile_alloc(W, H);
    double t0 = bw_now();
    gpu_draw(cl, &s, &c, &t, &base, want);
    double one = bw_now() - t0;
    for (int f = 0; f < 3; f++) {
        size_t asked;
        devcache_frame_begin(dc);
        cached_draw(cl, dc, &s, &c, &base, end, &asked, got);
        assert_memory_equal(got, want, (size_t)W * H * 4 * sizeof *got);
    }
    struct devcache_stats st;
    devcache_get_stats(dc, &st);
    print_message("in-flight eviction: a picture takes %.3f s; %llu evictions, %llu waited "
                  "(%.3f s)\n", one, (unsigned long long)st.evictions,
                  (unsigned long long)st.waits, st.wait_seconds);
    assert_true(frac_alpha_above(want, (size_t)W * H, 0.02f) > 0.3);
    assert_true(st.evictions >= 3 * 8 - 3 - 2);
    /* on a CPU device a launch takes milliseconds and an upload
     * microseconds: evictions met launches still queued (a fast GPU may
     * finish first; the budget check above holds either way) */
    if (bwcl_is_cpu(cl))
        assert_true(st.waits > 0);
    assert_true(st.peak_bytes <= 3 * brick);
    devcache_destroy(dc);
    free(got);
    free(want);
    free(t.rgbl);
    set_free(&s);
    free(v.data);
}

/*
 * 16-bit data under a TF window 10 values wide (30000..30010, the rainbow
 * preset: opacity 0 to 1 across it): the kernel against the same sampled
 * integral in double with the exact TF (tf_eval, not the table).  The
 * volume rises 1.3 values a voxel along x, so the window spans 8 voxels.
 * Expected: every pixel within 2e-3 (the 4096-entry table over the TF's own
 * range puts 410 entries on each stored value; a table over the whole
 * 0..65535 would put the window inside one entry, and the picture would be
 * a step, which the partially transparent pixels counted below rule out).
 */
static void test_u16_narrow_window(void **state)
{
    (void)state;
    NEED_CL();
    enum { N = 16, PW = 40, PH = 32 };
    struct vol v;
    v.dims[0] = v.dims[1] = v.dims[2] = N;
    v.spacing[0] = v.spacing[1] = v.spacing[2] = 1.0;
    v.type = BW_U16;
    uint16_t *d16 = malloc((size_t)N * N * N * sizeof *d16);
    assert_non_null(d16);
    for (int z = 0; z < N; z++)
        for (int y = 0; y < N; y++)
            for (int x = 0; x < N; x++)
                d16[(z * N + y) * N + x] = (uint16_t)lround(29992 + 1.3 * x + 0.35 * y + 0.2 * z);
    v.data = d16;
    struct tf tf;
    assert_int_equal(tf_parse("rainbow", &tf), 0);
    tf_rescale(&tf, 30000, 30010);
    struct tf_table t;
    assert_int_equal(tf_table_build(&tf, BW_U16, 0, 65535, &t), 0);
    struct bset s;
    set_make(&s, &v, 8);
    struct cam c;
    double at[3] = {8, 8, 8}, eye[3] = {8 - 30.0, 8 - 21.0, 8 + 17.0}, vup[3] = {0, 0, 1};
    cam_look(&c, eye, at, vup, 0.33, PW, PH);
    bw_brick_params base;
    struct look lk = {0.4f, 0.4f, 1.0f};   /* dz 0.4, s0 1: ratio 0.4 |d| */
    params_base(&base, &c, &t, lk, 0, 0, PW, PH);
    float *g = tile_alloc(PW, PH);
    gpu_draw(ctx_for(BW_U16, 0), &s, &c, &t, &base, g);
    double worst = 0;
    int partial = 0;
    for (int j = 0; j < PH; j++)
        for (int i = 0; i < PW; i++) {
            double X = ((double)i + 0.5) * base.ndc_sx - base.ndc_ax;
            double Y = base.ndc_ay - ((double)j + 0.5) * base.ndc_sy;
            double d[3], tin = 0, tout = INFINITY, dd = 0;
            for (int a = 0; a < 3; a++) {
                d[a] = (double)base.dir[a] + X * base.right[a] + Y * base.up[a];
                dd += d[a] * d[a];
                double t1 = (0 - (double)base.eye[a]) / d[a], t2 = (N - (double)base.eye[a]) / d[a];
                tin = fmax(tin, fmin(t1, t2));
                tout = fmin(tout, fmax(t1, t2));
            }
            double acc[4] = {0, 0, 0, 0}, ratio = 0.4 * sqrt(dd);
            for (double k = ceil(tin / base.dz); tin < tout && k < ceil(tout / base.dz); k++) {
                double u[3], f[3];
                int i0[3];
                for (int a = 0; a < 3; a++) {
                    u[a] = (double)base.eye[a] + k * base.dz * d[a] - 0.5;
                    u[a] = fmin(fmax(u[a], 0.0), N - 1.0);
                    i0[a] = u[a] >= N - 1 ? N - 2 : (int)u[a];
                    f[a] = u[a] - i0[a];
                }
                double val = 0;
                for (int q = 0; q < 8; q++) {
                    int dx = q & 1, dy = q >> 1 & 1, dzq = q >> 2;
                    double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) *
                               (dzq ? f[2] : 1 - f[2]);
                    val += w * d16[((i0[2] + dzq) * N + i0[1] + dy) * N + i0[0] + dx];
                }
                double rgba[4];
                tf_eval(&tf, val, rgba);
                double a = -expm1(ratio * log1p(-fmin(rgba[3], 1.0 - 1e-12)));
                double w = (1 - acc[3]) * a;
                for (int cc = 0; cc < 3; cc++)
                    acc[cc] += w * rgba[cc];
                acc[3] += w;
            }
            const float *px = g + 4 * (j * PW + i);
            for (int cc = 0; cc < 4; cc++)
                worst = fmax(worst, fabs(px[cc] - acc[cc]));
            partial += acc[3] > 0.05 && acc[3] < 0.95;
        }
    print_message("u16 window 10 values wide: kernel vs float64 integral, max |diff| %.3g; "
                  "%d of %d pixels partially transparent\n", worst, partial, PW * PH);
    assert_true(worst <= 2e-3);
    assert_true(partial > PW * PH / 10);
    free(g);
    tf_table_free(&t);
    tf_free(&tf);
    set_free(&s);
    free(d16);
}

/* ------------------------------------------------------------------ */
/* Sample positions far from the volume corner                         */

/*
 * The kernel's probe mode (shared.h) reports the voxel position of a ray's
 * first, second and last sample in a brick; here they are checked against
 * float64 evaluations of the same camera ray, eye + k dz d, in bricks of
 * layouts far too large to store (only the layout: the bricks' voxels are
 * zeros).  Expected: every reported position within 1e-4 voxel of float64
 * (brick-local arithmetic is good to about 1e-5 whatever the distance);
 * the old form, (eye + (float)k dz d - origin) * inv_voxel in float from
 * the world origin, is off by up to ~4e-3 voxel there, which the host
 * emulation below prints and asserts, so the bound discriminates.  The
 * first index is exact up to the rounding of the float entry depth
 * (|t| 2^-24 / dz samples); consecutive samples are distinct (the second
 * sample sits dz |d| / voxel past the first, within 1%, at --sampling
 * 1000, where (float)k dz repeats values); neighbouring bricks along a ray
 * split its samples exactly (the last index + 1 of one is the first index
 * of the next).
 */
struct far_case {
    const char *what;
    int64_t dims[3];
    double spacing[3];
    int B;
    double eye[3], at[3];
    double tanx;
    int far_axis;           /* bricks g and g - 1 along this axis */
    double sampling;
    int need_shared;        /* rays must cross from one brick to the other */
};

static double far_old_form(const bw_brick_params *p, const double d[3], int k, int a)
{
    float df[3];
    for (int c = 0; c < 3; c++)
        df[c] = (float)d[c];
    float tt = (float)k * p->dz;
    return (double)((p->eye[a] - p->origin[a]) * p->inv_voxel[a] + tt * (df[a] * p->inv_voxel[a]));
}

static void far_positions(struct bwcl *cl, const struct far_case *fc, double *worst_new,
                          double *worst_old, int *compared)
{
    enum { W = 16, H = 16 };
    struct oct_layout lay;
    assert_int_equal(oct_layout_init(&lay, fc->dims, fc->spacing, fc->B), 0);
    int lev = lay.nlevels - 1;
    const struct oct_level *lv = &lay.level[lev];
    struct cam c;
    double vup[3] = {0.0, 0.0, 1.0};
    if (fabs(fc->eye[0] - fc->at[0]) < 1e-9 && fabs(fc->eye[1] - fc->at[1]) < 1e-9)
        vup[1] = 1.0, vup[2] = 0.0;
    cam_look(&c, fc->eye, fc->at, vup, fc->tanx, W, H);
    struct tf_table t = tf_const(4, 1.0f, 1.0f, 1.0f, -0.1f);
    struct bwcl_camera bc;
    for (int a = 0; a < 3; a++) {
        bc.eye[a] = c.eye[a];
        bc.dir[a] = c.dir[a];
        bc.right[a] = c.right[a];
        bc.up[a] = c.up[a];
    }
    bc.ndc_sx = 2.0 * c.tanx / W;
    bc.ndc_ax = c.tanx;
    bc.ndc_sy = 2.0 * c.tany / H;
    bc.ndc_ay = c.tany;
    double dz = fmin(fc->spacing[0], fmin(fc->spacing[1], fc->spacing[2])) / fc->sampling;
    assert_int_equal(bwcl_set_tf(cl, &t), 0);

    /* the far brick g (the one holding `at`) and its neighbour g - 1 along
     * far_axis, nearer the eye */
    int64_t g[2][3];
    for (int a = 0; a < 3; a++) {
        int64_t v = (int64_t)floor(fc->at[a] / fc->spacing[a] - 0.5);
        g[1][a] = v / (fc->B - 1) < lv->nbricks[a] ? v / (fc->B - 1) : lv->nbricks[a] - 1;
        g[0][a] = g[1][a] - (a == fc->far_axis);
    }
    int32_t kbeg[2][W * H], kend[2][W * H];
    double tbeg[2][W * H], tend[2][W * H];
    float *tile = tile_alloc(W, H);
    for (int bi = 0; bi < 2; bi++) {
        int64_t id = oct_brick_id(&lay, lev, g[bi]), v0[3], n[3];
        double lo[3], hi[3], origin[3];
        oct_brick_voxels(&lay, lev, g[bi], v0, n);
        oct_owner_box(&lay, id, lo, hi);
        bw_brick_params p;
        struct look lk = {(float)dz, 1.0f, 0.999f};
        params_base(&p, &c, &t, lk, 0, 0, W, H);
        for (int a = 0; a < 3; a++) {
            origin[a] = ((double)v0[a] + 0.5) * fc->spacing[a];
            p.owner_lo[a] = (float)lo[a];
            p.owner_hi[a] = (float)hi[a];
            p.origin[a] = (float)origin[a];
            p.inv_voxel[a] = (float)(1.0 / fc->spacing[a]);
            p.dims[a] = (int32_t)n[a];
        }
        bwcl_set_frame(&p, &bc, origin, fc->spacing, dz);
        size_t nvox = (size_t)(n[0] * n[1] * n[2]);
        void *zeros = calloc(nvox, bwcl__voxel_bytes(cl));
        assert_non_null(zeros);
        struct devbrick db;
        if (bwcl__brick_upload(cl, p.dims, zeros, NULL, &db) < 0)
            fail_msg("upload: %s", bw_errmsg());
        float first[W * H][3];
        for (int probe = 1; probe <= 3; probe++) {
            p.probe = probe;
            assert_int_equal(bwcl_tile_begin(cl, W, H), 0);
            if (bwcl_draw(cl, &db, &p) < 0)
                fail_msg("bwcl_draw: %s", bw_errmsg());
            assert_int_equal(bwcl_tile_read(cl, tile), 0);
            for (int j = 0; j < H; j++)
                for (int i = 0; i < W; i++) {
                    int pix = j * W + i;
                    const float *px = tile + 4 * pix;
                    double X = (i + 0.5) * bc.ndc_sx - bc.ndc_ax;
                    double Y = bc.ndc_ay - (j + 0.5) * bc.ndc_sy;
                    double d[3], tin = 0, tout = INFINITY;
                    for (int a = 0; a < 3; a++) {
                        d[a] = c.dir[a] + X * c.right[a] + Y * c.up[a];
                        double t1 = (lo[a] - c.eye[a]) / d[a], t2 = (hi[a] - c.eye[a]) / d[a];
                        tin = fmax(tin, fmin(t1, t2));
                        tout = fmin(tout, fmax(t1, t2));
                    }
                    int32_t k;
                    memcpy(&k, &px[3], sizeof k);
                    int reported = px[0] != 0.0f || px[1] != 0.0f || px[2] != 0.0f || k != 0;
                    if (probe == 1)
                        kbeg[bi][pix] = reported ? k : INT32_MIN;
                    if (probe == 3)
                        kend[bi][pix] = reported ? k : INT32_MIN;
                    tbeg[bi][pix] = tin;
                    tend[bi][pix] = tout;
                    /* rays grazing an edge may fall either way in float */
                    if (!(tout - tin > 4 * dz) || !reported)
                        continue;
                    double slack = 2.0 + ldexp(fabs(tout), -23) / dz;
                    if (probe == 1)
                        assert_true(fabs(k - ceil(tin / dz)) <= slack);
                    if (probe == 3) {
                        assert_true(fabs(k - ceil(tout / dz)) <= slack);
                        k -= 1;
                    }
                    double err = 0, old = 0;
                    for (int a = 0; a < 3; a++) {
                        double want = (c.eye[a] + ((double)k * dz) * d[a] - origin[a]) /
                                      fc->spacing[a];
                        err = fmax(err, fabs(px[a] - want));
                        old = fmax(old, fabs(far_old_form(&p, d, k, a) - want));
                    }
                    *worst_new = fmax(*worst_new, err);
                    *worst_old = fmax(*worst_old, old);
                    (*compared)++;
                    if (err > 1e-4)
                        fail_msg("%s brick %d probe %d pixel (%d, %d) k %d: off by %.3g voxel",
                                 fc->what, bi, probe, i, j, k, err);
                    if (probe == 1)
                        memcpy(first[pix], px, sizeof first[pix]);
                    if (probe == 2) {
                        /* the second sample: dz d / voxel past the first */
                        for (int a = 0; a < 3; a++) {
                            double want = dz * d[a] / fc->spacing[a];
                            double got = (double)px[a] - (double)first[pix][a];
                            if (fabs(want) > 1e-2 * dz)
                                assert_true(fabs(got - want) <= 0.01 * fabs(want) + 2e-6);
                        }
                    }
                }
        }
        bwcl__brick_release(&db);
        free(zeros);
    }
    /* the partition: where a ray leaves brick g - 1 through the face it
     * shares with brick g (float64), g - 1's end index is g's first */
    int shared = 0;
    for (int pix = 0; pix < W * H; pix++)
        for (int o = 0; o < 2; o++) {   /* o: the brick the ray leaves */
            double tf = tend[o][pix];
            if (kend[o][pix] == INT32_MIN || kbeg[1 - o][pix] == INT32_MIN ||
                !(tbeg[o][pix] < tf) || !(fabs(tbeg[1 - o][pix] - tf) <= 1e-9 * tf))
                continue;
            if (kend[o][pix] != kbeg[1 - o][pix])
                fail_msg("%s pixel %d: one brick ends before sample %d, the next starts at %d",
                         fc->what, pix, kend[o][pix], kbeg[1 - o][pix]);
            shared++;
        }
    print_message("%s: %d sample positions so far, %d rays cross both bricks\n", fc->what,
                  *compared, shared);
    if (fc->need_shared)
        assert_true(shared > 0);
    free(tile);
    free(t.rgbl);
}

static void test_far_sample_positions(void **state)
{
    (void)state;
    NEED_CL();
    static const struct far_case cases[] = {
        /* looking down the long axis from before the corner: t ~ 65500 */
        {"65536x64x64 from x=-40", {65536, 64, 64}, {1, 1, 1}, 64,
         {-40.0, 30.3, 47.9}, {65500.0, 33.0, 31.0}, 6e-4, 0, 1.0, 1},
        {"65536x64x64 from x=-40, sampling 1000", {65536, 64, 64}, {1, 1, 1}, 64,
         {-40.0, 30.3, 47.9}, {65500.0, 33.0, 31.0}, 6e-4, 0, 1000.0, 1},
        /* the eye just outside the far face, looking back in */
        {"65536x64x64 eye just outside x=65536", {65536, 64, 64}, {1, 1, 1}, 64,
         {65536.001, 31.7, 20.3}, {65430.0, 33.1, 30.2}, 0.9, 0, 4.0, 1},
        /* the eye inside a far brick */
        {"65536x64x64 eye inside a far brick", {65536, 64, 64}, {1, 1, 1}, 64,
         {65470.3, 20.2, 40.7}, {65530.0, 33.1, 30.2}, 0.8, 0, 2.0, 1},
        /* the eye exactly on the face between bricks 1038 and 1039 */
        {"65536x64x64 eye on a brick face", {65536, 64, 64}, {1, 1, 1}, 64,
         {65457.5, 20.25, 40.5}, {65490.0, 33.1, 30.2}, 0.8, 0, 2.0, 0},
        /* the whole layout of 34664 x 22043 x 23, far corner, t ~ 41000 */
        {"34664x22043x23 far corner", {34664, 22043, 23}, {1, 1, 3.5}, 64,
         {-30.0, -20.0, 160.0}, {34640.0, 22020.0, 40.0}, 1.2e-3, 0, 1.0, 1},
        {"34664x22043x23 far corner, sampling 64", {34664, 22043, 23}, {1, 1, 3.5}, 64,
         {-30.0, -20.0, 160.0}, {34640.0, 22020.0, 40.0}, 1.2e-3, 1, 64.0, 1},
    };
    struct bwcl *forms[3] = {ctx_for(BW_U16, 0), variant_ctx(BW_U16, 0, NULL),
                             G.img_ok ? ctx_for(BW_U16, 1) : NULL};
    static const char *names[3] = {"packet", "one-pixel buffer", "image"};
    for (int f = 0; f < 3; f++) {
        if (!forms[f])
            continue;
        double far_new = 0, far_old = 0;
        int compared = 0;
        for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
            double wn = 0, wo = 0;
            far_positions(forms[f], &cases[i], &wn, &wo, &compared);
            far_new = fmax(far_new, wn);
            if (cases[i].eye[0] < 0)   /* the eye far from the far bricks */
                far_old = fmax(far_old, wo);
        }
        print_message("%s kernel: %d sample positions, worst %.3g voxel from float64 "
                      "(the world-coordinate float form: %.3g)\n",
                      names[f], compared, far_new, far_old);
        assert_true(compared > 500);
        assert_true(far_new <= 1e-4);
        assert_true(far_old > 1e-3);
    }
    bwcl_destroy(forms[1]);
}

/* ------------------------------------------------------------------ */

static int setup(void **state)
{
    (void)state;
    struct bwcl_opts o = {0, BWCL_BUFFER, BW_U16};
    G.u16buf = bwcl_create(&o);
    if (!G.u16buf) {
        snprintf(G.why, sizeof G.why, "%s", bw_errmsg());
        if (strncmp(G.why, "no OpenCL", 9) == 0)
            return 0;   /* no platform or no device: skip every test */
        print_error("bwcl_create: %s\n", G.why);
        return -1;
    }
    o.voxel = BW_U8;
    G.u8buf = bwcl_create(&o);
    if (!G.u8buf) {
        print_error("bwcl_create: %s\n", bw_errmsg());
        return -1;
    }
    G.ok = 1;
    /* A device without (suitable) images skips the image variant only. */
    o.bricks = BWCL_IMAGE;
    G.u8img = bwcl_create(&o);
    if (G.u8img) {
        o.voxel = BW_U16;
        G.u16img = bwcl_create(&o);
    }
    if (!G.u8img || !G.u16img) {
        snprintf(G.img_why, sizeof G.img_why, "%s", bw_errmsg());
        if (!strstr(G.img_why, "image")) {
            print_error("bwcl_create: %s\n", G.img_why);
            return -1;
        }
        return 0;
    }
    G.img_ok = 1;
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    bwcl_destroy(G.u16buf);
    bwcl_destroy(G.u16img);
    bwcl_destroy(G.u8buf);
    bwcl_destroy(G.u8img);
    return 0;
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_kernel_matches_host),
        cmocka_unit_test(test_bricked_equals_monolithic),
        cmocka_unit_test(test_tiles_and_rects),
        cmocka_unit_test(test_image_equals_buffer),
        cmocka_unit_test(test_packet_kernel),
        cmocka_unit_test(test_colour_kernels),
        cmocka_unit_test(test_thin_volumes),
        cmocka_unit_test(test_ert),
        cmocka_unit_test(test_alpha_accuracy),
        cmocka_unit_test(test_one_pixel_tile),
        cmocka_unit_test(test_one_voxel_volume),
        cmocka_unit_test(test_axis_ray_on_face),
        cmocka_unit_test(test_looking_away),
        cmocka_unit_test(test_far_sample_positions),
        cmocka_unit_test(test_u16_narrow_window),
        cmocka_unit_test(test_empty_rect),
        cmocka_unit_test(test_draw_checks),
        cmocka_unit_test(test_create_errors),
        cmocka_unit_test(test_devcache_lru),
        cmocka_unit_test(test_devcache_sizes),
        cmocka_unit_test(test_devcache_scan_frames),
        cmocka_unit_test(test_devcache_inflight_eviction),
    };
    /* Set up once, before any test: no device is a failure, unless
     * BRICKWALL_NO_DEVICE=1 says this machine has none (exit 77: run.sh's
     * skip, itself a failure under CI). */
    if (setup(NULL) != 0) {
        teardown(NULL);
        return 1;
    }
    if (!G.ok) {
        const char *nd = getenv("BRICKWALL_NO_DEVICE");
        teardown(NULL);
        if (nd && strcmp(nd, "1") == 0) {
            printf("test_cl: %s\nSKIP: BRICKWALL_NO_DEVICE=1, no OpenCL device\n", G.why);
            return 77;
        }
        fprintf(stderr, "test_cl: FAIL: %s; install an OpenCL driver (make installs "
                        "pocl-opencl-icd), or set BRICKWALL_NO_DEVICE=1 on a machine "
                        "without one\n", G.why);
        return 1;
    }
    return cmocka_run_group_tests(tests, NULL, teardown);
}
