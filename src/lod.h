/*
 * lod.h - the level-of-detail cut: which bricks of the octree a frame draws,
 * at which level, in which order, and in which region of space each brick
 * draws.  Plain C over the store's layout; no I/O, no MPI, no OpenCL.
 *
 * Screen-space error.  A brick of level l is fine enough when its largest
 * voxel edge (world units) projects to at most T pixels at the brick's
 * nearest point to the eye: err = w_max / (dist * 2 tan(fov/2) / H), H the
 * canvas height in pixels.  The cut is taken top-down from the root during
 * the breadth of the traversal: a brick whose err exceeds T is refined into
 * its children (oct_children), so the cut depends only on the brick, the
 * camera and the canvas -- never on which tile or rank draws it, and both
 * sides of a mullion agree.  T = 0 refines everything to the finest level.
 *
 * Hysteresis.  A brick refined in the previous cut stays refined until its
 * error falls below T (1 - h); a brick not refined then is refined when its
 * error exceeds T (1 + h) (h = 0.1 by default).  The memory of the previous
 * cut (struct lod_history) is the same on every rank, since every rank
 * builds the same cuts in the same order.
 *
 * Regions.  Owner boxes of different levels do not nest (a coarse voxel's
 * centre is not a fine voxel's), so mixed levels cannot simply draw their
 * owner boxes.  The region of a brick is the union of the finest-level
 * owner boxes of its finest descendants: regions nest, the children of a
 * brick partition its region, and any cut of the tree partitions the volume
 * box.  At the finest level the region is the owner box.  A coarse brick's
 * region starts up to half of its voxel (1/2 - 2^-(j+1) voxels, j the
 * level's shift) before its first voxel centre on each face it shares with a
 * neighbour; there the kernel extrapolates linearly from the brick's first
 * two voxels (u_lo in kernels/shared.h).  Its region never passes its last
 * voxel centre.
 *
 * Order.  Nodes are listed in pre-order, children sorted front to back by
 * the Manhattan distance of their index in the children's grid from the
 * eye's: regions are boxes that nest, so any selection of nodes that
 * partitions space, taken in this order, is a visibility order.
 *
 * Passes.  Pass p draws every node of level p that the cut refines past p,
 * and every leaf of level <= p: the cut limited to level p.  There are
 * (deepest leaf level + 1) passes; the last draws the leaves.
 *
 * Budgets.  When the leaves some rank needs (the bricks that meet its
 * tiles and are not transparent under the TF) hold more bytes than its
 * budget, the refined nodes whose children are all leaves are collapsed,
 * farthest from the eye first, until every rank fits (or only the root is
 * left).  Every rank computes every rank's need from the shared tile
 * assignment, so all ranks collapse the same nodes.
 */
#ifndef LOD_H
#define LOD_H

#include "camera.h"
#include "cull.h"
#include "octree.h"
#include "store.h"

#include <stdint.h>

/* Node states in a cut. */
enum { LOD_DROPPED = 0, LOD_INTERIOR = 1, LOD_LEAF = 2 };

struct lod_node {
    int64_t id;
    int32_t level;
    int32_t parent;      /* index into nodes, -1 for the root */
    int32_t state;       /* LOD_* */
    int32_t nchildren;   /* children listed (frustum survivors) */
    double dist;         /* distance from the eye to the region */
};

struct lod_cut {
    struct lod_node *nodes;   /* pre-order, front to back */
    int64_t n, cap;
    int deepest;              /* deepest leaf level: passes = deepest + 1 */
    int64_t leaves;
    int64_t coarsened;        /* nodes collapsed to fit the budgets */
    int64_t changes;          /* nodes whose refinement changed since the
                                 previous cut */
    uint64_t leaf_bytes_max;  /* most bytes of leaves any rank needs */
    /* lod_cut_build's working memory, kept (grown, never shrunk) from cut
     * to cut so that a steady view allocates nothing; lod_cut_free frees */
    void *scratch[5];
    size_t scratch_cap[5];
};

/* What a rank needs, for the budget rule: the canvas rectangles of every
 * tile (x0, y0, w, h) and the rank owning each. */
struct lod_tiles {
    int ntiles, nranks;
    const double (*rect)[4];
    const int *owner;
};

struct lod_params {
    double error_px;          /* T; 0 = finest everywhere */
    double hysteresis;        /* h, e.g. 0.1 */
    int max_level;            /* deepest level considered; -1 = finest */
    uint64_t budget_bytes;    /* per rank; 0 = no budget rule */
    const struct lod_tiles *tiles;  /* for the budget rule (may be NULL) */
    const struct cull_tf *ctf;      /* transparent bricks need no bytes; NULL */
    /* clipping: a node whose region lies wholly outside is not listed */
    int clip_box;             /* 1: clip_lo/hi are in force */
    double clip_lo[3], clip_hi[3];
    int nplanes;
    double planes[6][4];      /* kept: n.p + d >= 0 */
};

/* The previous cut's refinement, one stamp per brick of the store. */
struct lod_history {
    int32_t *refined_at;      /* cut number at which the brick was refined */
    int64_t nbricks;
    int32_t cuts;             /* cuts built so far */
};

int lod_history_init(struct lod_history *h, const struct oct_layout *lay);
void lod_history_free(struct lod_history *h);

/* Builds the cut of store s for view v (the whole canvas) into *cut, using
 * and then updating *hist (may be NULL: no hysteresis, no memory).
 * 0 or -BW_ENOMEM. */
int lod_cut_build(const struct store *s, const struct view *v,
                  const struct lod_params *p, struct lod_history *hist,
                  struct lod_cut *cut);
void lod_cut_free(struct lod_cut *cut);

/* 1 when node i of the cut is drawn in pass `pass`. */
static inline int lod_in_pass(const struct lod_cut *c, int64_t i, int pass)
{
    const struct lod_node *n = &c->nodes[i];
    return (n->state == LOD_INTERIOR && n->level == pass) ||
           (n->state == LOD_LEAF && n->level <= pass);
}

/* The region a brick draws in a cut (see above), world units. */
void lod_region(const struct oct_layout *lay, int64_t id, double lo[3], double hi[3]);

/* Screen-space error (pixels) of brick id for view v: its level's largest
 * voxel edge projected at its region's nearest point to the eye (infinite
 * when the eye is inside).  *dist gets that distance. */
double lod_brick_error(const struct oct_layout *lay, const struct view *v, int64_t id,
                       double *dist);

/* Sample stride of a level against the finest lattice: the largest power of
 * two not above (smallest voxel edge of level) / (smallest finest edge). */
int lod_level_stride(const struct oct_layout *lay, int level);

#endif
