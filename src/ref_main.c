/*
 * brickwall-ref - the float64 reference renderer: the same scene as
 * brickwall-render (wall, camera, TF, frames), integrated per pixel in double
 * by refrender.c with a fine midpoint rule and no shortcuts (no culling, no
 * early termination, exact TF).  Its tiles are what accuracy tests compare
 * the renderer against.
 *
 *   brickwall-ref (--store STORE [--level L] | --synthetic NAME:N)
 *                 --wall WALL --camera CAM --tf TF --out DIR [options]
 *
 * A store is sampled at one level loaded whole (default the finest); a
 * synthetic volume is sampled from its continuous signal over the box
 * [0, dims] with spacing 1, which is the store brickwall-prep --synthetic
 * makes of it, so the same camera gives the same view.
 */
#define _POSIX_C_SOURCE 200809L
#include "bw.h"
#include "image.h"
#include "octree.h"
#include "args.h"
#include "refrender.h"
#include "scene.h"
#include "store.h"
#include "synthetic.h"

#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct args {
    const char *store, *synthetic, *wall, *camera, *tf, *out;
    int level;            /* -1: the finest */
    int frames;
    int rescale, png;
    int have_window;
    double window[2];       /* --window CENTER,WIDTH, input units */
    double step_fraction;
    int threads;          /* 0: one per CPU */
    enum store_scalar opacity_from; /* colour stores: the TF's scalar */
    int have_opacity_from;
};

static void usage(FILE *f)
{
    fprintf(f,
        "usage: brickwall-ref (--store STORE [--level L] | --synthetic NAME:N)\n"
        "                     --wall WALL --camera CAM --tf TF --out DIR [options]\n"
        "Float64 reference rendering: writes DIR/tile_c{col}_r{row}_{frame:05d}.exr\n"
        "(half-float premultiplied RGBA, transparent background) for every tile.\n"
        "  --store STORE          brick store to render (from brickwall-prep)\n"
        "  --level L              store level to sample, 0 = root (default: the finest)\n"
        "  --synthetic NAME:N     synthetic volume gradient|marschner-lobb|demo|ramp, N or X,Y,Z\n"
        "                         voxels; box [0,N] with spacing 1, like brickwall-prep\n"
        "  --wall WALL            wall preset (desktop, 2x2, lambdatable, lambdavision)\n"
        "                         or JSON file\n"
        "  --camera CAM           orbit:azimuth=A,elevation=E,distance=D or JSON file\n"
        "  --tf TF                transfer function preset or ParaView JSON file\n"
        "  --out DIR              output directory (created)\n"
        "  --frames K             orbit animation of K frames (default 1)\n"
        "  --tf-rescale           fit the TF to the data range (presets always are)\n"
        "  --window C,W           fit the TF to [C - W/2, C + W/2] in input units\n"
        "  --step-fraction F      depth step as a fraction of s0, the smallest voxel\n"
        "                         spacing of the finest level; a number or A/B\n"
        "                         (default 1/16); the error falls as step^2\n"
        "  --threads N            threads (default 0: one per CPU)\n"
        "  --opacity-from C       colour (rgba8) stores: the TF's opacity from luminance\n"
        "                         (Rec. 709, default), r, g, b or a; colour from the data\n"
        "  --png                  also write 16-bit PNG tiles composited over black\n"
        "  -h, --help             this text\n");
}

static int parse_int(const char *s, long lo, long hi, int *out)
{
    long v;
    if (args_int(s, lo, hi, &v) < 0)
        return -1;
    *out = (int)v;
    return 0;
}

/* A positive finite number, or a fraction A/B of two. */
static int parse_fraction(const char *s, double *out)
{
    char *end;
    double a = strtod(s, &end), b = 1.0;
    if (end == s)
        return -1;
    if (*end == '/') {
        const char *q = end + 1;
        b = strtod(q, &end);
        if (end == q)
            return -1;
    }
    if (*end || !isfinite(a) || !isfinite(b) || !(b > 0) || !(a / b > 0) ||
        !isfinite(a / b))
        return -1;
    *out = a / b;
    return 0;
}

static int parse_args(int argc, char **argv, struct args *a)
{
    enum { O_STORE = 256, O_LEVEL, O_SYN, O_WALL, O_CAMERA, O_TF, O_OUT, O_FRAMES,
           O_RESCALE, O_STEP, O_THREADS, O_PNG, O_WINDOW, O_OPACITY_FROM };
    static const struct option opts[] = {
        {"store", required_argument, 0, O_STORE}, {"level", required_argument, 0, O_LEVEL},
        {"synthetic", required_argument, 0, O_SYN}, {"wall", required_argument, 0, O_WALL},
        {"camera", required_argument, 0, O_CAMERA}, {"tf", required_argument, 0, O_TF},
        {"out", required_argument, 0, O_OUT}, {"frames", required_argument, 0, O_FRAMES},
        {"tf-rescale", no_argument, 0, O_RESCALE},
        {"window", required_argument, 0, O_WINDOW},
        {"step-fraction", required_argument, 0, O_STEP},
        {"threads", required_argument, 0, O_THREADS}, {"png", no_argument, 0, O_PNG},
        {"opacity-from", required_argument, 0, O_OPACITY_FROM},
        {"help", no_argument, 0, 'h'}, {0, 0, 0, 0}};
    int c;

    memset(a, 0, sizeof *a);
    a->level = -1;
    a->frames = 1;
    a->step_fraction = REFRENDER_STEP_FRACTION;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "h", opts, NULL)) != -1) {
        switch (c) {
        case O_STORE: a->store = optarg; break;
        case O_LEVEL:
            if (parse_int(optarg, 0, OCT_MAX_LEVELS - 1, &a->level) < 0)
                return bw_error(BW_EARG, "--level: bad value '%s' (0..%d)", optarg,
                                OCT_MAX_LEVELS - 1);
            break;
        case O_SYN: a->synthetic = optarg; break;
        case O_WALL: a->wall = optarg; break;
        case O_CAMERA: a->camera = optarg; break;
        case O_TF: a->tf = optarg; break;
        case O_OUT: a->out = optarg; break;
        case O_FRAMES:
            if (parse_int(optarg, 1, 1000000, &a->frames) < 0)
                return bw_error(BW_EARG, "--frames: bad value '%s' (1..1000000)", optarg);
            break;
        case O_RESCALE: a->rescale = 1; break;
        case O_WINDOW:
            if (tf_window_parse(optarg, a->window) < 0)
                return -BW_EARG;
            a->have_window = 1;
            break;
        case O_STEP:
            if (parse_fraction(optarg, &a->step_fraction) < 0)
                return bw_error(BW_EARG, "--step-fraction: bad value '%s' (a number > 0 "
                                "or A/B, e.g. 1/16)", optarg);
            break;
        case O_THREADS:
            if (parse_int(optarg, 0, 256, &a->threads) < 0)
                return bw_error(BW_EARG, "--threads: bad value '%s' (0..256)", optarg);
            break;
        case O_PNG: a->png = 1; break;
        case O_OPACITY_FROM:
            if (store_scalar_parse(optarg, &a->opacity_from) < 0)
                return bw_error(BW_EARG, "--opacity-from: bad value '%s' (luminance, r, g, "
                                "b or a)", optarg);
            a->have_opacity_from = 1;
            break;
        case 'h': usage(stdout); exit(0);
        default:
            return bw_error(BW_EARG, "unknown or incomplete option '%s' (see --help)",
                            argv[optind - 1]);
        }
    }
    if (optind < argc)
        return bw_error(BW_EARG, "unexpected argument '%s' (see --help)", argv[optind]);
    if (!a->store == !a->synthetic)
        return bw_error(BW_EARG, "give exactly one of --store or --synthetic (see --help)");
    if (a->synthetic && a->level >= 0)
        return bw_error(BW_EARG, "--level applies to --store only");
    if (a->synthetic && a->have_opacity_from)
        return bw_error(BW_EARG, "--opacity-from applies to --store only");
    if (!a->wall || !a->camera || !a->tf || !a->out)
        return bw_error(BW_EARG, "--wall, --camera, --tf and --out are required (see --help)");
    return 0;
}

/* Opens the volume: the source, its data range (input units) and its box. */
static int open_source(const struct args *a, struct store **st, struct refsrc **src,
                       double *lo, double *hi)
{
    if (a->store) {
        const struct oct_layout *lay;
        int rc;
        if (!(*st = store_open(a->store)))
            return -BW_EIO;
        if ((rc = store_set_scalar(*st, a->opacity_from)) < 0)
            return rc;
        lay = store_layout(*st);
        if (a->level >= lay->nlevels)
            return bw_error(BW_EARG, "%s: --level %d does not exist (levels 0..%d)",
                            a->store, a->level, lay->nlevels - 1);
        if (!(*src = refsrc_from_store(*st, a->level < 0 ? lay->nlevels - 1 : a->level)))
            return -BW_EIO;
        store_value_range(*st, lo, hi);
        return 0;
    }
    struct synth sy;
    int rc = synth_parse(a->synthetic, &sy);
    if (rc < 0)
        return rc;
    if ((rc = refrender_synth_range(&sy, a->threads, lo, hi)) < 0)
        return rc;
    if (!(*src = refsrc_from_synth(&sy)))
        return -BW_ENOMEM;
    return 0;
}

static int render_frame(const struct args *a, const struct scene *sc,
                        const struct refsrc *src, int frame, struct image *im)
{
    static const float black[3] = {0, 0, 0};
    double lo[3], hi[3], s0 = refsrc_s0(src);
    struct view v;
    char path[4200];
    int rc;

    refsrc_box(src, lo, hi);
    if ((rc = scene_view(sc, lo, hi, frame, &v)) < 0)
        return rc;
    for (int r = 0; r < sc->wall.rows; r++)
        for (int c = 0; c < sc->wall.cols; c++) {
            int64_t x0, y0;
            wall_tile_origin(&sc->wall, c, r, &x0, &y0);
            if ((rc = refrender_tile(src, &sc->tf, &v, x0, y0, im->w, im->h, s0,
                                     a->step_fraction * s0, a->threads, im->rgba)) < 0)
                return rc;
            scene_tile_path(path, sizeof path, a->out, c, r, frame, "exr");
            if ((rc = image_write_exr(im, path)) < 0)
                return rc;
            if (a->png) {
                scene_tile_path(path, sizeof path, a->out, c, r, frame, "png");
                if ((rc = image_write_png(im, path, 16, black)) < 0)
                    return rc;
            }
        }
    return 0;
}

int main(int argc, char **argv)
{
    struct args a;
    struct scene sc;
    struct store *st = NULL;
    struct refsrc *src = NULL;
    struct image *im = NULL;
    double lo = 0, hi = 0;
    int rc, scene_loaded = 0;

    if ((rc = parse_args(argc, argv, &a)) < 0)
        goto out;
    if ((rc = scene_load(&sc, a.wall, a.camera, a.tf, a.frames)) < 0)
        goto out;
    scene_loaded = 1;
    if ((rc = open_source(&a, &st, &src, &lo, &hi)) < 0)
        goto out;
    scene_fit_tf(&sc, lo, hi, a.rescale, st ? store_meta(st)->input_type : BW_U16,
                 a.have_window ? a.window : NULL);
    if ((rc = scene_mkdir_p(a.out)) < 0)
        goto out;
    if (!(im = image_new(sc.wall.tile_w, sc.wall.tile_h))) {
        rc = bw_error(BW_ENOMEM, "cannot allocate a %dx%d tile image", sc.wall.tile_w,
                      sc.wall.tile_h);
        goto out;
    }
    for (int f = 0; f < sc.frames; f++) {
        double t = bw_now();
        if ((rc = render_frame(&a, &sc, src, f, im)) < 0)
            goto out;
        printf("frame %05d: %d tiles of %dx%d in %.3f s\n", f, sc.wall.cols * sc.wall.rows,
               sc.wall.tile_w, sc.wall.tile_h, bw_now() - t);
        fflush(stdout);
    }
out:
    if (rc < 0)
        fprintf(stderr, "brickwall-ref: %s\n",
                bw_errmsg()[0] ? bw_errmsg() : "failed (no message recorded)");
    image_free(im);
    refsrc_free(src);
    store_close(st);
    if (scene_loaded)
        scene_free(&sc);
    return rc < 0 ? 1 : 0;
}
