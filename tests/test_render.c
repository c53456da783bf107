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

/* ------------------------------------------------------------------ */
/* Pre-integrated classification and jitter                            */

static const struct rmode PRE = {BW_CLASSIFY_PRE, 0, 0};
static const struct rmode JIT = {BW_CLASSIFY_POST, 1, 0};
static const struct rmode PREJIT = {BW_CLASSIFY_PRE, 1, 0};
static const struct rmode POST = {BW_CLASSIFY_POST, 0, 0};

/* A view down -z from (cx, cy, top) over a 1x1 canvas: its one ray is
 * exactly (0, 0, -1). */
static void down_view(const struct store *s, double cx, double cy, double top,
                      struct view *v)
{
    struct camera cam = {0};
    double lo[3], hi[3];
    oct_volume_box(store_layout(s), lo, hi);
    cam.position[0] = cam.focal_point[0] = cx;
    cam.position[1] = cam.focal_point[1] = cy;
    cam.position[2] = top;
    cam.focal_point[2] = 0;
    cam.view_up[1] = 1;
    cam.view_angle = 30;
    assert_int_equal(camera_view(&cam, lo, hi, 0, 1, 0, 1, 1, v), 0);
    assert_true(v->dir[0] == 0 && v->dir[1] == 0 && v->dir[2] == -1);
}

/* A TF (input units over [lo, hi]) transparent but for a triangle of
 * opacity peak over [c - w, c + w], colours from blue through yellow to
 * red. */
static struct tf spike_tf(double lo, double hi, double c, double w, double peak)
{
    struct tf tf;
    assert_int_equal(tf_parse("rainbow", &tf), 0);
    tf_rescale(&tf, lo, hi);
    struct tf_alpha_point *pts = malloc(5 * sizeof *pts);
    assert_non_null(pts);
    pts[0] = (struct tf_alpha_point){lo, 0, 0.5, 0};
    pts[1] = (struct tf_alpha_point){c - w, 0, 0.5, 0};
    pts[2] = (struct tf_alpha_point){c, peak, 0.5, 0};
    pts[3] = (struct tf_alpha_point){c + w, 0, 0.5, 0};
    pts[4] = (struct tf_alpha_point){hi, 0, 0.5, 0};
    free(tf.alpha);
    tf.alpha = pts;
    tf.n_alpha = 5;
    return tf;
}

/*
 * A feature thinner than the value change between two samples.  The
 * gradient 8x8x17 rises 4096 stored units a voxel along z; one ray runs
 * down its axis at sampling 1, so its samples see the values 30720, 34816
 * and so on.  The TF is transparent but for a triangle of opacity 0.99
 * over 1200 values centred on 32768, between two samples: post-
 * classification sees nothing, pre-integration must give the slab its
 * exact opacity 1 - exp(-int tau dz), tau = -log(1 - alpha(v(z)))/s0, with
 * v(z) the data's interpolated value (piecewise linear between voxel
 * centres) -- integrated here in double from the TF itself.
 */
static void test_pre_catches_thin_spike(void **state)
{
    (void)state;
    struct store *s = make_store("gradient:8,8,17", 8);
    struct tf tf = spike_tf(0, 65535, 32768, 600, 0.99);
    /* the exact optical depth: v(z) is linear between voxel centres z =
     * k + 0.5, holding round(65535 k / 16) */
    double depth = 0;
    for (int k = 0; k < 16; k++) {
        double v0 = round(65535.0 * k / 16), v1 = round(65535.0 * (k + 1) / 16);
        const int m = 200000;
        for (int q = 0; q < m; q++) {
            double rgba[4], v = v0 + (v1 - v0) * (q + 0.5) / m;
            tf_eval(&tf, v, rgba);
            depth += -log1p(-rgba[3]) / m;   /* dz = 1/m, s0 = 1 */
        }
    }
    double want = -expm1(-depth);
    struct view v;
    down_view(s, 4.0, 4.0, 37.0, &v);   /* samples at z = 37 - k: integers */
    double got[4];
    const struct rmode *modes[4] = {&POST, &PRE, &PREJIT, &JIT};
    for (int m = 0; m < 4; m++) {
        struct image *im = render_mode(s, &tf, &v, 0, 0, 1, 1, &R1, modes[m], NULL);
        got[m] = im->rgba[3];
        image_free(im);
    }
    print_message("thin spike: exact opacity %.5f; post %.5f, pre %.5f (%.2f%% off), pre + "
                  "jitter %.5f, post + jitter %.5f\n", want, got[0], got[1],
                  100 * fabs(got[1] - want) / want, got[2], got[3]);
    assert_true(want > 0.15 && want < 0.5);
    assert_true(got[0] < 1e-6);                       /* post misses it */
    assert_true(fabs(got[1] - want) <= 0.01 * want);  /* pre within 1% */
    assert_true(fabs(got[2] - want) <= 0.01 * want);  /* wherever the samples sit */
    tf_free(&tf);
    store_close(s);
}

/* Pre- and post-classification converge to the same picture: their
 * difference falls as the sampling rises, and at 16 samples per voxel they
 * agree to 45 dB; at sampling 1 pre is the closer to the reference. */
static void test_pre_post_converge(void **state)
{
    (void)state;
    static const struct { const char *spec, *tf; } scenes[] = {
        {"marschner-lobb:41", "rainbow"}, {"demo:40", "ct-bone"}};
    for (size_t k = 0; k < 2; k++) {
        struct store *s = make_store(scenes[k].spec, 16);
        struct tf tf = the_tf(s, scenes[k].tf);
        struct cam c = {"oblique", 35, 25, 1.4, 0, {0}, {0}};
        struct view v;
        make_view(s, &c, 48, 40, &v);
        static const double rates[] = {1, 4, 16};
        double d[3];
        for (int r = 0; r < 3; r++) {
            struct rset rs = R1;
            rs.sampling = rates[r];
            struct image *a = render_mode(s, &tf, &v, 0, 0, 48, 40, &rs, &POST, NULL);
            struct image *b = render_mode(s, &tf, &v, 0, 0, 48, 40, &rs, &PRE, NULL);
            d[r] = psnr(a, b);
            image_free(a);
            image_free(b);
        }
        print_message("%-18s pre vs post: s1 %.1f s4 %.1f s16 %.1f dB\n", scenes[k].spec,
                      d[0], d[1], d[2]);
        assert_true(d[0] < d[1] && d[1] < d[2]);
        assert_true(d[2] >= 45.0);
        tf_free(&tf);
        store_close(s);
    }
}

/* Invariant 1 with --classify pre and --jitter: brick size (8, 16, 24
 * against one brick) and a wall of four tiles against one canvas change no
 * pixel by more than 1e-5 (with empty-space skipping off: see the end). */
static void test_pre_jitter_decomposition(void **state)
{
    (void)state;
    static const char *specs[] = {"marschner-lobb:32", "demo:33,30,28"};
    static const struct cam cams[] = {{"oblique", 30, 20, 1.5, 0, {0}, {0}},
                                      {"inside", 40, 10, 0.2, 0, {0}, {0}}};
    const struct rmode *modes[3] = {&PRE, &JIT, &PREJIT};
    static const char *names[3] = {"pre", "jitter", "pre+jitter"};
    struct rset rs = R1;
    rs.skip = 0;
    for (size_t k = 0; k < 2; k++) {
        struct store *mono = make_store(specs[k], 64);
        struct tf tf = the_tf(mono, "rainbow");
        for (int m = 0; m < 3; m++) {
            double worst = 0;
            for (size_t c = 0; c < 2; c++) {
                struct view v;
                make_view(mono, &cams[c], 64, 48, &v);
                struct image *ref = render_mode(mono, &tf, &v, 0, 0, 64, 48, &rs, modes[m], NULL);
                assert_true(alpha_sum(ref) > 1.0);
                static const int bricks[] = {8, 16, 24};
                for (int b = 0; b < 3; b++) {
                    struct store *s = make_store(specs[k], bricks[b]);
                    struct image *im = render_mode(s, &tf, &v, 0, 0, 64, 48, &rs, modes[m], NULL);
                    worst = fmax(worst, max_abs(im, ref));
                    image_free(im);
                    store_close(s);
                }
                /* four tiles of 32x24 */
                for (int t = 0; t < 4; t++) {
                    int x0 = 32 * (t % 2), y0 = 24 * (t / 2);
                    struct image *im = render_mode(mono, &tf, &v, x0, y0, 32, 24, &rs,
                                                   modes[m], NULL);
                    for (int y = 0; y < 24; y++)
                        for (int x = 0; x < 32; x++)
                            for (int ch = 0; ch < 4; ch++)
                                worst = fmax(worst, fabs(im->rgba[4 * (y * 32 + x) + ch] -
                                                         ref->rgba[4 * ((y0 + y) * 64 + x0 + x) + ch]));
                    image_free(im);
                }
                image_free(ref);
            }
            print_message("%-18s %-10s bricks 8/16/24 and 4 tiles vs one: max abs %.2g\n",
                          specs[k], names[m], worst);
            assert_true(worst <= 1e-5);
        }
        tf_free(&tf);
        store_close(mono);
    }
    /* With empty-space skipping a ray restarts after each skipped brick
     * (post-classification does not notice: it has no segments), so brick
     * size moves pre's pixels next to skipped bricks: measured on the demo
     * under ct-bone (air bricks skipped), bounded here. */
    struct store *mono = make_store("demo:33,30,28", 64);
    struct tf tf = the_tf(mono, "ct-bone");
    struct view v;
    make_view(mono, &cams[0], 64, 48, &v);
    struct image *ref = render_mode(mono, &tf, &v, 0, 0, 64, 48, &R1, &PRE, NULL);
    double worst = 0;
    int64_t skipped = 0;
    for (int b = 8; b <= 16; b += 8) {
        struct store *s = make_store("demo:33,30,28", b);
        struct render_stats st = {0}, all = {0};
        struct rset noskip = R1;
        noskip.skip = 0;
        struct image *im = render_mode(s, &tf, &v, 0, 0, 64, 48, &R1, &PRE, &st);
        struct image *full = render_mode(s, &tf, &v, 0, 0, 64, 48, &noskip, &PRE, &all);
        worst = fmax(worst, max_abs(im, ref));
        assert_true(max_abs(full, ref) <= 1e-5);
        skipped += all.bricks_drawn - st.bricks_drawn;
        image_free(im);
        image_free(full);
        store_close(s);
    }
    print_message("demo:33,30,28      pre, empty-space skipping: %lld bricks skipped, bricks "
                  "8/16 vs one: max abs %.2g\n", (long long)skipped, worst);
    assert_true(skipped > 0);
    assert_true(worst <= 2e-3);   /* measured 5.4e-4 */
    image_free(ref);
    tf_free(&tf);
    store_close(mono);
}

/* The same with levels of detail: a cut mixing levels, drawn as a 2x1 wall
 * of tiles and as one canvas, with pre and jitter (the per-pixel state
 * carries the previous sample's value across level boundaries). */
static void test_pre_jitter_lod_tiles(void **state)
{
    (void)state;
    struct store *s = make_store("demo:128", 32);
    struct tf tf = the_tf(s, "rainbow");
    struct cam c = {"close", 40, 25, 0.9, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 200, 90, &v);
    struct lod_params lp = {.error_px = 2, .hysteresis = 0.1, .max_level = -1};
    struct lod_cut cut = {0};
    struct image *post = render_pass_mode(s, &tf, &v, 0, 0, 200, 90, &R1, &POST, &lp, &cut, -1,
                                          NULL);
    int lmin = 99, lmax = 0;
    for (int64_t i = 0; i < cut.n; i++)
        if (cut.nodes[i].state == LOD_LEAF) {
            lmin = cut.nodes[i].level < lmin ? cut.nodes[i].level : lmin;
            lmax = cut.nodes[i].level > lmax ? cut.nodes[i].level : lmax;
        }
    assert_true(lmin < lmax);
    struct image *whole = render_pass_mode(s, &tf, &v, 0, 0, 200, 90, &R1, &PREJIT, NULL, &cut,
                                           -1, NULL);
    double worst = 0;
    for (int t = 0; t < 2; t++) {
        int64_t x0 = t ? 104 : 0;
        struct image *tile = render_pass_mode(s, &tf, &v, x0, 0, 96, 90, &R1, &PREJIT, NULL,
                                              &cut, -1, NULL);
        for (int y = 0; y < 90; y++)
            for (int x = 0; x < 96; x++)
                for (int ch = 0; ch < 4; ch++)
                    worst = fmax(worst, fabs(tile->rgba[4 * (y * 96 + x) + ch] -
                                             whole->rgba[4 * (y * 200 + x + x0) + ch]));
        image_free(tile);
    }
    double p = psnr(post, whole);
    print_message("LOD levels %d-%d, pre + jitter: 2 tiles vs one canvas max abs %.2g; %.1f dB "
                  "from post\n", lmin, lmax, worst, p);
    assert_true(worst <= 1e-6);
    assert_true(p > 25 && p < 200);
    image_free(post);
    image_free(whole);
    lod_cut_free(&cut);
    tf_free(&tf);
    store_close(s);
}

/* Energy of e = a - b (all channels) and of its low frequencies: e blurred
 * by a (2r+1)^2 box (clamped at the edges), summed over the pixels. */
static void error_energy(const struct image *a, const struct image *b, int r, double *all,
                         double *low)
{
    int w = a->w, h = a->h;
    *all = *low = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 4; c++) {
                double e = a->rgba[4 * (y * w + x) + c] - b->rgba[4 * (y * w + x) + c];
                double sum = 0;
                int n = 0;
                for (int dy = -r; dy <= r; dy++)
                    for (int dx = -r; dx <= r; dx++) {
                        int xx = x + dx, yy = y + dy;
                        if (xx < 0 || yy < 0 || xx >= w || yy >= h)
                            continue;
                        int q = 4 * (yy * w + xx) + c;
                        sum += a->rgba[q] - b->rgba[q];
                        n++;
                    }
                *all += e * e;
                *low += (sum / n) * (sum / n);
            }
}

/*
 * Wood grain.  At sampling 0.5 the samples of neighbouring pixels sit on
 * the same planes, so their errors against the reference line up into
 * rings; jitter moves each pixel's planes by its own fraction of a step,
 * which breaks the rings into noise of about the same energy.  Measured on
 * 256x192 views (the rings are several pixels apart): the error's low
 * frequencies (a 7x7 box blur of the error image) lose half to six
 * sevenths of their energy with jitter, and the PSNR stays within 0.3 dB;
 * the bounds sit just above the measurement.
 */
static void test_jitter_breaks_wood_grain(void **state)
{
    (void)state;
    /* bound[0]: post, bound[1]: pre (0: not measured) */
    static const struct { const char *spec, *tf; double bound[2]; } scenes[] = {
        {"demo:40", "rainbow", {0.2, 0}}, {"demo:40", "ct-bone", {0.5, 0}},
        {"marschner-lobb:41", "rainbow", {0.55, 0.7}}};
    for (size_t k = 0; k < sizeof scenes / sizeof scenes[0]; k++) {
        struct store *s = make_store(scenes[k].spec, 16);
        struct tf tf = the_tf(s, scenes[k].tf);
        struct cam c = {"oblique", 35, 25, 1.2, 0, {0}, {0}};
        struct view v;
        make_view(s, &c, 256, 192, &v);
        struct image *ref = reference(s, &tf, &v, 0, 0, 256, 192, -1);
        struct rset rs = R1;
        rs.sampling = 0.5;
        for (int pre = 0; pre < 2; pre++) {
            if (scenes[k].bound[pre] == 0)
                continue;
            double all[2], low[2], p[2];
            const struct rmode *modes[2] = {pre ? &PRE : &POST, pre ? &PREJIT : &JIT};
            for (int m = 0; m < 2; m++) {
                struct image *im = render_mode(s, &tf, &v, 0, 0, 256, 192, &rs, modes[m], NULL);
                error_energy(im, ref, 3, &all[m], &low[m]);
                p[m] = psnr(im, ref);
                image_free(im);
            }
            print_message("%-18s %-8s %s sampling 0.5: error energy %.1f -> %.1f with jitter, "
                          "its low frequencies %.1f -> %.1f (%.2f); PSNR %.2f -> %.2f dB\n",
                          scenes[k].spec, scenes[k].tf, pre ? "pre " : "post", all[0], all[1],
                          low[0], low[1], low[1] / low[0], p[0], p[1]);
            assert_true(low[1] < scenes[k].bound[pre] * low[0]);
            assert_true(p[1] > p[0] - 0.3);
        }
        image_free(ref);
        tf_free(&tf);
        store_close(s);
    }
}

/*
 * PSNR against the float64 reference for post, pre, jitter and both, at
 * sampling 0.5, 1 and 2 (the README's table): Marschner-Lobb under the
 * rainbow ramp, the demo under ct-bone, and the demo under a thin spike
 * of opacity (2% of the range wide).  Every mode converges (2 beats 0.5
 * by 4 dB); pre gains at least 7 dB on Marschner-Lobb (whose rays enter
 * and leave through material: pre integrates each ray over exactly its
 * path, post's first sample stands for a whole step before it) and on the
 * spike (which post's samples step over); on the demo under ct-bone pre
 * loses up to 6.5 dB at sampling 0.5, 1.5 dB at 2: its value runs straight
 * between samples, which cuts the peaks of its thin shells (post's point
 * samples are unbiased there).  Thresholds under the measurement.
 */
static void test_modes_against_reference(void **state)
{
    (void)state;
    const struct rmode *modes[4] = {&POST, &PRE, &JIT, &PREJIT};
    static const char *names[4] = {"post", "pre", "jitter", "pre+jitter"};
    static const double rates[3] = {0.5, 1, 2};
    for (int k = 0; k < 3; k++) {
        struct store *s = make_store(k ? "demo:40" : "marschner-lobb:41", 16);
        struct tf tf;
        if (k < 2) {
            tf = the_tf(s, k ? "ct-bone" : "rainbow");
        } else {
            double lo, hi;
            store_value_range(s, &lo, &hi);
            tf = spike_tf(lo, hi, lo + 0.5 * (hi - lo), 0.02 * (hi - lo), 0.9);
        }
        static const char *scene[3] = {"ML 41^3 rainbow", "demo 40^3 ct-bone",
                                       "demo 40^3 spike"};
        struct cam c = {"oblique", 35, 25, 1.4, 0, {0}, {0}};
        struct view v;
        make_view(s, &c, 96, 80, &v);
        struct image *ref = reference(s, &tf, &v, 0, 0, 96, 80, -1);
        double p[4][3];
        for (int m = 0; m < 4; m++) {
            for (int r = 0; r < 3; r++) {
                struct rset rs = R1;
                rs.sampling = rates[r];
                struct image *im = render_mode(s, &tf, &v, 0, 0, 96, 80, &rs, modes[m], NULL);
                p[m][r] = psnr(im, ref);
                image_free(im);
            }
            print_message("%-18s %-10s PSNR s0.5 %.1f s1 %.1f s2 %.1f dB\n", scene[k],
                          names[m], p[m][0], p[m][1], p[m][2]);
            assert_true(p[m][2] > p[m][0] + 4);
        }
        for (int r = 0; r < 3; r++) {
            if (k == 1)
                assert_true(p[1][r] > p[0][r] - (r == 2 ? 2.0 : 7.0));
            else
                assert_true(p[1][r] > p[0][r] + 7);
            /* jitter changes little here (its gain is in the kind of error) */
            assert_true(fabs(p[2][r] - p[0][r]) < 1.5 && fabs(p[3][r] - p[1][r]) < 1.5);
        }
        image_free(ref);
        tf_free(&tf);
        store_close(s);
    }
}

/*
 * Views where methods fail, on walls of 20:1 and 1:20 (160x8 and 8x160
 * canvases, Marschner-Lobb 41^3 in bricks of 16): the eye 0.001 outside
 * the box, exactly on its outer face, inside a brick.  Expected: against
 * the float64 reference at sampling 4, PSNR no more than 3 dB under what
 * each case measured (the floors below), the summed opacity within 1% of
 * the reference's (opacity correction holds at any view), and the wall
 * drawn as 4 tiles bit-identical to one tile (the brick-local sample frame
 * depends on the brick and the view, not the tile).
 */
static void test_extreme_views(void **state)
{
    (void)state;
    struct store *s = make_store("marschner-lobb:41", 16);
    struct tf tf = the_tf(s, "rainbow");
    const struct cam cams[] = {
        {"just outside", 0, 0, 0, 1, {-1e-3, 10.3, 25.1}, {30, 20.2, 18.7}},
        {"on the face", 0, 0, 0, 1, {0.0, 12.7, 22.3}, {30, 20, 18}},
        {"inside brick", 0, 0, 0, 1, {20.2, 21.7, 19.6}, {35, 30, 10}},
    };
    static const int walls[2][2] = {{160, 8}, {8, 160}};
    /* PSNR (dB) measured, per camera and wall */
    static const double measured[3][2] = {{37.2, 45.7}, {35.7, 41.1}, {40.4, 55.1}};
    struct rset rs = R1;
    rs.sampling = 4;
    for (int c = 0; c < 3; c++)
        for (int w = 0; w < 2; w++) {
            int W = walls[w][0], H = walls[w][1];
            struct view v;
            make_view(s, &cams[c], W, H, &v);
            struct image *ref = reference(s, &tf, &v, 0, 0, W, H, -1);
            struct image *im = render(s, &tf, &v, 0, 0, W, H, &rs, NULL);
            double p = psnr(im, ref);
            print_message("%-13s %3dx%-3d PSNR %.1f dB, alpha sum %.3f ref %.3f\n", cams[c].name,
                          W, H, p, alpha_sum(im), alpha_sum(ref));
            if (p < measured[c][w] - 3.0)
                fail_msg("%s %dx%d: %.1f dB, measured %.1f", cams[c].name, W, H, p,
                         measured[c][w]);
            assert_true(alpha_sum(ref) > 0.5);
            assert_true(fabs(alpha_sum(im) - alpha_sum(ref)) <= 0.01 * alpha_sum(ref));
            /* four tiles along the long side */
            for (int t = 0; t < 4; t++) {
                int x0 = w == 0 ? t * W / 4 : 0, y0 = w == 0 ? 0 : t * H / 4;
                int tw = w == 0 ? W / 4 : W, th = w == 0 ? H : H / 4;
                struct image *part = render(s, &tf, &v, x0, y0, tw, th, &rs, NULL);
                for (int j = 0; j < th; j++)
                    assert_memory_equal(part->rgba + 4 * (size_t)j * tw,
                                        im->rgba + 4 * ((size_t)(y0 + j) * W + x0),
                                        4 * (size_t)tw * sizeof *im->rgba);
                image_free(part);
            }
            image_free(im);
            image_free(ref);
        }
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
        cmocka_unit_test(test_extreme_views),
        cmocka_unit_test(test_empty_space_skipping),
        cmocka_unit_test(test_default_ert),
        cmocka_unit_test(test_pre_catches_thin_spike),
        cmocka_unit_test(test_pre_post_converge),
        cmocka_unit_test(test_pre_jitter_decomposition),
        cmocka_unit_test(test_pre_jitter_lod_tiles),
        cmocka_unit_test(test_jitter_breaks_wood_grain),
        cmocka_unit_test(test_modes_against_reference),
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
