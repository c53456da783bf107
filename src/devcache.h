/*
 * devcache.h - the device brick cache: per-brick device memory objects (3D
 * images or buffers, as the bwcl was created) under a hard byte budget,
 * with the frame-aware replacement order of cachepol.h that the RAM cache
 * follows too.
 *
 * Replacement (cachepol.h): the caller marks frames with
 * devcache_frame_begin().  Eviction takes, in order: bricks last used
 * before the previous frame (least recent first); bricks used in the
 * previous frame but not yet in this one (most recent first); bricks
 * uploaded in this frame (most recent first); bricks uploaded earlier and
 * used in this frame (most recent first).  While a frame's bricks fit this
 * is LRU over what the frame does not use; when they do not, a stable
 * prefix of the frame's walk stays resident and the rest streams through,
 * so the next frame of a similar view hits about budget / working set of
 * its bytes (plain LRU: nothing).  Without frame calls everything is in
 * frame 0 and eviction is most recent first.
 *
 * Pinning: the brick the last devcache_get() returned is pinned (never
 * evicted) until the next devcache_get() or devcache_frame_begin(); it may
 * be drawn (bwcl_draw) only until then.  Unpinning records how many
 * launches had been queued: those are the launches that may use it.
 *
 * The budget is hard: a brick's bytes count until its last launch has
 * finished.  Eviction takes the first brick in the replacement order --
 * passing over the one drawn last (returned by the get before) while
 * another is left, so that its launch keeps the device busy while the
 * next brick uploads; that costs one brick of the resident prefix -- and
 * when the launches that use it may still be queued or running it waits
 * for them before it releases the brick.  So the memory objects alive
 * never exceed the budget, and bytes / peak_bytes are what is really
 * allocated (payload bytes, or whole blocks, below; a buffer's
 * BWCL_BRICK_PAD bytes are not counted).  The choice of victim never
 * depends on timing, only the waits do.
 *
 * Memory is reused: an evicted brick's entry (and, on a device in host
 * memory, its host block, which is the buffer's storage) is kept within
 * the budget and taken by the next upload of the same size, so a frame
 * whose budget has filled allocates nothing here or in the driver.
 */
#ifndef DEVCACHE_H
#define DEVCACHE_H

#include "cl.h"
#include <stddef.h>
#include <stdint.h>

struct devcache;

struct devcache_stats {
    uint64_t hits, misses, evictions, bytes_uploaded;
    double upload_seconds;
    uint64_t waits;             /* evictions that waited for launches */
    double wait_seconds;        /* time spent in those waits */
    uint64_t frame;             /* frames begun (devcache_frame_begin calls) */
    size_t bytes, peak_bytes, budget;
};

/* NULL with message (no memory). */
struct devcache *devcache_create(struct bwcl *cl, size_t budget);
/* On a device in host memory, every later brick of at most block payload
 * bytes takes (and is charged) a whole block of block bytes, so that one
 * block fits any brick of the store: pass its largest brick.  No effect
 * elsewhere (the budget counts payload bytes). */
void devcache_set_block(struct devcache *c, size_t block);
/* Releases every brick (after the queued launches finish); accepts NULL.
 * The bwcl must still exist. */
void devcache_destroy(struct devcache *c);
/* Starts the next frame of the replacement order (see above): call it once
 * per rendered frame, before the frame's first brick.  Unpins the last
 * brick returned. */
void devcache_frame_begin(struct devcache *c);
/* 1 when brick id is resident (no statistics, no change to the order). */
int devcache_contains(const struct devcache *c, int64_t id);
/* Returns brick id pinned (see above), uploading payload (dims voxels of
 * the bwcl's voxel type, x fastest) on a miss, after evicting as needed;
 * payload may be NULL only when devcache_contains().  Unpins the brick the
 * previous call returned.  A brick larger than the whole budget is an
 * error (-BW_ENOMEM, message with both sizes); so are dims that differ
 * from the resident brick's (-BW_EARG), and a failed upload or wait
 * (-BW_ECL, -BW_ENOMEM); on error nothing is returned pinned. */
int devcache_get(struct devcache *c, int64_t id, const int32_t dims[3],
                 const void *payload, const struct devbrick **out);
void devcache_get_stats(const struct devcache *c, struct devcache_stats *s);
/* Walks every brick and checks the invariants (the eviction lists hold
 * exactly the unpinned bricks, in the order cachepol.h states; at most one
 * brick pinned; byte and brick counts match; bytes <= budget).  0, or
 * -BW_ERANGE with a message naming the broken one.  O(bricks); for tests
 * and debugging. */
int devcache_check(const struct devcache *c);

#endif
