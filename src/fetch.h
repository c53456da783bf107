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
    /* prefetch by coherence (fetcher_predict): bricks and bytes fetched
     * ahead of need (also counted in local_* / remote_*), and the bytes of
     * those that a later acquire() then found in the RAM cache */
    uint64_t prefetch_bricks, prefetch_bytes, prefetch_used_bytes;
    uint64_t readahead_bytes;  /* own-shard bytes hinted (fetcher_readahead) */
    /* of local_bytes: the shard bytes the page-cache ledger held when they
     * were read (fetcher_set_page_budget): from memory, not the disk */
    uint64_t page_hit_bytes;
    /* of local_bytes: read past the page cache (fetcher_set_direct), in
     * direct_reads requests (a run of bricks is one) */
    uint64_t direct_bytes, direct_reads;
};

struct fetcher;

/* ram_budget bytes of RAM cache; remote may be NULL (everything local).
 * NULL with message. */
struct fetcher *fetcher_create(struct store *s, size_t ram_budget,
                               const struct fetch_remote *remote);
void fetcher_destroy(struct fetcher *f);
/* The brick_source view of f, for renderer_create().  Its poll hook is set
 * when the remote side has one, or prefetch from the poll hook or owner
 * readahead is on (fetch.h below: turn those on first). */
void fetcher_source(struct fetcher *f, struct brick_source *src);
void fetcher_get_stats(const struct fetcher *f, struct fetch_stats *st);
/* Starts the next frame of the RAM cache's replacement order
 * (ramcache_frame_begin): call once per rendered frame, before its first
 * tile, so that a frame whose bricks exceed --ram-mem keeps a stable part
 * of them cached for the next one. */
void fetcher_frame_begin(struct fetcher *f);
/* The page cache as a third cache (pagekeep.h): budget bytes of the shard
 * bricks this rank reads stay in the kernel's page cache, in the brick
 * caches' order, and the pages of the others are dropped behind the reads
 * (store_drop_brick), so that a frame whose shard bytes exceed the page
 * cache reads a stable part of them from memory every frame.  0 (the
 * default): no ledger, the kernel's own policy.  Replaces an earlier
 * ledger.  0, or -BW_ENOMEM with a message. */
int fetcher_set_page_budget(struct fetcher *f, size_t budget);
/* Direct reads, nthreads > 0: the bricks of this rank's own shards (and
 * its node's, fetcher_read_shard) that a tile is about to draw are read on
 * nthreads threads of their own (reader.h), in the pipeline the Gets use
 * (FETCH_AHEAD requests in flight in all), and those the page-cache ledger
 * would not keep (pagekeep_admits; all of them without a ledger) are read
 * past the page cache (store_read_brick_direct), as are such bricks read
 * on demand.  A read ahead past the page cache takes with it the bricks
 * beside it in its shard's file that the list draws soon, in one request
 * of up to 4 MiB (store_read_run_direct; stat direct_reads counts the
 * requests).  Why: a frame that streams from the disk through the page cache
 * pays the kernel about a CPU-second a GB to fill and reclaim it
 * (perf/RESULTS.md, out of core: direct reads).  Pictures are the same.
 * 0 turns it off (the default).  0, or -BW_ENOMEM with a message. */
int fetcher_set_direct(struct fetcher *f, int nthreads);
/* Node reads: this rank reads shard k's bricks from the shard's file (the
 * store's reads, counted as local) rather than asking the remote side.
 * For a shard whose owner shares this node, so that the file and its page
 * cache are the very ones the owner's window maps (render --node-read).
 * 0, or -BW_EARG / -BW_ENOMEM. */
int fetcher_read_shard(struct fetcher *f, int shard);

/*
 * Prefetch by coherence.  The driver predicts the bricks this rank will
 * draw in the next frame (the next camera of an orbit or --path, or the
 * last motion extrapolated) and hands them over in draw order; while the
 * current frame's launches run, fetcher_prefetch() -- called from the
 * source's poll hook between brick launches, and by the driver -- reads
 * them into the RAM cache.  A prefetched brick only takes free budget
 * (ramcache_alloc_spare: it evicts nothing), so prefetch never costs the
 * current frame a hit and stays inside --ram-mem.  Nor does it run while the frame's bricks
 * exceed the RAM budget (a demand read evicted in this frame or the one
 * before): the current frame's own reads would evict the prefetched bricks
 * again before use (measured: 2.2x the bytes fetched).  Damaged or failing
 * bricks are left for the acquire() that needs them (which reports them).
 */
/* Replaces the prediction with ids[0..n) (copied): the unfetched part of
 * the earlier one is dropped.  0, or -BW_ENOMEM with a message (no
 * prediction then). */
int fetcher_predict(struct fetcher *f, const int64_t *ids, int64_t n);
/* Drops the prediction (a command changed the view): nothing of it is
 * fetched after this call. */
void fetcher_predict_cancel(struct fetcher *f);
/* Fetches up to max bricks of the prediction (those not cached yet) into
 * the RAM cache; stops early at the first that does not fit.  Returns the
 * bricks fetched (0 when there is nothing left to do or no room). */
int64_t fetcher_prefetch(struct fetcher *f, int64_t max);
/* Bricks fetched per poll (brick_source.poll, between brick launches):
 * 0 turns prefetch from the poll hook off (the default).  Set it before
 * fetcher_source(). */
void fetcher_set_prefetch_per_poll(struct fetcher *f, int n);
/* Bricks of the prediction not yet considered (0: done or cancelled). */
int64_t fetcher_predict_left(const struct fetcher *f);
/*
 * Owner readahead (a disk-bound frame at the disk's speed; readahead.h has
 * the why and the pace).  ids[0..n) are the bricks of this rank's own
 * shards that some tile of the frame draws, pos[i] in [0, 1] where in its
 * tile's walk it comes, own_bricks the bricks this rank's own tiles draw;
 * brick_source.poll (one call after each launch) moves the window on.  The
 * hints are issued by a thread of the fetcher's (started at the first plan
 * with readahead on), READAHEAD_WINDOW bytes ahead of this rank's position
 * in batches of READAHEAD_BATCH.  The caller should also have turned the
 * kernel's own readahead off on the shards (store_set_hinted): the hints
 * say exactly what to read.  Replaces the earlier plan.  0, or -BW_ENOMEM
 * with a message (no plan).
 */
/* On or off (the default: off, and fetcher_readahead() plans nothing). */
void fetcher_set_readahead(struct fetcher *f, int on);
int fetcher_readahead(struct fetcher *f, const int64_t *ids, const float *pos, int64_t n,
                      int64_t own_bricks);
/* Waits until the hint thread has hinted what the window covers now (for
 * tests; a no-op without a plan). */
void fetcher_readahead_sync(struct fetcher *f);
/* 1 when no disk need read brick id for this rank now: it is in the RAM
 * cache, or the page-cache ledger keeps its pages (fetcher_set_page_budget)
 * -- a requester leaves it out of the owners' readahead. */
int fetcher_has(const struct fetcher *f, int64_t id);
/* 1 when direct reads are on (fetcher_set_direct) and this rank reads
 * sharded brick id from its file itself, on its reader threads: no owner
 * need hint it (a hint would fill the page cache with pages a direct read
 * then reads from the disk again). */
int fetcher_reads_itself(const struct fetcher *f, int64_t id);
/* Observer for tests and traces: called with each brick prefetched. */
void fetcher_set_prefetch_hook(struct fetcher *f, void (*hook)(void *ctx, int64_t id),
                               void *ctx);

#endif
