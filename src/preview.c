/*
 * preview.c - the mosaic preview's geometry and box-filter downscaling
 * (preview.h).  Integer arithmetic throughout, so that every rank cuts the
 * same blocks: canvas sizes are below 2^31, so products of two coordinates
 * fit 63 bits.
 */
#include "preview.h"

#include "bw.h"

#include <string.h>

int preview_init(struct preview *p, int64_t W, int64_t H, int max_w)
{
    memset(p, 0, sizeof *p);
    if (W <= 0 || H <= 0 || W > INT32_MAX || H > INT32_MAX || max_w <= 0)
        return bw_error(BW_EARG, "preview: bad canvas %lldx%lld or width %d",
                        (long long)W, (long long)H, max_w);
    p->canvas_w = W;
    p->canvas_h = H;
    p->w = W < max_w ? (int)W : max_w;
    int64_t h = (2 * H * p->w + W) / (2 * W);   /* round(H * w / W) */
    p->h = h < 1 ? 1 : (int)h;
    return 0;
}

/* ceil(a / b) for b > 0 and any a. */
static int64_t ceil_div(int64_t a, int64_t b)
{
    return a >= 0 ? (a + b - 1) / b : -((-a) / b);
}

static int64_t clamp64(int64_t v, int64_t lo, int64_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

/* Preview pixels [*first, *end) along one axis (n preview pixels over a
 * canvas of N) whose centres (2i+1)*N/(2n) lie in [c0, c0 + len). */
static void span(int64_t N, int n, int64_t c0, int64_t len, int *first, int *end)
{
    int64_t a = ceil_div(2 * n * c0 - N, 2 * N);
    int64_t b = ceil_div(2 * n * (c0 + len) - N, 2 * N);
    *first = (int)clamp64(a, 0, n);
    *end = (int)clamp64(b, 0, n);
    if (*end < *first)
        *end = *first;
}

void preview_block(const struct preview *p, int64_t x0, int64_t y0, int tw, int th,
                   int *bx, int *by, int *bw, int *bh)
{
    int x1, y1;
    span(p->canvas_w, p->w, x0, tw, bx, &x1);
    span(p->canvas_h, p->h, y0, th, by, &y1);
    *bw = x1 - *bx;
    *bh = y1 - *by;
}

/* First canvas cell of preview pixel i (n over N): floor(i * N / n). */
static int64_t cell(int64_t N, int n, int64_t i)
{
    return i * N / n;
}

void preview_downscale(const struct preview *p, const uint8_t *tile, int64_t x0, int64_t y0,
                       int tw, int th, uint8_t *block)
{
    int bx, by, bw, bh;
    preview_block(p, x0, y0, tw, th, &bx, &by, &bw, &bh);
    const int64_t W = p->canvas_w, n = p->w, dq = W / n, dr = W % n;
    for (int j = 0; j < bh; j++) {
        /* the footprint clipped to the tile, in tile coordinates */
        int64_t ya = clamp64(cell(p->canvas_h, p->h, by + j) - y0, 0, th);
        int64_t yb = clamp64(cell(p->canvas_h, p->h, by + j + 1) - y0, 0, th);
        /* footprint starts floor(i * W / n) stepped without dividing: q is
         * the quotient and r the remainder of (bx + i + 1) * W / n */
        int64_t q = (int64_t)(bx + 1) * W / n, r = (int64_t)(bx + 1) * W % n;
        int64_t xa = clamp64(cell(W, p->w, bx) - x0, 0, tw);
        for (int i = 0; i < bw; i++) {
            int64_t xb = clamp64(q - x0, 0, tw);
            uint64_t sum[4] = {0, 0, 0, 0};
            for (int64_t y = ya; y < yb; y++) {
                const uint8_t *s = tile + ((size_t)y * (size_t)tw + (size_t)xa) * 4;
                for (int64_t x = xa; x < xb; x++, s += 4)
                    for (int c = 0; c < 4; c++)
                        sum[c] += s[c];
            }
            /* the centre is inside the tile, so the footprint meets it */
            uint64_t cnt = (uint64_t)((xb - xa) * (yb - ya));
            uint8_t *d = block + ((size_t)j * (size_t)bw + (size_t)i) * 4;
            for (int c = 0; c < 4; c++)
                d[c] = cnt ? (uint8_t)((sum[c] + cnt / 2) / cnt) : 0;
            xa = xb;
            q += dq;
            if ((r += dr) >= n) {
                q++;
                r -= n;
            }
        }
    }
}

void preview_clear(const struct preview *p, uint8_t *img)
{
    size_t n = (size_t)p->w * (size_t)p->h;
    for (size_t i = 0; i < n; i++) {
        img[4 * i] = img[4 * i + 1] = img[4 * i + 2] = PREVIEW_BEZEL;
        img[4 * i + 3] = 255;
    }
}

void preview_paste(const struct preview *p, uint8_t *img, int bx, int by, int bw, int bh,
                   const uint8_t *block)
{
    for (int j = 0; j < bh; j++)
        memcpy(img + ((size_t)(by + j) * (size_t)p->w + (size_t)bx) * 4,
               block + (size_t)j * (size_t)bw * 4, (size_t)bw * 4);
}
