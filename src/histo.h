/*
 * histo.h - the value histogram of a store, read from its replicated
 * (coarse) levels: what the control room's transfer-function editor draws
 * under the curves.  Plain C over the store API; no MPI, no I/O beyond the
 * store's own reads of coarse.bwd, which every rank holds in memory.
 *
 * Bins: HISTO_BINS over the input range [lo, hi] of the finest level
 * (store_value_range); in stored units s (smin..smax the finest level's
 * exact stored range) a voxel falls in bin floor((s - smin) * HISTO_BINS /
 * (smax - smin)), clamped to [0, HISTO_BINS - 1] (so hi lands in the last
 * bin; a constant volume puts everything in bin 0).  Every voxel of the
 * level is counted once: bricks share their boundary voxels, and a shared
 * voxel is counted in the brick where it is the last, not the first.
 */
#ifndef HISTO_H
#define HISTO_H

#include "store.h"

#include <stdint.h>

#define HISTO_BINS 256

struct histo {
    int level;                  /* the level counted */
    int64_t dims[3];            /* its voxels along x, y, z */
    int64_t voxels;             /* counted: dims[0]*dims[1]*dims[2] less damaged */
    int64_t damaged_bricks;     /* bricks whose CRC failed (not counted) */
    double lo, hi;              /* the bins' range, input units */
    int64_t bins[HISTO_BINS];
};

/* Counts level `level` (-1: the finest replicated level) of store s into
 * *h.  The level must be replicated.  A brick that fails its CRC is left
 * out and counted in damaged_bricks.  0, or -BW_EARG (level not
 * replicated) / -BW_ENOMEM with the message recorded. */
int histo_store(struct store *s, int level, struct histo *h);

/* *h as one line of JSON, {"level":L,"dims":[x,y,z],"voxels":N,
 * "damaged_bricks":D,"lo":lo,"hi":hi,"bins":[...]}, malloc'd into *out
 * (the caller frees it).  0 or -BW_ENOMEM. */
int histo_json(const struct histo *h, char **out);

#endif
