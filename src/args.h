/*
 * args.h - parsing of command-line values shared by the programs.  Each
 * returns 0 and sets *out, or -1 (no message: the caller names the option).
 */
#ifndef ARGS_H
#define ARGS_H

#include <stddef.h>

/* "512M", "2G", "64k", "1024", optional "iB"/"B" suffix. */
int args_size(const char *s, size_t *out);
/* A decimal integer in [lo, hi]. */
int args_int(const char *s, long lo, long hi, long *out);
/* A finite number in [lo, hi]. */
int args_double(const char *s, double lo, double hi, double *out);
/* "A,B,C" of finite numbers. */
int args_triple(const char *s, double v[3]);
/* n >= 1 comma-separated finite numbers. */
int args_doubles(const char *s, int n, double *v);

#endif
