/*
 * render.h - one tile of one frame: cull, fetch, upload, one kernel launch
 * per visible brick front to back, read back.
 *
 * Payloads come from a brick_source (the local RAM cache over the store on
 * one rank, or the distributed memory in dist.c), so this file knows neither
 * MPI nor OpenCL.
 */
#ifndef RENDER_H
#define RENDER_H

#include "camera.h"
#include "cl.h"
#include "image.h"
#include "lod.h"
#include "store.h"
#include "tf.h"

#include <stddef.h>
#include <stdint.h>

struct brick_source {
    void *ctx;
    /* Payload of brick id, valid until release(); NULL with message. */
    const void *(*acquire)(void *ctx, int64_t id);
    void (*release)(void *ctx, int64_t id);
    /* Optional: the bricks about to be acquired, in order (to pipeline). */
    void (*prefetch)(void *ctx, const int64_t *ids, int64_t n);
    /* Optional: called between brick launches (to serve remote requests). */
    void (*poll)(void *ctx);
    /* Optional: after acquire(id) returned NULL, what to draw in id's place.
     * 0 when id's payload is damaged (failed its CRC; the source reports
     * it): *anc = its nearest intact ancestor, or -1 when it has none (id's
     * region is drawn empty).  A negative BW_E* code when acquire failed for
     * another reason (the tile fails).  Without it every failure fails. */
    int (*stand_in)(void *ctx, int64_t id, int64_t *anc);
};

struct render_opts {
    int level;               /* level drawn; -1 = finest */
    double sampling;         /* samples per voxel of the level drawn */
    double ert;              /* early ray termination opacity */
    size_t device_mem;       /* device cache budget, bytes */
    enum bwcl_bricks bricks;
    int device;              /* -1: BRICKWALL_DEVICE or 0 */
    int empty_skip;          /* drop bricks transparent under the TF */
    /* BW_CLASSIFY_POST (0, the default): the TF at each sample's value;
     * BW_CLASSIFY_PRE: the pre-integration table (tf.h) over each segment
     * between samples, one table for every level and length (its opacity
     * is exact at any length; kernels/shared.h) */
    int classify;
    int jitter;              /* 1: per-pixel lattice offsets (shared.h) */
    int preint_n;            /* pre table entries per axis for u16 data; 0:
                                TF_PREINT_N16 (u8 always TF_PREINT_N8) */
    double opacity_unit;     /* world thickness whose opacity the TF gives;
                                0: render_s0 (the smallest finest spacing).
                                Two stores of one volume at different
                                resolutions draw alike only with one unit */
};

/* Clipping: samples outside the box or any plane are not taken, bricks
 * wholly outside are neither fetched nor drawn. */
struct render_clip {
    int box;                    /* 1: lo/hi in force */
    double lo[3], hi[3];
    int nplanes;                /* <= BW_MAX_CLIP; kept: n.p + d >= 0 */
    double planes[BW_MAX_CLIP][4];
};

struct render_stats {
    int64_t tiles, bricks_visible, bricks_drawn;
    int64_t dev_hits, dev_misses, bytes_uploaded;
    int64_t dev_hit_bytes;   /* store bytes (store_brick size) of the device hits */
    double cull_s, fetch_s, upload_s, kernel_s, readback_s;
};

struct renderer;

/* A renderer drawing store s; NULL with message (OpenCL errors included). */
struct renderer *renderer_create(struct store *s, const struct render_opts *o,
                                 const struct brick_source *src);
void renderer_destroy(struct renderer *r);
const char *renderer_device(const struct renderer *r);
/* Sets the TF (in input units) for the next tiles: builds the kernel's
 * table, with --classify pre also the pre-integration table over the TF's
 * range and the store's value range together (TF changes only: it depends
 * on no sampling rate, level or length). */
int renderer_set_tf(struct renderer *r, const struct tf *tf);
/* stop(ctx) is asked before each brick is submitted; when it returns
 * non-zero the tile stops there: renderer_tile and renderer_tile_pass wait
 * for the launches already queued and return RENDER_ABORTED, the image
 * left partial.  NULL: never stop. */
#define RENDER_ABORTED 1
void renderer_set_abort(struct renderer *r, int (*stop)(void *ctx), void *ctx);
/* A new frame begins (a new view): the device cache's frame-aware
 * replacement (devcache.h) counts it.  Call before the frame's first tile
 * (every pass of a frame belongs to that frame). */
void renderer_frame_begin(struct renderer *r);
/* Samples per voxel (> 0, finite) for the next tiles; -BW_EARG otherwise. */
int renderer_set_sampling(struct renderer *r, double sampling);
/* Clipping for the next tiles (NULL: none). */
void renderer_set_clip(struct renderer *r, const struct render_clip *c);
const struct render_clip *renderer_clip(const struct renderer *r);
/* Renders canvas rectangle (x0, y0, out->w, out->h) of view v at the fixed
 * level of the options into out (premultiplied RGBA), adding to *st. */
int renderer_tile(struct renderer *r, const struct view *v, int64_t x0, int64_t y0,
                  struct image *out, struct render_stats *st);
/* Renders pass `pass` of cut c (lod.h) over canvas rectangle (x0, y0, w, h)
 * into out, which holds ceil(w/step) x ceil(h/step) pixels: pixel (i, j) is
 * the canvas point (x0 + (i+0.5) step, y0 + (j+0.5) step) -- step 1 is the
 * full density, 2 and 4 the coarse pixels of a moving camera.  Samples sit
 * on the nested lattices of kernels/shared.h: level l at lod_level_stride(l)
 * times the finest step for the sampling rate. */
int renderer_tile_pass(struct renderer *r, const struct view *v, const struct lod_cut *c,
                       int pass, int64_t x0, int64_t y0, int w, int h, int step,
                       struct image *out, struct render_stats *st);
/* The bricks tile (x0, y0, w, h) would draw, front to back, into *out (its
 * earlier contents replaced; its counters untouched): the selection of
 * renderer_tile_pass(c, pass) with a cut, of renderer_tile() with c NULL.
 * Nothing is fetched, uploaded or drawn (to predict the next frame's
 * bricks).  0, or a negative BW_E* code with a message. */
int renderer_tile_bricks(struct renderer *r, const struct view *v, const struct lod_cut *c,
                         int pass, int64_t x0, int64_t y0, int w, int h, struct cull_list *out);
/* 1 when brick id is transparent under the current TF (empty-space
 * skipping on). */
int renderer_brick_empty(const struct renderer *r, int64_t id);
/* The TF's opacity summary (for lod_params.ctf); NULL before a TF is set or
 * with empty-space skipping off. */
const struct cull_tf *renderer_cull_tf(const struct renderer *r);
/* 1 when brick id is in the device cache now. */
int renderer_has(const struct renderer *r, int64_t id);

/* The level-spacing convention: sample spacing in depth for level l at
 * sampling F (smallest voxel width of l / F), and s0 (smallest finest
 * spacing). */
/* Default early-ray-termination opacity for the outputs written: a ray
 * stops once the light it could still gather (1 - alpha) is below half the
 * quantum q of the finest output -- 8-bit PNG 1/255, 16-bit PNG 1/65535,
 * half-float EXR 2^-11 (its step just below 1) -- so that stopping cannot
 * change an output value by more than half a step: 1 - q/2. */
double render_default_ert(int png16, int exr);

double render_sample_step(const struct oct_layout *lay, int level, double sampling);
double render_s0(const struct oct_layout *lay);

#endif
