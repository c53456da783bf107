/*
 * test_volume.c - the input readers: raw, NRRD (attached, gzip, detached),
 * NIfTI-1 (.nii, .nii.gz, either byte order), value mapping, and a table of
 * malformed inputs that must each be refused with one precise message.
 *
 * Every file is written here, byte by byte, into a mkdtemp directory and read
 * back; expected stored values are computed from the values written.
 */
#define _XOPEN_SOURCE 700
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "volume.h"

#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

static char dir[64];

#define NX 7
#define NY 300
#define NZ 5
#define NVOX (NX * NY * NZ)

/* ---- scratch files ---- */

static void tpath(char *out, size_t n, const char *name)
{
    snprintf(out, n, "%s/%s", dir, name);
}

static void write_file(const char *path, const void *a, size_t na,
                       const void *b, size_t nb)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    if (na)
        assert_int_equal(fwrite(a, 1, na, f), na);
    if (nb)
        assert_int_equal(fwrite(b, 1, nb, f), nb);
    assert_int_equal(fclose(f), 0);
}

/* plain bytes (a header, may be empty), then data as one gzip member,
 * compressed at zlib level `level` (0: stored blocks, -1: default). */
static void write_gz_level(const char *path, const void *plain, size_t np,
                           const void *data, size_t nd, int level)
{
    char mode[8];
    gzFile gz;
    write_file(path, plain, np, NULL, 0);
    snprintf(mode, sizeof mode, level < 0 ? "ab" : "ab%d", level);
    gz = gzopen(path, mode);
    assert_non_null(gz);
    if (nd)
        assert_int_equal(gzwrite(gz, data, (unsigned)nd), (int)nd);
    assert_int_equal(gzclose(gz), Z_OK);
}

static void write_gz(const char *path, const void *plain, size_t np,
                     const void *data, size_t nd)
{
    write_gz_level(path, plain, np, data, nd, -1);
}

static long file_len(const char *path)
{
    struct stat st;
    assert_int_equal(stat(path, &st), 0);
    return (long)st.st_size;
}

/* Values of tsize bytes (host order) as little- or big-endian bytes. */
static unsigned char *encode(const void *vals, size_t n, size_t tsize, int big)
{
    unsigned char *out = malloc(n * tsize + 1);
    const unsigned char *in = vals;
    uint16_t one = 1;
    int host_big = *(unsigned char *)&one == 0;
    assert_non_null(out);
    for (size_t i = 0; i < n; i++)
        for (size_t b = 0; b < tsize; b++)
            out[i * tsize + b] = in[i * tsize + (big == host_big ? b : tsize - 1 - b)];
    return out;
}

/* ---- reading ---- */

enum { OK = 0, AT_OPEN = 1, AT_READ = 2, AT_EITHER = 3 };

/* Opens o and reads every slice in batches of `batch` into *data (malloc'd,
 * stored type); OK, AT_OPEN or AT_READ for where it failed. */
static int read_volume(const struct vol_opts *o, int64_t batch, void **data,
                       struct vol_info *info)
{
    struct vol *v;
    size_t slice, ssize;
    unsigned char *buf;
    int64_t z = 0;

    *data = NULL;
    bw_errclear();
    v = vol_open(o);
    if (v == NULL)
        return AT_OPEN;
    *info = *vol_info(v);
    ssize = bw_type_size(info->stored_type);
    slice = (size_t)(info->dims[0] * info->dims[1]) * ssize;
    buf = malloc(slice * (size_t)info->dims[2]);
    assert_non_null(buf);
    while (z < info->dims[2]) {
        int64_t n = batch < info->dims[2] - z ? batch : info->dims[2] - z;
        if (vol_read_slices(v, n, buf + (size_t)z * slice) < 0) {
            vol_close(v);
            free(buf);
            return AT_READ;
        }
        z += n;
    }
    /* Reading past the last slice is an error. */
    assert_true(vol_read_slices(v, 1, buf) < 0);
    assert_non_null(strstr(bw_errmsg(), "past the last slice"));
    vol_close(v);
    *data = buf;
    return OK;
}

static void check_dims(const struct vol_info *info, int64_t x, int64_t y, int64_t z)
{
    assert_int_equal(info->dims[0], x);
    assert_int_equal(info->dims[1], y);
    assert_int_equal(info->dims[2], z);
}

static void check_spacing(const struct vol_info *info, double x, double y, double z)
{
    assert_true(fabs(info->spacing[0] - x) < 1e-6);
    assert_true(fabs(info->spacing[1] - y) < 1e-6);
    assert_true(fabs(info->spacing[2] - z) < 1e-6);
}

/* ---- value patterns (a full period of each, min and max included) ---- */

static uint8_t pat_u8(size_t i) { return (uint8_t)(i * 7 + 3); }
static uint16_t pat_u16(size_t i) { return (uint16_t)(i * 40503u + 17u); }
/* -100..155, each value once per 256 voxels (37 is odd). */
static int16_t pat_i16(size_t i) { return (int16_t)(-100 + (int)(i * 37 % 256)); }

/* The stored value of an i16 in [-100, 155] mapped over its own min/max. */
static uint16_t i16_expect(int16_t v) { return (uint16_t)((v + 100) * 257); }

/* Integers spanning the whole of [-32768, 32767] (first two voxels). */
static float pat_f32_int(size_t i)
{
    if (i < 2)
        return i == 0 ? -32768.0f : 32767.0f;
    return (float)((int)(i * 40503u % 65536u) - 32768);
}

static float pat_f32_frac(size_t i) { return (float)(i % 97) * 0.37f - 11.0f; }

static uint16_t map_expect(double v, double lo, double hi)
{
    double t = (v - lo) / (hi - lo) * 65535.0;
    return (uint16_t)round(fmin(fmax(t, 0.0), 65535.0));
}

/* ---- raw ---- */

struct dims { int64_t x, y, z; };
static const struct dims test_dims[] = {{1, 1, 1}, {NX, NY, NZ}};

static void test_raw_u8_u16(void **state)
{
    (void)state;
    for (size_t d = 0; d < 2; d++)
        for (int big = 0; big <= 1; big++) {
            struct dims g = test_dims[d];
            size_t n = (size_t)(g.x * g.y * g.z);
            uint8_t *v8 = malloc(n);
            uint16_t *v16 = malloc(n * 2);
            unsigned char *bytes;
            char p8[512], p16[512];
            struct vol_info info;
            void *out;

            for (size_t i = 0; i < n; i++) {
                v8[i] = pat_u8(i);
                v16[i] = pat_u16(i);
            }
            tpath(p8, sizeof p8, "u8.raw");
            tpath(p16, sizeof p16, "u16.raw");
            write_file(p8, v8, n, NULL, 0);
            bytes = encode(v16, n, 2, big);
            write_file(p16, bytes, n * 2, NULL, 0);
            free(bytes);

            struct vol_opts o = {.path = p8, .dims = {g.x, g.y, g.z},
                                 .type = BW_U8, .big_endian = big};
            assert_int_equal(read_volume(&o, 2, &out, &info), OK);
            check_dims(&info, g.x, g.y, g.z);
            check_spacing(&info, 1, 1, 1);
            assert_string_equal(info.format, "raw");
            assert_string_equal(info.source, p8);
            assert_int_equal(info.stored_type, BW_U8);
            assert_int_equal(info.input_type, BW_U8);
            assert_true(info.map_lo == 0.0 && info.map_hi == 255.0);
            assert_memory_equal(out, v8, n);
            free(out);

            o.path = p16;
            o.type = BW_U16;
            o.have_spacing = 1;
            o.spacing[0] = 0.5, o.spacing[1] = 0.25, o.spacing[2] = 3;
            assert_int_equal(read_volume(&o, 3, &out, &info), OK);
            check_spacing(&info, 0.5, 0.25, 3);
            assert_int_equal(info.stored_type, BW_U16);
            assert_true(info.map_lo == 0.0 && info.map_hi == 65535.0);
            assert_memory_equal(out, v16, n * 2);
            free(out);
            free(v8);
            free(v16);
        }
}

static void test_raw_i16(void **state)
{
    (void)state;
    for (size_t d = 0; d < 2; d++)
        for (int big = 0; big <= 1; big++) {
            struct dims g = test_dims[d];
            size_t n = (size_t)(g.x * g.y * g.z);
            int16_t *v = malloc(n * 2);
            unsigned char *bytes;
            char p[512];
            struct vol_info info;
            uint16_t *out;

            for (size_t i = 0; i < n; i++)
                v[i] = pat_i16(i);
            tpath(p, sizeof p, "i16.raw");
            bytes = encode(v, n, 2, big);
            write_file(p, bytes, n * 2, NULL, 0);
            free(bytes);

            struct vol_opts o = {.path = p, .dims = {g.x, g.y, g.z},
                                 .type = BW_I16, .big_endian = big};
            assert_int_equal(read_volume(&o, 1, (void **)&out, &info), OK);
            assert_int_equal(info.input_type, BW_I16);
            assert_int_equal(info.stored_type, BW_U16);
            if (n == 1) {
                /* A constant volume: all 0, and a map of width 1. */
                assert_int_equal(out[0], 0);
                assert_true(info.map_lo == -100.0 && info.map_hi == -99.0);
            } else {
                assert_true(info.map_lo == -100.0 && info.map_hi == 155.0);
                for (size_t i = 0; i < n; i++)
                    assert_int_equal(out[i], i16_expect(v[i]));
            }
            free(out);

            /* --range 0,255: v*257 inside, clamped outside. */
            o.have_range = 1;
            o.range[0] = 0;
            o.range[1] = 255;
            assert_int_equal(read_volume(&o, 5, (void **)&out, &info), OK);
            assert_true(info.map_lo == 0.0 && info.map_hi == 255.0);
            for (size_t i = 0; i < n; i++)
                assert_int_equal(out[i], v[i] <= 0 ? 0 : v[i] * 257);
            free(out);
            free(v);
        }
}

static void test_raw_f32(void **state)
{
    (void)state;
    for (size_t d = 0; d < 2; d++)
        for (int big = 0; big <= 1; big++) {
            struct dims g = test_dims[d];
            size_t n = (size_t)(g.x * g.y * g.z);
            float *vi = malloc(n * 4), *vf = malloc(n * 4);
            double lo = INFINITY, hi = -INFINITY;
            unsigned char *bytes;
            char pi[512], pf[512];
            struct vol_info info;
            uint16_t *out;

            for (size_t i = 0; i < n; i++) {
                vi[i] = pat_f32_int(i);
                vf[i] = pat_f32_frac(i);
                lo = fmin(lo, vf[i]);
                hi = fmax(hi, vf[i]);
            }
            tpath(pi, sizeof pi, "int.f32");
            tpath(pf, sizeof pf, "frac.f32");
            bytes = encode(vi, n, 4, big);
            write_file(pi, bytes, n * 4, NULL, 0);
            free(bytes);
            bytes = encode(vf, n, 4, big);
            write_file(pf, bytes, n * 4, NULL, 0);
            free(bytes);

            /* Integers over [-32768, 32767]: stored = v + 32768 exactly. */
            struct vol_opts o = {.path = pi, .dims = {g.x, g.y, g.z},
                                 .type = BW_F32, .big_endian = big};
            assert_int_equal(read_volume(&o, 2, (void **)&out, &info), OK);
            assert_int_equal(info.input_type, BW_F32);
            if (n == 1) {
                assert_int_equal(out[0], 0);
                assert_true(info.map_lo == -32768.0 && info.map_hi == -32767.0);
            } else {
                assert_true(info.map_lo == -32768.0 && info.map_hi == 32767.0);
                for (size_t i = 0; i < n; i++)
                    assert_int_equal(out[i], (int)vi[i] + 32768);
            }
            free(out);

            o.path = pf;
            assert_int_equal(read_volume(&o, 2, (void **)&out, &info), OK);
            assert_true(info.map_lo == lo);
            if (n > 1) {
                assert_true(info.map_hi == hi);
                for (size_t i = 0; i < n; i++)
                    assert_int_equal(out[i], map_expect(vf[i], lo, hi));
            }
            free(out);

            o.have_range = 1;
            o.range[0] = -5;
            o.range[1] = 5;
            assert_int_equal(read_volume(&o, 4, (void **)&out, &info), OK);
            assert_true(info.map_lo == -5.0 && info.map_hi == 5.0);
            for (size_t i = 0; i < n; i++)
                assert_int_equal(out[i], map_expect(vf[i], -5, 5));
            free(out);
            free(vi);
            free(vf);
        }
}

/* ---- NRRD ---- */

static void test_nrrd_attached_raw(void **state)
{
    static const char hdr[] =
        "NRRD0004\n"
        "# a comment\n"
        "type: unsigned short\n"
        "dimension: 3\n"
        "space: right-anterior-superior\n"
        "sizes: 7 300 5\n"
        "space directions: (0.5,0,0) (0, 0.6, 0.8) (0,0,-2)\n"
        "kinds: domain domain domain\n"
        "endian: big\n"
        "encoding: raw\n"
        "space origin: (1,2,3)\n"
        "my key:=my: value\n"
        "\n";
    uint16_t v[NVOX];
    unsigned char *bytes;
    char p[512];
    struct vol_info info;
    void *out;
    (void)state;

    for (size_t i = 0; i < NVOX; i++)
        v[i] = pat_u16(i);
    bytes = encode(v, NVOX, 2, 1);
    tpath(p, sizeof p, "a.nrrd");
    write_file(p, hdr, strlen(hdr), bytes, NVOX * 2);
    free(bytes);
    struct vol_opts o = {.path = p};
    assert_int_equal(read_volume(&o, 2, &out, &info), OK);
    assert_string_equal(info.format, "nrrd");
    check_dims(&info, NX, NY, NZ);
    check_spacing(&info, 0.5, 1.0, 2.0);
    assert_int_equal(info.input_type, BW_U16);
    assert_memory_equal(out, v, sizeof v);
    free(out);
}

static void test_nrrd_attached_gzip(void **state)
{
    static const char hdr_i16[] =
        "NRRD0005\ntype: short\ndimension: 3\nsizes: 7 300 5\n"
        "spacings: 0.5 0.25 2\nendian: big\nencoding: gzip\n\n";
    static const char hdr_u16[] =
        "NRRD0005\r\ntype: uint16\r\ndimension: 3\r\nsizes: 7 300 5\r\n"
        "endian: little\r\nencoding: gz\r\nbyte skip: 6\r\n\r\n";
    int16_t v[NVOX + 3];
    uint16_t u[NVOX + 3];
    unsigned char *bytes;
    char p[512];
    struct vol_info info;
    uint16_t *out;
    (void)state;

    for (size_t i = 0; i < NVOX; i++)
        v[i] = pat_i16(i);
    bytes = encode(v, NVOX, 2, 1);
    tpath(p, sizeof p, "g.nrrd");
    write_gz(p, hdr_i16, strlen(hdr_i16), bytes, NVOX * 2);
    free(bytes);
    struct vol_opts o = {.path = p};
    assert_int_equal(read_volume(&o, 3, (void **)&out, &info), OK);
    check_spacing(&info, 0.5, 0.25, 2);
    assert_true(info.map_lo == -100.0 && info.map_hi == 155.0);
    for (size_t i = 0; i < NVOX; i++)
        assert_int_equal(out[i], i16_expect(v[i]));
    free(out);

    /* CRLF lines; byte skip inside the decompressed stream. */
    for (size_t i = 0; i < NVOX + 3; i++)
        u[i] = pat_u16(i + 11);
    bytes = encode(u, NVOX + 3, 2, 0);
    write_gz(p, hdr_u16, strlen(hdr_u16), bytes, (NVOX + 3) * 2);
    free(bytes);
    assert_int_equal(read_volume(&o, 5, (void **)&out, &info), OK);
    assert_memory_equal(out, u + 3, NVOX * 2);
    free(out);
}

static void test_nrrd_detached(void **state)
{
    static const char prefix[] = "line one\nline two\nabc";
    char p[512], sub[512], data[512], hdr[1024];
    uint8_t v[NVOX];
    float f[NVOX];
    unsigned char *bytes;
    struct vol_info info;
    uint16_t *out;
    (void)state;

    for (size_t i = 0; i < NVOX; i++) {
        v[i] = pat_u8(i + 5);
        f[i] = pat_f32_int(i);
    }
    tpath(sub, sizeof sub, "sub");
    assert_int_equal(mkdir(sub, 0700), 0);
    /* Relative data file, line skip then byte skip; header ends at EOF. */
    tpath(data, sizeof data, "sub/vol.raw");
    write_file(data, prefix, strlen(prefix), v, sizeof v);
    tpath(p, sizeof p, "d.nhdr");
    snprintf(hdr, sizeof hdr, "NRRD0001\ntype: uint8\ndimension: 3\n"
             "sizes: 7 300 5\nencoding: raw\ndata file: sub/vol.raw\n"
             "line skip: 2\nbyte skip: 3\n");
    write_file(p, hdr, strlen(hdr), NULL, 0);
    struct vol_opts o = {.path = p};
    assert_int_equal(read_volume(&o, 5, (void **)&out, &info), OK);
    assert_int_equal(info.stored_type, BW_U8);
    assert_memory_equal(out, v, sizeof v);
    free(out);

    /* "datafile" spelling, an absolute path, byte skip -1 (data at the end). */
    tpath(data, sizeof data, "sub/vol.f32");
    bytes = encode(f, NVOX, 4, 0);
    write_file(data, "0123456789", 10, bytes, sizeof f);
    free(bytes);
    snprintf(hdr, sizeof hdr, "NRRD0004\ntype: float\ndimension: 3\n"
             "sizes: 7 300 5\nencoding: raw\nendian: little\ndatafile: %s\n"
             "byte skip: -1\n\n", data);
    write_file(p, hdr, strlen(hdr), NULL, 0);
    assert_int_equal(read_volume(&o, 5, (void **)&out, &info), OK);
    for (size_t i = 0; i < NVOX; i++)
        assert_int_equal(out[i], (int)f[i] + 32768);
    free(out);

    /* A gzip data file; byte skip counts decompressed bytes. */
    tpath(data, sizeof data, "sub/vol.raw.gz");
    {
        unsigned char skipped[NVOX + 4];
        memcpy(skipped, "SKIP", 4);
        memcpy(skipped + 4, v, sizeof v);
        write_gz(data, NULL, 0, skipped, sizeof skipped);
    }
    snprintf(hdr, sizeof hdr, "NRRD0004\ntype: uint8\ndimension: 3\n"
             "sizes: 7 300 5\nencoding: gzip\ndata file: sub/vol.raw.gz\n"
             "byte skip: 4\nspace directions: (3,4,0) none (0,0,0.5)\n");
    write_file(p, hdr, strlen(hdr), NULL, 0);
    assert_int_equal(read_volume(&o, 2, (void **)&out, &info), OK);
    check_spacing(&info, 5, 1, 0.5);
    assert_memory_equal(out, v, sizeof v);
    free(out);
}

static void test_nrrd_4d_and_sniff(void **state)
{
    static const char hdr[] =
        "NRRD0004\ntype: uchar\ndimension: 4\nsizes: 1 7 300 5\n"
        "space dimension: 3\n"
        "space directions: none (2,0,0) (0,3,0) (0,0,4)\n"
        "kinds: scalar domain domain domain\nencoding: raw\n\n";
    uint8_t v[NVOX];
    char p[512];
    struct vol_info info;
    void *out;
    (void)state;

    for (size_t i = 0; i < NVOX; i++)
        v[i] = pat_u8(i * 3);
    /* No .nrrd extension: found by its magic line. */
    tpath(p, sizeof p, "four_d.bin");
    write_file(p, hdr, strlen(hdr), v, sizeof v);
    struct vol_opts o = {.path = p};
    assert_int_equal(read_volume(&o, 5, &out, &info), OK);
    assert_string_equal(info.format, "nrrd");
    check_dims(&info, NX, NY, NZ);
    check_spacing(&info, 2, 3, 4);
    assert_memory_equal(out, v, sizeof v);
    free(out);
}

static void test_nrrd_type_spellings(void **state)
{
    static const struct { const char *name; enum bw_type t; } types[] = {
        {"uchar", BW_U8}, {"unsigned char", BW_U8}, {"uint8", BW_U8},
        {"uint8_t", BW_U8}, {"ushort", BW_U16}, {"unsigned short", BW_U16},
        {"unsigned short int", BW_U16}, {"uint16", BW_U16}, {"uint16_t", BW_U16},
        {"short", BW_I16}, {"short int", BW_I16}, {"signed short", BW_I16},
        {"signed short int", BW_I16}, {"int16", BW_I16}, {"int16_t", BW_I16},
        {"float", BW_F32},
    };
    (void)state;
    for (size_t i = 0; i < sizeof types / sizeof types[0]; i++) {
        char p[512], hdr[256];
        unsigned char data[8] = {1, 2, 3, 4, 5, 6, 7, 8};
        struct vol_info info;
        void *out;
        tpath(p, sizeof p, "t.nrrd");
        snprintf(hdr, sizeof hdr, "NRRD0004\ntype: %s\ndimension: 3\nsizes: 2 1 1\n"
                 "endian: little\nencoding: raw\n\n", types[i].name);
        write_file(p, hdr, strlen(hdr), data, 2 * bw_type_size(types[i].t));
        struct vol_opts o = {.path = p};
        assert_int_equal(read_volume(&o, 1, &out, &info), OK);
        assert_int_equal(info.input_type, types[i].t);
        free(out);
    }
}

/* ---- NIfTI ---- */

struct nii {
    int big, gz;
    int32_t sizeof_hdr;
    int16_t dim[8];
    int16_t datatype, bitpix;
    float pixdim[3];
    float vox_offset, slope, inter;
    const char *magic;
    size_t header_bytes;       /* how much of the 348 to write (348 if 0) */
};

static void nii_put16(unsigned char *p, int16_t v, int big)
{
    unsigned char *b = encode(&v, 1, 2, big);
    memcpy(p, b, 2);
    free(b);
}

static void nii_put32(unsigned char *p, const void *v, int big)
{
    unsigned char *b = encode(v, 1, 4, big);
    memcpy(p, b, 4);
    free(b);
}

/* The header, zero padding up to vox_offset, then `data` (file order). */
static void write_nifti(const char *path, const struct nii *h, const void *data,
                        size_t n)
{
    size_t off = (size_t)h->vox_offset < 352 ? 352 : (size_t)h->vox_offset;
    size_t hb = h->header_bytes ? h->header_bytes : 348;
    unsigned char *buf = calloc(1, off + n);
    float one = 1.0f;
    assert_non_null(buf);
    nii_put32(buf, &h->sizeof_hdr, h->big);
    for (int i = 0; i < 8; i++)
        nii_put16(buf + 40 + 2 * i, h->dim[i], h->big);
    nii_put16(buf + 70, h->datatype, h->big);
    nii_put16(buf + 72, h->bitpix, h->big);
    nii_put32(buf + 76, &one, h->big);
    for (int i = 0; i < 3; i++)
        nii_put32(buf + 80 + 4 * i, &h->pixdim[i], h->big);
    nii_put32(buf + 108, &h->vox_offset, h->big);
    nii_put32(buf + 112, &h->slope, h->big);
    nii_put32(buf + 116, &h->inter, h->big);
    memcpy(buf + 344, h->magic, 4);
    if (n)
        memcpy(buf + off, data, n);
    if (hb < 348)
        off = hb, n = 0;
    if (h->gz)
        write_gz(path, NULL, 0, buf, off + n);
    else
        write_file(path, buf, off + n, NULL, 0);
    free(buf);
}

static struct nii nii_default(enum bw_type t, int big, int gz)
{
    static const int16_t codes[][2] = {{0, 0}, {2, 8}, {512, 16}, {4, 16}, {16, 32}};
    struct nii h = {.big = big, .gz = gz, .sizeof_hdr = 348,
                    .dim = {3, NX, NY, NZ, 1, 1, 1, 1},
                    .datatype = codes[t][0], .bitpix = codes[t][1],
                    .pixdim = {1, 1, 1}, .vox_offset = 352, .magic = "n+1"};
    return h;
}

static void test_nifti_u8_u16(void **state)
{
    uint8_t v8[NVOX];
    uint16_t v16[NVOX];
    unsigned char *bytes;
    char p[512];
    struct vol_info info;
    void *out;
    struct nii h;
    (void)state;

    for (size_t i = 0; i < NVOX; i++) {
        v8[i] = pat_u8(i + 1);
        v16[i] = pat_u16(i + 2);
    }
    /* u8 .nii with scl: stored values stay raw, the map takes the scaling. */
    h = nii_default(BW_U8, 0, 0);
    h.slope = 2.0f;
    h.inter = -10.0f;
    h.pixdim[0] = 0.5f, h.pixdim[1] = -0.75f, h.pixdim[2] = 0.0f;
    tpath(p, sizeof p, "u8.nii");
    write_nifti(p, &h, v8, sizeof v8);
    struct vol_opts o = {.path = p};
    assert_int_equal(read_volume(&o, 2, &out, &info), OK);
    assert_string_equal(info.format, "nifti");
    check_dims(&info, NX, NY, NZ);
    check_spacing(&info, 0.5, 0.75, 1.0);
    assert_int_equal(info.stored_type, BW_U8);
    assert_true(info.map_lo == -10.0 && info.map_hi == 500.0);
    assert_memory_equal(out, v8, sizeof v8);
    free(out);

    /* u16 .nii.gz, big-endian, slope 1.5 inter 3, data at 400. */
    h = nii_default(BW_U16, 1, 1);
    h.slope = 1.5f;
    h.inter = 3.0f;
    h.vox_offset = 400;
    bytes = encode(v16, NVOX, 2, 1);
    tpath(p, sizeof p, "u16.nii.gz");
    write_nifti(p, &h, bytes, sizeof v16);
    free(bytes);
    o.path = p;
    assert_int_equal(read_volume(&o, 4, &out, &info), OK);
    assert_int_equal(info.stored_type, BW_U16);
    assert_true(info.map_lo == 3.0 && info.map_hi == 1.5 * 65535 + 3.0);
    assert_memory_equal(out, v16, sizeof v16);
    free(out);

    /* No scaling (slope 0): the plain map. */
    h = nii_default(BW_U16, 0, 1);
    bytes = encode(v16, NVOX, 2, 0);
    write_nifti(p, &h, bytes, sizeof v16);
    free(bytes);
    assert_int_equal(read_volume(&o, 4, &out, &info), OK);
    assert_true(info.map_lo == 0.0 && info.map_hi == 65535.0);
    assert_memory_equal(out, v16, sizeof v16);
    free(out);
}

static void test_nifti_i16_f32(void **state)
{
    int16_t v[NVOX];
    float f[NVOX];
    unsigned char *bytes;
    char p[512];
    struct vol_info info;
    uint16_t *out;
    struct nii h;
    (void)state;

    for (size_t i = 0; i < NVOX; i++) {
        v[i] = pat_i16(i);
        f[i] = pat_f32_int(i);
    }
    /* i16 big-endian, rank 4 with dim[4] = 1, physical = 0.5 v + 100 over
     * [50, 177.5]: the same steps as v over [-100, 155]. */
    h = nii_default(BW_I16, 1, 0);
    h.dim[0] = 4;
    h.slope = 0.5f;
    h.inter = 100.0f;
    bytes = encode(v, NVOX, 2, 1);
    tpath(p, sizeof p, "i16.nii");
    write_nifti(p, &h, bytes, sizeof v);
    free(bytes);
    struct vol_opts o = {.path = p};
    assert_int_equal(read_volume(&o, 2, (void **)&out, &info), OK);
    assert_int_equal(info.input_type, BW_I16);
    assert_true(info.map_lo == 50.0 && info.map_hi == 177.5);
    for (size_t i = 0; i < NVOX; i++)
        assert_int_equal(out[i], i16_expect(v[i]));
    free(out);

    /* A negative slope turns the order round: 155 - v over [-155, 100]. */
    h.slope = -1.0f;
    h.inter = 0.0f;
    bytes = encode(v, NVOX, 2, 1);
    write_nifti(p, &h, bytes, sizeof v);
    free(bytes);
    assert_int_equal(read_volume(&o, 5, (void **)&out, &info), OK);
    assert_true(info.map_lo == -155.0 && info.map_hi == 100.0);
    for (size_t i = 0; i < NVOX; i++)
        assert_int_equal(out[i], (155 - v[i]) * 257);
    free(out);

    /* f32 .nii.gz, physical = 2 v + 1 over [-65535, 65535]: v + 32768. */
    h = nii_default(BW_F32, 0, 1);
    h.dim[0] = 5;
    h.slope = 2.0f;
    h.inter = 1.0f;
    bytes = encode(f, NVOX, 4, 0);
    tpath(p, sizeof p, "f32.nii.gz");
    write_nifti(p, &h, bytes, sizeof f);
    free(bytes);
    o.path = p;
    assert_int_equal(read_volume(&o, 3, (void **)&out, &info), OK);
    assert_true(info.map_lo == -65535.0 && info.map_hi == 65535.0);
    for (size_t i = 0; i < NVOX; i++)
        assert_int_equal(out[i], (int)f[i] + 32768);
    free(out);

    /* 1x1x1, --range applies to the physical value: 2*7+1 = 15 of [0, 30]. */
    h.dim[1] = h.dim[2] = h.dim[3] = 1;
    f[0] = 7.0f;
    bytes = encode(f, 1, 4, 0);
    write_nifti(p, &h, bytes, 4);
    o.have_range = 1;
    o.range[0] = 0;
    o.range[1] = 30;
    assert_int_equal(read_volume(&o, 1, (void **)&out, &info), OK);
    check_dims(&info, 1, 1, 1);
    assert_int_equal(out[0], map_expect(15.0, 0, 30));
    assert_int_equal(out[0], 32768);
    free(out);

    /* A NIfTI file found by its header, whatever its name. */
    tpath(p, sizeof p, "scan.dat");
    write_nifti(p, &h, bytes, 4);
    free(bytes);
    o.path = p;
    assert_int_equal(read_volume(&o, 1, (void **)&out, &info), OK);
    assert_string_equal(info.format, "nifti");
    free(out);
}

/* ---- real data ---- */

static void test_real_ch2better(void **state)
{
    static const char path[] = "/usr/share/mricron/templates/ch2better.nii.gz";
    struct vol_opts o = {.path = path};
    struct vol *v;
    const struct vol_info *info;
    uint8_t *buf;
    uint64_t sum = 0;
    int max = 0;
    (void)state;
    /* make test installs mricron-data: a missing file is a failure */
    if (access(path, R_OK) != 0)
        fail_msg("%s missing (Debian package mricron-data)", path);
    v = vol_open(&o);
    assert_non_null(v);
    info = vol_info(v);
    /* Known from the file itself (read with Python's gzip module). */
    check_dims(info, 301, 370, 316);
    check_spacing(info, 0.5, 0.5, 0.5);
    assert_int_equal(info->input_type, BW_U8);
    assert_int_equal(info->stored_type, BW_U8);
    assert_true(info->map_lo == 0.0 && info->map_hi == 255.0);
    buf = malloc(301 * 370 * 16);
    assert_non_null(buf);
    for (int z = 0; z < 316; z += 16) {
        int n = 316 - z < 16 ? 316 - z : 16;
        assert_int_equal(vol_read_slices(v, n, buf), 0);
        for (size_t i = 0; i < (size_t)(301 * 370 * n); i++) {
            sum += buf[i];
            max = buf[i] > max ? buf[i] : max;
        }
    }
    assert_int_equal(sum, 1222013263u);
    assert_int_equal(max, 130);
    free(buf);
    vol_close(v);
}

/* ---- malformed input ---- */

static void expect_fail(const struct vol_opts *o, int when, const char *name,
                        const char *expect, const char *label)
{
    struct vol_info info;
    void *out;
    int got = read_volume(o, 2, &out, &info);
    const char *msg = bw_errmsg();
    if (got == OK || (got != when && when != AT_EITHER))
        fail_msg("%s: expected failure %s, got %s ('%s')", label,
                 when == AT_OPEN ? "at open" : when == AT_READ ? "at read" : "",
                 got == OK ? "success" : got == AT_OPEN ? "at open" : "at read", msg);
    if (strstr(msg, expect) == NULL || (name && strstr(msg, name) == NULL) ||
        strchr(msg, '\n') != NULL)
        fail_msg("%s: message '%s' lacks '%s' or '%s'", label, msg, expect,
                 name ? name : "");
    free(out);
}

/* D_GZ_STORED_CORRUPT changes bytes inside a stored (level 0) block: only
 * the CRC at the end of the stream can tell. */
enum data_mode { D_RAW, D_GZ, D_GZ_CORRUPT, D_GZ_CUT, D_GZ_STORED_CORRUPT };

/* Header text + `n` data bytes (0..255 repeating) in `mode`. */
static const struct {
    const char *file, *header;
    size_t n;
    enum data_mode mode;
    int when;
    const char *expect;
} nrrd_bad[] = {
#define H3(type, sizes, rest) \
    "NRRD0004\ntype: " type "\ndimension: 3\nsizes: " sizes "\n" rest
    {"m.nrrd", "NRRD0009\n" "type: uchar\n\n", 64, D_RAW, AT_OPEN, "bad magic 'NRRD0009'"},
    {"m2.nrrd", "hello world\n\n", 64, D_RAW, AT_OPEN, "bad magic"},
    {"m3.nrrd", "", 0, D_RAW, AT_OPEN, "bad magic"},
    {"s1.nrrd", H3("uchar", "4294967296 4294967296 4294967296", "encoding: raw\n\n"),
     64, D_RAW, AT_OPEN, "field 'sizes': value '4294967296 4294967296 4294967296' overflows"},
    {"s2.nrrd", H3("uchar", "99999999999999999999 1 1", "encoding: raw\n\n"),
     64, D_RAW, AT_OPEN, "overflows"},
    {"s3.nrrd", H3("float", "2147483648 2147483648 1", "endian: little\nencoding: raw\n\n"),
     64, D_RAW, AT_OPEN, "overflows a 64-bit byte count"},
    {"s4.nrrd", H3("uchar", "4 0 4", "encoding: raw\n\n"), 64, D_RAW, AT_OPEN,
     "field 'sizes': bad value '4 0 4'"},
    {"s5.nrrd", H3("uchar", "12 x 4", "encoding: raw\n\n"), 64, D_RAW, AT_OPEN,
     "field 'sizes': bad value '12 x 4'"},
    {"s6.nrrd", H3("uchar", "4 4", "encoding: raw\n\n"), 64, D_RAW, AT_OPEN,
     "field 'sizes': bad value '4 4'"},
    {"s7.nrrd", H3("uchar", "4 4 4 4", "encoding: raw\n\n"), 64, D_RAW, AT_OPEN,
     "field 'sizes': bad value '4 4 4 4'"},
    {"t1.nrrd", H3("double", "4 4 4", "endian: little\nencoding: raw\n\n"), 512,
     D_RAW, AT_OPEN, "field 'type': unsupported value 'double'"},
    {"t2.nrrd", "NRRD0004\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n", 64,
     D_RAW, AT_OPEN, "field 'type' missing"},
    {"t3.nrrd", "NRRD0004\ntype: uchar\nsizes: 4 4 4\nencoding: raw\n\n", 64,
     D_RAW, AT_OPEN, "field 'dimension' missing"},
    {"t4.nrrd", "NRRD0004\ntype: uchar\ndimension: 3\nencoding: raw\n\n", 64,
     D_RAW, AT_OPEN, "field 'sizes' missing"},
    {"t5.nrrd", H3("uchar", "4 4 4", "\n"), 64, D_RAW, AT_OPEN,
     "field 'encoding' missing"},
    {"e1.nrrd", H3("short", "4 4 4", "encoding: raw\n\n"), 128, D_RAW, AT_OPEN,
     "field 'endian' missing"},
    {"e2.nrrd", H3("short", "4 4 4", "endian: middle\nencoding: raw\n\n"), 128,
     D_RAW, AT_OPEN, "field 'endian': bad value 'middle'"},
    {"c1.nrrd", H3("uchar", "4 4 4", "encoding: bzip2\n\n"), 64, D_RAW, AT_OPEN,
     "field 'encoding': unsupported value 'bzip2'"},
    {"c2.nrrd", H3("uchar", "4 4 4", "encoding: ascii\n\n"), 64, D_RAW, AT_OPEN,
     "field 'encoding': unsupported value 'ascii'"},
    {"d1.nrrd", "NRRD0004\ntype: uchar\ndimension: 2\nsizes: 8 8\nencoding: raw\n\n",
     64, D_RAW, AT_OPEN, "field 'dimension': unsupported value '2'"},
    {"d2.nrrd", "NRRD0004\ntype: uchar\ndimension: 4\nsizes: 3 4 4 4\n"
     "encoding: raw\n\n", 192, D_RAW, AT_OPEN, "leading axis of size 1"},
    {"d3.nrrd", "NRRD0004\ntype: uchar\ndimension: three\nsizes: 4 4 4\n"
     "encoding: raw\n\n", 64, D_RAW, AT_OPEN, "field 'dimension': bad value 'three'"},
    {"r1.nrrd", H3("uchar", "4 4 4", "encoding: raw\n\n"), 63, D_RAW, AT_OPEN,
     "truncated: data needs 64 bytes after offset"},
    {"r2.nrrd", H3("uchar", "4 4 4", "encoding: raw\nbyte skip: 10\n\n"), 70,
     D_RAW, AT_OPEN, "truncated"},
    {"r3.nrrd", H3("uchar", "4 4 4", "encoding: raw\nbyte skip: -2\n\n"), 64,
     D_RAW, AT_OPEN, "field 'byte skip': bad value '-2'"},
    {"r4.nrrd", H3("uchar", "4 4 4", "encoding: raw\nline skip: 5\n\n"), 64,
     D_RAW, AT_OPEN, "line skip"},
    {"r5.nrrd", H3("uchar", "4 4 4", "encoding: raw\nbyte skip: -1\n"), 0, D_RAW,
     AT_OPEN, "no data"},
    {"g1.nrrd", H3("ushort", "16 16 16", "endian: little\nencoding: gzip\n\n"), 8192,
     D_GZ_CORRUPT, AT_READ, "gzip error"},
    {"g2.nrrd", H3("short", "16 16 16", "endian: little\nencoding: gzip\n\n"), 8192,
     D_GZ_CORRUPT, AT_OPEN, "gzip error"},
    {"g8.nrrd", H3("ushort", "16 16 16", "endian: little\nencoding: gzip\n\n"), 8192,
     D_GZ_STORED_CORRUPT, AT_READ, "gzip error: incorrect data check"},
    {"g3.nrrd", H3("ushort", "16 16 16", "endian: little\nencoding: gzip\n\n"), 8192,
     D_GZ_CUT, AT_READ, "gzip error: unexpected end of file"},
    {"g4.nrrd", H3("ushort", "16 16 16", "endian: little\nencoding: gzip\n\n"), 8000,
     D_GZ, AT_READ, "truncated: data needs 8192 bytes after offset 0, gzip stream has 8000"},
    {"g5.nrrd", H3("float", "16 16 8", "endian: little\nencoding: gzip\n\n"), 8000,
     D_GZ, AT_OPEN, "truncated"},
    {"g6.nrrd", H3("uchar", "4 4 4", "encoding: gzip\n\n"), 64, D_RAW, AT_OPEN,
     "no gzip stream at offset"},
    {"g7.nrrd", H3("uchar", "4 4 4", "encoding: gzip\nbyte skip: -1\n\n"), 64, D_GZ,
     AT_OPEN, "field 'byte skip'"},
    {"x1.nhdr", H3("uchar", "4 4 4", "encoding: raw\ndata file: missing.raw\n"), 0,
     D_RAW, AT_OPEN, "field 'data file': " /* then the path */},
    {"x2.nhdr", H3("uchar", "4 4 4", "encoding: raw\n"), 0, D_RAW, AT_OPEN,
     "neither a blank line"},
    {"x3.nhdr", H3("uchar", "4 4 4", "encoding: raw\ndata file: LIST\n"), 0, D_RAW,
     AT_OPEN, "field 'data file': unsupported value 'LIST'"},
    {"l1.nrrd", H3("uchar", "4 4 4", "encoding: raw\ngarbage line\n\n"), 64, D_RAW,
     AT_OPEN, "header line 6: not 'field: value'"},
    {"l2.nrrd", H3("uchar", "4 4 4", "encoding: raw\ntype: uchar\n\n"), 64, D_RAW,
     AT_OPEN, "field 'type' given twice"},
    {"l3.nrrd", H3("uchar", "4 4 4", "encoding: raw\nspacings: 1 a 1\n\n"), 64, D_RAW,
     AT_OPEN, "field 'spacings': bad value '1 a 1'"},
    {"l4.nrrd", H3("uchar", "4 4 4",
     "encoding: raw\nspace directions: (1,0,0) (0,1 0) (0,0,1)\n\n"), 64, D_RAW,
     AT_OPEN, "field 'space directions': bad value"},
    {"l5.nrrd", H3("uchar", "4 4 4",
     "encoding: raw\nspacings: 1 1 1\nspace directions: (1,0,0) (0,1,0) (0,0,1)\n\n"),
     64, D_RAW, AT_OPEN, "both given"},
    {"l6.nrrd", "NRRD0004\ntype: uchar\n\x01\x02\x00\x03\n\n", 64, D_RAW, AT_OPEN,
     "NUL byte"},
#undef H3
};

static void test_nrrd_malformed(void **state)
{
    (void)state;
    for (size_t i = 0; i < sizeof nrrd_bad / sizeof nrrd_bad[0]; i++) {
        char p[512];
        unsigned char *data = malloc(nrrd_bad[i].n + 1);
        size_t hlen = strlen(nrrd_bad[i].header);
        assert_non_null(data);
        if (strstr(nrrd_bad[i].file, "l6"))
            hlen = 27; /* the header holds a NUL */
        for (size_t k = 0; k < nrrd_bad[i].n; k++)
            data[k] = (unsigned char)(k * 7 + k / 256);
        tpath(p, sizeof p, nrrd_bad[i].file);
        if (nrrd_bad[i].mode == D_RAW) {
            write_file(p, nrrd_bad[i].header, hlen, data, nrrd_bad[i].n);
        } else {
            write_gz_level(p, nrrd_bad[i].header, hlen, data, nrrd_bad[i].n,
                           nrrd_bad[i].mode == D_GZ_STORED_CORRUPT ? 0 : -1);
            if (nrrd_bad[i].mode != D_GZ) {
                long len = file_len(p), gzlen = len - (long)hlen;
                unsigned char *all = malloc((size_t)len);
                FILE *f = fopen(p, "rb");
                assert_non_null(f);
                assert_int_equal(fread(all, 1, (size_t)len, f), (size_t)len);
                fclose(f);
                if (nrrd_bad[i].mode != D_GZ_CUT) {
                    for (long k = gzlen / 2; k < gzlen / 2 + 8; k++)
                        all[hlen + (size_t)k] ^= 0x55;
                } else {
                    len = (long)hlen + gzlen / 2;
                }
                write_file(p, all, (size_t)len, NULL, 0);
                free(all);
            }
        }
        free(data);
        struct vol_opts o = {.path = p};
        expect_fail(&o, nrrd_bad[i].when, nrrd_bad[i].file, nrrd_bad[i].expect,
                    nrrd_bad[i].file);
        if (strcmp(nrrd_bad[i].file, "x1.nhdr") == 0)
            assert_non_null(strstr(bw_errmsg(), "/missing.raw: cannot open: "
                                   "No such file or directory"));
    }
}

enum nii_field { N_NONE, N_SIZEOF, N_MAGIC_PAIR, N_MAGIC_BAD, N_DIM0, N_DIM2,
                 N_DIM4, N_DATATYPE, N_BITPIX, N_VOX_OFFSET, N_SHORT_HDR,
                 N_SHORT_DATA, N_CORRUPT };

static const struct {
    const char *file;
    int gz;
    enum bw_type type;
    enum nii_field field;
    int value;
    int when;
    const char *expect;
} nii_bad[] = {
    {"b1.nii", 0, BW_U8, N_SIZEOF, 541, AT_OPEN, "field 'sizeof_hdr': bad value 541 "
     "(expected 348 for NIfTI-1 or 540 for NIfTI-2)"},
    /* 540 says NIfTI-2, whose magic a NIfTI-1 layout lacks */
    {"b1b.nii", 0, BW_U8, N_SIZEOF, 540, AT_OPEN, "bad magic (expected 'n+2'"},
    {"b2.nii", 0, BW_U8, N_MAGIC_PAIR, 0, AT_OPEN, ".hdr/.img pairs are not supported"},
    {"b3.nii", 0, BW_U8, N_MAGIC_BAD, 0, AT_OPEN, "bad magic"},
    {"b4.nii", 0, BW_U8, N_DIM0, 2, AT_OPEN, "field 'dim[0]': unsupported value 2"},
    {"b5.nii", 0, BW_U8, N_DIM0, 8, AT_OPEN, "field 'dim[0]': unsupported value 8"},
    {"b6.nii.gz", 1, BW_U8, N_DIM2, 0, AT_OPEN, "field 'dim[2]': bad value 0"},
    {"b7.nii", 0, BW_U8, N_DIM2, -3, AT_OPEN, "field 'dim[2]': bad value -3"},
    {"b8.nii", 0, BW_U8, N_DIM4, 3, AT_OPEN, "field 'dim[4]': unsupported value 3"},
    {"b9.nii", 0, BW_U8, N_DATATYPE, 128, AT_OPEN,
     "field 'datatype': unsupported value 128"},
    {"b10.nii.gz", 1, BW_U8, N_DATATYPE, 64, AT_OPEN,
     "field 'datatype': unsupported value 64"},
    {"b11.nii", 0, BW_I16, N_BITPIX, 8, AT_OPEN,
     "field 'bitpix': bad value 8 (datatype 4 needs 16)"},
    {"b12.nii", 0, BW_U8, N_VOX_OFFSET, 300, AT_OPEN, "field 'vox_offset': bad value 300"},
    {"b13.nii", 0, BW_U8, N_SHORT_HDR, 100, AT_OPEN, "truncated header: 100 of 348"},
    {"b14.nii", 0, BW_U16, N_SHORT_DATA, 1000, AT_OPEN,
     "truncated: data needs 21000 bytes after offset 352, file has 1352"},
    {"b15.nii.gz", 1, BW_U16, N_SHORT_DATA, 1000, AT_READ,
     "truncated: data needs 21000 bytes after offset 352, gzip stream has 1000"},
    {"b16.nii.gz", 1, BW_F32, N_SHORT_DATA, 1000, AT_OPEN, "truncated"},
    {"b17.nii.gz", 1, BW_U8, N_SHORT_HDR, 200, AT_OPEN, "truncated header"},
    /* zlib may decode past the header while reading it: either is right. */
    {"b18.nii.gz", 1, BW_U16, N_CORRUPT, 0, AT_EITHER, "gzip error"},
    {"b19.nii", 0, BW_U8, N_SIZEOF, 0, AT_OPEN, "field 'sizeof_hdr'"},
};

static void test_nifti_malformed(void **state)
{
    unsigned char data[NVOX * 4];
    (void)state;
    for (size_t k = 0; k < sizeof data; k++)
        data[k] = (unsigned char)(k * 13 + k / 251);
    for (size_t i = 0; i < sizeof nii_bad / sizeof nii_bad[0]; i++) {
        struct nii h = nii_default(nii_bad[i].type, 0, nii_bad[i].gz);
        size_t n = NVOX * bw_type_size(nii_bad[i].type);
        char p[512];
        switch (nii_bad[i].field) {
        case N_SIZEOF: h.sizeof_hdr = nii_bad[i].value; break;
        case N_MAGIC_PAIR: h.magic = "ni1"; break;
        case N_MAGIC_BAD: h.magic = "n+2"; break;
        case N_DIM0: h.dim[0] = (int16_t)nii_bad[i].value; break;
        case N_DIM2: h.dim[2] = (int16_t)nii_bad[i].value; break;
        case N_DIM4: h.dim[0] = 4, h.dim[4] = (int16_t)nii_bad[i].value; break;
        case N_DATATYPE: h.datatype = (int16_t)nii_bad[i].value, h.bitpix = 24; break;
        case N_BITPIX: h.bitpix = (int16_t)nii_bad[i].value; break;
        case N_VOX_OFFSET: h.vox_offset = (float)nii_bad[i].value; break;
        case N_SHORT_HDR: h.header_bytes = (size_t)nii_bad[i].value; break;
        case N_SHORT_DATA: n = (size_t)nii_bad[i].value; break;
        case N_NONE: case N_CORRUPT: break;
        }
        tpath(p, sizeof p, nii_bad[i].file);
        write_nifti(p, &h, data, n);
        if (nii_bad[i].field == N_CORRUPT) {
            long len = file_len(p);
            unsigned char *all = malloc((size_t)len);
            FILE *f = fopen(p, "rb");
            assert_non_null(f);
            assert_int_equal(fread(all, 1, (size_t)len, f), (size_t)len);
            fclose(f);
            for (long k = len / 2; k < len / 2 + 8; k++)
                all[k] ^= 0x55;
            write_file(p, all, (size_t)len, NULL, 0);
            free(all);
        }
        struct vol_opts o = {.path = p};
        expect_fail(&o, nii_bad[i].when, nii_bad[i].file, nii_bad[i].expect,
                    nii_bad[i].file);
    }
}

static void test_raw_malformed(void **state)
{
    char p[512], q[512];
    unsigned char data[200] = {0};
    float f[64];
    (void)state;

    tpath(p, sizeof p, "v.raw");
    write_file(p, data, 100, NULL, 0);
    struct vol_opts o = {.path = p, .dims = {4, 4, 4}, .type = BW_U16};
    expect_fail(&o, AT_OPEN, "v.raw", "truncated: 4x4x4 u16 needs 128 bytes, "
                "file has 100", "raw short");
    write_file(p, data, 130, NULL, 0);
    expect_fail(&o, AT_OPEN, "v.raw", "file size 130 does not match 4x4x4 u16 "
                "= 128 bytes", "raw long");
    o.type = BW_U8;
    expect_fail(&o, AT_OPEN, "v.raw", "does not match", "raw type");
    o.dims[0] = 0;
    expect_fail(&o, AT_OPEN, "v.raw", "--dims 0,4,4", "raw dims 0");
    o.dims[0] = o.dims[1] = o.dims[2] = 0;
    expect_fail(&o, AT_OPEN, "v.raw", "needs --dims", "raw no dims");
    o.dims[0] = o.dims[1] = o.dims[2] = 4;
    o.type = 0;
    expect_fail(&o, AT_OPEN, "v.raw", "needs --type", "raw no type");
    o.dims[0] = o.dims[1] = o.dims[2] = INT64_C(4294967296);
    o.type = BW_U8;
    expect_fail(&o, AT_OPEN, "v.raw", "overflow", "raw overflow");

    tpath(q, sizeof q, "nope.raw");
    struct vol_opts none = {.path = q, .dims = {4, 4, 4}, .type = BW_U8};
    expect_fail(&none, AT_OPEN, "nope.raw",
                "cannot open: No such file or directory", "nonexistent");
    none.dims[0] = none.dims[1] = none.dims[2] = 0;
    expect_fail(&none, AT_OPEN, "nope.raw",
                "cannot open: No such file or directory", "nonexistent, no dims");
    tpath(q, sizeof q, "nope.nii.gz");
    none.path = q;
    expect_fail(&none, AT_OPEN, "nope.nii.gz", "cannot open", "nonexistent nii");
    tpath(q, sizeof q, "nope.nrrd");
    none.path = q;
    expect_fail(&none, AT_OPEN, "nope.nrrd", "cannot open", "nonexistent nrrd");
    none.path = dir;
    expect_fail(&none, AT_OPEN, dir, "not a regular file", "a directory");

    /* NaN is no data: stored 0, valid values 1..65535 over the finite
     * min/max (or --range), the mapping's 0 one step of 65534 below;
     * +-Inf go to the range ends and are counted. */
    for (int i = 0; i < 64; i++)
        f[i] = (float)i;
    f[21] = NAN;
    f[22] = INFINITY;
    f[23] = -INFINITY;
    tpath(p, sizeof p, "nan.f32");
    write_file(p, f, sizeof f, NULL, 0);
    struct vol_opts fo = {.path = p, .dims = {4, 4, 4}, .type = BW_F32};
    for (int ranged = 0; ranged < 2; ranged++) {
        uint16_t got[64];
        fo.have_range = ranged;
        fo.range[0] = 0;
        fo.range[1] = 63;
        struct vol *nv = vol_open(&fo);
        assert_non_null(nv);
        const struct vol_info *ni = vol_info(nv);
        assert_int_equal(ni->nodata, 1);
        assert_true(fabs(ni->map_lo - (0 - 63.0 / 65534)) < 1e-12 && ni->map_hi == 63);
        assert_int_equal(vol_read_slices(nv, 4, got), 0);
        assert_int_equal(got[21], 0);
        assert_int_equal(got[22], 65535);
        assert_int_equal(got[23], 1);
        assert_int_equal(got[0], 1);
        assert_int_equal(got[63], 65535);
        for (int i = 0; i < 64; i++)
            if (i < 21 || i > 23)
                assert_int_equal(got[i], 1 + (int)lround(i / 63.0 * 65534));
        assert_int_equal(ni->nan_count, 1);
        assert_int_equal(ni->inf_count, 2);
        vol_close(nv);
    }
    /* Without NaN, +-Inf alone: the plain mapping, ends 0 and 65535. */
    f[21] = 21;
    write_file(p, f, sizeof f, NULL, 0);
    fo.have_range = 0;
    {
        uint16_t got[64];
        struct vol *nv = vol_open(&fo);
        assert_non_null(nv);
        assert_int_equal(vol_info(nv)->nodata, 0);
        assert_int_equal(vol_read_slices(nv, 4, got), 0);
        assert_int_equal(got[22], 65535);
        assert_int_equal(got[23], 0);
        assert_int_equal(got[21], (int)lround(21 / 63.0 * 65535));
        assert_int_equal(vol_info(nv)->inf_count, 2);
        vol_close(nv);
    }
    /* Nothing finite at all: one line, at open. */
    for (int i = 0; i < 64; i++)
        f[i] = i % 2 ? NAN : INFINITY;
    write_file(p, f, sizeof f, NULL, 0);
    expect_fail(&fo, AT_OPEN, "nan.f32", "no finite voxel: all 64 voxels are NaN or "
                "infinite", "all NaN/Inf");

    /* Bad options. */
    fo.have_range = 1;
    fo.range[0] = 2;
    fo.range[1] = 2;
    expect_fail(&fo, AT_OPEN, "nan.f32", "--range 2,2", "range empty");
    fo.have_range = 0;
    fo.have_spacing = 1;
    fo.spacing[0] = 1, fo.spacing[1] = -1, fo.spacing[2] = 1;
    expect_fail(&fo, AT_OPEN, "nan.f32", "--spacing", "spacing negative");
    struct vol_opts empty = {0};
    expect_fail(&empty, AT_OPEN, NULL, "no input", "no input");
}

/* Reading in uneven batches gives the same bytes as one read. */
static void test_batches(void **state)
{
    static const char hdr[] = "NRRD0004\ntype: int16\ndimension: 3\n"
        "sizes: 7 300 5\nendian: little\nencoding: gzip\n\n";
    int16_t v[NVOX];
    unsigned char *bytes;
    char p[512];
    uint16_t *all, part[NVOX];
    struct vol_info info;
    struct vol *vol;
    (void)state;

    for (size_t i = 0; i < NVOX; i++)
        v[i] = pat_i16(i * 5);
    bytes = encode(v, NVOX, 2, 0);
    tpath(p, sizeof p, "batch.nrrd");
    write_gz(p, hdr, strlen(hdr), bytes, sizeof v);
    free(bytes);
    struct vol_opts o = {.path = p};
    assert_int_equal(read_volume(&o, NZ, (void **)&all, &info), OK);
    vol = vol_open(&o);
    assert_non_null(vol);
    assert_int_equal(vol_read_slices(vol, 1, part), 0);
    assert_int_equal(vol_read_slices(vol, 0, part + NX * NY), 0);
    assert_int_equal(vol_read_slices(vol, 3, part + NX * NY), 0);
    assert_true(vol_read_slices(vol, 2, part + 4 * NX * NY) < 0);
    assert_non_null(strstr(bw_errmsg(), "slices 4..5 of 5"));
    assert_int_equal(vol_read_slices(vol, 1, part + 4 * NX * NY), 0);
    assert_memory_equal(part, all, sizeof part);
    for (size_t i = 0; i < NVOX; i++)
        assert_int_equal(all[i], i16_expect(v[i]));
    vol_close(vol);
    free(all);
}

/* Intact data but a wrong CRC in the gzip trailer, read in one batch that
 * ends exactly at the last voxel: the CRC must still be checked. */
static void test_gzip_crc_at_end(void **state)
{
    static const char hdr[] = "NRRD0004\ntype: ushort\ndimension: 3\n"
        "sizes: 128 128 32\nendian: little\nencoding: gzip\n\n";
    size_t n = 128 * 128 * 32, len;
    uint16_t *v = malloc(n * 2), *out = malloc(n * 2);
    unsigned char *all;
    char p[512];
    FILE *f;
    struct vol *vol;
    (void)state;
    assert_non_null(v);
    assert_non_null(out);
    for (size_t i = 0; i < n; i++)
        v[i] = pat_u16(i);
    tpath(p, sizeof p, "crc.nrrd");
    write_gz(p, hdr, strlen(hdr), v, n * 2);
    len = (size_t)file_len(p);
    all = malloc(len);
    assert_non_null(all);
    f = fopen(p, "rb");
    assert_non_null(f);
    assert_int_equal(fread(all, 1, len, f), len);
    fclose(f);
    all[len - 8] ^= 0x01; /* the trailer: CRC32, then the length */
    write_file(p, all, len, NULL, 0);
    free(all);

    struct vol_opts o = {.path = p};
    vol = vol_open(&o);
    assert_non_null(vol);
    bw_errclear();
    assert_true(vol_read_slices(vol, 32, out) < 0);
    assert_non_null(strstr(bw_errmsg(), "crc.nrrd: gzip error: incorrect data check"));
    vol_close(vol);
    free(v);
    free(out);
}

/* ---- fixture ---- */

static int rm_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st;
    (void)flag;
    (void)ftw;
    return remove(path);
}

static int setup(void **state)
{
    (void)state;
    snprintf(dir, sizeof dir, "/tmp/test_volume.XXXXXX");
    return mkdtemp(dir) == NULL ? -1 : 0;
}

static int teardown(void **state)
{
    (void)state;
    return nftw(dir, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_raw_u8_u16),
        cmocka_unit_test(test_raw_i16),
        cmocka_unit_test(test_raw_f32),
        cmocka_unit_test(test_nrrd_attached_raw),
        cmocka_unit_test(test_nrrd_attached_gzip),
        cmocka_unit_test(test_nrrd_detached),
        cmocka_unit_test(test_nrrd_4d_and_sniff),
        cmocka_unit_test(test_nrrd_type_spellings),
        cmocka_unit_test(test_nifti_u8_u16),
        cmocka_unit_test(test_nifti_i16_f32),
        cmocka_unit_test(test_real_ch2better),
        cmocka_unit_test(test_nrrd_malformed),
        cmocka_unit_test(test_nifti_malformed),
        cmocka_unit_test(test_raw_malformed),
        cmocka_unit_test(test_batches),
        cmocka_unit_test(test_gzip_crc_at_end),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
