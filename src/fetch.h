/*
 * fetch.h - where a brick payload comes from on this rank: the RAM cache,
 * else the local store (replicated part or a shard this rank owns), else a
 * remote owner through a callback (dist.c plugs in MPI_Get there).  Every
 * payload that enters the cache from disk or the network has its CRC
 * checked.
 *
 * Damaged bricks.  A payload whose CRC does not match never enters the
 * cache.  The brick is remembered as damaged for the rest of the run (never
 * read again), its nearest intact ancestor is found (each candidate
 * acquired, so checked), and one line goes to stderr:
 *   [rank R] corrupt brick ID level L (X,Y,Z): FILE offset O: expected CRC
 *   0xE, got 0xA (local read|MPI Get); drawn from ancestor A level LA
 * or "...; no intact ancestor: drawn empty".  acquire() of a damaged brick
 * returns NULL and the source's stand_in() names the ancestor (render.h).
 */
#ifndef FETCH_H
#define FETCH_H

#include "render.h"
#include "store.h"

#include <stddef.h>
#include <stdint.h>

struct fetch_remote {
    void *ctx;
    /* 1 when this rank reads shard k from its own disk. */
    int (*owns_shard)(void *ctx, int shard);
    /* Starts fetching brick id (n bytes) into buf; returns a handle >= 0 or
     * a negative BW_E* code.  NULL when there is no remote side. */
    int (*start)(void *ctx, int64_t id, void *buf, size_t n);
    /* Waits for handle: 0 when the bytes are in buf, else a negative BW_E*
     * code (the bytes are not to be used). */
    int (*wait)(void *ctx, int handle);
    /* Optional (NULL: a failed wait always ends the Get).  After wait
     * failed: 1 while the Get may still write into its buf -- the handle
     * stays held and buf must stay allocated and unused; ask again later --
     * 0 once it cannot (the handle is given back). */
    int (*pending)(void *ctx, int handle);
    /* Optional: lets the remote side serve others (between brick launches;
     * fetcher_source() passes it on as brick_source.poll). */
    void (*poll)(void *ctx);
};

struct fetch_stats {
    uint64_t ram_hits, ram_misses;
    uint64_t ram_hit_bytes;    /* payload bytes of the RAM hits */
    uint64_t local_reads, local_bytes;
    uint64_t remote_gets, remote_bytes;
    double local_s, remote_s;
    size_t ram_peak;
    uint64_t corrupt_bricks;   /* distinct bricks found damaged, each once */
};

struct fetcher;

/* ram_budget bytes of RAM cache; remote may be NULL (everything local).
 * NULL with message. */
struct fetcher *fetcher_create(struct store *s, size_t ram_budget,
                               const struct fetch_remote *remote);
void fetcher_destroy(struct fetcher *f);
/* The brick_source view of f, for renderer_create(). */
void fetcher_source(struct fetcher *f, struct brick_source *src);
void fetcher_get_stats(const struct fetcher *f, struct fetch_stats *st);
/* Starts the next frame of the RAM cache's replacement order
 * (ramcache_frame_begin): call once per rendered frame, before its first
 * tile, so that a frame whose bricks exceed --ram-mem keeps a stable part
 * of them cached for the next one. */
void fetcher_frame_begin(struct fetcher *f);

#endif
