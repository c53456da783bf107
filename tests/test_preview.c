/*
 * test_preview.c - the mosaic preview (src/preview.h): its size rule, the
 * blocks of a wall's tiles partitioning the preview with the bezel pixels,
 * every block pixel equal to a brute-force mean over its footprint, and a
 * canvas no wider than the limit giving the canvas itself.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "preview.h"
#include "bw.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

struct wallcase {
    int cols, rows, tw, th, mx, my, max_w;
    int want_w, want_h;   /* the preview size */
};

/* Presets and sizes that once looked risky: a tile narrower than a preview
 * pixel, mullions wider than a pixel, odd sizes, a 1-pixel-high canvas. */
static const struct wallcase walls[] = {
    {2, 2, 512, 384, 16, 16, 1024, 1024, 772},      /* 2x2 preset, 1040x784 */
    {1, 1, 1920, 1080, 0, 0, 1024, 1024, 576},      /* desktop */
    {5, 3, 640, 400, 24, 24, 1024, 1024, 388},      /* 3296x1248 */
    {3, 2, 101, 37, 5, 3, 1024, 313, 77},           /* narrower than the limit */
    {7, 1, 3, 1, 2, 0, 5, 5, 1},                    /* tiles of 3 px, preview 5 px */
    {2, 3, 9, 7, 1, 4, 4, 4, 6},
};

static uint8_t pixel(int64_t x, int64_t y, int c)
{
    return (uint8_t)((x * 7 + y * 13 + c * 101 + (x * y) % 17) & 255);
}

/* The tile's pixels: a function of the canvas position. */
static uint8_t *make_tile(int64_t x0, int64_t y0, int tw, int th)
{
    uint8_t *t = malloc((size_t)tw * (size_t)th * 4);
    assert_non_null(t);
    for (int y = 0; y < th; y++)
        for (int x = 0; x < tw; x++)
            for (int c = 0; c < 4; c++)
                t[((size_t)y * (size_t)tw + (size_t)x) * 4 + (size_t)c] = pixel(x0 + x, y0 + y, c);
    return t;
}

static void test_size_and_partition(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof walls / sizeof *walls; k++) {
        const struct wallcase *w = &walls[k];
        int64_t W = (int64_t)w->cols * w->tw + (w->cols - 1) * w->mx;
        int64_t H = (int64_t)w->rows * w->th + (w->rows - 1) * w->my;
        struct preview p;
        assert_int_equal(preview_init(&p, W, H, w->max_w), 0);
        assert_int_equal(p.w, w->want_w);
        assert_int_equal(p.h, w->want_h);
        /* who gives each preview pixel: a tile, or the bezel (-1) */
        int *owner = malloc(sizeof *owner * (size_t)p.w * (size_t)p.h);
        assert_non_null(owner);
        for (int i = 0; i < p.w * p.h; i++)
            owner[i] = -1;
        for (int r = 0; r < w->rows; r++)
            for (int c = 0; c < w->cols; c++) {
                int64_t x0 = (int64_t)c * (w->tw + w->mx), y0 = (int64_t)r * (w->th + w->my);
                int bx, by, bw, bh;
                preview_block(&p, x0, y0, w->tw, w->th, &bx, &by, &bw, &bh);
                assert_true(bw >= 0 && bh >= 0 && bx >= 0 && by >= 0);
                assert_true(bx + bw <= p.w && by + bh <= p.h);
                for (int y = by; y < by + bh; y++)
                    for (int x = bx; x < bx + bw; x++) {
                        assert_int_equal(owner[y * p.w + x], -1);   /* no overlap */
                        owner[y * p.w + x] = r * w->cols + c;
                    }
            }
        /* a pixel no block took has its centre on a bezel, and one a block
         * took has its centre in that tile */
        for (int py = 0; py < p.h; py++)
            for (int px = 0; px < p.w; px++) {
                double cx = (px + 0.5) * (double)W / p.w, cy = (py + 0.5) * (double)H / p.h;
                int c = (int)(cx / (w->tw + w->mx)), r = (int)(cy / (w->th + w->my));
                int in = cx - c * (w->tw + w->mx) < w->tw && cy - r * (w->th + w->my) < w->th;
                assert_int_equal(owner[py * p.w + px], in ? r * w->cols + c : -1);
            }
        free(owner);
    }
}

static void test_downscale_is_the_footprint_mean(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof walls / sizeof *walls; k++) {
        const struct wallcase *w = &walls[k];
        int64_t W = (int64_t)w->cols * w->tw + (w->cols - 1) * w->mx;
        int64_t H = (int64_t)w->rows * w->th + (w->rows - 1) * w->my;
        struct preview p;
        assert_int_equal(preview_init(&p, W, H, w->max_w), 0);
        uint8_t *img = malloc((size_t)p.w * (size_t)p.h * 4);
        assert_non_null(img);
        preview_clear(&p, img);
        for (int r = 0; r < w->rows; r++)
            for (int c = 0; c < w->cols; c++) {
                int64_t x0 = (int64_t)c * (w->tw + w->mx), y0 = (int64_t)r * (w->th + w->my);
                int bx, by, bw, bh;
                preview_block(&p, x0, y0, w->tw, w->th, &bx, &by, &bw, &bh);
                uint8_t *tile = make_tile(x0, y0, w->tw, w->th);
                uint8_t *block = malloc((size_t)bw * (size_t)bh * 4 + 1);
                assert_non_null(block);
                preview_downscale(&p, tile, x0, y0, w->tw, w->th, block);
                /* the other way round: every tile pixel adds to the preview
                 * pixel whose footprint holds it, if that pixel is the block's */
                uint64_t *sum = calloc((size_t)bw * (size_t)bh * 5 + 1, sizeof *sum);
                int *ix = malloc(sizeof *ix * (size_t)W), *iy = malloc(sizeof *iy * (size_t)H);
                assert_true(sum && ix && iy);
                /* the footprints as the header defines them */
                for (int64_t q = 0; q < p.w; q++)
                    for (int64_t x = q * W / p.w; x < (q + 1) * W / p.w; x++)
                        ix[x] = (int)q;
                for (int64_t q = 0; q < p.h; q++)
                    for (int64_t y = q * H / p.h; y < (q + 1) * H / p.h; y++)
                        iy[y] = (int)q;
                for (int y = 0; y < w->th; y++)
                    for (int x = 0; x < w->tw; x++) {
                        int64_t i = ix[x0 + x] - bx, j = iy[y0 + y] - by;
                        if (i < 0 || i >= bw || j < 0 || j >= bh)
                            continue;
                        uint64_t *s5 = sum + (j * bw + i) * 5;
                        for (int ch = 0; ch < 4; ch++)
                            s5[ch] += pixel(x0 + x, y0 + y, ch);
                        s5[4]++;
                    }
                for (int q = 0; q < bw * bh; q++) {
                    uint64_t *s5 = sum + q * 5, n = s5[4];
                    assert_true(n > 0);
                    for (int ch = 0; ch < 4; ch++)
                        assert_int_equal(block[q * 4 + ch], (2 * s5[ch] + n) / (2 * n));
                }
                free(sum);
                free(ix);
                free(iy);
                preview_paste(&p, img, bx, by, bw, bh, block);
                free(block);
                free(tile);
            }
        /* a canvas within the limit: the preview is the canvas, bezels grey */
        if (W <= w->max_w) {
            for (int64_t y = 0; y < H; y++)
                for (int64_t x = 0; x < W; x++) {
                    int c = (int)(x / (w->tw + w->mx)), r = (int)(y / (w->th + w->my));
                    int in = x - c * (w->tw + w->mx) < w->tw && y - r * (w->th + w->my) < w->th;
                    for (int ch = 0; ch < 4; ch++)
                        assert_int_equal(img[((size_t)y * (size_t)p.w + (size_t)x) * 4 + (size_t)ch],
                                         in ? pixel(x, y, ch)
                                            : ch == 3 ? 255 : PREVIEW_BEZEL);
                }
        }
        free(img);
    }
}

static void test_bad_sizes(void **state)
{
    (void)state;
    struct preview p;
    assert_int_equal(preview_init(&p, 0, 10, 1024), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "preview"));
    assert_int_equal(preview_init(&p, 10, -1, 1024), -BW_EARG);
    assert_int_equal(preview_init(&p, 10, 10, 0), -BW_EARG);
    assert_int_equal(preview_init(&p, (int64_t)1 << 32, 10, 1024), -BW_EARG);
    /* the smallest: one pixel */
    assert_int_equal(preview_init(&p, 1, 1, 1024), 0);
    assert_int_equal(p.w, 1);
    assert_int_equal(p.h, 1);
    /* very wide and flat: at least one row */
    assert_int_equal(preview_init(&p, 100000, 3, 1024), 0);
    assert_int_equal(p.w, 1024);
    assert_int_equal(p.h, 1);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_size_and_partition),
        cmocka_unit_test(test_downscale_is_the_footprint_mean),
        cmocka_unit_test(test_bad_sizes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
