/*
 * nifti.c - the NIfTI-1 single-file reader (.nii, .nii.gz).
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

#define NIFTI_HDR 348

static const struct { int datatype, bitpix; enum bw_type t; } datatypes[] = {
    {2, 8, BW_U8}, {4, 16, BW_I16}, {16, 32, BW_F32}, {512, 16, BW_U16},
};

static uint32_t get32(const unsigned char *p, int big)
{
    if (big)
        return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
    return (uint32_t)p[3] << 24 | (uint32_t)p[2] << 16 | (uint32_t)p[1] << 8 | p[0];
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

/* 0 little-endian, 1 big-endian, -1 when sizeof_hdr is not 348. */
static int byte_order(const unsigned char *hdr)
{
    if (get32(hdr, 0) == NIFTI_HDR)
        return 0;
    if (get32(hdr, 1) == NIFTI_HDR)
        return 1;
    return -1;
}

int vol__nifti_sniff(const unsigned char *hdr, size_t n)
{
    if (n < NIFTI_HDR || byte_order(hdr) < 0)
        return 0;
    return memcmp(hdr + 344, "n+1", 4) == 0 || memcmp(hdr + 344, "ni1", 4) == 0;
}

static int read_header(const char *path, unsigned char *hdr, int *is_gzip)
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
    r = gzread(gz, hdr, NIFTI_HDR);
    if (r < NIFTI_HDR) {
        const char *msg = gzerror(gz, &err), *colon;
        if ((colon = strrchr(msg, ':')) != NULL && colon[1] == ' ')
            msg = colon + 2; /* zlib prefixes the path */
        if (r < 0 || err != Z_OK)
            r = bw_error(BW_EFORMAT, "%s: gzip error: %s", path,
                         err == Z_ERRNO ? strerror(errno) : msg);
        else
            r = bw_error(BW_EFORMAT, "%s: truncated header: %d of %d bytes",
                         path, r, NIFTI_HDR);
        gzclose(gz);
        return r;
    }
    gzclose(gz);
    return 0;
}

int vol__nifti_describe(const char *path, struct vol_src *d)
{
    unsigned char hdr[NIFTI_HDR];
    int big, is_gzip = 0, rc, rank, datatype, bitpix;
    size_t tsize;
    int64_t needed = 1, offset, fsize;
    double vox_offset;
    float slope, inter;

    memset(d, 0, sizeof *d);
    d->format = "nifti";
    if ((rc = read_header(path, hdr, &is_gzip)) < 0)
        return rc;
    big = byte_order(hdr);
    if (big < 0)
        return bw_error(BW_EFORMAT, "%s: field 'sizeof_hdr': bad value %u "
                        "(expected 348; NIfTI-2 is not supported)", path,
                        (unsigned)get32(hdr, 0));
    if (memcmp(hdr + 344, "ni1", 4) == 0)
        return bw_error(BW_EFORMAT, "%s: magic 'ni1': .hdr/.img pairs are not "
                        "supported (convert to a single .nii)", path);
    if (memcmp(hdr + 344, "n+1", 4) != 0)
        return bw_error(BW_EFORMAT, "%s: bad magic (expected 'n+1')", path);

    rank = get16(hdr + 40, big);
    if (rank < 3 || rank > 7)
        return bw_error(BW_EFORMAT, "%s: field 'dim[0]': unsupported value %d "
                        "(3, or 4/5 with dim[4..] = 1)", path, rank);
    for (int a = 4; a <= rank; a++)
        if (get16(hdr + 40 + 2 * a, big) != 1)
            return bw_error(BW_EFORMAT, "%s: field 'dim[%d]': unsupported value "
                            "%d (only one volume: dim[4..] must be 1)", path, a,
                            get16(hdr + 40 + 2 * a, big));
    for (int a = 0; a < 3; a++) {
        int n = get16(hdr + 42 + 2 * a, big);
        double s = getf(hdr + 80 + 4 * a, big);
        if (n < 1)
            return bw_error(BW_EFORMAT, "%s: field 'dim[%d]': bad value %d (must "
                            "be >= 1)", path, a + 1, n);
        d->dims[a] = n;
        d->spacing[a] = !isfinite(s) || s == 0.0 ? 1.0 : fabs(s);
        needed *= n;
    }

    datatype = get16(hdr + 70, big);
    bitpix = get16(hdr + 72, big);
    d->type = 0;
    for (size_t i = 0; i < sizeof datatypes / sizeof datatypes[0]; i++)
        if (datatypes[i].datatype == datatype) {
            if (datatypes[i].bitpix != bitpix)
                return bw_error(BW_EFORMAT, "%s: field 'bitpix': bad value %d "
                                "(datatype %d needs %d)", path, bitpix, datatype,
                                datatypes[i].bitpix);
            d->type = datatypes[i].t;
        }
    if (d->type == 0)
        return bw_error(BW_EFORMAT, "%s: field 'datatype': unsupported value %d "
                        "(2 uint8, 4 int16, 16 float32, 512 uint16)", path, datatype);
    tsize = bw_type_size(d->type);
    needed *= (int64_t)tsize; /* < 2^15^3 * 4: no overflow */
    d->big_endian = big;

    vox_offset = getf(hdr + 108, big);
    if (!(vox_offset >= 352.0) || vox_offset > 1e15 || vox_offset != floor(vox_offset))
        return bw_error(BW_EFORMAT, "%s: field 'vox_offset': bad value %g "
                        "(must be a whole number >= 352)", path, vox_offset);
    offset = (int64_t)vox_offset;

    slope = getf(hdr + 112, big);
    inter = getf(hdr + 116, big);
    if (isfinite(slope) && slope != 0.0f) {
        /* The physical values of the type's whole range must stay finite
         * and apart (their span too), or the store's value mapping is
         * empty; float data is checked against its own min/max later. */
        static const double range[][2] = {
            [BW_U8] = {0, 255}, [BW_U16] = {0, 65535}, [BW_I16] = {-32768, 32767}};
        d->have_scl = 1;
        d->slope = slope;
        d->inter = isfinite(inter) ? inter : 0.0;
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
