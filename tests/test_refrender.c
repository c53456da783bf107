/*
 * test_refrender.c - the float64 reference integrator against analytic
 * answers computed here: constant media (alpha = 1 - (1-a)^(L/s0) for a
 * chord of length L worked out from the box faces), misses, an eye inside the
 * volume, the midpoint sample positions, O(h^2) convergence, clamp-to-edge
 * and trilinear interpolation, store levels read back voxel for voxel, the
 * synthetic source and its range, and tile geometry (a wall of tiles is the
 * big canvas cut into pieces, bit for bit, whatever the thread count).
 */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "bricker.h"
#include "camera.h"
#include "octree.h"
#include "refrender.h"
#include "store.h"
#include "synthetic.h"
#include "tf.h"
#include "wall.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static char tmpdir[256];

/* |a - b| <= tol in double (cmocka's float assertion rounds to float). */
#define assert_near(a, b, tol) near_check((a), (b), (tol), #a, __LINE__)
static void near_check(double a, double b, double tol, const char *expr, int line)
{
    if (!(fabs(a - b) <= tol))
        fail_msg("line %d: %s = %.17g, want %.17g (tolerance %g)", line, expr, a, b, tol);
}

static int setup_dir(void **state)
{
    (void)state;
    snprintf(tmpdir, sizeof tmpdir, "/tmp/bw_test_refrender_XXXXXX");
    return mkdtemp(tmpdir) ? 0 : -1;
}

static int teardown_dir(void **state)
{
    (void)state;
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", tmpdir);
    return system(cmd) == 0 ? 0 : -1;
}

static uint32_t lcg(uint32_t *s) { return *s = *s * 1664525u + 1013904223u; }

/* ---- transfer functions built by hand (ParaView linear segments) ---- */

struct test_tf {
    struct tf tf;
    struct tf_rgb_point rgb[2];
    struct tf_alpha_point alpha[2];
};

/* Colour c0 -> c1 and opacity a0 -> a1, linear over x in [lo, hi]. */
static void make_tf(struct test_tf *t, double lo, double hi, const double c0[3],
                    const double c1[3], double a0, double a1)
{
    memset(t, 0, sizeof *t);
    snprintf(t->tf.name, sizeof t->tf.name, "test");
    t->tf.space = TF_RGB;
    t->rgb[0] = (struct tf_rgb_point){lo, c0[0], c0[1], c0[2]};
    t->rgb[1] = (struct tf_rgb_point){hi, c1[0], c1[1], c1[2]};
    t->alpha[0] = (struct tf_alpha_point){lo, a0, 0.5, 0.0};
    t->alpha[1] = (struct tf_alpha_point){hi, a1, 0.5, 0.0};
    t->tf.n_rgb = 2;
    t->tf.n_alpha = 2;
    t->tf.rgb = t->rgb;
    t->tf.alpha = t->alpha;
}

static void make_const_tf(struct test_tf *t, const double c[3], double a)
{
    make_tf(t, -1e6, 1e6, c, c, a, a);
}

/* ---- sources ---- */

static const int64_t cdims[3] = {8, 6, 5};
static const double cvox[3] = {1.0, 0.5, 2.0};   /* box 8 x 3 x 10, s0 = 0.5 */

static struct refsrc *const_grid(float value)
{
    size_t n = (size_t)(cdims[0] * cdims[1] * cdims[2]);
    float *v = malloc(n * sizeof *v);
    for (size_t i = 0; i < n; i++)
        v[i] = value;
    struct refsrc *s = refsrc_from_grid(cdims, cvox, NULL, v);
    free(v);
    assert_non_null(s);
    return s;
}

static double dist3(const double a[3], const double b[3])
{
    double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
    return sqrt(dx * dx + dy * dy + dz * dz);
}

/* A ray that enters the box at P and leaves at Q: eye = P - back*(Q-P),
 * d = scale*(Q-P). */
static void ray_through(const double P[3], const double Q[3], double back,
                        double scale, double eye[3], double d[3])
{
    for (int k = 0; k < 3; k++) {
        eye[k] = P[k] - back * (Q[k] - P[k]);
        d[k] = scale * (Q[k] - P[k]);
    }
}

static void expect_constant(const struct refsrc *src, const struct tf *tf,
                            const double eye[3], const double d[3], double chord,
                            double step, const double c[3], double a)
{
    double rgba[4], s0 = refsrc_s0(src);
    assert_int_equal(refrender_ray(src, tf, eye, d, s0, step, rgba), 0);
    double alpha = 1.0 - pow(1.0 - a, chord / s0);
    assert_near(rgba[3], alpha, 1e-9);
    for (int k = 0; k < 3; k++)
        assert_near(rgba[k], c[k] * alpha, 1e-9);
}

/* ---- (1) constant medium: exact for every step ---- */

static void test_constant_chords(void **state)
{
    (void)state;
    static const double c[3] = {0.2, 0.55, 0.9};
    static const double steps[] = {0.5 / 16, 0.5 / 3, 0.37, 1.0, 7.0, 40.0};
    static const struct {
        double P[3], Q[3];   /* entry and exit points on the box faces */
    } rays[] = {
        {{0, 1.3, 4.1}, {8, 1.3, 4.1}},        /* +x, axis-aligned */
        {{5.5, 3, 2.5}, {5.5, 0, 2.5}},        /* -y */
        {{0.25, 2.75, 0}, {0.25, 2.75, 10}},   /* +z, near an edge */
        {{0, 0.5, 1}, {8, 2.5, 9}},            /* oblique, x faces */
        {{8, 3, 10}, {0, 0, 0}},               /* the main diagonal */
        {{3, 0, 0.5}, {7, 3, 9.5}},            /* oblique, y faces */
    };
    struct test_tf t;
    struct refsrc *src = const_grid(0.3f);
    assert_near(refsrc_s0(src), 0.5, 0);

    for (size_t r = 0; r < sizeof rays / sizeof rays[0]; r++)
        for (size_t s = 0; s < sizeof steps / sizeof steps[0]; s++)
            for (int ai = 0; ai < 3; ai++) {
                static const double as[] = {0.15, 1e-7, 0.999};
                double eye[3], d[3];
                make_const_tf(&t, c, as[ai]);
                /* view_ray-like scaling and an arbitrary one */
                ray_through(rays[r].P, rays[r].Q, 0.75, 0.1 + 0.3 * (double)s, eye, d);
                expect_constant(src, &t.tf, eye, d, dist3(rays[r].P, rays[r].Q),
                                steps[s], c, as[ai]);
            }
    refsrc_free(src);
}

/* Opacity 1 saturates at the first sample; 0 leaves the ray empty. */
static void test_constant_extremes(void **state)
{
    (void)state;
    static const double c[3] = {0.5, 0.25, 1.0};
    double eye[3] = {-1, 1, 1}, d[3] = {1, 0, 0}, rgba[4];
    struct test_tf t;
    struct refsrc *src = const_grid(0.0f);
    make_const_tf(&t, c, 1.0);
    assert_int_equal(refrender_ray(src, &t.tf, eye, d, 0.5, 0.1, rgba), 0);
    for (int k = 0; k < 3; k++)
        assert_near(rgba[k], c[k], 1e-15);
    assert_near(rgba[3], 1.0, 0);
    make_const_tf(&t, c, 0.0);
    assert_int_equal(refrender_ray(src, &t.tf, eye, d, 0.5, 0.1, rgba), 0);
    for (int k = 0; k < 4; k++)
        assert_near(rgba[k], 0.0, 0);
    refsrc_free(src);
}

/* A constant store at every level: the chord law with s0 of the finest. */
static struct store *build_store(const char *name, const int64_t d[3], enum bw_type type,
                                 const double spacing[3], int brick, double map_lo,
                                 double map_hi, const uint16_t *vol);

static void test_constant_store_levels(void **state)
{
    (void)state;
    static const int64_t d[3] = {13, 9, 6};
    static const double sp[3] = {0.75, 1.0, 1.5};  /* box 9.75 x 9 x 9 */
    static const double c[3] = {0.8, 0.4, 0.1};
    size_t n = (size_t)(d[0] * d[1] * d[2]);
    uint16_t *vol = malloc(n * sizeof *vol);
    for (size_t i = 0; i < n; i++)
        vol[i] = 40000;
    struct store *st = build_store("const", d, BW_U16, sp, 4, -1.0, 3.0, vol);
    const struct oct_layout *lay = store_layout(st);
    struct test_tf t;
    make_const_tf(&t, c, 0.2);
    assert_true(lay->nlevels >= 3);
    for (int l = 0; l < lay->nlevels; l++) {
        struct refsrc *src = refsrc_from_store(st, l);
        double lo[3], hi[3], P[3] = {0, 2, 1}, Q[3] = {9.75, 7.5, 8}, eye[3], dir[3];
        assert_non_null(src);
        refsrc_box(src, lo, hi);
        assert_near(hi[0], 9.75, 0);
        assert_near(hi[1], 9.0, 0);
        assert_near(hi[2], 9.0, 0);
        assert_near(refsrc_s0(src), 0.75, 0);
        double p[3] = {3.3, 4.4, 5.5};
        assert_near(refsrc_sample(src, p), store_to_input(st, 40000), 1e-15);
        ray_through(P, Q, 0.5, 1.0 / 9.75, eye, dir);
        expect_constant(src, &t.tf, eye, dir, dist3(P, Q), 0.75 / 16, c, 0.2);
        refsrc_free(src);
    }
    free(vol);
    store_close(st);
}

/* ---- (2) misses ---- */

static void test_miss(void **state)
{
    (void)state;
    static const double c[3] = {1, 1, 1};
    static const struct { double eye[3], d[3]; } cases[] = {
        {{-1, 3.5, 5}, {1, 0, 0}},        /* passes above the y faces */
        {{-1, 1, -0.01}, {1, 0, 0}},      /* just below z = 0 */
        {{9, 1, 5}, {1, 0, 0}},           /* box behind the eye */
        {{-1, -1, -1}, {-1, -2, -3}},     /* pointing away */
        {{-1, 1, 5}, {1, 3, 0}},          /* crosses y = 3 before x = 0 */
        {{4, 1.5, 5}, {0, 0, 0}},         /* no direction at all */
    };
    struct test_tf t;
    struct refsrc *src = const_grid(0.5f);
    make_const_tf(&t, c, 0.5);
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        double rgba[4] = {9, 9, 9, 9};
        assert_int_equal(refrender_ray(src, &t.tf, cases[i].eye, cases[i].d, 0.5,
                                       0.01, rgba), 0);
        for (int k = 0; k < 4; k++)
            assert_near(rgba[k], 0.0, 0);
    }
    refsrc_free(src);
}

/* ---- (7) the eye inside the volume ---- */

static void test_eye_inside(void **state)
{
    (void)state;
    static const double c[3] = {0.3, 0.6, 0.9};
    static const struct { double d[3], chord; } cases[] = {
        {{1, 0, 0}, 5.5},                    /* to x = 8 */
        {{-2, 0, 0}, 2.5},                   /* to x = 0 */
        {{0, 0, -1}, 4.0},                   /* to z = 0 */
        {{0, 0.5, 0}, 1.5},                  /* to y = 3 */
        {{1, 1, 1}, 1.5 * 1.7320508075688772}, /* y = 3 first, at t = 1.5 */
    };
    double eye[3] = {2.5, 1.5, 4.0};
    struct test_tf t;
    struct refsrc *src = const_grid(0.5f);
    make_const_tf(&t, c, 0.07);
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
        expect_constant(src, &t.tf, eye, cases[i].d, cases[i].chord, 0.5 / 16, c, 0.07);
    refsrc_free(src);
}

/* ---- the midpoint rule: where the samples are ---- */

#define REC_MAX 256
struct recorder {
    int n;
    double p[REC_MAX][3];
};

static double record_fn(void *ctx, const double p[3])
{
    struct recorder *r = ctx;
    if (r->n < REC_MAX)
        memcpy(r->p[r->n], p, sizeof r->p[0]);
    r->n++;
    return 0.5;
}

static void test_midpoint_positions(void **state)
{
    (void)state;
    static const double c[3] = {1, 1, 1};
    static const double hi[3] = {4, 2, 3};
    static const struct { double eye[3], d[3], t0, t1, step; } cases[] = {
        {{-1, 1, 1.5}, {1, 0, 0}, 1, 5, 1.0},           /* 4 full pieces */
        {{-1, 1, 1.5}, {1, 0, 0}, 1, 5, 0.3},           /* 13 full + 0.1 */
        {{-1, 1, 1.5}, {1, 0, 0}, 1, 5, 7.0},           /* one piece of 4 */
        {{2, 1, 1.5}, {0, 0, 2}, 0, 0.75, 0.2},         /* eye inside: t0 = 0 */
        {{-2, -1, 1}, {2, 1, 0.25}, 1, 3, 0.25},        /* oblique */
    };
    struct recorder rec;
    struct test_tf t;
    make_const_tf(&t, c, 0.01);
    struct refsrc *src = refsrc_from_fn(record_fn, &rec, hi, 0.1);
    assert_non_null(src);
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        double rgba[4], len = cases[i].t1 - cases[i].t0, h = cases[i].step;
        int nfull = (int)floor(len / h + 1e-9);
        double rem = len - nfull * h;
        int want = nfull + (rem > 1e-9 ? 1 : 0);
        rec.n = 0;
        assert_int_equal(refrender_ray(src, &t.tf, cases[i].eye, cases[i].d, 0.1, h, rgba), 0);
        assert_int_equal(rec.n, want);
        for (int s = 0; s < want; s++) {
            double tm = s < nfull ? cases[i].t0 + (s + 0.5) * h
                                  : cases[i].t0 + nfull * h + 0.5 * rem;
            for (int k = 0; k < 3; k++)
                assert_near(rec.p[s][k], cases[i].eye[k] + tm * cases[i].d[k],
                                    1e-12);
        }
    }
    refsrc_free(src);
}

/* ---- (3) convergence: O(h^2) ---- */

static double smooth_fn(void *ctx, const double p[3])
{
    (void)ctx;
    return 0.5 + 0.3 * sin(0.7 * p[0] + 0.2) * cos(0.45 * p[2]) + 0.05 * p[1];
}

/* Successive differences at steps h, h/2, h/4, ... shrink by about 4. */
static void check_convergence(const struct refsrc *src, const struct tf *tf,
                              const double eye[3], const double d[3], double h0)
{
    double r[5][4], s0 = refsrc_s0(src);
    for (int i = 0; i < 5; i++)
        assert_int_equal(refrender_ray(src, tf, eye, d, s0, h0 / (double)(1 << i), r[i]), 0);
    for (int k = 0; k < 4; k++)
        for (int i = 0; i + 2 < 5; i++) {
            double d1 = r[i][k] - r[i + 1][k], d2 = r[i + 1][k] - r[i + 2][k];
            assert_true(fabs(d2) > 1e-14);
            double ratio = d1 / d2;
            if (!(ratio > 3.6 && ratio < 4.4))
                fail_msg("channel %d, steps %g/%g/%g: difference ratio %.4f, want ~4",
                         k, h0 / (1 << i), h0 / (2 << i), h0 / (4 << i), ratio);
        }
    /* Richardson: the error at h0/16 is about (r3 - r4)/3 -- small. */
    assert_true(fabs(r[3][3] - r[4][3]) / 3 < 1e-4);
}

static void test_convergence(void **state)
{
    (void)state;
    static const double hi[3] = {8, 3, 10};
    static const double c0[3] = {0.1, 0.2, 0.9}, c1[3] = {1.0, 0.6, 0.1};
    double P[3] = {0, 0.4, 1.2}, Q[3] = {8, 2.7, 9.1}, eye[3], d[3];
    struct test_tf t;
    make_tf(&t, 0.0, 1.0, c0, c1, 0.02, 0.3);
    struct refsrc *src = refsrc_from_fn(smooth_fn, NULL, hi, 0.5);
    assert_non_null(src);
    ray_through(P, Q, 0.5, 0.125, eye, d);
    check_convergence(src, &t.tf, eye, d, 0.5);
    refsrc_free(src);

    /* A grid holding a linear ramp in z: inside the centre range the field is
     * exactly linear, so a ray kept there converges cleanly too. */
    size_t n = (size_t)(cdims[0] * cdims[1] * cdims[2]);
    float *v = malloc(n * sizeof *v);
    for (int64_t k = 0; k < cdims[2]; k++)
        for (int64_t j = 0; j < cdims[1]; j++)
            for (int64_t i = 0; i < cdims[0]; i++)
                v[(k * cdims[1] + j) * cdims[0] + i] = (float)k / 4.0f;
    src = refsrc_from_grid(cdims, cvox, NULL, v);
    free(v);
    assert_non_null(src);
    double eye2[3] = {-2, 1.5, 1.4}, d2[3] = {1, 0.1, 0.75};  /* z 1.4 -> ... */
    /* enters x = 0 at t = 2 (z = 2.9), leaves y = 3 at t = 15 ... x = 8 first at
     * t = 10 (z = 8.9): z stays inside the centre range [1, 9]. */
    check_convergence(src, &t.tf, eye2, d2, 0.5);
    refsrc_free(src);
}

/* ---- (4) clamp to edge and (5) trilinear ---- */

static const int64_t rdims[3] = {5, 4, 3};
static const double rvox[3] = {1.0, 0.5, 2.0};

static float *random_values(uint32_t seed)
{
    size_t n = (size_t)(rdims[0] * rdims[1] * rdims[2]);
    float *v = malloc(n * sizeof *v);
    for (size_t i = 0; i < n; i++)
        v[i] = (float)(lcg(&seed) >> 20) / 64.0f;   /* exact in float */
    return v;
}

static double at(const float *v, int64_t i, int64_t j, int64_t k)
{
    return v[(k * rdims[1] + j) * rdims[0] + i];
}

/* Independent trilinear: sum over the 8 corners of the product weights. */
static double trilinear(const float *v, const double u[3])
{
    int64_t i0[3];
    double f[3], sum = 0;
    for (int a = 0; a < 3; a++) {
        double x = fmin(fmax(u[a], 0.0), (double)(rdims[a] - 1));
        i0[a] = (int64_t)x < rdims[a] - 1 ? (int64_t)x : rdims[a] - 2;
        f[a] = x - (double)i0[a];
    }
    for (int c = 0; c < 8; c++) {
        double w = 1;
        int64_t idx[3];
        for (int a = 0; a < 3; a++) {
            int bit = (c >> a) & 1;
            w *= bit ? f[a] : 1 - f[a];
            idx[a] = i0[a] + bit;
        }
        sum += w * at(v, idx[0], idx[1], idx[2]);
    }
    return sum;
}

static void test_clamp_to_edge(void **state)
{
    (void)state;
    float *v = random_values(7);
    struct refsrc *src = refsrc_from_grid(rdims, rvox, NULL, v);
    assert_non_null(src);
    static const double fr[] = {0.0, 0.1, 0.25, 0.4999, 0.5};  /* of a voxel */
    for (size_t f = 0; f < sizeof fr / sizeof fr[0]; f++)
        for (int64_t j = 0; j < rdims[1]; j++)
            for (int64_t k = 0; k < rdims[2]; k++) {
                /* x faces, y and z at centres */
                double p[3] = {fr[f] * rvox[0], (j + 0.5) * rvox[1], (k + 0.5) * rvox[2]};
                assert_near(refsrc_sample(src, p), at(v, 0, j, k), 0);
                p[0] = 5.0 - fr[f] * rvox[0];
                assert_near(refsrc_sample(src, p), at(v, 4, j, k), 0);
            }
    /* corners: within half a voxel on every axis */
    for (size_t f = 0; f < sizeof fr / sizeof fr[0]; f++) {
        double p[3] = {fr[f] * 1.0, fr[f] * 0.5, fr[f] * 2.0};
        assert_near(refsrc_sample(src, p), at(v, 0, 0, 0), 0);
        double q[3] = {5 - fr[f] * 1.0, 2 - fr[f] * 0.5, 6 - fr[f] * 2.0};
        assert_near(refsrc_sample(src, q), at(v, 4, 3, 2), 0);
    }
    /* near a face but not at a centre: interpolates along the face */
    double p[3] = {1.7, 0.1, 2.9};
    double u[3] = {1.7 - 0.5, 0.0, 2.9 / 2.0 - 0.5};
    assert_near(refsrc_sample(src, p), trilinear(v, u), 1e-12);
    refsrc_free(src);
    free(v);
}

static void test_trilinear(void **state)
{
    (void)state;
    static const double vox2[3] = {0.3, 0.7, 1.1};   /* not dyadic */
    float *v = random_values(11);
    for (int g = 0; g < 2; g++) {
        const double *w = g ? vox2 : rvox;
        struct refsrc *src = refsrc_from_grid(rdims, w, NULL, v);
        double tol = g ? 1e-12 : 0;
        assert_non_null(src);
        for (int64_t k = 0; k < rdims[2]; k++)
            for (int64_t j = 0; j < rdims[1]; j++)
                for (int64_t i = 0; i < rdims[0]; i++) {
                    double p[3] = {(i + 0.5) * w[0], (j + 0.5) * w[1], (k + 0.5) * w[2]};
                    assert_near(refsrc_sample(src, p), at(v, i, j, k), tol * 64);
                    /* midpoints along each axis: the mean of the two */
                    if (i + 1 < rdims[0]) {
                        double q[3] = {(i + 1.0) * w[0], p[1], p[2]};
                        assert_near(refsrc_sample(src, q),
                                            0.5 * (at(v, i, j, k) + at(v, i + 1, j, k)),
                                            tol * 64);
                    }
                    if (j + 1 < rdims[1]) {
                        double q[3] = {p[0], (j + 1.0) * w[1], p[2]};
                        assert_near(refsrc_sample(src, q),
                                            0.5 * (at(v, i, j, k) + at(v, i, j + 1, k)),
                                            tol * 64);
                    }
                    if (k + 1 < rdims[2]) {
                        double q[3] = {p[0], p[1], (k + 1.0) * w[2]};
                        assert_near(refsrc_sample(src, q),
                                            0.5 * (at(v, i, j, k) + at(v, i, j, k + 1)),
                                            tol * 64);
                    }
                    /* cell centre: the mean of its 8 corners */
                    if (i + 1 < rdims[0] && j + 1 < rdims[1] && k + 1 < rdims[2]) {
                        double q[3] = {(i + 1.0) * w[0], (j + 1.0) * w[1], (k + 1.0) * w[2]};
                        double m = 0;
                        for (int c = 0; c < 8; c++)
                            m += at(v, i + (c & 1), j + (c >> 1 & 1), k + (c >> 2 & 1));
                        assert_near(refsrc_sample(src, q), m / 8, 1e-12 * 64);
                    }
                }
        /* arbitrary points against the independent formula */
        uint32_t seed = 5;
        for (int r = 0; r < 200; r++) {
            double p[3], u[3];
            for (int a = 0; a < 3; a++) {
                p[a] = (double)(lcg(&seed) >> 8) / 16777216.0 * (double)rdims[a] * w[a];
                u[a] = p[a] / w[a] - 0.5;
            }
            assert_near(refsrc_sample(src, p), trilinear(v, u), 1e-12 * 64);
        }
        refsrc_free(src);
    }
    free(v);
}

/* ---- store levels ---- */

static struct store *build_store(const char *name, const int64_t d[3], enum bw_type type,
                                 const double spacing[3], int brick, double map_lo,
                                 double map_hi, const uint16_t *vol)
{
    char dir[400];
    struct store_meta m;
    size_t plane = (size_t)(d[0] * d[1]);
    int vsize = (int)bw_type_size(type);
    unsigned char *slice = malloc(plane * (size_t)vsize);
    snprintf(dir, sizeof dir, "%s/%s", tmpdir, name);
    memset(&m, 0, sizeof m);
    memcpy(m.dims, d, sizeof m.dims);
    memcpy(m.spacing, spacing, sizeof m.spacing);
    m.brick = brick;
    m.type = type;
    m.input_type = BW_F32;
    m.map_lo = map_lo;
    m.map_hi = map_hi;
    m.nshards = 2;
    struct store_writer *w = store_writer_create(dir, &m, 256, 1);
    assert_non_null(w);
    struct bricker *b = bricker_create(w, type, 1);
    assert_non_null(b);
    for (int64_t z = 0; z < d[2]; z++) {
        for (size_t i = 0; i < plane; i++) {
            uint16_t val = vol[(size_t)z * plane + i];
            if (vsize == 1)
                slice[i] = (unsigned char)val;
            else
                memcpy(slice + 2 * i, &val, 2);
        }
        assert_int_equal(bricker_slice(b, slice), 0);
    }
    assert_int_equal(bricker_finish(b), 0);
    bricker_destroy(b);
    free(slice);
    assert_int_equal(store_writer_commit(w, "{\"test\":true}"), 0);
    struct store *s = store_open(dir);
    if (!s)
        fail_msg("store_open: %s", bw_errmsg());
    return s;
}

/* Every voxel of every level, read here brick by brick, is the source's value
 * at that voxel's centre. */
static void check_store_levels(enum bw_type type, int brick)
{
    static const int64_t d[3] = {11, 7, 9};
    static const double sp[3] = {0.5, 1.0, 0.25};
    size_t n = (size_t)(d[0] * d[1] * d[2]);
    uint16_t *vol = malloc(n * sizeof *vol);
    uint32_t seed = 99;
    for (size_t i = 0; i < n; i++)
        vol[i] = (uint16_t)(lcg(&seed) >> (type == BW_U8 ? 24 : 16));
    struct store *st = build_store(type == BW_U8 ? "lv8" : "lv16", d, type, sp, brick,
                                   -2.0, 6.0, vol);
    const struct oct_layout *lay = store_layout(st);
    int vsize = (int)bw_type_size(type);
    unsigned char *buf = malloc((size_t)brick * brick * brick * 2);

    /* the finest level against the volume itself */
    struct refsrc *src = refsrc_from_store(st, lay->nlevels - 1);
    assert_non_null(src);
    assert_near(refsrc_s0(src), 0.25, 0);
    for (int64_t k = 0; k < d[2]; k++)
        for (int64_t j = 0; j < d[1]; j++)
            for (int64_t i = 0; i < d[0]; i++) {
                double p[3] = {(i + 0.5) * sp[0], (j + 0.5) * sp[1], (k + 0.5) * sp[2]};
                double want = -2.0 + vol[(k * d[1] + j) * d[0] + i] /
                                         (type == BW_U8 ? 255.0 : 65535.0) * 8.0;
                assert_near(refsrc_sample(src, p), want, 1e-14);
            }
    refsrc_free(src);

    /* every level against its bricks */
    for (int l = 0; l < lay->nlevels; l++) {
        double w[3];
        const struct oct_level *lv = &lay->level[l];
        assert_non_null(src = refsrc_from_store(st, l));
        oct_level_voxel_size(lay, l, w);
        for (int64_t b = 0; b < lv->count; b++) {
            int64_t id = lv->first + b, g[3], v0[3], c[3];
            int lev;
            assert_int_equal(store_read_brick(st, id, buf, (size_t)brick * brick * brick * 2), 0);
            oct_brick_coords(lay, id, &lev, g);
            oct_brick_voxels(lay, lev, g, v0, c);
            for (int64_t z = 0, q = 0; z < c[2]; z++)
                for (int64_t y = 0; y < c[1]; y++)
                    for (int64_t x = 0; x < c[0]; x++, q++) {
                        unsigned sv = vsize == 1 ? buf[q] : (unsigned)(buf[2 * q] | buf[2 * q + 1] << 8);
                        double p[3] = {(v0[0] + x + 0.5) * w[0], (v0[1] + y + 0.5) * w[1],
                                       (v0[2] + z + 0.5) * w[2]};
                        assert_near(refsrc_sample(src, p), store_to_input(st, sv), 0);
                    }
        }
        refsrc_free(src);
    }
    /* a level that does not exist */
    assert_null(refsrc_from_store(st, lay->nlevels));
    assert_non_null(strstr(bw_errmsg(), "level"));
    assert_null(refsrc_from_store(st, -1));
    free(buf);
    free(vol);
    store_close(st);
}

static void test_store_levels_u16(void **state) { (void)state; check_store_levels(BW_U16, 4); }
static void test_store_levels_u8(void **state) { (void)state; check_store_levels(BW_U8, 5); }

/* ---- the synthetic source ---- */

static void test_synthetic(void **state)
{
    (void)state;
    struct synth sy;
    double lo[3], hi[3], vlo, vhi;
    assert_int_equal(synth_parse("gradient:8,6,5", &sy), 0);
    struct refsrc *src = refsrc_from_synth(&sy);
    assert_non_null(src);
    refsrc_box(src, lo, hi);
    assert_near(hi[0], 8, 0);
    assert_near(hi[1], 6, 0);
    assert_near(hi[2], 5, 0);
    assert_near(lo[2], 0, 0);
    assert_near(refsrc_s0(src), 1.0, 0);
    /* voxel k's centre holds 65535*k/4; halfway between two the mean */
    for (int k = 0; k < 5; k++) {
        double p[3] = {3.3, 2.2, k + 0.5};
        assert_near(refsrc_sample(src, p), 65535.0 * k / 4.0, 1e-9);
        if (k < 4) {
            p[2] = k + 1.0;
            assert_near(refsrc_sample(src, p), 65535.0 * (k + 0.5) / 4.0, 1e-9);
        }
    }
    refsrc_free(src);
    assert_int_equal(refrender_synth_range(&sy, 2, &vlo, &vhi), 0);
    assert_near(vlo, 0.0, 0);
    assert_near(vhi, 65535.0, 0);

    /* the demo and Marschner-Lobb: the range is that of synth_voxel, mapped */
    static const char *specs[] = {"demo:12,10,9", "ml:9"};
    for (int s = 0; s < 2; s++) {
        unsigned mn = 65535, mx = 0;
        assert_int_equal(synth_parse(specs[s], &sy), 0);
        for (int64_t k = 0; k < sy.dims[2]; k++)
            for (int64_t j = 0; j < sy.dims[1]; j++)
                for (int64_t i = 0; i < sy.dims[0]; i++) {
                    unsigned v = synth_voxel(&sy, i, j, k);
                    mn = v < mn ? v : mn;
                    mx = v > mx ? v : mx;
                }
        for (int th = 1; th <= 3; th++) {
            assert_int_equal(refrender_synth_range(&sy, th, &vlo, &vhi), 0);
            assert_near(vlo, sy.map_lo + mn / 65535.0 * (sy.map_hi - sy.map_lo), 1e-15);
            assert_near(vhi, sy.map_lo + mx / 65535.0 * (sy.map_hi - sy.map_lo), 1e-15);
        }
        assert_true(mx > mn);
    }
    /* ML at its centre: the formula, evaluated at p = box centre */
    assert_int_equal(synth_parse("ml:9", &sy), 0);
    src = refsrc_from_synth(&sy);
    double p[3] = {4.5, 4.5, 4.5}, q[3] = {0.5, 0.5, 0.5};
    assert_near(refsrc_sample(src, p), synth_eval(&sy, q), 0);
    refsrc_free(src);
}

/* ---- (6) tile geometry ---- */

static void render(const struct refsrc *src, const struct tf *tf, const struct view *v,
                   int64_t x0, int64_t y0, int w, int h, int threads, float *out)
{
    double s0 = refsrc_s0(src);
    assert_int_equal(refrender_tile(src, tf, v, x0, y0, w, h, s0, s0 / 4, threads, out), 0);
}

static void check_wall(const struct wall *wl, const struct refsrc *src, const struct tf *tf)
{
    int64_t W = wall_canvas_w(wl), H = wall_canvas_h(wl);
    double lo[3], hi[3];
    struct camera cam;
    struct view v;
    refsrc_box(src, lo, hi);
    assert_int_equal(camera_parse("orbit:azimuth=35,elevation=25,distance=1.2", &cam), 0);
    assert_int_equal(camera_view(&cam, lo, hi, 0, 1, 0, W, H, &v), 0);
    float *big = malloc((size_t)(W * H * 4) * sizeof *big);
    float *tile = malloc((size_t)(wl->tile_w * wl->tile_h * 4) * sizeof *tile);
    render(src, tf, &v, 0, 0, (int)W, (int)H, 2, big);
    /* something was drawn, and something was not */
    int covered = 0, empty = 0;
    for (int64_t i = 0; i < W * H; i++) {
        covered += big[4 * i + 3] > 0.01f;
        empty += big[4 * i + 3] == 0.0f;
    }
    assert_true(covered > 0);
    assert_true(empty > 0);
    for (int r = 0; r < wl->rows; r++)
        for (int c = 0; c < wl->cols; c++) {
            int64_t x0, y0;
            wall_tile_origin(wl, c, r, &x0, &y0);
            render(src, tf, &v, x0, y0, wl->tile_w, wl->tile_h, 1 + (r * wl->cols + c) % 3, tile);
            for (int y = 0; y < wl->tile_h; y++)
                assert_memory_equal(tile + 4 * (size_t)y * wl->tile_w,
                                    big + 4 * ((size_t)(y0 + y) * (size_t)W + (size_t)x0),
                                    4 * sizeof(float) * (size_t)wl->tile_w);
        }
    /* a pixel is its ray through the pixel centre */
    static const int px[][2] = {{0, 0}, {5, 7}, {17, 3}};
    for (size_t i = 0; i < sizeof px / sizeof px[0]; i++) {
        double d[3], rgba[4], s0 = refsrc_s0(src);
        int64_t x = px[i][0] % W, y = px[i][1] % H;
        view_ray(&v, x + 0.5, y + 0.5, d);
        assert_int_equal(refrender_ray(src, tf, v.eye, d, s0, s0 / 4, rgba), 0);
        for (int k = 0; k < 4; k++)
            assert_true(big[4 * (y * W + x) + k] == (float)rgba[k]);
    }
    free(big);
    free(tile);
}

static void test_tile_geometry(void **state)
{
    (void)state;
    static const double c0[3] = {0.1, 0.2, 0.9}, c1[3] = {1.0, 0.6, 0.1};
    struct test_tf t;
    struct wall w2 = {"test", 2, 2, 16, 12, 0, 0, 0.0, 0, NULL};
    struct wall wm = {"mull", 3, 2, 10, 9, 4, 3, 0.0, 0, NULL};
    make_tf(&t, 0.0, 1.0, c0, c1, 0.05, 0.4);
    float *v = random_values(3);
    struct refsrc *src = refsrc_from_grid(rdims, rvox, NULL, v);
    assert_non_null(src);
    check_wall(&w2, src, &t.tf);
    check_wall(&wm, src, &t.tf);
    refsrc_free(src);
    free(v);
}

/* A camera looking away draws nothing. */
static void test_tile_empty(void **state)
{
    (void)state;
    static const double c[3] = {1, 1, 1};
    struct test_tf t;
    struct view v;
    struct camera cam = {0};
    double lo[3], hi[3];
    float out[8 * 6 * 4];
    make_const_tf(&t, c, 0.5);
    struct refsrc *src = const_grid(0.5f);
    refsrc_box(src, lo, hi);
    cam.position[0] = 20; cam.position[1] = 1.5; cam.position[2] = 5;
    cam.focal_point[0] = 40; cam.focal_point[1] = 1.5; cam.focal_point[2] = 5;
    cam.view_up[2] = 1;
    assert_int_equal(camera_view(&cam, lo, hi, 0, 1, 0, 8, 6, &v), 0);
    memset(out, 0xff, sizeof out);
    assert_int_equal(refrender_tile(src, &t.tf, &v, 0, 0, 8, 6, 0.5, 0.05, 0, out), 0);
    for (size_t i = 0; i < sizeof out / sizeof out[0]; i++)
        assert_true(out[i] == 0.0f);
    refsrc_free(src);
}

/* ---- bad arguments ---- */

static void test_bad_args(void **state)
{
    (void)state;
    static const double c[3] = {1, 1, 1};
    static const double bad[] = {0.0, -1.0, NAN, INFINITY};
    double eye[3] = {-1, 1, 1}, d[3] = {1, 0, 0}, rgba[4];
    float out[4];
    struct test_tf t;
    struct view v;
    struct camera cam;
    double lo[3], hi[3];
    make_const_tf(&t, c, 0.5);
    struct refsrc *src = const_grid(0.5f);
    refsrc_box(src, lo, hi);
    assert_int_equal(camera_parse("orbit", &cam), 0);
    assert_int_equal(camera_view(&cam, lo, hi, 0, 1, 0, 1, 1, &v), 0);
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        assert_int_equal(refrender_ray(src, &t.tf, eye, d, 0.5, bad[i], rgba), -BW_EARG);
        assert_int_equal(refrender_ray(src, &t.tf, eye, d, bad[i], 0.1, rgba), -BW_EARG);
        assert_int_equal(refrender_tile(src, &t.tf, &v, 0, 0, 1, 1, 0.5, bad[i], 1, out),
                         -BW_EARG);
    }
    assert_int_equal(refrender_tile(src, &t.tf, &v, 0, 0, 0, 1, 0.5, 0.1, 1, out), -BW_EARG);
    /* far too many samples */
    assert_int_equal(refrender_ray(src, &t.tf, eye, d, 0.5, 1e-13, rgba), -BW_ERANGE);
    assert_int_equal(refrender_tile(src, &t.tf, &v, 0, 0, 1, 1, 0.5, 1e-13, 2, out), -BW_ERANGE);
    assert_non_null(strstr(bw_errmsg(), "samples"));
    refsrc_free(src);

    static const int64_t dz[3] = {4, 0, 4};
    static const double vb[3] = {1, 0, 1}, v1[3] = {1, 1, 1}, hb[3] = {1, -1, 1};
    float vals[16] = {0};
    assert_null(refsrc_from_grid(dz, v1, NULL, vals));
    assert_null(refsrc_from_grid(cdims, vb, NULL, vals));
    assert_null(refsrc_from_fn(smooth_fn, NULL, hb, 1.0));
    assert_null(refsrc_from_fn(smooth_fn, NULL, v1, 0.0));
    refsrc_free(NULL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_constant_chords),
        cmocka_unit_test(test_constant_extremes),
        cmocka_unit_test(test_constant_store_levels),
        cmocka_unit_test(test_miss),
        cmocka_unit_test(test_eye_inside),
        cmocka_unit_test(test_midpoint_positions),
        cmocka_unit_test(test_convergence),
        cmocka_unit_test(test_clamp_to_edge),
        cmocka_unit_test(test_trilinear),
        cmocka_unit_test(test_store_levels_u16),
        cmocka_unit_test(test_store_levels_u8),
        cmocka_unit_test(test_synthetic),
        cmocka_unit_test(test_tile_geometry),
        cmocka_unit_test(test_tile_empty),
        cmocka_unit_test(test_bad_args),
    };
    return cmocka_run_group_tests(tests, setup_dir, teardown_dir);
}
