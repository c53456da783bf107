/*
 * volume.c - vol_open dispatch, raw input, the data streams every format
 * shares, value conversion and slice delivery.
 *
 * A format reader (nrrd.c, nifti.c, tiff.c, raw_describe here; a DICOM
 * folder is converted by dcm2niix, dicom.c, and read as its NIfTI) fills a
 * struct vol_src; this file opens the voxels it points at as a stream -- a FILE at an
 * offset, a gzip stream (zlib) at an offset with `skip` decompressed bytes to
 * drop, or tiff.c's pages decoded one by one -- and converts them chunk by
 * chunk into the stored type:
 *
 *   u8  -> u8   copied;           u16 -> u16  copied (byte-swapped if needed)
 *   i16 -> u16  through a 64 Ki entry table built from the mapping
 *   f32 -> u16  stored = round((v - lo) / (hi - lo) * 65535), clamped;
 *               when any voxel is NaN: NaN -> 0 (no data) and
 *               stored = 1 + round((v - lo) / (hi - lo) * 65534), clamped
 *               (+-Inf land on the ends either way)
 *   rgba8 -> rgba8 copied;        rgb8 -> rgba8  alpha 255 added
 *
 * where v is the physical value (NIfTI scl_slope/scl_inter applied) and
 * [lo, hi] is --range or the data's finite min/max, found by a first pass
 * over the stream (always made for f32, to count NaN), which is then
 * reopened.  Memory is one CHUNK_BYTES buffer (plus the
 * caller's slices), whatever the volume size.
 *
 * A gzip stream is read to its end after the last slice, so that zlib has
 * checked the CRC and length of the whole stream even when the last read
 * stopped just short of the trailer: a corrupt body cannot pass unnoticed.
 */
#define _POSIX_C_SOURCE 200809L
#include "volume.h"
#include "readers.h"
#include "synthetic.h"
#include "args.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#define CHUNK_BYTES ((size_t)4 << 20)
#define GZ_BUFFER (256u << 10)

struct vol {
    struct vol_info info;
    int is_synth;
    struct synth synth;
    double *synth_table;       /* Marschner-Lobb (x,y) terms, or NULL */

    struct vol_src src;
    FILE *f;                   /* plain data, positioned at the voxels */
    gzFile gz;                 /* gzip data, positioned at the voxels */
    struct vol__tiff *tiff;    /* TIFF pages (tiff.c), open until vol_close */
    char dicom_tmp[VOL_PATH_MAX]; /* DICOM: dcm2niix's temporary directory,
                                  removed by vol_close */
    int64_t total;             /* bytes of voxel data */
    int64_t pos;               /* bytes of voxel data consumed */
    int swap;                  /* multi-byte voxels need byte swapping */
    int have_scl;
    double slope, inter;
    double lo, hi;             /* i16/f32: the physical values of 0, 65535
                                  (with no data: of 1, 65535) */
    int64_t scan_nan;          /* f32: NaN voxels the first pass saw */
    uint16_t *lut;             /* i16, and u8/u16 with a range: stored value
                                  per raw 8- or 16-bit pattern */
    unsigned char *outside;    /* with lut: 1 for the patterns outside the
                                  range (clamped, counted in info.clamped) */
    void *buf;                 /* CHUNK_BYTES of raw input */
    int64_t next_z;
};

static int host_big_endian(void)
{
    const uint16_t one = 1;
    return *(const unsigned char *)&one == 0;
}

int vol__mul_i64(int64_t a, int64_t b, int64_t *out)
{
    if (a < 0 || b < 0 || (a != 0 && b > INT64_MAX / a))
        return -BW_ERANGE;
    *out = a * b;
    return 0;
}

int vol__file_size(const char *path, int64_t *size)
{
    struct stat st;
    if (stat(path, &st) != 0)
        return bw_error(BW_EIO, "%s: cannot open: %s", path, strerror(errno));
    if (!S_ISREG(st.st_mode))
        return bw_error(BW_EIO, "%s: cannot open: not a regular file", path);
    *size = (int64_t)st.st_size;
    return 0;
}

/* ---- raw ---- */

static int raw_describe(const struct vol_opts *o, struct vol_src *d)
{
    int64_t n = 1, size = 0;
    size_t tsize = bw_type_size(o->type);
    int rc;

    if ((rc = vol__file_size(o->path, &size)) < 0)
        return rc;
    if (o->dims[0] == 0 && o->dims[1] == 0 && o->dims[2] == 0)
        return bw_error(BW_EARG, "%s: raw input needs --dims X,Y,Z and --type "
                        "(not a NRRD or NIfTI file)", o->path);
    if (o->type == 0)
        return bw_error(BW_EARG, "%s: raw input needs --type (u8, u16, i16, f32)",
                        o->path);
    if (tsize == 0)
        return bw_error(BW_EARG, "%s: raw input: bad type %d", o->path, (int)o->type);
    for (int a = 0; a < 3; a++) {
        if (o->dims[a] < 1)
            return bw_error(BW_EARG, "%s: --dims %lld,%lld,%lld: every size must "
                            "be >= 1", o->path, (long long)o->dims[0],
                            (long long)o->dims[1], (long long)o->dims[2]);
        if (vol__mul_i64(n, o->dims[a], &n) < 0)
            goto overflow;
        d->dims[a] = o->dims[a];
        d->spacing[a] = 1.0;
    }
    if (vol__mul_i64(n, (int64_t)tsize, &n) < 0)
        goto overflow;
    if (size < n)
        return bw_error(BW_EFORMAT, "%s: truncated: %lldx%lldx%lld %s needs %lld "
                        "bytes, file has %lld", o->path, (long long)d->dims[0],
                        (long long)d->dims[1], (long long)d->dims[2],
                        bw_type_name(o->type), (long long)n, (long long)size);
    if (size > n)
        return bw_error(BW_EFORMAT, "%s: file size %lld does not match "
                        "%lldx%lldx%lld %s = %lld bytes", o->path, (long long)size,
                        (long long)d->dims[0], (long long)d->dims[1],
                        (long long)d->dims[2], bw_type_name(o->type), (long long)n);
    d->format = "raw";
    d->type = o->type;
    d->big_endian = o->big_endian != 0;
    snprintf(d->data_path, sizeof d->data_path, "%s", o->path);
    d->gzip = 0;
    d->offset = 0;
    return 0;
overflow:
    return bw_error(BW_ERANGE, "%s: --dims %lld,%lld,%lld of %s overflow a 64-bit "
                    "byte count", o->path, (long long)o->dims[0],
                    (long long)o->dims[1], (long long)o->dims[2],
                    bw_type_name(o->type));
}

/* ---- format detection ---- */

enum fmt { FMT_RAW, FMT_NRRD, FMT_NIFTI, FMT_TIFF, FMT_DICOM };

static int ends_with(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix);
    return n >= m && strcasecmp(s + n - m, suffix) == 0;
}

/* By extension, then by magic; a file that cannot be read is left to the
 * reader, which reports it.  A folder, or TIFF magic without a .tif name,
 * means TIFF unless --dims or --type say the input is raw. */
static enum fmt detect(const struct vol_opts *o)
{
    const char *path = o->path;
    unsigned char hdr[348];
    FILE *f;
    gzFile gz;
    size_t n;
    int r;

    if (vol__dicom_sniff(path))
        return FMT_DICOM;
    r = vol__tiff_sniff(path);
    if (r == 1 || (r == 2 && o->type == 0 && o->dims[0] == 0 && o->dims[1] == 0 &&
                   o->dims[2] == 0))
        return FMT_TIFF;
    if (ends_with(path, ".nrrd") || ends_with(path, ".nhdr"))
        return FMT_NRRD;
    if (ends_with(path, ".nii") || ends_with(path, ".nii.gz"))
        return FMT_NIFTI;
    f = fopen(path, "rb");
    if (f == NULL)
        return FMT_RAW;
    n = fread(hdr, 1, 8, f);
    fclose(f);
    if (n >= 7 && memcmp(hdr, "NRRD000", 7) == 0)
        return FMT_NRRD;
    gz = gzopen(path, "rb");
    if (gz == NULL)
        return FMT_RAW;
    r = gzread(gz, hdr, sizeof hdr);
    gzclose(gz);
    if (r == (int)sizeof hdr && vol__nifti_sniff(hdr, sizeof hdr))
        return FMT_NIFTI;
    return FMT_RAW;
}

/* ---- streams ---- */

static void stream_close(struct vol *v)
{
    if (v->f)
        fclose(v->f);
    if (v->gz)
        gzclose(v->gz);
    v->f = NULL;
    v->gz = NULL;
}

static int gz_fail(struct vol *v)
{
    int err = Z_OK;
    const char *msg = gzerror(v->gz, &err), *colon;
    if (err == Z_ERRNO)
        msg = strerror(errno);
    else if ((colon = strrchr(msg, ':')) != NULL && colon[1] == ' ')
        msg = colon + 2; /* zlib prefixes "<fd:N>: " */
    return bw_error(BW_EFORMAT, "%s: gzip error: %s", v->src.data_path, msg);
}

static int gz_truncated(struct vol *v, int64_t got)
{
    return bw_error(BW_EFORMAT, "%s: truncated: data needs %lld bytes after "
                    "offset %lld, gzip stream has %lld", v->src.data_path,
                    (long long)v->total, (long long)v->src.skip, (long long)got);
}

/* Reads exactly n bytes (n <= INT_MAX) from the gzip stream.  `base` is the
 * decompressed offset of buf[0], for the truncation message. */
static int gz_read_exact(struct vol *v, void *buf, size_t n, int64_t base)
{
    size_t got = 0;
    while (got < n) {
        int r = gzread(v->gz, (char *)buf + got, (unsigned)(n - got));
        int err = Z_OK;
        if (r < 0)
            return gz_fail(v);
        if (r == 0) {
            gzerror(v->gz, &err);
            if (err != Z_OK)
                return gz_fail(v);
            return gz_truncated(v, base + (int64_t)got - v->src.skip);
        }
        got += (size_t)r;
    }
    return 0;
}

static int stream_open(struct vol *v)
{
    const struct vol_src *d = &v->src;
    unsigned char magic[2];
    int fd = -1;

    v->pos = 0;
    if (v->tiff)
        return vol__tiff_rewind(v->tiff);
    if (!d->gzip) {
        v->f = fopen(d->data_path, "rb");
        if (v->f == NULL)
            return bw_error(BW_EIO, "%s: cannot open: %s", d->data_path,
                            strerror(errno));
        if (fseeko(v->f, (off_t)d->offset, SEEK_SET) != 0)
            return bw_error(BW_EIO, "%s: cannot seek to offset %lld: %s",
                            d->data_path, (long long)d->offset, strerror(errno));
        return 0;
    }
    fd = open(d->data_path, O_RDONLY);
    if (fd < 0)
        return bw_error(BW_EIO, "%s: cannot open: %s", d->data_path, strerror(errno));
    if (lseek(fd, (off_t)d->offset, SEEK_SET) < 0) {
        close(fd);
        return bw_error(BW_EIO, "%s: cannot seek to offset %lld: %s",
                        d->data_path, (long long)d->offset, strerror(errno));
    }
    if (read(fd, magic, 2) != 2 || magic[0] != 0x1f || magic[1] != 0x8b) {
        close(fd);
        return bw_error(BW_EFORMAT, "%s: gzip error: no gzip stream at offset %lld",
                        d->data_path, (long long)d->offset);
    }
    if (lseek(fd, (off_t)d->offset, SEEK_SET) < 0) {
        close(fd);
        return bw_error(BW_EIO, "%s: cannot seek to offset %lld: %s",
                        d->data_path, (long long)d->offset, strerror(errno));
    }
    v->gz = gzdopen(fd, "rb");
    if (v->gz == NULL) {
        close(fd);
        return bw_error(BW_ENOMEM, "%s: cannot start gzip decoding", d->data_path);
    }
    gzbuffer(v->gz, GZ_BUFFER);
    for (int64_t done = 0; done < d->skip;) {
        size_t n = (size_t)(d->skip - done) < CHUNK_BYTES ?
                   (size_t)(d->skip - done) : CHUNK_BYTES;
        int rc = gz_read_exact(v, v->buf, n, done);
        if (rc < 0)
            return rc;
        done += (int64_t)n;
    }
    return 0;
}

/* The next n bytes of voxel data into buf. */
static int stream_read(struct vol *v, void *buf, size_t n)
{
    if (v->tiff) {
        int rc = vol__tiff_read(v->tiff, buf, n);
        v->pos += rc < 0 ? 0 : (int64_t)n;
        return rc;
    }
    if (v->gz) {
        for (size_t done = 0; done < n;) {
            size_t m = n - done < CHUNK_BYTES ? n - done : CHUNK_BYTES;
            int rc = gz_read_exact(v, (char *)buf + done, m,
                                   v->src.skip + v->pos);
            if (rc < 0)
                return rc;
            done += m;
            v->pos += (int64_t)m;
        }
        return 0;
    }
    size_t r = fread(buf, 1, n, v->f);
    if (r < n) {
        if (ferror(v->f))
            return bw_error(BW_EIO, "%s: read error at offset %lld: %s",
                            v->src.data_path, (long long)(v->src.offset + v->pos),
                            strerror(errno));
        return bw_error(BW_EFORMAT, "%s: truncated: data needs %lld bytes after "
                        "offset %lld, file ends after %lld", v->src.data_path,
                        (long long)v->total, (long long)v->src.offset,
                        (long long)(v->pos + (int64_t)r));
    }
    v->pos += (int64_t)n;
    return 0;
}

/* After the last voxel: read a gzip stream to its end (trailing members
 * included), so that zlib has checked every CRC and length. */
static int stream_finish(struct vol *v)
{
    if (v->gz == NULL)
        return 0;
    for (;;) {
        int r = gzread(v->gz, v->buf, (unsigned)CHUNK_BYTES);
        int err = Z_OK;
        if (r < 0)
            return gz_fail(v);
        if (r == 0) {
            gzerror(v->gz, &err);
            return err == Z_OK ? 0 : gz_fail(v);
        }
    }
}

/* ---- conversion ---- */

static void swap16(void *p, size_t n)
{
    unsigned char *b = p;
    for (size_t i = 0; i < n; i++, b += 2) {
        unsigned char t = b[0];
        b[0] = b[1];
        b[1] = t;
    }
}

static void swap32(void *p, size_t n)
{
    unsigned char *b = p;
    for (size_t i = 0; i < n; i++, b += 4) {
        unsigned char t0 = b[0], t1 = b[1];
        b[0] = b[3];
        b[1] = b[2];
        b[2] = t1;
        b[3] = t0;
    }
}

static double physical(const struct vol *v, double raw)
{
    return v->have_scl ? v->slope * raw + v->inter : raw;
}

/* The contract's mapping of a physical value to 0..top (65535 for u16). */
static uint16_t map_top(const struct vol *v, double x, double top)
{
    double t;
    if (v->hi == v->lo)
        return 0;
    t = (x - v->lo) / (v->hi - v->lo) * top;
    if (!(t > 0.0))
        return 0;
    if (t >= top)
        return (uint16_t)top;
    return (uint16_t)round(t);
}

static uint16_t map_u16(const struct vol *v, double x)
{
    return map_top(v, x, 65535.0);
}

/* f32 input: with no data (stored 0) valid values take 1..65535, +-Inf
 * (already through physical()) the ends. */
static uint16_t map_f32(const struct vol *v, double x)
{
    if (!v->info.nodata)
        return map_u16(v, x);
    return (uint16_t)(1 + map_top(v, x, 65534.0));
}

static int nan_error(const struct vol *v, int64_t index, float x)
{
    int64_t nx = v->info.dims[0], ny = v->info.dims[1];
    return bw_error(BW_EFORMAT, "%s: voxel %lld (x %lld, y %lld, z %lld) is %s",
                    v->src.data_path, (long long)index, (long long)(index % nx),
                    (long long)(index / nx % ny), (long long)(index / nx / ny),
                    isnan(x) ? "NaN" : "infinite");
}

/* Reads the whole stream once for the physical min/max of i16/f32 data. */
static int find_range(struct vol *v)
{
    size_t tsize = bw_type_size(v->src.type);
    size_t per = CHUNK_BYTES / tsize;
    int64_t nvox = v->total / (int64_t)tsize, index = 0;
    double lo = INFINITY, hi = -INFINITY;
    int rc;

    while (index < nvox) {
        size_t n = (size_t)(nvox - index) < per ? (size_t)(nvox - index) : per;
        if ((rc = stream_read(v, v->buf, n * tsize)) < 0)
            return rc;
        if (v->src.type == BW_I16) {
            int16_t *s = v->buf;
            int rlo = INT16_MAX, rhi = INT16_MIN;
            if (v->swap)
                swap16(s, n);
            for (size_t i = 0; i < n; i++) {
                rlo = s[i] < rlo ? s[i] : rlo;
                rhi = s[i] > rhi ? s[i] : rhi;
            }
            /* physical() is monotone, so the raw extremes map to the
             * physical ones (swapped by a negative slope). */
            double a = physical(v, rlo), b = physical(v, rhi);
            lo = fmin(lo, fmin(a, b));
            hi = fmax(hi, fmax(a, b));
        } else {
            float *s = v->buf;
            if (v->swap)
                swap32(s, n);
            for (size_t i = 0; i < n; i++) {
                double x;
                if (!isfinite(s[i])) {
                    /* NaN is no data; +-Inf go to the range ends later */
                    v->scan_nan += isnan(s[i]) != 0;
                    continue;
                }
                x = physical(v, s[i]);
                lo = x < lo ? x : lo;
                hi = x > hi ? x : hi;
            }
        }
        index += (int64_t)n;
    }
    if ((rc = stream_finish(v)) < 0)
        return rc;
    if (lo == INFINITY && hi == -INFINITY)
        return bw_error(BW_EFORMAT, "%s: no finite voxel: all %lld voxels are NaN "
                        "or infinite", v->src.data_path, (long long)nvox);
    if (!isfinite(lo) || !isfinite(hi) || !isfinite(hi - lo))
        return bw_error(BW_EFORMAT, "%s: the values span [%g, %g] (after "
                        "scl_slope %g, scl_inter %g), which a double cannot "
                        "map", v->src.data_path, lo, hi, v->have_scl ? v->slope : 1.0,
                        v->have_scl ? v->inter : 0.0);
    v->lo = lo;
    v->hi = hi;
    return 0;
}

/* The table from every raw pattern of an i16, u16 or u8 input to its stored
 * value over [v->lo, v->hi] (stored u16 for i16 and u16 input, u8 for u8),
 * and which patterns fall outside that range. */
static int build_lut(struct vol *v)
{
    int n = v->src.type == BW_U8 ? 256 : 65536;
    double top = v->src.type == BW_U8 ? 255.0 : 65535.0;
    v->lut = malloc((size_t)n * sizeof *v->lut);
    v->outside = malloc((size_t)n);
    if (v->lut == NULL || v->outside == NULL)
        return bw_error(BW_ENOMEM, "%s: cannot allocate the %s table",
                        v->info.source, bw_type_name(v->src.type));
    for (int i = 0; i < n; i++) {
        double x = physical(v, v->src.type == BW_I16 ? (double)(int16_t)(uint16_t)i : i);
        v->lut[i] = map_top(v, x, top);
        v->outside[i] = x < fmin(v->lo, v->hi) || x > fmax(v->lo, v->hi);
    }
    return 0;
}

/* u8/u16 input with a range: maps n voxels in place through the table. */
static void map_in_place(struct vol *v, void *p, size_t n)
{
    int64_t out = 0;
    if (v->src.type == BW_U8) {
        uint8_t *b = p;
        for (size_t i = 0; i < n; i++) {
            out += v->outside[b[i]];
            b[i] = (uint8_t)v->lut[b[i]];
        }
    } else {
        uint16_t *b = p;
        for (size_t i = 0; i < n; i++) {
            out += v->outside[b[i]];
            b[i] = v->lut[b[i]];
        }
    }
    v->info.clamped += out;
}

/* Converts n input voxels in v->buf (already in host byte order) to out. */
static int convert(struct vol *v, size_t n, uint16_t *out, int64_t index)
{
    if (v->src.type == BW_I16) {
        const uint16_t *s = v->buf;
        int64_t outside = 0;
        for (size_t i = 0; i < n; i++) {
            outside += v->outside[s[i]];
            out[i] = v->lut[s[i]];
        }
        v->info.clamped += outside;
        return 0;
    }
    const float *s = v->buf;
    int64_t nan = 0, inf = 0;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(s[i])) {
            if (isnan(s[i])) {
                if (!v->info.nodata)  /* the first pass saw none */
                    return nan_error(v, index + (int64_t)i, s[i]);
                nan++;
                out[i] = 0;
                continue;
            }
            inf++;
        }
        out[i] = map_f32(v, physical(v, s[i]));
    }
    v->info.nan_count += nan;
    v->info.inf_count += inf;
    return 0;
}

/* ---- open ---- */

static int check_opts(const struct vol_opts *o, const char *name)
{
    if (o->have_spacing)
        for (int a = 0; a < 3; a++)
            if (!(o->spacing[a] > 0.0) || !isfinite(o->spacing[a]))
                return bw_error(BW_EARG, "%s: --spacing %g,%g,%g: every spacing "
                                "must be > 0", name, o->spacing[0], o->spacing[1],
                                o->spacing[2]);
    if (o->have_range && (!isfinite(o->range[0]) || !isfinite(o->range[1]) ||
                          !(o->range[0] < o->range[1]) ||
                          !isfinite(o->range[1] - o->range[0])))
        return bw_error(BW_EARG, "%s: --range %g,%g: need lo < hi, hi - lo finite", name,
                        o->range[0], o->range[1]);
    return 0;
}

int vol_opts_set(struct vol_opts *o, const char *opt, const char *value)
{
    double t[3];

    if (strcmp(opt, "dims") == 0) {
        if (args_triple(value, t) < 0)
            return bw_error(BW_EARG, "--dims: bad value '%s' (want X,Y,Z)", value);
        for (int i = 0; i < 3; i++) {
            if (!(t[i] >= 1 && t[i] <= 2147483648.0) || t[i] != floor(t[i]))
                return bw_error(BW_EARG, "--dims: bad value '%s' (each in 1..2^31)",
                                value);
            o->dims[i] = (int64_t)t[i];
        }
        return 0;
    }
    if (strcmp(opt, "type") == 0) {
        if (bw_type_parse(value, &o->type) < 0)
            return bw_error(BW_EARG, "--type: bad value '%s' (u8, u16, i16, f32)",
                            value);
        return 0;
    }
    if (strcmp(opt, "endian") == 0) {
        if (strcmp(value, "little") != 0 && strcmp(value, "big") != 0)
            return bw_error(BW_EARG, "--endian: bad value '%s' (little, big)", value);
        o->big_endian = strcmp(value, "big") == 0;
        return 0;
    }
    if (strcmp(opt, "spacing") == 0) {
        if (args_triple(value, t) < 0 || !(t[0] > 0) || !(t[1] > 0) || !(t[2] > 0))
            return bw_error(BW_EARG, "--spacing: bad value '%s' (want A,B,C > 0)",
                            value);
        memcpy(o->spacing, t, sizeof o->spacing);
        o->have_spacing = 1;
        return 0;
    }
    if (strcmp(opt, "range") == 0) {
        if (args_doubles(value, 2, t) < 0 || !(t[1] > t[0]) || !isfinite(t[1] - t[0]))
            return bw_error(BW_EARG, "--range: bad value '%s' (want LO,HI with "
                            "LO < HI)", value);
        o->range[0] = t[0];
        o->range[1] = t[1];
        o->have_range = 1;
        return 0;
    }
    return bw_error(BW_EARG, "--%s: not a raw-input option (dims, type, endian, "
                    "spacing, range)", opt);
}

static int open_synthetic(struct vol *v, const struct vol_opts *o)
{
    int rc;
    if ((rc = synth_parse(o->synthetic, &v->synth)) < 0 ||
        (rc = synth__slice_table(&v->synth, &v->synth_table)) < 0)
        return rc;
    v->is_synth = 1;
    for (int a = 0; a < 3; a++) {
        v->info.dims[a] = v->synth.dims[a];
        v->info.spacing[a] = 1.0;
    }
    v->info.input_type = v->synth.input_type;
    v->info.stored_type = BW_U16;
    v->info.map_lo = v->synth.map_lo;
    v->info.map_hi = v->synth.map_hi;
    v->info.format = "synthetic";
    return 0;
}

static int open_file(struct vol *v, const struct vol_opts *o)
{
    struct vol_src *d = &v->src;
    size_t tsize;
    int rc;

    switch (detect(o)) {
    case FMT_NRRD:
        rc = vol__nrrd_describe(o->path, d);
        break;
    case FMT_NIFTI:
        rc = vol__nifti_describe(o->path, d);
        break;
    case FMT_TIFF:
        rc = vol__tiff_open(o->path, d, &v->tiff);
        break;
    case FMT_DICOM: {
        char nii[VOL_PATH_MAX];
        rc = vol__dicom_convert(o->path, v->dicom_tmp, sizeof v->dicom_tmp, nii,
                                sizeof nii);
        if (rc == 0 && (rc = vol__nifti_describe(nii, d)) < 0) {
            char why[1024];
            snprintf(why, sizeof why, "%s", bw_errmsg());
            rc = bw_error(-rc, "%s: dcm2niix's NIfTI: %s", o->path, why);
        }
        d->format = "dicom";
        break;
    }
    default:
        rc = raw_describe(o, d);
        break;
    }
    if (rc < 0)
        return rc;
    tsize = bw_type_size(d->type);
    v->total = d->dims[0] * d->dims[1] * d->dims[2] * (int64_t)tsize;
    v->swap = tsize > 1 && d->type != BW_RGB8 && d->type != BW_RGBA8 &&
              d->big_endian != host_big_endian();
    v->have_scl = d->have_scl;
    v->slope = d->slope;
    v->inter = d->inter;
    for (int a = 0; a < 3; a++) {
        v->info.dims[a] = d->dims[a];
        v->info.spacing[a] = d->spacing[a];
    }
    v->info.input_type = d->type;
    v->info.format = d->format;
    v->buf = malloc(CHUNK_BYTES);
    if (v->buf == NULL)
        return bw_error(BW_ENOMEM, "%s: cannot allocate a read buffer", o->path);

    switch (d->type) {
    case BW_U8:
    case BW_U16: {
        double top = d->type == BW_U8 ? 255.0 : 65535.0;
        v->info.stored_type = d->type;
        if (o->have_range || d->have_range) {
            /* A declared valid range (12-bit data in 16 bits: 0,4095) is
             * stretched over the stored type, so the store holds what a
             * scaled copy of the data would; values outside are clamped. */
            v->lo = o->have_range ? o->range[0] : d->range[0];
            v->hi = o->have_range ? o->range[1] : d->range[1];
            v->info.have_range = 1;
            v->info.map_lo = v->lo;
            v->info.map_hi = v->hi;
            if ((rc = build_lut(v)) < 0)
                return rc;
            break;
        }
        v->info.map_lo = v->have_scl ? v->inter : 0.0;
        v->info.map_hi = v->have_scl ? v->slope * top + v->inter : top;
        v->have_scl = 0; /* stored values stay raw; scl lives in the map */
        break;
    }
    case BW_RGB8:
    case BW_RGBA8:
        /* colour: stored as rgba8, the scalar (luminance or a channel) in
         * 0..255; a NIfTI scaling would not apply to colour */
        v->info.stored_type = BW_RGBA8;
        v->info.map_lo = 0.0;
        v->info.map_hi = 255.0;
        v->have_scl = 0;
        break;
    case BW_I16:
    case BW_F32:
        v->info.stored_type = BW_U16;
        /* f32 is always read once first, for NaN even where the range is
         * declared: the value mapping depends on whether there is no data. */
        if (d->type == BW_F32 || !(o->have_range || d->have_range)) {
            if ((rc = stream_open(v)) < 0 || (rc = find_range(v)) < 0)
                return rc;
            stream_close(v);
        }
        if (o->have_range || d->have_range) {
            v->lo = o->have_range ? o->range[0] : d->range[0];
            v->hi = o->have_range ? o->range[1] : d->range[1];
            v->info.have_range = 1;
        }
        v->info.nodata = v->scan_nan > 0;
        v->info.map_lo = v->lo;
        /* A constant volume maps to stored 0; a map of width 1 (or wide
         * enough to move a value of lo's magnitude, or below lo where
         * lo + width overflows) keeps the mapping invertible and stored 0
         * at lo (to a relative 2^-40) for every consumer. */
        v->info.map_hi = v->hi;
        if (!(v->hi > v->lo)) {
            double w = fmax(1.0, ldexp(fabs(v->lo), -40));
            v->info.map_hi = v->lo + w;
            if (!isfinite(v->info.map_hi)) {
                v->info.map_hi = v->lo;
                v->info.map_lo = v->lo - w;
            }
        }
        if (v->info.nodata) {
            /* Stored 0 is no data; valid values take 1..65535, so stored 1
             * is lo and the mapping's 0 lies one step of 65534 below. */
            double w = v->info.map_hi - v->info.map_lo;
            v->info.map_lo = v->lo - w / 65534.0;
            v->info.map_hi = v->lo + w;
            if (!isfinite(v->info.map_lo) || !isfinite(v->info.map_hi))
                return bw_error(BW_EFORMAT, "%s: the values span [%g, %g], which "
                                "a mapping with a no-data value cannot hold",
                                v->src.data_path, v->lo, v->hi);
        }
        if (d->type == BW_I16 && (rc = build_lut(v)) < 0)
            return rc;
        break;
    }
    return stream_open(v);
}

struct vol *vol_open(const struct vol_opts *o)
{
    const char *name = o->synthetic ? o->synthetic : o->path;
    struct vol *v;

    if (name == NULL) {
        bw_error(BW_EARG, "volume: no input path and no synthetic spec");
        return NULL;
    }
    if (check_opts(o, name) < 0)
        return NULL;
    v = calloc(1, sizeof *v);
    if (v == NULL) {
        bw_error(BW_ENOMEM, "%s: out of memory", name);
        return NULL;
    }
    snprintf(v->info.source, sizeof v->info.source, "%s", name);
    if ((o->synthetic ? open_synthetic(v, o) : open_file(v, o)) < 0)
        goto fail;
    if (o->have_spacing)
        for (int a = 0; a < 3; a++)
            v->info.spacing[a] = o->spacing[a];
    return v;
fail:
    vol_close(v);
    return NULL;
}

const struct vol_info *vol_info(const struct vol *v)
{
    return &v->info;
}

int vol_read_slices(struct vol *v, int64_t n, void *out)
{
    int64_t nx = v->info.dims[0], ny = v->info.dims[1], nz = v->info.dims[2];
    size_t slice = (size_t)(nx * ny);
    size_t tsize = bw_type_size(v->src.type);
    int64_t index, left;
    int rc;

    if (n < 0 || n > nz - v->next_z)
        return bw_error(BW_ERANGE, "%s: read past the last slice: slices "
                        "%lld..%lld of %lld requested", v->info.source,
                        (long long)v->next_z, (long long)(v->next_z + n - 1),
                        (long long)nz);
    if (v->is_synth) {
        for (int64_t k = 0; k < n; k++)
            synth__fill_slice(&v->synth, v->synth_table, v->next_z + k,
                              (uint16_t *)out + (size_t)k * slice);
        v->next_z += n;
        return 0;
    }
    if (v->f == NULL && v->gz == NULL && v->tiff == NULL)
        return bw_error(BW_EIO, "%s: reading stopped after an earlier error",
                        v->info.source);

    index = v->next_z * nx * ny;
    left = n * nx * ny;
    if (v->src.type == BW_RGB8) {
        /* rgb -> rgba: read into the back three quarters of out, then
         * spread forward (each voxel moves to a position at or below where
         * it was read, so nothing is overwritten before it is moved). */
        unsigned char *o = out, *in = o + (size_t)left;
        if ((rc = stream_read(v, in, (size_t)left * 3)) < 0)
            goto fail;
        for (int64_t i = 0; i < left; i++) {
            unsigned char r = in[3 * i], g = in[3 * i + 1], b = in[3 * i + 2];
            o[4 * i] = r;
            o[4 * i + 1] = g;
            o[4 * i + 2] = b;
            o[4 * i + 3] = 255;
        }
    } else if (v->src.type == BW_U8 || v->src.type == BW_U16 || v->src.type == BW_RGBA8) {
        /* Stored type = input type: read straight into out. */
        if ((rc = stream_read(v, out, (size_t)left * tsize)) < 0)
            goto fail;
        if (v->swap)
            swap16(out, (size_t)left);
        if (v->lut)
            map_in_place(v, out, (size_t)left);
    } else {
        size_t per = CHUNK_BYTES / tsize;
        uint16_t *dst = out;
        while (left > 0) {
            size_t m = (size_t)left < per ? (size_t)left : per;
            if ((rc = stream_read(v, v->buf, m * tsize)) < 0)
                goto fail;
            if (v->swap)
                (tsize == 2 ? swap16 : swap32)(v->buf, m);
            if ((rc = convert(v, m, dst, index)) < 0)
                goto fail;
            dst += m;
            index += (int64_t)m;
            left -= (int64_t)m;
        }
    }
    v->next_z += n;
    if (v->next_z == nz && (rc = stream_finish(v)) < 0)
        goto fail;
    return 0;
fail:
    stream_close(v);
    return rc;
}

void vol_close(struct vol *v)
{
    if (v == NULL)
        return;
    stream_close(v);
    vol__tiff_close(v->tiff);
    vol__dicom_cleanup(v->dicom_tmp);
    free(v->synth_table);
    free(v->lut);
    free(v->outside);
    free(v->buf);
    free(v);
}
