/*
 * refrender.h - the float64 reference ray integrator: the oracle that the
 * renderer's accuracy is measured against (brickwall-ref and the accuracy
 * tests).  It shares nothing with the renderer's sampling code; it follows
 * the same conventions (see DESIGN.md and below) by its own arithmetic.
 *
 * Volume sources (struct refsrc) give a value in input units at any world
 * point inside the volume box [0, hi]:
 *   - a grid: one level of a store read whole into memory (or an array given
 *     by the caller), voxel i of width w centred at (i+0.5)*w, sampled by
 *     trilinear interpolation in double between centres, clamped to the edge
 *     voxels (so within half a voxel of a face the value is the edge's);
 *     store values are interpolated in stored units and then mapped with the
 *     store's mapping, exactly as store_to_input does; a colour (rgba8)
 *     level interpolates each channel so, its value is the scalar that
 *     store_set_scalar() chose at load time (w . (r, g, b, a)), and it is
 *     drawn with its own interpolated (r, g, b) / 255 and the TF's opacity;
 *   - a function f(ctx, p) of the world point, e.g. a synthetic volume,
 *     which is evaluated by synth_eval at the normalized point p / hi.
 *
 * Integration of one ray eye + t*d (d of any length; with view_ray's d the
 * parameter t is eye-space depth): the ray is clipped to the volume box for
 * t >= 0, giving [t0, t1]; that interval is cut into pieces of length h =
 * step (in units of t) from t0, the last piece shorter (exactly t1 - t0 -
 * n*h), and each piece is sampled once at its MIDPOINT.  A piece of length
 * h_i represents the ray length h_i*|d|; its TF opacity a (the opacity of a
 * slab s0 thick) becomes a' = tf_correct_opacity(a, h_i*|d|/s0), and it is
 * composited front to back in double:
 *     C += c * a' * (1 - A),   A += a' * (1 - A)
 * with c the TF colour (not premultiplied), so C is premultiplied.  There is
 * no early ray termination.  The error of this rule is O(h^2) for a smooth
 * field and TF (halving the step quarters the error); for a field of
 * constant opacity it is exact for any step.
 */
#ifndef REFRENDER_H
#define REFRENDER_H

#include "camera.h"
#include "store.h"
#include "synthetic.h"
#include "tf.h"

#include <stdint.h>

/* The default depth step, as a fraction of s0. */
#define REFRENDER_STEP_FRACTION (1.0 / 16.0)

struct refsrc;

/* A value in input units at world point p (inside the box, or within
 * rounding of it).  Must be safe to call from several threads at once. */
typedef double (*refsrc_fn)(void *ctx, const double p[3]);

/* Level `level` (0 = root, nlevels-1 = finest) of store s, read brick by
 * brick with store_read_brick and held whole as float (4 bytes per voxel of
 * the level; stored u8/u16 values are exact in float).  The box is the
 * volume box of the finest level (oct_volume_box), also for coarser levels
 * whose voxels overhang it.  NULL with the error recorded (a bad level, no
 * memory, a brick that cannot be read or fails its CRC). */
struct refsrc *refsrc_from_store(struct store *s, int level);

/* A grid of dims voxels of width voxel[3], values in input units (x fastest,
 * then y, then z), copied.  box_hi: the box [0, box_hi]; NULL means
 * dims*voxel.  NULL with the error recorded on bad sizes or no memory. */
struct refsrc *refsrc_from_grid(const int64_t dims[3], const double voxel[3],
                                const double box_hi[3], const float *values);

/* A function source over the box [0, box_hi]; s0 is what refsrc_s0 reports.
 * ctx is borrowed (must outlive the source).  NULL with the error recorded
 * on a bad box or s0. */
struct refsrc *refsrc_from_fn(refsrc_fn f, void *ctx, const double box_hi[3],
                              double s0);

/* The synthetic volume sy (copied) over the box [0, dims] with spacing 1,
 * as brickwall-prep --synthetic lays it out; the value at p is
 * synth_eval(sy, p / dims).  NULL with the error recorded. */
struct refsrc *refsrc_from_synth(const struct synth *sy);

/* Frees src (and a store level's voxels).  Accepts NULL. */
void refsrc_free(struct refsrc *src);

/* The volume box. */
void refsrc_box(const struct refsrc *src, double lo[3], double hi[3]);
/* s0: the smallest voxel spacing of the finest level (a store: of its finest
 * level whatever level was loaded; a grid: its smallest voxel width; a
 * synthetic: 1; a function: as given). */
double refsrc_s0(const struct refsrc *src);
/* The value at world point p, in input units (see the file comment). */
double refsrc_sample(const struct refsrc *src, const double p[3]);

/* Integrates one ray (see the file comment) into rgba (premultiplied, double).
 * step: the piece length in units of t (> 0); s0 > 0.  Returns 0 (rgba is
 * all 0 when the ray misses the box), -BW_EARG on a bad step or s0, or
 * -BW_ERANGE when the ray would need more than 2^40 samples. */
int refrender_ray(const struct refsrc *src, const struct tf *tf,
                  const double eye[3], const double d[3], double s0,
                  double step, double rgba[4]);

/* Renders the canvas rectangle of w x h pixels whose top-left pixel is
 * canvas pixel (x0, y0) of view v: pixel (i, j) is the ray view_ray(v,
 * x0+i+0.5, y0+j+0.5), integrated by refrender_ray with depth step `step`
 * and written to rgba[4*(j*w+i) ..] as float (premultiplied, row 0 at the
 * top).  nthreads: rows are dealt to that many threads (0: one per online
 * CPU); the result does not depend on it.  0 or a negative BW_E* code (bad
 * sizes, step, s0; a thread that cannot start). */
int refrender_tile(const struct refsrc *src, const struct tf *tf,
                   const struct view *v, int64_t x0, int64_t y0, int w, int h,
                   double s0, double step, int nthreads, float *rgba);

/* The value range of synthetic sy as brickwall-prep would store it: the min
 * and max of synth_voxel over every voxel, mapped to input units by
 * map_lo + v/65535*(map_hi-map_lo) (what store_value_range gives for the
 * store prepped from it).  nthreads as for refrender_tile.  0 or -BW_E*. */
int refrender_synth_range(const struct synth *sy, int nthreads, double *lo,
                          double *hi);

#endif
