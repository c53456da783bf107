/*
 * test_colour.c - colour (rgba8) volumes end to end: an RGBA TIFF written
 * here with libtiff, prepped into a store, rendered by the renderer (buffer
 * and image bricks, the finest and a coarser level, three sampling rates,
 * luminance and every channel as the TF's scalar) and compared with the
 * float64 reference of the same level and scalar.  Also: opacity read from
 * the alpha channel leaves exactly transparent what has alpha 0 and skips
 * its bricks; pre-integration is refused for colour in one line.
 *
 * The volume: a smooth colour field (r, g, b vary along unlike directions)
 * inside a ball, fading to black outside it, and an alpha channel that is
 * 0 on the half x < NX/2 and the ball's fade elsewhere.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "renderlib.h"
#include "cl.h"
#include "histo.h"

#include <tiffio.h>

enum { NX = 48, NY = 40, NZ = 30, W = 48, H = 40 };

static const struct rset R1 = {-1, 1, 1.0, BWCL_BUFFER, 1};

static double clamp01(double x) { return x < 0 ? 0 : x > 1 ? 1 : x; }

/* Channel c of voxel (x, y, z), 0..255. */
static uint8_t chan(int x, int y, int z, int c)
{
    double dx = (x + 0.5) / NX - 0.5, dy = (y + 0.5) / NY - 0.5, dz = (z + 0.5) / NZ - 0.5;
    double m = clamp01(1.7 - 4.0 * sqrt(dx * dx + dy * dy + dz * dz));
    double v;
    switch (c) {
    case 0: v = m * (0.5 + 0.5 * sin(0.21 * x + 0.1 * z)); break;
    case 1: v = m * (0.5 + 0.5 * cos(0.17 * y + 0.05 * x)); break;
    case 2: v = m * (double)z / (NZ - 1); break;
    default: v = x < NX / 2 ? 0.0 : m; break;
    }
    return (uint8_t)lround(255.0 * v);
}

/* The volume as one multi-page RGBA TIFF (Deflate strips) in the scratch
 * directory; its path. */
static const char *write_volume(void)
{
    static char path[600];
    snprintf(path, sizeof path, "%s/colour.tif", tmpdir);
    TIFF *tif = TIFFOpen(path, "w");
    assert_non_null(tif);
    uint8_t row[4 * NX];
    uint16_t extra = EXTRASAMPLE_UNASSALPHA;
    for (int z = 0; z < NZ; z++) {
        assert_true(TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, NX));
        assert_true(TIFFSetField(tif, TIFFTAG_IMAGELENGTH, NY));
        assert_true(TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, 8));
        assert_true(TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 4));
        assert_true(TIFFSetField(tif, TIFFTAG_EXTRASAMPLES, 1, &extra));
        assert_true(TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_RGB));
        assert_true(TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG));
        assert_true(TIFFSetField(tif, TIFFTAG_COMPRESSION, COMPRESSION_ADOBE_DEFLATE));
        assert_true(TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 8));
        for (int y = 0; y < NY; y++) {
            for (int x = 0; x < NX; x++)
                for (int c = 0; c < 4; c++)
                    row[4 * x + c] = chan(x, y, z, c);
            assert_int_equal(TIFFWriteScanline(tif, row, (uint32_t)y, 0), 1);
        }
        assert_true(TIFFWriteDirectory(tif));
    }
    TIFFClose(tif);
    return path;
}

static struct store *colour_store(void)
{
    struct store *s = make_store_file(write_volume(), "colour", 16);
    assert_int_equal(store_meta(s)->type, BW_RGBA8);
    return s;
}

/* PSNR of the renderer against the reference at levels finest and
 * finest - 1, sampling 1, 2, 4, buffer and image bricks, for each scalar
 * the TF can read; floors 3 dB under what was measured (PoCL). */
static void test_against_reference(void **state)
{
    (void)state;
    struct store *s = colour_store();
    int L = store_layout(s)->nlevels - 1;
    struct cam c = {"oblique", 35, 25, 1.4, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, W, H, &v);
    /* measured [scalar][level: finest, finest-1][sampling 1, 2, 4] */
    static const double measured[5][2][3] = {
        {{79.1, 91.0, 103.1}, {67.5, 80.3, 91.5}},    /* luminance */
        {{75.7, 87.1, 99.8}, {64.0, 76.4, 87.7}},     /* r */
        {{78.9, 90.5, 102.7}, {67.3, 79.3, 91.1}},    /* g */
        {{75.2, 85.9, 99.4}, {64.0, 76.1, 88.0}},     /* b */
        {{69.0, 79.4, 94.7}, {60.6, 72.1, 85.5}}};    /* a */
    for (int sc = STORE_LUMINANCE; sc <= STORE_A; sc++) {
        assert_int_equal(store_set_scalar(s, (enum store_scalar)sc), 0);
        struct tf tf = the_tf(s, "grey");
        for (int li = 0; li < 2; li++) {
            struct image *ref = reference(s, &tf, &v, 0, 0, W, H, L - li);
            double p[3], pimg = 0;
            static const double rates[] = {1, 2, 4};
            for (int r = 0; r < 3; r++) {
                struct rset rs = R1;
                rs.level = L - li;
                rs.sampling = rates[r];
                struct image *im = render(s, &tf, &v, 0, 0, W, H, &rs, NULL);
                p[r] = psnr(im, ref);
                if (r == 0) {
                    rs.bricks = BWCL_IMAGE;
                    struct image *ii = render(s, &tf, &v, 0, 0, W, H, &rs, NULL);
                    pimg = psnr(ii, ref);
                    /* the two brick forms agree within rounding */
                    assert_true(max_abs(ii, im) < 1e-3);
                    image_free(ii);
                }
                image_free(im);
            }
            print_message("%-9s level %d: PSNR s1 %.1f s2 %.1f s4 %.1f dB (image bricks s1 "
                          "%.1f); alpha sum ref %.1f\n",
                          store_scalar_name((enum store_scalar)sc), L - li, p[0], p[1], p[2],
                          pimg, alpha_sum(ref));
            assert_true(alpha_sum(ref) > 0.05 * W * H);
            for (int r = 0; r < 3; r++)
                if (!(p[r] >= measured[sc][li][r] - 3.0))
                    fail_msg("%s level %d sampling %g: PSNR %.1f dB, floor %.1f",
                             store_scalar_name((enum store_scalar)sc), L - li, rates[r],
                             p[r], measured[sc][li][r] - 3.0);
            image_free(ref);
        }
        tf_free(&tf);
    }
    store_close(s);
}

/* Opacity from the alpha channel: seen face on (looking along +y), the
 * columns that show only x < NX/2 (alpha 0 there) are exactly transparent,
 * the others are not, and bricks of that half are skipped; from luminance
 * the same columns are not transparent.  Each scalar gives its own
 * picture. */
static void test_opacity_from(void **state)
{
    (void)state;
    struct store *s = colour_store();
    struct cam c = {"front", 0, 0, 1.6, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, W, H, &v);
    struct image *im[5];
    struct render_stats st[5];
    for (int sc = STORE_LUMINANCE; sc <= STORE_A; sc++) {
        assert_int_equal(store_set_scalar(s, (enum store_scalar)sc), 0);
        struct tf tf = the_tf(s, "grey");
        im[sc] = render(s, &tf, &v, 0, 0, W, H, &R1, &st[sc]);
        tf_free(&tf);
    }
    /* the canvas column of world x: the box's centre is the canvas centre */
    double lo[3], hi[3];
    oct_volume_box(store_layout(s), lo, hi);
    double left = 0, right = 0, lum_left = 0;
    int nleft = 0;
    for (int x = 0; x < W; x++) {
        double col = 0, lcol = 0;
        for (int y = 0; y < H; y++) {
            col += im[STORE_A]->rgba[4 * (y * W + x) + 3];
            lcol += im[STORE_LUMINANCE]->rgba[4 * (y * W + x) + 3];
        }
        /* the view is perspective: a column left of the centre by more than
         * the near face's half-width ... conservatively, the left third */
        if (x < W / 3) {
            left += col;
            lum_left += lcol;
            nleft++;
        } else if (x > W / 2 + W / 8) {
            right += col;
        }
    }
    print_message("opacity from a: alpha in the left third %.3g, right %.3g; from "
                  "luminance left %.3g; bricks drawn a %lld, luminance %lld\n",
                  left, right, lum_left, (long long)st[STORE_A].bricks_drawn,
                  (long long)st[STORE_LUMINANCE].bricks_drawn);
    assert_true(nleft > 0);
    assert_true(left == 0.0);
    assert_true(right > 1.0);
    assert_true(lum_left > 1.0);
    assert_true(st[STORE_A].bricks_drawn < st[STORE_LUMINANCE].bricks_drawn);
    for (int a = 0; a < 5; a++)
        for (int b = a + 1; b < 5; b++)
            if (!(max_abs(im[a], im[b]) > 0.02))
                fail_msg("opacity from %s and from %s give the same picture",
                         store_scalar_name((enum store_scalar)a),
                         store_scalar_name((enum store_scalar)b));
    for (int sc = 0; sc < 5; sc++)
        image_free(im[sc]);
    store_close(s);
}

/* The value histogram (the control room's) counts the scalar the TF
 * reads: exactly the replicated level's voxels, each once, in the bins of
 * their own value -- computed here from the same level read brick by
 * brick -- for luminance and for alpha (half the volume is alpha 0). */
static void test_histogram(void **state)
{
    (void)state;
    struct store *s = colour_store();
    for (int sc = STORE_LUMINANCE; sc <= STORE_A; sc += STORE_A) {
        assert_int_equal(store_set_scalar(s, (enum store_scalar)sc), 0);
        struct histo h;
        assert_int_equal(histo_store(s, -1, &h), 0);
        const struct oct_layout *lay = store_layout(s);
        const struct oct_level *lv = &lay->level[h.level];
        int64_t want[HISTO_BINS] = {0}, n = 0;
        double lo, hi;
        store_value_range(s, &lo, &hi);
        /* every voxel of the level once, from the level as one array */
        size_t nv = (size_t)(lv->dims[0] * lv->dims[1] * lv->dims[2]);
        uint8_t *vol = calloc(nv, 4), *buf = malloc((size_t)lay->brick * lay->brick * lay->brick * 4);
        assert_true(vol && buf);
        for (int64_t i = 0; i < lv->count; i++) {
            int64_t id = lv->first + i, g[3], v0[3], c[3];
            int l;
            assert_int_equal(store_read_brick(s, id, buf, (size_t)store_brick(s, id)->size), 0);
            oct_brick_coords(lay, id, &l, g);
            oct_brick_voxels(lay, l, g, v0, c);
            for (int64_t z = 0; z < c[2]; z++)
                for (int64_t y = 0; y < c[1]; y++)
                    memcpy(vol + 4 * (size_t)(((v0[2] + z) * lv->dims[1] + v0[1] + y) * lv->dims[0] + v0[0]),
                           buf + 4 * (size_t)((z * c[1] + y) * c[0]), 4 * (size_t)c[0]);
        }
        for (size_t i = 0; i < nv; i++, n++) {
            const uint8_t *p = vol + 4 * i;
            unsigned v = sc == STORE_LUMINANCE ? store_luminance_e4(p) / 10000 : p[3];
            int64_t b = v <= lo ? 0 : hi == lo ? 0
                      : (int64_t)((v - lo) * HISTO_BINS / (hi - lo));
            want[b < HISTO_BINS ? b : HISTO_BINS - 1]++;
        }
        assert_int_equal(h.voxels, n);
        for (int b = 0; b < HISTO_BINS; b++)
            if (h.bins[b] != want[b])
                fail_msg("%s: bin %d holds %lld voxels, expected %lld",
                         store_scalar_name((enum store_scalar)sc), b, (long long)h.bins[b],
                         (long long)want[b]);
        if (sc == STORE_A)
            assert_true(h.bins[0] >= n / 2);
        free(vol);
        free(buf);
    }
    store_close(s);
}

/* Pre-integration tables hold the TF's colour: refused for colour. */
static void test_pre_refused(void **state)
{
    (void)state;
    struct store *s = colour_store();
    struct fetcher *f = fetcher_create(s, 16u << 20, NULL);
    assert_non_null(f);
    struct brick_source src;
    fetcher_source(f, &src);
    struct rmode pre = {BW_CLASSIFY_PRE, 0, 0};
    struct render_opts o = rset_opts(&R1, &pre, 16u << 20);
    assert_null(renderer_create(s, &o, &src));
    assert_non_null(strstr(bw_errmsg(), "--classify pre: "));
    assert_non_null(strstr(bw_errmsg(), "is a colour store (rgba8)"));
    assert_null(strchr(bw_errmsg(), '\n'));
    fetcher_destroy(f);
    store_close(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_against_reference),
        cmocka_unit_test(test_opacity_from),
        cmocka_unit_test(test_pre_refused),
        cmocka_unit_test(test_histogram),
    };
    struct bwcl_opts probe = {-1, BWCL_AUTO, BW_RGBA8};
    struct bwcl *cl = bwcl_create(&probe);
    if (!cl && strncmp(bw_errmsg(), "no OpenCL", 9) == 0) {
        const char *nd = getenv("BRICKWALL_NO_DEVICE");
        if (nd && strcmp(nd, "1") == 0) {
            printf("test_colour: %s\nSKIP: BRICKWALL_NO_DEVICE=1, no OpenCL device\n",
                   bw_errmsg());
            return 77;
        }
        fprintf(stderr, "test_colour: FAIL: %s; install an OpenCL driver, or set "
                        "BRICKWALL_NO_DEVICE=1 on a machine without one\n", bw_errmsg());
        return 1;
    }
    bwcl_destroy(cl);
    return cmocka_run_group_tests(tests, setup, teardown);
}
