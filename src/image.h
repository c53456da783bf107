/*
 * image.h - float RGBA images (premultiplied alpha, row 0 at the top), PNG
 * (libpng, 8/16-bit) and EXR (OpenEXRCore, half RGBA) files, comparison.
 */
#ifndef IMAGE_H
#define IMAGE_H

#include <stddef.h>
#include <stdint.h>

struct image {
    int w, h;
    float *rgba;     /* w*h*4, premultiplied, row-major from the top */
};

/* A zeroed (transparent black) image; NULL on bad size or no memory. */
struct image *image_new(int w, int h);
void image_free(struct image *im);

/* Writes im composited over bg (opaque result) as 8- or 16-bit RGBA PNG:
 * c + (1 - a) * bg clamped to [0,1], rounded to the nearest 1/255 or
 * 1/65535, alpha 1.  Atomic: written to path.tmp.<pid> and renamed; the
 * temporary file is removed on failure.  0 or -BW_EIO with message
 * (-BW_EARG for bits other than 8 or 16). */
int image_write_png(const struct image *im, const char *path, int bits,
                    const float bg[3]);
/* Composites im over bg and quantises to 8-bit RGBA exactly as
 * image_write_png(im, ..., 8, bg) does; out holds w*h*4 bytes. */
void image_to_rgba8(const struct image *im, const float bg[3], uint8_t *out);
/* Composites im over bg and quantises to bits (8 or 16) RGBA exactly as
 * image_write_png(im, ..., bits, bg) does (16 bits: big-endian words, as
 * PNG stores them); out holds w*h*4*(bits/8) bytes. */
void image_pack(const struct image *im, int bits, const float bg[3], uint8_t *out);
/* Writes a buffer from image_pack() as the PNG image_write_png() would have
 * written from the image, atomically.  0 or -BW_EIO / -BW_EARG. */
int image_write_png_packed(const uint8_t *px, int w, int h, int bits, const char *path);
/* im as half floats, RGBA interleaved (w*h*4 values), as EXR stores them. */
void image_to_half(const struct image *im, uint16_t *out);
/* Writes halves from image_to_half() as the EXR image_write_exr() would
 * have written from the image, atomically.  0 or -BW_EIO / -BW_EARG. */
int image_write_exr_half(const uint16_t *px, int w, int h, const char *path);
/* Writes an 8-bit RGBA buffer (w*h*4 bytes, row 0 at the top) as a PNG,
 * atomically.  0 or -BW_EIO / -BW_EARG with message. */
int image_write_png_rgba8(const uint8_t *px, int w, int h, const char *path);
/* An 8-bit RGBA PNG of w x h whose rows row(ctx, y, out) writes in order
 * (w*4 bytes each), so a large picture need never be held whole; written to
 * a temporary name and renamed when complete.  A negative return from row
 * stops it (that error is returned, the file is not left). */
int image_write_png_stream(const char *path, int w, int h,
                           int (*row)(void *ctx, int y, uint8_t *rgba), void *ctx);
/* Encodes an 8-bit RGBA buffer (w*h*4 bytes) as PNG in memory, like
 * image_write_png_rgba8: *out is malloc'd (the caller frees it), *len
 * bytes.  stored: no filter and deflate's stored blocks (about w*h*4 bytes,
 * ten times faster to make: for a reader on the same machine), else as
 * the files (level 1, adaptive filters).  0, or -BW_EARG / -BW_ENOMEM /
 * -BW_EIO with message and *out = NULL. */
int image_png_rgba8_encode(const uint8_t *px, int w, int h, int stored, unsigned char **out,
                           size_t *len);
/* Writes im as half-float premultiplied RGBA EXR (OpenEXRCore): one
 * scanline part, ZIP compression, data window (0,0)-(w-1,h-1), no
 * background.  Atomic like image_write_png.  0 or -BW_EIO with message. */
int image_write_exr(const struct image *im, const char *path);
/* Reads a PNG (8/16-bit, any colour type, converted to RGBA in [0,1]; the
 * file's straight alpha is premultiplied) or an EXR (scanline; R, G, B and
 * optional A, half or float; A = 1 when absent; other channels ignored),
 * chosen by the file's magic.  Returns a new image or NULL with message. */
struct image *image_read(const char *path);

/* Copies src into dst at (x, y), clipped (replaces, does not composite). */
void image_blit(struct image *dst, const struct image *src, int x, int y);
/* Fills a rectangle with an opaque colour, clipped. */
void image_fill(struct image *dst, int x, int y, int w, int h, const float rgb[3]);

struct image_diff {
    double rmse, psnr;        /* over all channels, values in [0,1];
                                 psnr = +inf when identical */
    double max_abs;
    int max_x, max_y, max_c;  /* where max_abs was found */
};

/* Compares two images of equal size over all w*h*4 values: rmse,
 * psnr = 10 log10(1 / mse), and the first largest |a - b| in row-major order.
 * 0, or -BW_EARG when sizes differ. */
int image_compare(const struct image *a, const struct image *b,
                  struct image_diff *d);

#endif
