/*
 * prep.h - the preprocessing job as a library call: open the input, plan the
 * store, stream slices through the bricker, commit atomically.  Used by
 * brickwall-prep and by tests that need a store.
 */
#ifndef PREP_H
#define PREP_H

#include "volume.h"

#include <stddef.h>
#include <stdint.h>

struct prep_opts {
    struct vol_opts vol;
    const char *out;          /* store directory */
    int brick;                /* default 64 when 0 */
    int shards;               /* default 1 when 0 */
    size_t mem;               /* default 1 GiB when 0 */
    size_t replicated_max;    /* default STORE_REPLICATED_MAX when 0 */
    int force;
    int progress;             /* progress bar on stderr */
    const char *provenance;   /* command line for the metadata, may be NULL */
    volatile int *interrupted;/* set asynchronously to abort; may be NULL */
};

struct prep_result {
    int64_t dims[3];
    int levels;
    int64_t bricks;
    uint64_t input_bytes, store_bytes;
    double seconds;
    const char *stored_type, *input_type;
    int have_range;           /* the mapping is a declared range */
    double map_lo, map_hi;    /* the store's value mapping */
    int64_t clamped;          /* voxels outside the declared range, clamped */
    int nodata;               /* stored 0 is no data */
    int64_t nan_count;        /* NaN voxels, stored as no data */
    int64_t inf_count;        /* +-Inf voxels, stored at the range ends */
};

/* Runs the job.  0, or a negative BW_E* code with the message; on failure
 * no store appears at o->out (an existing one is untouched). */
int prep_store(const struct prep_opts *o, struct prep_result *r);

#endif
