/*
 * cull.h - which bricks one tile must draw, in what order.
 *
 * Breadth-first from the root: a brick whose data box lies outside one of the
 * tile frustum's six planes is dropped with its whole subtree (data boxes
 * nest).  At the level drawn, bricks that are fully transparent under the
 * transfer function (their exact [vmin, vmax] meets no table entry with
 * opacity > 0) are dropped too.  The survivors are sorted front to back by
 * (|dz|, |dy|, |dx|), their grid index's distance from the eye's on each
 * axis, compared z first, then id: along any ray from the eye the grid
 * index moves monotonically away from the eye's on every axis, so a brick
 * behind another on a ray is at least as far on every axis and farther on
 * one, and sorts after it -- a valid visibility order for a regular grid,
 * so a pixel composites the same bricks in the same order as under any
 * other (the Manhattan distance used before gave byte-identical pictures).
 * This one draws a z-slab of bricks, row by row, before the next: a shard
 * holds each row's bricks next to each other (brick id order, x fastest),
 * so an owner reading ahead for a disk-bound frame reads long runs instead
 * of scattered bricks (perf/RESULTS.md, out of core).
 */
#ifndef CULL_H
#define CULL_H

#include "camera.h"
#include "octree.h"
#include "store.h"
#include "tf.h"

#include <stdint.h>

struct cull_list {
    int64_t *ids;        /* front to back */
    int64_t n, cap;
    int64_t visited;     /* bricks tested */
    int64_t culled_frustum, culled_empty;
};

/* Per-frame opacity summary of a TF table: prefix counts of entries with
 * opacity > 0, so "is [vmin, vmax] fully transparent" is O(1). */
struct cull_tf {
    int n;
    float lo, scale;
    int32_t *prefix;     /* prefix[i] = entries < i with opacity > 0 */
};

int cull_tf_build(const struct tf_table *t, struct cull_tf *c);
void cull_tf_free(struct cull_tf *c);
/* 1 when every stored value in [vmin, vmax] classifies to opacity 0. */
int cull_tf_transparent(const struct cull_tf *c, unsigned vmin, unsigned vmax);

/* Fills list with the bricks of `level` that tile rectangle [x0, x0+w) x
 * [y0, y0+h) of the canvas must draw.  ctf may be NULL (no empty-space
 * culling).  0 or -BW_ENOMEM. */
int cull_tile(const struct store *s, const struct view *v, double x0, double y0,
              double w, double h, int level, const struct cull_tf *ctf,
              struct cull_list *list);
void cull_list_free(struct cull_list *list);
/* Appends id to list.  0 or -BW_ENOMEM. */
int cull_list_push(struct cull_list *list, int64_t id);
/* Appends b's bricks to a.  0 or -BW_ENOMEM. */
int cull_list_append(struct cull_list *a, const struct cull_list *b);

/* Tile-pixel rectangle [*i0, *i1) x [*j0, *j1) that brick id's owner box can
 * cover on a tile at canvas (x0, y0) of w x h pixels (conservative; the whole
 * tile when a corner is behind the eye). */
void cull_brick_rect(const struct oct_layout *lay, const struct view *v, int64_t id,
                     double x0, double y0, int w, int h, int *i0, int *j0, int *i1,
                     int *j1);
/* The same for any world box [lo, hi]. */
void cull_box_rect(const struct view *v, const double lo[3], const double hi[3], double x0,
                   double y0, int w, int h, int *i0, int *j0, int *i1, int *j1);

/* Frustum of canvas rectangle (x0, y0, w, h) from the eye to beyond the
 * volume box's farthest corner (planes as view_frustum()). */
void cull_tile_frustum(const struct oct_layout *lay, const struct view *v, double x0, double y0,
                       double w, double h, double planes[6][4]);

#endif
