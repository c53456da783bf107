/*
 * volume.h - streaming readers for input volumes: raw, NRRD (.nrrd/.nhdr,
 * raw and gzip encodings), NIfTI-1 and -2 (.nii/.nii.gz), grey TIFF (one multi-page
 * file or a folder of slices), a folder of DICOM slices (converted by
 * dcm2niix into a temporary NIfTI, removed at vol_close), and synthetic
 * volumes.
 *
 * A reader delivers z-slices in order, already converted to the stored type:
 * u8 stays u8, u16 stays u16; i16 and f32 are mapped linearly to u16 over the
 * input's [min, max] (found by a first streaming pass) or over a declared
 * range (--range, or NRRD's min/max fields), which on u8/u16 input is
 * stretched over 0..255/65535 (values outside it clamped and counted).
 * f32 NaN is no data: when the input has any, stored 0 is reserved for it
 * and the valid values take 1..65535; +-Inf are mapped to the range ends.
 * NIfTI scl_slope/scl_inter (slope != 0) is folded into the recorded value
 * mapping, never into the stored values of u8/u16 input.  Memory use is a few
 * slices, whatever the volume size.
 */
#ifndef VOLUME_H
#define VOLUME_H

#include "bw.h"
#include <stdint.h>

struct vol_opts {
    const char *path;         /* input file (or folder of TIFF slices);
                                 NULL when synthetic is set */
    const char *synthetic;    /* "gradient:N", "marschner-lobb:X,Y,Z", ... */
    /* raw input only (ignored for NRRD/NIfTI, which carry their own): */
    int64_t dims[3];          /* required for raw */
    enum bw_type type;        /* required for raw (0 = not given) */
    int big_endian;           /* raw: 1 for --endian big */
    /* any input: */
    int have_spacing;         /* --spacing overrides the file's */
    double spacing[3];
    int have_range;           /* --range lo,hi: the input values mapped to
                                 stored 0 and stored max (any input; on
                                 u8/u16 input, e.g. 12-bit data in 16 bits,
                                 the range is stretched over the stored
                                 type, as in a scaled copy) */
    double range[2];
};

/* Parses the value of one raw-input option into *o (prep's command line):
 * opt is "dims" (X,Y,Z, whole numbers in 1..2^31), "type" (u8, u16, i16, f32
 * or an alias of bw_type_parse), "endian" (little, big), "spacing" (A,B,C,
 * each > 0; sets have_spacing) or "range" (LO,HI finite with LO < HI; sets
 * have_range).  0, or -BW_EARG with a message naming --opt and the value
 * (*o may then be partly written). */
int vol_opts_set(struct vol_opts *o, const char *opt, const char *value);

struct vol_info {
    int64_t dims[3];
    double spacing[3];        /* 1,1,1 when the input has none */
    enum bw_type input_type;  /* as in the file */
    enum bw_type stored_type; /* BW_U8 or BW_U16 */
    /* input = map_lo + stored / stored_max * (map_hi - map_lo) */
    double map_lo, map_hi;
    const char *format;       /* "raw", "nrrd", "nifti", "tiff", "dicom",
                                 "synthetic" */
    int have_range;           /* the mapping is a declared range (--range,
                                 or the header's: NRRD min/max) */
    int64_t clamped;          /* voxels read so far that lay outside the
                                 declared range and were clamped to it */
    int nodata;               /* f32 input with NaN: stored 0 is no data,
                                 valid values are stored 1..65535 and
                                 map_lo is the (unused) value of stored 0 */
    int64_t nan_count;        /* NaN voxels read so far (stored 0) */
    int64_t inf_count;        /* +-Inf voxels read so far (at the range ends) */
    char source[512];         /* the path, or the synthetic spec */
};

struct vol;

/* Opens and validates the input.  Any problem -- missing file, wrong magic,
 * truncated header or data, dims of 0, sizes that overflow, a type that does
 * not match the data size, a gzip error, a missing detached data file --
 * gives NULL and one recorded message naming the file, the field and the
 * value.  For i16/f32 input without a range it reads the data once to find
 * min/max (a truncated or corrupt data section is reported here). */
struct vol *vol_open(const struct vol_opts *o);
const struct vol_info *vol_info(const struct vol *v);
/* Reads the next n z-slices (nx*ny*n voxels of the stored type, x fastest)
 * into out.  0, or -BW_E* with the message (truncation, gzip error). */
int vol_read_slices(struct vol *v, int64_t n, void *out);
void vol_close(struct vol *v);

#endif
