/*
 * cl.h - the OpenCL box: platform/device/program setup, the tile
 * accumulation buffer, the TF table, and one kernel launch per brick.
 * With devcache.c the only code that includes <CL/cl.h>.
 *
 * Nothing here waits after a launch: launches are queued in order on one
 * in-order queue and bwcl_tile_read() is the one synchronisation point.
 */
#ifndef BWCL_H
#define BWCL_H

#include "bw.h"
#include "shared.h"
#include "tf.h"
#include <stddef.h>
#include <stdint.h>

enum bwcl_bricks { BWCL_AUTO = 0, BWCL_IMAGE, BWCL_BUFFER };

struct bwcl;
struct devbrick;            /* one brick resident on the device (devcache.h) */

struct bwcl_opts {
    int device;             /* index over all platforms' devices; -1: the
                               BRICKWALL_DEVICE environment variable, else 0 */
    enum bwcl_bricks bricks;/* AUTO: buffers on CPU devices, images on GPUs */
    enum bw_type voxel;     /* BW_U8, BW_U16 or BW_RGBA8 (colour kernels) */
};

/* Picks the device, builds the program (printing the build log into the
 * error message on failure), creates the queue.  NULL with message. */
struct bwcl *bwcl_create(const struct bwcl_opts *o);
void bwcl_destroy(struct bwcl *cl);
const char *bwcl_device_name(const struct bwcl *cl);
int bwcl_uses_images(const struct bwcl *cl);
int bwcl_is_cpu(const struct bwcl *cl);

/* The camera of a launch in double: eye, dir, right, up (world) and the
 * canvas mapping of kernels/shared.h (X = cx * ndc_sx - ndc_ax, Y = ndc_ay
 * - cy * ndc_sy). */
struct bwcl_camera {
    double eye[3], dir[3], right[3], up[3];
    double ndc_sx, ndc_ax, ndc_sy, ndc_ay;
};

/* Sets p's brick-local sample frame (kernels/shared.h: fu0 .. ffy, ref_*)
 * in double from camera c, the brick's voxel grid (origin = the centre of
 * its voxel 0, voxel = voxel size per axis, world units) and the sample
 * step dz of its lattice; the reference ray is the canvas pixel nearest
 * the projection of the centre of the brick's voxel grid (p's dims must be
 * set), the reference depth the lattice sample before that centre's depth.
 * It depends on the brick's voxels and the view only, so every tile,
 * rectangle, rank, clip box and LOD region gets the same frame for them.  Every launch needs it (bwcl_draw
 * refuses a frame that was not set).  Pure arithmetic: no device, no
 * failure. */
void bwcl_set_frame(bw_brick_params *p, const struct bwcl_camera *c,
                    const double origin[3], const double voxel[3], double dz);

/* Uploads the TF table (replacing any previous one). */
int bwcl_set_tf(struct bwcl *cl, const struct tf_table *t);
/* Uploads the pre-integration table (tf.h; replacing any previous one),
 * which launches with params classify = BW_CLASSIFY_PRE read in the TF
 * table's place.  0, -BW_EARG, -BW_ENOMEM or -BW_ECL. */
int bwcl_set_preint(struct bwcl *cl, const struct tf_preint *t);
/* Makes the w x h accumulation buffer current and clears it to 0. */
int bwcl_tile_begin(struct bwcl *cl, int w, int h);
/* Queues one launch drawing brick b with parameters p over p->rect. */
int bwcl_draw(struct bwcl *cl, const struct devbrick *b,
              const bw_brick_params *p);
/* Waits for every queued launch to finish (so the caller can time the
 * kernels apart from the read-back).  0 or -BW_ECL. */
int bwcl_finish(struct bwcl *cl);
/* Waits for all launches and reads the tile into rgba (w*h*4 floats,
 * premultiplied, row 0 at the top). */
int bwcl_tile_read(struct bwcl *cl, float *rgba);

#endif
