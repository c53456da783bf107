/*
 * pagekeep.h - the kernel's page cache as a third brick cache, under a
 * byte budget and the replacement order of cachepol.h.
 *
 * Why: a frame whose shard bytes exceed the page cache walks them in (nearly)
 * the same order every frame, and the kernel's LRU then does what plain LRU
 * does in the brick caches: each page is reclaimed just before the next
 * frame reads it again, so every frame reads every byte from the disk (level
 * 6 of perf/outofcore.sh: 32 GB a frame through 24 GB of memory).
 *
 * How: this is a ledger, not a cache -- it holds no bytes.  It records the
 * bricks this rank has read through the page cache (shard reads: its own
 * shards and those of its node, --node-read), charged their size, with the
 * order of cachepol.h (the brick just read is used now).  When a read would
 * take the ledger over its budget, the victims cachepol picks are forgotten
 * and their pages dropped (the drop callback: store_drop_brick, i.e.
 * posix_fadvise DONTNEED).  So the page cache holds the part of the frame
 * the ledger keeps -- across frames, a stable part, as the RAM cache does
 * -- and the rest streams through it, dropped behind the reads instead of
 * being found by the kernel's reclaim.  While everything read fits the
 * budget nothing is ever dropped: the kernel's own policy is untouched.
 *
 * Measured at level 6 of perf/outofcore.sh (perf/RESULTS.md, the page
 * cache as a third cache): the disk read 30% fewer bytes and the system
 * time fell from about 60% to 44%, but the disk's rate fell with the
 * bytes, so frames were no slower and at most a little faster.  Keeping
 * the lowest-placed bricks instead (a heap by shard offset, so that the
 * disk reads the rest in long runs) measured the same, so the ledger keeps
 * the brick caches' order.  With direct reads (fetch.h, fetcher_set_direct)
 * the fetcher asks first (pagekeep_admits) and reads a brick that would
 * only stream through the page cache past it (pagekeep_skip): the same
 * stable part is kept, and nothing needs dropping behind the stream.
 *
 * A brick the ledger holds when it is read again was, as far as the ledger
 * knows, read from memory, not the disk (pagekeep_read's 1, counted as a
 * hit).  The kernel may still have reclaimed it under pressure from others
 * (then the count is optimistic), and another rank on the node may drop a
 * brick both read; the budget is meant to leave the kernel room
 * (render --page-mem).  Not thread safe.
 */
#ifndef PAGEKEEP_H
#define PAGEKEEP_H

#include <stddef.h>
#include <stdint.h>

struct pagekeep;

struct pagekeep_stats {
    uint64_t reads, hits;          /* pagekeep_read calls; those it held */
    uint64_t read_bytes, hit_bytes;
    uint64_t drops, drop_bytes;    /* bricks dropped (victims and refusals) */
    uint64_t skips, skip_bytes;    /* reads past the page cache (pagekeep_skip) */
    size_t bytes, budget;          /* held now; the budget */
};

/* A ledger for brick ids in [0, nbricks) holding at most budget bytes;
 * drop(ctx, id) is called for each brick whose pages are to go.  NULL on
 * no memory (with a message). */
struct pagekeep *pagekeep_create(int64_t nbricks, size_t budget,
                                 void (*drop)(void *ctx, int64_t id), void *ctx);
void pagekeep_destroy(struct pagekeep *k);
/* Starts the next frame of the replacement order (cachepol_frame_begin). */
void pagekeep_frame_begin(struct pagekeep *k);
/* Brick id (size bytes) has just been read through the page cache: 1 when
 * the ledger held it, 0 when not.  It is then held as used now, after the
 * victims that make room for it are dropped; a brick larger than the
 * budget, or one whose record cannot be allocated, is dropped itself. */
int pagekeep_read(struct pagekeep *k, int64_t id, size_t size);
/* Direct reads.  1 when a read of brick id (size bytes) through the page
 * cache is worth keeping: the ledger holds it, or it fits, or the first
 * victim it would evict is stale or overdue (cachepol_is_old: most likely
 * out of the view).  0 when the brick would only take the streaming slot
 * -- evicted by the next read, its pages dropped behind it -- so that a
 * read past the page cache (O_DIRECT) gets the same pictures and keeps the
 * same bricks without the page cache's costs; the caller then reports it
 * with pagekeep_skip() instead of pagekeep_read().  No change to the
 * order. */
int pagekeep_admits(const struct pagekeep *k, int64_t id, size_t size);
/* A brick of size bytes was read past the page cache: counted in reads
 * and skips, held nowhere. */
void pagekeep_skip(struct pagekeep *k, size_t size);
/* 1 when the ledger holds id (no change to the order). */
int pagekeep_holds(const struct pagekeep *k, int64_t id);
void pagekeep_get_stats(const struct pagekeep *k, struct pagekeep_stats *st);
/* Checks the order's invariants (cachepol_check) and that the held bytes
 * are those of the records and within the budget.  0, or -BW_ERANGE with
 * a message.  For tests. */
int pagekeep_check(const struct pagekeep *k);

/* render --page-mem auto: 3/4 of what `available` bytes leave after
 * `ranks` ranks' caches of `caches` bytes each, shared by them; 0 when
 * nothing is left (ranks < 1 counts as 1).  The quarter is the kernel's
 * room: the ranks' other memory, the readahead windows, everyone else. */
size_t pagekeep_auto_budget(size_t available, int ranks, size_t caches);
/* MemAvailable of /proc/meminfo in bytes: 0, or -BW_EIO (no such file or
 * line; no message). */
int pagekeep_mem_available(size_t *out);

#endif
