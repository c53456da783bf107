/* seedgen - writes the binary seed inputs of the fuzz harnesses (run by
 * tests/fuzz/mkseeds.sh, not by the tests):
 *   seedgen tiff OUT W H PAGES BITS FMT TILE COMP [DESC]
 *       grey TIFF through libtiff: FMT 1 uint, 2 int, 3 float; TILE 0 for
 *       strips of 2 rows, else the tile edge; COMP a libtiff scheme number
 *   seedgen nifti OUT TYPE BIG GZ   a 3x2x2 NIfTI-1 (TYPE a datatype code)
 *   seedgen gzip IN OUT              IN's bytes gzip-compressed
 *   seedgen store STORE OUT          STORE packed as fuzz_store's input
 */
#define _POSIX_C_SOURCE 200809L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <tiffio.h>
#include <zlib.h>

static int tiff(char **a, int n)
{
    uint32_t w = (uint32_t)atoi(a[1]), h = (uint32_t)atoi(a[2]);
    int pages = atoi(a[3]), bits = atoi(a[4]), fmt = atoi(a[5]);
    int tile = atoi(a[6]), comp = atoi(a[7]);
    TIFF *t = TIFFOpen(a[0], "w");
    size_t bps = (size_t)bits / 8;
    if (!t)
        return 1;
    for (int p = 0; p < pages; p++) {
        TIFFSetField(t, TIFFTAG_IMAGEWIDTH, w);
        TIFFSetField(t, TIFFTAG_IMAGELENGTH, h);
        TIFFSetField(t, TIFFTAG_BITSPERSAMPLE, bits);
        TIFFSetField(t, TIFFTAG_SAMPLEFORMAT, fmt);
        TIFFSetField(t, TIFFTAG_SAMPLESPERPIXEL, 1);
        TIFFSetField(t, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
        TIFFSetField(t, TIFFTAG_COMPRESSION, comp);
        TIFFSetField(t, TIFFTAG_XRESOLUTION, 2.0);
        TIFFSetField(t, TIFFTAG_YRESOLUTION, 4.0);
        TIFFSetField(t, TIFFTAG_RESOLUTIONUNIT, RESUNIT_CENTIMETER);
        if (p == 0 && n > 8)
            TIFFSetField(t, TIFFTAG_IMAGEDESCRIPTION, a[8]);
        if (tile) {
            size_t ts = (size_t)tile * tile * bps;
            unsigned char *buf = malloc(ts);
            TIFFSetField(t, TIFFTAG_TILEWIDTH, tile);
            TIFFSetField(t, TIFFTAG_TILELENGTH, tile);
            for (uint32_t k = 0; k < TIFFNumberOfTiles(t); k++) {
                for (size_t i = 0; i < ts; i++)
                    buf[i] = (unsigned char)(i * 7 + k + p);
                TIFFWriteEncodedTile(t, k, buf, (tmsize_t)ts);
            }
            free(buf);
        } else {
            size_t rs = w * bps;
            unsigned char *row = malloc(rs);
            TIFFSetField(t, TIFFTAG_ROWSPERSTRIP, 2);
            for (uint32_t y = 0; y < h; y++) {
                for (size_t i = 0; i < rs; i++)
                    row[i] = (unsigned char)(i * 3 + y + p);
                TIFFWriteScanline(t, row, y, 0);
            }
            free(row);
        }
        TIFFWriteDirectory(t);
    }
    TIFFClose(t);
    return 0;
}

static void put16(unsigned char *p, int v, int big)
{
    p[big ? 1 : 0] = (unsigned char)v;
    p[big ? 0 : 1] = (unsigned char)(v >> 8);
}

static void put32(unsigned char *p, uint32_t v, int big)
{
    for (int i = 0; i < 4; i++)
        p[big ? 3 - i : i] = (unsigned char)(v >> (8 * i));
}

static void putf(unsigned char *p, float f, int big)
{
    uint32_t u;
    memcpy(&u, &f, 4);
    put32(p, u, big);
}

static int nifti(char **a)
{
    int type = atoi(a[1]), big = atoi(a[2]), gz = atoi(a[3]);
    int bits = type == 2 ? 8 : type == 16 ? 32 : 16;
    unsigned char f[352 + 12 * 4];
    size_t n = 352 + (size_t)12 * (size_t)bits / 8;
    memset(f, 0, sizeof f);
    put32(f, 348, big);
    put16(f + 40, 3, big);
    put16(f + 42, 3, big);
    put16(f + 44, 2, big);
    put16(f + 46, 2, big);
    put16(f + 70, type, big);
    put16(f + 72, bits, big);
    for (int i = 0; i < 3; i++)
        putf(f + 80 + 4 * i, 0.5f + (float)i, big);
    putf(f + 108, 352.0f, big);
    putf(f + 112, type == 4 ? 2.0f : 0.0f, big);
    putf(f + 116, type == 4 ? -10.0f : 0.0f, big);
    memcpy(f + 344, "n+1", 4);
    for (size_t i = 352; i < n; i++)
        f[i] = (unsigned char)(i * 13);
    if (type == 16)
        for (size_t i = 352; i < n; i += 4)
            putf(f + i, (float)i * 0.25f, big);
    if (gz) {
        gzFile g = gzopen(a[0], "wb");
        if (!g || gzwrite(g, f, (unsigned)n) != (int)n)
            return 1;
        return gzclose(g) != Z_OK;
    }
    FILE *o = fopen(a[0], "wb");
    if (!o || fwrite(f, 1, n, o) != n)
        return 1;
    return fclose(o) != 0;
}

static unsigned char *slurp(const char *path, size_t *n)
{
    FILE *f = fopen(path, "rb");
    unsigned char *b;
    long len;
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    len = ftell(f);
    rewind(f);
    b = malloc((size_t)len + 1);
    if (fread(b, 1, (size_t)len, f) != (size_t)len)
        len = 0;
    fclose(f);
    *n = (size_t)len;
    return b;
}

static int gzip(char **a)
{
    size_t n;
    unsigned char *b = slurp(a[0], &n);
    gzFile g = gzopen(a[1], "wb");
    if (!b || !g || gzwrite(g, b, (unsigned)n) != (int)n)
        return 1;
    free(b);
    return gzclose(g) != Z_OK;
}

/* A segment: u16 length, then the bytes (a data file without the zeros
 * between its 64-byte header and byte 4096). */
static void segment(FILE *o, const unsigned char *b, size_t n, int data)
{
    size_t len = data && n >= 4096 ? 64 + (n - 4096) : n;
    fputc((int)(len & 0xff), o);
    fputc((int)(len >> 8), o);
    if (data && n >= 4096) {
        fwrite(b, 1, 64, o);
        fwrite(b + 4096, 1, n - 4096, o);
    } else {
        fwrite(b, 1, n, o);
    }
}

static int store(char **a)
{
    char p[4096];
    size_t n;
    unsigned char *b;
    FILE *o = fopen(a[1], "wb");
    if (!o)
        return 1;
    fputc(0, o);
    snprintf(p, sizeof p, "%s/index.bwi", a[0]);
    if (!(b = slurp(p, &n)))
        return 1;
    segment(o, b, n, 0);
    free(b);
    snprintf(p, sizeof p, "%s/coarse.bwd", a[0]);
    if (!(b = slurp(p, &n)))
        return 1;
    segment(o, b, n, 1);
    free(b);
    for (int k = 0; k < 4; k++) {
        snprintf(p, sizeof p, "%s/shard-%04d.bwd", a[0], k);
        if (!(b = slurp(p, &n)))
            break;
        segment(o, b, n, 1);
        free(b);
    }
    return fclose(o) != 0;
}

int main(int argc, char **argv)
{
    if (argc >= 10 && strcmp(argv[1], "tiff") == 0)
        return tiff(argv + 2, argc - 2);
    if (argc == 6 && strcmp(argv[1], "nifti") == 0)
        return nifti(argv + 2);
    if (argc == 4 && strcmp(argv[1], "gzip") == 0)
        return gzip(argv + 2);
    if (argc == 4 && strcmp(argv[1], "store") == 0)
        return store(argv + 2);
    fprintf(stderr, "usage: see the comment at the top of seedgen.c\n");
    return 2;
}
