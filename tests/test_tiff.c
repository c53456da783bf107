/*
 * test_tiff.c - the TIFF reader (preprocess/tiff.c through vol_open): a
 * folder of slices named z1..z12 (natural order), multi-page files, 8- and
 * 16-bit unsigned, 16-bit signed and 32-bit float grey, 8-bit RGB and RGBA
 * (stored rgba8, alpha 255 for RGB), strips and tiles,
 * no compression, LZW and Deflate, reduced-resolution pages skipped, spacing
 * from ImageJ's description and from the resolution tags, and a table of bad
 * inputs that must each be refused with one message naming the file, page
 * and field -- and nothing from libtiff on stderr.
 *
 * Files are written with libtiff into a scratch directory, except the
 * truncated ones, which are written byte by byte here (directories first, so
 * that cutting the file cuts only pixels).  Every voxel read back is compared
 * with the value written (u8/u16/RGB(A) exactly; i16/f32 through the
 * documented mapping to u16).
 */
#define _XOPEN_SOURCE 700
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "scratch.h"
#include "readers.h"
#include "volume.h"

#include <fcntl.h>
#include <math.h>
#include <string.h>
#include <sys/stat.h>
#include <tiffio.h>
#include <unistd.h>

/* ---- values ---- */

/* The value written at (x, y) of slice z, exactly representable in t. */
static double value(enum bw_type t, uint32_t x, uint32_t y, int64_t z)
{
    uint32_t k = (uint32_t)z;
    switch (t) {
    case BW_U8: return (double)((x * 7u + y * 13u + k * 31u + 3u) & 0xffu);
    case BW_U16: return (double)((x * 40503u + y * 977u + k * 12345u + 17u) & 0xffffu);
    case BW_I16: return -1000.0 + (double)((x * 37u + y * 11u + k * 101u) % 3001u);
    case BW_F32: return (double)(float)(x * 0.37 - y * 1.1 + (double)k * 3.5);
    case BW_RGB8: case BW_RGBA8: break; /* chan() */
    }
    return 0.0;
}

/* Channel c (0..3: r, g, b, a) written at (x, y) of colour slice z. */
static uint8_t chan(uint32_t x, uint32_t y, int64_t z, int c)
{
    static const uint32_t m[4][3] = {{7, 13, 31}, {29, 3, 17}, {5, 41, 11}, {3, 5, 97}};
    uint32_t k = (uint32_t)z;
    return (uint8_t)((x * m[c][0] + y * m[c][1] + k * m[c][2] + 61u * (uint32_t)c + 3u) & 0xffu);
}

static void put(enum bw_type t, void *buf, size_t i, uint32_t x, uint32_t y, int64_t z)
{
    double v = value(t, x, y, z);
    switch (t) {
    case BW_U8: ((uint8_t *)buf)[i] = (uint8_t)v; break;
    case BW_U16: ((uint16_t *)buf)[i] = (uint16_t)v; break;
    case BW_I16: ((int16_t *)buf)[i] = (int16_t)v; break;
    case BW_F32: ((float *)buf)[i] = (float)v; break;
    case BW_RGB8: case BW_RGBA8: {
        int n = t == BW_RGB8 ? 3 : 4;
        for (int c = 0; c < n; c++)
            ((uint8_t *)buf)[(size_t)n * i + (size_t)c] = chan(x, y, z, c);
        break;
    }
    }
}

/* ---- writing TIFFs with libtiff ---- */

struct spec {
    uint32_t w, h;
    enum bw_type type;
    uint16_t comp;          /* COMPRESSION_* */
    uint32_t tile;          /* tile edge (a multiple of 16); 0: strips */
    uint32_t rps;           /* rows per strip; 0: libtiff's default */
    const char *desc;       /* ImageDescription of the first page, or NULL */
    float xres, yres;       /* 0: no resolution tags */
    uint16_t resunit;
};

static void set_fields(TIFF *tif, const struct spec *s, int first)
{
    int colour = s->type == BW_RGB8 || s->type == BW_RGBA8;
    uint16_t spp = (uint16_t)(colour ? bw_type_size(s->type) : 1);
    uint16_t bits = (uint16_t)(8 * bw_type_size(s->type) / spp);
    uint16_t fmt = s->type == BW_F32 ? SAMPLEFORMAT_IEEEFP
                   : s->type == BW_I16 ? SAMPLEFORMAT_INT : SAMPLEFORMAT_UINT;
    assert_true(TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, s->w));
    assert_true(TIFFSetField(tif, TIFFTAG_IMAGELENGTH, s->h));
    assert_true(TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, bits));
    assert_true(TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, spp));
    assert_true(TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, fmt));
    assert_true(TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, colour ? PHOTOMETRIC_RGB
                                                              : PHOTOMETRIC_MINISBLACK));
    if (spp == 4) {
        uint16_t extra = EXTRASAMPLE_ASSOCALPHA;
        assert_true(TIFFSetField(tif, TIFFTAG_EXTRASAMPLES, 1, &extra));
    }
    assert_true(TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG));
    assert_true(TIFFSetField(tif, TIFFTAG_COMPRESSION, s->comp));
    if (s->comp != COMPRESSION_NONE)
        assert_true(TIFFSetField(tif, TIFFTAG_PREDICTOR, s->type == BW_F32 ?
                                 PREDICTOR_FLOATINGPOINT : PREDICTOR_HORIZONTAL));
    if (s->tile) {
        assert_true(TIFFSetField(tif, TIFFTAG_TILEWIDTH, s->tile));
        assert_true(TIFFSetField(tif, TIFFTAG_TILELENGTH, s->tile));
    } else {
        assert_true(TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP,
                                 s->rps ? s->rps : TIFFDefaultStripSize(tif, 0)));
    }
    if (first && s->desc)
        assert_true(TIFFSetField(tif, TIFFTAG_IMAGEDESCRIPTION, s->desc));
    if (s->xres > 0) {
        assert_true(TIFFSetField(tif, TIFFTAG_XRESOLUTION, s->xres));
        assert_true(TIFFSetField(tif, TIFFTAG_YRESOLUTION, s->yres));
        assert_true(TIFFSetField(tif, TIFFTAG_RESOLUTIONUNIT, s->resunit));
    }
}

static void write_slice(TIFF *tif, const struct spec *s, int64_t z)
{
    size_t ts = bw_type_size(s->type);
    if (s->tile) {
        unsigned char *t = malloc((size_t)s->tile * s->tile * ts);
        assert_non_null(t);
        for (uint32_t y0 = 0; y0 < s->h; y0 += s->tile)
            for (uint32_t x0 = 0; x0 < s->w; x0 += s->tile) {
                memset(t, 0, (size_t)s->tile * s->tile * ts);
                for (uint32_t y = y0; y < s->h && y < y0 + s->tile; y++)
                    for (uint32_t x = x0; x < s->w && x < x0 + s->tile; x++)
                        put(s->type, t, (size_t)(y - y0) * s->tile + (x - x0), x, y, z);
                assert_true(TIFFWriteTile(tif, t, x0, y0, 0, 0) > 0);
            }
        free(t);
        return;
    }
    unsigned char *row = malloc((size_t)s->w * ts);
    assert_non_null(row);
    for (uint32_t y = 0; y < s->h; y++) {
        for (uint32_t x = 0; x < s->w; x++)
            put(s->type, row, x, x, y, z);
        assert_int_equal(TIFFWriteScanline(tif, row, y, 0), 1);
    }
    free(row);
}

/* A reduced-resolution 5x3 page (a thumbnail): the reader must skip it. */
static void write_thumbnail(TIFF *tif)
{
    struct spec t = {5, 3, BW_U8, COMPRESSION_NONE, 0, 3, NULL, 0, 0, 0};
    set_fields(tif, &t, 0);
    assert_true(TIFFSetField(tif, TIFFTAG_SUBFILETYPE, FILETYPE_REDUCEDIMAGE));
    write_slice(tif, &t, 0);
    assert_true(TIFFWriteDirectory(tif));
}

/* Slices z0 .. z0+n-1 of s as the pages of path; with thumb, a thumbnail
 * page after the first. */
static void write_tiff(const char *path, const struct spec *s, int64_t z0,
                       int64_t n, int thumb)
{
    TIFF *tif = TIFFOpen(path, "w");
    assert_non_null(tif);
    for (int64_t k = 0; k < n; k++) {
        set_fields(tif, s, k == 0);
        write_slice(tif, s, z0 + k);
        assert_true(TIFFWriteDirectory(tif));
        if (thumb && k == 0)
            write_thumbnail(tif);
    }
    TIFFClose(tif);
}

static const char *spath(const char *name)
{
    static char p[4][512];
    static int i;
    i = (i + 1) % 4;
    snprintf(p[i], sizeof p[i], "%s/%s", scratch, name);
    return p[i];
}

/* A fresh, empty folder scratch/name. */
static const char *new_folder(const char *name)
{
    const char *p = spath(name);
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", p);
    assert_int_equal(system(cmd), 0);
    assert_int_equal(mkdir(p, 0755), 0);
    return p;
}

/* Slices 0..n-1 of s as folder/z1.tif .. z<n>.tif, written in a scrambled
 * order so that neither creation order nor a plain string sort is right. */
static void write_folder(const char *folder, const struct spec *s, int64_t n)
{
    for (int64_t i = 0; i < n; i++) {
        int64_t k = (i * 5 + 3) % n; /* 5 is coprime with the n used here */
        char p[600];
        snprintf(p, sizeof p, "%s/z%lld.tif", folder, (long long)(k + 1));
        write_tiff(p, s, k, 1, 0);
    }
}

/* ---- reading ---- */

enum { OK = 0, AT_OPEN = 1, AT_READ = 2 };

/* Opens o and reads every slice in batches of `batch`; *out is malloc'd
 * (stored type).  OK, AT_OPEN or AT_READ. */
static int read_all(const struct vol_opts *o, int64_t batch, void **out,
                    struct vol_info *info)
{
    struct vol *v;
    unsigned char *buf;
    size_t slice;

    *out = NULL;
    bw_errclear();
    if ((v = vol_open(o)) == NULL)
        return AT_OPEN;
    *info = *vol_info(v);
    slice = (size_t)(info->dims[0] * info->dims[1]) * bw_type_size(info->stored_type);
    buf = malloc(slice * (size_t)info->dims[2]);
    assert_non_null(buf);
    for (int64_t z = 0; z < info->dims[2];) {
        int64_t n = batch < info->dims[2] - z ? batch : info->dims[2] - z;
        if (vol_read_slices(v, n, buf + (size_t)z * slice) < 0) {
            vol_close(v);
            free(buf);
            return AT_READ;
        }
        z += n;
    }
    vol_close(v);
    *out = buf;
    return OK;
}

/* The stored value of input value x mapped over [lo, hi] (volume.h). */
static uint16_t mapped(double x, double lo, double hi)
{
    double t = (x - lo) / (hi - lo) * 65535.0;
    return (uint16_t)round(fmin(fmax(t, 0.0), 65535.0));
}

/* Every voxel of got (nz slices of s, stored type) against the values
 * written; i16/f32 over [lo, hi], or over the values' own min/max when
 * lo == hi. */
static void check_voxels(const void *got, const struct spec *s, int64_t nz,
                         double lo, double hi)
{
    if ((s->type == BW_I16 || s->type == BW_F32) && lo == hi) {
        lo = INFINITY;
        hi = -INFINITY;
        for (int64_t z = 0; z < nz; z++)
            for (uint32_t y = 0; y < s->h; y++)
                for (uint32_t x = 0; x < s->w; x++) {
                    lo = fmin(lo, value(s->type, x, y, z));
                    hi = fmax(hi, value(s->type, x, y, z));
                }
    }
    for (int64_t z = 0; z < nz; z++)
        for (uint32_t y = 0; y < s->h; y++)
            for (uint32_t x = 0; x < s->w; x++) {
                size_t i = ((size_t)z * s->h + y) * s->w + x;
                double v = value(s->type, x, y, z);
                unsigned want, have;
                if (s->type == BW_RGB8 || s->type == BW_RGBA8) {
                    const uint8_t *g = (const uint8_t *)got + 4 * i;
                    for (int c = 0; c < 4; c++) {
                        want = c == 3 && s->type == BW_RGB8 ? 255u : chan(x, y, z, c);
                        if (g[c] != want)
                            fail_msg("voxel (%u, %u, %lld) channel %c: %u, expected %u",
                                     x, y, (long long)z, "rgba"[c], g[c], want);
                    }
                    continue;
                }
                if (s->type == BW_U8) {
                    want = (unsigned)v;
                    have = ((const uint8_t *)got)[i];
                } else {
                    want = s->type == BW_U16 ? (unsigned)v : mapped(v, lo, hi);
                    have = ((const uint16_t *)got)[i];
                }
                if (want != have)
                    fail_msg("voxel (%u, %u, %lld): %u, wrote %g (expected %u)",
                             x, y, (long long)z, have, v, want);
            }
}

static void check_dims(const struct vol_info *info, int64_t x, int64_t y, int64_t z)
{
    assert_int_equal(info->dims[0], x);
    assert_int_equal(info->dims[1], y);
    assert_int_equal(info->dims[2], z);
}

static void check_spacing(const struct vol_info *info, double x, double y, double z)
{
    if (fabs(info->spacing[0] - x) > 1e-6 * x || fabs(info->spacing[1] - y) > 1e-6 * y ||
        fabs(info->spacing[2] - z) > 1e-6 * z)
        fail_msg("spacing %g,%g,%g, expected %g,%g,%g", info->spacing[0],
                 info->spacing[1], info->spacing[2], x, y, z);
}

/* Reads o in batches of 1, 5 and all, checking every voxel each time. */
static void read_and_check(const struct vol_opts *o, const struct spec *s, int64_t nz,
                           const char *format)
{
    static const int64_t batches[] = {1, 5, 1000};
    for (size_t b = 0; b < 3; b++) {
        struct vol_info info;
        void *got;
        int rc = read_all(o, batches[b], &got, &info);
        if (rc != OK)
            fail_msg("%s: failed %s: %s", o->path, rc == AT_OPEN ? "at open" : "reading",
                     bw_errmsg());
        check_dims(&info, s->w, s->h, nz);
        assert_string_equal(info.format, format);
        assert_int_equal(info.input_type, s->type);
        assert_int_equal(info.stored_type, s->type == BW_U8 ? BW_U8
                                           : s->type == BW_RGB8 || s->type == BW_RGBA8 ? BW_RGBA8
                                           : BW_U16);
        if (info.stored_type == BW_RGBA8)
            assert_true(info.map_lo == 0.0 && info.map_hi == 255.0);
        check_voxels(got, s, nz, o->have_range ? o->range[0] : 0,
                     o->have_range ? o->range[1] : 0);
        free(got);
    }
}

/* ---- tests ---- */

static void test_natural_order(void **state)
{
    static const struct { const char *a, *b; int sign; } t[] = {
        {"z2.tif", "z10.tif", -1}, {"z10.tif", "z9.tif", 1}, {"z1.tif", "z1.tif", 0},
        {"z01.tif", "z1.tif", -1}, {"z001.tif", "z2.tif", -1},
        {"a2b10.tif", "a2b9.tif", 1}, {"a10b1.tif", "a9b20.tif", 1},
        {"slice.tif", "slice1.tif", -1}, {"img_0099.tif", "img_0100.tif", -1},
        {"b1.tif", "a2.tif", 1}, {"z18446744073709551616.tif", "z9.tif", 1},
    };
    (void)state;
    for (size_t i = 0; i < sizeof t / sizeof t[0]; i++) {
        int c = vol__tiff_natural_cmp(t[i].a, t[i].b);
        int r = vol__tiff_natural_cmp(t[i].b, t[i].a);
        if ((c > 0) - (c < 0) != t[i].sign || (r > 0) - (r < 0) != -t[i].sign)
            fail_msg("natural_cmp('%s', '%s') = %d / %d, expected sign %d", t[i].a,
                     t[i].b, c, r, t[i].sign);
    }
}

/* A folder z1..z12 of 8-bit uncompressed strips (3 rows each, the last
 * one short), with files that are not slices beside them. */
static void test_folder_u8_strips(void **state)
{
    struct spec s = {13, 10, BW_U8, COMPRESSION_NONE, 0, 3, NULL, 0, 0, 0};
    const char *f = new_folder("u8");
    char p[600];
    (void)state;
    write_folder(f, &s, 12);
    snprintf(p, sizeof p, "%s/notes.txt", f);
    fclose(fopen(p, "w"));
    snprintf(p, sizeof p, "%s/.z0.tif", f); /* hidden (e.g. macOS ._ files) */
    fclose(fopen(p, "w"));
    snprintf(p, sizeof p, "%s/sub.tif", f); /* a folder, not a file */
    assert_int_equal(mkdir(p, 0755), 0);
    struct vol_opts o = {.path = f};
    read_and_check(&o, &s, 12, "tiff");

    /* Spacing: none in the files, then --spacing. */
    struct vol_info info;
    void *got;
    assert_int_equal(read_all(&o, 12, &got, &info), OK);
    check_spacing(&info, 1, 1, 1);
    assert_string_equal(info.source, f);
    free(got);
    o.have_spacing = 1;
    o.spacing[0] = 0.5, o.spacing[1] = 0.25, o.spacing[2] = 4;
    assert_int_equal(read_all(&o, 12, &got, &info), OK);
    check_spacing(&info, 0.5, 0.25, 4);
    free(got);
}

/* 16-bit tiles (edges not multiples of the tile), LZW, one multi-page file
 * with a thumbnail page; the same slices as a folder read the same. */
static void test_u16_tiled_lzw(void **state)
{
    struct spec s = {37, 21, BW_U16, COMPRESSION_LZW, 16, 0, NULL, 0, 0, 0};
    const char *p = spath("u16_lzw.tif");
    (void)state;
    write_tiff(p, &s, 0, 7, 1);
    struct vol_opts o = {.path = p};
    read_and_check(&o, &s, 7, "tiff");

    const char *f = new_folder("u16_lzw");
    write_folder(f, &s, 7);
    o.path = f;
    read_and_check(&o, &s, 7, "tiff");
}

/* Deflate: strips and tiles, 8 and 16 bit, file and folder; a name without
 * .tif found by its magic. */
static void test_deflate(void **state)
{
    struct spec s16 = {40, 33, BW_U16, COMPRESSION_ADOBE_DEFLATE, 0, 8, NULL, 0, 0, 0};
    struct spec s8 = {50, 17, BW_U8, COMPRESSION_ADOBE_DEFLATE, 32, 0, NULL, 0, 0, 0};
    const char *p = spath("deflate16.tif"), *q = spath("deflate8.stack");
    (void)state;
    write_tiff(p, &s16, 0, 6, 0);
    struct vol_opts o = {.path = p};
    read_and_check(&o, &s16, 6, "tiff");
    write_tiff(q, &s8, 0, 9, 0);
    o.path = q;
    read_and_check(&o, &s8, 9, "tiff");
    const char *f = new_folder("deflate8");
    write_folder(f, &s8, 9);
    o.path = f;
    read_and_check(&o, &s8, 9, "tiff");
}

/* 16-bit signed and 32-bit float are mapped to u16 like raw i16/f32 input:
 * over the data's min/max, or over --range. */
static void test_i16_f32(void **state)
{
    struct spec si = {23, 19, BW_I16, COMPRESSION_LZW, 0, 5, NULL, 0, 0, 0};
    struct spec sf = {23, 19, BW_F32, COMPRESSION_ADOBE_DEFLATE, 16, 0, NULL, 0, 0, 0};
    const char *p = spath("i16.tif"), *q = spath("f32.tif");
    struct vol_info info;
    void *got;
    (void)state;
    write_tiff(p, &si, 0, 5, 0);
    struct vol_opts o = {.path = p};
    read_and_check(&o, &si, 5, "tiff");
    assert_int_equal(read_all(&o, 5, &got, &info), OK);
    /* min at (0,0,0); max at (22,18,4): -1000 + 22*37 + 18*11 + 4*101. */
    assert_true(info.map_lo == -1000.0 && info.map_hi == 416.0);
    free(got);
    o.have_range = 1;
    o.range[0] = 0;
    o.range[1] = 1000;
    read_and_check(&o, &si, 5, "tiff");

    write_tiff(q, &sf, 0, 4, 0);
    struct vol_opts of = {.path = q};
    read_and_check(&of, &sf, 4, "tiff");
    of.have_range = 1;
    of.range[0] = -5;
    of.range[1] = 5;
    read_and_check(&of, &sf, 4, "tiff");
}

/* 8-bit RGB and RGBA, voxel for voxel into rgba8: RGB strips in a folder
 * and a multi-page file, RGBA tiled with LZW (edges not multiples of the
 * tile) and Deflate strips, with a thumbnail page skipped. */
static void test_rgb(void **state)
{
    struct spec rgb = {29, 11, BW_RGB8, COMPRESSION_NONE, 0, 4, NULL, 0, 0, 0};
    struct spec rgbz = {17, 23, BW_RGB8, COMPRESSION_ADOBE_DEFLATE, 16, 0, NULL, 0, 0, 0};
    struct spec rgba = {37, 21, BW_RGBA8, COMPRESSION_LZW, 16, 0, NULL, 0, 0, 0};
    struct spec rgbaz = {19, 14, BW_RGBA8, COMPRESSION_ADOBE_DEFLATE, 0, 5, NULL, 0, 0, 0};
    (void)state;
    const char *f = new_folder("rgb");
    write_folder(f, &rgb, 12);
    struct vol_opts o = {.path = f};
    read_and_check(&o, &rgb, 12, "tiff");
    o.path = spath("rgb.tif");
    write_tiff(o.path, &rgb, 0, 6, 1);
    read_and_check(&o, &rgb, 6, "tiff");
    o.path = spath("rgb_tiled.tif");
    write_tiff(o.path, &rgbz, 0, 5, 0);
    read_and_check(&o, &rgbz, 5, "tiff");
    o.path = spath("rgba_lzw.tif");
    write_tiff(o.path, &rgba, 0, 7, 1);
    read_and_check(&o, &rgba, 7, "tiff");
    f = new_folder("rgba");
    write_folder(f, &rgbaz, 7);
    o.path = f;
    read_and_check(&o, &rgbaz, 7, "tiff");
}

static void spacing_of(const char *path, const struct spec *s, int64_t nz,
                       double x, double y, double z)
{
    struct vol_info info;
    void *got;
    write_tiff(path, s, 0, nz, 0);
    struct vol_opts o = {.path = path};
    if (read_all(&o, nz, &got, &info) != OK)
        fail_msg("%s: %s", path, bw_errmsg());
    check_spacing(&info, x, y, z);
    check_voxels(got, s, nz, 0, 0);
    free(got);
}

static void test_spacing(void **state)
{
    (void)state;
    /* ImageJ: 2 pixels per micron (ResolutionUnit none), z 2.5 micron. */
    struct spec ij = {9, 8, BW_U16, COMPRESSION_NONE, 0, 0,
                      "ImageJ=1.54f\nimages=3\nslices=3\nunit=micron\nspacing=2.5\n"
                      "loop=false\n", 2.0f, 4.0f, RESUNIT_NONE};
    spacing_of(spath("ij.tif"), &ij, 3, 0.5, 0.25, 2.5);
    /* ImageJ without spacing=: z is 1 (ImageJ omits it when it is 1). */
    ij.desc = "ImageJ=1.54f\nimages=3\nslices=3\nunit=micron\nloop=false\n";
    spacing_of(spath("ij1.tif"), &ij, 3, 0.5, 0.25, 1.0);
    /* ImageJ unit=um with ResolutionUnit cm: x, y brought into microns. */
    ij.desc = "ImageJ=1.51d\nimages=3\nslices=3\nunit=um\nspacing=5.0\n";
    ij.xres = ij.yres = 20000.0f; /* pixels per cm: 0.5 um */
    ij.resunit = RESUNIT_CENTIMETER;
    spacing_of(spath("ijcm.tif"), &ij, 3, 0.5, 0.5, 5.0);
    /* ImageJ unit=inch with ResolutionUnit inch (as ImageJ writes it). */
    ij.desc = "ImageJ=1.54f\nimages=3\nunit=inch\nspacing=0.125\n";
    ij.xres = ij.yres = 4.0f;
    ij.resunit = RESUNIT_INCH;
    spacing_of(spath("ijin.tif"), &ij, 3, 0.25, 0.25, 0.125);
    /* Resolution tags alone: z as x. */
    struct spec res = {9, 8, BW_U8, COMPRESSION_LZW, 0, 0, "scanned", 4.0f, 2.0f,
                       RESUNIT_INCH};
    spacing_of(spath("res.tif"), &res, 2, 0.25, 0.5, 0.25);
    /* A folder takes its spacing from the first slice. */
    const char *f = new_folder("res");
    ij.desc = "ImageJ=1.54f\nunit=micron\n";
    ij.xres = 2.0f, ij.yres = 2.0f, ij.resunit = RESUNIT_NONE;
    write_folder(f, &ij, 3);
    struct vol_opts o = {.path = f};
    struct vol_info info;
    void *got;
    assert_int_equal(read_all(&o, 3, &got, &info), OK);
    check_spacing(&info, 0.5, 0.5, 1.0);
    free(got);
}

/* ---- bad input ---- */

static int saved_stderr = -1;

static void quiet_begin(void)
{
    int fd = open(spath("stderr.txt"), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    assert_true(fd >= 0);
    fflush(stderr);
    saved_stderr = dup(2);
    assert_true(saved_stderr >= 0);
    assert_true(dup2(fd, 2) == 2);
    close(fd);
}

/* Restores stderr; the bytes written to it meanwhile. */
static long quiet_end(void)
{
    struct stat st;
    fflush(stderr);
    assert_true(dup2(saved_stderr, 2) == 2);
    close(saved_stderr);
    assert_int_equal(stat(spath("stderr.txt"), &st), 0);
    return (long)st.st_size;
}

/* Pages of w x h u8, one strip each, written byte by byte: header, every
 * directory, then the pixels; the file is cut to `keep` bytes (0: whole).
 * Returns the offset of page k's pixels in *data_at. */
static void write_plain_tiff(const char *path, uint32_t w, uint32_t h, int n,
                             long keep, long *data_at)
{
    enum { NTAGS = 9, IFD = 2 + NTAGS * 12 + 4 };
    FILE *f = fopen(path, "wb");
    unsigned char b[8 + 8 * IFD];
    size_t len = 0;
    long data = 8 + (long)n * IFD;
    assert_non_null(f);
    assert_true(n <= 8);
#define P16(v) (b[len] = (unsigned char)(v), b[len + 1] = (unsigned char)((v) >> 8), len += 2)
#define P32(v) (P16((v) & 0xffff), P16(((uint32_t)(v)) >> 16))
#define TAG(t, type, v) (P16(t), P16(type), P32(1), (type) == 3 ? (P16(v), P16(0)) : P32(v))
    P16('I' | 'I' << 8);
    P16(42);
    P32(8);
    for (int k = 0; k < n; k++) {
        P16(NTAGS);
        TAG(256, 4, w);
        TAG(257, 4, h);
        TAG(258, 3, 8);
        TAG(259, 3, 1);
        TAG(262, 3, 1);
        TAG(273, 4, (uint32_t)(data + (long)k * w * h));
        TAG(277, 3, 1);
        TAG(278, 4, h);
        TAG(279, 4, w * h);
        P32(k + 1 < n ? (uint32_t)(8 + (k + 1) * IFD) : 0);
    }
#undef TAG
#undef P32
#undef P16
    assert_int_equal(len, (size_t)data);
    assert_int_equal(fwrite(b, 1, len, f), len);
    for (int k = 0; k < n; k++)
        for (uint32_t y = 0; y < h; y++)
            for (uint32_t x = 0; x < w; x++)
                fputc((int)value(BW_U8, x, y, k), f);
    assert_int_equal(fclose(f), 0);
    if (keep)
        assert_int_equal(truncate(path, keep), 0);
    *data_at = data;
}

/* Divides the single StripByteCounts value of a libtiff-written classic
 * little-endian file's first page by `by` (a strip that ends too soon). */
static void shorten_strip(const char *path, unsigned by)
{
    FILE *f = fopen(path, "r+b");
    unsigned char h[8], e[12];
    uint32_t ifd;
    uint16_t n;
    assert_non_null(f);
    assert_int_equal(fread(h, 1, 8, f), 8);
    assert_true(h[0] == 'I' && h[2] == 42);
    ifd = (uint32_t)h[4] | (uint32_t)h[5] << 8 | (uint32_t)h[6] << 16 | (uint32_t)h[7] << 24;
    assert_int_equal(fseek(f, (long)ifd, SEEK_SET), 0);
    assert_int_equal(fread(h, 1, 2, f), 2);
    n = (uint16_t)(h[0] | h[1] << 8);
    for (uint16_t i = 0; i < n; i++) {
        assert_int_equal(fread(e, 1, 12, f), 12);
        if ((e[0] | e[1] << 8) == 279) {
            uint32_t count = (uint32_t)e[4] | (uint32_t)e[5] << 8;
            uint32_t v = (uint32_t)e[8] | (uint32_t)e[9] << 8 | (uint32_t)e[10] << 16 |
                         (uint32_t)e[11] << 24;
            assert_int_equal(count, 1);
            assert_int_equal(e[2] | e[3] << 8, 4); /* LONG */
            v /= by;
            for (int k = 0; k < 4; k++)
                e[8 + k] = (unsigned char)(v >> (8 * k));
            assert_int_equal(fseek(f, -12, SEEK_CUR), 0);
            assert_int_equal(fwrite(e, 1, 12, f), 12);
            assert_int_equal(fclose(f), 0);
            return;
        }
    }
    fail_msg("%s: no StripByteCounts", path);
}

/* A grey or colour page with other tags than set_fields writes. */
static void write_odd(const char *path, uint16_t photo, uint16_t spp, uint16_t bits,
                      uint16_t fmt)
{
    TIFF *tif = TIFFOpen(path, "w");
    unsigned char row[4 * 8 * 4] = {0};
    uint16_t map[256];
    assert_non_null(tif);
    TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, 8);
    TIFFSetField(tif, TIFFTAG_IMAGELENGTH, 4);
    TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, bits);
    TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, spp);
    TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, fmt);
    TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, photo);
    TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 4);
    if (spp == 4) {
        uint16_t extra = EXTRASAMPLE_UNASSALPHA;
        TIFFSetField(tif, TIFFTAG_EXTRASAMPLES, 1, &extra);
    }
    if (photo == PHOTOMETRIC_PALETTE) {
        for (int i = 0; i < 256; i++)
            map[i] = (uint16_t)(i * 257);
        TIFFSetField(tif, TIFFTAG_COLORMAP, map, map, map);
    }
    for (uint32_t y = 0; y < 4; y++)
        assert_int_equal(TIFFWriteScanline(tif, row, y, 0), 1);
    assert_true(TIFFWriteDirectory(tif));
    TIFFClose(tif);
}

enum bad {
    B_MIXED_WIDTH, B_MIXED_LENGTH, B_MIXED_TYPE, B_TRUNCATED_PAGE,
    B_TRUNCATED_FOLDER, B_SHORT_DEFLATE, B_GARBAGE, B_GARBAGE_IN_FOLDER,
    B_MISSING, B_EMPTY_FOLDER, B_NO_TIFF, B_RGB16, B_RGB_PLANAR, B_RGB2,
    B_MIXED_RGB_RGBA, B_MIXED_RGB_GREY, B_MIXED_RGB_WIDTH, B_YCBCR, B_PALETTE,
    B_MINISWHITE, B_U32, B_I8, B_TWO_PAGES_IN_FOLDER, B_HYPERSTACK,
    B_IMAGES, B_BAD_SPACING, B_ONLY_THUMB,
};

static const struct {
    enum bad kind;
    const char *name;     /* the file or folder under scratch */
    int when;
    const char *expect[3];
} bad[] = {
    {B_MIXED_WIDTH, "mw", AT_OPEN, {"mw/z3.tif: field 'ImageWidth': 12, but the first "
                                    "slice (", "mw/z1.tif) is 13 wide", NULL}},
    {B_MIXED_LENGTH, "ml.tif", AT_OPEN, {"ml.tif: page 2: field 'ImageLength': 9, but "
                                         "the first slice (page 0) is 10 high", NULL}},
    {B_MIXED_TYPE, "mt", AT_OPEN, {"mt/z2.tif: fields 'BitsPerSample'/'SampleFormat': "
                                   "16-bit unsigned, but the first slice (",
                                   "mt/z1.tif) is 8-bit unsigned", NULL}},
    {B_TRUNCATED_PAGE, "cut.tif", AT_READ, {"cut.tif: page 2: strip 0 of 1: truncated "
                                            "or corrupt: ", "Read error", NULL}},
    {B_TRUNCATED_FOLDER, "cutf", AT_READ, {"cutf/z2.tif: strip 0 of 1: truncated",
                                           NULL}},
    {B_SHORT_DEFLATE, "short.tif", AT_READ, {"short.tif: page 0: strip 0 of 1: "
                                             "truncated or corrupt: ", "ZIPDecode",
                                             NULL}},
    {B_GARBAGE, "garbage.tif", AT_OPEN, {"garbage.tif: not a readable TIFF file: "
                                         "Not a TIFF", NULL}},
    {B_GARBAGE_IN_FOLDER, "gf", AT_OPEN, {"gf/z2.tif: not a readable TIFF file: "
                                          "Not a TIFF", NULL}},
    {B_MISSING, "missing.tif", AT_OPEN, {"missing.tif: cannot open: No such file",
                                         NULL}},
    {B_EMPTY_FOLDER, "empty", AT_OPEN, {"empty: empty folder", NULL}},
    {B_NO_TIFF, "notiff", AT_OPEN, {"notiff: folder has no .tif/.tiff files (2 other "
                                    "entries, e.g. '", NULL}},
    {B_RGB16, "rgb16.tif", AT_OPEN, {"rgb16.tif: page 0: fields 'BitsPerSample' 16 and "
                                     "'SampleFormat' 1: unsupported for RGB (8-bit "
                                     "unsigned only)", NULL}},
    {B_RGB_PLANAR, "planar", AT_OPEN, {"planar/z1.tif: field 'PlanarConfiguration': 2 "
                                       "(separate planes) is not supported", NULL}},
    {B_RGB2, "rgb2.tif", AT_OPEN, {"rgb2.tif: page 0: field 'SamplesPerPixel': "
                                   "unsupported value 2 for RGB", NULL}},
    {B_MIXED_RGB_RGBA, "mrgb", AT_OPEN, {"mrgb/z2.tif: fields 'BitsPerSample'/'SampleFormat': "
                                         "8-bit RGBA, but the first slice (",
                                         "mrgb/z1.tif) is 8-bit RGB", NULL}},
    {B_MIXED_RGB_GREY, "mrgbg.tif", AT_OPEN, {"mrgbg.tif: page 3: fields 'BitsPerSample'/"
                                              "'SampleFormat': 8-bit unsigned, but the "
                                              "first slice (page 0) is 8-bit RGBA", NULL}},
    {B_MIXED_RGB_WIDTH, "mrgbw", AT_OPEN, {"mrgbw/z3.tif: field 'ImageWidth': 12, but the "
                                           "first slice (", "mrgbw/z1.tif) is 13 wide", NULL}},
    {B_YCBCR, "ycbcr.tif", AT_OPEN, {"ycbcr.tif: page 0: field 'PhotometricInterpretation': "
                                     "YCbCr (6) is not supported", NULL}},
    {B_PALETTE, "pal.tif", AT_OPEN, {"pal.tif: page 0: field "
                                     "'PhotometricInterpretation': palette", NULL}},
    {B_MINISWHITE, "white.tif", AT_OPEN, {"white.tif: page 0: field "
                                          "'PhotometricInterpretation': unsupported "
                                          "value 0 (min-is-white", NULL}},
    {B_U32, "u32.tif", AT_OPEN, {"u32.tif: page 0: fields 'BitsPerSample' 32 and "
                                 "'SampleFormat' 1: unsupported", NULL}},
    {B_I8, "i8.tif", AT_OPEN, {"i8.tif: page 0: fields 'BitsPerSample' 8 and "
                               "'SampleFormat' 2: unsupported", NULL}},
    {B_TWO_PAGES_IN_FOLDER, "two", AT_OPEN, {"two/z2.tif: page 1: a second page; in "
                                             "a folder every file is one slice", NULL}},
    {B_HYPERSTACK, "hyper.tif", AT_OPEN, {"hyper.tif: page 0: field "
                                          "'ImageDescription': ImageJ channels=2: "
                                          "hyperstacks are not supported", NULL}},
    {B_IMAGES, "big.tif", AT_OPEN, {"big.tif: page 0: field 'ImageDescription': "
                                    "ImageJ images=50 but the file has 3 pages", NULL}},
    {B_BAD_SPACING, "badsp.tif", AT_OPEN, {"badsp.tif: page 0: field "
                                           "'ImageDescription': ImageJ spacing=-2: bad "
                                           "value", NULL}},
    {B_ONLY_THUMB, "thumb", AT_OPEN, {"thumb/z1.tif: no full-resolution page", NULL}},
};

/* Builds bad case i; returns its path. */
static const char *make_bad(size_t i)
{
    struct spec s = {13, 10, BW_U8, COMPRESSION_NONE, 0, 0, NULL, 0, 0, 0};
    const char *p = spath(bad[i].name);
    char q[600], r[128]; /* r: a name under scratch, for scratch_write */
    long at;

    switch (bad[i].kind) {
    case B_MIXED_WIDTH:
        write_folder(new_folder(bad[i].name), &s, 4);
        snprintf(q, sizeof q, "%s/z3.tif", p);
        s.w = 12;
        write_tiff(q, &s, 2, 1, 0);
        break;
    case B_MIXED_LENGTH: {
        TIFF *tif = TIFFOpen(p, "w");
        assert_non_null(tif);
        for (int k = 0; k < 4; k++) {
            s.h = k == 2 ? 9 : 10;
            set_fields(tif, &s, k == 0);
            write_slice(tif, &s, k);
            assert_true(TIFFWriteDirectory(tif));
        }
        TIFFClose(tif);
        break;
    }
    case B_MIXED_TYPE:
        write_folder(new_folder(bad[i].name), &s, 3);
        snprintf(q, sizeof q, "%s/z2.tif", p);
        s.type = BW_U16;
        write_tiff(q, &s, 1, 1, 0);
        break;
    case B_TRUNCATED_PAGE:
        /* Pages 0 and 1 whole, page 2 cut to nothing: a 10x13 page is 130 bytes. */
        write_plain_tiff(p, 10, 13, 3, 0, &at);
        assert_int_equal(truncate(p, at + 2 * 130), 0);
        break;
    case B_TRUNCATED_FOLDER:
        new_folder(bad[i].name);
        for (int k = 0; k < 3; k++) {
            snprintf(q, sizeof q, "%s/z%d.tif", p, k + 1);
            write_plain_tiff(q, 10, 13, 1, k == 1 ? 8 + 114 + 100 : 0, &at);
        }
        break;
    case B_SHORT_DEFLATE:
        s.comp = COMPRESSION_ADOBE_DEFLATE;
        s.rps = s.h;
        write_tiff(p, &s, 0, 1, 0);
        shorten_strip(p, 3);
        break;
    case B_GARBAGE:
        scratch_write(bad[i].name, "this is not a TIFF file, only its name is\n");
        break;
    case B_GARBAGE_IN_FOLDER:
        write_folder(new_folder(bad[i].name), &s, 3);
        snprintf(r, sizeof r, "%s/z2.tif", bad[i].name);
        scratch_write(r, "II* and then nothing that makes sense");
        break;
    case B_MISSING:
        break;
    case B_EMPTY_FOLDER:
        new_folder(bad[i].name);
        break;
    case B_NO_TIFF:
        new_folder(bad[i].name);
        snprintf(r, sizeof r, "%s/a.png", bad[i].name);
        scratch_write(r, "png");
        snprintf(r, sizeof r, "%s/b.raw", bad[i].name);
        scratch_write(r, "raw");
        break;
    case B_RGB16:
        write_odd(p, PHOTOMETRIC_RGB, 3, 16, SAMPLEFORMAT_UINT);
        break;
    case B_RGB_PLANAR: {
        new_folder(bad[i].name);
        snprintf(q, sizeof q, "%s/z1.tif", p);
        TIFF *tif = TIFFOpen(q, "w");
        unsigned char row[8] = {0};
        assert_non_null(tif);
        TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, 8);
        TIFFSetField(tif, TIFFTAG_IMAGELENGTH, 2);
        TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, 8);
        TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 3);
        TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_RGB);
        TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_SEPARATE);
        TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 2);
        for (uint16_t c = 0; c < 3; c++)
            for (uint32_t y = 0; y < 2; y++)
                assert_int_equal(TIFFWriteScanline(tif, row, y, c), 1);
        assert_true(TIFFWriteDirectory(tif));
        TIFFClose(tif);
        break;
    }
    case B_RGB2:
        write_odd(p, PHOTOMETRIC_RGB, 2, 8, SAMPLEFORMAT_UINT);
        break;
    case B_MIXED_RGB_RGBA:
        s.type = BW_RGB8;
        write_folder(new_folder(bad[i].name), &s, 3);
        snprintf(q, sizeof q, "%s/z2.tif", p);
        s.type = BW_RGBA8;
        write_tiff(q, &s, 1, 1, 0);
        break;
    case B_MIXED_RGB_GREY: {
        TIFF *tif = TIFFOpen(p, "w");
        assert_non_null(tif);
        for (int k = 0; k < 5; k++) {
            s.type = k == 3 ? BW_U8 : BW_RGBA8;
            set_fields(tif, &s, k == 0);
            write_slice(tif, &s, k);
            assert_true(TIFFWriteDirectory(tif));
        }
        TIFFClose(tif);
        break;
    }
    case B_MIXED_RGB_WIDTH:
        s.type = BW_RGB8;
        s.comp = COMPRESSION_LZW;
        write_folder(new_folder(bad[i].name), &s, 4);
        snprintf(q, sizeof q, "%s/z3.tif", p);
        s.w = 12;
        write_tiff(q, &s, 2, 1, 0);
        break;
    case B_YCBCR:
        write_odd(p, PHOTOMETRIC_YCBCR, 3, 8, SAMPLEFORMAT_UINT);
        break;
    case B_PALETTE:
        write_odd(p, PHOTOMETRIC_PALETTE, 1, 8, SAMPLEFORMAT_UINT);
        break;
    case B_MINISWHITE:
        write_odd(p, PHOTOMETRIC_MINISWHITE, 1, 8, SAMPLEFORMAT_UINT);
        break;
    case B_U32:
        write_odd(p, PHOTOMETRIC_MINISBLACK, 1, 32, SAMPLEFORMAT_UINT);
        break;
    case B_I8:
        write_odd(p, PHOTOMETRIC_MINISBLACK, 1, 8, SAMPLEFORMAT_INT);
        break;
    case B_TWO_PAGES_IN_FOLDER:
        write_folder(new_folder(bad[i].name), &s, 3);
        snprintf(q, sizeof q, "%s/z2.tif", p);
        write_tiff(q, &s, 1, 2, 0);
        break;
    case B_HYPERSTACK:
        s.desc = "ImageJ=1.54f\nimages=4\nchannels=2\nslices=2\nhyperstack=true\n";
        write_tiff(p, &s, 0, 4, 0);
        break;
    case B_IMAGES:
        s.desc = "ImageJ=1.54f\nimages=50\nslices=50\n";
        write_tiff(p, &s, 0, 3, 0);
        break;
    case B_BAD_SPACING:
        s.desc = "ImageJ=1.54f\nimages=3\nslices=3\nspacing=-2\n";
        write_tiff(p, &s, 0, 3, 0);
        break;
    case B_ONLY_THUMB: {
        new_folder(bad[i].name);
        snprintf(q, sizeof q, "%s/z1.tif", p);
        TIFF *tif = TIFFOpen(q, "w");
        assert_non_null(tif);
        write_thumbnail(tif);
        TIFFClose(tif);
        break;
    }
    }
    return p;
}

static void test_bad_input(void **state)
{
    (void)state;
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        const char *p = make_bad(i);
        struct vol_opts o = {.path = p};
        struct vol_info info;
        void *got;
        int rc;
        long noise;

        quiet_begin();
        rc = read_all(&o, 1, &got, &info);
        noise = quiet_end();
        const char *msg = bw_errmsg();
        if (rc != bad[i].when)
            fail_msg("%s: expected failure %s, got %s: '%s'", bad[i].name,
                     bad[i].when == AT_OPEN ? "at open" : "reading",
                     rc == OK ? "success" : rc == AT_OPEN ? "at open" : "reading", msg);
        for (int k = 0; k < 3 && bad[i].expect[k]; k++)
            if (strstr(msg, bad[i].expect[k]) == NULL)
                fail_msg("%s: message '%s' lacks '%s'", bad[i].name, msg, bad[i].expect[k]);
        if (strchr(msg, '\n'))
            fail_msg("%s: message '%s' is more than one line", bad[i].name, msg);
        if (noise != 0)
            fail_msg("%s: %ld bytes on stderr (libtiff must stay quiet)", bad[i].name, noise);
    }
}

/* With --dims/--type a folder is raw input (and not a regular file), and so
 * is a raw file whose voxels happen to start with TIFF's magic. */
static void test_raw_options(void **state)
{
    struct spec s = {4, 4, BW_U8, COMPRESSION_NONE, 0, 0, NULL, 0, 0, 0};
    const char *f = new_folder("rawopts");
    const unsigned char raw[16] = {'I', 'I', 42, 0, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0, 255, 128};
    struct vol_info info;
    void *got;
    FILE *fp;
    (void)state;
    write_folder(f, &s, 4);
    struct vol_opts o = {.path = f, .dims = {4, 4, 4}, .type = BW_U8};
    assert_int_equal(read_all(&o, 4, &got, &info), AT_OPEN);
    assert_non_null(strstr(bw_errmsg(), "not a regular file"));

    o.path = spath("magic.raw");
    o.dims[0] = 4, o.dims[1] = 2, o.dims[2] = 2;
    assert_non_null(fp = fopen(o.path, "wb"));
    assert_int_equal(fwrite(raw, 1, sizeof raw, fp), sizeof raw);
    assert_int_equal(fclose(fp), 0);
    if (read_all(&o, 2, &got, &info) != OK)
        fail_msg("%s", bw_errmsg());
    assert_string_equal(info.format, "raw");
    assert_memory_equal(got, raw, sizeof raw);
    free(got);
    /* Without raw options the magic decides (and this is no real TIFF). */
    struct vol_opts none = {.path = o.path};
    quiet_begin();
    assert_int_equal(read_all(&none, 2, &got, &info), AT_OPEN);
    assert_int_equal(quiet_end(), 0);
    assert_non_null(strstr(bw_errmsg(), "magic.raw: not a readable TIFF file"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_natural_order),
        cmocka_unit_test(test_folder_u8_strips),
        cmocka_unit_test(test_u16_tiled_lzw),
        cmocka_unit_test(test_deflate),
        cmocka_unit_test(test_i16_f32),
        cmocka_unit_test(test_rgb),
        cmocka_unit_test(test_spacing),
        cmocka_unit_test(test_bad_input),
        cmocka_unit_test(test_raw_options),
    };
    return cmocka_run_group_tests(tests, scratch_setup, scratch_teardown);
}
