/*
 * ramcache.h - host-memory brick cache: a hash by brick id under a hard
 * byte budget, with the frame-aware replacement order of cachepol.h (the
 * one the device cache follows too); an entry is pinned while a user holds
 * it and is on the eviction lists exactly when unpinned (the SQLite pcache
 * rule), so pinned entries are never evicted.
 *
 * Replacement (cachepol.h): the caller marks frames with
 * ramcache_frame_begin().  Eviction takes, in order: entries last used
 * before the previous frame (least recent first); entries used in the
 * previous frame but not yet in this one (most recent first); entries
 * loaded in this frame (most recent first); entries loaded earlier and used
 * in this frame (most recent first).  While a frame's bricks fit this is
 * LRU over what the frame does not use; when they do not, a stable prefix
 * of a repeated walk stays resident and the rest streams through, so the
 * next frame of a similar view hits about budget / working set of its
 * bytes (plain LRU: nothing).  Without frame calls everything is in frame
 * 0 and eviction is most recent first.
 *
 * The budget bounds the sum of what the entries are charged -- their
 * payload size, or a whole block with ramcache_set_block() -- and of the
 * spare blocks below; each entry also costs RAMCACHE_ENTRY_OVERHEAD bytes
 * of header (one malloc holds both), not counted.  Evicted and dropped entries are kept (within the budget) and
 * reused for the next allocation of the same size, so once the budget has
 * filled with same-sized bricks the cache allocates nothing more.  Payloads are aligned for any type (max_align_t).  Not thread
 * safe: callers that share a cache between threads hold one lock around
 * every call.
 */
#ifndef RAMCACHE_H
#define RAMCACHE_H

#include <stddef.h>
#include <stdint.h>

/* Bytes of header per entry on top of its payload (not in the budget). */
#define RAMCACHE_ENTRY_OVERHEAD 96

struct ramcache;

struct ramcache_stats {
    uint64_t hits, misses, evictions;
    uint64_t frame;             /* frames begun (ramcache_frame_begin calls) */
    size_t bytes, peak_bytes, budget;
    int64_t entries;
};

/* A cache holding at most budget bytes of payload.  NULL on no memory. */
struct ramcache *ramcache_create(size_t budget);
void ramcache_destroy(struct ramcache *c);

/* Every later allocation of at most block bytes takes a block of exactly
 * block bytes, and the budget and the byte counts are charged block bytes
 * for it (what it really holds), so that a spare block fits any brick and
 * is reused for any of them: pass the store's largest brick.  0 (the
 * default): each allocation is charged its own size and reuses only
 * spares of that size. */
void ramcache_set_block(struct ramcache *c, size_t block);
/* Starts the next frame of the replacement order (see above): call it once
 * per rendered frame, before the frame's first brick.  Pins are kept. */
void ramcache_frame_begin(struct ramcache *c);
/* Looks up id: on a hit returns its payload pinned (counts a hit).  On a miss
 * returns NULL (counts a miss). */
void *ramcache_get(struct ramcache *c, int64_t id);
/* Allocates a pinned entry of size bytes for id (which must be absent),
 * evicting unpinned entries in the replacement order as needed.  Returns
 * the payload buffer to fill, or NULL when the budget cannot be met with
 * the pinned entries held, or when id is already present (the cache is then
 * left exactly as it was), or on no memory (entries may have been evicted);
 * the reason is recorded with bw_error().  Counts neither a hit nor a miss.  The caller fills it and
 * unpins it; an entry that was never filled must be dropped with
 * ramcache_drop(). */
void *ramcache_alloc(struct ramcache *c, int64_t id, size_t size);
/* ramcache_alloc() for a brick fetched ahead of need (prefetch): succeeds
 * only when the entry fits in the free budget (spare blocks reused or
 * freed), so it never evicts an entry.  (Taking stale entries too was
 * measured to fetch 2.2x the bytes where a frame's bricks exceed the
 * budget: the frame's own reads evicted the prefetched bricks again.)
 * NULL, with no message and no entry changed, when it does not fit (or id
 * is present, or no memory). */
void *ramcache_alloc_spare(struct ramcache *c, int64_t id, size_t size);
/* Unpins id (pinned by get or alloc); once its last pin is gone it counts
 * as used in the current frame and may be evicted.  An absent or unpinned
 * id is ignored. */
void ramcache_unpin(struct ramcache *c, int64_t id);
/* Removes id (pinned or not) and keeps its block for reuse; pointers to its payload become
 * invalid.  An absent id is ignored.  Not counted as an eviction. */
void ramcache_drop(struct ramcache *c, int64_t id);
/* 1 when id is present (no statistics, no change to the order). */
int ramcache_contains(const struct ramcache *c, int64_t id);
void ramcache_get_stats(const struct ramcache *c, struct ramcache_stats *s);
/* Walks every entry and checks the invariants (the eviction lists hold
 * exactly the unpinned entries, in the order cachepol.h states; byte and
 * entry counts match; bytes <= budget).  0, or -BW_ERANGE with a message
 * naming the broken one.  O(entries); for tests and debugging. */
int ramcache_check(const struct ramcache *c);

#endif
