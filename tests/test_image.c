/*
 * test_image.c - float images: PNG and EXR files, blit/fill, comparison.
 *
 * Expected values are computed here from the definitions (compositing over
 * the background, rounding to 1/255 or 1/65535, half precision) and the
 * files are inspected with libpng and OpenEXRCore directly, so a writer and
 * reader that agree on a wrong layout are caught.
 */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <dirent.h>
#include <math.h>
#include <openexr.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bw.h"
#include "image.h"

static char scratch[64];

static int setup(void **state)
{
    (void)state;
    strcpy(scratch, "/tmp/test_image.XXXXXX");
    return mkdtemp(scratch) == NULL ? -1 : 0;
}

static int remove_tree(const char *dir)
{
    DIR *d = opendir(dir);
    struct dirent *e;
    char p[512];
    if (d == NULL)
        return -1;
    while ((e = readdir(d)) != NULL) {
        struct stat st;
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0)
            continue;
        snprintf(p, sizeof p, "%s/%s", dir, e->d_name);
        if (lstat(p, &st) == 0 && S_ISDIR(st.st_mode))
            remove_tree(p);
        else
            unlink(p);
    }
    closedir(d);
    return rmdir(dir);
}

static int teardown(void **state)
{
    (void)state;
    return remove_tree(scratch);
}

static const char *spath(const char *name)
{
    static char buf[4][256];
    static int k;
    k = (k + 1) % 4;
    snprintf(buf[k], sizeof buf[k], "%s/%s", scratch, name);
    return buf[k];
}

/* Number of entries in dir (".", ".." excluded). */
static int dir_entries(const char *dir)
{
    DIR *d = opendir(dir);
    struct dirent *e;
    int n = 0;
    assert_non_null(d);
    while ((e = readdir(d)) != NULL)
        if (strcmp(e->d_name, ".") != 0 && strcmp(e->d_name, "..") != 0)
            n++;
    closedir(d);
    return n;
}

#define assert_near(a, b, tol)                                                 \
    do {                                                                       \
        double a_ = (a), b_ = (b), t_ = (tol);                                 \
        if (!(fabs(a_ - b_) <= t_)) {                                          \
            print_error("%s = %.9g, expected %.9g (tol %.3g)\n", #a, a_, b_,   \
                        t_);                                                   \
            fail();                                                            \
        }                                                                      \
    } while (0)

/* A w x h image of varied premultiplied pixels: alpha cycles through
 * 0, 0.25, 0.5, 0.75, 1 and colour <= alpha, plus a few out-of-range values
 * that the PNG writer must clamp. */
static struct image *pattern(int w, int h)
{
    struct image *im = image_new(w, h);
    assert_non_null(im);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float *p = im->rgba + ((size_t)y * w + x) * 4;
            float a = (float)((x + 2 * y) % 5) / 4.0f;
            p[0] = a * (float)(x % 7) / 6.0f;
            p[1] = a * (float)(y % 3) / 2.0f;
            p[2] = a * (float)((x * y) % 11) / 10.0f;
            p[3] = a;
        }
    if (w * h > 3) {
        im->rgba[4 + 0] = 1.5f;    /* clamps to 1 */
        im->rgba[8 + 1] = -0.25f;  /* clamps to 0 (with alpha 0.5 or so) */
    }
    return im;
}

static double clamp01(double v)
{
    return v < 0 ? 0 : v > 1 ? 1 : v;
}

/* Composited, clamped, quantised value of channel c of pixel p. */
static unsigned expect_q(const float *p, int c, const float bg[3], double scale)
{
    if (c == 3)
        return (unsigned)scale;
    return (unsigned)floor(clamp01(p[c] + (1.0 - p[3]) * bg[c]) * scale + 0.5);
}

/* The file's samples as stored (libpng, identity transform). */
static unsigned *raw_png(const char *path, int *w, int *h, int *depth,
                         int *ctype)
{
    FILE *f = fopen(path, "rb");
    png_structp png;
    png_infop info;
    png_bytepp rows;
    unsigned *v;
    assert_non_null(f);
    png = png_create_read_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    info = png_create_info_struct(png);
    assert_int_equal(setjmp(png_jmpbuf(png)), 0);
    png_init_io(png, f);
    png_read_png(png, info, PNG_TRANSFORM_IDENTITY, NULL);
    *w = (int)png_get_image_width(png, info);
    *h = (int)png_get_image_height(png, info);
    *depth = png_get_bit_depth(png, info);
    *ctype = png_get_color_type(png, info);
    rows = png_get_rows(png, info);
    v = malloc(sizeof *v * (size_t)*w * (size_t)*h * 4);
    assert_non_null(v);
    for (int y = 0; y < *h; y++)
        for (int i = 0; i < *w * 4; i++)
            v[(size_t)y * *w * 4 + i] =
                *depth == 16 ? (unsigned)(rows[y][2 * i] << 8 | rows[y][2 * i + 1])
                             : rows[y][i];
    png_destroy_read_struct(&png, &info, NULL);
    fclose(f);
    return v;
}

static void check_png_roundtrip(int bits, int w, int h)
{
    const float bg[3] = {0.2f, 0.45f, 0.9f};
    double scale = bits == 16 ? 65535.0 : 255.0;
    struct image *im = pattern(w, h), *back;
    const char *path = spath("rt.png");
    unsigned *raw;
    int rw, rh, depth, ctype;

    assert_int_equal(image_write_png(im, path, bits, bg), 0);
    raw = raw_png(path, &rw, &rh, &depth, &ctype);
    assert_int_equal(rw, w);
    assert_int_equal(rh, h);
    assert_int_equal(depth, bits);
    assert_int_equal(ctype, PNG_COLOR_TYPE_RGB_ALPHA);
    back = image_read(path);
    assert_non_null(back);
    assert_int_equal(back->w, w);
    assert_int_equal(back->h, h);
    for (size_t i = 0; i < (size_t)w * h; i++) {
        const float *p = im->rgba + 4 * i;
        for (int c = 0; c < 4; c++) {
            unsigned q = expect_q(p, c, bg, scale);
            double exact = c == 3 ? 1.0 : clamp01(p[c] + (1.0 - p[3]) * bg[c]);
            assert_int_equal(raw[4 * i + c], q);
            assert_near(back->rgba[4 * i + c], q / scale, 1e-7);
            assert_near(back->rgba[4 * i + c], exact, 0.5 / scale + 1e-7);
        }
    }
    free(raw);
    image_free(im);
    image_free(back);
    unlink(path);
}

static void test_png8_roundtrip(void **state)
{
    (void)state;
    check_png_roundtrip(8, 13, 9);
    check_png_roundtrip(8, 1, 1);
}

static void test_png16_roundtrip(void **state)
{
    (void)state;
    check_png_roundtrip(16, 13, 9);
    check_png_roundtrip(16, 1, 1);
}

/* Hand-computed pixels: the expected bytes are written out, not derived. */
static void test_png_background_exact(void **state)
{
    static const struct {
        float px[4];
        unsigned q8[3];     /* over bg = (0.2, 0.4, 0.6) */
        unsigned q16[3];
    } t[] = {
        {{0, 0, 0, 0}, {51, 102, 153}, {13107, 26214, 39321}},
        {{0.25f, 0, 0.5f, 0.5f}, {89, 51, 204}, {22937, 13107, 52428}},
        {{1, 1, 1, 1}, {255, 255, 255}, {65535, 65535, 65535}},
        {{0.1f, 0.2f, 0.3f, 1}, {26, 51, 77}, {6554, 13107, 19661}},
        {{2, -1, 0.9f, 0.5f}, {255, 0, 255}, {65535, 0, 65535}},
    };
    const float bg[3] = {0.2f, 0.4f, 0.6f};
    const int n = (int)(sizeof t / sizeof t[0]);
    struct image *im = image_new(n, 1);
    const char *path = spath("bg.png");

    (void)state;
    for (int i = 0; i < n; i++)
        memcpy(im->rgba + 4 * i, t[i].px, sizeof t[i].px);
    for (int bits = 8; bits <= 16; bits += 8) {
        int w, h, depth, ctype;
        unsigned *raw;
        assert_int_equal(image_write_png(im, path, bits, bg), 0);
        raw = raw_png(path, &w, &h, &depth, &ctype);
        assert_int_equal(w, n);
        assert_int_equal(h, 1);
        for (int i = 0; i < n; i++) {
            for (int c = 0; c < 3; c++)
                assert_int_equal(raw[4 * i + c],
                                 bits == 8 ? t[i].q8[c] : t[i].q16[c]);
            assert_int_equal(raw[4 * i + 3], bits == 8 ? 255u : 65535u);
        }
        free(raw);
    }
    image_free(im);
    unlink(path);
}

/* Rows must come out top first: a PNG whose first row is red. */
static void test_png_row_order(void **state)
{
    const float bg[3] = {0, 0, 0};
    const float red[3] = {1, 0, 0};
    struct image *im = image_new(3, 4), *back;
    const char *path = spath("rows.png");
    (void)state;
    image_fill(im, 0, 0, 3, 1, red);
    assert_int_equal(image_write_png(im, path, 8, bg), 0);
    back = image_read(path);
    assert_non_null(back);
    assert_near(back->rgba[0], 1.0, 0);
    assert_near(back->rgba[(size_t)3 * 3 * 4], 0.0, 0);  /* row 3, x 0, R */
    image_free(im);
    image_free(back);
    unlink(path);
}

/* PNG colour types the writer never produces, made with libpng here. */
static void write_png_raw(const char *path, int w, int h, int depth, int ctype,
                          const unsigned char *bytes, const png_color *pal,
                          int npal, const png_color_16 *trns_col,
                          const png_byte *trns_idx, int ntrns)
{
    FILE *f = fopen(path, "wb");
    png_structp png;
    png_infop info;
    int ch = ctype == PNG_COLOR_TYPE_GRAY ? 1 : ctype == PNG_COLOR_TYPE_GRAY_ALPHA ? 2
             : ctype == PNG_COLOR_TYPE_RGB ? 3 : ctype == PNG_COLOR_TYPE_PALETTE ? 1 : 4;
    size_t rowbytes = ((size_t)w * ch * depth + 7) / 8;
    assert_non_null(f);
    png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    info = png_create_info_struct(png);
    assert_int_equal(setjmp(png_jmpbuf(png)), 0);
    png_init_io(png, f);
    png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, depth, ctype,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
                 PNG_FILTER_TYPE_DEFAULT);
    if (pal != NULL)
        png_set_PLTE(png, info, pal, npal);
    if (ntrns > 0)
        png_set_tRNS(png, info, trns_idx, ntrns, trns_col);
    png_write_info(png, info);
    for (int y = 0; y < h; y++)
        png_write_row(png, bytes + rowbytes * y);
    png_write_end(png, info);
    png_destroy_write_struct(&png, &info);
    fclose(f);
}

static void test_png_read_color_types(void **state)
{
    const char *path = spath("ct.png");
    struct image *im;
    (void)state;

    /* 8-bit gray: g g g 1 */
    {
        const unsigned char px[2] = {0, 128};
        write_png_raw(path, 2, 1, 8, PNG_COLOR_TYPE_GRAY, px, NULL, 0, NULL,
                      NULL, 0);
        im = image_read(path);
        assert_non_null(im);
        assert_near(im->rgba[4], 128 / 255.0, 1e-7);
        assert_near(im->rgba[5], 128 / 255.0, 1e-7);
        assert_near(im->rgba[6], 128 / 255.0, 1e-7);
        assert_near(im->rgba[7], 1.0, 0);
        image_free(im);
    }
    /* 16-bit gray keeps 16-bit precision. */
    {
        const unsigned char px[4] = {0x12, 0x34, 0xff, 0xff};
        write_png_raw(path, 2, 1, 16, PNG_COLOR_TYPE_GRAY, px, NULL, 0, NULL,
                      NULL, 0);
        im = image_read(path);
        assert_non_null(im);
        assert_near(im->rgba[0], 0x1234 / 65535.0, 1e-7);
        assert_near(im->rgba[2], 0x1234 / 65535.0, 1e-7);
        assert_near(im->rgba[3], 1.0, 0);
        assert_near(im->rgba[4], 1.0, 0);
        image_free(im);
    }
    /* 16-bit RGB without alpha. */
    {
        const unsigned char px[6] = {0x00, 0x01, 0x80, 0x00, 0xff, 0xfe};
        write_png_raw(path, 1, 1, 16, PNG_COLOR_TYPE_RGB, px, NULL, 0, NULL,
                      NULL, 0);
        im = image_read(path);
        assert_non_null(im);
        assert_near(im->rgba[0], 1 / 65535.0, 1e-9);
        assert_near(im->rgba[1], 0x8000 / 65535.0, 1e-7);
        assert_near(im->rgba[2], 0xfffe / 65535.0, 1e-7);
        assert_near(im->rgba[3], 1.0, 0);
        image_free(im);
    }
    /* 4-bit palette with a transparent entry: straight alpha in the file,
     * premultiplied in memory. */
    {
        const png_color pal[2] = {{255, 0, 0}, {0, 255, 51}};
        const png_byte trns[1] = {0};   /* entry 0 fully transparent */
        const unsigned char px[1] = {0x01 << 4 | 0x00};  /* pixels 1, 0 */
        write_png_raw(path, 2, 1, 4, PNG_COLOR_TYPE_PALETTE, px, pal, 2, NULL,
                      trns, 1);
        im = image_read(path);
        assert_non_null(im);
        assert_near(im->rgba[0], 0, 0);
        assert_near(im->rgba[1], 1, 0);
        assert_near(im->rgba[2], 0.2, 1e-7);
        assert_near(im->rgba[3], 1, 0);
        assert_near(im->rgba[4], 0, 0);   /* red, but alpha 0 */
        assert_near(im->rgba[7], 0, 0);
        image_free(im);
    }
    /* 8-bit gray+alpha: premultiplied on reading. */
    {
        const unsigned char px[2] = {200, 51};
        write_png_raw(path, 1, 1, 8, PNG_COLOR_TYPE_GRAY_ALPHA, px, NULL, 0,
                      NULL, NULL, 0);
        im = image_read(path);
        assert_non_null(im);
        assert_near(im->rgba[0], 200 / 255.0 * 0.2, 1e-6);
        assert_near(im->rgba[3], 0.2, 1e-7);
        image_free(im);
    }
    unlink(path);
}

/* ---------------------------------------------------------------- EXR */

static float half_exactly(int k)
{
    static const float v[] = {0.0f, 0.5f, 0.25f, 1.0f, 2.0f, 1024.0f, 0.125f,
                              0.75f, 3.0f, 0.0009765625f};
    return v[k % (int)(sizeof v / sizeof v[0])];
}

static void check_exr_roundtrip(int w, int h)
{
    const char *path = spath("rt.exr");
    struct image *im = image_new(w, h), *back;
    exr_context_t ctx;
    const exr_attr_chlist_t *chl;
    exr_compression_t comp;
    exr_attr_box2i_t dw;

    assert_non_null(im);
    for (int i = 0; i < w * h; i++) {
        float *p = im->rgba + 4 * i;
        switch (i % 4) {
        case 0:   /* premultiplied, alpha < 1 */
            p[3] = 0.25f + 0.5f * (float)(i % 13) / 13.0f;
            p[0] = p[3] * 0.8f;
            p[1] = p[3] * (float)(i % 7) / 7.0f + 0.001f;
            p[2] = p[3] * 0.123456f;
            break;
        case 1:   /* fully transparent */
            p[0] = p[1] = p[2] = p[3] = 0.0f;
            break;
        case 2:   /* colour without alpha (emission): kept as is */
            p[0] = 0.3f;
            p[1] = 5.5f;
            p[2] = 0.01f;
            p[3] = 0.0f;
            break;
        default:  /* values a half holds exactly */
            for (int c = 0; c < 4; c++)
                p[c] = half_exactly(i + c);
        }
    }
    assert_int_equal(image_write_exr(im, path), 0);

    /* The file as OpenEXRCore sees it. */
    assert_int_equal(exr_start_read(&ctx, path, NULL), EXR_ERR_SUCCESS);
    assert_int_equal(exr_get_channels(ctx, 0, &chl), EXR_ERR_SUCCESS);
    assert_int_equal(chl->num_channels, 4);
    for (int k = 0; k < 4; k++) {
        static const char *const sorted[4] = {"A", "B", "G", "R"};
        assert_string_equal(chl->entries[k].name.str, sorted[k]);
        assert_int_equal(chl->entries[k].pixel_type, EXR_PIXEL_HALF);
    }
    assert_int_equal(exr_get_compression(ctx, 0, &comp), EXR_ERR_SUCCESS);
    assert_int_equal(comp, EXR_COMPRESSION_ZIP);
    assert_int_equal(exr_get_data_window(ctx, 0, &dw), EXR_ERR_SUCCESS);
    assert_int_equal(dw.min.x, 0);
    assert_int_equal(dw.min.y, 0);
    assert_int_equal(dw.max.x, w - 1);
    assert_int_equal(dw.max.y, h - 1);
    exr_finish(&ctx);

    back = image_read(path);
    assert_non_null(back);
    assert_int_equal(back->w, w);
    assert_int_equal(back->h, h);
    for (int i = 0; i < w * h * 4; i++) {
        double v = im->rgba[i];
        if (i / 4 % 4 == 3 || v == 0.0)
            assert_near(back->rgba[i], v, 0);      /* exact in half */
        else
            assert_near(back->rgba[i], v, 1e-3 * fabs(v));
    }
    image_free(im);
    image_free(back);
    unlink(path);
}

static void test_exr_roundtrip(void **state)
{
    (void)state;
    check_exr_roundtrip(23, 37);   /* 37 lines: 3 chunks of 16, last partial */
    check_exr_roundtrip(1, 1);
    check_exr_roundtrip(64, 16);
}

/* A float RGB file without alpha, uncompressed, data window at (3,-2),
 * written here with OpenEXRCore: the reader must give alpha 1 and exact
 * float values. */
static void test_exr_read_float_rgb(void **state)
{
    const char *path = spath("f.exr");
    const int w = 5, h = 3;
    exr_context_t ctx;
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    exr_attr_box2i_t dw;
    exr_attr_v2f_t swc;
    float planes[3][5];   /* per chunk (1 line uncompressed): B, G, R */
    struct image *im;
    int part;

    (void)state;
    dw.min.x = 3;
    dw.min.y = -2;
    dw.max.x = 3 + w - 1;
    dw.max.y = -2 + h - 1;
    swc.x = swc.y = 0.0f;
    assert_int_equal(exr_start_write(&ctx, path, EXR_WRITE_FILE_DIRECTLY, NULL),
                     EXR_ERR_SUCCESS);
    assert_int_equal(exr_add_part(ctx, "x", EXR_STORAGE_SCANLINE, &part), 0);
    assert_int_equal(exr_initialize_required_attr(ctx, part, &dw, &dw, 1.0f,
                                                  &swc,
                                                  1.0f, EXR_LINEORDER_INCREASING_Y,
                                                  EXR_COMPRESSION_NONE), 0);
    assert_int_equal(exr_add_channel(ctx, part, "R", EXR_PIXEL_FLOAT, 0, 1, 1), 0);
    assert_int_equal(exr_add_channel(ctx, part, "G", EXR_PIXEL_FLOAT, 0, 1, 1), 0);
    assert_int_equal(exr_add_channel(ctx, part, "B", EXR_PIXEL_FLOAT, 0, 1, 1), 0);
    assert_int_equal(exr_write_header(ctx), 0);
    for (int y = 0; y < h; y++) {
        exr_chunk_info_t ci;
        assert_int_equal(exr_write_scanline_chunk_info(ctx, part, dw.min.y + y, &ci), 0);
        assert_int_equal(y == 0 ? exr_encoding_initialize(ctx, part, &ci, &enc)
                                : exr_encoding_update(ctx, part, &ci, &enc), 0);
        assert_int_equal(ci.height, 1);
        for (int x = 0; x < w; x++) {
            planes[0][x] = -1.0f - (float)x;                /* B */
            planes[1][x] = 1e-6f * (float)(y + 1);          /* G */
            planes[2][x] = (float)(x + 10 * y) / 3.0f;      /* R */
        }
        for (int k = 0; k < enc.channel_count; k++) {
            enc.channels[k].encode_from_ptr = (const uint8_t *)planes[k];
            enc.channels[k].user_pixel_stride = 4;
            enc.channels[k].user_line_stride = 4 * w;
            enc.channels[k].user_bytes_per_element = 4;
            enc.channels[k].user_data_type = EXR_PIXEL_FLOAT;
        }
        assert_int_equal(exr_encoding_choose_default_routines(ctx, part, &enc), 0);
        assert_int_equal(exr_encoding_run(ctx, part, &enc), 0);
    }
    exr_encoding_destroy(ctx, &enc);
    assert_int_equal(exr_finish(&ctx), 0);

    im = image_read(path);
    assert_non_null(im);
    assert_int_equal(im->w, w);
    assert_int_equal(im->h, h);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            const float *p = im->rgba + ((size_t)y * w + x) * 4;
            assert_true(p[0] == (float)(x + 10 * y) / 3.0f);
            assert_true(p[1] == 1e-6f * (float)(y + 1));
            assert_true(p[2] == -1.0f - (float)x);
            assert_true(p[3] == 1.0f);
        }
    image_free(im);
    unlink(path);
}

/* ------------------------------------------------------ failure paths */

static void test_write_unwritable(void **state)
{
    const float bg[3] = {0, 0, 0};
    struct image *im = pattern(4, 4);
    static const char *bad[] = {"/proc/x/y.png", "/nonexistent-dir-bw/a.png",
                                "/proc/x/y.exr", "/nonexistent-dir-bw/a.exr"};
    (void)state;

    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        int is_png = strstr(bad[i], ".png") != NULL;
        bw_errclear();
        int rc = is_png ? image_write_png(im, bad[i], 8, bg)
                        : image_write_exr(im, bad[i]);
        assert_int_equal(rc, -BW_EIO);
        assert_non_null(strstr(bw_errmsg(), bad[i]));
        assert_int_equal(access(bad[i], F_OK), -1);
    }

    /* The target is a directory: the temporary file is written, the rename
     * fails, and the temporary file must be gone afterwards. */
    char dir[256], target[300], png[300];
    snprintf(dir, sizeof dir, "%s", spath("unwritable"));
    snprintf(target, sizeof target, "%s/adir", dir);
    snprintf(png, sizeof png, "%s/b.png", dir);
    assert_int_equal(mkdir(dir, 0755), 0);
    assert_int_equal(mkdir(target, 0755), 0);
    for (int k = 0; k < 3; k++) {
        bw_errclear();
        int rc = k == 2 ? image_write_exr(im, target)
                        : image_write_png(im, target, 8 << k, bg);
        assert_int_equal(rc, -BW_EIO);
        assert_non_null(strstr(bw_errmsg(), target));
        assert_int_equal(dir_entries(dir), 1);
    }
    rmdir(target);

    /* Bad bit depth: an argument error, nothing written. */
    assert_int_equal(image_write_png(im, png, 12, bg), -BW_EARG);
    assert_int_equal(dir_entries(dir), 0);
    rmdir(dir);
    image_free(im);
}

static void write_bytes(const char *path, const void *p, size_t n)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(p, 1, n, f), n);
    fclose(f);
}

static unsigned char *slurp(const char *path, size_t *n)
{
    FILE *f = fopen(path, "rb");
    unsigned char *b;
    long sz;
    assert_non_null(f);
    fseek(f, 0, SEEK_END);
    sz = ftell(f);
    rewind(f);
    b = malloc((size_t)sz);
    assert_non_null(b);
    assert_int_equal(fread(b, 1, (size_t)sz, f), (size_t)sz);
    fclose(f);
    *n = (size_t)sz;
    return b;
}

static void expect_read_fails(const char *path)
{
    struct image *im;
    bw_errclear();
    im = image_read(path);
    assert_null(im);
    assert_non_null(strstr(bw_errmsg(), path));
}

static void test_read_bad_files(void **state)
{
    const float bg[3] = {0.5f, 0.5f, 0.5f};
    struct image *im = pattern(40, 30);
    const char *good_png = spath("good.png"), *good_exr = spath("good.exr");
    const char *bad = spath("bad");
    unsigned char *b;
    size_t n;
    (void)state;

    expect_read_fails(spath("missing.png"));
    write_bytes(bad, "hello, this is text\n", 20);
    expect_read_fails(bad);
    assert_non_null(strstr(bw_errmsg(), "not a PNG or EXR"));
    write_bytes(bad, "", 0);
    expect_read_fails(bad);

    assert_int_equal(image_write_png(im, good_png, 16, bg), 0);
    b = slurp(good_png, &n);
    const size_t cuts_png[] = {8, 20, 33, n / 2, n - 13};
    for (size_t i = 0; i < sizeof cuts_png / sizeof cuts_png[0]; i++) {
        write_bytes(bad, b, cuts_png[i]);
        expect_read_fails(bad);
    }
    /* A flipped byte in the image data: the CRC check catches it. */
    b[n / 2] ^= 0x55;
    write_bytes(bad, b, n);
    expect_read_fails(bad);
    free(b);

    assert_int_equal(image_write_exr(im, good_exr), 0);
    b = slurp(good_exr, &n);
    const size_t cuts_exr[] = {4, 30, n / 2, n - 10};
    for (size_t i = 0; i < sizeof cuts_exr / sizeof cuts_exr[0]; i++) {
        write_bytes(bad, b, cuts_exr[i]);
        expect_read_fails(bad);
    }
    free(b);
    image_free(im);
    unlink(bad);
    unlink(good_png);
    unlink(good_exr);
}

/* ---------------------------------------------------------- compare */

static void test_compare(void **state)
{
    struct image *a = image_new(4, 3), *b = image_new(4, 3), *c = image_new(3, 4);
    struct image_diff d;
    (void)state;

    /* Identical. */
    assert_int_equal(image_compare(a, b, &d), 0);
    assert_near(d.rmse, 0, 0);
    assert_true(isinf(d.psnr) && d.psnr > 0);
    assert_near(d.max_abs, 0, 0);

    /* One value off by 0.5 at (2, 1, channel 1): mse = 0.25 / 48. */
    b->rgba[(1 * 4 + 2) * 4 + 1] = 0.5f;
    assert_int_equal(image_compare(a, b, &d), 0);
    assert_near(d.rmse, sqrt(0.25 / 48), 1e-12);
    assert_near(d.psnr, 10 * log10(48 / 0.25), 1e-9);
    assert_near(d.max_abs, 0.5, 0);
    assert_int_equal(d.max_x, 2);
    assert_int_equal(d.max_y, 1);
    assert_int_equal(d.max_c, 1);
    /* Symmetric. */
    assert_int_equal(image_compare(b, a, &d), 0);
    assert_near(d.max_abs, 0.5, 0);

    /* A tie keeps the first in row-major order; a larger one wins. */
    b->rgba[(2 * 4 + 3) * 4 + 3] = -0.5f;
    b->rgba[(0 * 4 + 3) * 4 + 2] = 0.25f;
    assert_int_equal(image_compare(a, b, &d), 0);
    assert_int_equal(d.max_x, 2);
    assert_int_equal(d.max_y, 1);
    assert_near(d.rmse, sqrt((0.25 + 0.25 + 0.0625) / 48), 1e-12);
    b->rgba[(2 * 4 + 3) * 4 + 3] = -0.75f;
    assert_int_equal(image_compare(a, b, &d), 0);
    assert_near(d.max_abs, 0.75, 0);
    assert_int_equal(d.max_x, 3);
    assert_int_equal(d.max_y, 2);
    assert_int_equal(d.max_c, 3);

    /* Uniform difference 0.1 everywhere: rmse 0.1, psnr 20 dB. */
    for (int i = 0; i < 48; i++) {
        a->rgba[i] = 0.3f;
        b->rgba[i] = 0.4f;
    }
    assert_int_equal(image_compare(a, b, &d), 0);
    assert_near(d.rmse, 0.1, 1e-7);
    assert_near(d.psnr, 20.0, 1e-5);

    /* Sizes differ. */
    assert_int_equal(image_compare(a, c, &d), -BW_EARG);
    image_free(a);
    image_free(b);
    image_free(c);
}

/* ----------------------------------------------------- blit and fill */

static const struct {
    int dw, dh, sw, sh, x, y;
} blit_cases[] = {
    {8, 6, 3, 2, 0, 0},    {8, 6, 3, 2, 5, 4},   {8, 6, 3, 2, 6, 5},
    {8, 6, 3, 2, -2, -1},  {8, 6, 3, 2, -3, 0},  {8, 6, 3, 2, 8, 0},
    {8, 6, 3, 2, 0, 6},    {8, 6, 3, 2, 0, -2},  {8, 6, 20, 20, -5, -7},
    {1, 1, 1, 1, 0, 0},    {1, 1, 1, 1, 1, 0},   {1, 1, 1, 1, -1, -1},
    {1, 1, 3, 3, -1, -1},  {5, 1, 1, 1, 4, 0},   {8, 6, 3, 2, -2000000000, 3},
    {8, 6, 3, 2, 2000000000, 2000000000},
};

static void fill_values(struct image *im, float base)
{
    for (int i = 0; i < im->w * im->h * 4; i++)
        im->rgba[i] = base + (float)i;
}

static void test_blit_clipping(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof blit_cases / sizeof blit_cases[0]; k++) {
        int dw = blit_cases[k].dw, dh = blit_cases[k].dh;
        int sw = blit_cases[k].sw, sh = blit_cases[k].sh;
        int x0 = blit_cases[k].x, y0 = blit_cases[k].y;
        struct image *dst = image_new(dw, dh), *src = image_new(sw, sh);
        fill_values(dst, -1000.0f);
        fill_values(src, 1000.0f);
        image_blit(dst, src, x0, y0);
        for (int y = 0; y < dh; y++)
            for (int x = 0; x < dw; x++)
                for (int c = 0; c < 4; c++) {
                    long sx = (long)x - x0, sy = (long)y - y0;
                    float want = sx >= 0 && sx < sw && sy >= 0 && sy < sh
                                     ? 1000.0f + (float)((sy * sw + sx) * 4 + c)
                                     : -1000.0f + (float)((y * dw + x) * 4 + c);
                    if (dst->rgba[(y * dw + x) * 4 + c] != want) {
                        print_error("case %zu: pixel (%d,%d,%d)\n", k, x, y, c);
                        fail();
                    }
                }
        image_free(dst);
        image_free(src);
    }
}

static void test_fill_clipping(void **state)
{
    const float rgb[3] = {0.25f, 0.5f, 0.75f};
    (void)state;
    for (size_t k = 0; k < sizeof blit_cases / sizeof blit_cases[0]; k++) {
        int dw = blit_cases[k].dw, dh = blit_cases[k].dh;
        int fw = blit_cases[k].sw, fh = blit_cases[k].sh;
        int x0 = blit_cases[k].x, y0 = blit_cases[k].y;
        struct image *dst = image_new(dw, dh);
        fill_values(dst, -1000.0f);
        image_fill(dst, x0, y0, fw, fh, rgb);
        for (int y = 0; y < dh; y++)
            for (int x = 0; x < dw; x++) {
                long rx = (long)x - x0, ry = (long)y - y0;
                int in = rx >= 0 && rx < fw && ry >= 0 && ry < fh;
                for (int c = 0; c < 4; c++) {
                    float want = in ? (c < 3 ? rgb[c] : 1.0f)
                                    : -1000.0f + (float)((y * dw + x) * 4 + c);
                    if (dst->rgba[(y * dw + x) * 4 + c] != want) {
                        print_error("case %zu: pixel (%d,%d,%d)\n", k, x, y, c);
                        fail();
                    }
                }
            }
        /* Empty rectangles change nothing. */
        fill_values(dst, 0.0f);
        image_fill(dst, 0, 0, 0, dh, rgb);
        image_fill(dst, 0, 0, dw, -3, rgb);
        for (int i = 0; i < dw * dh * 4; i++)
            assert_true(dst->rgba[i] == (float)i);
        image_free(dst);
    }
}

static void test_new_sizes(void **state)
{
    static const int bad[][2] = {{0, 1}, {1, 0}, {-1, 5}, {5, -1}, {0, 0}};
    struct image *im;
    (void)state;
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++)
        assert_null(image_new(bad[i][0], bad[i][1]));
    im = image_new(1, 1);
    assert_non_null(im);
    for (int c = 0; c < 4; c++)
        assert_true(im->rgba[c] == 0.0f);
    image_free(im);
    image_free(NULL);
}

static void assert_same_file(const char *a, const char *b)
{
    size_t na, nb;
    unsigned char *pa = slurp(a, &na), *pb = slurp(b, &nb);
    assert_non_null(pa);
    assert_non_null(pb);
    if (na != nb || memcmp(pa, pb, na) != 0)
        fail_msg("%s (%zu bytes) and %s (%zu bytes) differ", a, na, b, nb);
    free(pa);
    free(pb);
}

/* The compact forms a held tile keeps (image_pack, image_to_half) write
 * the same files, byte for byte, as the float image they came from: 8 and
 * 16 bits over a background, and EXR halves, on values that round in every
 * direction (out of range, NaN, tiny, half's largest). */
static void test_compact_forms_same_bytes(void **state)
{
    (void)state;
    const int w = 37, h = 11;
    struct image *im = image_new(w, h);
    assert_non_null(im);
    const float odd[] = {-0.5f, 0.0f, 1e-8f, 0.5f / 255, 0.5f / 65535, 0.3333f, 1.0f, 2.5f,
                         65504.0f, 1e6f, NAN};
    for (int i = 0; i < w * h * 4; i++)
        im->rgba[i] = i % 7 == 0 ? odd[(i / 7) % 11] : (float)((i * 2654435761u) % 10007) / 10007.0f;
    const float bg[3] = {0.1f, 0.5f, 0.9f};
    uint8_t *px = malloc((size_t)w * h * 8);
    uint16_t *half = malloc((size_t)w * h * 4 * sizeof *half);
    assert_non_null(px);
    assert_non_null(half);
    for (int bits = 8; bits <= 16; bits += 8) {
        assert_int_equal(image_write_png(im, spath("f.png"), bits, bg), 0);
        image_pack(im, bits, bg, px);
        assert_int_equal(image_write_png_packed(px, w, h, bits, spath("p.png")), 0);
        assert_same_file(spath("f.png"), spath("p.png"));
    }
    uint8_t *px8 = malloc((size_t)w * h * 4);
    assert_non_null(px8);
    image_to_rgba8(im, bg, px8);
    image_pack(im, 8, bg, px);
    assert_memory_equal(px, px8, (size_t)w * h * 4);
    assert_int_equal(image_write_exr(im, spath("f.exr")), 0);
    image_to_half(im, half);
    assert_int_equal(image_write_exr_half(half, w, h, spath("p.exr")), 0);
    assert_same_file(spath("f.exr"), spath("p.exr"));
    assert_int_equal(image_write_png_packed(px, w, h, 12, spath("x.png")), -BW_EARG);
    free(px);
    free(px8);
    free(half);
    image_free(im);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_png8_roundtrip),
        cmocka_unit_test(test_compact_forms_same_bytes),
        cmocka_unit_test(test_png16_roundtrip),
        cmocka_unit_test(test_png_background_exact),
        cmocka_unit_test(test_png_row_order),
        cmocka_unit_test(test_png_read_color_types),
        cmocka_unit_test(test_exr_roundtrip),
        cmocka_unit_test(test_exr_read_float_rgb),
        cmocka_unit_test(test_write_unwritable),
        cmocka_unit_test(test_read_bad_files),
        cmocka_unit_test(test_compare),
        cmocka_unit_test(test_blit_clipping),
        cmocka_unit_test(test_fill_clipping),
        cmocka_unit_test(test_new_sizes),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
