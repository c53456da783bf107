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
};

struct render_opts {
    int level;               /* level drawn; -1 = finest */
    double sampling;         /* samples per voxel of the level drawn */
    double ert;              /* early ray termination opacity */
    size_t device_mem;       /* device cache budget, bytes */
    enum bwcl_bricks bricks;
    int device;              /* -1: BRICKWALL_DEVICE or 0 */
    int empty_skip;          /* drop bricks transparent under the TF */
};

struct render_stats {
    int64_t tiles, bricks_visible, bricks_drawn;
    int64_t dev_hits, dev_misses, bytes_uploaded;
    double cull_s, fetch_s, upload_s, kernel_s, readback_s;
};

struct renderer;

/* A renderer drawing store s; NULL with message (OpenCL errors included). */
struct renderer *renderer_create(struct store *s, const struct render_opts *o,
                                 const struct brick_source *src);
void renderer_destroy(struct renderer *r);
const char *renderer_device(const struct renderer *r);
/* Sets the TF (in input units) for the next tiles. */
int renderer_set_tf(struct renderer *r, const struct tf *tf);
/* Renders canvas rectangle (x0, y0, out->w, out->h) of view v into out
 * (premultiplied RGBA), adding to *st. */
int renderer_tile(struct renderer *r, const struct view *v, int64_t x0, int64_t y0,
                  struct image *out, struct render_stats *st);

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
