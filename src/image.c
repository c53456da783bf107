/*
 * image.c - float RGBA images and their files.
 *
 * Memory: w*h pixels of 4 floats (R, G, B, A), premultiplied by A, row 0 at
 * the top, no padding between rows.
 *
 * PNG (libpng): written composited over an opaque background, 8 or 16 bits
 * per channel, RGBA with alpha 255/65535.  libpng reports errors by longjmp;
 * every function that calls it keeps what it must release in variables set
 * before setjmp or declared volatile, so the jump path frees everything.
 *
 * EXR (OpenEXRCore): one scanline part, channels A, B, G, R (the file sorts
 * them by name) as half floats, ZIP compression (16 lines per chunk), data
 * and display window (0,0)-(w-1,h-1), values premultiplied as stored here.
 * Reading accepts scanline files with half or float R, G, B and optional A
 * (1 when absent), any compression the library decodes, any data window.
 *
 * Writers are atomic: they write "path.tmp.<pid>" in path's own directory
 * and rename it over path only when every write and the close succeeded, so
 * a reader never sees a half-written file under the final name (a killed
 * writer leaves at most its temporary).  On failure the temporary file is
 * removed and the message names path and the errno text of the write that
 * failed (full disk, file size limit, unwritable directory).  fsync is not
 * called: the rename guards against partial files, not against power loss.
 */
#define _POSIX_C_SOURCE 200809L
#include "image.h"

#include "bw.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <png.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <openexr.h>
/* The bit-shifting conversion: no lookup table, so no libImath to link. */
#define IMATH_HALF_NO_LOOKUP_TABLE
#include <Imath/half.h>

#define EXR_LINES_MAX_DEFAULT 16   /* ZIP compresses 16 scanlines a chunk */

struct image *image_new(int w, int h)
{
    struct image *im;
    size_t n;

    if (w <= 0 || h <= 0) {
        bw_error(BW_EARG, "image: bad size %dx%d", w, h);
        return NULL;
    }
    if (bw_mul_size((size_t)w, (size_t)h, &n) != 0 ||
        bw_mul_size(n, 4 * sizeof(float), &n) != 0) {
        bw_error(BW_ERANGE, "image: size %dx%d overflows", w, h);
        return NULL;
    }
    im = malloc(sizeof *im);
    if (im == NULL) {
        bw_error(BW_ENOMEM, "image: no memory for %dx%d", w, h);
        return NULL;
    }
    im->rgba = calloc(1, n);
    if (im->rgba == NULL) {
        free(im);
        bw_error(BW_ENOMEM, "image: no memory for %dx%d", w, h);
        return NULL;
    }
    im->w = w;
    im->h = h;
    return im;
}

void image_free(struct image *im)
{
    if (im == NULL)
        return;
    free(im->rgba);
    free(im);
}

static size_t npix(const struct image *im)
{
    return (size_t)im->w * (size_t)im->h;
}

/* "path.tmp.<pid>" in buf; -BW_ERANGE when it does not fit. */
static int tmp_name(const char *path, char *buf, size_t cap)
{
    int n = snprintf(buf, cap, "%s.tmp.%ld", path, (long)getpid());
    if (n < 0 || (size_t)n >= cap)
        return bw_error(BW_ERANGE, "%s: path too long", path);
    return 0;
}

/* Renames tmp over path, or removes tmp; 0 or -BW_EIO. */
static int tmp_commit(const char *tmp, const char *path)
{
    if (rename(tmp, path) != 0) {
        int e = errno;
        unlink(tmp);
        return bw_error(BW_EIO, "%s: cannot rename '%s': %s", path, tmp,
                        strerror(e));
    }
    return 0;
}

/* ---------------------------------------------------------------- PNG */

/* libpng's error and (for writing) I/O context: the message of the error
 * that jumped, the stream and the errno of the first failed write. */
struct png_err {
    char msg[256];
    FILE *f;
    int io_errno;
};

static void png_on_error(png_structp png, png_const_charp msg)
{
    struct png_err *e = png_get_error_ptr(png);
    snprintf(e->msg, sizeof e->msg, "%s", msg);
    png_longjmp(png, 1);
}

/* libpng's default writer loses errno; these keep it for the message. */
static void png_sink_write(png_structp png, png_bytep data, size_t n)
{
    struct png_err *e = png_get_io_ptr(png);
    errno = 0;
    if (fwrite(data, 1, n, e->f) != n) {
        e->io_errno = errno ? errno : EIO;
        png_error(png, "write failed");
    }
}

static void png_sink_flush(png_structp png)
{
    struct png_err *e = png_get_io_ptr(png);
    errno = 0;
    if (fflush(e->f) != 0) {
        e->io_errno = errno ? errno : EIO;
        png_error(png, "write failed");
    }
}

static void png_on_warning(png_structp png, png_const_charp msg)
{
    (void)png;
    (void)msg;   /* library code does not print; warnings are not errors */
}

static double clamp01(double v)
{
    if (!(v > 0.0))   /* also maps NaN to 0 */
        return 0.0;
    return v < 1.0 ? v : 1.0;
}

/* Row y of im composited over bg and quantised into out (big-endian words
 * for 16 bits, as PNG stores them). */
static void png_pack_row(const struct image *im, int y, int bits,
                         const float bg[3], unsigned char *out)
{
    const float *p = im->rgba + (size_t)y * (size_t)im->w * 4;
    double scale = bits == 16 ? 65535.0 : 255.0;

    for (int x = 0; x < im->w; x++, p += 4) {
        double a = p[3];
        for (int c = 0; c < 4; c++) {
            double v = c < 3 ? p[c] + (1.0 - a) * bg[c] : 1.0;
            unsigned q = (unsigned)floor(clamp01(v) * scale + 0.5);
            if (bits == 16) {
                *out++ = (unsigned char)(q >> 8);
                *out++ = (unsigned char)(q & 0xff);
            } else {
                *out++ = (unsigned char)q;
            }
        }
    }
}

/* Where PNG rows come from: a float image composited over bg, an 8-bit
 * RGBA buffer as it is, or a function producing 8-bit RGBA rows in order. */
struct png_rows {
    const struct image *im;
    const float *bg;
    const uint8_t *rgba8;
    int w, h, bits;
    int (*fill)(void *ctx, int y, uint8_t *row);
    void *ctx;
};

static int png_row(const struct png_rows *src, int y, unsigned char *row)
{
    size_t n = (size_t)src->w * 4 * (size_t)(src->bits / 8);
    if (src->fill)
        return src->fill(src->ctx, y, row);
    if (src->rgba8)
        memcpy(row, src->rgba8 + (size_t)y * n, n);
    else
        png_pack_row(src->im, y, src->bits, src->bg, row);
    return 0;
}

/* Writes the PNG stream to f.  0 or -BW_EIO naming path. */
static int png_write_stream(const struct png_rows *src, FILE *f, const char *path,
                            unsigned char *row, int stored)
{
    struct png_err err = {"", f, 0};
    png_structp png;
    png_infop info = NULL;

    png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &err, png_on_error,
                                  png_on_warning);
    if (png == NULL)
        return bw_error(BW_EIO, "%s: cannot create libpng writer", path);
    info = png_create_info_struct(png);
    if (info == NULL) {
        png_destroy_write_struct(&png, NULL);
        return bw_error(BW_EIO, "%s: cannot create libpng info", path);
    }
    /* Nothing is allocated between here and the jump target except by
     * libpng itself, which png_destroy_write_struct releases. */
    if (setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        if (err.io_errno)
            return bw_error(BW_EIO, "%s: write failed: %s", path,
                            strerror(err.io_errno));
        return bw_error(BW_EIO, "%s: libpng: %s", path, err.msg);
    }
    png_set_write_fn(png, &err, png_sink_write, png_sink_flush);
    png_set_IHDR(png, info, (png_uint_32)src->w, (png_uint_32)src->h, src->bits,
                 PNG_COLOR_TYPE_RGB_ALPHA, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    /* speed over size: a wall writes many megapixels a frame */
    png_set_compression_level(png, stored ? 0 : 1);
    if (stored)
        png_set_filter(png, 0, PNG_FILTER_NONE);
    png_write_info(png, info);
    for (int y = 0; y < src->h; y++) {
        int rc = png_row(src, y, row);
        if (rc < 0) {   /* the row source failed (message recorded) */
            png_destroy_write_struct(&png, &info);
            return rc;
        }
        png_write_row(png, row);
    }
    png_write_end(png, info);
    png_destroy_write_struct(&png, &info);
    return 0;
}

static int write_png_rows(const struct png_rows *src, const char *path)
{
    char tmp[4096];
    unsigned char *row = NULL;
    FILE *f = NULL;
    int rc = tmp_name(path, tmp, sizeof tmp);
    if (rc != 0)
        return rc;
    row = malloc((size_t)src->w * 4 * (size_t)(src->bits / 8));
    if (row == NULL)
        return bw_error(BW_ENOMEM, "%s: no memory for a %d-pixel row", path,
                        src->w);
    f = fopen(tmp, "wb");
    if (f == NULL) {
        rc = bw_error(BW_EIO, "%s: cannot create '%s': %s", path, tmp,
                      strerror(errno));
        goto out;
    }
    rc = png_write_stream(src, f, path, row, 0);
    if (rc == 0 && fflush(f) != 0)
        rc = bw_error(BW_EIO, "%s: write failed: %s", path, strerror(errno));
    /* close reports what the last buffered write could not (NFS, quotas) */
    if (fclose(f) != 0 && rc == 0)
        rc = bw_error(BW_EIO, "%s: close failed: %s", path, strerror(errno));
    f = NULL;
    if (rc == 0)
        rc = tmp_commit(tmp, path);
    else
        unlink(tmp);
out:
    free(row);
    return rc;
}

int image_write_png(const struct image *im, const char *path, int bits,
                    const float bg[3])
{
    if (im == NULL || im->rgba == NULL || (bits != 8 && bits != 16))
        return bw_error(BW_EARG, "%s: field 'bits': bad value %d (8 or 16)",
                        path, bits);
    struct png_rows src = {im, bg, NULL, im->w, im->h, bits, NULL, NULL};
    return write_png_rows(&src, path);
}

void image_to_rgba8(const struct image *im, const float bg[3], uint8_t *out)
{
    for (int y = 0; y < im->h; y++)
        png_pack_row(im, y, 8, bg, out + (size_t)y * (size_t)im->w * 4);
}

void image_pack(const struct image *im, int bits, const float bg[3], uint8_t *out)
{
    size_t n = (size_t)im->w * 4 * (bits == 16 ? 2 : 1);
    for (int y = 0; y < im->h; y++)
        png_pack_row(im, y, bits == 16 ? 16 : 8, bg, out + (size_t)y * n);
}

int image_write_png_packed(const uint8_t *px, int w, int h, int bits, const char *path)
{
    if (px == NULL || w <= 0 || h <= 0 || (bits != 8 && bits != 16))
        return bw_error(BW_EARG, "%s: bad %dx%d image of %d bits", path, w, h, bits);
    struct png_rows src = {NULL, NULL, px, w, h, bits, NULL, NULL};
    return write_png_rows(&src, path);
}

void image_to_half(const struct image *im, uint16_t *out)
{
    size_t n = (size_t)im->w * (size_t)im->h * 4;
    for (size_t i = 0; i < n; i++)
        out[i] = imath_float_to_half(im->rgba[i]);
}

int image_write_png_rgba8(const uint8_t *px, int w, int h, const char *path)
{
    if (px == NULL || w <= 0 || h <= 0)
        return bw_error(BW_EARG, "%s: bad %dx%d image", path, w, h);
    struct png_rows src = {NULL, NULL, px, w, h, 8, NULL, NULL};
    return write_png_rows(&src, path);
}

int image_write_png_stream(const char *path, int w, int h,
                           int (*row)(void *ctx, int y, uint8_t *rgba), void *ctx)
{
    if (row == NULL || w <= 0 || h <= 0)
        return bw_error(BW_EARG, "%s: bad %dx%d image", path, w, h);
    struct png_rows src = {NULL, NULL, NULL, w, h, 8, row, ctx};
    return write_png_rows(&src, path);
}

int image_png_rgba8_encode(const uint8_t *px, int w, int h, int stored, unsigned char **out,
                           size_t *len)
{
    *out = NULL;
    *len = 0;
    if (px == NULL || w <= 0 || h <= 0)
        return bw_error(BW_EARG, "PNG in memory: bad %dx%d image", w, h);
    struct png_rows src = {NULL, NULL, px, w, h, 8, NULL, NULL};
    char *mem = NULL;
    size_t n = 0;
    unsigned char *row = malloc((size_t)w * 4);
    FILE *f = row ? open_memstream(&mem, &n) : NULL;
    if (f == NULL) {
        free(row);
        return bw_error(BW_ENOMEM, "PNG in memory: no memory for a %dx%d image", w, h);
    }
    int rc = png_write_stream(&src, f, "PNG in memory", row, stored);
    if (fclose(f) != 0 && rc == 0)
        rc = bw_error(BW_ENOMEM, "PNG in memory: no memory for a %dx%d image", w, h);
    free(row);
    if (rc < 0) {
        free(mem);
        return rc;
    }
    *out = (unsigned char *)mem;
    *len = n;
    return 0;
}

/* Reads an opened PNG file (signature not yet consumed). */
static struct image *png_read_file(FILE *f, const char *path)
{
    struct png_err err = {"", NULL, 0};
    png_structp png;
    png_infop info = NULL;
    /* Assigned after setjmp and released on the jump path: volatile. */
    unsigned char *volatile buf = NULL;
    png_bytep *volatile rows = NULL;
    struct image *volatile im = NULL;
    png_uint_32 w, h;
    int depth, ctype;
    size_t rowbytes;

    png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &err, png_on_error,
                                 png_on_warning);
    if (png == NULL) {
        bw_error(BW_EIO, "%s: cannot create libpng reader", path);
        return NULL;
    }
    info = png_create_info_struct(png);
    if (info == NULL) {
        png_destroy_read_struct(&png, NULL, NULL);
        bw_error(BW_EIO, "%s: cannot create libpng info", path);
        return NULL;
    }
    if (setjmp(png_jmpbuf(png))) {
        bw_error(BW_EFORMAT, "%s: libpng: %s", path, err.msg);
        goto fail;
    }
    png_init_io(png, f);
    png_read_info(png, info);
    png_get_IHDR(png, info, &w, &h, &depth, &ctype, NULL, NULL, NULL);
    if (w > (png_uint_32)INT32_MAX || h > (png_uint_32)INT32_MAX) {
        bw_error(BW_EFORMAT, "%s: field 'size': bad value %ux%u", path,
                 (unsigned)w, (unsigned)h);
        goto fail;
    }
    /* Everything to 8- or 16-bit RGBA: palette and low-bit gray expand,
     * tRNS becomes alpha, gray becomes RGB, missing alpha is filled opaque. */
    png_set_expand(png);
    png_set_gray_to_rgb(png);
    if (!(ctype & PNG_COLOR_MASK_ALPHA) &&
        !png_get_valid(png, info, PNG_INFO_tRNS))
        png_set_add_alpha(png, 0xffff, PNG_FILLER_AFTER);
    png_set_interlace_handling(png);
    png_read_update_info(png, info);
    depth = png_get_bit_depth(png, info);
    rowbytes = png_get_rowbytes(png, info);
    if (png_get_channels(png, info) != 4 || (depth != 8 && depth != 16) ||
        rowbytes != (size_t)w * 4 * (size_t)(depth / 8)) {
        bw_error(BW_EFORMAT, "%s: unsupported PNG layout (%d channels, %d bits)",
                 path, png_get_channels(png, info), depth);
        goto fail;
    }
    im = image_new((int)w, (int)h);
    if (im == NULL)
        goto fail;
    buf = malloc(rowbytes * h);
    rows = malloc(sizeof *rows * h);
    if (buf == NULL || rows == NULL) {
        bw_error(BW_ENOMEM, "%s: no memory for %ux%u pixels", path,
                 (unsigned)w, (unsigned)h);
        goto fail;
    }
    for (png_uint_32 y = 0; y < h; y++)
        rows[y] = buf + rowbytes * y;
    png_read_image(png, rows);
    png_read_end(png, NULL);

    for (size_t i = 0, n = (size_t)w * h * 4; i < n; i++)
        im->rgba[i] = depth == 16
                          ? (float)((buf[2 * i] << 8 | buf[2 * i + 1]) / 65535.0)
                          : (float)(buf[i] / 255.0);
    /* Straight alpha in the file, premultiplied in memory. */
    for (size_t i = 0, n = (size_t)w * h; i < n; i++) {
        float *p = im->rgba + 4 * i;
        p[0] *= p[3];
        p[1] *= p[3];
        p[2] *= p[3];
    }
    png_destroy_read_struct(&png, &info, NULL);
    free(rows);
    free(buf);
    return im;

fail:
    png_destroy_read_struct(&png, &info, NULL);
    free(rows);
    free(buf);
    image_free(im);
    return NULL;
}

/* ---------------------------------------------------------------- EXR */

static _Thread_local char exr_msg[512];

static void exr_on_error(exr_const_context_t ctxt, exr_result_t code,
                         const char *msg)
{
    (void)ctxt;
    snprintf(exr_msg, sizeof exr_msg, "%s (%s)", msg,
             exr_get_error_code_as_string(code));
}

/* The library's message for rv: the last one its handler reported, else the
 * default text of the code. */
static const char *exr_why(exr_result_t rv)
{
    if (exr_msg[0] == '\0')
        snprintf(exr_msg, sizeof exr_msg, "%s",
                 exr_get_default_error_message(rv));
    return exr_msg;
}

static exr_context_initializer_t exr_init(void)
{
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = exr_on_error;
    return init;
}

/* Position of channel name in "RGBA"; -1 for any other channel. */
static int rgba_index(const char *name)
{
    static const char names[] = "RGBA";
    if (name == NULL || name[0] == '\0' || name[1] != '\0')
        return -1;
    const char *p = strchr(names, name[0]);
    return p == NULL ? -1 : (int)(p - names);
}

/* Where the EXR writer's bytes go: our own descriptor, so that every write
 * and the close are checked and the errno of a failure is kept (the
 * library's own file writer reports neither). */
struct exr_sink {
    int fd;
    int io_errno;   /* errno of the first failed write, 0 if none */
};

static int64_t exr_sink_write(exr_const_context_t ctxt, void *user,
                              const void *buf, uint64_t sz, uint64_t offset,
                              exr_stream_error_func_ptr_t error_cb)
{
    struct exr_sink *s = user;
    const unsigned char *p = buf;
    uint64_t done = 0;

    while (done < sz) {
        ssize_t n = pwrite(s->fd, p + done, (size_t)(sz - done),
                           (off_t)(offset + done));
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            if (s->io_errno == 0)
                s->io_errno = n < 0 ? errno : EIO;
            error_cb(ctxt, EXR_ERR_WRITE_IO, "write failed: %s",
                     strerror(s->io_errno));
            return -1;
        }
        done += (uint64_t)n;
    }
    return (int64_t)sz;
}

/* Writes the EXR stream into sink (a new, empty file). */
/* The EXR of a float image im, or (im NULL) of w x h halves px (RGBA
 * interleaved, from image_to_half). */
static int exr_write_stream(const struct image *im, const uint16_t *px, int w, int h,
                            struct exr_sink *sink, const char *path)
{
    exr_context_initializer_t init = exr_init();
    exr_context_t ctx = NULL;
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    int enc_live = 0;
    uint16_t *planes = NULL;   /* 4 planes of w * lines halves, R G B A */
    int32_t lines;
    exr_result_t rv;
    int part, rc = 0;

    exr_msg[0] = '\0';
    init.user_data = sink;
    init.write_fn = exr_sink_write;
    rv = exr_start_write(&ctx, path, EXR_WRITE_FILE_DIRECTLY, &init);
    if (rv != EXR_ERR_SUCCESS) {
        ctx = NULL;
        goto exr_fail;
    }
    if ((rv = exr_add_part(ctx, "rgba", EXR_STORAGE_SCANLINE, &part)) ||
        (rv = exr_initialize_required_attr_simple(ctx, part, w, h,
                                                  EXR_COMPRESSION_ZIP)))
        goto exr_fail;
    for (int c = 0; c < 4; c++) {
        const char *name[4] = {"R", "G", "B", "A"};
        rv = exr_add_channel(ctx, part, name[c], EXR_PIXEL_HALF,
                             c == 3 ? EXR_PERCEPTUALLY_LINEAR
                                    : EXR_PERCEPTUALLY_LOGARITHMIC, 1, 1);
        if (rv != EXR_ERR_SUCCESS)
            goto exr_fail;
    }
    if ((rv = exr_write_header(ctx)) ||
        (rv = exr_get_scanlines_per_chunk(ctx, part, &lines)))
        goto exr_fail;
    if (lines <= 0)
        lines = EXR_LINES_MAX_DEFAULT;
    planes = malloc((size_t)w * (size_t)lines * 4 * sizeof *planes);
    if (planes == NULL) {
        rc = bw_error(BW_ENOMEM, "%s: no memory for %d EXR lines", path, lines);
        goto out;
    }
    for (int y = 0; y < h; y += lines) {
        exr_chunk_info_t ci;
        size_t plane;

        if ((rv = exr_write_scanline_chunk_info(ctx, part, y, &ci)))
            goto exr_fail;
        rv = enc_live ? exr_encoding_update(ctx, part, &ci, &enc)
                      : exr_encoding_initialize(ctx, part, &ci, &enc);
        if (rv != EXR_ERR_SUCCESS)
            goto exr_fail;
        enc_live = 1;
        plane = (size_t)ci.width * (size_t)ci.height;
        for (int32_t r = 0; r < ci.height; r++) {
            size_t o = (size_t)(ci.start_y + r) * (size_t)w * 4;
            for (int32_t x = 0; x < ci.width; x++, o += 4)
                for (int c = 0; c < 4; c++)
                    planes[c * plane + (size_t)r * ci.width + x] =
                        im ? imath_float_to_half(im->rgba[o + c]) : px[o + c];
        }
        for (int k = 0; k < enc.channel_count; k++) {
            exr_coding_channel_info_t *ch = &enc.channels[k];
            int c = rgba_index(ch->channel_name);
            if (c < 0) {
                rc = bw_error(BW_EIO, "%s: unexpected EXR channel '%s'", path,
                              ch->channel_name);
                goto out;
            }
            ch->encode_from_ptr = (const uint8_t *)(planes + c * plane);
            ch->user_pixel_stride = 2;
            ch->user_line_stride = 2 * ci.width;
            ch->user_bytes_per_element = 2;
            ch->user_data_type = EXR_PIXEL_HALF;
        }
        if ((rv = exr_encoding_choose_default_routines(ctx, part, &enc)) ||
            (rv = exr_encoding_run(ctx, part, &enc)))
            goto exr_fail;
    }
    goto out;

exr_fail:
    rc = sink->io_errno
             ? bw_error(BW_EIO, "%s: write failed: %s", path, strerror(sink->io_errno))
             : bw_error(BW_EIO, "%s: OpenEXR: %s", path, exr_why(rv));
out:
    if (enc_live)
        exr_encoding_destroy(ctx, &enc);
    if (ctx != NULL) {
        /* writes the chunk offset table: can fail like any write */
        rv = exr_finish(&ctx);
        if (rv != EXR_ERR_SUCCESS && rc == 0)
            rc = sink->io_errno
                     ? bw_error(BW_EIO, "%s: write failed: %s", path,
                                strerror(sink->io_errno))
                     : bw_error(BW_EIO, "%s: OpenEXR: %s", path, exr_why(rv));
    }
    free(planes);
    return rc;
}

static int write_exr(const struct image *im, const uint16_t *px, int w, int h,
                     const char *path)
{
    char tmp[4096];
    int rc = tmp_name(path, tmp, sizeof tmp);
    if (rc != 0)
        return rc;
    struct exr_sink sink = {open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666), 0};
    if (sink.fd < 0)
        return bw_error(BW_EIO, "%s: cannot create '%s': %s", path, tmp,
                        strerror(errno));
    rc = exr_write_stream(im, px, w, h, &sink, path);
    if (close(sink.fd) != 0 && rc == 0)
        rc = bw_error(BW_EIO, "%s: close failed: %s", path, strerror(errno));
    if (rc == 0)
        return tmp_commit(tmp, path);
    unlink(tmp);
    return rc;
}

int image_write_exr(const struct image *im, const char *path)
{
    if (im == NULL || im->rgba == NULL)
        return bw_error(BW_EARG, "%s: no image", path);
    return write_exr(im, NULL, im->w, im->h, path);
}

int image_write_exr_half(const uint16_t *px, int w, int h, const char *path)
{
    if (px == NULL || w <= 0 || h <= 0)
        return bw_error(BW_EARG, "%s: bad %dx%d image", path, w, h);
    return write_exr(NULL, px, w, h, path);
}

/* Converts one decoded plane of n values of type t into channel c. */
static void exr_store_plane(float *dst, const uint8_t *src, int t, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        float v;
        if (t == EXR_PIXEL_HALF) {
            uint16_t hbits;
            memcpy(&hbits, src + 2 * i, 2);
            v = imath_half_to_float(hbits);
        } else {
            memcpy(&v, src + 4 * i, 4);
        }
        dst[4 * i] = v;
    }
}

static struct image *exr_read_file(const char *path)
{
    exr_context_initializer_t init = exr_init();
    exr_context_t ctx = NULL;
    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    int dec_live = 0;
    const exr_attr_chlist_t *chl;
    exr_attr_box2i_t dw;
    exr_storage_t storage;
    struct image *im = NULL;
    uint8_t *scratch = NULL;   /* 4 planes of w * lines values, 4 bytes each */
    int have[4] = {0, 0, 0, 0};
    int type[4] = {0, 0, 0, 0};
    int32_t lines;
    int64_t w64, h64;
    exr_result_t rv;
    int count;

    exr_msg[0] = '\0';
    init.flags = EXR_CONTEXT_FLAG_DISABLE_CHUNK_RECONSTRUCTION;
    rv = exr_start_read(&ctx, path, &init);
    if (rv != EXR_ERR_SUCCESS) {
        ctx = NULL;
        goto exr_fail;
    }
    if ((rv = exr_get_count(ctx, &count)) ||
        (rv = exr_get_storage(ctx, 0, &storage)) ||
        (rv = exr_get_data_window(ctx, 0, &dw)) ||
        (rv = exr_get_channels(ctx, 0, &chl)) ||
        (rv = exr_get_scanlines_per_chunk(ctx, 0, &lines)))
        goto exr_fail;
    if (storage != EXR_STORAGE_SCANLINE) {
        bw_error(BW_EFORMAT, "%s: field 'storage': only scanline EXR parts are "
                 "read (got %d)", path, (int)storage);
        goto fail;
    }
    for (int k = 0; k < chl->num_channels; k++) {
        const exr_attr_chlist_entry_t *e = &chl->entries[k];
        int c = rgba_index(e->name.str);
        if (c < 0)
            continue;
        if ((e->pixel_type != EXR_PIXEL_HALF && e->pixel_type != EXR_PIXEL_FLOAT)
            || e->x_sampling != 1 || e->y_sampling != 1) {
            bw_error(BW_EFORMAT, "%s: channel '%s': unsupported type %d or "
                     "sampling %dx%d", path, e->name.str, (int)e->pixel_type,
                     e->x_sampling, e->y_sampling);
            goto fail;
        }
        have[c] = 1;
        type[c] = e->pixel_type;
    }
    if (!have[0] || !have[1] || !have[2]) {
        bw_error(BW_EFORMAT, "%s: field 'channels': R, G and B required", path);
        goto fail;
    }
    w64 = (int64_t)dw.max.x - dw.min.x + 1;
    h64 = (int64_t)dw.max.y - dw.min.y + 1;
    if (w64 <= 0 || h64 <= 0 || w64 > INT32_MAX || h64 > INT32_MAX ||
        lines <= 0) {
        bw_error(BW_EFORMAT, "%s: field 'dataWindow': bad value (%d,%d)-(%d,%d)",
                 path, dw.min.x, dw.min.y, dw.max.x, dw.max.y);
        goto fail;
    }
    im = image_new((int)w64, (int)h64);
    if (im == NULL)
        goto fail;
    scratch = malloc((size_t)im->w * (size_t)lines * 4 * 4);
    if (scratch == NULL) {
        bw_error(BW_ENOMEM, "%s: no memory for %d EXR lines", path, lines);
        goto fail;
    }
    if (!have[3])
        for (size_t i = 0; i < npix(im); i++)
            im->rgba[4 * i + 3] = 1.0f;

    for (int64_t y = dw.min.y; y <= dw.max.y;) {
        exr_chunk_info_t ci;
        size_t plane;

        if ((rv = exr_read_scanline_chunk_info(ctx, 0, (int)y, &ci)))
            goto exr_fail;
        if (ci.height <= 0 || ci.height > lines || ci.width != im->w ||
            ci.start_y < dw.min.y || ci.start_y + ci.height - 1 > dw.max.y) {
            bw_error(BW_EFORMAT, "%s: chunk at line %d: bad extent %dx%d", path,
                     (int)y, ci.width, ci.height);
            goto fail;
        }
        rv = dec_live ? exr_decoding_update(ctx, 0, &ci, &dec)
                      : exr_decoding_initialize(ctx, 0, &ci, &dec);
        if (rv != EXR_ERR_SUCCESS)
            goto exr_fail;
        dec_live = 1;
        plane = (size_t)ci.width * (size_t)ci.height;
        for (int k = 0; k < dec.channel_count; k++) {
            exr_coding_channel_info_t *ch = &dec.channels[k];
            int c = rgba_index(ch->channel_name);
            if (c < 0) {
                ch->decode_to_ptr = NULL;   /* skipped */
                continue;
            }
            ch->decode_to_ptr = scratch + (size_t)c * plane * 4;
            ch->user_bytes_per_element = ch->bytes_per_element;
            ch->user_data_type = ch->data_type;
            ch->user_pixel_stride = ch->bytes_per_element;
            ch->user_line_stride = ch->bytes_per_element * ci.width;
        }
        if ((rv = exr_decoding_choose_default_routines(ctx, 0, &dec)) ||
            (rv = exr_decoding_run(ctx, 0, &dec)))
            goto exr_fail;
        for (int c = 0; c < 4; c++)
            if (have[c])
                exr_store_plane(im->rgba + (size_t)(ci.start_y - dw.min.y) *
                                               im->w * 4 + c,
                                scratch + (size_t)c * plane * 4, type[c], plane);
        y = (int64_t)ci.start_y + ci.height;
    }
    goto out;

exr_fail:
    bw_error(rv == EXR_ERR_FILE_ACCESS ? BW_EIO : BW_EFORMAT, "%s: OpenEXR: %s",
             path, exr_why(rv));
fail:
    image_free(im);
    im = NULL;
out:
    if (dec_live)
        exr_decoding_destroy(ctx, &dec);
    if (ctx != NULL)
        exr_finish(&ctx);
    free(scratch);
    return im;
}

struct image *image_read(const char *path)
{
    static const unsigned char exr_magic[4] = {0x76, 0x2f, 0x31, 0x01};
    unsigned char sig[8];
    struct image *im;
    FILE *f = fopen(path, "rb");
    size_t n;

    if (f == NULL) {
        bw_error(BW_EIO, "%s: cannot open: %s", path, strerror(errno));
        return NULL;
    }
    n = fread(sig, 1, sizeof sig, f);
    if (n == sizeof sig && png_sig_cmp(sig, 0, sizeof sig) == 0) {
        rewind(f);
        im = png_read_file(f, path);
        fclose(f);
        return im;
    }
    fclose(f);
    if (n >= 4 && memcmp(sig, exr_magic, 4) == 0)
        return exr_read_file(path);
    bw_error(BW_EFORMAT, "%s: not a PNG or EXR file (bad magic)", path);
    return NULL;
}

/* ---------------------------------------------------------- pixels */

/* Clips [*a, *a + *n) to [0, lim); returns the count left (>= 0). */
static int64_t clip_span(int64_t *a, int64_t n, int64_t lim, int64_t *skip)
{
    int64_t lo = *a, hi = *a + n;
    *skip = lo < 0 ? -lo : 0;
    if (lo < 0)
        lo = 0;
    if (hi > lim)
        hi = lim;
    *a = lo;
    return hi > lo ? hi - lo : 0;
}

void image_blit(struct image *dst, const struct image *src, int x, int y)
{
    int64_t x0 = x, y0 = y, sx, sy, nx, ny;

    if (dst == NULL || src == NULL)
        return;
    nx = clip_span(&x0, src->w, dst->w, &sx);
    ny = clip_span(&y0, src->h, dst->h, &sy);
    for (int64_t r = 0; r < ny; r++)
        memmove(dst->rgba + ((size_t)(y0 + r) * dst->w + (size_t)x0) * 4,
               src->rgba + ((size_t)(sy + r) * src->w + (size_t)sx) * 4,
               (size_t)nx * 4 * sizeof(float));
}

void image_fill(struct image *dst, int x, int y, int w, int h,
                const float rgb[3])
{
    int64_t x0 = x, y0 = y, skip, nx, ny;

    if (dst == NULL || w <= 0 || h <= 0)
        return;
    nx = clip_span(&x0, w, dst->w, &skip);
    ny = clip_span(&y0, h, dst->h, &skip);
    for (int64_t r = 0; r < ny; r++) {
        float *p = dst->rgba + ((size_t)(y0 + r) * dst->w + (size_t)x0) * 4;
        for (int64_t i = 0; i < nx; i++, p += 4) {
            p[0] = rgb[0];
            p[1] = rgb[1];
            p[2] = rgb[2];
            p[3] = 1.0f;
        }
    }
}

int image_compare(const struct image *a, const struct image *b,
                  struct image_diff *d)
{
    double sum = 0.0, mse;
    size_t n;

    if (a->w != b->w || a->h != b->h)
        return bw_error(BW_EARG, "image_compare: size %dx%d differs from %dx%d",
                        a->w, a->h, b->w, b->h);
    memset(d, 0, sizeof *d);
    n = npix(a) * 4;
    for (size_t i = 0; i < n; i++) {
        double e = fabs((double)a->rgba[i] - (double)b->rgba[i]);
        sum += e * e;
        if (e > d->max_abs) {
            d->max_abs = e;
            d->max_c = (int)(i % 4);
            d->max_x = (int)(i / 4 % (size_t)a->w);
            d->max_y = (int)(i / 4 / (size_t)a->w);
        }
    }
    mse = sum / (double)n;
    d->rmse = sqrt(mse);
    d->psnr = mse == 0.0 ? INFINITY : 10.0 * log10(1.0 / mse);
    return 0;
}
