/*
 * tiff.c - TIFF input through libtiff: one multi-page file (page k is slice
 * z = k) or a folder of single-page files (*.tif, *.tiff, sorted naturally,
 * so z2.tif comes before z10.tif; file k is slice z = k).
 *
 * Grey: 8- and 16-bit unsigned, 16-bit signed and 32-bit float, one
 * sample per pixel, min-is-black.  Colour: 8-bit RGB (3 samples, rgb8) and
 * RGBA (4 samples, the fourth an ExtraSample, associated or not, taken as
 * alpha as it stands: rgba8), interleaved (PlanarConfiguration 1).  Strips
 * or tiles, any compression this libtiff decodes.  Pages flagged as reduced-resolution (SubfileType bit 0:
 * thumbnails, pyramid levels) are skipped.  Rows are kept in file order (row
 * 0, the top row of a top-left image, is y = 0).
 *
 * vol__tiff_open reads every page's tags once (no pixels) and refuses a
 * stack whose pages disagree in size or sample type, so the store is never
 * begun on input that cannot be read through; data errors (a truncated or
 * corrupt strip) surface when the page is decoded.  volume.c then reads the
 * voxels as a byte stream through vol__tiff_read, exactly as it reads a raw
 * file (so i16 and f32 go through its min/max pass and mapping to u16):
 *
 *     slice z:  decode page z  ->  caller's buffer   (whole slices asked for)
 *                              ->  t->slice, copied out piecewise (otherwise)
 *
 * Memory is one slice and one strip or tile, whatever the number of pages;
 * a multi-page file stays open and moves on with TIFFReadDirectory, a
 * folder's files are opened one at a time.
 *
 * Spacing (from the first slice): x and y are 1 / XResolution and
 * 1 / YResolution.  ImageJ writes its calibration into ImageDescription
 * ("ImageJ=1.54f\nimages=40\nslices=40\nunit=micron\nspacing=2.5\n..."): z is
 * its `spacing` (1 when absent, as ImageJ reads it), in its `unit`; x and y
 * are brought into that unit when ResolutionUnit is inch or cm and `unit`
 * names another length.  Without ImageJ's description z equals x (TIFF has
 * no z spacing; cubic voxels in the file's own unit); with no resolution
 * tags either, 1,1,1.
 *
 * libtiff's errors and warnings go to per-handle handlers (TIFFOpenExt), never
 * to stderr: the first error text is kept and ends up in the one bw_error
 * message, which names the file and page (pages counted from 0) and the
 * field.
 */
#define _POSIX_C_SOURCE 200809L
#include "readers.h"

#include <ctype.h>
#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <tiffio.h>

#define LIBMSG 384
/* Tiles larger than this and than a whole slice are refused. */
#define TILE_MAX_BYTES ((size_t)64 << 20)

/* What every slice must agree on. */
struct page {
    uint32_t width, length;
    enum bw_type type;
};

struct vol__tiff {
    char path[VOL_PATH_MAX];   /* the input: a file or a folder */
    char **files;              /* folder: the slice files, sorted; else NULL */
    int64_t nz;
    struct page first;
    char first_where[VOL_PATH_MAX + 32]; /* where the first slice is */
    size_t tsize, row_bytes, slice_bytes;
    TIFFOpenOptions *opts;
    TIFF *tif;                 /* multi-page: open throughout */
    int64_t next;              /* the next slice to decode */
    tdir_t dir;                /* multi-page: directory of the last slice */
    unsigned char *slice;      /* a decoded slice for partial reads */
    size_t have, used;         /* bytes in t->slice, bytes handed out */
    unsigned char *tile;       /* one tile */
    size_t tile_size;
    int failed;                /* an earlier read failed */
    char libmsg[LIBMSG];       /* libtiff's first error since reset */
    char libwarn[LIBMSG];      /* ... and its first warning */
};

/* ---- libtiff messages ---- */

static void keep(char *dst, const char *module, const char *fmt, va_list ap)
{
    int n = 0;
    if (dst[0] != '\0')
        return;
    if (module && *module)
        n = snprintf(dst, LIBMSG, "%s: ", module);
    if (n < 0 || n >= LIBMSG)
        n = 0;
    vsnprintf(dst + n, (size_t)(LIBMSG - n), fmt, ap);
    for (char *p = dst; *p; p++)
        if (*p == '\n' || *p == '\r')
            *p = ' ';
}

static int on_error(TIFF *tif, void *user, const char *module, const char *fmt,
                    va_list ap)
{
    (void)tif;
    keep(((struct vol__tiff *)user)->libmsg, module, fmt, ap);
    return 1; /* handled: libtiff prints nothing */
}

static int on_warning(TIFF *tif, void *user, const char *module,
                      const char *fmt, va_list ap)
{
    (void)tif;
    keep(((struct vol__tiff *)user)->libwarn, module, fmt, ap);
    return 1;
}

static void lib_reset(struct vol__tiff *t)
{
    t->libmsg[0] = t->libwarn[0] = '\0';
}

/* libtiff's account of the last failure, for the end of a message. */
static const char *lib_says(const struct vol__tiff *t)
{
    if (t->libmsg[0])
        return t->libmsg;
    if (t->libwarn[0])
        return t->libwarn;
    return "no detail from libtiff";
}

/* ---- names ---- */

static int ends_with(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix);
    return n >= m && strcasecmp(s + n - m, suffix) == 0;
}

static int tiff_name(const char *name)
{
    return name[0] != '.' && (ends_with(name, ".tif") || ends_with(name, ".tiff"));
}

/* Natural order: runs of digits compare as numbers (z2 < z10), the rest
 * byte by byte; names that tie (z01, z1) fall back to strcmp. */
static int natural_cmp(const char *a, const char *b)
{
    const char *a0 = a, *b0 = b;
    while (*a && *b) {
        if (isdigit((unsigned char)*a) && isdigit((unsigned char)*b)) {
            const char *ea, *eb;
            size_t la, lb;
            int c;
            while (*a == '0')
                a++;
            while (*b == '0')
                b++;
            for (ea = a; isdigit((unsigned char)*ea); ea++)
                ;
            for (eb = b; isdigit((unsigned char)*eb); eb++)
                ;
            la = (size_t)(ea - a);
            lb = (size_t)(eb - b);
            if (la != lb)
                return la < lb ? -1 : 1;
            if ((c = memcmp(a, b, la)) != 0)
                return c;
            a = ea;
            b = eb;
        } else if (*a != *b) {
            return (unsigned char)*a < (unsigned char)*b ? -1 : 1;
        } else {
            a++;
            b++;
        }
    }
    if (*a || *b)
        return *a ? 1 : -1;
    return strcmp(a0, b0);
}

static int cmp_names(const void *x, const void *y)
{
    return natural_cmp(*(char *const *)x, *(char *const *)y);
}

int vol__tiff_natural_cmp(const char *a, const char *b)
{
    return natural_cmp(a, b);
}

/* ---- pages ---- */

static const char *type_words(enum bw_type t)
{
    switch (t) {
    case BW_U8: return "8-bit unsigned";
    case BW_U16: return "16-bit unsigned";
    case BW_I16: return "16-bit signed";
    case BW_F32: return "32-bit float";
    case BW_RGB8: return "8-bit RGB";
    case BW_RGBA8: return "8-bit RGBA";
    }
    return "?";
}

/* 1 when the current directory is a reduced-resolution image. */
static int reduced(TIFF *tif)
{
    uint32_t sub = 0;
    return TIFFGetField(tif, TIFFTAG_SUBFILETYPE, &sub) && (sub & FILETYPE_REDUCEDIMAGE);
}

/* Reads and checks the current directory's layout into *pg.  `where` names
 * the file and page for messages. */
static int read_page(TIFF *tif, const char *where, struct page *pg)
{
    uint32_t w = 0, h = 0, depth = 1;
    uint16_t bits = 1, spp = 1, fmt = SAMPLEFORMAT_UINT, photo = PHOTOMETRIC_MINISBLACK;
    uint16_t comp = COMPRESSION_NONE;
    int have_photo;

    if (!TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, &w) || w == 0)
        return bw_error(BW_EFORMAT, "%s: field 'ImageWidth': missing or 0", where);
    if (!TIFFGetField(tif, TIFFTAG_IMAGELENGTH, &h) || h == 0)
        return bw_error(BW_EFORMAT, "%s: field 'ImageLength': missing or 0", where);
    TIFFGetFieldDefaulted(tif, TIFFTAG_BITSPERSAMPLE, &bits);
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLESPERPIXEL, &spp);
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLEFORMAT, &fmt);
    TIFFGetFieldDefaulted(tif, TIFFTAG_COMPRESSION, &comp);
    have_photo = TIFFGetField(tif, TIFFTAG_PHOTOMETRIC, &photo);
    if (fmt == SAMPLEFORMAT_VOID && bits != 32)
        fmt = SAMPLEFORMAT_UINT; /* "untyped" integers are read as unsigned */
    if (TIFFGetField(tif, TIFFTAG_IMAGEDEPTH, &depth) && depth > 1)
        return bw_error(BW_EFORMAT, "%s: field 'ImageDepth': unsupported value %u "
                        "(one 2D image per page)", where, (unsigned)depth);
    if (photo == PHOTOMETRIC_YCBCR)
        return bw_error(BW_EFORMAT, "%s: field 'PhotometricInterpretation': YCbCr "
                        "(6) is not supported (RGB 2 or grey 1)", where);
    if (photo == PHOTOMETRIC_RGB || (!have_photo && spp >= 3)) {
        uint16_t planar = PLANARCONFIG_CONTIG;
        TIFFGetFieldDefaulted(tif, TIFFTAG_PLANARCONFIG, &planar);
        if (spp != 3 && spp != 4)
            return bw_error(BW_EFORMAT, "%s: field 'SamplesPerPixel': unsupported "
                            "value %u for RGB (3, or 4 with alpha)", where, (unsigned)spp);
        if (bits != 8 || fmt != SAMPLEFORMAT_UINT)
            return bw_error(BW_EFORMAT, "%s: fields 'BitsPerSample' %u and "
                            "'SampleFormat' %u: unsupported for RGB (8-bit unsigned "
                            "only)", where, (unsigned)bits, (unsigned)fmt);
        if (planar != PLANARCONFIG_CONTIG)
            return bw_error(BW_EFORMAT, "%s: field 'PlanarConfiguration': %u "
                            "(separate planes) is not supported for RGB (1, "
                            "interleaved)", where, (unsigned)planar);
        pg->type = spp == 3 ? BW_RGB8 : BW_RGBA8;
        goto codec;
    }
    if (photo == PHOTOMETRIC_PALETTE)
        return bw_error(BW_EFORMAT, "%s: field 'PhotometricInterpretation': palette "
                        "(indexed colour) images are not supported (grey or RGB only)", where);
    if (spp != 1)
        return bw_error(BW_EFORMAT, "%s: field 'SamplesPerPixel': unsupported value "
                        "%u (grey images have 1, RGB 3 or 4)", where, (unsigned)spp);
    if (photo != PHOTOMETRIC_MINISBLACK)
        return bw_error(BW_EFORMAT, "%s: field 'PhotometricInterpretation': "
                        "unsupported value %u (%s; grey min-is-black, 1, only)",
                        where, (unsigned)photo,
                        photo == PHOTOMETRIC_MINISWHITE ? "min-is-white" : "not grey");
    if (bits == 8 && fmt == SAMPLEFORMAT_UINT)
        pg->type = BW_U8;
    else if (bits == 16 && fmt == SAMPLEFORMAT_UINT)
        pg->type = BW_U16;
    else if (bits == 16 && fmt == SAMPLEFORMAT_INT)
        pg->type = BW_I16;
    else if (bits == 32 && fmt == SAMPLEFORMAT_IEEEFP)
        pg->type = BW_F32;
    else
        return bw_error(BW_EFORMAT, "%s: fields 'BitsPerSample' %u and "
                        "'SampleFormat' %u: unsupported (8/16-bit unsigned, 16-bit "
                        "signed, 32-bit float)", where, (unsigned)bits, (unsigned)fmt);
codec:
    if (!TIFFIsCODECConfigured(comp))
        return bw_error(BW_EFORMAT, "%s: field 'Compression': scheme %u is not "
                        "available in this libtiff", where, (unsigned)comp);
    pg->width = w;
    pg->length = h;
    return 0;
}

/* The current page must match the first slice. */
static int check_page(struct vol__tiff *t, TIFF *tif, const char *where)
{
    struct page pg = {0, 0, BW_U8};
    int rc = read_page(tif, where, &pg);
    if (rc < 0)
        return rc;
    if (pg.width != t->first.width)
        return bw_error(BW_EFORMAT, "%s: field 'ImageWidth': %u, but the first "
                        "slice (%s) is %u wide; every slice must match", where,
                        (unsigned)pg.width, t->first_where, (unsigned)t->first.width);
    if (pg.length != t->first.length)
        return bw_error(BW_EFORMAT, "%s: field 'ImageLength': %u, but the first "
                        "slice (%s) is %u high; every slice must match", where,
                        (unsigned)pg.length, t->first_where, (unsigned)t->first.length);
    if (pg.type != t->first.type)
        return bw_error(BW_EFORMAT, "%s: fields 'BitsPerSample'/'SampleFormat': "
                        "%s, but the first slice (%s) is %s; every slice must match",
                        where, type_words(pg.type), t->first_where,
                        type_words(t->first.type));
    return 0;
}

static TIFF *open_file(struct vol__tiff *t, const char *file)
{
    lib_reset(t);
    return TIFFOpenExt(file, "rm", t->opts);
}

static int open_error(struct vol__tiff *t, const char *file)
{
    const char *why = lib_says(t);
    size_t n = strlen(file);
    int64_t size;
    int rc = vol__file_size(file, &size);
    if (rc < 0)
        return rc;
    if (strncmp(why, file, n) == 0 && strncmp(why + n, ": ", 2) == 0)
        why += n + 2; /* libtiff names the file too */
    return bw_error(BW_EFORMAT, "%s: not a readable TIFF file: %s", file, why);
}

/* Reads the next directory (0: the first) into dir; skips reduced pages.
 * 1 when a page was found, 0 at the end, negative on error. */
static int next_dir(struct vol__tiff *t, TIFF *tif, const char *file, int64_t *dir,
                    int first)
{
    if (first) {
        *dir = 0;
        if (!reduced(tif))
            return 1;
    }
    for (;;) {
        if (TIFFLastDirectory(tif))
            return 0;
        lib_reset(t);
        if (!TIFFReadDirectory(tif))
            return bw_error(BW_EFORMAT, "%s: page %lld: cannot read the directory: "
                            "%s", file, (long long)(*dir + 1), lib_says(t));
        ++*dir;
        if (!reduced(tif))
            return 1;
    }
}

/* ---- spacing ---- */

/* Metres per unit for the length units ImageJ writes; 0 when unknown. */
static double unit_metres(const char *u)
{
    static const struct { const char *name; double m; } units[] = {
        {"nm", 1e-9}, {"nanometer", 1e-9}, {"nanometre", 1e-9},
        {"um", 1e-6}, {"micron", 1e-6}, {"microns", 1e-6},
        {"micrometer", 1e-6}, {"micrometre", 1e-6}, {"\\u00B5m", 1e-6},
        {"\xC2\xB5m", 1e-6}, {"\xB5m", 1e-6},
        {"mm", 1e-3}, {"millimeter", 1e-3}, {"millimetre", 1e-3},
        {"cm", 1e-2}, {"centimeter", 1e-2}, {"centimetre", 1e-2},
        {"m", 1.0}, {"meter", 1.0}, {"metre", 1.0},
        {"inch", 0.0254}, {"in", 0.0254},
    };
    for (size_t i = 0; i < sizeof units / sizeof units[0]; i++)
        if (strcmp(u, units[i].name) == 0)
            return units[i].m;
    return 0.0;
}

/* The value of `key=` on a line of an ImageJ description, copied into val;
 * 0 when absent. */
static int ij_value(const char *desc, const char *key, char *val, size_t n)
{
    size_t k = strlen(key);
    for (const char *p = desc; p && *p; p = strchr(p, '\n') ? strchr(p, '\n') + 1 : NULL) {
        if (strncmp(p, key, k) == 0 && p[k] == '=') {
            size_t m = strcspn(p + k + 1, "\r\n");
            if (m >= n)
                m = n - 1;
            memcpy(val, p + k + 1, m);
            val[m] = '\0';
            return 1;
        }
    }
    return 0;
}

/* A number > 0 from an ImageJ field, or an error naming it. */
static int ij_number(const char *where, const char *desc, const char *key,
                     double *out, int *have)
{
    char val[64], *end;
    *have = 0;
    if (!ij_value(desc, key, val, sizeof val))
        return 0;
    *out = strtod(val, &end);
    if (end == val || *end != '\0' || !isfinite(*out) || !(*out > 0.0))
        return bw_error(BW_EFORMAT, "%s: field 'ImageDescription': ImageJ %s=%s: "
                        "bad value (want a number > 0)", where, key, val);
    *have = 1;
    return 0;
}

/* Spacing from the current page's tags (see the file comment).  *images is
 * ImageJ's page count, or 0 when the description gives none. */
static int read_spacing(TIFF *tif, const char *where, double sp[3], double *images)
{
    float xres = 0.0f, yres = 0.0f;
    uint16_t resunit = RESUNIT_INCH;
    char *desc = NULL, unit[64] = "";
    static const char *const one[] = {"channels", "frames"};
    int have_res, rc, have;
    double v;

    have_res = TIFFGetField(tif, TIFFTAG_XRESOLUTION, &xres) &&
               TIFFGetField(tif, TIFFTAG_YRESOLUTION, &yres) &&
               isfinite(xres) && isfinite(yres) && xres > 0.0f && yres > 0.0f;
    TIFFGetFieldDefaulted(tif, TIFFTAG_RESOLUTIONUNIT, &resunit);
    sp[0] = have_res ? 1.0 / xres : 1.0;
    sp[1] = have_res ? 1.0 / yres : 1.0;
    sp[2] = sp[0];
    *images = 0.0;
    if (!TIFFGetField(tif, TIFFTAG_IMAGEDESCRIPTION, &desc) || desc == NULL ||
        strncmp(desc, "ImageJ=", 7) != 0)
        return 0;

    for (size_t i = 0; i < 2; i++) {
        if ((rc = ij_number(where, desc, one[i], &v, &have)) < 0)
            return rc;
        if (have && v != 1.0)
            return bw_error(BW_EFORMAT, "%s: field 'ImageDescription': ImageJ "
                            "%s=%g: hyperstacks are not supported (one channel, "
                            "one frame)", where, one[i], v);
    }
    if ((rc = ij_number(where, desc, "images", images, &have)) < 0)
        return rc;
    sp[2] = 1.0;
    if ((rc = ij_number(where, desc, "spacing", &v, &have)) < 0)
        return rc;
    if (have)
        sp[2] = v;
    if (ij_value(desc, "unit", unit, sizeof unit) && have_res &&
        (resunit == RESUNIT_INCH || resunit == RESUNIT_CENTIMETER)) {
        double to = unit_metres(unit);
        double from = resunit == RESUNIT_INCH ? 0.0254 : 0.01;
        if (to > 0.0 && to != from) {
            sp[0] *= from / to;
            sp[1] *= from / to;
        }
    }
    return 0;
}

/* ---- open ---- */

static int list_folder(struct vol__tiff *t)
{
    DIR *dp = opendir(t->path);
    struct dirent *e;
    size_t n = 0, cap = 0, others = 0;
    char other[256] = "";
    int rc = 0;

    if (dp == NULL)
        return bw_error(BW_EIO, "%s: cannot open the folder: %s", t->path,
                        strerror(errno));
    while ((e = readdir(dp)) != NULL) {
        char full[VOL_PATH_MAX];
        struct stat st;
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0)
            continue;
        if (snprintf(full, sizeof full, "%s/%s", t->path, e->d_name) >= (int)sizeof full) {
            rc = bw_error(BW_ERANGE, "%s/%s: path too long", t->path, e->d_name);
            goto out;
        }
        if (!tiff_name(e->d_name) || stat(full, &st) != 0 || !S_ISREG(st.st_mode)) {
            if (others++ == 0)
                snprintf(other, sizeof other, "%s", e->d_name);
            continue;
        }
        if (n == cap) {
            size_t c = cap ? cap * 2 : 64;
            char **f = realloc(t->files, c * sizeof *f);
            if (f == NULL) {
                rc = bw_error(BW_ENOMEM, "%s: out of memory listing the folder", t->path);
                goto out;
            }
            t->files = f;
            cap = c;
        }
        if ((t->files[n] = strdup(full)) == NULL) {
            rc = bw_error(BW_ENOMEM, "%s: out of memory listing the folder", t->path);
            goto out;
        }
        t->nz = (int64_t)++n;
    }
    if (n == 0) {
        rc = others == 0
             ? bw_error(BW_EFORMAT, "%s: empty folder (want .tif/.tiff slices)", t->path)
             : bw_error(BW_EFORMAT, "%s: folder has no .tif/.tiff files (%zu other "
                        "%s, e.g. '%s')", t->path, others,
                        others == 1 ? "entry" : "entries", other);
        goto out;
    }
    /* The paths share the folder prefix, so they sort as their names do. */
    qsort(t->files, n, sizeof *t->files, cmp_names);
out:
    closedir(dp);
    return rc;
}

/* Checks every file of a folder: one full-resolution page each, all alike. */
static int describe_folder(struct vol__tiff *t, double sp[3])
{
    double images;
    int rc;

    if ((rc = list_folder(t)) < 0)
        return rc;
    snprintf(t->first_where, sizeof t->first_where, "%s", t->files[0]);
    for (int64_t k = 0; k < t->nz && rc >= 0; k++) {
        const char *file = t->files[k];
        int64_t dir = 0;
        TIFF *tif = open_file(t, file);
        if (tif == NULL)
            return open_error(t, file);
        rc = next_dir(t, tif, file, &dir, 1);
        if (rc == 0)
            rc = bw_error(BW_EFORMAT, "%s: no full-resolution page (every page is "
                          "flagged reduced-resolution)", file);
        else if (rc > 0 && k == 0 && (rc = read_page(tif, file, &t->first)) == 0)
            rc = read_spacing(tif, file, sp, &images);
        else if (rc > 0)
            rc = check_page(t, tif, file);
        if (rc >= 0 && (rc = next_dir(t, tif, file, &dir, 0)) > 0)
            rc = bw_error(BW_EFORMAT, "%s: page %lld: a second page; in a folder "
                          "every file is one slice (give a multi-page file by "
                          "itself)", file, (long long)dir);
        TIFFClose(tif);
    }
    return rc;
}

/* Checks every page of a multi-page file, which stays open. */
static int describe_pages(struct vol__tiff *t, double sp[3])
{
    char where[VOL_PATH_MAX + 32];
    double images = 0.0;
    int64_t dir = 0;
    int rc, first = 1;
    TIFF *tif;

    if ((t->tif = tif = open_file(t, t->path)) == NULL)
        return open_error(t, t->path);
    while ((rc = next_dir(t, tif, t->path, &dir, first)) > 0) {
        snprintf(where, sizeof where, "%s: page %lld", t->path, (long long)dir);
        if (first) {
            snprintf(t->first_where, sizeof t->first_where, "page %lld", (long long)dir);
            /* The ImageJ description and the resolution live on the first page. */
            if ((rc = read_page(tif, where, &t->first)) < 0 ||
                (rc = read_spacing(tif, where, sp, &images)) < 0)
                return rc;
        } else if ((rc = check_page(t, tif, where)) < 0) {
            return rc;
        }
        first = 0;
        t->nz++;
    }
    if (rc < 0)
        return rc;
    if (t->nz == 0)
        return bw_error(BW_EFORMAT, "%s: no full-resolution page (every page is "
                        "flagged reduced-resolution)", t->path);
    if (images > (double)(dir + 1))
        return bw_error(BW_EFORMAT, "%s: page 0: field 'ImageDescription': ImageJ "
                        "images=%g but the file has %lld pages (ImageJ stacks over "
                        "4 GiB keep one directory; save them as an image sequence)",
                        t->path, images, (long long)(dir + 1));
    return 0;
}

int vol__tiff_sniff(const char *path)
{
    unsigned char m[4];
    struct stat st;
    FILE *f;
    size_t n;

    if (ends_with(path, ".tif") || ends_with(path, ".tiff"))
        return 1;
    if (stat(path, &st) == 0 && S_ISDIR(st.st_mode))
        return 2;
    if ((f = fopen(path, "rb")) == NULL)
        return 0;
    n = fread(m, 1, 4, f);
    fclose(f);
    if (n == 4 && ((m[0] == 'I' && m[1] == 'I' && (m[2] == 42 || m[2] == 43) && m[3] == 0) ||
                   (m[0] == 'M' && m[1] == 'M' && m[2] == 0 && (m[3] == 42 || m[3] == 43))))
        return 2;
    return 0;
}

int vol__tiff_open(const char *path, struct vol_src *d, struct vol__tiff **out)
{
    struct vol__tiff *t;
    struct stat st;
    const uint16_t one = 1;
    int64_t bytes;
    int rc;

    *out = NULL;
    memset(d, 0, sizeof *d);
    d->format = "tiff";
    if (stat(path, &st) != 0)
        return bw_error(BW_EIO, "%s: cannot open: %s", path, strerror(errno));
    if ((t = calloc(1, sizeof *t)) == NULL || (t->opts = TIFFOpenOptionsAlloc()) == NULL) {
        free(t);
        return bw_error(BW_ENOMEM, "%s: out of memory", path);
    }
    TIFFOpenOptionsSetErrorHandlerExtR(t->opts, on_error, t);
    TIFFOpenOptionsSetWarningHandlerExtR(t->opts, on_warning, t);
    snprintf(t->path, sizeof t->path, "%s", path);
    rc = S_ISDIR(st.st_mode) ? describe_folder(t, d->spacing)
                             : describe_pages(t, d->spacing);
    if (rc < 0)
        goto fail;
    t->tsize = bw_type_size(t->first.type);
    t->row_bytes = (size_t)t->first.width * t->tsize;
    if (vol__mul_i64((int64_t)t->row_bytes, t->first.length, &bytes) < 0 ||
        bytes > (int64_t)(SIZE_MAX / 2) ||
        vol__mul_i64(bytes, t->nz, &bytes) < 0) {
        rc = bw_error(BW_ERANGE, "%s: %ux%ux%lld %s overflows a byte count", path,
                      (unsigned)t->first.width, (unsigned)t->first.length,
                      (long long)t->nz, bw_type_name(t->first.type));
        goto fail;
    }
    t->slice_bytes = t->row_bytes * t->first.length;
    d->dims[0] = t->first.width;
    d->dims[1] = t->first.length;
    d->dims[2] = t->nz;
    d->type = t->first.type;
    /* libtiff hands samples over in host order. */
    d->big_endian = *(const unsigned char *)&one == 0;
    snprintf(d->data_path, sizeof d->data_path, "%s", path);
    *out = t;
    return 0;
fail:
    vol__tiff_close(t);
    return rc;
}

/* ---- reading ---- */

/* Moves to slice t->next: opens its file (folder) or directory. */
static int seek_slice(struct vol__tiff *t, char *where, size_t wn)
{
    int rc;
    if (t->files) {
        const char *file = t->files[t->next];
        int64_t dir = 0;
        snprintf(where, wn, "%s", file);
        if (t->tif)
            TIFFClose(t->tif);
        if ((t->tif = open_file(t, file)) == NULL)
            return open_error(t, file);
        rc = next_dir(t, t->tif, file, &dir, 1);
        t->dir = (tdir_t)dir;
    } else {
        int64_t dir = t->dir;
        if (t->next == 0) {
            lib_reset(t);
            if (!TIFFSetDirectory(t->tif, 0))
                return bw_error(BW_EFORMAT, "%s: page 0: cannot read the directory: "
                                "%s", t->path, lib_says(t));
        }
        rc = next_dir(t, t->tif, t->path, &dir, t->next == 0);
        t->dir = (tdir_t)dir;
        snprintf(where, wn, "%s: page %lld", t->path, (long long)dir);
    }
    if (rc == 0)
        rc = bw_error(BW_EFORMAT, "%s: slice %lld is missing (the input changed "
                      "while it was read)", where, (long long)t->next);
    return rc < 0 ? rc : check_page(t, t->tif, where);
}

static int read_strips(struct vol__tiff *t, const char *where, unsigned char *dst)
{
    TIFF *tif = t->tif;
    uint32_t rps = 0, h = t->first.length;
    TIFFGetFieldDefaulted(tif, TIFFTAG_ROWSPERSTRIP, &rps);
    if (rps == 0 || rps > h)
        rps = h;
    /* In 64 bits: h + rps - 1 wraps 32 for a height near 2^32. */
    uint32_t nstrips = (uint32_t)(((uint64_t)h + rps - 1) / rps);
    if (TIFFNumberOfStrips(tif) < nstrips)
        return bw_error(BW_EFORMAT, "%s: field 'StripOffsets': %u strips, %u rows of "
                        "%u need %u", where, (unsigned)TIFFNumberOfStrips(tif),
                        (unsigned)h, (unsigned)rps, (unsigned)nstrips);
    for (uint32_t s = 0; s < nstrips; s++) {
        uint32_t rows = s + 1 < nstrips ? rps : h - s * rps;
        tmsize_t want = (tmsize_t)(rows * t->row_bytes), got;
        lib_reset(t);
        got = TIFFReadEncodedStrip(tif, s, dst + (size_t)s * rps * t->row_bytes, want);
        if (got < 0)
            return bw_error(BW_EFORMAT, "%s: strip %u of %u: truncated or corrupt: "
                            "%s", where, (unsigned)s, (unsigned)nstrips, lib_says(t));
        if (got != want)
            return bw_error(BW_EFORMAT, "%s: strip %u of %u: truncated: %lld of %lld "
                            "bytes (%s)", where, (unsigned)s, (unsigned)nstrips,
                            (long long)got, (long long)want, lib_says(t));
    }
    return 0;
}

static int read_tiles(struct vol__tiff *t, const char *where, unsigned char *dst)
{
    TIFF *tif = t->tif;
    uint32_t tw = 0, th = 0, w = t->first.width, h = t->first.length;
    tmsize_t size = TIFFTileSize(tif);
    TIFFGetField(tif, TIFFTAG_TILEWIDTH, &tw);
    TIFFGetField(tif, TIFFTAG_TILELENGTH, &th);
    if (tw == 0 || th == 0 || size <= 0 || (size_t)size != (size_t)tw * th * t->tsize)
        return bw_error(BW_EFORMAT, "%s: fields 'TileWidth'/'TileLength': bad "
                        "values %u, %u", where, (unsigned)tw, (unsigned)th);
    /* One tile is held in memory: a small file must not make it huge. */
    if ((size_t)size > TILE_MAX_BYTES && (size_t)size > t->slice_bytes)
        return bw_error(BW_EFORMAT, "%s: fields 'TileWidth'/'TileLength': tiles "
                        "of %ux%u (%lld bytes) for a %ux%u page", where,
                        (unsigned)tw, (unsigned)th, (long long)size, (unsigned)w,
                        (unsigned)h);
    if ((size_t)size > t->tile_size) {
        free(t->tile);
        if ((t->tile = malloc((size_t)size)) == NULL) {
            t->tile_size = 0;
            return bw_error(BW_ENOMEM, "%s: cannot allocate a %ux%u tile", where,
                            (unsigned)tw, (unsigned)th);
        }
        t->tile_size = (size_t)size;
    }
    /* 64-bit steps: y0 + th must not wrap back below h. */
    for (uint64_t y0 = 0; y0 < h; y0 += th)
        for (uint64_t x0 = 0; x0 < w; x0 += tw) {
            uint32_t tile = TIFFComputeTile(tif, (uint32_t)x0, (uint32_t)y0, 0, 0);
            uint32_t rows = (uint32_t)(h - y0 < th ? h - y0 : th);
            size_t cols = (size_t)(w - x0 < tw ? w - x0 : tw) * t->tsize;
            tmsize_t got;
            lib_reset(t);
            got = TIFFReadEncodedTile(tif, tile, t->tile, size);
            if (got < 0)
                return bw_error(BW_EFORMAT, "%s: tile %u (x %u, y %u): truncated or "
                                "corrupt: %s", where, (unsigned)tile, (unsigned)x0,
                                (unsigned)y0, lib_says(t));
            if (got != size)
                return bw_error(BW_EFORMAT, "%s: tile %u (x %u, y %u): truncated: "
                                "%lld of %lld bytes (%s)", where, (unsigned)tile,
                                (unsigned)x0, (unsigned)y0, (long long)got,
                                (long long)size, lib_says(t));
            for (uint32_t r = 0; r < rows; r++)
                memcpy(dst + (size_t)(y0 + r) * t->row_bytes + (size_t)x0 * t->tsize,
                       t->tile + (size_t)r * tw * t->tsize, cols);
        }
    return 0;
}

/* Decodes slice t->next into dst (slice_bytes). */
static int decode_slice(struct vol__tiff *t, unsigned char *dst)
{
    char where[VOL_PATH_MAX + 32];
    int rc = seek_slice(t, where, sizeof where);
    if (rc == 0)
        rc = TIFFIsTiled(t->tif) ? read_tiles(t, where, dst) : read_strips(t, where, dst);
    if (t->files && t->tif) {
        TIFFClose(t->tif);
        t->tif = NULL;
    }
    if (rc < 0)
        return rc;
    t->next++;
    return 0;
}

int vol__tiff_rewind(struct vol__tiff *t)
{
    t->next = 0;
    t->dir = 0;
    t->have = t->used = 0;
    t->failed = 0;
    return 0;
}

int vol__tiff_read(struct vol__tiff *t, void *buf, size_t n)
{
    unsigned char *dst = buf;
    int rc;

    if (t->failed)
        return bw_error(BW_EIO, "%s: reading stopped after an earlier error", t->path);
    while (n > 0) {
        size_t m;
        if (t->used == t->have) {
            if (t->next >= t->nz)
                return bw_error(BW_EFORMAT, "%s: read past the last of %lld slices",
                                t->path, (long long)t->nz);
            if (n >= t->slice_bytes) {
                /* A whole slice: straight into the caller's buffer. */
                if ((rc = decode_slice(t, dst)) < 0)
                    goto fail;
                dst += t->slice_bytes;
                n -= t->slice_bytes;
                continue;
            }
            if (t->slice == NULL && (t->slice = malloc(t->slice_bytes)) == NULL) {
                rc = bw_error(BW_ENOMEM, "%s: cannot allocate a slice of %zu bytes",
                              t->path, t->slice_bytes);
                goto fail;
            }
            if ((rc = decode_slice(t, t->slice)) < 0)
                goto fail;
            t->have = t->slice_bytes;
            t->used = 0;
        }
        m = t->have - t->used < n ? t->have - t->used : n;
        memcpy(dst, t->slice + t->used, m);
        t->used += m;
        dst += m;
        n -= m;
    }
    return 0;
fail:
    t->failed = 1;
    return rc;
}

void vol__tiff_close(struct vol__tiff *t)
{
    if (t == NULL)
        return;
    if (t->tif)
        TIFFClose(t->tif);
    for (int64_t k = 0; t->files && k < t->nz; k++)
        free(t->files[k]);
    free(t->files);
    if (t->opts)
        TIFFOpenOptionsFree(t->opts);
    free(t->slice);
    free(t->tile);
    free(t);
}
