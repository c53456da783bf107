/*
 * cl_internal.h - what cl.c shares with devcache.c (and with the tests and
 * benchmarks of the two): the device brick object, the calls that create
 * and drop it, and the knobs that pick a kernel variant or work-group
 * shape.  Including this pulls in <CL/cl.h>, which only these files may do.
 */
#ifndef BWCL_INTERNAL_H
#define BWCL_INTERNAL_H

#ifndef CL_TARGET_OPENCL_VERSION
#define CL_TARGET_OPENCL_VERSION 120
#endif
#include <CL/cl.h>

#include "cl.h"

/* One brick resident on the device: a buffer of dims voxels (x fastest,
 * then BWCL_BRICK_PAD zero bytes) or a 3D image of dims texels, as the bwcl
 * was created.  bytes = payload bytes (voxels * voxel size), what the
 * device cache budget counts. */
struct devbrick {
    cl_mem mem;
    int32_t dims[3];
    size_t bytes;
    void *host;     /* the host block the buffer was made from (see
                       bwcl__brick_upload), owned by the caller; or NULL */
};

/* Zero bytes stored after a buffer brick's payload: the packet kernel reads
 * the 32-bit word at any voxel (the voxel and its +x neighbour). */
#define BWCL_BRICK_PAD 4

/* As bwcl_create(), choosing the buffer kernel's variant (render.cl) for
 * tests and benchmarks: packet_w > 0 (a divisor of 16) marches packets of
 * packet_w x 16/packet_w pixels in lockstep, 0 one pixel per work item, -1
 * the default (4 x 4 packets on CPU devices, else one pixel); no effect
 * with image bricks.  build_opts (may be NULL) is appended to the
 * program's build options, e.g. "-DBW_NO_X86_GATHER".  NULL with message
 * (-BW_EARG for a bad packet_w). */
struct bwcl *bwcl__create_variant(const struct bwcl_opts *o, int packet_w,
                                  const char *build_opts);

/* The packet width of cl's kernel, 0 for one pixel per work item. */
int bwcl__packet_width(const struct bwcl *cl);

/* Bytes per voxel of cl's voxel type (1 or 2). */
size_t bwcl__voxel_bytes(const struct bwcl *cl);

/* Bytes of host block a buffer brick of dims voxels is made from
 * (payload + BWCL_BRICK_PAD, see bwcl__brick_upload); 0 with image bricks,
 * which take none.  Blocks must be aligned to bwcl__host_align() bytes
 * (the device's CL_DEVICE_MEM_BASE_ADDR_ALIGN: on a less aligned block the
 * driver may keep a copy). */
size_t bwcl__brick_host_bytes(const struct bwcl *cl, const int32_t dims[3]);
size_t bwcl__host_align(const struct bwcl *cl);
/* 1 when buffer bricks live in their host blocks (a device sharing host
 * memory, buffer bricks): the block is then the brick's device memory. */
int bwcl__brick_in_host(const struct bwcl *cl);

/* Creates b's memory object from payload (dims voxels), copying it, so the
 * caller may free payload on return.  Buffer bricks are copied (payload and
 * the zero pad) into host, a block of bwcl__brick_host_bytes() bytes that
 * the caller owns and reuses: on a device that shares host memory (a CPU)
 * the buffer lives in that block (CL_MEM_USE_HOST_PTR: the block must then
 * stay untouched until b is released and its launches have finished);
 * elsewhere the device copies it and the block is free again on return.
 * With host NULL (or image bricks) a temporary copy is malloced and freed.
 * b->host = host.  Dims must be >= 1 and within the device's limits (and
 * the voxel count within INT32_MAX: the kernel indexes with int).  0, or
 * -BW_ERANGE / -BW_ENOMEM / -BW_ECL with a message; b->mem is NULL on
 * failure. */
int bwcl__brick_upload(struct bwcl *cl, const int32_t dims[3],
                       const void *payload, void *host, struct devbrick *b);

/* Releases b's memory object (OpenCL keeps it alive until queued launches
 * that use it have finished: the device cache waits for those first, so
 * that what it releases is really freed).  Accepts NULL and a brick with
 * no object. */
void bwcl__brick_release(struct devbrick *b);

/* Launch completion, for the device cache's hard budget.  Launches
 * (bwcl_draw calls that queued a kernel) are numbered from 0 in queue
 * order; a brick drawn before bwcl__launches() returned n is used by
 * launches below n only.  bwcl_finish() and bwcl_tile_read() finish them
 * all. */
uint64_t bwcl__launches(const struct bwcl *cl);
/* 1 when launches [0, n) have all finished, 0 when some may still be
 * queued or running (asks, never waits); -BW_ECL when one failed, -BW_EARG
 * for n beyond the launches queued. */
int bwcl__launches_done(struct bwcl *cl, uint64_t n);
/* Waits until launches [0, n) have finished.  0, -BW_ECL (a failed launch
 * or wait) or -BW_EARG (n beyond the launches queued). */
int bwcl__wait_launches(struct bwcl *cl, uint64_t n);


/* Overrides the work-group shape (work items: pixels, or packets with the
 * packet kernel; values < 1 become 1), for benchmarks and tests that
 * compare shapes.  The product must not exceed the kernel's
 * CL_KERNEL_WORK_GROUP_SIZE. */
void bwcl__set_local(struct bwcl *cl, int lx, int ly);

#endif
