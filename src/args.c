/* args.c - command-line value parsing; see args.h. */
#include "args.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>

int args_size(const char *s, size_t *out)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || end == s || !(v >= 0))
        return -1;
    double m = 1;
    switch (*end) {
    case 'k': case 'K': m = 1024.0; end++; break;
    case 'm': case 'M': m = 1024.0 * 1024; end++; break;
    case 'g': case 'G': m = 1024.0 * 1024 * 1024; end++; break;
    case '\0': break;
    default: return -1;
    }
    if (*end == 'B' || (*end == 'i' && end[1] == 'B'))
        end += *end == 'B' ? 1 : 2;
    if (*end || v * m > 9e18)
        return -1;
    *out = (size_t)(v * m);
    return 0;
}

int args_int(const char *s, long lo, long hi, long *out)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi)
        return -1;
    *out = v;
    return 0;
}

int args_double(const char *s, double lo, double hi, double *out)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || end == s || *end || !isfinite(v) || !(v >= lo && v <= hi))
        return -1;
    *out = v;
    return 0;
}

int args_doubles(const char *s, int n, double *v)
{
    char *end = (char *)s;
    for (int i = 0; i < n; i++) {
        errno = 0;
        v[i] = strtod(s, &end);
        if (errno || end == s || !isfinite(v[i]))
            return -1;
        if (i < n - 1 && *end != ',')
            return -1;
        s = end + (i < n - 1);
    }
    return *end == '\0' ? 0 : -1;
}

int args_triple(const char *s, double v[3]) { return args_doubles(s, 3, v); }
