/* test_tf.c - transfer functions: ParaView JSON, presets, colour spaces,
 * opacity midpoint/sharpness, lookup tables, opacity correction. */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bw.h"
#include "shared.h"
#include "tf.h"

#include "scratch.h"

static void parse_text(const char *text, struct tf *tf)
{
    const char *p = scratch_write("tf.json", text);
    if (tf_parse(p, tf) != 0)
        fail_msg("parse failed: %s", bw_errmsg());
}

static void assert_rgba(const struct tf *tf, double x, double r, double g,
                        double b, double a, double tol)
{
    double c[4];
    tf_eval(tf, x, c);
    if (fabs(c[0] - r) > tol || fabs(c[1] - g) > tol || fabs(c[2] - b) > tol ||
        fabs(c[3] - a) > tol)
        fail_msg("at %g: (%.17g, %.17g, %.17g, %.17g), wanted (%.17g, %.17g, "
                 "%.17g, %.17g)", x, c[0], c[1], c[2], c[3], r, g, b, a);
}

static void test_paraview_file(void **state)
{
    struct tf tf;
    double lo, hi;
    (void)state;
    assert_int_equal(tf_parse("tests/data/paraview_tf.json", &tf), 0);
    assert_string_equal(tf.name, "test map");
    assert_int_equal(tf.space, TF_RGB);
    assert_int_equal(tf.n_rgb, 3);
    assert_int_equal(tf.n_alpha, 4);
    assert_int_equal(tf.is_preset, 0);
    tf_range(&tf, &lo, &hi);
    assert_true(lo == 0 && hi == 20);

    /* Points and RGB-linear midpoints, exact. */
    assert_rgba(&tf, 0, 0, 0, 0, 0, 0);
    assert_rgba(&tf, 10, 1, 0.5, 0, 0.8, 0);
    assert_rgba(&tf, 5, 0.5, 0.25, 0, 0.4, 0);
    assert_rgba(&tf, 15, 0.625, 0.75, 0.5, 0.2, 0);
    /* Clamped outside the range. */
    assert_rgba(&tf, -5, 0, 0, 0, 0, 0);
    assert_rgba(&tf, 1e9, 0.25, 1, 1, 1, 0);

    /* Segment 10..12 from 0.8 to 0.2 with midpoint 0.25, sharpness 0: the
     * half value 0.5 is reached a quarter of the way (x = 10.5); before it
     * s maps by 0.5 s / 0.25, after by 0.5 + 0.5 (s - 0.25) / 0.75. */
    {
        double c[4];
        tf_eval(&tf, 10.5, c);
        assert_true(fabs(c[3] - 0.5) < 1e-15);
        tf_eval(&tf, 10.25, c);  /* s = 1/8 -> 1/4 */
        assert_true(fabs(c[3] - (0.8 + 0.25 * (0.2 - 0.8))) < 1e-15);
        tf_eval(&tf, 11, c);     /* s = 1/2 -> 2/3 */
        assert_true(fabs(c[3] - (0.8 + (2.0 / 3.0) * (0.2 - 0.8))) < 1e-15);
    }
    /* Segment 12..20 with sharpness 1: a step at the midpoint (x = 16). */
    {
        double c[4];
        tf_eval(&tf, 15.999, c);
        assert_true(c[3] == 0.2);
        tf_eval(&tf, 16.0, c);
        assert_true(c[3] == 1.0);
        tf_eval(&tf, 19.5, c);
        assert_true(c[3] == 1.0);
    }
    tf_free(&tf);
    assert_null(tf.rgb);
    tf_free(&tf);
    tf_free(NULL);
}

/* Intermediate sharpness: the value from vtkPiecewiseFunction's definition,
 * worked by hand for s = 0.25, midpoint 0.5, sharpness 0.5 between 0 and 1:
 * s' = 0.5 (2 s)^(1 + 10*0.5) = 0.5^7 = 1/128; Hermite with end slopes
 * t = (1 - 0.5) * 1: v = h2 + (h3 + h4) t, h2 = 3s'^2 - 2s'^3,
 * h3 + h4 = 2s'^3 - 3s'^2 + s'. */
static void test_sharpness_curve(void **state)
{
    struct tf tf;
    double c[4], s = 1.0 / 128, h2 = 3 * s * s - 2 * s * s * s;
    double h34 = 2 * s * s * s - 3 * s * s + s;
    (void)state;
    parse_text("[{\"RGBPoints\": [0, 0, 0, 0, 1, 1, 1, 1],"
               " \"Points\": [0, 0, 0.5, 0.5, 1, 1, 0.5, 0]}]", &tf);
    tf_eval(&tf, 0.25, c);
    assert_true(fabs(c[3] - (h2 + 0.5 * h34)) < 1e-15);
    /* Symmetric about the midpoint, exactly half there. */
    tf_eval(&tf, 0.5, c);
    assert_true(fabs(c[3] - 0.5) < 1e-15);
    {
        double d[4];
        tf_eval(&tf, 0.75, d);
        tf_eval(&tf, 0.25, c);
        assert_true(fabs(c[3] + d[3] - 1) < 1e-15);
    }
    /* Monotone and within [y1, y2]. */
    {
        double prev = -1;
        for (int i = 0; i <= 1000; i++) {
            tf_eval(&tf, i / 1000.0, c);
            assert_true(c[3] >= prev && c[3] >= 0 && c[3] <= 1);
            prev = c[3];
        }
    }
    tf_free(&tf);
}

static void test_bare_object_and_ramp(void **state)
{
    struct tf tf;
    (void)state;
    /* A bare object, no Points: opacity ramps 0..1 over the RGB range; the
     * default colour space is RGB; the name defaults to the file. */
    parse_text("{\"RGBPoints\": [-2, 1, 0, 0, 6, 0, 0, 1]}", &tf);
    assert_int_equal(tf.space, TF_RGB);
    assert_int_equal(tf.n_alpha, 2);
    assert_non_null(strstr(tf.name, "tf.json"));
    assert_rgba(&tf, -2, 1, 0, 0, 0, 0);
    assert_rgba(&tf, 0, 0.75, 0, 0.25, 0.25, 1e-15);
    assert_rgba(&tf, 6, 0, 0, 1, 1, 0);
    tf_free(&tf);
    /* Repeated x: a colour step, the later point wins at the x itself. */
    parse_text("[{\"RGBPoints\": [0, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1, "
               "2, 1, 1, 1]}]", &tf);
    assert_rgba(&tf, 0.999999, 0, 0, 0, 0.4999995, 1e-12);
    assert_rgba(&tf, 1, 1, 1, 1, 0.5, 0);
    tf_free(&tf);
}

static void test_presets(void **state)
{
    static const char *names[] = {"grey", "ct-bone", "rainbow", "cool-warm"};
    struct tf tf;
    double lo, hi;
    (void)state;
    for (size_t i = 0; i < 4; i++) {
        assert_int_equal(tf_parse(names[i], &tf), 0);
        assert_string_equal(tf.name, names[i]);
        assert_int_equal(tf.is_preset, 1);
        tf_range(&tf, &lo, &hi);
        assert_true(lo == 0 && hi == 1);
        /* Opacity grows from nothing at the low end. */
        {
            double c[4], d[4];
            tf_eval(&tf, 0, c);
            tf_eval(&tf, 1, d);
            assert_true(c[3] == 0 && d[3] > c[3]);
        }
        tf_free(&tf);
    }
    assert_int_equal(tf_parse("grey", &tf), 0);
    assert_rgba(&tf, 0.5, 0.5, 0.5, 0.5, 0.25, 1e-15);
    assert_rgba(&tf, 1, 1, 1, 1, 0.5, 0);
    tf_free(&tf);
    assert_int_equal(tf_parse("rainbow", &tf), 0);
    assert_rgba(&tf, 0, 0, 0, 1, 0, 0);       /* blue, transparent */
    assert_rgba(&tf, 0.5, 0, 1, 0, 0.5, 0);   /* green */
    assert_rgba(&tf, 1, 1, 0, 0, 1, 0);       /* red, opaque */
    tf_free(&tf);
    assert_int_equal(tf_parse("cool-warm", &tf), 0);
    assert_int_equal(tf.space, TF_DIVERGING);
    assert_rgba(&tf, 0.5, 0.865, 0.865, 0.865, 0.5, 1e-15);
    assert_rgba(&tf, 0, 0.23137254902, 0.298039215686, 0.752941176471, 0, 0);
    tf_free(&tf);
    assert_int_equal(tf_parse("ct-bone", &tf), 0);
    {
        /* Air is transparent, bone nearly opaque and near white, soft
         * tissue faint and redder than it is blue. */
        double air[4], soft[4], bone[4];
        tf_eval(&tf, 0.05, air);
        tf_eval(&tf, 0.26, soft);
        tf_eval(&tf, 0.6, bone);
        assert_true(air[3] == 0);
        assert_true(soft[3] > 0 && soft[3] < 0.1 && soft[0] > soft[2]);
        assert_true(bone[3] > 0.8 && bone[0] > 0.95 && bone[2] > 0.95);
    }
    tf_free(&tf);
    assert_int_equal(tf_parse("nope", &tf), -BW_EARG);
    assert_string_equal(bw_errmsg(),
                        "tf 'nope': not a preset (grey, ct-bone, ct-soft, "
                        "ct-lung, rainbow, cool-warm) and cannot open file: No such file or "
                        "directory");
    assert_null(tf.rgb);
}

static void test_rescale(void **state)
{
    struct tf tf, ref;
    double lo, hi;
    (void)state;
    assert_int_equal(tf_parse("ct-bone", &tf), 0);
    assert_int_equal(tf_parse("ct-bone", &ref), 0);
    tf_rescale(&tf, -1024, 3071);
    tf_range(&tf, &lo, &hi);
    assert_true(lo == -1024 && hi == 3071);
    for (int i = 0; i <= 100; i++) {
        double u = i / 100.0, a[4], b[4];
        tf_eval(&ref, u, a);
        tf_eval(&tf, -1024 + u * 4095, b);
        for (int k = 0; k < 4; k++)
            assert_true(fabs(a[k] - b[k]) < 1e-12);
    }
    /* Reversed bounds are taken in order. */
    tf_rescale(&tf, 10, 5);
    tf_range(&tf, &lo, &hi);
    assert_true(lo == 5 && hi == 10);
    tf_free(&tf);
    tf_free(&ref);
}

/* tf_fit's order: a window wins, CT presets sit at their HU on int16 input
 * and fit the data range otherwise, TF files keep their units unless
 * rescaled. */
static void test_fit_hu_and_window(void **state)
{
    static const char *const ct[] = {"ct-bone", "ct-soft", "ct-lung"};
    double lo, hi, w[2];
    struct tf tf;
    (void)state;
    for (int i = 0; i < 3; i++) {
        assert_int_equal(tf_parse(ct[i], &tf), 0);
        assert_true(tf.hu_lo == -1024 && tf.hu_hi == 3071);
        tf_fit(&tf, -3000, 200, 0, 1, NULL);        /* int16: its HU */
        tf_range(&tf, &lo, &hi);
        assert_true(lo == -1024 && hi == 3071);
        tf_fit(&tf, 0, 65535, 0, 0, NULL);          /* other data: the range */
        tf_range(&tf, &lo, &hi);
        assert_true(lo == 0 && hi == 65535);
        w[0] = 40;
        w[1] = 400;
        tf_fit(&tf, 0, 65535, 0, 1, w);             /* a window wins */
        tf_range(&tf, &lo, &hi);
        assert_true(lo == -160 && hi == 240);
        tf_free(&tf);
    }
    /* ct-soft: air clear, fat faint, soft tissue more opaque, bone most. */
    {
        double air[4], fat[4], soft[4], bone[4];
        assert_int_equal(tf_parse("ct-soft", &tf), 0);
        tf_fit(&tf, 0, 1, 0, 1, NULL);
        tf_eval(&tf, -1000, air);
        tf_eval(&tf, -100, fat);
        tf_eval(&tf, 60, soft);
        tf_eval(&tf, 700, bone);
        assert_true(air[3] == 0 && fat[3] > 0 && soft[3] > fat[3] && bone[3] > soft[3]);
        tf_free(&tf);
    }
    /* grey is no CT preset: int16 input still fits the range. */
    assert_int_equal(tf_parse("grey", &tf), 0);
    tf_fit(&tf, -500, 700, 0, 1, NULL);
    tf_range(&tf, &lo, &hi);
    assert_true(lo == -500 && hi == 700);
    tf_free(&tf);
    /* A file keeps its units unless rescaled or windowed. */
    assert_int_equal(tf_parse("tests/data/paraview_tf.json", &tf), 0);
    {
        double l0, h0;
        tf_range(&tf, &l0, &h0);
        tf_fit(&tf, -500, 700, 0, 1, NULL);
        tf_range(&tf, &lo, &hi);
        assert_true(lo == l0 && hi == h0);
        tf_fit(&tf, -500, 700, 1, 1, NULL);
        tf_range(&tf, &lo, &hi);
        assert_true(lo == -500 && hi == 700);
    }
    tf_free(&tf);
}

static void test_window_parse(void **state)
{
    static const struct { const char *s; int ok; double c, w; } cases[] = {
        {"40,400", 1, 40, 400}, {"-600,1500", 1, -600, 1500}, {"0.5,1e-3", 1, 0.5, 1e-3},
        {"40", 0, 0, 0}, {"40,", 0, 0, 0}, {",400", 0, 0, 0}, {"40,0", 0, 0, 0},
        {"40,-1", 0, 0, 0}, {"40,400,1", 0, 0, 0}, {"nan,400", 0, 0, 0},
        {"40,inf", 0, 0, 0}, {"1.7e308,1e308", 0, 0, 0}, {"", 0, 0, 0},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        double w[2] = {0, 0};
        int rc = tf_window_parse(cases[i].s, w);
        if (cases[i].ok) {
            assert_int_equal(rc, 0);
            assert_true(w[0] == cases[i].c && w[1] == cases[i].w);
        } else {
            assert_int_equal(rc, -BW_EARG);
            assert_non_null(strstr(bw_errmsg(), "--window: bad"));
        }
    }
}

/* The no-data table: one entry per stored value from 0 up to the TF's top,
 * entry 0 transparent with entry 1's colour, every other entry the TF at
 * that stored value; a TF opaque at its low end still leaves 0 clear. */
static void test_table_nodata(void **state)
{
    struct tf tf;
    struct tf_table t;
    double map_lo = 1.0 - 4.0 / 65534, map_hi = 5.0;   /* stored 1 = 1.0 */
    (void)state;
    assert_int_equal(tf_parse("tests/data/paraview_tf.json", &tf), 0);
    tf_rescale(&tf, 1.0, 3.0);      /* top at stored 1 + 2/4 * 65534 = 32768 */
    assert_int_equal(tf_table_build_nodata(&tf, BW_U16, map_lo, map_hi, &t), 0);
    assert_true(t.lo == 0 && t.scale == 1);
    assert_int_equal(t.n, 32769);
    assert_true(t.rgbl[3] == 0);
    for (int c = 0; c < 3; c++)
        assert_true(t.rgbl[c] == t.rgbl[4 + c]);
    for (int i = 1; i < t.n; i += 997) {
        double rgba[4];
        tf_eval(&tf, map_lo + i * (map_hi - map_lo) / 65535, rgba);
        assert_true(fabs(t.rgbl[4 * i] - rgba[0]) < 1e-6);
        assert_true(fabs(t.rgbl[4 * i + 3] - (rgba[3] >= 1 ? TF_LMIN : log1p(-rgba[3]))) <
                    1e-5 * (1 + fabs(t.rgbl[4 * i + 3])));
    }
    tf_table_free(&t);
    /* A TF over the whole range and beyond: 65536 entries, no more. */
    tf_rescale(&tf, 0.0, 9.0);
    assert_int_equal(tf_table_build_nodata(&tf, BW_U16, map_lo, map_hi, &t), 0);
    assert_int_equal(t.n, 65536);
    tf_table_free(&t);
    /* A TF below every stored value: two entries, 0 clear, 1 the TF's top. */
    tf_rescale(&tf, -9.0, -8.0);
    assert_int_equal(tf_table_build_nodata(&tf, BW_U16, map_lo, map_hi, &t), 0);
    assert_int_equal(t.n, 2);
    assert_true(t.rgbl[3] == 0);
    tf_table_free(&t);
    tf_free(&tf);
    /* Opaque at the low end (grey's opacity reversed): entry 0 still clear. */
    assert_int_equal(tf_parse("grey", &tf), 0);
    tf.alpha[0].a = 0.6;
    tf_rescale(&tf, 1.0, 5.0);
    assert_int_equal(tf_table_build_nodata(&tf, BW_U16, map_lo, map_hi, &t), 0);
    assert_true(t.rgbl[3] == 0 && t.rgbl[7] < -0.9);
    tf_table_free(&t);
    assert_int_equal(tf_table_build_nodata(&tf, BW_F32, 0, 1, &t), -BW_EARG);
    assert_int_equal(tf_table_build_nodata(&tf, BW_U16, 2, 2, &t), -BW_EARG);
    tf_free(&tf);
}

/* sRGB value of CIE lightness L with a = b = 0, from the definitions:
 * Y = ((L + 16) / 116)^3 (above the linear toe), then the sRGB curve. */
static double grey_of_lightness(double L)
{
    double y = pow((L + 16) / 116, 3);
    return y <= 0.0031308 ? 12.92 * y : 1.055 * pow(y, 1 / 2.4) - 0.055;
}

static void test_colour_spaces(void **state)
{
    struct tf tf;
    double g;
    (void)state;
    /* HSV: red to blue goes the short way, through magenta; red to green
     * through yellow. */
    parse_text("[{\"ColorSpace\": \"HSV\", \"RGBPoints\": [0, 1, 0, 0, "
               "1, 0, 0, 1, 2, 0, 1, 0, 3, 1, 0, 0]}]", &tf);
    assert_int_equal(tf.space, TF_HSV);
    assert_rgba(&tf, 0.5, 1, 0, 1, 0.5 / 3, 1e-12);
    assert_rgba(&tf, 2.5, 1, 1, 0, 2.5 / 3, 1e-12);
    assert_rgba(&tf, 0.25, 1, 0, 0.5, 0.25 / 3, 1e-12);
    tf_free(&tf);
    /* The other way round, blue to red, wraps too. */
    parse_text("[{\"ColorSpace\": \"HSV\", \"RGBPoints\": [0, 0, 0, 1, "
               "1, 1, 0, 0]}]", &tf);
    assert_rgba(&tf, 0.5, 1, 0, 1, 0.5, 1e-12);
    assert_rgba(&tf, 0.25, 0.5, 0, 1, 0.25, 1e-12);
    tf_free(&tf);

    /* Lab: black to white is linear in L*, so the middle is L* = 50. */
    parse_text("[{\"ColorSpace\": \"Lab\", \"RGBPoints\": [0, 0, 0, 0, "
               "1, 1, 1, 1]}]", &tf);
    assert_int_equal(tf.space, TF_LAB);
    g = grey_of_lightness(50);
    assert_rgba(&tf, 0.5, g, g, g, 0.5, 1e-6);
    g = grey_of_lightness(75);
    assert_rgba(&tf, 0.75, g, g, g, 0.75, 1e-6);
    tf_free(&tf);
    /* Lab round trip: just past a point the colour is that point's. */
    parse_text("[{\"ColorSpace\": \"Lab\", \"RGBPoints\": [0, 0.9, 0.2, 0.1, "
               "1, 0.1, 0.6, 0.8]}]", &tf);
    assert_rgba(&tf, 1e-12, 0.9, 0.2, 0.1, 1e-12, 1e-9);
    assert_rgba(&tf, 1 - 1e-12, 0.1, 0.6, 0.8, 1, 1e-9);
    tf_free(&tf);
}

/* Moreland's published 33-entry "CoolWarmFloat33" table (Diverging Color
 * Maps for Scientific Visualization, 2009), generated from the two end
 * colours below with his Msh interpolation. */
static void test_diverging_moreland(void **state)
{
    static const double table[][4] = {
        {0.125, 0.38301334, 0.50941904, 0.917387822},
        {0.25, 0.552953156, 0.688929332, 0.995375608},
        {0.375, 0.722193294, 0.813952739, 0.976574709},
        {0.5, 0.865395197, 0.86541021, 0.865395561},
        {0.625, 0.958852946, 0.769767752, 0.678007945},
        {0.75, 0.958003065, 0.602842431, 0.481775914},
        {0.875, 0.869186849, 0.378313092, 0.300267182},
    };
    struct tf tf;
    (void)state;
    parse_text("[{\"ColorSpace\": \"Diverging\", \"RGBPoints\": [0, 0.2298057, "
               "0.298717966, 0.753683153, 1, 0.705673158, 0.01555616, "
               "0.150232812]}]", &tf);
    assert_int_equal(tf.space, TF_DIVERGING);
    for (size_t i = 0; i < sizeof table / sizeof table[0]; i++)
        assert_rgba(&tf, table[i][0], table[i][1], table[i][2], table[i][3],
                    table[i][0], 2e-4);
    tf_free(&tf);
    /* ParaView's three-point Cool to Warm lands close to the same map. */
    assert_int_equal(tf_parse("cool-warm", &tf), 0);
    for (size_t i = 0; i < sizeof table / sizeof table[0]; i++)
        assert_rgba(&tf, table[i][0], table[i][1], table[i][2], table[i][3],
                    table[i][0], 2e-3);
    tf_free(&tf);
}

/* The kernel's lookup: index (v - lo) * scale clamped to [0, n-1], linear
 * between entries; opacity from the interpolated L. */
static void table_lookup(const struct tf_table *t, double v, double out[4])
{
    double u = (v - t->lo) * t->scale;
    int i;
    if (!(u > 0))
        u = 0;
    if (u > t->n - 1)
        u = t->n - 1;
    i = (int)floor(u);
    if (i > t->n - 2)
        i = t->n - 2;
    u -= i;
    for (int k = 0; k < 4; k++)
        out[k] = (1 - u) * t->rgbl[4 * i + k] + u * t->rgbl[4 * (i + 1) + k];
    out[3] = -expm1(out[3]);
}

static void test_table_u16_window(void **state)
{
    /* TF over input 1000..1100 of a 0..65535 mapping; its colour and
     * opacity breakpoints (and the opacity midpoints) sit on table entries
     * 0, 273, 1365, 2730, 4095 so linear lookup only meets smooth curves. */
    char text[1024];
    const double b = 1000 + 100.0 / 3, c = 1000 + 200.0 / 3;
    struct tf tf;
    struct tf_table t;
    double maxerr = 0;
    (void)state;
    snprintf(text, sizeof text,
             "[{\"RGBPoints\": [1000, 0.1, 0.2, 0.3, %.17g, 0.9, 0.1, 0.5, "
             "%.17g, 0.3, 0.8, 0.2, 1100, 1, 1, 1],"
             " \"Points\": [1000, 0, 0.2, 0.3, %.17g, 0.6, 0.5, 0, "
             "1100, 0.95, 0.5, 0]}]", b, c, b);
    parse_text(text, &tf);
    assert_int_equal(tf_table_build(&tf, BW_U16, 0, 65535, &t), 0);
    assert_int_equal(t.n, 4096);
    assert_true(t.lo == 1000.0f);
    /* Consecutive entries are 100/4095 input units apart. */
    assert_true(fabs(1 / (double)t.scale - 100.0 / 4095) <
                1e-6 * 100.0 / 4095);
    for (int i = 0; i <= 12000; i++) {
        double x = 990 + i * 0.01, want[4], got[4];
        tf_eval(&tf, x, want);
        table_lookup(&t, x, got);
        for (int k = 0; k < 4; k++)
            maxerr = fmax(maxerr, fabs(want[k] - got[k]));
    }
    if (maxerr > 1e-4)
        fail_msg("lookup differs from tf_eval by %g", maxerr);
    tf_table_free(&t);
    tf_table_free(&t);
    tf_table_free(NULL);

    /* Another mapping: stored = (x - map_lo) / (map_hi - map_lo) * 65535. */
    assert_int_equal(tf_table_build(&tf, BW_U16, -1024, 3071, &t), 0);
    {
        double s_lo = (1000.0 + 1024) / 4095 * 65535;
        double s_hi = (1100.0 + 1024) / 4095 * 65535;
        assert_true(fabs(t.lo - s_lo) < 2e-3);  /* float at ~32391 */
        assert_true(fabs(t.scale - 4095 / (s_hi - s_lo)) < 1e-5 * t.scale);
        maxerr = 0;
        for (int i = 0; i <= 2000; i++) {
            double x = 995 + i * 0.055, want[4], got[4];
            tf_eval(&tf, x, want);
            table_lookup(&t, (x + 1024) / 4095 * 65535, got);
            for (int k = 0; k < 4; k++)
                maxerr = fmax(maxerr, fabs(want[k] - got[k]));
        }
        if (maxerr > 1e-4)
            fail_msg("lookup (mapped) differs from tf_eval by %g", maxerr);
    }
    tf_table_free(&t);
    tf_free(&tf);
}

static void test_table_u8(void **state)
{
    struct tf tf;
    struct tf_table t;
    (void)state;
    assert_int_equal(tf_parse("ct-bone", &tf), 0);
    tf_rescale(&tf, 0, 255);
    assert_int_equal(tf_table_build(&tf, BW_U8, 0, 255, &t), 0);
    assert_int_equal(t.n, 256);
    assert_true(t.lo == 0 && t.scale == 1);
    for (int i = 0; i < 256; i++) {
        double c[4], L;
        tf_eval(&tf, i, c);
        L = c[3] >= 1 ? TF_LMIN : log1p(-c[3]);
        assert_true(t.rgbl[4 * i] == (float)c[0]);
        assert_true(t.rgbl[4 * i + 1] == (float)c[1]);
        assert_true(t.rgbl[4 * i + 2] == (float)c[2]);
        assert_true(t.rgbl[4 * i + 3] == (float)L);
    }
    tf_table_free(&t);
    /* Entry i is the input value map_lo + i (map_hi - map_lo) / 255. */
    assert_int_equal(tf_table_build(&tf, BW_U8, 100, 200, &t), 0);
    for (int i = 0; i < 256; i++) {
        double c[4];
        tf_eval(&tf, 100 + i * 100.0 / 255, c);
        assert_true(t.rgbl[4 * i] == (float)c[0]);
        assert_true(t.rgbl[4 * i + 3] == (float)log1p(-c[3]));
    }
    tf_table_free(&t);
    assert_int_equal(tf_table_build(&tf, BW_F32, 0, 1, &t), -BW_EARG);
    assert_int_equal(tf_table_build(&tf, BW_U8, 5, 5, &t), -BW_EARG);
    assert_null(t.rgbl);
    tf_free(&tf);
}

static void test_table_edges(void **state)
{
    struct tf tf;
    struct tf_table t;
    (void)state;
    /* A degenerate TF range still gives a valid table. */
    parse_text("[{\"RGBPoints\": [5, 0, 0, 0, 5, 1, 1, 1]}]", &tf);
    assert_int_equal(tf_table_build(&tf, BW_U16, 0, 65535, &t), 0);
    assert_int_equal(t.n, 4096);
    assert_true(t.lo == 5.0f && t.scale > 0 && isfinite(t.scale));
    for (int i = 0; i < 4 * t.n; i++)
        assert_true(isfinite(t.rgbl[i]));
    tf_table_free(&t);
    tf_free(&tf);
    /* Opacity 1 is stored as TF_LMIN, not -inf; 0 as 0. */
    parse_text("[{\"RGBPoints\": [0, 1, 1, 1, 1, 1, 1, 1],"
               " \"Points\": [0, 0, 0.5, 0, 0.5, 1, 0.5, 0, 1, 1, 0.5, 0]}]",
               &tf);
    assert_int_equal(tf_table_build(&tf, BW_U16, 0, 1, &t), 0);
    assert_true(t.rgbl[3] == 0.0f);
    assert_true(t.rgbl[4 * (t.n - 1) + 3] == (float)TF_LMIN);
    assert_true(bw_corrected_alpha(t.rgbl[4 * (t.n - 1) + 3], 1.0f) == 1.0f);
    tf_table_free(&t);
    tf_free(&tf);
}

/* 1 - (1 - a)^r in long double (64-bit mantissa): accurate to ~1e-18
 * relative for every a and r here. */
static long double ref_correct(double a, double r)
{
    return -expm1l((long double)r * log1pl(-(long double)a));
}

/* The same by another route, pow: loses relative precision when the result
 * is tiny (1 - powl near 1), so it is only compared where it is >= 1e-4. */
static long double ref_correct_pow(double a, double r)
{
    return 1.0L - powl(1.0L - (long double)a, (long double)r);
}

static void test_opacity_correction(void **state)
{
    double worst_d = 0, worst_f = 0;
    (void)state;
    for (int i = 0; i <= 120; i++) {
        /* alpha log-spaced over [1e-8, 0.5], then 1 - alpha log-spaced
         * down to 1e-7. */
        double a = i <= 60 ? 1e-8 * pow(0.5 / 1e-8, i / 60.0)
                           : 1 - 0.5 * pow(1e-7 / 0.5, (i - 60) / 60.0);
        for (int j = 0; j <= 60; j++) {
            double r = 1e-3 * pow(1e6, j / 60.0);
            long double want = ref_correct(a, r);
            if (want >= 1e-4L)
                assert_true(fabsl(ref_correct_pow(a, r) - want) <
                            1e-12L * want);
            double got = tf_correct_opacity(a, r);
            float gf = bw_corrected_alpha((float)log1p(-a), (float)r);
            double ed = (double)fabsl((got - want) / want);
            double ef = (double)fabsl((gf - want) / want);
            assert_false(isnan(got) || isnan(gf));
            worst_d = fmax(worst_d, ed);
            worst_f = fmax(worst_f, ef);
        }
    }
    if (worst_d > 1e-4 || worst_f > 1e-4)
        fail_msg("relative error double %g, float %g", worst_d, worst_f);
    /* Double precision is far better than the bound. */
    assert_true(worst_d < 1e-13);

    for (int j = 0; j <= 12; j++) {
        double r = 1e-3 * pow(1e6, j / 12.0);
        float gf = bw_corrected_alpha((float)TF_LMIN, (float)r);
        assert_true(tf_correct_opacity(1, r) == 1);
        assert_true(tf_correct_opacity(0, r) == 0);
        assert_true(gf == 1.0f);
        assert_true(bw_corrected_alpha(0.0f, (float)r) == 0.0f);
    }
    assert_true(tf_correct_opacity(1, INFINITY) == 1);
    assert_true(tf_correct_opacity(0.5, INFINITY) == 1);
    assert_true(tf_correct_opacity(0.5, 1) == 0.5);
    assert_true(fabs(tf_correct_opacity(0.5, 2) - 0.75) < 1e-16);
}

/* ---- pre-integration ---- */

/* The kernel's value of component c of table t at index coordinate x
 * (clamped, linear between entries), in double; c = 3 is L floored as the
 * pre-integration table floors it. */
static double table_at(const struct tf_table *t, double x, int c)
{
    if (x < 0)
        x = 0;
    if (x > t->n - 1)
        x = t->n - 1;
    int e = (int)x;
    if (e > t->n - 2)
        e = t->n > 1 ? t->n - 2 : 0;
    int e1 = e + 1 < t->n ? e + 1 : e;
    double f = x - e, a = t->rgbl[4 * e + c], b = t->rgbl[4 * e1 + c];
    if (c == 3) {
        a = fmax(a, -TF_PREINT_LCAP);
        b = fmax(b, -TF_PREINT_LCAP);
    }
    return a + (b - a) * f;
}

/* int L and int c L (c = 0..2, or 3 for L alone) over stored values [f, b]
 * of t, by the midpoint rule with m steps (error O(1/m^2), here ~1e-12 of
 * the integral): the independent check of the table's prefix integrals. */
static double quad(const struct tf_table *t, double f, double b, int c, int m)
{
    double sum = 0, h = (b - f) / m;
    for (int k = 0; k < m; k++) {
        double s = f + (k + 0.5) * h;
        double x = (s - t->lo) * t->scale;
        double L = table_at(t, x, 3);
        sum += c == 3 ? L : table_at(t, x, c) * L;
    }
    return sum * h;
}

/* A table of n entries at stored values lo + i/scale from f(i) -> r, g, b, L. */
static struct tf_table table_of(int n, float lo, float scale,
                                void (*f)(int i, float e[4]))
{
    struct tf_table t = {n, lo, scale, malloc(4 * (size_t)n * sizeof(float))};
    assert_non_null(t.rgbl);
    for (int i = 0; i < n; i++)
        f(i, t.rgbl + 4 * i);
    return t;
}

static const float *pre_at(const struct tf_preint *p, int front, int back)
{
    return p->rgbl + 4 * ((size_t)back * (size_t)p->n + (size_t)front);
}

static double pre_value(const struct tf_preint *p, int i)
{
    return (double)p->lo + i / (double)p->scale;
}

static void lin_entry(int i, float e[4])
{
    /* colour and L both linear in the index: the exact integrals are
     * polynomials */
    e[0] = 0.1f + 0.01f * (float)i;
    e[1] = 0.9f - 0.01f * (float)i;
    e[2] = 0.5f;
    e[3] = -0.02f - 0.003f * (float)i;
}

/* Linear L and colour: Lbar is the mean of L, the colour int c L / int L,
 * both known in closed form; the diagonal is the table itself. */
static void test_preint_linear(void **state)
{
    (void)state;
    struct tf_table t = table_of(65, 1000.0f, 0.01f, lin_entry);  /* values 1000..7400 */
    struct tf_preint p;
    assert_int_equal(tf_preint_build(&t, 1000.0, 7400.0, 33, &p), 0);
    assert_int_equal(p.n, 33);
    double worst_l = 0, worst_c = 0;
    for (int j = 0; j < p.n; j++)
        for (int i = 0; i < p.n; i++) {
            double f = (pre_value(&p, i) - t.lo) * t.scale;   /* index units */
            double b = (pre_value(&p, j) - t.lo) * t.scale;
            const float *e = pre_at(&p, i, j);
            double l0 = -0.02, l1 = -0.003, L, c[3];
            double c0[3] = {0.1, 0.9, 0.5}, c1[3] = {0.01, -0.01, 0};
            if (i == j) {
                L = l0 + l1 * f;
                for (int k = 0; k < 3; k++)
                    c[k] = c0[k] + c1[k] * f;
            } else {
                double d1 = b - f, d2 = (b * b - f * f) / 2, d3 = (b * b * b - f * f * f) / 3;
                double il = l0 * d1 + l1 * d2;
                L = il / d1;
                for (int k = 0; k < 3; k++)
                    c[k] = (c0[k] * l0 * d1 + (c0[k] * l1 + c1[k] * l0) * d2 +
                            c1[k] * l1 * d3) / il;
            }
            worst_l = fmax(worst_l, fabs(e[3] - L) / fabs(L));
            for (int k = 0; k < 3; k++)
                worst_c = fmax(worst_c, fabs(e[k] - c[k]));
        }
    print_message("linear TF: Lbar within %.2g (relative), colour within %.2g\n", worst_l,
                  worst_c);
    assert_true(worst_l < 1e-6);
    assert_true(worst_c < 1e-6);
    tf_preint_free(&p);
    free(t.rgbl);
}

/* A spike in opacity (from a ParaView TF, through the kernel's 1D table)
 * over a 16-bit window: every entry's Lbar times its value span is the
 * integral of L over it, checked against an independent quadrature --
 * also for segments that leave the 1D table's range (the end entries
 * held) -- and a segment across the spike gets its opacity even though
 * neither end sees any. */
static void test_preint_spike(void **state)
{
    (void)state;
    struct tf tf;
    /* alpha 0 except a triangle 0.9 high, 0.02 of the range wide at 0.5 */
    parse_text("[{\"RGBPoints\": [0, 1, 0, 0, 0.5, 0, 1, 0, 1, 0, 0, 1],"
               " \"Points\": [0, 0, 0.5, 0, 0.49, 0, 0.5, 0, 0.5, 0.9, 0.5, 0,"
               " 0.51, 0, 0.5, 0, 1, 0, 0.5, 0]}]", &tf);
    tf_rescale(&tf, 20000, 40000);
    struct tf_table t;
    assert_int_equal(tf_table_build(&tf, BW_U16, 0, 65535, &t), 0);
    struct tf_preint p;
    /* the data's range wider than the TF's: 0..65535 */
    assert_int_equal(tf_preint_build(&t, 0, 65535, 129, &p), 0);
    double worst = 0;
    for (int j = 0; j < p.n; j += 3)
        for (int i = 0; i < p.n; i += 5) {
            if (i == j)
                continue;
            double f = pre_value(&p, i), b = pre_value(&p, j);
            double want = quad(&t, f, b, 3, 200000) / (b - f);
            double got = pre_at(&p, i, j)[3];
            worst = fmax(worst, fabs(got - want));
        }
    print_message("spike: Lbar within %.2g of the quadrature\n", worst);
    assert_true(worst < 1e-6);
    /* front above the spike, back below it (values 30720 and 29184 around
     * 30000 +- 200): the ends are transparent, the segment is not */
    int i = 60, j = 57;
    assert_true(pre_value(&p, j) < 29800 && pre_value(&p, i) > 30200);
    double xf = (pre_value(&p, i) - t.lo) * t.scale, xb = (pre_value(&p, j) - t.lo) * t.scale;
    assert_true(table_at(&t, xf, 3) == 0 && table_at(&t, xb, 3) == 0);
    double il = quad(&t, pre_value(&p, j), pre_value(&p, i), 3, 400000);
    assert_true(il < -100);   /* the spike: L down to log1p(-0.9) over 400 values */
    assert_true(fabs(pre_at(&p, i, j)[3] - il / (pre_value(&p, i) - pre_value(&p, j))) < 1e-6);
    assert_true(pre_at(&p, j, i)[3] == pre_at(&p, i, j)[3]);   /* either direction */
    /* its colour: the spike's, green (the TF is green at 0.5) */
    assert_true(pre_at(&p, i, j)[1] > 0.95f && pre_at(&p, i, j)[0] < 0.05f);
    tf_preint_free(&p);
    tf_table_free(&t);
    tf_free(&tf);
}

static void step_entry(int i, float e[4])
{
    /* entries 0..7 red and opaque-ish, 8..15 blue and transparent */
    e[0] = i < 8 ? 1.0f : 0.0f;
    e[1] = 0.0f;
    e[2] = i < 8 ? 0.0f : 1.0f;
    e[3] = i < 8 ? (float)log1p(-0.5) : 0.0f;
}

/* The colour is weighted by extinction: a segment from the red, absorbing
 * half into the blue, transparent half is red; within the transparent
 * half (no weight) it is the plain mean colour, blue.  u8 data: one entry
 * per value, the diagonal exactly the 1D table (L floored), opaque
 * entries at -TF_PREINT_LCAP, which still saturates a 1/1000-s0 sample. */
static void test_preint_colour_and_u8(void **state)
{
    (void)state;
    struct tf_table t = table_of(16, 0.0f, 1.0f, step_entry);
    struct tf_preint p;
    assert_int_equal(tf_preint_build(&t, 0, 15, 16, &p), 0);
    /* over 2..14: int L = 5.5 L_red (2..7, and 7..8 falling to 0), of
     * which the colour ramp 7..8 adds blue int u (1-u) L = L/6 */
    const float *e = pre_at(&p, 2, 14);
    assert_true(fabs(e[0] - (5 + 1.0 / 3) / 5.5) < 1e-6 && fabs(e[2] - 1 / 33.0) < 1e-6);
    e = pre_at(&p, 14, 2);
    assert_true(fabs(e[0] - (5 + 1.0 / 3) / 5.5) < 1e-6 && fabs(e[2] - 1 / 33.0) < 1e-6);
    e = pre_at(&p, 9, 15);
    assert_true(e[3] == 0.0f && e[2] == 1.0f && e[0] == 0.0f);
    /* Lbar over 2..14: the red part 2..7.5 (L) and the ramp 7..8 */
    double L = log1p(-0.5);
    double want = (L * 5 + L / 2) / 12;   /* 2..7 at L, 7..8 falling to 0 */
    assert_true(fabs(pre_at(&p, 2, 14)[3] - want) < 1e-6);
    tf_preint_free(&p);
    free(t.rgbl);

    struct tf tf;
    assert_int_equal(tf_parse("ct-bone", &tf), 0);
    tf_rescale(&tf, 0, 255);
    struct tf_table t8;
    assert_int_equal(tf_table_build(&tf, BW_U8, 0, 255, &t8), 0);
    assert_int_equal(tf_preint_build(&t8, 0, 255, TF_PREINT_N8, &p), 0);
    assert_true(p.lo == 0.0f && p.scale == 1.0f && p.n == 256);
    for (int i = 0; i < 256; i++) {
        const float *d = pre_at(&p, i, i), *s = t8.rgbl + 4 * i;
        for (int c = 0; c < 3; c++)
            assert_true(d[c] == s[c]);
        assert_true(d[3] == (float)fmax(s[3], -TF_PREINT_LCAP));
    }
    /* an opaque TF end: -LCAP, and a 1/1000 sample of it is opaque */
    struct tf_table op = table_of(2, 0.0f, 1.0f, step_entry);
    op.rgbl[3] = (float)TF_LMIN;
    tf_preint_free(&p);
    assert_int_equal(tf_preint_build(&op, 0, 1, 2, &p), 0);
    assert_true(pre_at(&p, 0, 0)[3] == (float)-TF_PREINT_LCAP);
    assert_true(bw_corrected_alpha(pre_at(&p, 0, 0)[3], 1e-3f) == 1.0f);
    assert_true(fabs(pre_at(&p, 0, 1)[3] + TF_PREINT_LCAP / 2) < 1);
    tf_preint_free(&p);
    free(op.rgbl);
    tf_table_free(&t8);
    tf_free(&tf);
}

static void test_preint_errors(void **state)
{
    (void)state;
    struct tf_table t = table_of(16, 0.0f, 1.0f, step_entry);
    struct tf_preint p;
    static const struct { double lo, hi; int n; const char *want; } bad[] = {
        {0, 15, 1, "1 entries per axis"}, {0, 15, 4097, "4097 entries per axis"},
        {15, 15, 16, "[15, 15] must be finite and non-empty"},
        {15, 0, 16, "must be finite"}, {0, INFINITY, 16, "must be finite"},
        {NAN, 1, 16, "must be finite"}, {0, 1e39, 16, "must be finite"},
    };
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        int rc = tf_preint_build(&t, bad[k].lo, bad[k].hi, bad[k].n, &p);
        if (rc != -BW_EARG || !strstr(bw_errmsg(), bad[k].want))
            fail_msg("case %zu: rc %d, '%s', wanted '%s'", k, rc, bw_errmsg(), bad[k].want);
        assert_null(p.rgbl);
        assert_int_equal(p.n, 0);
    }
    struct tf_table none = {0, 0, 1, NULL};
    assert_int_equal(tf_preint_build(&none, 0, 1, 16, &p), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "not a table"));
    tf_preint_free(&p);
    tf_preint_free(NULL);
    free(t.rgbl);
}

static void test_malformed(void **state)
{
    static const struct { const char *text, *want; } cases[] = {
        {"[{\"Points\": [0, 0, 0.5, 0]}]", "field 'RGBPoints': missing"},
        {"[{\"RGBPoints\": [0, 0, 0, 0, 1, 1, 1]}]",
         "field 'RGBPoints': length 7 is not a positive multiple of 4"},
        {"[{\"RGBPoints\": []}]", "field 'RGBPoints': length 0"},
        {"[{\"RGBPoints\": {\"x\": 1}}]",
         "field 'RGBPoints': expected a flat array"},
        {"[{\"RGBPoints\": [0, 0, 0, 0, 1, 1.5, 0, 0]}]",
         "field 'RGBPoints' element 5 (point 1, red): 1.5 is outside [0, 1]"},
        {"[{\"RGBPoints\": [0, 0, 0, -0.25, 1, 1, 1, 1]}]",
         "field 'RGBPoints' element 3 (point 0, blue): -0.25 is outside [0, 1]"},
        {"[{\"RGBPoints\": [1, 0, 0, 0, 0.5, 1, 1, 1]}]",
         "field 'RGBPoints' element 4 (point 1, x): 0.5 is less than the "
         "previous x 1"},
        {"[{\"RGBPoints\": [0, 0, \"a\", 0]}]",
         "field 'RGBPoints' element 2 (point 0, green): expected a finite "
         "number, got \"a\""},
        {"[{\"RGBPoints\": [0, 0, 0, 0, 1e999, 1, 1, 1]}]",
         "field 'RGBPoints' element 4 (point 1, x): expected a finite number"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"Points\": [0, -0.1, 0.5, 0]}]",
         "field 'Points' element 1 (point 0, opacity): -0.1 is outside [0, 1]"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"Points\": [0, 0, 0.5, 0, 1, 1, 2, "
         "0]}]", "field 'Points' element 6 (point 1, midpoint): 2 is outside"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"Points\": [0, 0, 0.5, 1.5]}]",
         "field 'Points' element 3 (point 0, sharpness): 1.5 is outside"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"Points\": [0, 0, 0.5, 0, 1, 1]}]",
         "field 'Points': length 6 is not a positive multiple of 4"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"Points\": [2, 0, 0.5, 0, 1, 1, 0.5, "
         "0]}]", "field 'Points' element 4 (point 1, x): 1 is less than"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"ColorSpace\": \"XYZ\"}]",
         "field 'ColorSpace': expected \"RGB\", \"HSV\", \"Lab\" or "
         "\"Diverging\", got \"XYZ\""},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"ColorSpace\": 3}]",
         "field 'ColorSpace'"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"Name\": 5}]",
         "field 'Name': expected a string, got 5"},
        {"[{\"RGBPoints\": [0, 0, 0, 0], \"UseLogScale\": 1}]",
         "field 'UseLogScale': 1 is not supported"},
        {"42", "expected a ParaView colour map"},
        {"[]", "expected an array whose first element is a colour-map object, "
         "got nothing"},
        {"[5]", "got 5"},
        {"[{\"RGBPoints\": [0, 0, 0, 0]", "not valid JSON (line 1)"},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct tf tf;
        const char *p = scratch_write("bad.json", cases[i].text);
        int rc = tf_parse(p, &tf);
        if (rc != -BW_EFORMAT || !strstr(bw_errmsg(), cases[i].want) ||
            strncmp(bw_errmsg(), p, strlen(p)) != 0)
            fail_msg("case %zu: rc %d, message '%s', wanted '%s'", i, rc,
                     bw_errmsg(), cases[i].want);
        assert_null(tf.rgb);
        assert_null(tf.alpha);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_paraview_file),
        cmocka_unit_test(test_sharpness_curve),
        cmocka_unit_test(test_bare_object_and_ramp),
        cmocka_unit_test(test_presets),
        cmocka_unit_test(test_rescale),
        cmocka_unit_test(test_fit_hu_and_window),
        cmocka_unit_test(test_window_parse),
        cmocka_unit_test(test_table_nodata),
        cmocka_unit_test(test_colour_spaces),
        cmocka_unit_test(test_diverging_moreland),
        cmocka_unit_test(test_table_u16_window),
        cmocka_unit_test(test_table_u8),
        cmocka_unit_test(test_table_edges),
        cmocka_unit_test(test_opacity_correction),
        cmocka_unit_test(test_preint_linear),
        cmocka_unit_test(test_preint_spike),
        cmocka_unit_test(test_preint_colour_and_u8),
        cmocka_unit_test(test_preint_errors),
        cmocka_unit_test(test_malformed),
    };
    return cmocka_run_group_tests(tests, scratch_setup, scratch_teardown);
}
