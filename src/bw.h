/*
 * bw.h - project-wide error codes, error recording and logging.
 *
 * Every library function that can fail returns 0 on success or a negative
 * BW_E* code, and records a one-line message (naming the file, the field and
 * the value) with bw_error().  The caller that decides to give up prints
 * bw_errmsg() once.  The message buffer is thread-local, so a progress thread
 * cannot clobber the render thread's message.
 */
#ifndef BW_H
#define BW_H

#include <stddef.h>
#include <stdint.h>

enum {
    BW_OK = 0,
    BW_EIO = 1,      /* read/write/open failed (errno in the message) */
    BW_EFORMAT = 2,  /* malformed input: bad magic, field, size */
    BW_ECHECKSUM = 3,/* a checksum did not match */
    BW_ENOMEM = 4,   /* allocation failed or a budget is too small */
    BW_EARG = 5,     /* bad option or argument */
    BW_ECL = 6,      /* OpenCL error */
    BW_EMPI = 7,     /* MPI error */
    BW_ERANGE = 8,   /* a size or value out of range / overflow */
};

/* Voxel types as stored (u8, u16, rgba8) or read (all).  rgb8 is 3x8-bit
 * colour as read (stored as rgba8, alpha 255); rgba8 is 4x8-bit colour,
 * r, g, b, a in that byte order. */
enum bw_type { BW_U8 = 1, BW_U16 = 2, BW_I16 = 3, BW_F32 = 4, BW_RGB8 = 5, BW_RGBA8 = 6 };

/* Bytes per voxel of a type; 0 for an unknown type. */
size_t bw_type_size(enum bw_type t);
/* "u8", "u16", "i16", "f32", "rgb8", "rgba8"; "?" for an unknown type. */
const char *bw_type_name(enum bw_type t);
/* Parses "u8|uint8|uchar", "u16|uint16|ushort", "i16|int16|short",
 * "f32|float|float32"; returns 0 and sets *t, or -BW_EARG. */
int bw_type_parse(const char *s, enum bw_type *t);

/* Records a printf-style message and returns -code (so callers can write
 * `return bw_error(BW_EFORMAT, "%s: field 'sizes': bad value '%s'", ...)`). */
int bw_error(int code, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
/* The last recorded message of this thread ("" if none). */
const char *bw_errmsg(void);
/* Clears the recorded message. */
void bw_errclear(void);

/* Logging to stderr with a "[rank N] " prefix once bw_log_rank() was set
 * (>= 0).  Library code never prints to stdout. */
void bw_log_set_rank(int rank);
/* The rank bw_log_set_rank() set (-1: none, a single-rank run). */
int bw_log_rank(void);
void bw_log(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

/* Overflow-checked size arithmetic: return 0 on success, -BW_ERANGE on
 * overflow (no message recorded; callers name the field). */
int bw_mul_size(size_t a, size_t b, size_t *out);

/* Array growth.  pp points to an array pointer (any element type) whose
 * array holds *cap elements of elem bytes; makes room for at least need,
 * doubling from max(*cap, first).  0, or -BW_ENOMEM with the array and *cap
 * unchanged (no message recorded; callers name what did not fit). */
int bw_grow(void *pp, int64_t *cap, int64_t need, size_t elem, int64_t first);

/* Monotonic wall clock in seconds. */
double bw_now(void);

#endif
