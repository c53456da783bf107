/*
 * preview.h - the mosaic preview of a live session: the whole canvas (tiles
 * and the bezels between them) scaled down to at most a given width, built
 * from blocks that each rank cuts from its own tiles.  Plain C, no MPI: the
 * caller moves the blocks (render_main.c, at the pass sync).
 *
 * Geometry.  A W x H canvas gets a pw x ph preview, pw = min(W, max_w),
 * ph = max(1, round(H * pw / W)).  Preview pixel (px, py) covers the canvas
 * cells x in [floor(px*W/pw), floor((px+1)*W/pw)), likewise y: the
 * footprints partition the canvas.  A pixel is taken from the tile that
 * holds its footprint's centre ((px + 1/2) * W/pw, ...) and is the mean of
 * that tile's pixels inside its footprint, rounded to nearest; a pixel
 * whose centre falls on a bezel is bezel grey (64, 64, 64, 255), as the
 * --mosaic-bezels picture has it.  So every pixel comes from exactly one
 * tile or bezel, the block a tile gives is a rectangle of the preview that
 * every rank computes alike, and a canvas no wider than max_w gives the
 * canvas itself.
 */
#ifndef PREVIEW_H
#define PREVIEW_H

#include <stdint.h>

#define PREVIEW_BEZEL 64   /* grey level of bezel pixels */

struct preview {
    int64_t canvas_w, canvas_h;
    int w, h;              /* the preview */
};

/* The preview of a W x H canvas at most max_w pixels wide.  0, or -BW_EARG
 * (message recorded) when a size is not positive or the canvas is wider
 * than 2^31 pixels. */
int preview_init(struct preview *p, int64_t W, int64_t H, int max_w);

/* The rectangle of preview pixels (*bx, *by, *bw, *bh) whose centres lie in
 * the tile at canvas (x0, y0), tw x th pixels; *bw or *bh is 0 when there
 * are none (a tile narrower than a preview pixel may give none). */
void preview_block(const struct preview *p, int64_t x0, int64_t y0, int tw, int th,
                   int *bx, int *by, int *bw, int *bh);

/* Fills the block of that tile (bw*bh*4 bytes, RGBA, row-major) from the
 * tile's 8-bit RGBA pixels (tw*th*4 bytes, row 0 at the top). */
void preview_downscale(const struct preview *p, const uint8_t *tile, int64_t x0, int64_t y0,
                       int tw, int th, uint8_t *block);

/* Sets every pixel of img (w*h*4 bytes) to bezel grey, opaque. */
void preview_clear(const struct preview *p, uint8_t *img);

/* Copies a block (bw*bh*4 bytes) into img at (bx, by). */
void preview_paste(const struct preview *p, uint8_t *img, int bx, int by, int bw, int bh,
                   const uint8_t *block);

#endif
