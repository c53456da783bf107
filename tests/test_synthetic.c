/*
 * test_synthetic.c - synthetic volumes: spec parsing, the gradient's exact
 * voxel values, Marschner-Lobb against the formula written out here, the
 * demo scene's range and structure, and slices delivered by vol_read_slices.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "synthetic.h"
#include "volume.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const double PI = 3.14159265358979323846;

/* ---- parsing ---- */

static void test_parse_good(void **state)
{
    static const struct {
        const char *spec;
        enum synth_kind kind;
        int64_t x, y, z;
        enum bw_type type;
        double hi;
    } cases[] = {
        {"gradient:64", SYNTH_GRADIENT, 64, 64, 64, BW_U16, 65535},
        {"gradient:1", SYNTH_GRADIENT, 1, 1, 1, BW_U16, 65535},
        {"gradient:7,300,5", SYNTH_GRADIENT, 7, 300, 5, BW_U16, 65535},
        {"marschner-lobb:41", SYNTH_MARSCHNER_LOBB, 41, 41, 41, BW_F32, 1},
        {"ml:41,42,43", SYNTH_MARSCHNER_LOBB, 41, 42, 43, BW_F32, 1},
        {"demo:128", SYNTH_DEMO, 128, 128, 128, BW_U16, 65535},
        {"demo:1,2,3", SYNTH_DEMO, 1, 2, 3, BW_U16, 65535},
        {"gradient:2097152,2097152,2097151", SYNTH_GRADIENT, 2097152, 2097152,
         2097151, BW_U16, 65535},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct synth s;
        assert_int_equal(synth_parse(cases[i].spec, &s), 0);
        assert_int_equal(s.kind, cases[i].kind);
        assert_int_equal(s.dims[0], cases[i].x);
        assert_int_equal(s.dims[1], cases[i].y);
        assert_int_equal(s.dims[2], cases[i].z);
        assert_int_equal(s.input_type, cases[i].type);
        assert_true(s.map_lo == 0.0);
        assert_true(s.map_hi == cases[i].hi);
        assert_true(s.fm == 6.0);
        assert_true(s.alpha == 0.25);
    }
}

static void test_parse_bad(void **state)
{
    static const struct { const char *spec, *expect; } cases[] = {
        {"foo:12", "synthetic 'foo:12': unknown name 'foo' (gradient, "
                   "marschner-lobb, demo, ramp)"},
        {"", "unknown name ''"},
        {"gradient", "missing size"},
        {"gradient:", "size '' is not an integer >= 1"},
        {"gradient:0", "size '0' is not an integer >= 1"},
        {"gradient:-3", "size '-3'"},
        {"gradient:+3", "size '+3'"},
        {"gradient:12a", "size '12a'"},
        {"gradient: 12", "size ' 12'"},
        {"gradient:1,2", "not 2"},
        {"gradient:1,,2", "size ''"},
        {"gradient:1,2,3,4", "more than 3 sizes"},
        {"gradient:4,4,0", "size '0'"},
        {"gradient:99999999999999999999", "too large"},
        {"demo:3000000,3000000,3000000", "overflow"},
        {"demo:4294967296", "overflow"},
        {"gradientx:4", "unknown name 'gradientx'"},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct synth s;
        bw_errclear();
        assert_int_equal(synth_parse(cases[i].spec, &s), -BW_EARG);
        if (strstr(bw_errmsg(), cases[i].expect) == NULL ||
            strstr(bw_errmsg(), cases[i].spec) == NULL)
            fail_msg("spec '%s': message '%s' lacks '%s'", cases[i].spec,
                     bw_errmsg(), cases[i].expect);
    }
    assert_int_equal(synth_parse(NULL, &(struct synth){0}), -BW_EARG);
}

/* ---- gradient ---- */

static void test_gradient_voxels(void **state)
{
    static const struct { int64_t nz, k; uint16_t v; } cases[] = {
        {1, 0, 0},
        {2, 0, 0}, {2, 1, 65535},
        {3, 1, 32768},          /* 32767.5 rounds up */
        {5, 0, 0}, {5, 2, 32768}, {5, 4, 65535}, {5, 1, 16384}, /* 16383.75 */
        {256, 0, 0}, {256, 128, 32896}, {256, 255, 65535}, /* 65535/255 = 257 */
        {1024, 1023, 65535}, {1024, 511, 32735}, /* 32735.96... */
        {65536, 1, 1}, {65536, 32768, 32768},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct synth s;
        char spec[64];
        snprintf(spec, sizeof spec, "gradient:3,2,%lld", (long long)cases[i].nz);
        assert_int_equal(synth_parse(spec, &s), 0);
        for (int64_t j = 0; j < 2; j++)
            for (int64_t x = 0; x < 3; x++)
                assert_int_equal(synth_voxel(&s, x, j, cases[i].k), cases[i].v);
    }
}

static void test_gradient_eval(void **state)
{
    struct synth s;
    (void)state;
    assert_int_equal(synth_parse("gradient:4,4,5", &s), 0);
    /* Through the voxel values at voxel centres, clamped outside. */
    for (int k = 0; k < 5; k++) {
        double p[3] = {0.3, 0.7, (k + 0.5) / 5.0};
        assert_true(fabs(synth_eval(&s, p) - 65535.0 * k / 4.0) < 1e-7);
    }
    assert_true(synth_eval(&s, (double[3]){0.5, 0.5, 0.0}) == 0.0);
    assert_true(synth_eval(&s, (double[3]){0.5, 0.5, 1.0}) == 65535.0);
    assert_true(fabs(synth_eval(&s, (double[3]){0, 0, 0.5}) - 32767.5) < 1e-7);
    assert_int_equal(synth_parse("gradient:4,4,1", &s), 0);
    assert_true(synth_eval(&s, (double[3]){0.5, 0.5, 0.5}) == 0.0);
}

/* ---- Marschner-Lobb ---- */

/* The paper's formula, written out independently of synthetic.c. */
static double ml_reference(double x, double y, double z)
{
    const double fm = 6.0, alpha = 0.25;
    double r = hypot(x, y);
    double rho_r = cos(2.0 * PI * fm * cos(PI * r / 2.0));
    return (1.0 - sin(PI * z / 2.0) + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha));
}

static void test_ml_values(void **state)
{
    static const struct { double p[3], v; } known[] = {
        {{0.5, 0.5, 0.5}, 0.6},   /* r = 0: rho_r = cos(12 pi) = 1 */
        {{0.5, 0.5, 1.0}, 0.2},   /* z = 1: the z term is 0 */
        {{0.5, 0.5, 0.0}, 1.0},   /* z = -1: the z term is 2 */
        {{1.0, 0.5, 0.5}, 0.6},   /* r = 1: cos(pi/2) = 0, rho_r = 1 */
    };
    struct synth s;
    (void)state;
    assert_int_equal(synth_parse("marschner-lobb:41", &s), 0);
    for (size_t i = 0; i < sizeof known / sizeof known[0]; i++)
        assert_true(fabs(synth_eval(&s, known[i].p) - known[i].v) < 1e-12);
    /* Corners, edges and arbitrary points against the reference. */
    for (int a = 0; a <= 4; a++)
        for (int b = 0; b <= 4; b++)
            for (int c = 0; c <= 4; c++) {
                double p[3] = {a / 4.0, b / 4.0, c / 4.0 * 0.9 + 0.03};
                double want = ml_reference(2 * p[0] - 1, 2 * p[1] - 1, 2 * p[2] - 1);
                assert_true(fabs(synth_eval(&s, p) - want) < 1e-12);
                assert_true(want >= 0.0 && want <= 1.0);
            }
}

static void test_voxel_matches_eval(void **state)
{
    static const char *const specs[] = {
        "gradient:9,7,5", "marschner-lobb:9,7,5", "ml:1,1,1", "demo:9,7,5",
        "demo:1,1,1", "gradient:3,3,1", "ramp:16,8,4", "ramp:9,7,5", "ramp:1,1,1",
    };
    (void)state;
    for (size_t n = 0; n < sizeof specs / sizeof specs[0]; n++) {
        struct synth s;
        assert_int_equal(synth_parse(specs[n], &s), 0);
        for (int64_t k = 0; k < s.dims[2]; k++)
            for (int64_t j = 0; j < s.dims[1]; j++)
                for (int64_t i = 0; i < s.dims[0]; i++) {
                    double p[3] = {(i + 0.5) / s.dims[0], (j + 0.5) / s.dims[1],
                                   (k + 0.5) / s.dims[2]};
                    double t = (synth_eval(&s, p) - s.map_lo) /
                               (s.map_hi - s.map_lo);
                    double want = round(fmin(fmax(t, 0.0), 1.0) * 65535.0);
                    if (synth_voxel(&s, i, j, k) != (uint16_t)want)
                        fail_msg("%s voxel %lld,%lld,%lld: %u, eval gives %.3f",
                                 specs[n], (long long)i, (long long)j, (long long)k,
                                 synth_voxel(&s, i, j, k), t * 65535.0);
                }
    }
}

/* ---- ramp ---- */

/* At power-of-two sizes every voxel is an exact integer, and each 2x2x2
 * mean of ramp:2X,2Y,2Z is voxel (i,j,k) of ramp:X,Y,Z: what lets a coarse
 * level of a big store equal a small store (perf/big.sh). */
static void test_ramp_means(void **state)
{
    static const int64_t sizes[][3] = {{64, 32, 16}, {8, 8, 8}, {2, 4, 2}, {8192, 2, 16384}};
    (void)state;
    for (size_t n = 0; n < sizeof sizes / sizeof sizes[0]; n++) {
        char fine[96], coarse[96];
        const int64_t *d = sizes[n];
        snprintf(fine, sizeof fine, "ramp:%lld,%lld,%lld", (long long)d[0],
                 (long long)d[1], (long long)d[2]);
        snprintf(coarse, sizeof coarse, "ramp:%lld,%lld,%lld", (long long)d[0] / 2,
                 (long long)d[1] / 2, (long long)d[2] / 2);
        struct synth f, c;
        assert_int_equal(synth_parse(fine, &f), 0);
        assert_int_equal(synth_parse(coarse, &c), 0);
        int64_t step[3];
        for (int a = 0; a < 3; a++)
            step[a] = c.dims[a] > 64 ? c.dims[a] / 64 : 1;   /* sample big sizes */
        for (int64_t k = 0; k < c.dims[2]; k += step[2])
            for (int64_t j = 0; j < c.dims[1]; j += step[1])
                for (int64_t i = 0; i < c.dims[0]; i += step[0]) {
                    uint32_t sum = 0;
                    for (int q = 0; q < 8; q++) {
                        int64_t x = 2 * i + (q & 1), y = 2 * j + (q >> 1 & 1), z = 2 * k + (q >> 2);
                        double p[3] = {(x + 0.5) / f.dims[0], (y + 0.5) / f.dims[1],
                                       (z + 0.5) / f.dims[2]};
                        double exact = 16384.0 * p[0] + 16384.0 * p[1] + 32768.0 * p[2];
                        assert_true(exact == floor(exact));
                        assert_int_equal(synth_voxel(&f, x, y, z), (uint16_t)exact);
                        sum += synth_voxel(&f, x, y, z);
                    }
                    assert_int_equal(sum % 8, 0);
                    assert_int_equal(sum / 8, synth_voxel(&c, i, j, k));
                }
    }
    /* inside the centres the signal is the plane; outside, the edge value */
    struct synth s;
    assert_int_equal(synth_parse("ramp:4,4,4", &s), 0);
    double p[3] = {0.3, 0.6, 0.45}, q[3] = {0.0, 1.0, 0.5};
    assert_true(fabs(synth_eval(&s, p) - (16384 * 0.3 + 16384 * 0.6 + 32768 * 0.45)) < 1e-9);
    assert_true(fabs(synth_eval(&s, q) - (16384 * 0.125 + 16384 * 0.875 + 32768 * 0.5)) < 1e-9);
}

/* ---- demo ---- */

static void test_demo_scene(void **state)
{
    struct synth s;
    double a, b, d = 0.40 / sqrt(3.0);
    (void)state;
    assert_int_equal(synth_parse("demo:64", &s), 0);
    /* In range everywhere, including outside the box; deterministic. */
    for (int i = -2; i <= 42; i++)
        for (int j = -2; j <= 42; j++)
            for (int k = -2; k <= 42; k += 4) {
                double p[3] = {i / 40.0, j / 40.0, k / 40.0};
                a = synth_eval(&s, p);
                b = synth_eval(&s, p);
                assert_true(a == b);
                assert_true(a >= 0.0 && a <= 65535.0);
            }
    /* The core is bright. */
    assert_true(synth_eval(&s, (double[3]){0.5, 0.5, 0.5}) > 62000.0);
    /* The inner shell peaks at r = 0.16 (background 1500*z added). */
    a = synth_eval(&s, (double[3]){0.5, 0.5, 0.66});
    assert_true(fabs(a - (48000.0 + 1500.0 * 0.66)) < 5.0);
    /* The outer shell at r = 0.40 is whole in one octant ... */
    a = synth_eval(&s, (double[3]){0.5 - d, 0.5 - d, 0.5 + d});
    assert_true(fabs(a - (24000.0 + 1500.0 * (0.5 + d))) < 5.0);
    /* ... and opened in the octant x > .5, y < .5, z > .5. */
    a = synth_eval(&s, (double[3]){0.5 + d, 0.5 - d, 0.5 + d});
    assert_true(fabs(a - 1500.0 * (0.5 + d)) < 5.0);
    /* A blob near a corner, and empty space between things. */
    a = synth_eval(&s, (double[3]){0.13, 0.13, 0.17});
    assert_true(fabs(a - (56000.0 + 1500.0 * 0.17)) < 5.0);
    a = synth_eval(&s, (double[3]){0.5, 0.5, 0.02});
    assert_true(a < 100.0);
}

/* ---- slices through vol_read_slices ---- */

static void test_vol_slices(void **state)
{
    static const char *const specs[] = {
        "gradient:13,11,7", "marschner-lobb:13,11,7", "demo:13,11,7", "ml:1,1,1",
        "ramp:13,11,7", "ramp:32,16,8",
    };
    (void)state;
    for (size_t n = 0; n < sizeof specs / sizeof specs[0]; n++) {
        struct vol_opts o = {.synthetic = specs[n]};
        struct synth s;
        struct vol *v = vol_open(&o);
        const struct vol_info *info;
        uint16_t *buf;
        int64_t z = 0, step = 1;

        assert_non_null(v);
        assert_int_equal(synth_parse(specs[n], &s), 0);
        info = vol_info(v);
        assert_string_equal(info->format, "synthetic");
        assert_string_equal(info->source, specs[n]);
        for (int a = 0; a < 3; a++) {
            assert_int_equal(info->dims[a], s.dims[a]);
            assert_true(info->spacing[a] == 1.0);
        }
        assert_int_equal(info->stored_type, BW_U16);
        assert_int_equal(info->input_type, s.input_type);
        assert_true(info->map_lo == s.map_lo && info->map_hi == s.map_hi);
        buf = malloc((size_t)(s.dims[0] * s.dims[1] * s.dims[2]) * 2);
        assert_non_null(buf);
        /* Batches of 1, 2, 4 ... slices. */
        while (z < s.dims[2]) {
            int64_t m = step < s.dims[2] - z ? step : s.dims[2] - z;
            assert_int_equal(vol_read_slices(v, m, buf + z * s.dims[0] * s.dims[1]), 0);
            z += m;
            step *= 2;
        }
        for (int64_t k = 0; k < s.dims[2]; k++)
            for (int64_t j = 0; j < s.dims[1]; j++)
                for (int64_t i = 0; i < s.dims[0]; i++)
                    assert_int_equal(buf[(k * s.dims[1] + j) * s.dims[0] + i],
                                     synth_voxel(&s, i, j, k));
        assert_int_equal(vol_read_slices(v, 0, buf), 0);
        assert_true(vol_read_slices(v, 1, buf) < 0);
        assert_non_null(strstr(bw_errmsg(), "past the last slice"));
        free(buf);
        vol_close(v);
    }
}

static void test_vol_synthetic_options(void **state)
{
    struct vol_opts o = {.synthetic = "gradient:4", .have_spacing = 1,
                         .spacing = {0.5, 2, 3}};
    struct vol *v;
    (void)state;
    v = vol_open(&o);
    assert_non_null(v);
    assert_true(vol_info(v)->spacing[0] == 0.5 && vol_info(v)->spacing[2] == 3.0);
    vol_close(v);
    o.synthetic = "cube:4";
    bw_errclear();
    assert_null(vol_open(&o));
    assert_non_null(strstr(bw_errmsg(), "unknown name 'cube'"));
    vol_close(NULL);
}

/* A 1024 x 1024 gradient slice is a fill; a 256^2 demo slice stays cheap. */
static void test_slice_speed(void **state)
{
    struct vol_opts o = {.synthetic = "gradient:1024"};
    uint16_t *buf = malloc(1024 * 1024 * 2 * 8);
    struct vol *v = vol_open(&o);
    double t0 = bw_now();
    (void)state;
    assert_non_null(v);
    assert_non_null(buf);
    for (int z = 0; z < 1024; z += 8)
        assert_int_equal(vol_read_slices(v, 8, buf), 0);
    assert_int_equal(buf[8 * 1024 * 1024 - 1], 65535);
    assert_true(bw_now() - t0 < 5.0);
    vol_close(v);
    free(buf);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_parse_good),
        cmocka_unit_test(test_parse_bad),
        cmocka_unit_test(test_gradient_voxels),
        cmocka_unit_test(test_gradient_eval),
        cmocka_unit_test(test_ml_values),
        cmocka_unit_test(test_voxel_matches_eval),
        cmocka_unit_test(test_ramp_means),
        cmocka_unit_test(test_demo_scene),
        cmocka_unit_test(test_vol_slices),
        cmocka_unit_test(test_vol_synthetic_options),
        cmocka_unit_test(test_slice_speed),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
