/*
 * test_render.c - the renderer on one rank against itself (bricks, tiles,
 * device brick forms) and against the float64 reference (brickwall-ref's
 * integrator), at the cameras where methods fail: axis-aligned, oblique,
 * grazing, inside the volume, and exactly on a brick face.
 */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "renderlib.h"

static const struct rset R1 = {-1, 1, 1.0, BWCL_BUFFER, 1};

/* Invariant 1: brick size does not change the picture. */
static void test_bricked_equals_monolithic(void **state)
{
    (void)state;
    static const char *specs[] = {"marschner-lobb:32", "demo:33,30,28"};
    static const struct cam cams[] = {{"oblique", 30, 20, 1.5, 0, {0}, {0}},
                                      {"axis", 0, 0, 1.2, 0, {0}, {0}},
                                      {"inside", 40, 10, 0.2, 0, {0}, {0}}};
    for (size_t k = 0; k < 2; k++) {
        struct store *mono = make_store(specs[k], 64);   /* one brick holds each level */
        assert_int_equal(store_layout(mono)->level[store_layout(mono)->nlevels - 1].count, 1);
        struct tf tf = the_tf(mono, "rainbow");
        for (size_t c = 0; c < sizeof cams / sizeof cams[0]; c++) {
            struct view v;
            make_view(mono, &cams[c], 64, 48, &v);
            struct image *ref = render(mono, &tf, &v, 0, 0, 64, 48, &R1, NULL);
            assert_true(alpha_sum(ref) > 1.0);
            static const int bricks[] = {8, 16, 24};
            for (int b = 0; b < 3; b++) {
                struct store *s = make_store(specs[k], bricks[b]);
                struct render_stats st;
                struct image *im = render(s, &tf, &v, 0, 0, 64, 48, &R1, &st);
                double d = max_abs(im, ref);
                if (d > 1e-5)
                    fail_msg("%s %s brick %d: max abs diff %g > 1e-5", specs[k], cams[c].name,
                             bricks[b], d);
                assert_true(st.bricks_drawn > 1);
                image_free(im);
                store_close(s);
            }
            image_free(ref);
        }
        tf_free(&tf);
        store_close(mono);
    }
}

/* A 2x2 wall with zero mullions equals one tile of the canvas cut in four. */
static void test_wall_equals_one_tile(void **state)
{
    (void)state;
    struct store *s = make_store("marschner-lobb:32", 16);
    struct tf tf = the_tf(s, "rainbow");
    struct cam c = {"oblique", 25, 30, 1.4, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 2 * 37, 2 * 29, &v);
    struct image *whole = render(s, &tf, &v, 0, 0, 74, 58, &R1, NULL);
    for (int t = 0; t < 4; t++) {
        int col = t % 2, row = t / 2;
        struct image *im = render(s, &tf, &v, col * 37, row * 29, 37, 29, &R1, NULL);
        struct image *cut = image_new(37, 29);
        for (int j = 0; j < 29; j++)
            memcpy(cut->rgba + 4 * j * 37, whole->rgba + 4 * ((row * 29 + j) * 74 + col * 37),
                   sizeof(float) * 4 * 37);
        double d = max_abs(im, cut);
        if (d > 1e-5)
            fail_msg("tile %d: max abs diff %g", t, d);
        image_free(cut);
        image_free(im);
    }
    image_free(whole);
    tf_free(&tf);
    store_close(s);
}

/* PSNR against the float64 reference at sampling 1 and 4 (thresholds set
 * from measurements on PoCL, see the table) and convergence 1, 2, 4, 8. */
static void test_accuracy_against_reference(void **state)
{
    (void)state;
    static const struct { const char *spec; int brick; } scenes[] = {
        {"marschner-lobb:41", 16}, {"demo:40", 16}};
    for (size_t k = 0; k < 2; k++) {
        struct store *s = make_store(scenes[k].spec, scenes[k].brick);
        double face = (double)(scenes[k].brick - 1) + 0.5;  /* first brick face, x */
        const struct cam cams[] = {
            {"axis", 0, 0, 1.3, 0, {0}, {0}},
            {"oblique", 35, 25, 1.4, 0, {0}, {0}},
            {"grazing", 89, 0, 1.3, 0, {0}, {0}},
            {"inside", 30, 15, 0.15, 0, {0}, {0}},
            {"brick-face", 0, 0, 0, 1, {face, -30, 20.5}, {face, 20, 20.5}},
        };
        struct tf tf = the_tf(s, "rainbow");
        /* PSNR (dB) measured at sampling 1, 2, 4, 8 per scene and camera */
        static const double measured[2][5][4] = {
            {{39.6, 49.5, 49.8, 63.4}, {29.4, 34.5, 42.2, 50.3}, {31.1, 33.3, 46.4, 48.7},
             {36.2, 43.7, 51.0, 57.9}, {34.9, 36.8, 43.1, 49.2}},
            {{41.6, 52.0, 64.3, 77.8}, {45.2, 54.5, 62.0, 68.5}, {42.8, 52.9, 61.4, 68.4},
             {24.7, 41.5, 54.3, 63.0}, {36.0, 43.5, 55.7, 66.9}}};
        for (size_t c = 0; c < sizeof cams / sizeof cams[0]; c++) {
            struct view v;
            make_view(s, &cams[c], 48, 40, &v);
            struct image *ref = reference(s, &tf, &v, 0, 0, 48, 40, -1);
            double p[4];
            double a[4];
            static const double rates[] = {1, 2, 4, 8};
            for (int r = 0; r < 4; r++) {
                struct rset rs = R1;
                rs.sampling = rates[r];
                struct image *im = render(s, &tf, &v, 0, 0, 48, 40, &rs, NULL);
                p[r] = psnr(im, ref);
                a[r] = alpha_sum(im);
                image_free(im);
            }
            print_message("%-18s %-10s PSNR s1 %.1f s2 %.1f s4 %.1f s8 %.1f dB; alpha sum %.2f %.2f %.2f %.2f ref %.2f\n",
                          scenes[k].spec, cams[c].name, p[0], p[1], p[2], p[3], a[0], a[1], a[2],
                          a[3], alpha_sum(ref));
            /* floors 3 dB under what each case measures (PoCL, this code;
             * README's accuracy table) */
            for (int r = 0; r < 4; r++)
                if (p[r] < measured[k][c][r] - 3.0)
                    fail_msg("%s %s sampling %g: %.1f dB, measured %.1f", scenes[k].spec,
                             cams[c].name, rates[r], p[r], measured[k][c][r]);
            assert_true(p[2] > p[0]);
            assert_true(p[3] > p[1]);
            /* opacity correction keeps the intensity independent of the rate */
            for (int r = 0; r < 4; r++)
                assert_true(fabs(a[r] - alpha_sum(ref)) <= 0.01 * alpha_sum(ref));
            image_free(ref);
        }
        tf_free(&tf);
        store_close(s);
    }
}

/* Image and buffer device bricks give the same picture. */
static void test_image_and_buffer_bricks(void **state)
{
    (void)state;
    struct store *s = make_store("demo:33,30,28", 16);
    struct tf tf = the_tf(s, "ct-bone");
    struct cam c = {"oblique", 50, 30, 1.4, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 48, 40, &v);
    struct rset img = R1;
    img.bricks = BWCL_IMAGE;
    struct image *a = render(s, &tf, &v, 0, 0, 48, 40, &R1, NULL);
    struct image *b = render(s, &tf, &v, 0, 0, 48, 40, &img, NULL);
    double d = max_abs(a, b);
    print_message("image vs buffer: max abs %g, PSNR %.1f dB\n", d, psnr(a, b));
    /* measured 8.3e-7 on PoCL (both forms run in float there); a GPU's
     * texture unit interpolates with 8-bit weights: tools/gpu_check.sh
     * allows 4e-3 on hardware */
    assert_true(d <= 1e-5);
    image_free(a);
    image_free(b);
    tf_free(&tf);
    store_close(s);
}

/* A camera looking away, a 1x1-pixel tile, a 1x1x1 volume. */
static void test_edge_cases(void **state)
{
    (void)state;
    struct store *s = make_store("marschner-lobb:32", 16);
    struct tf tf = the_tf(s, "rainbow");
    struct cam away = {"away", 0, 0, 0, 1, {16, -40, 16}, {16, -80, 16}};
    struct view v;
    make_view(s, &away, 32, 24, &v);
    struct render_stats st;
    struct image *im = render(s, &tf, &v, 0, 0, 32, 24, &R1, &st);
    assert_int_equal(st.bricks_drawn, 0);
    assert_true(alpha_sum(im) == 0.0);
    image_free(im);

    struct cam c = {"oblique", 30, 20, 1.5, 0, {0}, {0}};
    make_view(s, &c, 32, 24, &v);
    struct image *full = render(s, &tf, &v, 0, 0, 32, 24, &R1, NULL);
    for (int k = 0; k < 3; k++) {
        int x = 16 + 3 * k, y = 12 - 2 * k;
        struct image *px = render(s, &tf, &v, x, y, 1, 1, &R1, NULL);
        for (int ch = 0; ch < 4; ch++)
            assert_true(fabsf(px->rgba[ch] - full->rgba[4 * (y * 32 + x) + ch]) <= 1e-6f);
        image_free(px);
    }
    image_free(full);
    tf_free(&tf);
    store_close(s);

    struct store *one = make_store("gradient:1", 8);
    tf = the_tf(one, "grey");
    struct cam c1 = {"oblique", 20, 20, 2, 0, {0}, {0}};
    make_view(one, &c1, 16, 12, &v);
    struct tf flat;
    assert_int_equal(tf_parse("grey", &flat), 0);
    tf_rescale(&flat, -1, 1);  /* the volume's one value (0) sits mid-ramp */
    struct rset fine = R1;
    fine.sampling = 64;
    struct image *a = render(one, &flat, &v, 0, 0, 16, 12, &fine, NULL);
    struct image *ref = reference(one, &flat, &v, 0, 0, 16, 12, -1);
    print_message("1x1x1: max abs %g alpha sums %g %g\n", max_abs(a, ref), alpha_sum(a), alpha_sum(ref));
    assert_true(alpha_sum(ref) > 0.1);
    assert_true(max_abs(a, ref) <= 1e-2);
    assert_true(fabs(alpha_sum(a) - alpha_sum(ref)) <= 0.01 * alpha_sum(ref));
    image_free(a);
    image_free(ref);
    tf_free(&flat);
    tf_free(&tf);
    store_close(one);
}

/* Empty-space skipping drops transparent bricks without changing pixels. */
static void test_empty_space_skipping(void **state)
{
    (void)state;
    struct store *s = make_store("demo:40", 8);
    struct tf tf;
    assert_int_equal(tf_parse("ct-bone", &tf), 0);
    double lo, hi;
    store_value_range(s, &lo, &hi);
    tf_rescale(&tf, lo, hi);
    struct cam c = {"oblique", 30, 20, 1.5, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 40, 30, &v);
    struct rset noskip = R1;
    noskip.skip = 0;
    struct render_stats a, b;
    struct image *x = render(s, &tf, &v, 0, 0, 40, 30, &R1, &a);
    struct image *y = render(s, &tf, &v, 0, 0, 40, 30, &noskip, &b);
    print_message("bricks drawn with skipping %lld, without %lld\n", (long long)a.bricks_drawn,
                  (long long)b.bricks_drawn);
    assert_true(a.bricks_drawn < b.bricks_drawn);
    assert_true(max_abs(x, y) == 0.0);
    image_free(x);
    image_free(y);
    tf_free(&tf);
    store_close(s);
}

/* The default early termination (1 - q/2 for the output quantum q) changes
 * no pixel by more than q/2 against no termination at all, and 0.99 (the
 * old default) changes some by more than an 8-bit step. */
static void test_default_ert(void **state)
{
    (void)state;
    assert_true(fabs(render_default_ert(0, 0) - (1.0 - 0.5 / 255.0)) < 1e-15);
    assert_true(fabs(render_default_ert(1, 0) - (1.0 - 0.5 / 65535.0)) < 1e-15);
    assert_true(fabs(render_default_ert(0, 1) - (1.0 - ldexp(1.0, -12))) < 1e-15);
    assert_true(fabs(render_default_ert(1, 1) - (1.0 - 0.5 / 65535.0)) < 1e-15);
    struct store *s = make_store("demo:40", 16);
    struct tf tf = the_tf(s, "ct-bone");
    struct cam c = {"oblique", 35, 25, 1.4, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 48, 40, &v);
    struct image *full = render(s, &tf, &v, 0, 0, 48, 40, &R1, NULL);
    const double q[2] = {1.0 / 255.0, 1.0 / 65535.0};
    for (int bits16 = 0; bits16 < 2; bits16++) {
        struct rset rs = R1;
        rs.ert = render_default_ert(bits16, 0);
        struct image *im = render(s, &tf, &v, 0, 0, 48, 40, &rs, NULL);
        double d = max_abs(im, full);
        print_message("ert %.8f: max abs %.3g against no termination (bound %.3g)\n", rs.ert, d,
                      q[bits16] / 2);
        assert_true(d <= q[bits16] / 2 + 1e-6);
        image_free(im);
    }
    struct rset old = R1;
    old.ert = 0.99;
    struct image *im = render(s, &tf, &v, 0, 0, 48, 40, &old, NULL);
    double d = max_abs(im, full);
    print_message("ert 0.99: max abs %.3g\n", d);
    assert_true(d > 1.0 / 255.0);
    image_free(im);
    image_free(full);
    tf_free(&tf);
    store_close(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bricked_equals_monolithic),
        cmocka_unit_test(test_wall_equals_one_tile),
        cmocka_unit_test(test_accuracy_against_reference),
        cmocka_unit_test(test_image_and_buffer_bricks),
        cmocka_unit_test(test_edge_cases),
        cmocka_unit_test(test_empty_space_skipping),
        cmocka_unit_test(test_default_ert),
    };
    /* No OpenCL device is a failure, unless BRICKWALL_NO_DEVICE=1 says this
     * machine has none (exit 77: run.sh's skip, itself a failure under CI). */
    struct bwcl_opts probe = {-1, BWCL_AUTO, BW_U16};
    struct bwcl *cl = bwcl_create(&probe);
    if (!cl && strncmp(bw_errmsg(), "no OpenCL", 9) == 0) {
        const char *nd = getenv("BRICKWALL_NO_DEVICE");
        if (nd && strcmp(nd, "1") == 0) {
            printf("test_render: %s\nSKIP: BRICKWALL_NO_DEVICE=1, no OpenCL device\n",
                   bw_errmsg());
            return 77;
        }
        fprintf(stderr, "test_render: FAIL: %s; install an OpenCL driver (make installs "
                        "pocl-opencl-icd), or set BRICKWALL_NO_DEVICE=1 on a machine "
                        "without one\n", bw_errmsg());
        return 1;
    }
    bwcl_destroy(cl);   /* any other error: the tests say it */
    return cmocka_run_group_tests(tests, setup, teardown);
}
