/*
 * octree.h - the geometry of the multi-resolution brick octree.
 *
 * Pure arithmetic, shared by prep, render, info and ref; no I/O.
 *
 * Levels: level 0 is the root (coarsest), level nlevels-1 is the full
 * resolution.  Going one level coarser halves some axes (new = ceil(old/2));
 * a halved axis' voxels become twice as wide, so a coarse voxel covers up to
 * 2x2x2 voxels of the next finer level.  Which axes (OCT_HALVE_NARROW, the
 * rule of every new store): let w_ref be the narrowest voxel width (world
 * units, spacing * 2^shift) among the axes still longer than one brick;
 * every axis longer than one voxel whose width is below 2 w_ref is halved.
 * So
 *   - with isotropic spacing (or any whose widths stay within a factor 2)
 *     every axis longer than 1 is halved, as before this rule: a thin axis
 *     (4000x3000x23: 23, 12, 6, 3, 2, 1) shrinks with the others and adds
 *     neither levels nor bricks, and its coarse voxels stay cubes;
 *   - an axis already coarser than 2 w_ref waits until the others catch up
 *     (spacing 1,1,8: x and y are halved three times before z is), so a
 *     coarse level never makes the widest voxel edge -- what the LOD rule
 *     measures (lod.h) -- wider than it has to, and voxels tend to cubes;
 *   - the narrowest axis longer than one brick is halved at every step, so
 *     the bricks get fewer at every level; levels are those the longest
 *     axis needs, plus, only when a long axis waits, up to log2 of the
 *     spacing ratio more (256x256x2000 at spacing 1,1,10: 8 levels, not 6).
 * OCT_HALVE_ALL, the rule of stores made before, halved every axis longer
 * than 1; the reader accepts either (store.c), and with isotropic spacing
 * the two are the same layout.  Coarsening stops as soon as the whole level
 * fits in one brick, so flat volumes get no wasted levels and every stored
 * brick intersects the volume.
 *
 * Bricks: at most B voxels per axis; neighbouring bricks of a level share one
 * boundary voxel (brick g starts at voxel g*(B-1)), so trilinear interpolation
 * inside a brick equals interpolation in the whole level.  Bricks at the far
 * end of an axis are clipped (fewer than B voxels), never padded.
 *
 * Coordinates: voxel i of a level is the cell [i*w, (i+1)*w) (w = the level's
 * voxel width = spacing * 2^shift) with its value at the cell centre.  The
 * world box of the volume is [0, dims*spacing] at the finest level.
 *
 * A brick's "owner box" is the region whose samples it renders: along each
 * axis from the centre of its first voxel to the centre of its last (shared)
 * voxel, extended to the volume edge for the first and last brick.  Owner
 * boxes of a level tile the volume box without overlap.  Its "data box" is the
 * extent of its voxels' cells, clipped to the volume box; data boxes nest
 * (a child's lies inside its parent's), so they are what culling tests.
 *
 * Brick ids are dense: level by level from the root, x fastest within a level.
 */
#ifndef OCTREE_H
#define OCTREE_H

#include <stdint.h>

#define OCT_MAX_LEVELS 32
/* The most bricks an octree may have (all levels), so that brick counts
 * and ids, and byte sizes of per-brick tables, fit 64 bits. */
#define OCT_MAX_BRICKS ((int64_t)1 << 40)

struct oct_level {
    int64_t dims[3];    /* voxels along x, y, z */
    int shift[3];       /* a voxel is 2^shift finest voxels wide */
    int64_t nbricks[3]; /* bricks along x, y, z */
    int64_t first;      /* id of brick (0,0,0) */
    int64_t count;      /* bricks in the level */
};

/* Which axes a coarser level halves (see above). */
enum oct_policy { OCT_HALVE_NARROW = 0, OCT_HALVE_ALL = 1 };

struct oct_layout {
    int64_t dims[3];    /* finest-level voxels */
    double spacing[3];  /* finest-level voxel size, world units */
    int brick;          /* B: voxels per brick edge, >= 2 */
    enum oct_policy policy;
    int nlevels;
    int64_t nbricks;    /* all levels */
    struct oct_level level[OCT_MAX_LEVELS];
};

/* Fills *o for a volume of dims voxels under OCT_HALVE_NARROW.  Returns 0, or -BW_EARG when a dim is
 * < 1 or > 2^31, a spacing is not finite and > 0, or brick < 2, or
 * -BW_ERANGE when the octree would have more than OCT_MAX_BRICKS bricks
 * (message recorded). */
int oct_layout_init(struct oct_layout *o, const int64_t dims[3],
                    const double spacing[3], int brick);
/* The same under an explicit rule (OCT_HALVE_ALL: stores made before
 * OCT_HALVE_NARROW). */
int oct_layout_init_policy(struct oct_layout *o, const int64_t dims[3],
                           const double spacing[3], int brick, enum oct_policy policy);

/* Id of brick g at level, or -1 when it does not exist. */
int64_t oct_brick_id(const struct oct_layout *o, int level, const int64_t g[3]);

/* Level and grid coordinates of brick id (which must be valid). */
void oct_brick_coords(const struct oct_layout *o, int64_t id, int *level,
                      int64_t g[3]);

/* First voxel v0 and voxel count n per axis of brick g of level. */
void oct_brick_voxels(const struct oct_layout *o, int level, const int64_t g[3],
                      int64_t v0[3], int64_t n[3]);

/* Bytes of a brick's payload for voxels of vsize bytes. */
uint64_t oct_brick_bytes(const struct oct_layout *o, int64_t id, int vsize);

/* World size of one voxel of level along each axis. */
void oct_level_voxel_size(const struct oct_layout *o, int level, double w[3]);

/* The volume box [0, dims*spacing]. */
void oct_volume_box(const struct oct_layout *o, double lo[3], double hi[3]);

/* Owner box and data box of a brick, world units (see above). */
void oct_owner_box(const struct oct_layout *o, int64_t id, double lo[3],
                   double hi[3]);
void oct_data_box(const struct oct_layout *o, int64_t id, double lo[3],
                  double hi[3]);

/* Children of brick id at the next finer level: the finer bricks 2g, 2g+1
 * along each halved axis, and for the last brick of an axis every finer
 * brick beyond (the shared voxels can leave one finer brick more than twice
 * the coarser count, e.g. 32 voxels in bricks of 16 are 3 bricks under 1).
 * Writes up to OCT_MAX_CHILDREN ids and returns how many (0 at the finest
 * level); together the children of a level cover the next level once. */
#define OCT_MAX_CHILDREN 27
int oct_children(const struct oct_layout *o, int64_t id, int64_t out[OCT_MAX_CHILDREN]);

/* Parent of brick id at the next coarser level, the inverse of
 * oct_children(): g/2 along each halved axis, clamped to the coarser
 * level's last brick (which adopts the finer bricks beyond 2g+1).  -1 for
 * the root. */
int64_t oct_parent(const struct oct_layout *o, int64_t id);

/* Interleaves the low 21 bits of x, y, z (x in bit 0). */
uint64_t oct_morton3(uint32_t x, uint32_t y, uint32_t z);

#endif
