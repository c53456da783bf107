/*
 * readers.h - internal to the volume readers (volume.c, nrrd.c, nifti.c, tiff.c,
 * synthetic.c); not part of any public contract.
 *
 * Every file format reduces to one description, struct vol_src: the grid,
 * the voxel type and byte order as stored, and where the voxels lie -- either
 * plain bytes at a file offset, or a gzip stream that starts at a file offset
 * and holds `skip` bytes before the voxels.  volume.c alone opens data
 * streams, converts values and delivers slices, so each format reader only
 * parses and validates its header.
 */
#ifndef READERS_H
#define READERS_H

#include "bw.h"
#include "synthetic.h"
#include <stdint.h>

#define VOL_PATH_MAX 4096

struct vol_src {
    const char *format;        /* "raw", "nrrd", "nifti" */
    int64_t dims[3];
    double spacing[3];         /* 1,1,1 when the file has none */
    enum bw_type type;         /* the voxel type in the file */
    int big_endian;            /* byte order of multi-byte voxels */
    char data_path[VOL_PATH_MAX]; /* the file that holds the voxels */
    int gzip;                  /* voxels are inside a gzip stream */
    int64_t offset;            /* file offset of the voxels, or of the
                                  gzip stream when gzip is set */
    int64_t skip;              /* gzip: decompressed bytes before the voxels */
    int have_scl;              /* NIfTI scl_slope/scl_inter apply */
    double slope, inter;       /* physical = slope * stored + inter */
    int have_range;            /* the header declares the valid range of the
                                  (physical) values, e.g. NRRD min/max */
    double range[2];
};

/* Parses and validates the NRRD header at path (attached .nrrd or detached
 * .nhdr) into *d, checking that a raw data section is long enough.  0, or
 * -BW_E* with one message naming path, the field and the value. */
int vol__nrrd_describe(const char *path, struct vol_src *d);

/* Parses and validates the NIfTI-1 or NIfTI-2 header of path (.nii or
 * .nii.gz, either byte order) into *d.
 * 0, or -BW_E* with one message. */
int vol__nifti_describe(const char *path, struct vol_src *d);

/* 1 when the n bytes at hdr look like a NIfTI-1 header (n >= 348) or a
 * NIfTI-2 one (n >= 12; sizeof_hdr 540 and its magic) (either byte
 * order, single-file or pair magic), else 0. */
int vol__nifti_sniff(const unsigned char *hdr, size_t n);

/* TIFF (tiff.c).  Unlike the formats above its voxels are not plain bytes
 * at an offset, so volume.c reads them through this stream instead of a
 * FILE: vol__tiff_open checks every page's tags (sizes and sample types
 * alike; grey or 8-bit RGB(A)) and fills *d (format "tiff", dims, spacing, type, host
 * byte order, data_path = path); *t, owned by the caller and freed with
 * vol__tiff_close, then yields the voxels, slice after slice, as bytes.
 * Each returns 0, or -BW_E* with one message naming the file, the page and
 * the field; after a failed read every later read fails until a rewind. */
struct vol__tiff;
/* 1 when path is named .tif/.tiff; 2 when it is a folder or a file that
 * starts with a TIFF or BigTIFF header; else 0. */
int vol__tiff_sniff(const char *path);
int vol__tiff_open(const char *path, struct vol_src *d, struct vol__tiff **t);
/* Back to the first voxel. */
int vol__tiff_rewind(struct vol__tiff *t);
/* The next n bytes of voxels into buf (decoding pages as needed). */
int vol__tiff_read(struct vol__tiff *t, void *buf, size_t n);
void vol__tiff_close(struct vol__tiff *t);
/* The folder order: digit runs compare as numbers (z2 < z10); <0, 0, >0. */
int vol__tiff_natural_cmp(const char *a, const char *b);

/* DICOM (dicom.c), through dcm2niix.  vol__dicom_sniff: 1 when path is a
 * folder holding a DICOM file (preamble "DICM" at byte 128).
 * vol__dicom_convert makes a private temporary directory (its path in
 * tmpdir, "" if none was made) and runs dcm2niix on the folder into it;
 * *nii is then the one uncompressed NIfTI it wrote.  0, or -BW_E* with one
 * message naming the folder: dcm2niix missing (what to install), failing
 * (its last line), or making no volume or several.  Whatever it returns,
 * vol__dicom_cleanup(tmpdir) removes the directory and what is in it. */
int vol__dicom_sniff(const char *path);
int vol__dicom_convert(const char *folder, char *tmpdir, size_t tmpdir_n, char *nii,
                       size_t nii_n);
void vol__dicom_cleanup(const char *tmpdir);

/* The size of the regular file at path in *size.  0, or -BW_EIO with a
 * message ("cannot open: ...", "not a regular file"). */
int vol__file_size(const char *path, int64_t *size);

/* a * b (both >= 0) into *out; -BW_ERANGE without a message on overflow. */
int vol__mul_i64(int64_t a, int64_t b, int64_t *out);

/* Slice generation for synthetic sources, bit-identical to synth_voxel.
 * synth__slice_table allocates the per-(x,y) table that makes Marschner-Lobb
 * slices cheap: *table is set to NULL when the kind needs none or the slice
 * is too large to tabulate (slices are then evaluated voxel by voxel).
 * 0, or -BW_ENOMEM with a message.  Free the table with free(). */
int synth__slice_table(const struct synth *s, double **table);
/* Writes the nx*ny stored values of slice k (x fastest) into out. */
void synth__fill_slice(const struct synth *s, const double *table, int64_t k,
                       uint16_t *out);

#endif
