/*
 * fuzz_common.h - what the libFuzzer harnesses (tests/fuzz/fuzz_*.c) share:
 * a per-process scratch directory for parsers that read files, and the
 * checks every harness applies to a volume reader's result.
 *
 * The scratch directory is /dev/shm/bwfuzz.PID (or /tmp/bwfuzz.PID without
 * /dev/shm), created on first use and removed, with everything written into
 * it, when the process exits normally (a crashed fuzzer's is removed by the
 * next one to start).  A failure of the scratch I/O itself
 * aborts: it is the harness's fault, not the parser's.
 */
#ifndef FUZZ_COMMON_H
#define FUZZ_COMMON_H

#include <stddef.h>
#include <stdint.h>

struct vol_opts;

/* The scratch directory's path/name (name may hold one "sub/" part, whose
 * folder is created).  The string stays valid until the next call. */
const char *fuzz_path(const char *name);
/* Writes n bytes as scratch file name (replacing it); returns its path (valid
 * until the next fuzz_path/fuzz_write call). */
const char *fuzz_write(const char *name, const void *data, size_t n);
/* Removes scratch file name if it exists. */
void fuzz_remove(const char *name);

/* Opens the volume o describes; when it opens, checks vol_info against the
 * contract (dims >= 1, spacing finite and > 0, stored type u8/u16, a
 * finite non-empty value mapping) and, for volumes of at most 4 Mi voxels,
 * reads every slice.  Aborts on a broken promise; a refused input is fine.
 * Returns 1 when the volume opened. */
int fuzz_volume(const struct vol_opts *o);

/* Aborts with msg (and the file and line) when cond is false. */
#define FUZZ_CHECK(cond, msg) \
    ((cond) ? (void)0 : fuzz_fail(__FILE__, __LINE__, (msg)))
void fuzz_fail(const char *file, int line, const char *msg)
    __attribute__((noreturn));

#endif
