/*
 * shared.h - what the host and the OpenCL kernels agree on: the per-brick
 * launch parameters (fixed-width scalars and arrays only, so the C and
 * OpenCL layouts are identical) and the opacity-correction formula.
 *
 * Included by host C and prepended to kernels/render.cl when the program is
 * built (see tools/embed.sh).
 */
#ifndef BW_SHARED_H
#define BW_SHARED_H

#ifdef __OPENCL_VERSION__
typedef int bw_i32;
typedef float bw_f32;
#define BW_EXPM1 expm1
#else
#include <stdint.h>
#include <math.h>
typedef int32_t bw_i32;
typedef float bw_f32;
#define BW_EXPM1 expm1f
#endif

/*
 * One kernel launch draws one brick into one tile, over the rectangle
 * [rect_x0, rect_x0+rect_w) x [rect_y0, rect_y0+rect_h) of tile pixels.
 * Tile pixel (i, j) is canvas point (tile_x0 + i + 0.5, tile_y0 + j + 0.5);
 * its ray is eye + t*d, d = dir + X*right + Y*up with
 *   X = (canvas_x) * ndc_sx - ndc_ax,  Y = ndc_ay - (canvas_y) * ndc_sy
 * so t is the eye-space depth.  Samples lie at t = k*dz (k integer); the brick
 * takes those with t in [t_in, t_out) of the ray's passage through its owner
 * box [owner_lo, owner_hi) (already clipped to the volume box).
 * A sample at world p reads the brick at voxel coordinates
 *   u = (p - origin) * inv_voxel   (origin = centre of the brick's voxel 0)
 * clamped to [0, dims-1], trilinear.  The stored value v maps to the TF table
 * index (v - tf_lo) * tf_scale, clamped to [0, tf_n-1], linear between
 * entries of (r, g, b, L).  Per-ray opacity ratio = ratio_scale * |d|
 * (= ray sample spacing / s0), corrected alpha = -expm1(ratio * L).
 * Accumulation is premultiplied RGBA, front to back; a pixel whose alpha
 * reached ert is left alone.
 *
 * Level of detail.  Sample k of a brick is sample k*kstride of the finest
 * lattice a frame is drawn against (kstride = 2^j, dz = kstride * finest dz,
 * so coarse lattices nest in fine ones and a ray crossing from one level to
 * another neither repeats nor skips a plane).  A sample stands for the
 * ray length from the previous sample taken on its ray: kstride finest
 * steps, except the first sample of a brick that directly follows (on this
 * ray) the brick drawn before it, which stands for the finest steps since
 * that brick's last sample -- its opacity is corrected for that length.
 * The per-pixel state buffer carries (exit depth of the last brick drawn,
 * finest index of its last sample) from launch to launch; a brick that
 * does not start where the previous one ended (a skipped brick, the first
 * one) uses kstride.  kstride 0 means 1.
 * u_lo: the lowest voxel coordinate a sample may read per axis (<= 0;
 * below 0 the brick is extrapolated linearly from its first two voxels --
 * a coarse brick's region starts up to half a voxel before its first voxel
 * centre, see lod.h).  0 = clamp to the edge, as at the volume's faces.
 * Clip planes: a sample at p is kept when clip[c].xyz . p + clip[c].w >= 0
 * for every c < nclip (the box clip is already in owner_lo/hi).
 * pixel_step: tile pixel (i, j) is canvas point (tile_x0 + (i+0.5)*step,
 * tile_y0 + (j+0.5)*step); 0 means 1 (the coarse pixels drawn while moving).
 */
typedef struct {
    bw_f32 eye[4], dir[4], right[4], up[4];
    bw_f32 owner_lo[4], owner_hi[4];
    bw_f32 origin[4], inv_voxel[4];
    bw_f32 ndc_sx, ndc_ax, ndc_sy, ndc_ay;
    bw_f32 dz, ratio_scale, ert;
    bw_f32 tf_lo, tf_scale;
    bw_i32 tf_n;
    bw_i32 dims[4];
    bw_i32 tile_x0, tile_y0, tile_w, tile_h;
    bw_i32 rect_x0, rect_y0, rect_w, rect_h;
    bw_i32 kstride, nclip;
    bw_f32 u_lo[4];
    bw_f32 clip[6][4];
    bw_f32 pixel_step;
    bw_i32 pad[3];
} bw_brick_params;

#define BW_MAX_CLIP 6

/* Opacity of a sample of length ratio*s0 whose TF opacity per s0 has
 * L = log1p(-alpha): 1 - (1-alpha)^ratio, exact for tiny alpha and any ratio
 * (L = -inf or very negative gives 1). */
static inline bw_f32 bw_corrected_alpha(bw_f32 L, bw_f32 ratio)
{
    return -BW_EXPM1(ratio * L);
}

#endif
