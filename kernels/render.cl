/*
 * render.cl - the ray-marching kernel: one launch draws one brick into one
 * tile's float4 accumulation buffer.  What is computed is defined in
 * shared.h; the comments here say why it is computed this way.
 *
 * Three variants from this one source, chosen when the program is built:
 *   -DBW_USE_IMAGES=1             the brick is an image3d_t (CL_R,
 *                                 UNORM_INT8/16) sampled by the texture
 *                                 unit; one work item is one pixel (GPUs);
 *   -DBW_USE_IMAGES=0 -DBW_PACKET=0
 *                                 the brick is a __global BW_VOXEL array (x
 *                                 fastest) sampled with hand-written
 *                                 trilinear; one work item is one pixel
 *                                 (GPUs asked for buffers);
 *   -DBW_USE_IMAGES=0 -DBW_PACKET=1
 *                                 buffer bricks; one work item marches a
 *                                 packet of 16 pixels (BW_PACKET_W x
 *                                 16/BW_PACKET_W) in lockstep in float16
 *                                 registers (CPU devices: PoCL runs a
 *                                 one-pixel kernel one ray at a time, its
 *                                 work-group vectoriser gives up on the
 *                                 per-ray sample loop, and it emulates
 *                                 images in software).
 * -DBW_VOXEL=uchar|ushort|uchar4 and -DBW_VOXEL_MAX=255.0f|65535.0f give the
 * stored voxel type and the factor that turns a UNORM image value back into
 * stored units.
 *
 * Colour (-DBW_COLOUR=1, rgba8 stores; BW_VOXEL uchar4, images CL_RGBA
 * UNORM_INT8): every channel is interpolated like a grey value, the sample's
 * colour is its interpolated (r, g, b) / 255, and the scalar the TF
 * classifies -- for its opacity only -- is scalar_w . (r, g, b, a)
 * (luminance or one channel, shared.h).  Without BW_COLOUR the grey code is
 * unchanged (BW_SCALAR and BW_RGB are the identity and the table's colour).
 *
 * Seams: a sample belongs to the brick whose owner box holds it, decided per
 * slab with half-open intervals.  The slab t of a face is computed as
 * (face - eye) / d with the same float operands in every brick sharing that
 * face, so neighbouring bricks agree bit for bit on where one ends and the
 * next begins, and k = ceil(t / dz) is monotone in t: the sample indices
 * [ceil(tin/dz), ceil(tout/dz)) of the bricks along a ray partition the
 * ray's samples exactly.  The packet kernel computes each lane with the
 * same operations whatever the lane and the packet, so a pixel gets the
 * same bits from every launch that covers it.
 *
 * The TF table buffer holds tf_n + 1 entries: the host repeats the last one,
 * so entry i + 1 is always readable and the inner loop needs no min().  The
 * pre-integration table (classify = BW_CLASSIFY_PRE) likewise holds tf_n + 1
 * rows of tf_n + 1 entries, so (i + 1, j + 1) is always readable.
 *
 * Classification and jitter (shared.h) are uniform per launch: post with no
 * jitter runs the same float operations as before they existed (o = 0 adds
 * exact zeros), so its pictures keep their bits.
 * A buffer brick is followed by 4 zero bytes (cl.c), so the 32-bit word at
 * any voxel (the voxel and its +x neighbour) is readable.
 */
#ifndef BW_SHARED_H
#include "shared.h"
#endif

#ifndef BW_VOXEL
#define BW_VOXEL ushort
#endif
#ifndef BW_VOXEL_MAX
#define BW_VOXEL_MAX 65535.0f
#endif
#ifndef BW_USE_IMAGES
#define BW_USE_IMAGES 0
#endif
#ifndef BW_PACKET
#define BW_PACKET 0
#endif
#ifndef BW_COLOUR
#define BW_COLOUR 0
#endif

/* A sample as fetched (grey: the value; colour: r, g, b, a), the scalar
 * the TF reads from it, and the colour it is drawn with (ent: the table's
 * entry). */
#if BW_COLOUR
#define BW_SAMPLE float4
#define BW_LOAD(q) convert_float4(q)
#define BW_IMG(px) (px)
#define BW_SCALAR(c) dot((c), w4)
#define BW_RGB(c, ent) ((c).xyz * (1.0f / 255.0f))
#else
#define BW_SAMPLE float
#define BW_LOAD(q) ((float)(q))
#define BW_IMG(px) ((px).x)
#define BW_SCALAR(c) (c)
#define BW_RGB(c, ent) ((ent).xyz)
#endif
#if BW_USE_IMAGES
#undef BW_PACKET
#define BW_PACKET 0
#endif

/* A ray never takes more samples than this in one brick; a larger count can
 * only come from a degenerate dz (or tout = inf for d = 0) and is clamped so
 * that a launch always terminates. */
#define BW_MAX_SAMPLES 16777216.0f

/* Highest sample index that stays an int. */
#define BW_MAX_K 2147483520.0f

/* The sample index of depth x (shared.h): ceil(x / dz) as an integer, exact
 * where the float quotient is not (past 2^24): the quotient's floor plus
 * the ceil of the remainder, which fma gives exactly.  The same x and dz
 * give the same k in every brick.  For |x / dz| < BW_MAX_K.  One body for
 * float and the packet's float16. */
#define BW_DEFINE_KCEIL(NAME, F, I)                                         \
    static inline I NAME(F x, float dz)                                     \
    {                                                                       \
        F q = floor(x / dz);                                                \
        F r = fma(-q, (F)(dz), x);                                          \
        return convert_##I(q) + convert_##I(ceil(r / dz));                  \
    }

/* bw_corrected_alpha(L, ratio) = -expm1(ratio * L), with expm1 written out
 * here: PoCL's library expm1 is an out-of-line scalar call that took half
 * the kernel's time (and rint() a branchy sequence).  x = k ln2 + r with
 * |r| <= ln2/2 (k rounded by the 1.5 * 2^23 shifter, r by Cody-Waite with
 * two constants), then expm1(x) = 2^k expm1(r) + (2^k - 1), where 2^k - 1
 * is exact for |k| <= 24 and expm1(r) is its Taylor series to r^7
 * (truncation < 2^-26 relative, Estrin order for a short dependency chain).
 * Small |x| gives k = 0 and r = x exactly, so tiny opacities keep their
 * relative accuracy; x is clamped to [-87, 0]: opacities are never
 * negative, and below -87 (where the result has long been -1 in float)
 * 2^k would stop being a normal number.  Checked against expm1 in
 * double by test_cl.c (test_alpha_accuracy).  One body for float (F, I =
 * float, int) and for the packet's float16 (float16, int16). */
#define BW_DEFINE_ALPHA(NAME, F, I)                                         \
    static inline F NAME(F L, F ratio)                                      \
    {                                                                       \
        F x = clamp(ratio * L, -87.0f, 0.0f);                               \
        F kb = fma(x, (F)(1.44269504088896341f), (F)(12582912.0f));         \
        I ki = as_##I(kb) - 0x4b400000;                                     \
        F k = kb - 12582912.0f;                                             \
        F r = fma(k, (F)(-0.693145751953125f), x);                          \
        r = fma(k, (F)(-1.42860682030941723212e-6f), r);                    \
        F r2 = r * r;                                                       \
        F p01 = fma(r, (F)(1.0f / 6.0f), (F)(0.5f));                        \
        F p23 = fma(r, (F)(1.0f / 120.0f), (F)(1.0f / 24.0f));              \
        F p45 = fma(r, (F)(1.0f / 5040.0f), (F)(1.0f / 720.0f));            \
        F p = fma(r2, fma(r2, p45, p23), p01);                              \
        p = fma(r2, p, r);                                                  \
        F s = as_##F((ki + 127) << 23);                                     \
        return -fma(s, p, s - 1.0f);                                        \
    }

#if !BW_PACKET
/* ------------------------------------------------------------------ */
/* One pixel per work item                                             */

#if BW_USE_IMAGES
#define BW_BRICK_ARG __read_only image3d_t
/* PoCL returns garbage unless filter and addressing are both explicit. */
__constant sampler_t bw_sampler = CLK_NORMALIZED_COORDS_FALSE |
                                  CLK_ADDRESS_CLAMP_TO_EDGE |
                                  CLK_FILTER_LINEAR;
#else
#define BW_BRICK_ARG __global const BW_VOXEL *
#endif

BW_DEFINE_ALPHA(bw_alpha, float, int)
BW_DEFINE_KCEIL(bw_kceil, float, int)

/* Narrows [*tin, *tout) to the ray's passage through the slab [lo, hi) of
 * one axis.  d == 0: the slab constrains nothing when the eye lies in it
 * (half-open, so a ray exactly on a shared face belongs to the upper brick),
 * otherwise the ray misses. */
static inline void bw_slab(float e, float d, float lo, float hi, float *tin,
                           float *tout, int *miss)
{
    if (d != 0.0f) {
        float t1 = (lo - e) / d;
        float t2 = (hi - e) / d;
        *tin = fmax(*tin, fmin(t1, t2));
        *tout = fmin(*tout, fmax(t1, t2));
    } else if (!(e >= lo && e < hi)) {
        *miss = 1;
    }
}

/* 1 when the ray leaves the slab [lo, hi) of one axis at exactly tout and
 * that face is on the outer boundary (bit lo_bit for lo, lo_bit << 1 for
 * hi, shared.h's outer): the same float operations as bw_slab(), so equal
 * exactly when this face ended the ray's passage. */
static inline int bw_exits(float e, float d, float lo, float hi, int outer,
                           int lo_bit, float tout)
{
    if (d > 0.0f)
        return (outer & (lo_bit << 1)) && (hi - e) / d == tout;
    if (d < 0.0f)
        return (outer & lo_bit) && (lo - e) / d == tout;
    return 0;
}

/* Narrows [*tin, *tout) to the part of the ray inside the clip planes. */
static inline void bw_clip(const bw_brick_params *p, float3 eye, float3 d,
                           float *tin, float *tout, int *miss)
{
    for (int c = 0; c < p->nclip; c++) {
        float3 n = (float3)(p->clip[c][0], p->clip[c][1], p->clip[c][2]);
        float nd = dot(n, d), ne = dot(n, eye) + p->clip[c][3];
        if (nd > 0.0f)
            *tin = fmax(*tin, -ne / nd);
        else if (nd < 0.0f)
            *tout = fmin(*tout, -ne / nd);
        else if (ne < 0.0f)
            *miss = 1;
    }
}

/* 1 when a clip plane ends the ray's passage at exactly tout (bw_clip()'s
 * operations). */
static inline int bw_clip_exits(const bw_brick_params *p, float3 eye, float3 d,
                                float tout)
{
    for (int c = 0; c < p->nclip; c++) {
        float3 n = (float3)(p->clip[c][0], p->clip[c][1], p->clip[c][2]);
        float nd = dot(n, d), ne = dot(n, eye) + p->clip[c][3];
        if (nd < 0.0f && -ne / nd == tout)
            return 1;
    }
    return 0;
}

/* The brick value (stored units) at depth ref_t + s of the ray: u = u0 +
 * s du in voxel units (the brick-local frame, shared.h), clamped to [0, dims-1] (um), trilinear.  Clamped to >= 0, so
 * truncation is floor; the cell corner is limited to cm = dims-2 so that
 * corner + 1 is in the brick, and an axis of one voxel has a zero step. */
#if BW_USE_IMAGES
static inline BW_SAMPLE bw_voxel(BW_BRICK_ARG brick, int x, int y, int z)
{
    return BW_IMG(read_imagef(brick, bw_sampler,
                              (float4)((float)x + 0.5f, (float)y + 0.5f,
                                       (float)z + 0.5f, 0.0f)));
}

/* Below the first voxel centre (u < 0 on some axis: a coarse brick's LOD
 * region, see shared.h) the texture unit would clamp; there the value is
 * extrapolated by hand from the 8 voxels of the first cell. */
static inline BW_SAMPLE bw_value(BW_BRICK_ARG brick, float s, float3 u0,
                                 float3 du, float3 ulo, float3 um, int3 cm,
                                 int3 o)
{
    float3 u = clamp(fma((float3)(s), du, u0), ulo, um);
    if (u.x >= 0.0f && u.y >= 0.0f && u.z >= 0.0f)
        return BW_IMG(read_imagef(brick, bw_sampler, (float4)(u + 0.5f, 0.0f))) *
               BW_VOXEL_MAX;
    int3 i = min(convert_int3(fmax(u, (float3)(0.0f))), cm);
    float3 f = u - convert_float3(i);
    BW_SAMPLE v00 = mix(bw_voxel(brick, i.x, i.y, i.z),
                    bw_voxel(brick, i.x + o.x, i.y, i.z), f.x);
    BW_SAMPLE v10 = mix(bw_voxel(brick, i.x, i.y + o.y, i.z),
                        bw_voxel(brick, i.x + o.x, i.y + o.y, i.z), f.x);
    BW_SAMPLE v01 = mix(bw_voxel(brick, i.x, i.y, i.z + o.z),
                        bw_voxel(brick, i.x + o.x, i.y, i.z + o.z), f.x);
    BW_SAMPLE v11 = mix(bw_voxel(brick, i.x, i.y + o.y, i.z + o.z),
                    bw_voxel(brick, i.x + o.x, i.y + o.y, i.z + o.z), f.x);
    return mix(mix(v00, v10, f.y), mix(v01, v11, f.y), f.z) * BW_VOXEL_MAX;
}
#else
static inline BW_SAMPLE bw_value(BW_BRICK_ARG brick, float s, float3 u0,
                                 float3 du, float3 ulo, float3 um, int3 cm,
                                 int sy, int sz, int ox, int oy, int oz)
{
    /* u >= ulo >= -0.5: truncation gives cell 0 below the first centre and
     * a negative weight, i.e. linear extrapolation (see shared.h) */
    float ux = clamp(fma(s, du.x, u0.x), ulo.x, um.x);
    float uy = clamp(fma(s, du.y, u0.y), ulo.y, um.y);
    float uz = clamp(fma(s, du.z, u0.z), ulo.z, um.z);
    int ix = min((int)ux, cm.x), iy = min((int)uy, cm.y), iz = min((int)uz, cm.z);
    float fx = ux - (float)ix, fy = uy - (float)iy, fz = uz - (float)iz;
    __global const BW_VOXEL *q = brick + (ix + iy * sy + iz * sz);
    BW_SAMPLE v00 = mix(BW_LOAD(q[0]), BW_LOAD(q[ox]), fx);
    BW_SAMPLE v10 = mix(BW_LOAD(q[oy]), BW_LOAD(q[oy + ox]), fx);
    BW_SAMPLE v01 = mix(BW_LOAD(q[oz]), BW_LOAD(q[oz + ox]), fx);
    BW_SAMPLE v11 = mix(BW_LOAD(q[oz + oy]), BW_LOAD(q[oz + oy + ox]), fx);
    return mix(mix(v00, v10, fy), mix(v01, v11, fy), fz);
}
#endif

/* Pre-integration lookup (shared.h): bilinear in the table at (front index
 * xf, back index xb), both already clamped to [0, tf_n - 1]; n1 = tf_n + 1
 * is the row stride. */
static inline float4 bw_preint(__global const float4 *tf, int n1, float xf,
                               float xb)
{
    int ef = (int)xf, eb = (int)xb;
    float ff = xf - (float)ef;
    int e = eb * n1 + ef;
    float4 r0 = mix(tf[e], tf[e + 1], ff);
    float4 r1 = mix(tf[e + n1], tf[e + n1 + 1], ff);
    return mix(r0, r1, xb - (float)eb);
}

__kernel void bw_render(__global float4 *tile, BW_BRICK_ARG brick,
                        __global const float4 *tf, const bw_brick_params p,
                        __global float4 *state)
{
    int gx = (int)get_global_id(0);
    int gy = (int)get_global_id(1);
    if (gx >= p.rect_w || gy >= p.rect_h)
        return;
    int i = p.rect_x0 + gx;
    int j = p.rect_y0 + gy;
    if (i < 0 || j < 0 || i >= p.tile_w || j >= p.tile_h)
        return;
    int pix = j * p.tile_w + i;
    float4 acc = tile[pix];
    if (acc.w >= p.ert)
        return;

    float step = p.pixel_step > 0.0f ? p.pixel_step : 1.0f;
    float cx = step == 1.0f ? (float)(p.tile_x0 + i) + 0.5f
                            : (float)p.tile_x0 + ((float)i + 0.5f) * step;
    float cy = step == 1.0f ? (float)(p.tile_y0 + j) + 0.5f
                            : (float)p.tile_y0 + ((float)j + 0.5f) * step;
    float X = cx * p.ndc_sx - p.ndc_ax;
    float Y = p.ndc_ay - cy * p.ndc_sy;
    float3 eye = (float3)(p.eye[0], p.eye[1], p.eye[2]);
    float3 d = (float3)(p.dir[0], p.dir[1], p.dir[2]) +
               X * (float3)(p.right[0], p.right[1], p.right[2]) +
               Y * (float3)(p.up[0], p.up[1], p.up[2]);

    float tin = -INFINITY, tout = INFINITY;
    int miss = 0;
    bw_slab(eye.x, d.x, p.owner_lo[0], p.owner_hi[0], &tin, &tout, &miss);
    bw_slab(eye.y, d.y, p.owner_lo[1], p.owner_hi[1], &tin, &tout, &miss);
    bw_slab(eye.z, d.z, p.owner_lo[2], p.owner_hi[2], &tin, &tout, &miss);
    bw_clip(&p, eye, d, &tin, &tout, &miss);
    tin = fmax(tin, 0.0f);
    if (miss || !(tin < tout) || !(p.dz > 0.0f))
        return;

    /* the pixel's lattice offset (shared.h); 0 without jitter */
    float jit = 0.0f;
    if (p.jitter > 0.0f) {
        int istep = (int)step;
        jit = p.jitter * bw_jitter_frac(p.tile_x0 + i * istep,
                                        p.tile_y0 + j * istep);
    }
    float kf0 = ceil((tin - jit) / p.dz);
    float kf1 = ceil((tout - jit) / p.dz);
    if (!(kf1 - kf0 <= BW_MAX_SAMPLES))
        kf1 = kf0 + BW_MAX_SAMPLES;
    int ks = max(p.kstride, 1);
    if (!(kf1 * (float)ks <= BW_MAX_K)) {   /* k*ks must stay an int */
        state[pix] = (float4)(-1.0f, 0.0f, 0.0f, 0.0f);
        return;
    }
    int k0 = bw_kceil(tin - jit, p.dz);
    int k1 = kf1 - kf0 == BW_MAX_SAMPLES ? k0 + (int)BW_MAX_SAMPLES
                                         : max(bw_kceil(tout - jit, p.dz), k0);
    /* The first sample's length (shared.h): from the last sample of the
     * brick drawn just before on this ray, when this brick starts where
     * that one ended; that sample's value is the front of the first
     * pre-integrated segment.  The new state's value is filled in after
     * the loop. */
    float4 st = state[pix];
    int adjacent = st.x == tin;
    int w0 = adjacent ? k0 * ks - as_int(st.y) : ks;
    int pre = p.classify == BW_CLASSIFY_PRE;
    float4 nst = k1 > k0 ? (float4)(tout, as_float((k1 - 1) * ks), st.z, st.w)
                         : (float4)(adjacent ? tout : -1.0f, st.y, st.z, st.w);

    /* Per-ray constants, hoisted out of the loop.  The sample position in
     * voxel units, (eye + t d - origin) * inv_voxel, in the brick-local
     * frame (shared.h): u0 + s du, s = t - ref_t (one fma per axis); it is
     * continuous in t, so bricks still agree on every value (rounding
     * aside). */
    float ci = cx - p.ref_cx, cj = cy - p.ref_cy;
    float3 fex = (float3)(p.fex[0], p.fex[1], p.fex[2]);
    float3 fey = (float3)(p.fey[0], p.fey[1], p.fey[2]);
    float3 ffx = (float3)(p.ffx[0], p.ffx[1], p.ffx[2]);
    float3 ffy = (float3)(p.ffy[0], p.ffy[1], p.ffy[2]);
    float3 u0 = fma((float3)(cj), fey, fma((float3)(ci), fex,
                    (float3)(p.fu0[0], p.fu0[1], p.fu0[2])));
    float3 du = fma((float3)(cj), ffy, fma((float3)(ci), ffx,
                    (float3)(p.fdu[0], p.fdu[1], p.fdu[2])));
    int kref = p.ref_k;
    if (p.probe) {   /* tests: a sample's position instead of drawing */
        int kp = p.probe == 1 ? k0 : p.probe == 2 ? k0 + 1 : k1 - 1;
        float3 u = fma((float3)((float)(kp - kref) * p.dz + jit), du, u0);
        tile[pix] = (float4)(u, as_float(p.probe == 3 ? k1 : kp));
        return;
    }
    float3 um = (float3)((float)(p.dims[0] - 1), (float)(p.dims[1] - 1),
                         (float)(p.dims[2] - 1));
    float ratio = p.ratio_scale * length(d);
    float ratio0 = w0 == ks ? ratio : ratio * ((float)w0 / (float)ks);
    float tfmax = (float)(p.tf_n - 1);
    float tflo = p.tf_lo, tfsc = p.tf_scale, ert = p.ert, dz = p.dz;
    float3 ulo = (float3)(p.u_lo[0], p.u_lo[1], p.u_lo[2]);
#if BW_COLOUR
    float4 w4 = (float4)(p.scalar_w[0], p.scalar_w[1], p.scalar_w[2], p.scalar_w[3]);
#endif
#if BW_USE_IMAGES
    int3 cm = (int3)(max(p.dims[0] - 2, 0), max(p.dims[1] - 2, 0),
                     max(p.dims[2] - 2, 0));
    int3 o = (int3)(p.dims[0] >= 2, p.dims[1] >= 2, p.dims[2] >= 2);
#else
    /* Cell corner limit: i0 <= dims-2 so that i0+1 is in the brick; an axis
     * of one voxel uses i0 = 0 and a zero step (its weight is 0 anyway). */
    int3 cm = (int3)(max(p.dims[0] - 2, 0), max(p.dims[1] - 2, 0),
                     max(p.dims[2] - 2, 0));
    int sy = p.dims[0], sz = p.dims[0] * p.dims[1];
    int ox = p.dims[0] >= 2 ? 1 : 0;
    int oy = p.dims[1] >= 2 ? sy : 0;
    int oz = p.dims[2] >= 2 ? sz : 0;
#endif

    /* the brick value at depth t, and at sample k (shared.h's s) */
#if BW_USE_IMAGES
#define BW_VALUE_S(s) bw_value(brick, (s), u0, du, ulo, um, cm, o)
#else
#define BW_VALUE_S(s) bw_value(brick, (s), u0, du, ulo, um, cm, sy, sz, ox, oy, oz)
#endif
#define BW_VALUE(t) BW_VALUE_S((t) - p.ref_t)
#define BW_SAMPLE_AT(k) BW_VALUE_S((float)((k) - kref) * dz + jit)
    /* Pre-integration's first segment (shared.h) starts at the ray's front
     * node: the previous sample (value and depth in the state), or where
     * the ray starts -- here, or where the state says (a brick before that
     * took no sample on the ray). */
    int n1 = p.tf_n + 1;
    float vf = st.z, tnode = st.w;
    if (pre && !(adjacent && as_int(st.y) >= 0)) {
        tnode = adjacent ? st.w : tin;
        vf = adjacent ? st.z : BW_SCALAR(BW_VALUE(tin));
        ratio0 = ratio * fmax(((float)k0 * dz + jit - tnode) / dz, 0.0f);
        nst = k1 > k0 ? nst : (float4)(tout, as_float(-1), vf, tnode);
    }
    /* Software-pipelined by one sample: the brick value of sample k+1 is
     * fetched while sample k goes through the table and the compositing, so
     * the two dependency chains overlap.  The extra fetch past the last
     * sample reads inside the brick (u is clamped) and is dropped. */
    BW_SAMPLE v = BW_SAMPLE_AT(k0);
    for (int k = k0; k < k1; k++) {
        BW_SAMPLE vn = BW_SAMPLE_AT(k + 1);
        float x = clamp((BW_SCALAR(v) - tflo) * tfsc, 0.0f, tfmax);
        float4 ent;
        if (pre) {
            ent = bw_preint(tf, n1, clamp((vf - tflo) * tfsc, 0.0f, tfmax), x);
        } else {
            int e = (int)x;
            ent = mix(tf[e], tf[e + 1], x - (float)e);
        }
        float a = bw_alpha(ent.w, k == k0 ? ratio0 : ratio);
        float w = (1.0f - acc.w) * a;
        acc += w * (float4)(BW_RGB(v, ent), 1.0f);
        if (acc.w >= ert)
            break;
        vf = BW_SCALAR(v);
        v = vn;
    }
    /* after a whole brick vf is its last sample's value (a ray that
     * stopped is never drawn again, so its state no longer matters) */
    if (k1 > k0) {
        nst.z = vf;
        tnode = (float)(k1 - 1) * dz + jit;
        nst.w = tnode;
    }
    /* Pre: where the ray leaves the outer box or a clip plane here, the
     * segment from its last node to that exit is drawn too, so every ray
     * is integrated over exactly [entry, exit] (shared.h). */
    if (pre && acc.w < ert &&
        (bw_exits(eye.x, d.x, p.owner_lo[0], p.owner_hi[0], p.outer, 1, tout) ||
         bw_exits(eye.y, d.y, p.owner_lo[1], p.owner_hi[1], p.outer, 4, tout) ||
         bw_exits(eye.z, d.z, p.owner_lo[2], p.owner_hi[2], p.outer, 16, tout) ||
         bw_clip_exits(&p, eye, d, tout))) {
        float vb = BW_SCALAR(BW_VALUE(tout));
        float4 ent = bw_preint(tf, n1, clamp((vf - tflo) * tfsc, 0.0f, tfmax),
                               clamp((vb - tflo) * tfsc, 0.0f, tfmax));
        float a = bw_alpha(ent.w, ratio * fmax((tout - tnode) / dz, 0.0f));
        acc += (1.0f - acc.w) * a * (float4)(ent.xyz, 1.0f);
    }
    state[pix] = nst;
    tile[pix] = acc;
}

#else
/* ------------------------------------------------------------------ */
/* One packet of 16 pixels per work item                               */

/*
 * Lane l of a packet is pixel (l % BW_PACKET_W, l / BW_PACKET_W) of a
 * BW_PACKET_W x BW_PACKET_H block of the launch rectangle; work item
 * (gx, gy) is block (gx, gy).  Every lane runs the one-pixel algorithm
 * above with the same operations, vectorised: the sample loop runs k over
 * the union of the live lanes' [k0, k1) and a lane takes sample k only
 * while k is in its own range and its alpha is below ert, so each pixel
 * gets exactly its own samples and stops where the one-pixel kernel
 * stops.  A 4x4 block (the default) keeps the lanes' sample ranges, and the
 * voxels they read, closer together than a row of 16.
 *
 * Lanes outside the rectangle or the tile, and lanes whose ray misses the
 * brick, are dead: they take no sample and are not written back.  Dead
 * lanes still compute (their own pixel's ray), and every voxel and table
 * index is clamped into its buffer (a NaN to the first entry), so all
 * loads are in bounds whatever a lane holds.
 */
#define BW_LANES 16
#ifndef BW_PACKET_W
#define BW_PACKET_W 4
#endif
#define BW_PACKET_H (BW_LANES / BW_PACKET_W)
#if BW_PACKET_W < 1 || BW_PACKET_W > BW_LANES || BW_LANES % BW_PACKET_W
#error "BW_PACKET_W must divide 16"
#endif

typedef float16 bw_vf;
typedef int16 bw_vi;
typedef uint16 bw_vu;

#define BW_IOTA (bw_vi)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)
#define BW_VOXEL_BITS (8 * (int)sizeof(BW_VOXEL))
#define BW_VOXEL_MASK ((1u << BW_VOXEL_BITS) - 1u)

BW_DEFINE_ALPHA(bw_alpha16, float16, int16)
BW_DEFINE_KCEIL(bw_kceil16, float16, int16)

/*
 * Gathers.  On AVX-512 the loads are vpgatherdd/vpgatherdq through the
 * compiler's x86 builtins (LLVM 15 does not turn 16 indexed scalar loads
 * into a gather); elsewhere, or with -DBW_NO_X86_GATHER, lane by lane.
 * Both give the same values (test_cl.c checks the bits).  The builtins take
 * a plain pointer; a PoCL CPU device has one flat address space, which the
 * cast through ulong relies on.
 */
#if defined(__AVX512F__) && !defined(BW_NO_X86_GATHER)
#define BW_X86_GATHER 1
#else
#define BW_X86_GATHER 0
#endif

#if !BW_COLOUR
/* The 32-bit word at voxel q of each lane: the voxel in the low
 * BW_VOXEL_BITS, its +x neighbour above them (little endian). */
static inline bw_vu bw_gather_word(__global const BW_VOXEL *b, bw_vi q)
{
#if BW_X86_GATHER
    return as_uint16(__builtin_ia32_gathersiv16si(
        (bw_vi)(0), (const void *)(ulong)b, q, (ushort)0xffff,
        (int)sizeof(BW_VOXEL)));
#else
    int qa[BW_LANES];
    uint w[BW_LANES];
    vstore16(q, 0, qa);
    for (int l = 0; l < BW_LANES; l++)
        w[l] = (uint)b[qa[l]] | (uint)b[qa[l] + 1] << BW_VOXEL_BITS;
    return vload16(0, w);
#endif
}
#endif

#if BW_COLOUR
/* The rgba8 voxel at q of each lane as one 32-bit word (r in the low
 * byte). */
static inline bw_vu bw_gather_voxel(__global const BW_VOXEL *b, bw_vi q)
{
#if BW_X86_GATHER
    return as_uint16(__builtin_ia32_gathersiv16si(
        (bw_vi)(0), (const void *)(ulong)b, q, (ushort)0xffff, 4));
#else
    int qa[BW_LANES];
    uint w[BW_LANES];
    vstore16(q, 0, qa);
    for (int l = 0; l < BW_LANES; l++)
        w[l] = as_uint(b[qa[l]]);
    return vload16(0, w);
#endif
}
#endif

/* mix() and clamp() written out: PoCL's mix() is not contracted into an
 * fma, and its clamp() carries the NaN fix-ups of fmin/fmax, which cost two
 * more instructions per call (a NaN here becomes lo). */
static inline bw_vf bw_lerp(bw_vf a, bw_vf b, bw_vf t)
{
    return fma(t, b - a, a);
}

static inline bw_vf bw_clamp(bw_vf x, float lo, float hi)
{
    x = x > lo ? x : (bw_vf)(lo);
    return x < hi ? x : (bw_vf)(hi);
}

/* 1 when the sign bit of any lane of m is set; PoCL's any() tests the lanes
 * one by one. */
static inline int bw_any(bw_vi m)
{
    int8 a = m.lo | m.hi;
    int4 b = a.lo | a.hi;
    int2 c = b.lo | b.hi;
    return (c.x | c.y) < 0;
}

#if !BW_COLOUR
/* Linear interpolation along x between the voxel at q and its neighbour. */
static inline bw_vf bw_pair(__global const BW_VOXEL *b, bw_vi q, bw_vf fx)
{
    bw_vu w = bw_gather_word(b, q);
    bw_vf v0 = convert_float16(w & BW_VOXEL_MASK);
    bw_vf v1 = convert_float16((w >> BW_VOXEL_BITS) & BW_VOXEL_MASK);
    return bw_lerp(v0, v1, fx);
}
#endif

#if BW_COLOUR
/* Linear interpolation along x between the voxel at q and the one at q +
 * ox (ox 0 or 1), channel by channel into c[0..3]. */
static inline void bw_pair4(__global const BW_VOXEL *b, bw_vi q, int ox,
                            bw_vf fx, bw_vf c[4])
{
    bw_vu w0 = bw_gather_voxel(b, q), w1 = bw_gather_voxel(b, q + ox);
    for (int ch = 0; ch < 4; ch++) {
        bw_vf v0 = convert_float16((w0 >> (8 * ch)) & 0xffu);
        bw_vf v1 = convert_float16((w1 >> (8 * ch)) & 0xffu);
        c[ch] = bw_lerp(v0, v1, fx);
    }
}
#endif

/* The TF table entries e and e + 1 of each lane, mixed by f, as (r, g, b,
 * L) vectors. */
static inline void bw_tf_lookup(__global const float4 *tf, bw_vi e, bw_vf f,
                                bw_vf *r, bw_vf *g, bw_vf *b, bw_vf *L)
{
#if BW_X86_GATHER
    /* 64-bit gathers (half the loads of 32-bit ones): entries e and e + 1
     * are the qwords 2e .. 2e+3 of the table, (r, g) (b, L) (r, g) (b, L);
     * lanes 0-7 and 8-15 each take four gathers, and the pairs are split
     * into components by one two-source permute per vector. */
    __global const long *t = (__global const long *)tf;
    int8 lo2 = e.lo << 1, hi2 = e.hi << 1;
#define BW_TF_GATHER8(c, idx)                                               \
    as_float16(__builtin_ia32_gathersiv8di((long8)(0),                      \
                                           (const void *)(ulong)(t + (c)), \
                                           (idx), (uchar)0xff, 8))
#define BW_EVEN(a, b)                                                       \
    __builtin_shufflevector(a, b, 0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20,   \
                            22, 24, 26, 28, 30)
#define BW_ODD(a, b)                                                        \
    __builtin_shufflevector(a, b, 1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21,   \
                            23, 25, 27, 29, 31)
    bw_vf rg0l = BW_TF_GATHER8(0, lo2), rg0h = BW_TF_GATHER8(0, hi2);
    bw_vf bL0l = BW_TF_GATHER8(1, lo2), bL0h = BW_TF_GATHER8(1, hi2);
    bw_vf rg1l = BW_TF_GATHER8(2, lo2), rg1h = BW_TF_GATHER8(2, hi2);
    bw_vf bL1l = BW_TF_GATHER8(3, lo2), bL1h = BW_TF_GATHER8(3, hi2);
    *r = bw_lerp(BW_EVEN(rg0l, rg0h), BW_EVEN(rg1l, rg1h), f);
    *g = bw_lerp(BW_ODD(rg0l, rg0h), BW_ODD(rg1l, rg1h), f);
    *b = bw_lerp(BW_EVEN(bL0l, bL0h), BW_EVEN(bL1l, bL1h), f);
    *L = bw_lerp(BW_ODD(bL0l, bL0h), BW_ODD(bL1l, bL1h), f);
#undef BW_TF_GATHER8
#undef BW_EVEN
#undef BW_ODD
#else
    int ea[BW_LANES];
    float c[8][BW_LANES];
    vstore16(e, 0, ea);
    for (int l = 0; l < BW_LANES; l++) {
        float4 a = tf[ea[l]], z = tf[ea[l] + 1];
        c[0][l] = a.x, c[1][l] = a.y, c[2][l] = a.z, c[3][l] = a.w;
        c[4][l] = z.x, c[5][l] = z.y, c[6][l] = z.z, c[7][l] = z.w;
    }
    *r = bw_lerp(vload16(0, c[0]), vload16(0, c[4]), f);
    *g = bw_lerp(vload16(0, c[1]), vload16(0, c[5]), f);
    *b = bw_lerp(vload16(0, c[2]), vload16(0, c[6]), f);
    *L = bw_lerp(vload16(0, c[3]), vload16(0, c[7]), f);
#endif
}

/* The pre-integration table's entries at (front index xf, back index xb)
 * of each lane, bilinear, as (r, g, b, L) vectors: two rows of
 * bw_tf_lookup(); n1 = tf_n + 1 is the row stride. */
static inline void bw_preint16(__global const float4 *tf, int n1, bw_vf xf,
                               bw_vf xb, bw_vf *r, bw_vf *g, bw_vf *b,
                               bw_vf *L)
{
    bw_vi ef = convert_int16(xf), eb = convert_int16(xb);
    bw_vf ff = xf - convert_float16(ef), fb = xb - convert_float16(eb);
    bw_vi e = eb * n1 + ef;
    bw_vf r0, g0, b0, L0, r1, g1, b1, L1;
    bw_tf_lookup(tf, e, ff, &r0, &g0, &b0, &L0);
    bw_tf_lookup(tf, e + n1, ff, &r1, &g1, &b1, &L1);
    *r = bw_lerp(r0, r1, fb);
    *g = bw_lerp(g0, g1, fb);
    *b = bw_lerp(b0, b1, fb);
    *L = bw_lerp(L0, L1, fb);
}

/* As bw_slab() above, per lane: the eye is the same for every lane, so
 * whether it lies in the slab is one test. */
static inline void bw_slab16(float e, bw_vf d, float lo, float hi,
                             bw_vf *tin, bw_vf *tout, bw_vi *miss)
{
    bw_vi nz = d != 0.0f;
    bw_vf t1 = (lo - e) / d;
    bw_vf t2 = (hi - e) / d;
    *tin = select(*tin, fmax(*tin, fmin(t1, t2)), nz);
    *tout = select(*tout, fmin(*tout, fmax(t1, t2)), nz);
    if (!(e >= lo && e < hi))
        *miss |= ~nz;
}

/* As bw_exits() above, per lane. */
static inline bw_vi bw_exits16(float e, bw_vf d, float lo, float hi, int outer,
                               int lo_bit, bw_vf tout)
{
    bw_vi r = (bw_vi)(0);
    if (outer & (lo_bit << 1))
        r |= (d > 0.0f) & ((hi - e) / d == tout);
    if (outer & lo_bit)
        r |= (d < 0.0f) & ((lo - e) / d == tout);
    return r;
}

static inline int bw_hmin(bw_vi v)
{
    int8 a = min(v.lo, v.hi);
    int4 b = min(a.lo, a.hi);
    int2 c = min(b.lo, b.hi);
    return min(c.x, c.y);
}

static inline int bw_hmax(bw_vi v)
{
    int8 a = max(v.lo, v.hi);
    int4 b = max(a.lo, a.hi);
    int2 c = max(b.lo, b.hi);
    return max(c.x, c.y);
}

/* As bw_clip_exits() above, per lane. */
static inline bw_vi bw_clip_exits16(const bw_brick_params *p, bw_vf dx,
                                    bw_vf dy, bw_vf dz, bw_vf tout)
{
    bw_vi r = (bw_vi)(0);
    for (int c = 0; c < p->nclip; c++) {
        float nx = p->clip[c][0], ny = p->clip[c][1], nz = p->clip[c][2];
        bw_vf nd = nx * dx + ny * dy + nz * dz;
        float ne = nx * p->eye[0] + ny * p->eye[1] + nz * p->eye[2] +
                   p->clip[c][3];
        r |= (nd < 0.0f) & (-ne / nd == tout);
    }
    return r;
}

/* As bw_clip() above, per lane. */
static inline void bw_clip16(const bw_brick_params *p, bw_vf dx, bw_vf dy,
                             bw_vf dz, bw_vf *tin, bw_vf *tout, bw_vi *miss)
{
    for (int c = 0; c < p->nclip; c++) {
        float nx = p->clip[c][0], ny = p->clip[c][1], nz = p->clip[c][2];
        bw_vf nd = nx * dx + ny * dy + nz * dz;
        float ne = nx * p->eye[0] + ny * p->eye[1] + nz * p->eye[2] +
                   p->clip[c][3];
        bw_vf tc = -ne / nd;
        *tin = select(*tin, fmax(*tin, tc), nd > 0.0f);
        *tout = select(*tout, fmin(*tout, tc), nd < 0.0f);
        if (ne < 0.0f)
            *miss |= nd == 0.0f;
    }
}

__kernel void bw_render(__global float4 *tile, __global const BW_VOXEL *brick,
                        __global const float4 *tf, const bw_brick_params p,
                        __global float4 *state)
{
    int bx = (int)get_global_id(0) * BW_PACKET_W;
    int by = (int)get_global_id(1) * BW_PACKET_H;
    if (bx >= p.rect_w || by >= p.rect_h || !(p.dz > 0.0f))
        return;
    bw_vi lx = BW_IOTA % BW_PACKET_W, ly = BW_IOTA / BW_PACKET_W;
    bw_vi i = p.rect_x0 + bx + lx, j = p.rect_y0 + by + ly;
    bw_vi live = (bx + lx < p.rect_w) & (by + ly < p.rect_h) & (i >= 0) &
                 (j >= 0) & (i < p.tile_w) & (j < p.tile_h);

    /* The accumulated pixels, lane by lane (a dead lane reads pixel 0). */
    int pa[BW_LANES], la[BW_LANES];
    float acc[4][BW_LANES];
    vstore16(select((bw_vi)(0), j * p.tile_w + i, live), 0, pa);
    for (int l = 0; l < BW_LANES; l++) {
        float4 a = tile[pa[l]];
        acc[0][l] = a.x, acc[1][l] = a.y, acc[2][l] = a.z, acc[3][l] = a.w;
    }
    bw_vf R = vload16(0, acc[0]), G = vload16(0, acc[1]);
    bw_vf B = vload16(0, acc[2]), A = vload16(0, acc[3]);
    float ert = p.ert;
    live &= A < ert;

    float step = p.pixel_step > 0.0f ? p.pixel_step : 1.0f;
    bw_vf cx, cy;
    if (step == 1.0f) {
        cx = convert_float16(p.tile_x0 + i) + 0.5f;
        cy = convert_float16(p.tile_y0 + j) + 0.5f;
    } else {
        cx = (float)p.tile_x0 + (convert_float16(i) + 0.5f) * step;
        cy = (float)p.tile_y0 + (convert_float16(j) + 0.5f) * step;
    }
    bw_vf X = cx * p.ndc_sx - p.ndc_ax;
    bw_vf Y = p.ndc_ay - cy * p.ndc_sy;
    bw_vf dx = p.dir[0] + X * p.right[0] + Y * p.up[0];
    bw_vf dy = p.dir[1] + X * p.right[1] + Y * p.up[1];
    bw_vf dzv = p.dir[2] + X * p.right[2] + Y * p.up[2];

    bw_vf tin = -INFINITY, tout = INFINITY;
    bw_vi miss = 0;
    bw_slab16(p.eye[0], dx, p.owner_lo[0], p.owner_hi[0], &tin, &tout, &miss);
    bw_slab16(p.eye[1], dy, p.owner_lo[1], p.owner_hi[1], &tin, &tout, &miss);
    bw_slab16(p.eye[2], dzv, p.owner_lo[2], p.owner_hi[2], &tin, &tout, &miss);
    bw_clip16(&p, dx, dy, dzv, &tin, &tout, &miss);
    tin = fmax(tin, 0.0f);
    live &= ~miss & (tin < tout);

    float dz = p.dz;
    int ks = max(p.kstride, 1);
    /* each lane's lattice offset (shared.h); 0 without jitter */
    bw_vf jit = (bw_vf)(0.0f);
    if (p.jitter > 0.0f) {
        int istep = (int)step;
        int qx[BW_LANES], qy[BW_LANES];
        float ja[BW_LANES];
        vstore16(p.tile_x0 + i * istep, 0, qx);
        vstore16(p.tile_y0 + j * istep, 0, qy);
        for (int l = 0; l < BW_LANES; l++)
            ja[l] = p.jitter * bw_jitter_frac(qx[l], qy[l]);
        jit = vload16(0, ja);
    }
    bw_vf kf0 = ceil((tin - jit) / dz);
    bw_vf kf1 = ceil((tout - jit) / dz);
    kf1 = select(kf0 + BW_MAX_SAMPLES, kf1, kf1 - kf0 <= BW_MAX_SAMPLES);
    bw_vi big = live & (kf1 * (float)ks > BW_MAX_K);   /* k*ks must stay an int */
    live &= ~big;
    bw_vi k0 = bw_kceil16(select((bw_vf)(0.0f), tin - jit, live), dz);
    bw_vi k1 = select(bw_kceil16(select((bw_vf)(0.0f), tout - jit, live), dz),
                      k0 + (int)BW_MAX_SAMPLES, kf1 - kf0 == BW_MAX_SAMPLES);
    k1 = select((bw_vi)(0), max(k1, k0), live);
    k0 = select((bw_vi)(0), k0, live);

    /* Per-ray constants, as in the one-pixel kernel (the brick-local
     * frame of shared.h). */
    bw_vf ci = cx - p.ref_cx, cj = cy - p.ref_cy;
#define BW_FRAME16(a, u, du)                                                \
    bw_vf u = fma(cj, (bw_vf)(p.fey[a]), fma(ci, (bw_vf)(p.fex[a]),         \
                                             (bw_vf)(p.fu0[a])));           \
    bw_vf du = fma(cj, (bw_vf)(p.ffy[a]), fma(ci, (bw_vf)(p.ffx[a]),        \
                                              (bw_vf)(p.fdu[a])))
    BW_FRAME16(0, u0x, dux);
    BW_FRAME16(1, u0y, duy);
    BW_FRAME16(2, u0z, duz);
#undef BW_FRAME16
    int kref = p.ref_k;
    if (p.probe) {   /* tests: a sample's position instead of drawing */
        bw_vi kp = p.probe == 1 ? k0 : p.probe == 2 ? k0 + 1 : k1 - 1;
        bw_vf sp = convert_float16(kp - kref) * dz + jit;
        float ua[3][BW_LANES];
        int ka[BW_LANES];
        vstore16(fma(sp, dux, u0x), 0, ua[0]);
        vstore16(fma(sp, duy, u0y), 0, ua[1]);
        vstore16(fma(sp, duz, u0z), 0, ua[2]);
        vstore16(p.probe == 3 ? k1 : kp, 0, ka);
        vstore16(live, 0, la);
        for (int l = 0; l < BW_LANES; l++)
            if (la[l])
                tile[pa[l]] = (float4)(ua[0][l], ua[1][l], ua[2][l], as_float(ka[l]));
        return;
    }
    float umx = (float)(p.dims[0] - 1), umy = (float)(p.dims[1] - 1);
    float umz = (float)(p.dims[2] - 1);
    float ulx = p.u_lo[0], uly = p.u_lo[1], ulz = p.u_lo[2];
    float tfmax = (float)(p.tf_n - 1), tflo = p.tf_lo, tfsc = p.tf_scale;
    /* Cell corner limit and neighbour steps as in the one-pixel kernel;
     * the +x neighbour comes with the voxel's 32-bit word (for an axis of
     * one voxel its weight is exactly 0). */
    int cmx = max(p.dims[0] - 2, 0), cmy = max(p.dims[1] - 2, 0);
    int cmz = max(p.dims[2] - 2, 0);
    int sy = p.dims[0], sz = p.dims[0] * p.dims[1];
    int oy = p.dims[1] >= 2 ? sy : 0;
    int oz = p.dims[2] >= 2 ? sz : 0;
    int pre = p.classify == BW_CLASSIFY_PRE, n1 = p.tf_n + 1;

    /* The cell of each lane's sample at depth ref_t + s: declares q, the
     * index of its first voxel, and fx, fy, fz, the weights in it. */
#define BW_CELL16(s)                                                        \
        bw_vf ux = bw_clamp(fma((s), dux, u0x), ulx, umx);                  \
        bw_vf uy = bw_clamp(fma((s), duy, u0y), uly, umy);                  \
        bw_vf uz = bw_clamp(fma((s), duz, u0z), ulz, umz);                  \
        bw_vi cx0 = min(convert_int16(ux), cmx);                            \
        bw_vi cy0 = min(convert_int16(uy), cmy);                            \
        bw_vi cz0 = min(convert_int16(uz), cmz);                            \
        bw_vf fx = ux - convert_float16(cx0);                               \
        bw_vf fy = uy - convert_float16(cy0);                               \
        bw_vf fz = uz - convert_float16(cz0);                               \
        bw_vi q = cx0 + cy0 * sy + cz0 * sz
#if BW_COLOUR
    int oxc = p.dims[0] >= 2 ? 1 : 0;
    float sw0 = p.scalar_w[0], sw1 = p.scalar_w[1], sw2 = p.scalar_w[2];
    float sw3 = p.scalar_w[3];
    /* Colour: each channel at depth ref_t + s, trilinear (the one-pixel bw_value),
     * into cr, cg, cb (0..255) and the scalar v = scalar_w . (r, g, b, a). */
#define BW_CVALUE16(s, v, cr, cg, cb)                                       \
    do {                                                                    \
        BW_CELL16(s);                                                       \
        bw_vf c00[4], c10[4], c01[4], c11[4], cc[4];                        \
        bw_pair4(brick, q, oxc, fx, c00);                                   \
        bw_pair4(brick, q + oy, oxc, fx, c10);                              \
        bw_pair4(brick, q + oz, oxc, fx, c01);                              \
        bw_pair4(brick, q + oz + oy, oxc, fx, c11);                         \
        for (int ch = 0; ch < 4; ch++)                                      \
            cc[ch] = bw_lerp(bw_lerp(c00[ch], c10[ch], fy),                 \
                             bw_lerp(c01[ch], c11[ch], fy), fz);            \
        (cr) = cc[0];                                                       \
        (cg) = cc[1];                                                       \
        (cb) = cc[2];                                                       \
        (v) = fma(cc[3], sw3, fma(cc[2], sw2, fma(cc[1], sw1, cc[0] * sw0))); \
    } while (0)
#define BW_VALUE16(s, v)                                                    \
    do {                                                                    \
        bw_vf dr_, dg_, db_;                                                \
        BW_CVALUE16(s, v, dr_, dg_, db_);                                   \
    } while (0)
#else
    /* The brick value at depth ref_t + s of each lane (the one-pixel
     * bw_value). */
#define BW_VALUE16(s, v)                                                    \
    do {                                                                    \
        BW_CELL16(s);                                                       \
        bw_vf v00 = bw_pair(brick, q, fx), v10 = bw_pair(brick, q + oy, fx); \
        bw_vf v01 = bw_pair(brick, q + oz, fx);                             \
        bw_vf v11 = bw_pair(brick, q + oz + oy, fx);                        \
        (v) = bw_lerp(bw_lerp(v00, v10, fy), bw_lerp(v01, v11, fy), fz);    \
    } while (0)
#endif

    /* The per-pixel LOD state and the first sample's length (shared.h),
     * lane by lane as in the one-pixel kernel.  Pre-integration: each
     * lane's front value for its first segment (vpa) and, for a lane with
     * no previous sample, that segment's length from where its ray starts
     * (r0a, in steps); the state's value is rewritten after the loop. */
    int k0a[BW_LANES], k1a[BW_LANES], bga[BW_LANES], w0a[BW_LANES];
    int fra[BW_LANES];
    float tia[BW_LANES], toa[BW_LANES], vpa[BW_LANES], r0a[BW_LANES];
    float jia[BW_LANES], vta[BW_LANES], tna[BW_LANES];
    vstore16(k0, 0, k0a);
    vstore16(k1, 0, k1a);
    vstore16(live, 0, la);
    vstore16(big, 0, bga);
    vstore16(tin, 0, tia);
    vstore16(tout, 0, toa);
    if (pre) {
        bw_vf vt;
        BW_VALUE16(tin - p.ref_t, vt);   /* where a ray starting here starts */
        vstore16(vt, 0, vta);
        vstore16(jit, 0, jia);
    }
    for (int l = 0; l < BW_LANES; l++) {
        w0a[l] = ks;
        fra[l] = 0;
        vpa[l] = tna[l] = 0.0f;
        r0a[l] = 1.0f;
        if (bga[l]) {
            state[pa[l]] = (float4)(-1.0f, 0.0f, 0.0f, 0.0f);
        } else if (la[l]) {
            float4 st = state[pa[l]];
            int adjacent = st.x == tia[l];
            if (adjacent)
                w0a[l] = k0a[l] * ks - as_int(st.y);
            float4 nst = k1a[l] > k0a[l]
                             ? (float4)(toa[l], as_float((k1a[l] - 1) * ks), st.z, st.w)
                             : (float4)(adjacent ? toa[l] : -1.0f, st.y, st.z, st.w);
            vpa[l] = st.z;
            tna[l] = st.w;
            if (pre && !(adjacent && as_int(st.y) >= 0)) {
                float tnode = adjacent ? st.w : tia[l];
                vpa[l] = adjacent ? st.z : vta[l];
                tna[l] = tnode;
                r0a[l] = fmax(((float)k0a[l] * dz + jia[l] - tnode) / dz, 0.0f);
                fra[l] = -1;
                if (k1a[l] <= k0a[l])
                    nst = (float4)(toa[l], as_float(-1), vpa[l], tnode);
            }
            state[pa[l]] = nst;
        }
    }
    bw_vi w0 = vload16(0, w0a);
    bw_vf vp = vload16(0, vpa);

    int kmin = bw_hmin(select((bw_vi)(INT_MAX), k0, live));
    int kmax = bw_hmax(select((bw_vi)(INT_MIN), k1, live));
    if (kmin >= kmax && !(pre && bw_any(live)))
        return;   /* (pre: a ray may still end here, see below) */

    bw_vf ratio = p.ratio_scale * sqrt(dx * dx + dy * dy + dzv * dzv);
    bw_vf ratio0 = select(ratio * (convert_float16(w0) / (float)ks), ratio,
                          w0 == ks);
    if (pre)
        ratio0 = select(ratio0, ratio * vload16(0, r0a), vload16(0, fra));

    for (int k = kmin; k < kmax; k++) {
        bw_vi go = (k < k1) & (A < ert);
        bw_vi on = go & (k >= k0);
        if (!bw_any(on)) {
            if (!bw_any(go & live))
                break;
            continue;
        }
        bw_vf v;
#if BW_COLOUR
        bw_vf sr, sg, sb;
        BW_CVALUE16((float)(k - kref) * dz + jit, v, sr, sg, sb);
#else
        BW_VALUE16((float)(k - kref) * dz + jit, v);
#endif

        bw_vf x = bw_clamp((v - tflo) * tfsc, 0.0f, tfmax);
        bw_vf er, eg, eb, eL;
        if (pre) {
            /* the front: the previous sample's value (or the ray's start) */
            bw_preint16(tf, n1, bw_clamp((vp - tflo) * tfsc, 0.0f, tfmax), x,
                        &er, &eg, &eb, &eL);
            vp = select(vp, v, on);
        } else {
            bw_vi e = convert_int16(x);
            bw_tf_lookup(tf, e, x - convert_float16(e), &er, &eg, &eb, &eL);
        }
#if BW_COLOUR
        /* the colour from the data, the opacity from the table */
        er = sr * (1.0f / 255.0f);
        eg = sg * (1.0f / 255.0f);
        eb = sb * (1.0f / 255.0f);
#endif
        bw_vf a = bw_alpha16(eL, select(ratio, ratio0, k == k0));
        bw_vf w = select((bw_vf)(0.0f), (1.0f - A) * a, on);
        R += w * er;
        G += w * eg;
        B += w * eb;
        A += w;
    }
    /* Pre: the segment from each lane's last node to where its ray leaves
     * the outer box or a clip plane in this brick (the one-pixel kernel's
     * tail); the node: the last sample taken here, else the state's. */
    bw_vf tn = vload16(0, tna);
    if (pre) {
        tn = select(tn, convert_float16(k1 - 1) * dz + jit, k1 > k0);
        bw_vi fin = bw_exits16(p.eye[0], dx, p.owner_lo[0], p.owner_hi[0], p.outer, 1, tout) |
                    bw_exits16(p.eye[1], dy, p.owner_lo[1], p.owner_hi[1], p.outer, 4, tout) |
                    bw_exits16(p.eye[2], dzv, p.owner_lo[2], p.owner_hi[2], p.outer, 16,
                               tout) |
                    bw_clip_exits16(&p, dx, dy, dzv, tout);
        fin &= live & (A < ert);
        if (bw_any(fin)) {
            bw_vf vb;
            BW_VALUE16(tout - p.ref_t, vb);
            bw_vf er, eg, eb, eL;
            bw_preint16(tf, n1, bw_clamp((vp - tflo) * tfsc, 0.0f, tfmax),
                        bw_clamp((vb - tflo) * tfsc, 0.0f, tfmax), &er, &eg, &eb, &eL);
            bw_vf a = bw_alpha16(eL, ratio * fmax((tout - tn) / dz, 0.0f));
            bw_vf w = select((bw_vf)(0.0f), (1.0f - A) * a, fin);
            R += w * er;
            G += w * eg;
            B += w * eb;
            A += w;
        }
    }
#undef BW_VALUE16
#undef BW_CELL16
#if BW_COLOUR
#undef BW_CVALUE16
#endif

    vstore16(R, 0, acc[0]);
    vstore16(G, 0, acc[1]);
    vstore16(B, 0, acc[2]);
    vstore16(A, 0, acc[3]);
    vstore16(live, 0, la);
    if (pre) {
        /* the last sample's value, for the next brick's first segment (a
         * lane that stopped is never drawn again) */
        vstore16(vp, 0, vpa);
        vstore16(tn, 0, tna);
        for (int l = 0; l < BW_LANES; l++)
            if (la[l] && k1a[l] > k0a[l]) {
                state[pa[l]].z = vpa[l];
                state[pa[l]].w = tna[l];
            }
    }
    for (int l = 0; l < BW_LANES; l++)
        if (la[l])
            tile[pa[l]] = (float4)(acc[0][l], acc[1][l], acc[2][l], acc[3][l]);
}
#endif
