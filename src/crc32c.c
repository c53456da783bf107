/* crc32c.c - CRC32C: SSE4.2 crc32 instructions when the CPU has them, else a
 * slice-by-8 table.
 *
 * One crc32 instruction takes 3 cycles to give its result to the next, so
 * a single chain of them runs at a third of the rate the CPU can issue
 * them.  Buffers of 3 LANE bytes and more are therefore done in blocks of
 * three lanes, one chain each, joined by linearity: if r(X) is the
 * register after data X from the running register and r0(X) the same from
 * 0, then r(A B) = Z_|B|(r(A)) ^ r0(B), where Z_k, the effect of k zero
 * bytes on the register, is linear and applied here through 4 tables of
 * 256 entries (one for each byte of the register).  Every rank checks
 * every brick it fetches: one chain was 9% of both cores in a disk-bound
 * frame (perf/RESULTS.md, out of core). */
#include "crc32c.h"

#include <pthread.h>
#include <string.h>

#define POLY 0x82f63b78u

static uint32_t table[8][256];
static int have_table, have_hw = -1;

static void make_table(void)
{
    for (uint32_t n = 0; n < 256; n++) {
        uint32_t c = n;
        for (int k = 0; k < 8; k++)
            c = c & 1 ? (c >> 1) ^ POLY : c >> 1;
        table[0][n] = c;
    }
    for (uint32_t n = 0; n < 256; n++)
        for (int k = 1; k < 8; k++)
            table[k][n] = (table[k - 1][n] >> 8) ^ table[0][table[k - 1][n] & 0xff];
    have_table = 1;
}

static uint32_t crc_sw(uint32_t c, const unsigned char *p, size_t n)
{
    if (!have_table)
        make_table();
    while (n >= 8) {
        uint64_t w;
        memcpy(&w, p, 8);
        w ^= c;
        c = table[7][w & 0xff] ^ table[6][(w >> 8) & 0xff] ^
            table[5][(w >> 16) & 0xff] ^ table[4][(w >> 24) & 0xff] ^
            table[3][(w >> 32) & 0xff] ^ table[2][(w >> 40) & 0xff] ^
            table[1][(w >> 48) & 0xff] ^ table[0][w >> 56];
        p += 8;
        n -= 8;
    }
    while (n--)
        c = (c >> 8) ^ table[0][(c ^ *p++) & 0xff];
    return c;
}

#if defined(__x86_64__)
#define LANE 8192

/* zeros[0]: Z_LANE, zeros[1]: Z_2LANE, each as 4 byte tables */
static uint32_t zeros[2][4][256];
static pthread_once_t zeros_once = PTHREAD_ONCE_INIT;

/* The register after k zero bytes from register r (k a multiple of 8). */
__attribute__((target("sse4.2")))
static uint32_t after_zeros(uint32_t r, size_t k)
{
    uint64_t c = r;
    for (size_t i = 0; i < k; i += 8)
        c = __builtin_ia32_crc32di(c, 0);
    return (uint32_t)c;
}

static void make_zeros(void)
{
    for (int z = 0; z < 2; z++) {
        uint32_t basis[32];
        for (int b = 0; b < 32; b++)
            basis[b] = after_zeros(1u << b, (size_t)(z + 1) * LANE);
        for (int k = 0; k < 4; k++)
            for (uint32_t v = 0; v < 256; v++) {
                uint32_t x = 0;
                for (int j = 0; j < 8; j++)
                    if (v >> j & 1)
                        x ^= basis[8 * k + j];
                zeros[z][k][v] = x;
            }
    }
}

/* Z_LANE (z = 0) or Z_2LANE (z = 1) of register r */
static uint32_t shift(int z, uint32_t r)
{
    return zeros[z][0][r & 0xff] ^ zeros[z][1][(r >> 8) & 0xff] ^ zeros[z][2][(r >> 16) & 0xff] ^
           zeros[z][3][r >> 24];
}

__attribute__((target("sse4.2")))
static uint32_t crc_hw(uint32_t c, const unsigned char *p, size_t n)
{
    if (n >= 3 * LANE)
        pthread_once(&zeros_once, make_zeros);
    while (n >= 3 * LANE) {
        uint64_t a = c, b = 0, d = 0;
        for (size_t i = 0; i < LANE; i += 8) {
            uint64_t wa, wb, wd;
            memcpy(&wa, p + i, 8);
            memcpy(&wb, p + LANE + i, 8);
            memcpy(&wd, p + 2 * LANE + i, 8);
            a = __builtin_ia32_crc32di(a, wa);
            b = __builtin_ia32_crc32di(b, wb);
            d = __builtin_ia32_crc32di(d, wd);
        }
        c = shift(1, (uint32_t)a) ^ shift(0, (uint32_t)b) ^ (uint32_t)d;
        p += 3 * LANE;
        n -= 3 * LANE;
    }
    uint64_t c64 = c;
    while (n >= 8) {
        uint64_t w;
        memcpy(&w, p, 8);
        c64 = __builtin_ia32_crc32di(c64, w);
        p += 8;
        n -= 8;
    }
    c = (uint32_t)c64;
    while (n--)
        c = __builtin_ia32_crc32qi(c, *p++);
    return c;
}
#endif

uint32_t crc32c_portable(uint32_t crc, const void *data, size_t n)
{
    return ~crc_sw(~crc, data, n);
}

uint32_t crc32c(uint32_t crc, const void *data, size_t n)
{
    uint32_t c = ~crc;
#if defined(__x86_64__)
    if (have_hw < 0) {
        __builtin_cpu_init();
        have_hw = __builtin_cpu_supports("sse4.2");
    }
    if (have_hw)
        return ~crc_hw(c, data, n);
#endif
    return ~crc_sw(c, data, n);
}
