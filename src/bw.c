/* bw.c - error recording, logging, small helpers shared by every module. */
#define _POSIX_C_SOURCE 200809L
#include "bw.h"

#include <stdarg.h>
#include <stdlib.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>
#include <time.h>

static _Thread_local char errbuf[1024];
static int log_rank = -1;

size_t bw_type_size(enum bw_type t)
{
    switch (t) {
    case BW_U8: return 1;
    case BW_U16: case BW_I16: return 2;
    case BW_F32: return 4;
    case BW_RGB8: return 3;
    case BW_RGBA8: return 4;
    }
    return 0;
}

const char *bw_type_name(enum bw_type t)
{
    switch (t) {
    case BW_U8: return "u8";
    case BW_U16: return "u16";
    case BW_I16: return "i16";
    case BW_F32: return "f32";
    case BW_RGB8: return "rgb8";
    case BW_RGBA8: return "rgba8";
    }
    return "?";
}

int bw_type_parse(const char *s, enum bw_type *t)
{
    static const struct { const char *name; enum bw_type t; } names[] = {
        {"u8", BW_U8}, {"uint8", BW_U8}, {"uchar", BW_U8}, {"unsigned char", BW_U8},
        {"uint8_t", BW_U8},
        {"u16", BW_U16}, {"uint16", BW_U16}, {"ushort", BW_U16}, {"unsigned short", BW_U16},
        {"uint16_t", BW_U16},
        {"i16", BW_I16}, {"int16", BW_I16}, {"short", BW_I16}, {"int16_t", BW_I16},
        {"signed short", BW_I16},
        {"f32", BW_F32}, {"float", BW_F32}, {"float32", BW_F32},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (strcasecmp(s, names[i].name) == 0) {
            *t = names[i].t;
            return 0;
        }
    return -BW_EARG;
}

int bw_error(int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(errbuf, sizeof errbuf, fmt, ap);
    va_end(ap);
    return -code;
}

const char *bw_errmsg(void) { return errbuf; }
void bw_errclear(void) { errbuf[0] = '\0'; }

void bw_log_set_rank(int rank) { log_rank = rank; }
int bw_log_rank(void) { return log_rank; }

void bw_log(const char *fmt, ...)
{
    char line[1200];
    va_list ap;
    int n = 0;
    if (log_rank >= 0)
        n = snprintf(line, sizeof line, "[rank %d] ", log_rank);
    va_start(ap, fmt);
    vsnprintf(line + n, sizeof line - (size_t)n, fmt, ap);
    va_end(ap);
    fprintf(stderr, "%s\n", line);
}

int bw_mul_size(size_t a, size_t b, size_t *out)
{
    if (a != 0 && b > SIZE_MAX / a)
        return -BW_ERANGE;
    *out = a * b;
    return 0;
}

int bw_grow(void *pp, int64_t *cap, int64_t need, size_t elem, int64_t first)
{
    if (need <= *cap)
        return 0;
    int64_t c = *cap > first ? *cap : first > 0 ? first : 1;
    while (c < need) {
        if (c > INT64_MAX / 2)
            return -BW_ENOMEM;
        c *= 2;
    }
    size_t bytes;
    if ((uint64_t)c > SIZE_MAX || bw_mul_size((size_t)c, elem, &bytes) < 0)
        return -BW_ENOMEM;
    void *old, *p;
    memcpy(&old, pp, sizeof old);   /* pp may point to any object pointer */
    if (!(p = realloc(old, bytes)))
        return -BW_ENOMEM;
    memcpy(pp, &p, sizeof p);
    *cap = c;
    return 0;
}

double bw_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
