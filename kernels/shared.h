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
typedef uint bw_u32;
typedef float bw_f32;
#define BW_EXPM1 expm1
#else
#include <stdint.h>
#include <math.h>
typedef int32_t bw_i32;
typedef uint32_t bw_u32;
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
 *
 * Classification.  classify = BW_CLASSIFY_POST: a sample of value v takes
 * the 1D table's (r, g, b, L) at v (above).  BW_CLASSIFY_PRE: the table is
 * the pre-integration table of tf.h (tf_n x tf_n entries over the same
 * index rule, uploaded with one more row and column repeating the last, row
 * stride tf_n + 1), looked up bilinearly at (front value, back value) of a
 * segment, its opacity corrected for the segment's length as post's.  The
 * ray is cut into segments at its nodes -- where it starts, each sample,
 * where it ends -- so that it is integrated over exactly [entry, exit]:
 *   - a sample stands for the segment from the node before it, at the
 *     length post gives it (the index rule above) when that node is a
 *     sample, else from the depth where the ray starts;
 *   - the ray starts at the t_in of the first brick that draws it (the
 *     volume face, a clip plane or the eye), with the value there; a brick
 *     after a gap (a skipped brick) starts it afresh at its own t_in;
 *   - where the ray leaves through an outer face or a clip plane (outer:
 *     bit 1 << 2a for owner_lo[a], 2 << 2a for owner_hi[a], set for faces
 *     on the boundary of what is drawn -- the volume box clipped by the clip
 *     box), the segment from its last node to the exit is drawn too, with
 *     the value there.
 * A decomposition adds no node: faces between bricks are not nodes, so
 * the pictures do not depend on brick size or tiles (except across a
 * skipped brick).
 * The per-pixel state is float4: (exit depth of the last brick drawn, the
 * finest index of its last sample (int bits) or -1 when the ray has no
 * sample yet (pre), the value at the ray's last node, that node's depth);
 * (-1, 0, 0, 0) before the first brick.  Post reads only .x and .y.
 *
 * Jitter.  jitter > 0 is the finest lattice step in depth (dz / kstride);
 * the pixel's samples then lie at t = k*dz + o, o = jitter *
 * bw_jitter_frac(qx, qy) for the canvas pixel (qx, qy) = (tile_x0 + i*step,
 * tile_y0 + j*step) -- the same offset in every tile, rank and brick, and
 * the same world depth for every level, so the nested lattices stay nested
 * (level sample k is finest sample k*kstride, shifted alike) and the length
 * rule is unchanged; the brick takes the k with k*dz + o in [t_in, t_out).
 * 0: no offset.
 *
 * Sample positions (the brick-local frame).  The voxel coordinates of the
 * ray's point at depth t, u = (eye + t d - origin) * inv_voxel, are not
 * evaluated from the volume corner or the eye: far from both (a 65536-voxel
 * axis) a float there is off by thousandths of a voxel, and (float)k * dz
 * is not even distinct for consecutive k past 2^24.  The host works out in
 * double, per launch, the brick-local expansion of u around a reference ray
 * (canvas point (ref_cx, ref_cy)) and a reference depth ref_t = ref_k * dz
 * near the brick:
 *   u = fu0 + ci fex + cj fey + s (fdu + ci ffx + cj ffy)
 * with ci = cx - ref_cx, cj = cy - ref_cy (exact: canvas points are small
 * integers plus halves) and s = t - ref_t; sample k has s = (k - ref_k) dz
 * + o in integer and brick-sized arithmetic.  Every term is of the brick's
 * size, so a sample's position is as exact as a float of the brick's size
 * whatever the volume's size, the eye's distance or the sample index.  A
 * depth that is not a sample (pre-integration's ray ends) uses s = t -
 * ref_t, exact only to t's own rounding.  The sample index k of a depth x
 * is ceil(x / dz) as an integer, found as floor(x/dz) plus the ceil of the
 * fma remainder, so it is exact past 2^24 and monotone in x (the same x
 * gives the same k in every brick, which keeps the partition of samples
 * into bricks).  Written by bwcl_set_frame() (cl.h).
 * probe (tests): 0 draws.  1, 2, 3 make the launch write, for every ray
 * that reaches the brick, the position u (unclamped) of its first, second
 * (first + 1) or last sample in the brick into the tile as (u, as_float(k)),
 * k = that sample's index (for 3: the index after the last, k1); nothing is
 * drawn.
 *
 * Colour (rgba8 bricks, kernels built with BW_COLOUR): a voxel is (r, g, b,
 * a) in 0..255, each channel interpolated trilinearly as above; the stored
 * value v that the TF table classifies is scalar_w . (r, g, b, a) --
 * (0.2126, 0.7152, 0.0722, 0) for Rec. 709 luminance, or a unit vector for
 * one channel -- and only the entry's L (opacity) is used: the sample's
 * colour is its interpolated (r, g, b) / 255.  Grey kernels ignore
 * scalar_w.  Pre-integration does not apply (the table integrates the TF's
 * colour; the host refuses BW_CLASSIFY_PRE with colour).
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
    bw_i32 classify;
    bw_f32 jitter;
    bw_i32 outer;
    bw_f32 fu0[4], fdu[4], fex[4], fey[4], ffx[4], ffy[4];
    bw_f32 ref_cx, ref_cy, ref_t;
    bw_i32 ref_k;
    bw_i32 probe;
    bw_f32 scalar_w[4];
} bw_brick_params;

#define BW_MAX_CLIP 6
#define BW_CLASSIFY_POST 0
#define BW_CLASSIFY_PRE 1

/* A fixed pseudo-random fraction in [0, 1) for canvas pixel (x, y): the
 * coordinates folded into one 32-bit word by two odd multipliers, then an
 * xor-shift-multiply finaliser (every input bit reaches every output bit);
 * the top 24 bits as a float, exact. */
static inline bw_f32 bw_jitter_frac(bw_i32 x, bw_i32 y)
{
    bw_u32 h = (bw_u32)x * 0x9e3779b1u + (bw_u32)y * 0x85ebca77u;
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    h ^= h >> 16;
    return (bw_f32)(h >> 8) * (1.0f / 16777216.0f);
}

/* Opacity of a sample of length ratio*s0 whose TF opacity per s0 has
 * L = log1p(-alpha): 1 - (1-alpha)^ratio, exact for tiny alpha and any ratio
 * (L = -inf or very negative gives 1). */
static inline bw_f32 bw_corrected_alpha(bw_f32 L, bw_f32 ratio)
{
    return -BW_EXPM1(ratio * L);
}

#endif
