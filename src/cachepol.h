/*
 * cachepol.h - the replacement policy both brick caches share (ramcache.c,
 * devcache.c): frame-aware and scan resistant.
 *
 * Why: a renderer walks the same bricks in (nearly) the same order every
 * frame.  When a frame's bricks exceed the budget, plain LRU evicts each
 * brick just before it is needed again and the hit rate falls to 0.  This
 * policy keeps a stable part of the working set resident instead, so the
 * next frame of a similar view hits about budget / working set of its bytes.
 *
 * The discipline.  The cache counts frames (cachepol_frame_begin()) and,
 * within a frame, the position of its walk: the unpins so far.  An entry
 * is "used" in the frame, and at the position, of its last unpin.
 * Unpinned entries are evicted in this order:
 *
 *   1. stale: last used before the previous frame -- least recent first
 *      (what left the view goes first, oldest first);
 *   2. overdue: used in the previous frame at a position more than a
 *      quarter of that frame's walk behind where this frame's walk is now,
 *      and not yet in this frame -- least recent first (it has most likely
 *      left the view; a quarter of slack lets a brick move in the walk);
 *   3. fresh: loaded in this frame -- most recent first (the brick just
 *      loaded gives way to the next: a streaming slot; its next use is in
 *      the next frame, late in the walk);
 *   4. prev: the other entries of the previous frame, still ahead of the
 *      walk -- most recent first (they are likely needed later in this
 *      frame: the early part of the walk goes last);
 *   5. kept: loaded in an earlier frame and used in this one -- most
 *      recent first, and only when nothing else is left.
 *
 * So while a frame's demands fit, eviction is LRU over what the frame does
 * not use; once they do not, a prefix of the walk stays resident across
 * frames and the rest streams through the fresh list, even when the walk's
 * order changes between frames.  A cache with no cachepol_frame_begin()
 * calls lives in one frame forever (most recent first: fine for a single
 * pass, wrong for a moving view) -- callers advance the frame.
 *
 * Chosen on simulated traces (repeated walks in the same order, sliding
 * windows, Manhattan walks whose order changes every frame, tiles sharing
 * seams; budgets 0.6-1.05 of the working set): the worst frame stays
 * within 1-3 points of the offline optimum (Belady) on repeated, sliding
 * and reordered walks and within 8-11 where tiles share seams or a tenth
 * of the bricks leave the view at once, where plain LRU hits nothing.
 * Evicting the whole previous frame before the fresh list instead lost up
 * to 33 points when the order changed; fresh before all of it (no overdue
 * test) lost 3 points against LRU when the working set just fits a
 * moving view.
 *
 * Layout: four doubly linked lists threaded through the entries (intrusive
 * nodes, as in SQLite's pcache1), each ordered by the tick of the last
 * unpin, largest at the head:
 *
 *   stale: head (newest) <-> ... <-> tail (evicted first)
 *   prev:  head (evicted 4th) <-> ... <-> [overdue part] <-> tail (2nd)
 *   fresh: head (evicted 3rd) <-> ... <-> tail
 *   kept:  head (evicted last) <-> ... <-> tail
 *
 * The overdue entries are a tail segment of prev (its ticks fall towards
 * the tail), found by comparing ticks, so every step is O(1).
 *
 * Pinned entries are on no list (list == CACHEPOL_PINNED), so they are never
 * evicted; an entry is on a list exactly when it is unpinned.  The caches
 * keep the pin counts and the hash; this module keeps the order only and
 * never allocates.  Not thread safe.
 */
#ifndef CACHEPOL_H
#define CACHEPOL_H

#include <stddef.h>
#include <stdint.h>

enum cachepol_list {
    CACHEPOL_PINNED = -1,
    CACHEPOL_STALE = 0,
    CACHEPOL_PREV,
    CACHEPOL_FRESH,
    CACHEPOL_KEPT,
    CACHEPOL_NLISTS
};

/* Embedded in each cache entry.  The fields belong to this module; the
 * caches read size and list only. */
struct cachepol_node {
    struct cachepol_node *prev, *next;   /* prev: towards the head */
    size_t size;                         /* bytes the budget counts */
    uint64_t loaded;                     /* frame of cachepol_add() */
    uint64_t used;                       /* frame of the last unpin */
    uint64_t tick;                       /* order of the last unpin */
    int list;                            /* enum cachepol_list */
};

struct cachepol_lst {
    struct cachepol_node *head, *tail;
    size_t count, bytes;
};

struct cachepol {
    struct cachepol_lst l[CACHEPOL_NLISTS];
    uint64_t frame;                      /* from 0 */
    uint64_t tick;                       /* last tick handed out */
    uint64_t start;                      /* tick when this frame began */
    uint64_t prev_start, prev_len;       /* the previous frame's walk */
};

/* An empty policy in frame 0. */
void cachepol_init(struct cachepol *p);
/* Starts the next frame: prev becomes stale, fresh and kept become prev,
 * and the walk's position starts again from 0. */
void cachepol_frame_begin(struct cachepol *p);
/* One step of the walk that used no entry (a brick the cache does not
 * take: pagekeep_skip), so that positions count it as a use would. */
void cachepol_step(struct cachepol *p);
/* A new entry of size bytes, loaded in this frame, pinned (on no list). */
void cachepol_add(struct cachepol *p, struct cachepol_node *n, size_t size);
/* Takes unpinned n off its list (n must be on one). */
void cachepol_pin(struct cachepol *p, struct cachepol_node *n);
/* Puts pinned n on the list its frames say, as used now. */
void cachepol_unpin(struct cachepol *p, struct cachepol_node *n);
/* Forgets n (pinned or not), before the cache frees it. */
void cachepol_remove(struct cachepol *p, struct cachepol_node *n);
/* The eviction order: the first candidate when after is NULL, else the one
 * after `after` (which must be unpinned); NULL when there is none.  Every
 * unpinned entry appears once. */
struct cachepol_node *cachepol_victim(const struct cachepol *p,
                                      const struct cachepol_node *after);
/* 1 when unpinned n is stale or overdue (classes 1 and 2 above): most
 * likely out of the view, so that a new entry is worth its room. */
int cachepol_is_old(const struct cachepol *p, const struct cachepol_node *n);
/* Bytes and entries on the lists (the unpinned ones). */
size_t cachepol_unpinned_bytes(const struct cachepol *p);
size_t cachepol_unpinned_count(const struct cachepol *p);
/* Walks every list: links, counts, bytes, the frames each list admits and
 * the tick order; and the eviction order, which must visit each unpinned
 * entry once, in the order of the five classes above.  0, or -BW_ERANGE with a message that starts with who
 * and names the broken invariant.  O(entries); for tests and the caches'
 * check functions. */
int cachepol_check(const struct cachepol *p, const char *who);

#endif
