/*
 * nifti.c - the NIfTI-1 and NIfTI-2 single-file reader (.nii, .nii.gz).
 *
 * The 348-byte header, at the byte offsets of the NIfTI-1 definition
 * (nifti1.h); the fields we use:
 *
 *     0  int32   sizeof_hdr   348 (byte-swapped: the file is big-endian)
 *    40  int16   dim[8]       dim[0] = rank, dim[1..3] = x, y, z
 *    70  int16   datatype     2 uint8, 4 int16, 16 float32, 512 uint16
 *    72  int16   bitpix       8, 16, 32, 16 (must match datatype)
 *    76  float   pixdim[8]    pixdim[1..3] = voxel spacing
 *   108  float   vox_offset   where the voxels start (>= 352)
 *   112  float   scl_slope    physical = scl_slope * stored + scl_inter,
 *   116  float   scl_inter      applied when the slope is finite and != 0
 *   344  char    magic[4]     "n+1\0" (one file); "ni1\0" is a .hdr/.img pair
 *
 * NIfTI-2 (nifti2.h) has the same fields, wider and moved, in 540 bytes:
 *
 *     0  int32   sizeof_hdr   540
 *     4  char    magic[8]     "n+2\0\r\n\032\n" (one file); "ni2..." a pair
 *    12  int16   datatype,  14 int16 bitpix
 *    16  int64   dim[8]
 *   104  double  pixdim[8]
 *   168  int64   vox_offset   (>= 544)
 *   176  double  scl_slope,  184 double scl_inter
 *
 * Both are decoded into one struct hdr and validated by the same code, so
 * a NIfTI-2 file is held to exactly the NIfTI-1 rules (dims in 1..2^31).
 *
 * The header is read through zlib's gzread, which reads a plain file as is,
 * so .nii and .nii.gz take one path; the data is then described as plain
 * bytes at vox_offset or as a gzip stream holding vox_offset bytes before
 * the voxels.
 */
#define _POSIX_C_SOURCE 200809L
#include "readers.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <zlib.h>

#define NIFTI1_HDR 348
#define NIFTI2_HDR 540
#define DIM_MAX 2147483648.0    /* the project's limit on one axis */

static const struct { int datatype, bitpix; enum bw_type t; } datatypes[] = {
    {2, 8, BW_U8}, {4, 16, BW_I16}, {16, 32, BW_F32}, {512, 16, BW_U16},
};

/* The fields we use, whichever version the file is. */
struct hdr {
    int version;                /* 1 or 2 */
    int big;
    int64_t dim[8];
    double pixdim[8];
    int datatype, bitpix;
    double vox_offset;          /* NIfTI-1 stores a float, NIfTI-2 an int64 */
    double slope, inter;
};

static uint32_t get32(const unsigned char *p, int big)
{
    if (big)
        return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
    return (uint32_t)p[3] << 24 | (uint32_t)p[2] << 16 | (uint32_t)p[1] << 8 | p[0];
}

static uint64_t get64(const unsigned char *p, int big)
{
    uint64_t a = get32(p, big), b = get32(p + 4, big);
    return big ? a << 32 | b : b << 32 | a;
}

static int16_t get16(const unsigned char *p, int big)
{
    return (int16_t)(big ? (p[0] << 8 | p[1]) : (p[1] << 8 | p[0]));
}

static float getf(const unsigned char *p, int big)
{
    uint32_t u = get32(p, big);
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

static double getd(const unsigned char *p, int big)
{
    uint64_t u = get64(p, big);
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

/* sizeof_hdr: *version 1 or 2 and *big 0/1; -1 when it is neither 348 nor
 * 540 in either byte order. */
static int byte_order(const unsigned char *hdr, int *version, int *big)
{
    for (int b = 0; b < 2; b++) {
        uint32_t n = get32(hdr, b);
        if (n == NIFTI1_HDR || n == NIFTI2_HDR) {
            *version = n == NIFTI1_HDR ? 1 : 2;
            *big = b;
            return 0;
        }
    }
    return -1;
}

static const unsigned char magic2[8] = {'n', '+', '2', 0, '\r', '\n', 032, '\n'};
static const unsigned char pair2[8] = {'n', 'i', '2', 0, '\r', '\n', 032, '\n'};

int vol__nifti_sniff(const unsigned char *hdr, size_t n)
{
    int version, big;
    if (n < 12 || byte_order(hdr, &version, &big) < 0)
        return 0;
    if (version == 2)
        return memcmp(hdr + 4, magic2, 8) == 0 || memcmp(hdr + 4, pair2, 8) == 0;
    if (n < NIFTI1_HDR)
        return 0;
    return memcmp(hdr + 344, "n+1", 4) == 0 || memcmp(hdr + 344, "ni1", 4) == 0;
}

/* Reads up to n header bytes into hdr (*got of them). */
static int read_header(const char *path, unsigned char *hdr, int n, int *got,
                       int *is_gzip)
{
    unsigned char magic[2] = {0, 0};
    FILE *f;
    gzFile gz;
    int r, err = Z_OK;

    f = fopen(path, "rb");
    if (f == NULL)
        return bw_error(BW_EIO, "%s: cannot open: %s", path, strerror(errno));
    *is_gzip = fread(magic, 1, 2, f) == 2 && magic[0] == 0x1f && magic[1] == 0x8b;
    fclose(f);
    gz = gzopen(path, "rb");
    if (gz == NULL)
        return bw_error(BW_EIO, "%s: cannot open: %s", path, strerror(errno));
    r = gzread(gz, hdr, (unsigned)n);
    gzerror(gz, &err);
    if (r < 0 || err != Z_OK) {
        const char *msg = gzerror(gz, &err), *colon;
        if ((colon = strrchr(msg, ':')) != NULL && colon[1] == ' ')
            msg = colon + 2; /* zlib prefixes the path */
        r = bw_error(BW_EFORMAT, "%s: gzip error: %s", path,
                     err == Z_ERRNO ? strerror(errno) : msg);
        gzclose(gz);
        return r;
    }
    gzclose(gz);
    *got = r;
    return 0;
}

/* Decodes the header bytes (got of them) into *h. */
static int decode(const char *path, const unsigned char *b, int got, struct hdr *h)
{
    if (got < NIFTI1_HDR && !(got >= 4 && byte_order(b, &h->version, &h->big) == 0 &&
                              h->version == 2))
        return bw_error(BW_EFORMAT, "%s: truncated header: %d of %d bytes", path,
                        got, NIFTI1_HDR);
    if (byte_order(b, &h->version, &h->big) < 0)
        return bw_error(BW_EFORMAT, "%s: field 'sizeof_hdr': bad value %u "
                        "(expected 348 for NIfTI-1 or 540 for NIfTI-2)", path,
                        (unsigned)get32(b, 0));
    if (h->version == 1) {
        if (memcmp(b + 344, "ni1", 4) == 0)
            return bw_error(BW_EFORMAT, "%s: magic 'ni1': .hdr/.img pairs are not "
                            "supported (convert to a single .nii)", path);
        if (memcmp(b + 344, "n+1", 4) != 0)
            return bw_error(BW_EFORMAT, "%s: bad magic (expected 'n+1')", path);
        for (int a = 0; a < 8; a++) {
            h->dim[a] = get16(b + 40 + 2 * a, h->big);
            h->pixdim[a] = getf(b + 76 + 4 * a, h->big);
        }
        h->datatype = get16(b + 70, h->big);
        h->bitpix = get16(b + 72, h->big);
        h->vox_offset = getf(b + 108, h->big);
        h->slope = getf(b + 112, h->big);
        h->inter = getf(b + 116, h->big);
        return 0;
    }
    if (got < NIFTI2_HDR)
        return bw_error(BW_EFORMAT, "%s: truncated header: %d of %d bytes (NIfTI-2)",
                        path, got, NIFTI2_HDR);
    if (memcmp(b + 4, pair2, 8) == 0)
        return bw_error(BW_EFORMAT, "%s: magic 'ni2': .hdr/.img pairs are not "
                        "supported (convert to a single .nii)", path);
    if (memcmp(b + 4, magic2, 8) != 0)
        return bw_error(BW_EFORMAT, "%s: bad magic (expected 'n+2' and "
                        "\\r\\n\\032\\n, NIfTI-2)", path);
    for (int a = 0; a < 8; a++) {
        h->dim[a] = (int64_t)get64(b + 16 + 8 * a, h->big);
        h->pixdim[a] = getd(b + 104 + 8 * a, h->big);
    }
    h->datatype = get16(b + 12, h->big);
    h->bitpix = get16(b + 14, h->big);
    {
        int64_t off = (int64_t)get64(b + 168, h->big);
        h->vox_offset = off < 0 ? -1.0 : (double)off;
    }
    h->slope = getd(b + 176, h->big);
    h->inter = getd(b + 184, h->big);
    return 0;
}

int vol__nifti_describe(const char *path, struct vol_src *d)
{
    unsigned char buf[NIFTI2_HDR];
    struct hdr h;
    int is_gzip = 0, rc, got = 0;
    int64_t rank;
    size_t tsize;
    int64_t needed = 1, offset, fsize, min_offset;

    memset(d, 0, sizeof *d);
    memset(&h, 0, sizeof h);
    d->format = "nifti";
    if ((rc = read_header(path, buf, NIFTI2_HDR, &got, &is_gzip)) < 0 ||
        (rc = decode(path, buf, got, &h)) < 0)
        return rc;
    min_offset = h.version == 1 ? 352 : 544;

    rank = h.dim[0];
    if (rank < 3 || rank > 7)
        return bw_error(BW_EFORMAT, "%s: field 'dim[0]': unsupported value %lld "
                        "(3, or 4/5 with dim[4..] = 1)", path, (long long)rank);
    for (int a = 4; a <= rank; a++)
        if (h.dim[a] != 1)
            return bw_error(BW_EFORMAT, "%s: field 'dim[%d]': unsupported value "
                            "%lld (only one volume: dim[4..] must be 1)", path, a,
                            (long long)h.dim[a]);
    for (int a = 0; a < 3; a++) {
        int64_t n = h.dim[a + 1];
        double sp = h.pixdim[a + 1];
        if (n < 1 || (double)n > DIM_MAX)
            return bw_error(BW_EFORMAT, "%s: field 'dim[%d]': bad value %lld (must "
                            "be in 1..2^31)", path, a + 1, (long long)n);
        d->dims[a] = n;
        d->spacing[a] = !isfinite(sp) || sp == 0.0 ? 1.0 : fabs(sp);
        if (vol__mul_i64(needed, n, &needed) < 0)
            return bw_error(BW_ERANGE, "%s: field 'dim': %lldx%lldx%lld overflows a "
                            "64-bit byte count", path, (long long)h.dim[1],
                            (long long)h.dim[2], (long long)h.dim[3]);
    }

    d->type = 0;
    for (size_t i = 0; i < sizeof datatypes / sizeof datatypes[0]; i++)
        if (datatypes[i].datatype == h.datatype) {
            if (datatypes[i].bitpix != h.bitpix)
                return bw_error(BW_EFORMAT, "%s: field 'bitpix': bad value %d "
                                "(datatype %d needs %d)", path, h.bitpix, h.datatype,
                                datatypes[i].bitpix);
            d->type = datatypes[i].t;
        }
    if (d->type == 0)
        return bw_error(BW_EFORMAT, "%s: field 'datatype': unsupported value %d "
                        "(2 uint8, 4 int16, 16 float32, 512 uint16)", path, h.datatype);
    tsize = bw_type_size(d->type);
    if (vol__mul_i64(needed, (int64_t)tsize, &needed) < 0)
        return bw_error(BW_ERANGE, "%s: field 'dim': %lldx%lldx%lld %s overflows a "
                        "64-bit byte count", path, (long long)h.dim[1],
                        (long long)h.dim[2], (long long)h.dim[3], bw_type_name(d->type));
    d->big_endian = h.big;

    if (!(h.vox_offset >= (double)min_offset) || h.vox_offset > 1e15 ||
        h.vox_offset != floor(h.vox_offset))
        return bw_error(BW_EFORMAT, "%s: field 'vox_offset': bad value %g "
                        "(must be a whole number >= %lld)", path, h.vox_offset,
                        (long long)min_offset);
    offset = (int64_t)h.vox_offset;

    if (isfinite(h.slope) && h.slope != 0.0) {
        /* The physical values of the type's whole range must stay finite
         * and apart (their span too), or the store's value mapping is
         * empty; float data is checked against its own min/max later. */
        static const double range[][2] = {
            [BW_U8] = {0, 255}, [BW_U16] = {0, 65535}, [BW_I16] = {-32768, 32767}};
        d->have_scl = 1;
        d->slope = h.slope;
        d->inter = isfinite(h.inter) ? h.inter : 0.0;
        if (d->type != BW_F32) {
            double a = d->slope * range[d->type][0] + d->inter;
            double b = d->slope * range[d->type][1] + d->inter;
            if (!isfinite(a) || !isfinite(b) || !isfinite(b - a) || a == b)
                return bw_error(BW_EFORMAT, "%s: fields 'scl_slope' %g and "
                                "'scl_inter' %g: they map the %s range [%g, %g] "
                                "to [%g, %g], which is %s", path, d->slope,
                                d->inter, bw_type_name(d->type),
                                range[d->type][0], range[d->type][1], a, b,
                                a == b ? "one value" : "not finite");
        }
    }

    snprintf(d->data_path, sizeof d->data_path, "%s", path);
    if (is_gzip) {
        d->gzip = 1;
        d->offset = 0;
        d->skip = offset;
        return 0;
    }
    if ((rc = vol__file_size(path, &fsize)) < 0)
        return rc;
    if (fsize < offset || fsize - offset < needed)
        return bw_error(BW_EFORMAT, "%s: truncated: data needs %lld bytes after "
                        "offset %lld, file has %lld", path, (long long)needed,
                        (long long)offset, (long long)fsize);
    d->offset = offset;
    return 0;
}
