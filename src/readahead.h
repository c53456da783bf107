/*
 * readahead.h - owner readahead: a thread that has the kernel read this
 * rank's shard bricks into the page cache just ahead of the ranks that
 * will ask for them.
 *
 * Why.  Other ranks read this rank's shards with one-sided Gets, and a Get
 * of a brick that is not in the page cache faults the owner's mapping in
 * inside the Get: one brick at a time, synchronous, while the requester
 * waits.  With the kernel's own read-around on (8 MiB a fault here) a
 * frame larger than the page cache read twice its bytes from the disk
 * (perf/RESULTS.md, out of core).  The owner knows what will be asked of
 * it and roughly when, because before each frame every rank sends it the
 * bricks of its shards that it will fetch (not cached there), with their
 * places in its walk (render_main.c, dist_exchange); so it hints them
 * (store_advise: sorted, merged runs, posix_fadvise WILLNEED) in walk
 * order, READAHEAD_WINDOW bytes ahead, and the Gets find them in memory.
 * With direct reads on (fetch.h) a rank leaves out the bricks it reads
 * from the files itself (node reads): its reader threads read them ahead,
 * and a hint would only fill pages that a direct read does not use.
 *
 * Pace.  The walks run at about the same pace on every rank, so this
 * rank's own progress -- readahead_tick(), once per brick it draws, out of
 * `own` bricks its tiles draw -- stands for the requesters'.  The hints
 * are issued from a thread of their own because posix_fadvise blocks while
 * the disk's queue is full: issued between brick launches they stalled the
 * owner's drawing (kernel_s 3x) and so everyone's.
 *
 * Thread safety: one caller thread (the renderer's) calls everything here;
 * the hint thread only reads the plan under the lock and calls
 * store_advise(), which only reads the store's brick table and shard file
 * descriptors (opened before the plan: store_open_shard()).
 */
#ifndef READAHEAD_H
#define READAHEAD_H

#include "store.h"

#include <stdint.h>

/* The renderer's window and batch (readahead_create): 256 MiB a rank.
 * With the requesters' miss lists, 1 GiB windows hinted a level-6 Get 4 s
 * ahead at the median, and many of the pages were gone by then: 256 MiB
 * had 40% fewer major faults and frames as fast (perf/RESULTS.md, out of
 * core).  Before the lists, 256 MiB had left the disk idle more. */
#define READAHEAD_WINDOW ((int64_t)256 << 20)
#define READAHEAD_BATCH ((int64_t)16 << 20)

struct readahead;

/* Starts the hint thread over s (whose shards stay open for its life):
 * the plan is hinted `window` bytes ahead of this rank's position, in
 * hints of at least `batch` bytes (fewer only at the plan's end).  NULL
 * with message. */
struct readahead *readahead_create(struct store *s, int64_t window, int64_t batch);
/* Stops and joins the thread (a hint in progress finishes first). */
void readahead_destroy(struct readahead *ra);
/* Replaces the plan: ids[0..n) the bricks of this rank's own shards that
 * some tile draws, pos[i] in [0, 1] where in its tile's walk it comes;
 * a brick listed twice is hinted once, at its earliest position.
 * own = the bricks this rank's own tiles draw (0: no tiles here, the whole
 * plan is hinted at once).  The position starts at 0.  0, or -BW_ENOMEM
 * with a message (the old plan is dropped). */
int readahead_plan(struct readahead *ra, const int64_t *ids, const float *pos, int64_t n,
                   int64_t own);
/* One brick drawn by this rank: the window moves on. */
void readahead_tick(struct readahead *ra);
/* Waits until everything the window covers now has been hinted. */
void readahead_sync(struct readahead *ra);
/* Bytes hinted since creation (the runs' lengths). */
uint64_t readahead_bytes(struct readahead *ra);

#endif
