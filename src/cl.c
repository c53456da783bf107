/*
 * cl.c - the OpenCL box: device choice, program build, the tile buffer, the
 * TF table and one kernel launch per brick (see cl.h).
 *
 * Device memory held here, besides the bricks (devcache.c):
 *   tile  float4[w*h], grown only, cleared by bwcl_tile_begin(), read back by
 *         bwcl_tile_read(); pixel (i, j) at j*w + i, row 0 at the top.
 *   tf    float4[n+1]: the table's (r, g, b, L) entries and the last entry
 *         once more, so the kernel may always read entry i+1.
 *   preint float4[(n+1)*(n+1)]: the pre-integration table (tf.h), row j
 *         (back value) at j*(n+1), the last column and the last row once
 *         more; bound in tf's place by a launch with classify = pre.
 *   state float4[w*h]: the per-pixel LOD state (shared.h), reset with the
 *         tile.
 * A buffer brick is its payload followed by BWCL_BRICK_PAD zero bytes.
 *
 * A launch has one work item per pixel of the brick's rectangle, or with
 * the packet kernel one per packet of 16 pixels (step[0] x step[1]),
 * rounded up to whole work-groups; the kernel drops what lies outside.
 *
 * Everything goes through one in-order queue.  Launches are queued without
 * waiting; the blocking read in bwcl_tile_read() is where the host waits
 * for them (besides a brick upload, which copies the payload before it
 * returns, and the device cache waiting for the launches that use a brick
 * before it releases it).  Kernel arguments are captured at enqueue time,
 * so one kernel object serves every launch.
 *
 * Launch completion: launches are numbered 0, 1, ... in queue order; done
 * is the count known finished (launches [0, done) have completed).  The
 * events of the last BWCL_EVENTS launches not known finished are kept in a
 * ring (launch k in ev[k % BWCL_EVENTS], for k in [ev_lo, launches)); when
 * it is full the oldest is let go unseen, since on an in-order queue any
 * later launch's completion implies it.  A finish or a blocking read marks
 * every launch done.
 */
#define _POSIX_C_SOURCE 200809L
#include "cl_internal.h"

#include <assert.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The program source: kernels/shared.h followed by kernels/render.cl,
 * generated into build/gen/kernel_src.c by tools/embed.sh. */
extern const char bw_kernel_src[];

_Static_assert(sizeof(bw_brick_params) == 121 * 4,
               "bw_brick_params must hold 4-byte scalars only, no padding");

/* The buffer kernel's variant (render.cl): on CPU devices one work item
 * marches a packet of BWCL_PACKET_W x 16/BWCL_PACKET_W pixels in float16
 * registers (PoCL 3.1 runs the one-pixel kernel one ray at a time: its
 * work-group vectoriser gives up on the per-ray sample loop); elsewhere one
 * work item is one pixel.  On PoCL 3.1 (AVX-512, 1 thread, 1920x1080,
 * 128^3 u16 in bricks of 32) 4x4 packets took ~10% less time than rows of
 * 16; 8x2 and 2x8 were within noise of 4x4. */
#ifndef BWCL_PACKET_W
#define BWCL_PACKET_W 4
#endif
#define BWCL_LANES 16
_Static_assert(BWCL_PACKET_W >= 1 && BWCL_LANES % BWCL_PACKET_W == 0,
               "BWCL_PACKET_W must divide 16");

/* Work-group shape (work items).  One-pixel kernel on GPUs: a warp-friendly
 * 16x8.  Packet kernel on CPU devices: LOCAL_CPU_X x LOCAL_CPU_Y packets,
 * 16x8 pixels (PoCL hands each work-group to one core as one task; on the
 * machine above 2x2, 4x2 and 4x4 packets were within noise, 1x1 a little
 * slower, and a brick's rectangle still splits into enough groups for both
 * cores).  The one-pixel kernel on a CPU device (tests, benchmarks) gets
 * 8x8.  Shrunk at create time if the kernel allows fewer work items. */
#ifndef BWCL_LOCAL_CPU_X
#define BWCL_LOCAL_CPU_X 4
#endif
#ifndef BWCL_LOCAL_CPU_Y
#define BWCL_LOCAL_CPU_Y 2
#endif
#define BWCL_LOCAL_PIXEL_CPU 8
#define BWCL_LOCAL_GPU_X 16
#define BWCL_LOCAL_GPU_Y 8

#define BWCL_KERNEL "bw_render"

/* Launch events kept (see the file header). */
#define BWCL_EVENTS 64

struct bwcl {
    cl_device_id device;
    cl_context ctx;
    cl_command_queue queue;
    cl_program prog;
    cl_kernel kernel;
    enum bw_type voxel;
    int images, is_cpu;
    cl_bool unified;            /* CL_DEVICE_HOST_UNIFIED_MEMORY */
    size_t host_align;          /* CL_DEVICE_MEM_BASE_ADDR_ALIGN, in bytes */
    char name[256];
    size_t img_max[3];          /* CL_DEVICE_IMAGE3D_MAX_WIDTH/HEIGHT/DEPTH */
    size_t local[2];
    int packet;                 /* 1: the packet kernel (see BWCL_PACKET_W) */
    int step[2];                /* pixels per work item along x and y: the
                                   packet shape, or 1 x 1 */

    cl_mem tf;
    int tf_n;
    cl_mem preint;              /* the pre-integration table, or NULL */
    int preint_n;

    cl_mem tile;
    size_t tile_cap;            /* bytes allocated */
    cl_mem state;               /* float4 per pixel: the LOD state (shared.h) */
    size_t state_cap;
    int tile_w, tile_h;         /* current tile; 0 before bwcl_tile_begin() */

    uint64_t launches;          /* kernel launches queued so far */
    uint64_t done;              /* launches [0, done) known finished */
    uint64_t ev_lo;             /* ev[] holds launches [ev_lo, launches) */
    cl_event ev[BWCL_EVENTS];
};

static const char *cl_errname(cl_int e)
{
#define E(x) case x: return #x
    switch (e) {
    E(CL_SUCCESS); E(CL_DEVICE_NOT_FOUND); E(CL_DEVICE_NOT_AVAILABLE);
    E(CL_COMPILER_NOT_AVAILABLE); E(CL_MEM_OBJECT_ALLOCATION_FAILURE);
    E(CL_OUT_OF_RESOURCES); E(CL_OUT_OF_HOST_MEMORY);
    E(CL_PROFILING_INFO_NOT_AVAILABLE); E(CL_MEM_COPY_OVERLAP);
    E(CL_IMAGE_FORMAT_MISMATCH); E(CL_IMAGE_FORMAT_NOT_SUPPORTED);
    E(CL_BUILD_PROGRAM_FAILURE); E(CL_MAP_FAILURE);
    E(CL_MISALIGNED_SUB_BUFFER_OFFSET);
    E(CL_EXEC_STATUS_ERROR_FOR_EVENTS_IN_WAIT_LIST);
    E(CL_COMPILE_PROGRAM_FAILURE); E(CL_LINKER_NOT_AVAILABLE);
    E(CL_LINK_PROGRAM_FAILURE); E(CL_DEVICE_PARTITION_FAILED);
    E(CL_KERNEL_ARG_INFO_NOT_AVAILABLE);
    E(CL_INVALID_VALUE); E(CL_INVALID_DEVICE_TYPE); E(CL_INVALID_PLATFORM);
    E(CL_INVALID_DEVICE); E(CL_INVALID_CONTEXT);
    E(CL_INVALID_QUEUE_PROPERTIES); E(CL_INVALID_COMMAND_QUEUE);
    E(CL_INVALID_HOST_PTR); E(CL_INVALID_MEM_OBJECT);
    E(CL_INVALID_IMAGE_FORMAT_DESCRIPTOR); E(CL_INVALID_IMAGE_SIZE);
    E(CL_INVALID_SAMPLER); E(CL_INVALID_BINARY); E(CL_INVALID_BUILD_OPTIONS);
    E(CL_INVALID_PROGRAM); E(CL_INVALID_PROGRAM_EXECUTABLE);
    E(CL_INVALID_KERNEL_NAME); E(CL_INVALID_KERNEL_DEFINITION);
    E(CL_INVALID_KERNEL); E(CL_INVALID_ARG_INDEX); E(CL_INVALID_ARG_VALUE);
    E(CL_INVALID_ARG_SIZE); E(CL_INVALID_KERNEL_ARGS);
    E(CL_INVALID_WORK_DIMENSION); E(CL_INVALID_WORK_GROUP_SIZE);
    E(CL_INVALID_WORK_ITEM_SIZE); E(CL_INVALID_GLOBAL_OFFSET);
    E(CL_INVALID_EVENT_WAIT_LIST); E(CL_INVALID_EVENT);
    E(CL_INVALID_OPERATION); E(CL_INVALID_GL_OBJECT);
    E(CL_INVALID_BUFFER_SIZE); E(CL_INVALID_MIP_LEVEL);
    E(CL_INVALID_GLOBAL_WORK_SIZE); E(CL_INVALID_PROPERTY);
    E(CL_INVALID_IMAGE_DESCRIPTOR); E(CL_INVALID_COMPILER_OPTIONS);
    E(CL_INVALID_LINKER_OPTIONS); E(CL_INVALID_DEVICE_PARTITION_COUNT);
    case -1001: return "CL_PLATFORM_NOT_FOUND_KHR";
    default: return "unknown OpenCL error";
    }
#undef E
}

/* Records "OpenCL: CALL (WHAT): CL_NAME (code)" and returns -BW_ECL. */
static int cl_fail(const char *call, const char *what, cl_int err)
{
    return bw_error(BW_ECL, "OpenCL: %s (%s): %s (%d)", call, what,
                    cl_errname(err), (int)err);
}

/* Marks launches [0, n) finished and lets their events go. */
static void retire(struct bwcl *cl, uint64_t n)
{
    if (n > cl->launches)
        n = cl->launches;
    for (; cl->ev_lo < n; cl->ev_lo++)
        clReleaseEvent(cl->ev[cl->ev_lo % BWCL_EVENTS]);
    if (n > cl->done)
        cl->done = n;
}

/* The launch whose event says launches [0, n) finished (n > done): n - 1,
 * or when its event was let go the oldest one kept, a later launch. */
static uint64_t witness(const struct bwcl *cl, uint64_t n)
{
    uint64_t k = n - 1 >= cl->ev_lo ? n - 1 : cl->ev_lo;
    assert(n > cl->done && k < cl->launches);
    return k;
}

/* The device index: o->device, or BRICKWALL_DEVICE, or 0. */
static int pick_index(const struct bwcl_opts *o, int *idx, const char **from)
{
    *from = "bwcl_opts.device";
    if (o->device >= 0) {
        *idx = o->device;
        return 0;
    }
    if (o->device != -1)
        return bw_error(BW_EARG, "bwcl_opts.device: bad value %d (want >= 0, "
                        "or -1 for BRICKWALL_DEVICE)", o->device);
    const char *s = getenv("BRICKWALL_DEVICE");
    *idx = 0;
    if (s == NULL || *s == '\0')
        return 0;
    *from = "BRICKWALL_DEVICE";
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno != 0 || end == s || *end != '\0' || v < 0 || v > INT_MAX)
        return bw_error(BW_EARG, "environment variable BRICKWALL_DEVICE: bad "
                        "value '%s' (want a device index >= 0)", s);
    *idx = (int)v;
    return 0;
}

/* Finds device number idx counting over all platforms' devices in order. */
static int find_device(int idx, const char *from, cl_device_id *out)
{
    cl_uint np = 0;
    cl_platform_id *plats = NULL;
    cl_device_id *devs = NULL;
    int rc = 0;
    cl_int err = clGetPlatformIDs(0, NULL, &np);
    if (err == -1001 || (err == CL_SUCCESS && np == 0))
        return bw_error(BW_ECL, "no OpenCL platform found (clGetPlatformIDs: "
                        "%s)", cl_errname(err));
    if (err != CL_SUCCESS)
        return cl_fail("clGetPlatformIDs", "count", err);
    plats = malloc(np * sizeof *plats);
    if (!plats)
        return bw_error(BW_ENOMEM, "OpenCL: no memory for %u platforms", np);
    err = clGetPlatformIDs(np, plats, NULL);
    if (err != CL_SUCCESS) {
        rc = cl_fail("clGetPlatformIDs", "list", err);
        goto out;
    }
    int total = 0;
    for (cl_uint p = 0; p < np; p++) {
        cl_uint nd = 0;
        err = clGetDeviceIDs(plats[p], CL_DEVICE_TYPE_ALL, 0, NULL, &nd);
        if (err == CL_DEVICE_NOT_FOUND || nd == 0)
            continue;
        if (err != CL_SUCCESS) {
            rc = cl_fail("clGetDeviceIDs", "count", err);
            goto out;
        }
        if (idx < total + (int)nd) {
            devs = malloc(nd * sizeof *devs);
            if (!devs) {
                rc = bw_error(BW_ENOMEM, "OpenCL: no memory for %u devices", nd);
                goto out;
            }
            err = clGetDeviceIDs(plats[p], CL_DEVICE_TYPE_ALL, nd, devs, NULL);
            if (err != CL_SUCCESS) {
                rc = cl_fail("clGetDeviceIDs", "list", err);
                goto out;
            }
            *out = devs[idx - total];
            goto out;
        }
        total += (int)nd;
    }
    if (total == 0)
        rc = bw_error(BW_ECL, "no OpenCL device found on %u platform(s)", np);
    else
        rc = bw_error(BW_EARG, "%s: device index %d out of range (%d OpenCL "
                      "device(s))", from, idx, total);
out:
    free(devs);
    free(plats);
    return rc;
}

static int query_device(struct bwcl *cl, cl_bool *img_support)
{
    cl_device_type type;
    cl_int err = clGetDeviceInfo(cl->device, CL_DEVICE_NAME, sizeof cl->name,
                                 cl->name, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clGetDeviceInfo", "CL_DEVICE_NAME", err);
    cl->name[sizeof cl->name - 1] = '\0';
    err = clGetDeviceInfo(cl->device, CL_DEVICE_TYPE, sizeof type, &type, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clGetDeviceInfo", "CL_DEVICE_TYPE", err);
    cl->is_cpu = (type & CL_DEVICE_TYPE_CPU) != 0;
    err = clGetDeviceInfo(cl->device, CL_DEVICE_HOST_UNIFIED_MEMORY, sizeof cl->unified,
                          &cl->unified, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clGetDeviceInfo", "CL_DEVICE_HOST_UNIFIED_MEMORY", err);
    cl_uint align_bits = 0;
    err = clGetDeviceInfo(cl->device, CL_DEVICE_MEM_BASE_ADDR_ALIGN, sizeof align_bits,
                          &align_bits, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clGetDeviceInfo", "CL_DEVICE_MEM_BASE_ADDR_ALIGN", err);
    cl->host_align = align_bits / 8;
    if (cl->host_align < sizeof(void *) || (cl->host_align & (cl->host_align - 1)))
        cl->host_align = 4096;   /* a page serves every device */
    err = clGetDeviceInfo(cl->device, CL_DEVICE_IMAGE_SUPPORT,
                          sizeof *img_support, img_support, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clGetDeviceInfo", "CL_DEVICE_IMAGE_SUPPORT", err);
    if (!*img_support)
        return 0;
    static const cl_device_info lim[3] = {CL_DEVICE_IMAGE3D_MAX_WIDTH,
                                          CL_DEVICE_IMAGE3D_MAX_HEIGHT,
                                          CL_DEVICE_IMAGE3D_MAX_DEPTH};
    for (int a = 0; a < 3; a++) {
        err = clGetDeviceInfo(cl->device, lim[a], sizeof cl->img_max[a],
                              &cl->img_max[a], NULL);
        if (err != CL_SUCCESS)
            return cl_fail("clGetDeviceInfo", "CL_DEVICE_IMAGE3D_MAX_*", err);
    }
    return 0;
}

static cl_image_format image_format(const struct bwcl *cl)
{
    cl_image_format f;
    f.image_channel_order = cl->voxel == BW_RGBA8 ? CL_RGBA : CL_R;
    f.image_channel_data_type = cl->voxel == BW_U16 ? CL_UNORM_INT16
                                                    : CL_UNORM_INT8;
    return f;
}

/* Checks that the device can hold CL_R UNORM 3D images of our voxel type. */
static int check_image_format(struct bwcl *cl)
{
    cl_uint n = 0;
    cl_image_format *fmts = NULL;
    cl_image_format want = image_format(cl);
    int rc = 0, found = 0;
    cl_int err = clGetSupportedImageFormats(cl->ctx, CL_MEM_READ_ONLY,
                                            CL_MEM_OBJECT_IMAGE3D, 0, NULL, &n);
    if (err != CL_SUCCESS)
        return cl_fail("clGetSupportedImageFormats", "count", err);
    fmts = malloc((n ? n : 1) * sizeof *fmts);
    if (!fmts)
        return bw_error(BW_ENOMEM, "OpenCL: no memory for %u image formats", n);
    err = clGetSupportedImageFormats(cl->ctx, CL_MEM_READ_ONLY,
                                     CL_MEM_OBJECT_IMAGE3D, n, fmts, NULL);
    if (err != CL_SUCCESS) {
        rc = cl_fail("clGetSupportedImageFormats", "list", err);
        goto out;
    }
    for (cl_uint i = 0; i < n; i++)
        if (fmts[i].image_channel_order == want.image_channel_order &&
            fmts[i].image_channel_data_type == want.image_channel_data_type)
            found = 1;
    if (!found)
        rc = bw_error(BW_ECL, "OpenCL device '%s': no 3D image format %s/%s "
                      "for %s voxels; use buffers", cl->name,
                      cl->voxel == BW_RGBA8 ? "CL_RGBA" : "CL_R",
                      cl->voxel == BW_U16 ? "CL_UNORM_INT16" : "CL_UNORM_INT8",
                      bw_type_name(cl->voxel));
out:
    free(fmts);
    return rc;
}

static int build_program(struct bwcl *cl, const char *extra)
{
    char opts[512];
    cl_int err;
    const char *src = bw_kernel_src;
    snprintf(opts, sizeof opts,
             "-cl-std=CL1.2 -cl-mad-enable -DBW_USE_IMAGES=%d -DBW_VOXEL=%s "
             "-DBW_VOXEL_MAX=%s -DBW_PACKET=%d -DBW_PACKET_W=%d%s%s%s",
             cl->images,
             cl->voxel == BW_U8 ? "uchar" : cl->voxel == BW_RGBA8 ? "uchar4" : "ushort",
             cl->voxel == BW_U16 ? "65535.0f" : "255.0f", cl->packet,
             cl->step[0], cl->voxel == BW_RGBA8 ? " -DBW_COLOUR=1" : "",
             extra ? " " : "", extra ? extra : "");
    cl->prog = clCreateProgramWithSource(cl->ctx, 1, &src, NULL, &err);
    if (err != CL_SUCCESS)
        return cl_fail("clCreateProgramWithSource", "render.cl", err);
    err = clBuildProgram(cl->prog, 1, &cl->device, opts, NULL, NULL);
    if (err != CL_SUCCESS) {
        char log[768] = "";
        size_t len = 0;
        /* The log is cut to what fits in one error message; its start holds
         * the first error, which is the one that matters. */
        clGetProgramBuildInfo(cl->prog, cl->device, CL_PROGRAM_BUILD_LOG, 0,
                              NULL, &len);
        char *full = len ? malloc(len + 1) : NULL;
        if (full && clGetProgramBuildInfo(cl->prog, cl->device,
                                          CL_PROGRAM_BUILD_LOG, len, full,
                                          NULL) == CL_SUCCESS) {
            full[len] = '\0';
            snprintf(log, sizeof log, "%s", full);
            for (char *c = log; *c; c++)   /* keep the message one line */
                if (*c == '\n' || *c == '\r')
                    *c = ' ';
        }
        free(full);
        return bw_error(BW_ECL, "OpenCL: clBuildProgram (render.cl, options "
                        "'%s'): %s (%d); build log: %s", opts,
                        cl_errname(err), (int)err, log);
    }
    cl->kernel = clCreateKernel(cl->prog, BWCL_KERNEL, &err);
    if (err != CL_SUCCESS)
        return cl_fail("clCreateKernel", BWCL_KERNEL, err);
    return 0;
}

/* Picks the work-group shape and shrinks it to what the kernel allows. */
static int pick_local(struct bwcl *cl)
{
    size_t maxwg = 0;
    cl_int err = clGetKernelWorkGroupInfo(cl->kernel, cl->device,
                                          CL_KERNEL_WORK_GROUP_SIZE,
                                          sizeof maxwg, &maxwg, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clGetKernelWorkGroupInfo", "CL_KERNEL_WORK_GROUP_SIZE",
                       err);
    if (cl->packet) {
        cl->local[0] = BWCL_LOCAL_CPU_X;
        cl->local[1] = BWCL_LOCAL_CPU_Y;
    } else if (cl->is_cpu) {
        cl->local[0] = cl->local[1] = BWCL_LOCAL_PIXEL_CPU;
    } else {
        cl->local[0] = BWCL_LOCAL_GPU_X;
        cl->local[1] = BWCL_LOCAL_GPU_Y;
    }
    while (cl->local[0] * cl->local[1] > maxwg && cl->local[1] > 1)
        cl->local[1] /= 2;
    while (cl->local[0] * cl->local[1] > maxwg && cl->local[0] > 1)
        cl->local[0] /= 2;
    return 0;
}

struct bwcl *bwcl_create(const struct bwcl_opts *o)
{
    return bwcl__create_variant(o, -1, NULL);
}

struct bwcl *bwcl__create_variant(const struct bwcl_opts *o, int packet_w,
                                  const char *build_opts)
{
    struct bwcl *cl = NULL;
    int idx;
    const char *from;
    cl_bool img_support = CL_FALSE;
    cl_int err;
    if (!o) {
        bw_error(BW_EARG, "bwcl_create: no options");
        return NULL;
    }
    if (o->voxel != BW_U8 && o->voxel != BW_U16 && o->voxel != BW_RGBA8) {
        bw_error(BW_EARG, "bwcl_opts.voxel: bad value '%s' (want u8, u16 or rgba8)",
                 bw_type_name(o->voxel));
        return NULL;
    }
    if (o->bricks != BWCL_AUTO && o->bricks != BWCL_IMAGE &&
        o->bricks != BWCL_BUFFER) {
        bw_error(BW_EARG, "bwcl_opts.bricks: bad value %d", (int)o->bricks);
        return NULL;
    }
    if (packet_w < -1 || (packet_w > 0 && BWCL_LANES % packet_w != 0)) {
        bw_error(BW_EARG, "bwcl__create_variant: packet width %d (want -1, "
                 "0, or a divisor of %d)", packet_w, BWCL_LANES);
        return NULL;
    }
    if (pick_index(o, &idx, &from) < 0)
        return NULL;
    cl = calloc(1, sizeof *cl);
    if (!cl) {
        bw_error(BW_ENOMEM, "bwcl_create: no memory");
        return NULL;
    }
    cl->voxel = o->voxel;
    if (find_device(idx, from, &cl->device) < 0 ||
        query_device(cl, &img_support) < 0)
        goto fail;
    if (o->bricks == BWCL_IMAGE && !img_support) {
        bw_error(BW_EARG, "bwcl_opts.bricks: images requested but OpenCL "
                 "device %d '%s' has no image support", idx, cl->name);
        goto fail;
    }
    cl->images = o->bricks == BWCL_IMAGE ||
                 (o->bricks == BWCL_AUTO && !cl->is_cpu && img_support);
    if (packet_w < 0)
        packet_w = cl->is_cpu ? BWCL_PACKET_W : 0;
    cl->packet = !cl->images && packet_w > 0;
    cl->step[0] = cl->packet ? packet_w : 1;
    cl->step[1] = cl->packet ? BWCL_LANES / packet_w : 1;

    cl->ctx = clCreateContext(NULL, 1, &cl->device, NULL, NULL, &err);
    if (err != CL_SUCCESS) {
        cl_fail("clCreateContext", cl->name, err);
        goto fail;
    }
    cl->queue = clCreateCommandQueue(cl->ctx, cl->device, 0, &err);
    if (err != CL_SUCCESS) {
        cl_fail("clCreateCommandQueue", cl->name, err);
        goto fail;
    }
    if ((cl->images && check_image_format(cl) < 0) ||
        build_program(cl, build_opts) < 0 || pick_local(cl) < 0)
        goto fail;
    return cl;
fail:
    bwcl_destroy(cl);
    return NULL;
}

void bwcl_destroy(struct bwcl *cl)
{
    if (!cl)
        return;
    if (cl->queue)
        clFinish(cl->queue);
    retire(cl, cl->launches);
    if (cl->tile)
        clReleaseMemObject(cl->tile);
    if (cl->state)
        clReleaseMemObject(cl->state);
    if (cl->tf)
        clReleaseMemObject(cl->tf);
    if (cl->preint)
        clReleaseMemObject(cl->preint);
    if (cl->kernel)
        clReleaseKernel(cl->kernel);
    if (cl->prog)
        clReleaseProgram(cl->prog);
    if (cl->queue)
        clReleaseCommandQueue(cl->queue);
    if (cl->ctx)
        clReleaseContext(cl->ctx);
    free(cl);
}

const char *bwcl_device_name(const struct bwcl *cl) { return cl->name; }
int bwcl_uses_images(const struct bwcl *cl) { return cl->images; }
int bwcl_is_cpu(const struct bwcl *cl) { return cl->is_cpu; }
int bwcl__packet_width(const struct bwcl *cl)
{
    return cl->packet ? cl->step[0] : 0;
}

int bwcl_set_tf(struct bwcl *cl, const struct tf_table *t)
{
    if (!t || !t->rgbl || t->n < 1 || t->n > (1 << 24))
        return bw_error(BW_EARG, "bwcl_set_tf: table size %d: must be in "
                        "1..2^24 with entries", t ? t->n : 0);
    size_t n = (size_t)t->n;
    float *host = malloc((n + 1) * 4 * sizeof *host);
    if (!host)
        return bw_error(BW_ENOMEM, "bwcl_set_tf: no memory for %zu entries", n);
    memcpy(host, t->rgbl, n * 4 * sizeof *host);
    memcpy(host + 4 * n, t->rgbl + 4 * (n - 1), 4 * sizeof *host);
    cl_int err;
    cl_mem m = clCreateBuffer(cl->ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                              (n + 1) * 4 * sizeof *host, host, &err);
    free(host);
    if (err != CL_SUCCESS)
        return cl_fail("clCreateBuffer", "TF table", err);
    /* Launches already queued keep the old table alive until they finish. */
    if (cl->tf)
        clReleaseMemObject(cl->tf);
    cl->tf = m;
    cl->tf_n = t->n;
    return 0;
}

int bwcl_set_preint(struct bwcl *cl, const struct tf_preint *t)
{
    if (!t || !t->rgbl || t->n < 2 || t->n > 4096)
        return bw_error(BW_EARG, "bwcl_set_preint: table size %d: must be in "
                        "2..4096 per axis with entries", t ? t->n : 0);
    size_t n = (size_t)t->n, n1 = n + 1;
    float *host = malloc(n1 * n1 * 4 * sizeof *host);
    if (!host)
        return bw_error(BW_ENOMEM, "bwcl_set_preint: no memory for %zux%zu entries",
                        n1, n1);
    for (size_t j = 0; j < n1; j++) {
        const float *row = t->rgbl + 4 * n * (j < n ? j : n - 1);
        memcpy(host + 4 * n1 * j, row, 4 * n * sizeof *host);
        memcpy(host + 4 * (n1 * j + n), row + 4 * (n - 1), 4 * sizeof *host);
    }
    cl_int err;
    cl_mem m = clCreateBuffer(cl->ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                              n1 * n1 * 4 * sizeof *host, host, &err);
    free(host);
    if (err != CL_SUCCESS)
        return cl_fail("clCreateBuffer", "pre-integration table", err);
    /* Launches already queued keep the old table alive until they finish. */
    if (cl->preint)
        clReleaseMemObject(cl->preint);
    cl->preint = m;
    cl->preint_n = t->n;
    return 0;
}

int bwcl_tile_begin(struct bwcl *cl, int w, int h)
{
    if (w < 1 || h < 1 || (int64_t)w * h > INT_MAX)
        return bw_error(BW_EARG, "bwcl_tile_begin: tile size %dx%d: each side "
                        "must be >= 1 and w*h <= %d", w, h, INT_MAX);
    size_t bytes = (size_t)w * (size_t)h * 4 * sizeof(float);
    cl_int err;
    if (bytes > cl->tile_cap) {
        if (cl->tile)
            clReleaseMemObject(cl->tile);
        cl->tile = NULL;
        cl->tile_cap = 0;
        cl->tile_w = cl->tile_h = 0;
        cl->tile = clCreateBuffer(cl->ctx, CL_MEM_READ_WRITE, bytes, NULL, &err);
        if (err != CL_SUCCESS) {
            cl->tile = NULL;
            return cl_fail("clCreateBuffer", "tile", err);
        }
        cl->tile_cap = bytes;
    }
    size_t sbytes = bytes;   /* a float4 per pixel too */
    if (sbytes > cl->state_cap) {
        if (cl->state)
            clReleaseMemObject(cl->state);
        cl->state_cap = 0;
        cl->tile_w = cl->tile_h = 0;
        cl->state = clCreateBuffer(cl->ctx, CL_MEM_READ_WRITE, sbytes, NULL, &err);
        if (err != CL_SUCCESS) {
            cl->state = NULL;
            return cl_fail("clCreateBuffer", "tile LOD state", err);
        }
        cl->state_cap = sbytes;
    }
    static const cl_float zero[4] = {0, 0, 0, 0};
    static const cl_float none[4] = {-1.0f, 0.0f, 0.0f, 0.0f};   /* no brick drawn yet */
    err = clEnqueueFillBuffer(cl->queue, cl->tile, zero, sizeof zero, 0, bytes,
                              0, NULL, NULL);
    if (err == CL_SUCCESS)
        err = clEnqueueFillBuffer(cl->queue, cl->state, none, sizeof none, 0, sbytes,
                                  0, NULL, NULL);
    if (err != CL_SUCCESS) {
        cl->tile_w = cl->tile_h = 0;
        return cl_fail("clEnqueueFillBuffer", "tile", err);
    }
    cl->tile_w = w;
    cl->tile_h = h;
    return 0;
}

void bwcl_set_frame(bw_brick_params *p, const struct bwcl_camera *c,
                    const double origin[3], const double voxel[3], double dz)
{
    /* The reference: the centre of the brick's voxel grid, its eye-space
     * depth and the canvas pixel centre nearest its projection (the canvas
     * centre when it lies behind the eye).  It depends on nothing but the
     * brick's voxels and the view -- not the tile, the rank, a clip box or
     * a LOD region -- so every launch drawing the brick's voxels gets the
     * same frame and the same bits (ci, cj are exact: canvas points are
     * integers plus halves, or multiples of a pixel step). */
    double rel[3], z = 0, xr = 0, yr = 0, dd = 0;
    for (int a = 0; a < 3; a++) {
        rel[a] = origin[a] + 0.5 * (double)(p->dims[a] - 1) * voxel[a] - c->eye[a];
        z += rel[a] * c->dir[a];
        xr += rel[a] * c->right[a];
        yr += rel[a] * c->up[a];
        dd += c->dir[a] * c->dir[a];
    }
    double rcx = c->ndc_ax / c->ndc_sx, rcy = c->ndc_ay / c->ndc_sy;
    if (z > 0 && dd > 0) {
        /* X = xr |dir|^2 / (z |right|^2) with right, up orthogonal to dir;
         * |right| = |up| = 1 for every camera here, dir's length is kept */
        rcx = (xr * dd / z + c->ndc_ax) / c->ndc_sx;
        rcy = (c->ndc_ay - yr * dd / z) / c->ndc_sy;
    }
    const double lim = 4194304.0;   /* 2^22: canvas points stay exact */
    rcx = floor(fmin(fmax(rcx, -lim), lim)) + 0.5;
    rcy = floor(fmin(fmax(rcy, -lim), lim)) + 0.5;
    if (!(rcx == rcx) || !(rcy == rcy))
        rcx = rcy = 0.5;
    double X = rcx * c->ndc_sx - c->ndc_ax;
    double Y = c->ndc_ay - rcy * c->ndc_sy;
    /* t is the eye-space depth: d . dir = |dir|^2 */
    double tc = dd > 0 ? z / dd : 0;
    double kr = dz > 0 && tc > 0 ? floor(tc / dz) : 0;
    if (!(kr <= 1073741824.0))
        kr = 1073741824.0;   /* the kernel's k - ref_k stays an int */
    double T = kr * dz;
    for (int a = 0; a < 3; a++) {
        double d = c->dir[a] + X * c->right[a] + Y * c->up[a];
        double fx = c->ndc_sx * c->right[a] / voxel[a];
        double fy = -c->ndc_sy * c->up[a] / voxel[a];
        p->fu0[a] = (float)((c->eye[a] - origin[a]) / voxel[a] + T * (d / voxel[a]));
        p->fdu[a] = (float)(d / voxel[a]);
        p->fex[a] = (float)(T * fx);
        p->fey[a] = (float)(T * fy);
        p->ffx[a] = (float)fx;
        p->ffy[a] = (float)fy;
    }
    p->ref_cx = (float)rcx;
    p->ref_cy = (float)rcy;
    p->ref_t = (float)T;
    p->ref_k = (bw_i32)kr;
}

int bwcl_draw(struct bwcl *cl, const struct devbrick *b,
              const bw_brick_params *p)
{
    if (!b || !b->mem)
        return bw_error(BW_EARG, "bwcl_draw: no brick");
    /* The launch covers the rectangle clipped to the tile. */
    int64_t x0 = p->rect_x0 > 0 ? p->rect_x0 : 0;
    int64_t y0 = p->rect_y0 > 0 ? p->rect_y0 : 0;
    int64_t x1 = (int64_t)p->rect_x0 + p->rect_w;
    int64_t y1 = (int64_t)p->rect_y0 + p->rect_h;
    if (x1 > p->tile_w)
        x1 = p->tile_w;
    if (y1 > p->tile_h)
        y1 = p->tile_h;
    if (p->rect_w <= 0 || p->rect_h <= 0 || x1 <= x0 || y1 <= y0)
        return 0;

    if (cl->tile_w == 0)
        return bw_error(BW_EARG, "bwcl_draw: no tile (bwcl_tile_begin not "
                        "called or failed)");
    if (p->tile_w != cl->tile_w || p->tile_h != cl->tile_h)
        return bw_error(BW_EARG, "bwcl_draw: params tile %dx%d but the "
                        "current tile is %dx%d", p->tile_w, p->tile_h,
                        cl->tile_w, cl->tile_h);
    int pre = p->classify == BW_CLASSIFY_PRE;
    if (p->classify != BW_CLASSIFY_POST && !pre)
        return bw_error(BW_EARG, "bwcl_draw: params classify %d (%d post, %d pre)",
                        p->classify, BW_CLASSIFY_POST, BW_CLASSIFY_PRE);
    if (!pre && (!cl->tf || p->tf_n != cl->tf_n))
        return bw_error(BW_EARG, "bwcl_draw: params tf_n %d but the uploaded "
                        "TF table has %d entries", p->tf_n, cl->tf_n);
    if (pre && (!cl->preint || p->tf_n != cl->preint_n))
        return bw_error(BW_EARG, "bwcl_draw: params tf_n %d but the uploaded "
                        "pre-integration table has %d entries per axis",
                        p->tf_n, cl->preint_n);
    if (!(p->jitter >= 0.0f) || !(p->jitter < INFINITY))
        return bw_error(BW_EARG, "bwcl_draw: params jitter %g (want >= 0, finite)",
                        (double)p->jitter);
    if (p->nclip < 0 || p->nclip > BW_MAX_CLIP || p->kstride < 0)
        return bw_error(BW_EARG, "bwcl_draw: params nclip %d (0..%d), kstride %d",
                        p->nclip, BW_MAX_CLIP, p->kstride);
    if (p->fdu[0] == 0.0f && p->fdu[1] == 0.0f && p->fdu[2] == 0.0f)
        return bw_error(BW_EARG, "bwcl_draw: params fdu (0, 0, 0): the "
                        "brick-local frame was not set (bwcl_set_frame)");
    if (p->probe < 0 || p->probe > 3)
        return bw_error(BW_EARG, "bwcl_draw: params probe %d (0..3)", p->probe);
    for (int a = 0; a < 3; a++)
        if (p->dims[a] != b->dims[a])
            return bw_error(BW_EARG, "bwcl_draw: params dims %dx%dx%d but the "
                            "brick has %dx%dx%d", p->dims[0], p->dims[1],
                            p->dims[2], b->dims[0], b->dims[1], b->dims[2]);

    bw_brick_params q = *p;
    q.rect_x0 = (bw_i32)x0;
    q.rect_y0 = (bw_i32)y0;
    q.rect_w = (bw_i32)(x1 - x0);
    q.rect_h = (bw_i32)(y1 - y0);
    size_t global[2];
    for (int a = 0; a < 2; a++) {
        size_t n = (size_t)(a ? q.rect_h : q.rect_w);
        size_t items = (n + (size_t)cl->step[a] - 1) / (size_t)cl->step[a];
        global[a] = (items + cl->local[a] - 1) / cl->local[a] * cl->local[a];
    }

    cl_int err;
    if ((err = clSetKernelArg(cl->kernel, 0, sizeof cl->tile, &cl->tile)) ||
        (err = clSetKernelArg(cl->kernel, 1, sizeof b->mem, &b->mem)) ||
        (err = clSetKernelArg(cl->kernel, 2, sizeof(cl_mem), pre ? &cl->preint : &cl->tf)) ||
        (err = clSetKernelArg(cl->kernel, 3, sizeof q, &q)) ||
        (err = clSetKernelArg(cl->kernel, 4, sizeof cl->state, &cl->state)))
        return cl_fail("clSetKernelArg", BWCL_KERNEL, err);
    cl_event ev = NULL;
    err = clEnqueueNDRangeKernel(cl->queue, cl->kernel, 2, NULL, global,
                                 cl->local, 0, NULL, &ev);
    if (err != CL_SUCCESS)
        return cl_fail("clEnqueueNDRangeKernel", BWCL_KERNEL, err);
    if (cl->launches - cl->ev_lo == BWCL_EVENTS) {
        /* the ring is full: a later launch's event will vouch for this one */
        clReleaseEvent(cl->ev[cl->ev_lo % BWCL_EVENTS]);
        cl->ev_lo++;
    }
    cl->ev[cl->launches % BWCL_EVENTS] = ev;
    cl->launches++;
    /* PoCL starts queued work at once; GPU drivers may hold it back until
     * a flush, and the host has other work to do before the next wait. */
    if (!cl->is_cpu && (err = clFlush(cl->queue)) != CL_SUCCESS)
        return cl_fail("clFlush", BWCL_KERNEL, err);
    return 0;
}

int bwcl_tile_read(struct bwcl *cl, float *rgba)
{
    if (cl->tile_w == 0)
        return bw_error(BW_EARG, "bwcl_tile_read: no tile (bwcl_tile_begin "
                        "not called or failed)");
    size_t bytes = (size_t)cl->tile_w * (size_t)cl->tile_h * 4 * sizeof(float);
    cl_int err = clEnqueueReadBuffer(cl->queue, cl->tile, CL_TRUE, 0, bytes,
                                     rgba, 0, NULL, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clEnqueueReadBuffer", "tile", err);
    retire(cl, cl->launches);   /* in order: every launch came before */
    return 0;
}

size_t bwcl__voxel_bytes(const struct bwcl *cl)
{
    return bw_type_size(cl->voxel);
}

int bwcl__brick_upload(struct bwcl *cl, const int32_t dims[3],
                       const void *payload, void *host, struct devbrick *b)
{
    char what[96];
    int64_t voxels = 1;
    b->mem = NULL;
    b->host = NULL;
    for (int a = 0; a < 3; a++) {
        if (dims[a] < 1)
            return bw_error(BW_ERANGE, "brick dims %dx%dx%d: each must be >= 1",
                            (int)dims[0], (int)dims[1], (int)dims[2]);
        voxels *= dims[a];
        if (voxels > INT32_MAX)
            return bw_error(BW_ERANGE, "brick dims %dx%dx%d: more than 2^31-1 "
                            "voxels", (int)dims[0], (int)dims[1],
                            (int)dims[2]);
        b->dims[a] = dims[a];
    }
    b->bytes = (size_t)voxels * bwcl__voxel_bytes(cl);
    snprintf(what, sizeof what, "brick %dx%dx%d", (int)dims[0], (int)dims[1],
             (int)dims[2]);
    cl_int err;
    if (!cl->images) {
        /* The kernel may read the 32-bit word at any voxel: a copy with
         * zero bytes after the payload (with CL_MEM_COPY_HOST_PTR, unlike a
         * write on the queue, the upload does not wait for queued
         * launches). */
        unsigned char *padded = host ? host : malloc(b->bytes + BWCL_BRICK_PAD);
        if (!padded)
            return bw_error(BW_ENOMEM, "%s: no memory for the upload copy",
                            what);
        memcpy(padded, payload, b->bytes);
        memset(padded + b->bytes, 0, BWCL_BRICK_PAD);
        /* On a device in host memory the buffer is the caller's block: no
         * allocation per upload, inside the driver or here. */
        cl_mem_flags where = host && cl->unified ? CL_MEM_USE_HOST_PTR : CL_MEM_COPY_HOST_PTR;
        b->mem = clCreateBuffer(cl->ctx, CL_MEM_READ_ONLY | where,
                                b->bytes + BWCL_BRICK_PAD, padded, &err);
        if (!host)
            free(padded);
        b->host = host;
        if (err != CL_SUCCESS) {
            b->mem = NULL;
            return cl_fail("clCreateBuffer", what, err);
        }
        return 0;
    }
    for (int a = 0; a < 3; a++)
        if ((size_t)dims[a] > cl->img_max[a])
            return bw_error(BW_ERANGE, "%s: axis %c exceeds the device's 3D "
                            "image limit %zu", what, "xyz"[a], cl->img_max[a]);
    /* The API takes void *; with CL_MEM_COPY_HOST_PTR it only reads. */
    void *src = (void *)(uintptr_t)payload;
    cl_image_format fmt = image_format(cl);
    cl_image_desc desc;
    memset(&desc, 0, sizeof desc);
    desc.image_type = CL_MEM_OBJECT_IMAGE3D;
    desc.image_width = (size_t)dims[0];
    desc.image_height = (size_t)dims[1];
    desc.image_depth = (size_t)dims[2];
    b->mem = clCreateImage(cl->ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                           &fmt, &desc, src, &err);
    if (err != CL_SUCCESS) {
        b->mem = NULL;
        return cl_fail("clCreateImage", what, err);
    }
    return 0;
}

size_t bwcl__brick_host_bytes(const struct bwcl *cl, const int32_t dims[3])
{
    if (cl->images)
        return 0;
    size_t v = bwcl__voxel_bytes(cl);
    for (int a = 0; a < 3; a++)
        v *= dims[a] > 0 ? (size_t)dims[a] : 0;
    return v + BWCL_BRICK_PAD;
}

size_t bwcl__host_align(const struct bwcl *cl)
{
    return cl->host_align;
}

int bwcl__brick_in_host(const struct bwcl *cl)
{
    return !cl->images && cl->unified;
}

void bwcl__brick_release(struct devbrick *b)
{
    if (b && b->mem) {
        clReleaseMemObject(b->mem);
        b->mem = NULL;
    }
}

int bwcl_finish(struct bwcl *cl)
{
    cl_int err = clFinish(cl->queue);
    if (err != CL_SUCCESS)
        return cl_fail("clFinish", cl->name, err);
    retire(cl, cl->launches);
    return 0;
}

uint64_t bwcl__launches(const struct bwcl *cl)
{
    return cl->launches;
}

int bwcl__launches_done(struct bwcl *cl, uint64_t n)
{
    if (n <= cl->done)
        return 1;
    if (n > cl->launches)
        return bw_error(BW_EARG, "bwcl__launches_done: launch count %llu, but only "
                        "%llu were queued", (unsigned long long)n,
                        (unsigned long long)cl->launches);
    uint64_t k = witness(cl, n);
    cl_int st;
    cl_int err = clGetEventInfo(cl->ev[k % BWCL_EVENTS], CL_EVENT_COMMAND_EXECUTION_STATUS,
                                sizeof st, &st, NULL);
    if (err != CL_SUCCESS)
        return cl_fail("clGetEventInfo", "launch status", err);
    if (st < 0)
        return bw_error(BW_ECL, "OpenCL: kernel launch %llu on %s failed: %s (%d)",
                        (unsigned long long)k, cl->name, cl_errname(st), (int)st);
    if (st != CL_COMPLETE)
        return 0;
    retire(cl, k + 1);
    return 1;
}

int bwcl__wait_launches(struct bwcl *cl, uint64_t n)
{
    if (n <= cl->done)
        return 0;
    if (n > cl->launches)
        return bw_error(BW_EARG, "bwcl__wait_launches: launch count %llu, but only "
                        "%llu were queued", (unsigned long long)n,
                        (unsigned long long)cl->launches);
    uint64_t k = witness(cl, n);
    cl_int err = clWaitForEvents(1, &cl->ev[k % BWCL_EVENTS]);
    if (err != CL_SUCCESS)
        return cl_fail("clWaitForEvents", "kernel launch", err);
    retire(cl, k + 1);
    return 0;
}

void bwcl__set_local(struct bwcl *cl, int lx, int ly)
{
    cl->local[0] = (size_t)(lx > 0 ? lx : 1);
    cl->local[1] = (size_t)(ly > 0 ? ly : 1);
}
