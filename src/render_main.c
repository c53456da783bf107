/*
 * brickwall-render - renders a brick store onto a display wall, one MPI rank
 * per set of tiles.
 *
 *   mpirun -np N brickwall-render --store S --wall W --camera C --tf T --out DIR
 *
 * main(): init MPI, parse, open (store, scene, device) with a collective
 * go/no-go, then either the batch frames (each: the level-of-detail cut of
 * its view, its passes on the tiles this rank owns, the tiles written, the
 * mosaic and the stats rows gathered) or, with --control and/or --http, the
 * live session (steer_session): passes are drawn until a command arrives
 * (from the console or the control room, src/http.h), which every rank
 * receives and applies before drawing again from pass 0.
 */
#define _POSIX_C_SOURCE 200809L
#include "args.h"
#include "control.h"
#include "dist.h"
#include "display.h"
#include "fetch.h"
#include "histo.h"
#include "http.h"
#include "image.h"
#include "path.h"
#include "preview.h"
#include "render.h"
#include "scene.h"
#include "stats.h"
#include "steer.h"
#include "store.h"

#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <unistd.h>

struct args {
    const char *store, *wall, *camera, *tf, *out, *stats, *shard_dir, *log_dir;
    int frames, max_frames, level, png16, exr, mosaic, bezels, tf_rescale, device, quiet;
    int have_window;
    double window[2];       /* --window CENTER,WIDTH, input units */
    double sampling, ert, lod_error, frame_budget_ms, opacity_unit;
    int progressive, motion_scale;
    struct render_clip clip;
    const char *control, *path, *http, *http_token;
    int display;             /* --display: windows on the wall */
    int live;                /* --control, --http or --display: the live session */
    size_t device_mem, ram_mem;
    enum bwcl_bricks bricks;
    float bg[3];
    int empty_skip;
    int classify, jitter, preint_n;
    int prefetch;            /* --prefetch on|off */
    int readahead;           /* --readahead on|off */
    enum store_scalar opacity_from;  /* colour stores: the TF's scalar */
};

static void usage(FILE *f)
{
    fprintf(f,
        "usage: brickwall-render --store STORE --wall WALL --camera CAM --tf TF --out DIR [options]\n"
        "  --store STORE        brick store made by brickwall-prep (required)\n"
        "  --wall WALL          JSON file or preset: desktop, 2x2, lambdatable, lambdavision\n"
        "                       (default desktop)\n"
        "  --camera CAM         JSON file (VTK names) or orbit:azimuth=A,elevation=E,distance=D\n"
        "                       (default orbit:azimuth=30,elevation=20,distance=1.5)\n"
        "  --tf TF              ParaView colour-map JSON or preset: grey, ct-bone,\n"
        "                       ct-soft, ct-lung, rainbow, cool-warm (default grey)\n"
        "  --tf-rescale         fit a TF file's range to the data range (presets always fit)\n"
        "  --window C,W         fit the TF to [C - W/2, C + W/2] in input units (HU on\n"
        "                       int16 CT: --window 40,400); ct-* presets are in HU there\n"
        "  --out DIR            output directory (required)\n"
        "  --frames K           frames; an orbit advances 360/K degrees a frame (default 1)\n"
        "  --max-frames M       render only the first M of the K frames (default all)\n"
        "  --lod-error T        level of detail: each brick at the coarsest level whose voxel\n"
        "                       covers at most T pixels (default 1; 0 = the finest everywhere)\n"
        "  --level L            draw exactly octree level L, 0 = root (instead of --lod-error)\n"
        "  --progressive        also write every refinement pass as\n"
        "                       DIR/tile_c{col}_r{row}_{frame:05d}_p{pass}.png\n"
        "  --control SPEC       live steering: JSON command lines on 'stdin' or\n"
        "                       'tcp:[ADDR:]PORT' (127.0.0.1 unless ADDR), one answer each\n"
        "  --http [ADDR:]PORT   live steering from a browser: the control room page and its\n"
        "                       JSON API on rank 0 (127.0.0.1 unless ADDR; port 0 picks one);\n"
        "                       beyond loopback every request needs a token, made and\n"
        "                       printed at start unless --http-token gives one\n"
        "  --http-token TOKEN   the token --http requires (16-128 of A-Z a-z 0-9 - _ . ~),\n"
        "                       also on loopback: 'Authorization: Bearer TOKEN' or ?token=\n"
        "  --display            show the tiles in borderless windows (SDL2) on the X displays\n"
        "                       the wall's \"displays\" name ($DISPLAY for the others), each\n"
        "                       pass on every tile at once; tiles go to the ranks on the host\n"
        "                       driving them; keys on rank 0's first window: arrows orbit,\n"
        "                       +/- zoom, q quits (a live session, like --control)\n"
        "  --motion-scale S     after a camera command draw pass 0 at 1/S of the pixel\n"
        "                       density: 1, 2 or 4 (default 2)\n"
        "  --frame-budget MS    stop refining at the last pass predicted to fit in MS\n"
        );
    fprintf(f,
        "  --path FILE.json     camera keyframes for the --frames of a movie\n"
        "  --clip-box X0,Y0,Z0,X1,Y1,Z1  draw only inside this box (world units)\n"
        "  --clip-plane NX,NY,NZ,D       draw only where NX*x+NY*y+NZ*z+D >= 0 (up to 6)\n"
        "  --sampling F         samples per voxel of the level drawn (default 1)\n"
        "  --opacity-unit U     world thickness whose opacity the TF gives (default:\n"
        "                       the smallest finest voxel spacing)\n");
    fprintf(f,
        "  --classify M         post: the TF at each sample (default); pre: pre-integrated\n"
        "                       over each segment between samples (catches thin features);\n"
        "                       pre:N with an N x N table for 16-bit data (default 512)\n"
        "  --opacity-from C     colour (rgba8) stores: the TF's opacity is read from\n"
        "                       luminance (Rec. 709, default), r, g, b or a; the colour\n"
        "                       always comes from the data\n"
        "  --jitter             offset each pixel's samples by a fixed fraction of a step\n"
        "                       (turns wood-grain rings into noise)\n"
        "  --ert A              early ray termination opacity (default 1 - q/2 for the\n"
        "                       finest output quantum q: 8-bit PNG 0.99804, 16-bit PNG\n"
        "                       0.9999924, with --exr 0.99976; 1 = off)\n"
        "  --no-empty-skip      draw bricks that are transparent under the TF\n"
        "  --prefetch on|off    while a frame draws, read the next frame's bricks into the\n"
        "                       RAM cache (next orbit or --path camera; live: the last\n"
        "                       motion extrapolated) (default on)\n"
        "  --readahead on|off   owners have the kernel read the bricks of their shards that\n"
        "                       the frame's tiles will ask for next, exactly those, 1 GiB\n"
        "                       ahead (posix_fadvise WILLNEED; off: the kernel's own\n"
        "                       read-around, which reads up to twice the bytes) (default on)\n"
        "  --device N           OpenCL device index (default: $BRICKWALL_DEVICE, else 0)\n"
        "  --device-bricks M    image, buffer or auto (default auto: buffer on CPUs)\n"
        "  --device-mem SIZE    device brick cache budget (default 512M)\n"
        "  --ram-mem SIZE       RAM brick cache budget per rank (default 1G)\n"
        "  --shard-dir PATTERN  where shard files are: %%h host, %%r rank, %%s shard number\n"
        "                       as 4 digits (default STORE/shard-%%s.bwd)\n"
        "  --png16              16-bit PNG tiles (default 8-bit)\n"
        "  --exr                also half-float RGBA EXR tiles (premultiplied)\n"
        "  --mosaic             also the whole wall as DIR/wall_NNNNN.png (bezels left out)\n"
        "  --mosaic-bezels      draw the bezels in the mosaic (grey)\n"
        "  --background R,G,B   PNG background in [0,1] (default 0,0,0)\n"
        "  --stats FILE.csv     one row per rank and frame\n"
        "  --log-dir DIR        per-rank logs DIR/rank_N.log\n"
        "  --quiet              no per-frame summary\n"
        "  -h, --help           this text\n");
}

static int parse_args(int argc, char **argv, struct args *a)
{
    enum { O_STORE = 256, O_WALL, O_CAMERA, O_TF, O_OUT, O_FRAMES, O_LEVEL, O_SAMPLING,
           O_ERT, O_MAXF, O_DEVICE, O_DBRICKS, O_DMEM, O_RMEM, O_SHARDDIR, O_PNG16, O_EXR,
           O_MOSAIC, O_BEZELS, O_BG, O_STATS, O_LOGDIR, O_RESCALE, O_NOSKIP, O_QUIET,
           O_LOD, O_PROG, O_CLIPBOX, O_CLIPPLANE, O_CONTROL, O_MOTION, O_FBUDGET, O_PATH,
           O_HTTP, O_CLASSIFY, O_JITTER, O_WINDOW, O_DISPLAY,
           O_HTTP_TOKEN, O_PREFETCH, O_READAHEAD, O_OPACITY_FROM, O_OPUNIT };
    static const struct option opts[] = {
        {"store", 1, 0, O_STORE}, {"wall", 1, 0, O_WALL}, {"camera", 1, 0, O_CAMERA},
        {"tf", 1, 0, O_TF}, {"out", 1, 0, O_OUT}, {"frames", 1, 0, O_FRAMES}, {"max-frames", 1, 0, O_MAXF},
        {"level", 1, 0, O_LEVEL}, {"sampling", 1, 0, O_SAMPLING}, {"ert", 1, 0, O_ERT},
        {"device", 1, 0, O_DEVICE}, {"device-bricks", 1, 0, O_DBRICKS},
        {"device-mem", 1, 0, O_DMEM}, {"ram-mem", 1, 0, O_RMEM},
        {"shard-dir", 1, 0, O_SHARDDIR}, {"png16", 0, 0, O_PNG16}, {"exr", 0, 0, O_EXR},
        {"mosaic", 0, 0, O_MOSAIC}, {"mosaic-bezels", 0, 0, O_BEZELS},
        {"background", 1, 0, O_BG}, {"stats", 1, 0, O_STATS}, {"log-dir", 1, 0, O_LOGDIR},
        {"tf-rescale", 0, 0, O_RESCALE}, {"no-empty-skip", 0, 0, O_NOSKIP},
        {"quiet", 0, 0, O_QUIET}, {"lod-error", 1, 0, O_LOD}, {"progressive", 0, 0, O_PROG},
        {"clip-box", 1, 0, O_CLIPBOX}, {"clip-plane", 1, 0, O_CLIPPLANE},
        {"control", 1, 0, O_CONTROL}, {"motion-scale", 1, 0, O_MOTION},
        {"frame-budget", 1, 0, O_FBUDGET}, {"path", 1, 0, O_PATH}, {"http", 1, 0, O_HTTP},
        {"classify", 1, 0, O_CLASSIFY}, {"jitter", 0, 0, O_JITTER},
        {"window", 1, 0, O_WINDOW},
        {"display", 0, 0, O_DISPLAY}, {"http-token", 1, 0, O_HTTP_TOKEN},
        {"prefetch", 1, 0, O_PREFETCH}, {"readahead", 1, 0, O_READAHEAD},
        {"opacity-from", 1, 0, O_OPACITY_FROM},
        {"opacity-unit", 1, 0, O_OPUNIT},
        {"help", 0, 0, 'h'}, {0, 0, 0, 0}};
    memset(a, 0, sizeof *a);
    a->wall = "desktop";
    a->camera = "orbit:azimuth=30,elevation=20,distance=1.5";
    a->tf = "grey";
    a->frames = 1;
    a->level = -1;
    a->sampling = 1;
    a->lod_error = 1;
    a->motion_scale = 2;
    a->ert = -1;   /* chosen from the outputs below */
    a->device = -1;
    a->device_mem = (size_t)512 << 20;
    a->ram_mem = (size_t)1 << 30;
    a->bricks = BWCL_AUTO;
    a->empty_skip = 1;
    a->prefetch = 1;
    a->readahead = 1;   /* half the disk bytes, 1.5x faster: perf/RESULTS.md, out of core */
    int c;
    double v;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "h", opts, NULL)) != -1) {
        switch (c) {
        case O_STORE: a->store = optarg; break;
        case O_WALL: a->wall = optarg; break;
        case O_CAMERA: a->camera = optarg; break;
        case O_TF: a->tf = optarg; break;
        case O_OUT: a->out = optarg; break;
        case O_FRAMES:
            if (args_double(optarg, 1, 1e6, &v) < 0 || v != floor(v))
                return bw_error(BW_EARG, "--frames: bad value '%s' (1..1000000)", optarg);
            a->frames = (int)v;
            break;
        case O_MAXF:
            if (args_double(optarg, 1, 1e6, &v) < 0 || v != floor(v))
                return bw_error(BW_EARG, "--max-frames: bad value '%s' (1..1000000)", optarg);
            a->max_frames = (int)v;
            break;
        case O_LEVEL:
            if (args_double(optarg, 0, 64, &v) < 0 || v != floor(v))
                return bw_error(BW_EARG, "--level: bad value '%s'", optarg);
            a->level = (int)v;
            break;
        case O_SAMPLING:
            if (args_double(optarg, 1e-3, 1e3, &a->sampling) < 0)
                return bw_error(BW_EARG, "--sampling: bad value '%s' (0.001..1000)", optarg);
            break;
        case O_OPUNIT:
            if (args_double(optarg, 1e-12, 1e12, &a->opacity_unit) < 0)
                return bw_error(BW_EARG, "--opacity-unit: bad value '%s' (a world length, 1e-12..1e12)", optarg);
            break;
        case O_ERT:
            if (args_double(optarg, 0.01, 1, &a->ert) < 0)
                return bw_error(BW_EARG, "--ert: bad value '%s' (0.01..1)", optarg);
            break;
        case O_DEVICE:
            if (args_double(optarg, 0, 1000, &v) < 0 || v != floor(v))
                return bw_error(BW_EARG, "--device: bad value '%s'", optarg);
            a->device = (int)v;
            break;
        case O_DBRICKS:
            if (!strcmp(optarg, "image")) a->bricks = BWCL_IMAGE;
            else if (!strcmp(optarg, "buffer")) a->bricks = BWCL_BUFFER;
            else if (!strcmp(optarg, "auto")) a->bricks = BWCL_AUTO;
            else return bw_error(BW_EARG, "--device-bricks: bad value '%s' (image, buffer, auto)", optarg);
            break;
        case O_DMEM:
            if (args_size(optarg, &a->device_mem) < 0 || !a->device_mem)
                return bw_error(BW_EARG, "--device-mem: bad value '%s' (e.g. 512M)", optarg);
            break;
        case O_RMEM:
            if (args_size(optarg, &a->ram_mem) < 0 || !a->ram_mem)
                return bw_error(BW_EARG, "--ram-mem: bad value '%s' (e.g. 1G)", optarg);
            break;
        case O_SHARDDIR: a->shard_dir = optarg; break;
        case O_PNG16: a->png16 = 1; break;
        case O_EXR: a->exr = 1; break;
        case O_MOSAIC: a->mosaic = 1; break;
        case O_BEZELS: a->mosaic = a->bezels = 1; break;
        case O_BG: {
            char *end, *p = optarg;
            for (int i = 0; i < 3; i++) {
                double x = strtod(p, &end);
                if (end == p || !(x >= 0 && x <= 1) || (i < 2 ? *end != ',' : *end != '\0'))
                    return bw_error(BW_EARG, "--background: bad value '%s' (R,G,B in [0,1])", optarg);
                a->bg[i] = (float)x;
                p = end + 1;
            }
            break;
        }
        case O_STATS: a->stats = optarg; break;
        case O_LOGDIR: a->log_dir = optarg; break;
        case O_RESCALE: a->tf_rescale = 1; break;
        case O_WINDOW:
            if (tf_window_parse(optarg, a->window) < 0)
                return -BW_EARG;
            a->have_window = 1;
            break;
        case O_NOSKIP: a->empty_skip = 0; break;
        case O_QUIET: a->quiet = 1; break;
        case O_LOD:
            if (args_double(optarg, 0, 1e3, &a->lod_error) < 0)
                return bw_error(BW_EARG, "--lod-error: bad value '%s' (0..1000 pixels)", optarg);
            break;
        case O_PROG: a->progressive = 1; break;
        case O_CONTROL:
            if (strcmp(optarg, "stdin") && strncmp(optarg, "tcp:", 4))
                return bw_error(BW_EARG, "--control: bad value '%s' (stdin or tcp:[ADDR:]PORT)",
                                optarg);
            a->control = optarg;
            break;
        case O_HTTP: a->http = optarg; break;
        case O_HTTP_TOKEN: a->http_token = optarg; break;
        case O_MOTION:
            if (strcmp(optarg, "1") && strcmp(optarg, "2") && strcmp(optarg, "4"))
                return bw_error(BW_EARG, "--motion-scale: bad value '%s' (1, 2 or 4)", optarg);
            a->motion_scale = atoi(optarg);
            break;
        case O_FBUDGET:
            if (args_double(optarg, 1, 1e7, &a->frame_budget_ms) < 0)
                return bw_error(BW_EARG, "--frame-budget: bad value '%s' (1..1e7 ms)", optarg);
            break;
        case O_PATH: a->path = optarg; break;
        case O_CLASSIFY:
            if (!strcmp(optarg, "post")) {
                a->classify = BW_CLASSIFY_POST;
            } else if (!strncmp(optarg, "pre", 3) && (!optarg[3] || optarg[3] == ':')) {
                a->classify = BW_CLASSIFY_PRE;
                if (optarg[3] && (args_double(optarg + 4, 2, 4096, &v) < 0 || v != floor(v)))
                    return bw_error(BW_EARG, "--classify: bad table size in '%s' (pre:N, N in "
                                    "2..4096)", optarg);
                a->preint_n = optarg[3] ? (int)v : 0;
            } else {
                return bw_error(BW_EARG, "--classify: bad value '%s' (post, pre or pre:N)", optarg);
            }
            break;
        case O_JITTER: a->jitter = 1; break;
        case O_DISPLAY: a->display = 1; break;
        case O_PREFETCH:
            if (strcmp(optarg, "on") && strcmp(optarg, "off"))
                return bw_error(BW_EARG, "--prefetch: bad value '%s' (on or off)", optarg);
            a->prefetch = !strcmp(optarg, "on");
            break;
        case O_READAHEAD:
            if (strcmp(optarg, "on") && strcmp(optarg, "off"))
                return bw_error(BW_EARG, "--readahead: bad value '%s' (on or off)", optarg);
            a->readahead = !strcmp(optarg, "on");
            break;
        case O_OPACITY_FROM:
            if (store_scalar_parse(optarg, &a->opacity_from) < 0)
                return bw_error(BW_EARG, "--opacity-from: bad value '%s' (luminance, r, g, b "
                                "or a)", optarg);
            break;
        case O_CLIPBOX: {
            double b[6];
            if (args_doubles(optarg, 6, b) < 0 || !(b[0] < b[3] && b[1] < b[4] && b[2] < b[5]))
                return bw_error(BW_EARG, "--clip-box: bad value '%s' (X0,Y0,Z0,X1,Y1,Z1 with "
                                "X0 < X1, Y0 < Y1, Z0 < Z1)", optarg);
            a->clip.box = 1;
            for (int k = 0; k < 3; k++) {
                a->clip.lo[k] = b[k];
                a->clip.hi[k] = b[k + 3];
            }
            break;
        }
        case O_CLIPPLANE: {
            double q[4];
            if (a->clip.nplanes == BW_MAX_CLIP)
                return bw_error(BW_EARG, "--clip-plane: at most %d planes", BW_MAX_CLIP);
            if (args_doubles(optarg, 4, q) < 0 || (q[0] == 0 && q[1] == 0 && q[2] == 0))
                return bw_error(BW_EARG, "--clip-plane: bad value '%s' (NX,NY,NZ,D with a "
                                "non-zero normal)", optarg);
            memcpy(a->clip.planes[a->clip.nplanes++], q, sizeof q);
            break;
        }
        case 'h': return 1;
        default:
            return bw_error(BW_EARG, "unknown or incomplete option '%s' (see --help)", argv[optind - 1]);
        }
    }
    if (optind < argc)
        return bw_error(BW_EARG, "unexpected argument '%s' (see --help)", argv[optind]);
    if (a->http_token && !a->http)
        return bw_error(BW_EARG, "--http-token: needs --http");
    if (a->ert < 0)
        a->ert = render_default_ert(a->png16, a->exr);
    a->live = a->control || a->http || a->display;
    if (!a->store)
        return bw_error(BW_EARG, "--store is required (see --help)");
    if (!a->out)
        return bw_error(BW_EARG, "--out is required (see --help)");
    return 0;
}

/* Expands %h (host), %r (rank), %s (shard, 4 digits) of a --shard-dir pattern. */
static void shard_path(char *buf, size_t n, const char *pat, const char *store, int rank, int shard)
{
    char host[256] = "localhost";
    gethostname(host, sizeof host - 1);
    if (!pat) {
        snprintf(buf, n, "%s/shard-%04d.bwd", store, shard);
        return;
    }
    size_t o = 0;
    for (const char *p = pat; *p && o + 1 < n; p++) {
        if (*p == '%' && p[1]) {
            char tmp[300];
            p++;
            if (*p == 'h') snprintf(tmp, sizeof tmp, "%s", host);
            else if (*p == 'r') snprintf(tmp, sizeof tmp, "%d", rank);
            else if (*p == 's') snprintf(tmp, sizeof tmp, "%04d", shard);
            else snprintf(tmp, sizeof tmp, "%%%c", *p);
            size_t l = strlen(tmp);
            if (o + l >= n)
                break;
            memcpy(buf + o, tmp, l);
            o += l;
        } else {
            buf[o++] = *p;
        }
    }
    buf[o] = '\0';
    /* a pattern without %s names a directory holding the standard names */
    if (!strstr(pat, "%s"))
        snprintf(buf + o, n - o, "/shard-%04d.bwd", shard);
}

static double peak_rss_mib(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)ru.ru_maxrss / 1024.0;
}

/* Anonymous resident memory now (MiB): what the budgets bound.  Peak RSS
 * also counts the pages of memory-mapped shards, which belong to the page
 * cache and which the kernel reclaims at will. */
static double anon_rss_mib(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    double kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (sscanf(line, "RssAnon: %lf kB", &kb) == 1)
            break;
    if (f)
        fclose(f);
    return kb / 1024.0;
}

struct job {
    struct args a;
    int rank, size;
    struct store *s;
    struct scene sc;
    struct fetcher *fetch;
    struct dist_mem *mem;
    struct renderer *r;
    /* Tile memory: every tile is rendered into the one float image `work`.
     * A batch frame drawn in one pass (no --progressive, --frame-budget or
     * live session: "direct") writes it at once, keeping only an 8-bit
     * copy per own tile when there is a mosaic (rgba8).  Otherwise the
     * pass must be complete on every rank before it is published, so each
     * own tile waits in the compact form its files take: held[t], packed
     * as the PNG stores it (8 or 16 bits), half[t] with --exr, and an
     * 8-bit copy in rgba8[t] only where held is 16-bit and the mosaic or
     * a live session needs one.  The buffers are made once and reused by
     * every pass and frame.  Per rank, over T own tile pixels and P pixels
     * of one tile: 16 P (work) + T x (4, or 8 with --png16; + 8 with
     * --exr; + 4 with --png16 and a mosaic or live session; + 4 in a live
     * session: shown) + 16 P / motion_scale^2 (coarse, live) bytes, plus
     * one band of the mosaic on rank 0 and the device's tile buffers. */
    struct image *work;
    uint8_t **held;          /* per own tile, not direct: the pass's PNG bytes */
    uint16_t **half;         /* per own tile, not direct, with --exr */
    uint8_t **rgba8;         /* per own tile, 8-bit RGBA (see above) */
    struct image *coarse;    /* the pass drawn at 1/motion_scale density */
    uint8_t **shown;         /* per own tile: 8-bit RGBA of the last whole pass */
    int have_shown;          /* shown holds a pass (one was published) */
    int mosaic_w, mosaic_h;  /* the --mosaic picture (streamed: write_mosaic) */
    FILE *stats;             /* rank 0: the --stats file, a row per rank and pass */
    char *rows;              /* this rank's rows not yet gathered */
    size_t rows_len, rows_cap;
    struct stats_row last;   /* this rank's last row (for {"stats":true}) */
    double anon_peak;        /* highest RssAnon sampled in the pass */
    /* level of detail (--level not given) */
    int lod;
    struct lod_history hist;
    struct lod_cut cut;
    /* prefetch by coherence: the next frame's cut (built from a copy of
     * hist, so the current history is untouched) and bricks */
    struct lod_history hist_next;
    struct lod_cut cut_next;
    struct cull_list tile_next, pred;
    struct camera prev_cam;  /* live: the camera of the frame before */
    int64_t *ra_ids, ra_cap; /* owner readahead plan (plan_readahead) */
    struct hint *hint, *hrecv;   /* this rank's hints, and those sent to it */
    int64_t nhint, hint_cap, hrecv_cap;
    int *hcount;             /* hints for each rank (assign_tiles) */
    uint64_t ra_seen;        /* readahead_bytes at the last stats row */
    struct view pred_view;   /* the view predict() predicted, when have_pred */
    int have_pred;
    FILE *pf_log;            /* BRICKWALL_PREFETCH_LOG (setup_render) */
    int pf_epoch;            /* passes a command stopped so far */
    float *ra_pos;
    int have_prev_cam;
    struct lod_tiles lt;
    double (*tile_rect)[4];
    int *tile_owner;         /* per tile index: the rank drawing it */
    char *hosts;             /* --display: every rank's host (dist_hostnames) */
    struct display *disp;    /* --display: this rank's windows */
    int *disp_tiles, ndisp;  /* the tiles of those windows, in order */
    struct cam_path *path;
    /* live session */
    struct steer st;
    struct control_chan *chan;
    struct path_recorder *rec;
    double t_start;
    uint32_t notified;       /* rank 0: the last notice sent; others: received */
    uint32_t applied;        /* commands applied (same on every rank) */
    int eof;                 /* rank 0: the control input ended */
    int fatal;               /* a notice failed in the stop hook (MPI error) */
    char **queue;            /* rank 0: lines read, not yet handed out */
    size_t *queue_len;
    struct http_req **queue_req;  /* the HTTP request of each line; NULL: console */
    int nqueue, cap_queue;
    /* --http: the control room (rank 0) and the preview (every rank) */
    struct http_server *http;
    struct preview pv;
    uint8_t *pv_img;         /* rank 0: the preview picture */
    uint8_t *pv_block;       /* one tile's block */
};

/* Who draws which tile: t mod N, or with --display the ranks on the host
 * driving it (wall_assign_tiles, from the host names main gathered). */
static int assign_tiles(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    int ntiles = w->cols * w->rows;
    if (!(j->tile_owner = malloc(sizeof *j->tile_owner * (size_t)ntiles)) ||
        !(j->hcount = calloc((size_t)j->size, sizeof *j->hcount)))
        return bw_error(BW_ENOMEM, "no memory for %d tiles", ntiles);
    if (!j->a.display) {
        for (int t = 0; t < ntiles; t++)
            j->tile_owner[t] = dist_tile_owner(t, j->size);
        return 0;
    }
    const char **hosts = malloc(sizeof *hosts * (size_t)j->size);
    if (!hosts)
        return bw_error(BW_ENOMEM, "no memory for %d host names", j->size);
    for (int r = 0; r < j->size; r++)
        hosts[r] = j->hosts + (size_t)r * DIST_HOST_MAX;
    int rc = wall_assign_tiles(w, j->size, hosts, j->tile_owner);
    free(hosts);
    return rc;
}

static int open_job(struct job *j)
{
    const struct args *a = &j->a;
    int rc;
    if (!(j->s = store_open(a->store)))
        return -1;
    if ((rc = store_set_scalar(j->s, a->opacity_from)) < 0)
        return rc;
    /* owner readahead says what will be read: no kernel read-around */
    store_set_hinted(j->s, a->readahead);
    const struct store_meta *m = store_meta(j->s);
    for (int k = 0; k < m->nshards; k++) {
        char p[4096];
        shard_path(p, sizeof p, a->shard_dir, a->store, j->rank, k);
        if ((rc = store_set_shard_path(j->s, k, p)) < 0)
            return rc;
        if (dist_shard_owner(k, j->size) == j->rank && (rc = store_open_shard(j->s, k)) < 0)
            return rc;
    }
    if ((rc = scene_load(&j->sc, a->wall, a->camera, a->tf, a->frames)) < 0 ||
        (rc = assign_tiles(j)) < 0)
        return rc;
    if (a->path && (rc = path_load(a->path, &j->path)) < 0)
        return rc;
    double lo, hi;
    store_value_range(j->s, &lo, &hi);
    scene_fit_tf(&j->sc, lo, hi, a->tf_rescale, m->input_type,
                 a->have_window ? a->window : NULL);
    if ((rc = scene_mkdir_p(a->out)) < 0)
        return rc;
    if (a->stats && j->rank == 0) {
        if (!(j->stats = fopen(a->stats, "w")))
            return bw_error(BW_EIO, "--stats: %s: cannot create: %s", a->stats, strerror(errno));
        if ((rc = stats_header(j->stats)) < 0 || fflush(j->stats) != 0)
            return bw_error(BW_EIO, "--stats: %s: write failed: %s", a->stats,
                            strerror(errno ? errno : EIO));
    }
    return 0;
}

static void log_prefetch(void *ctx, int64_t id)
{
    struct job *j = ctx;
    fprintf(j->pf_log, "P %d %lld\n", j->pf_epoch, (long long)id);
}

static int setup_render(struct job *j)
{
    const struct args *a = &j->a;
    struct fetch_remote remote;
    int have_remote = 0;
    if (j->size > 1) {
        if (!(j->mem = dist_mem_create(j->s)))
            return -1;
        dist_mem_remote(j->mem, &remote);
        have_remote = 1;
    }
    if (!(j->fetch = fetcher_create(j->s, a->ram_mem, have_remote ? &remote : NULL)))
        return -1;
    /* prefetch: one predicted brick between brick launches */
    fetcher_set_prefetch_per_poll(j->fetch, a->prefetch ? 1 : 0);
    /* BRICKWALL_PREFETCH_LOG=PATH, a trace for tests/prefetch_cancel.sh:
     * each rank writes PATH.RANK, a line per prediction ("R EPOCH N IDS"),
     * per brick prefetched ("P EPOCH ID") and per pass a command stopped
     * ("C EPOCH LEFT": the epoch that starts, the prediction's bricks not
     * yet read when it was dropped) */
    const char *pl = getenv("BRICKWALL_PREFETCH_LOG");
    if (pl && *pl) {
        char p[4096];
        snprintf(p, sizeof p, "%s.%d", pl, j->rank);
        if (!(j->pf_log = fopen(p, "w")))
            return bw_error(BW_EIO, "BRICKWALL_PREFETCH_LOG: %s: cannot create: %s", p,
                            strerror(errno));
        setvbuf(j->pf_log, NULL, _IOLBF, 0);   /* the test reads it as it grows */
        fetcher_set_prefetch_hook(j->fetch, log_prefetch, j);
    }
    fetcher_set_readahead(j->fetch, a->readahead);
    struct brick_source src;
    fetcher_source(j->fetch, &src);
    struct render_opts ro = {a->level, a->sampling, a->ert, a->device_mem, a->bricks,
                             a->device, a->empty_skip, a->classify, a->jitter, a->preint_n,
                             a->opacity_unit};
    if (!(j->r = renderer_create(j->s, &ro, &src)))
        return -1;
    renderer_set_clip(j->r, &a->clip);
    j->lod = a->level < 0;
    if (j->lod) {
        const struct wall *w = &j->sc.wall;
        int ntiles = w->cols * w->rows;
        if (lod_history_init(&j->hist, store_layout(j->s)) < 0)
            return -1;
        j->tile_rect = malloc(sizeof *j->tile_rect * (size_t)ntiles);
        if (!j->tile_rect)
            return bw_error(BW_ENOMEM, "no memory");
        for (int t = 0; t < ntiles; t++) {
            int64_t x0, y0;
            wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
            j->tile_rect[t][0] = (double)x0;
            j->tile_rect[t][1] = (double)y0;
            j->tile_rect[t][2] = w->tile_w;
            j->tile_rect[t][3] = w->tile_h;
        }
        j->lt = (struct lod_tiles){ntiles, j->size, (const double (*)[4])j->tile_rect,
                                   j->tile_owner};
    }
    return renderer_set_tf(j->r, &j->sc.tf);
}

/* The cut of view v (lod.h), the same on every rank, from history hist
 * (updated) into cut. */
static int build_cut_into(struct job *j, const struct view *v, double lod_error,
                          struct lod_history *hist, struct lod_cut *cut)
{
    const struct args *a = &j->a;
    struct lod_params lp = {0};
    lp.error_px = lod_error;
    lp.hysteresis = 0.1;
    lp.max_level = -1;
    lp.budget_bytes = a->ram_mem < a->device_mem ? a->ram_mem : a->device_mem;
    lp.tiles = &j->lt;
    lp.ctf = renderer_cull_tf(j->r);
    const struct render_clip *c = renderer_clip(j->r);
    lp.clip_box = c->box;
    memcpy(lp.clip_lo, c->lo, sizeof lp.clip_lo);
    memcpy(lp.clip_hi, c->hi, sizeof lp.clip_hi);
    lp.nplanes = c->nplanes;
    memcpy(lp.planes, c->planes, sizeof lp.planes);
    return lod_cut_build(j->s, v, &lp, hist, cut);
}

/* The cut of view v (lod.h), the same on every rank. */
static int build_cut(struct job *j, const struct view *v, double lod_error)
{
    return build_cut_into(j, v, lod_error, &j->hist, &j->cut);
}

/* A readahead hint for an owner: a brick this rank will fetch and where in
 * this rank's walk it comes (1 + that for the predicted view), for the
 * rank owning its shard. */
struct hint {
    int64_t id;
    float pos;
    int32_t dest;
};

static int hint_cmp(const void *a, const void *b)
{
    const struct hint *x = a, *y = b;
    return (x->dest > y->dest) - (x->dest < y->dest);
}

/* Appends id at walk index k to the hints unless no owner need read it
 * (replicated, or cached here: in the device or the RAM cache now). */
static int add_hint(struct job *j, int64_t id, double k)
{
    const struct store_brick *b = store_brick(j->s, id);
    if (!b || b->shard < 0 || renderer_has(j->r, id) || fetcher_has(j->fetch, id))
        return 0;
    if (j->nhint == j->hint_cap) {
        int64_t cap = j->hint_cap ? 2 * j->hint_cap : 1024;
        struct hint *h = realloc(j->hint, sizeof *h * (size_t)cap);
        if (!h)
            return bw_error(BW_ENOMEM, "no memory to plan readahead");
        j->hint = h;
        j->hint_cap = cap;
    }
    int32_t dest = (int32_t)dist_shard_owner(b->shard, j->size);
    j->hint[j->nhint++] = (struct hint){id, (float)k, dest};
    return 0;
}

/* This rank's hints for view v (cut c's pass, or the fixed level with c
 * NULL) and for the view predict() predicted; *own = the bricks its tiles
 * draw in v. */
static int list_hints(struct job *j, const struct view *v, const struct lod_cut *c, int pass,
                      int64_t *own)
{
    const struct wall *w = &j->sc.wall;
    int64_t k = 0;
    int rc;
    j->nhint = 0;
    for (int t = 0; t < w->cols * w->rows; t++) {
        if (j->tile_owner[t] != j->rank)
            continue;
        int64_t x0, y0;
        wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
        if ((rc = renderer_tile_bricks(j->r, v, c, pass, x0, y0, w->tile_w, w->tile_h,
                                       &j->tile_next)) < 0)
            return rc;
        for (int64_t i = 0; i < j->tile_next.n; i++, k++)
            if ((rc = add_hint(j, j->tile_next.ids[i], (double)k)) < 0)
                return rc;
    }
    *own = k;
    for (int64_t i = 0; i < j->nhint; i++)   /* the position in the walk */
        j->hint[i].pos = (float)((double)j->hint[i].pos / (double)(k > 0 ? k : 1));
    int64_t cur = j->nhint, m = j->have_pred ? j->pred.n : 0;
    for (int64_t i = 0; i < m; i++)
        if ((rc = add_hint(j, j->pred.ids[i], (double)i)) < 0)
            return rc;
    for (int64_t i = cur; i < j->nhint; i++)
        j->hint[i].pos = 1.0f + (float)((double)j->hint[i].pos / (double)m);
    return 0;
}

/* Owner readahead (fetch.h).  Each rank lists the bricks its tiles draw in
 * view v that it holds in neither cache, then those of the view predict()
 * predicted (which it prefetches while v draws: with the kernel's
 * read-around off, a Get of a page nobody hinted reads 4 KiB at a time),
 * and sends each owner its part (dist_exchange); each owner plans what it
 * receives.  An owner hinting every brick any tile draws read 12-15% of a
 * level-6 frame's disk bytes for bricks already cached (perf/RESULTS.md).
 * A brick cached now but evicted before it is drawn goes unhinted. */
static int plan_readahead(struct job *j, const struct view *v, const struct lod_cut *c, int pass)
{
    int64_t own = 0, n = 0;
    if (!j->a.readahead)
        return 0;
    /* a rank that cannot list its hints still takes part, with none */
    int err = list_hints(j, v, c, pass, &own);
    if (err < 0)
        j->nhint = 0;
    if (j->nhint > 1)
        qsort(j->hint, (size_t)j->nhint, sizeof *j->hint, hint_cmp);
    memset(j->hcount, 0, sizeof *j->hcount * (size_t)j->size);
    for (int64_t i = 0; i < j->nhint; i++)
        j->hcount[j->hint[i].dest]++;
    void *recv = j->hrecv;
    int rc = dist_exchange(j->hint, j->hcount, sizeof *j->hint, &recv, &j->hrecv_cap, &n);
    j->hrecv = recv;
    if (err < 0 || rc < 0)
        return err < 0 ? err : rc;
    if (n > j->ra_cap) {
        int64_t *ids = realloc(j->ra_ids, sizeof *ids * (size_t)n);
        if (ids)
            j->ra_ids = ids;
        float *pos = ids ? realloc(j->ra_pos, sizeof *pos * (size_t)n) : NULL;
        if (!pos)
            return bw_error(BW_ENOMEM, "no memory to plan readahead");
        j->ra_pos = pos;
        j->ra_cap = n;
    }
    for (int64_t i = 0; i < n; i++) {
        j->ra_ids[i] = j->hrecv[i].id;
        j->ra_pos[i] = j->hrecv[i].pos;
    }
    return fetcher_readahead(j->fetch, j->ra_ids, j->ra_pos, n, own);
}

/* Appends b's bricks to a.  0 or -BW_ENOMEM. */
static int pred_append(struct cull_list *a, const struct cull_list *b)
{
    if (a->n + b->n > a->cap) {
        int64_t cap = 2 * (a->n + b->n);
        int64_t *p = realloc(a->ids, sizeof *p * (size_t)cap);
        if (!p)
            return bw_error(BW_ENOMEM, "no memory to predict %lld bricks", (long long)cap);
        a->ids = p;
        a->cap = cap;
    }
    memcpy(a->ids + a->n, b->ids, sizeof *b->ids * (size_t)b->n);
    a->n += b->n;
    return 0;
}

/* Prefetch by coherence: hands the fetcher the bricks this rank's tiles
 * will draw in view `next` (its last pass with levels of detail: that cut
 * is built exactly as the next frame will build it, hysteresis included,
 * from a copy of the history, which stays as it was).  Called after the
 * current frame's cut is built and before its first tile. */
static int predict(struct job *j, const struct view *next, double lod_error)
{
    const struct wall *w = &j->sc.wall;
    const struct lod_cut *c = NULL;
    int rc, pass = 0;
    if (!j->a.prefetch)
        return 0;
    if (j->lod) {
        struct lod_history *h = &j->hist_next;
        if (!h->refined_at && lod_history_init(h, store_layout(j->s)) < 0)
            return -1;
        memcpy(h->refined_at, j->hist.refined_at, sizeof *h->refined_at * (size_t)h->nbricks);
        h->cuts = j->hist.cuts;
        if ((rc = build_cut_into(j, next, lod_error, h, &j->cut_next)) < 0)
            return rc;
        c = &j->cut_next;
        pass = c->deepest;
    }
    j->pred.n = 0;
    for (int t = 0; t < w->cols * w->rows; t++) {
        if (j->tile_owner[t] != j->rank)
            continue;
        int64_t x0, y0;
        wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
        if ((rc = renderer_tile_bricks(j->r, next, c, pass, x0, y0, w->tile_w, w->tile_h,
                                       &j->tile_next)) < 0)
            return rc;
        if ((rc = pred_append(&j->pred, &j->tile_next)) < 0)
            return rc;
    }
    j->pred_view = *next;
    j->have_pred = 1;
    if (j->pf_log) {
        fprintf(j->pf_log, "R %d %lld", j->pf_epoch, (long long)j->pred.n);
        for (int64_t i = 0; i < j->pred.n; i++)
            fprintf(j->pf_log, " %lld", (long long)j->pred.ids[i]);
        fputc('\n', j->pf_log);
    }
    return fetcher_predict(j->fetch, j->pred.ids, j->pred.n);
}

/* Bricks the cut draws in pass p (all tiles): the frame budget's measure
 * of a pass's cost. */
static int64_t pass_bricks(const struct lod_cut *c, int p)
{
    int64_t n = 0;
    for (int64_t i = 0; i < c->n; i++)
        n += lod_in_pass(c, i, p);
    return n;
}

static int append_row(struct job *j, const char *row)
{
    size_t n = strlen(row);
    if (j->rows_len + n + 1 > j->rows_cap) {   /* grown, never shrunk */
        size_t cap = 2 * (j->rows_len + n + 1);
        char *p = realloc(j->rows, cap);
        if (!p)
            return bw_error(BW_ENOMEM, "no memory for stats");
        j->rows = p;
        j->rows_cap = cap;
    }
    memcpy(j->rows + j->rows_len, row, n + 1);
    j->rows_len += n;
    return 0;
}

/* Gathers the rows of every rank written since the last flush and appends
 * them to the --stats file (rank 0), flushed: a killed run keeps them. */
static int flush_stats(struct job *j)
{
    if (!j->a.stats)
        return 0;
    char *all = NULL;
    int rc = j->size > 1 ? dist_gather_text(j->rows ? j->rows : "", &all) : 0;
    if (rc == 0 && j->rank == 0) {
        const char *txt = j->size > 1 ? all : (j->rows ? j->rows : "");
        /* whole rows or none: a failed write (disk full) is cut back to
         * the rows of the frames before */
        int fd = fileno(j->stats);
        off_t end = fflush(j->stats) == 0 ? lseek(fd, 0, SEEK_END) : (off_t)-1;
        size_t n = strlen(txt), done = 0;
        int e = end < 0 ? errno : 0;
        while (end >= 0 && done < n) {
            ssize_t w = write(fd, txt + done, n - done);
            if (w < 0 && errno == EINTR)
                continue;
            if (w <= 0) {
                e = w < 0 ? errno : ENOSPC;   /* 0 bytes written: no room */
                break;
            }
            done += (size_t)w;
        }
        if (end < 0 || done < n) {
            if (end >= 0 && ftruncate(fd, end) != 0)
                bw_log("--stats: %s: cannot cut back a partial row: %s", j->a.stats,
                       strerror(errno));
            rc = bw_error(BW_EIO, "--stats: %s: write failed: %s", j->a.stats,
                          strerror(e ? e : EIO));
        }
    }
    free(all);
    j->rows_len = 0;
    if (j->rows)
        j->rows[0] = '\0';
    return rc;
}

/* Writes tile image im as the files of pass `pass` of frame `frame`: the
 * pass file with --progressive, the frame's own names when final. */
static int write_tile(struct job *j, const struct image *im, int col, int row, int frame,
                      int pass, int final)
{
    const struct args *a = &j->a;
    char path[4096];
    int rc;
    if (a->progressive && pass >= 0) {
        snprintf(path, sizeof path, "%s/tile_c%d_r%d_%05d_p%d.png", a->out, col, row, frame,
                 pass);
        if ((rc = image_write_png(im, path, a->png16 ? 16 : 8, a->bg)) < 0)
            return rc;
    }
    if (final) {
        scene_tile_path(path, sizeof path, a->out, col, row, frame, "png");
        if ((rc = image_write_png(im, path, a->png16 ? 16 : 8, a->bg)) < 0)
            return rc;
        if (a->exr) {
            scene_tile_path(path, sizeof path, a->out, col, row, frame, "exr");
            if ((rc = image_write_exr(im, path)) < 0)
                return rc;
        }
    }
    return 0;
}

/* Writes own tile t as held (render_pass with defer) as the files of pass
 * `pass` of frame `frame`: the same bytes write_tile() writes from the
 * float image. */
static int write_held(struct job *j, int t, int frame, int pass, int final)
{
    const struct args *a = &j->a;
    const struct wall *w = &j->sc.wall;
    int col = t % w->cols, row = t / w->cols, bits = a->png16 ? 16 : 8;
    char path[4096];
    int rc;
    if (a->progressive && pass >= 0) {
        snprintf(path, sizeof path, "%s/tile_c%d_r%d_%05d_p%d.png", a->out, col, row, frame,
                 pass);
        if ((rc = image_write_png_packed(j->held[t], w->tile_w, w->tile_h, bits, path)) < 0)
            return rc;
    }
    if (final) {
        scene_tile_path(path, sizeof path, a->out, col, row, frame, "png");
        if ((rc = image_write_png_packed(j->held[t], w->tile_w, w->tile_h, bits, path)) < 0)
            return rc;
        if (a->exr) {
            scene_tile_path(path, sizeof path, a->out, col, row, frame, "exr");
            if ((rc = image_write_exr_half(j->half[t], w->tile_w, w->tile_h, path)) < 0)
                return rc;
        }
    }
    return 0;
}

/* Own tile t as 8-bit RGBA (the mosaic's and the live session's copy). */
static const uint8_t *tile_rgba8(const struct job *j, int t)
{
    return j->rgba8 ? j->rgba8[t] : j->held[t];
}

/* Copies the coarse pass (1/step density) into the full tile, each coarse
 * pixel covering step x step pixels. */
static void upsample(const struct image *c, int step, struct image *out)
{
    for (int y = 0; y < out->h; y++)
        for (int x = 0; x < out->w; x++)
            memcpy(out->rgba + 4 * ((size_t)y * (size_t)out->w + (size_t)x),
                   c->rgba + 4 * ((size_t)(y / step) * (size_t)c->w + (size_t)(x / step)),
                   4 * sizeof(float));
}

/*
 * Renders one pass of frame `frame` on this rank's tiles (pass < 0: the
 * fixed --level; step > 1: at 1/step density), tile by tile through
 * j->work, and appends the stats row.  Writes the files at once, or with
 * `defer` keeps each tile compact in j->held (and j->half, j->rgba8) for
 * write_held() once every rank has finished the pass.  Returns 0, RENDER_ABORTED, or a
 * negative error.
 */
static int render_pass(struct job *j, int frame, const struct view *v, int pass, int step,
                       int final, int defer)
{
    const struct args *a = &j->a;
    const struct wall *w = &j->sc.wall;
    double t0 = bw_now(), write_s = 0, last_note = 0;
    struct render_stats st = {0};
    struct fetch_stats f0, f1;
    int rc, aborted = 0;
    fetcher_get_stats(j->fetch, &f0);
    j->anon_peak = 0;
    int ntiles = w->cols * w->rows;
    for (int t = 0; t < ntiles && !aborted; t++) {
        if (j->tile_owner[t] != j->rank)
            continue;
        int col = t % w->cols, row = t / w->cols;
        int64_t x0, y0;
        wall_tile_origin(w, col, row, &x0, &y0);
        struct image *im = j->work;
        if (pass < 0) {
            rc = renderer_tile(j->r, v, x0, y0, im, &st);
        } else if (step > 1) {
            j->coarse->w = (im->w + step - 1) / step;
            j->coarse->h = (im->h + step - 1) / step;
            rc = renderer_tile_pass(j->r, v, &j->cut, pass, x0, y0, im->w, im->h, step,
                                    j->coarse, &st);
            if (rc == 0)
                upsample(j->coarse, step, im);
        } else {
            rc = renderer_tile_pass(j->r, v, &j->cut, pass, x0, y0, im->w, im->h, 1, im, &st);
        }
        if (rc < 0)
            return rc;
        if (rc == RENDER_ABORTED) {
            aborted = 1;
            break;
        }
        double anon = anon_rss_mib();
        j->anon_peak = anon > j->anon_peak ? anon : j->anon_peak;
        double tw = bw_now();
        if (!defer && (rc = write_tile(j, im, col, row, frame, pass, final)) < 0)
            return rc;
        if (defer) {
            /* every pass may turn out final (--frame-budget decides after it) */
            image_pack(im, a->png16 ? 16 : 8, a->bg, j->held[t]);
            if (j->half)
                image_to_half(im, j->half[t]);
            if (j->rgba8)
                image_to_rgba8(im, a->bg, j->rgba8[t]);
        } else if (j->rgba8 && final) {
            image_to_rgba8(im, a->bg, j->rgba8[t]);
        }
        write_s += bw_now() - tw;
        /* a progress line for long frames (rank 0's tiles stand for all) */
        double el = bw_now() - t0;
        if (j->rank == 0 && !a->quiet && el > 5.0 && el - last_note > 5.0) {
            fprintf(stderr, "frame %d: %.0f s, rank 0 finished tile %d of %d\n", frame, el, t + 1,
                    ntiles);
            last_note = el;
        }
    }
    /* what the launches left of the prediction, before the frame ends (a
     * live session prefetches between launches only, where the stop hook
     * sees each command first) */
    if (final && !aborted && a->prefetch && !a->live)
        fetcher_prefetch(j->fetch, INT64_MAX);
    double frame_s = bw_now() - t0;
    fetcher_get_stats(j->fetch, &f1);
    int first = pass <= 0 || !a->progressive;
    struct stats_row r = {0};
    r.frame = frame;
    r.rank = j->rank;
    r.pass = pass < 0 ? a->level : pass;
    r.tiles = st.tiles;
    r.bricks_visible = st.bricks_visible;
    r.bricks_drawn = st.bricks_drawn;
    r.dev_hits = st.dev_hits;
    r.dev_misses = st.dev_misses;
    r.ram_hits = (int64_t)(f1.ram_hits - f0.ram_hits);
    r.ram_misses = (int64_t)(f1.ram_misses - f0.ram_misses);
    r.remote_gets = (int64_t)(f1.remote_gets - f0.remote_gets);
    r.remote_bytes = (int64_t)(f1.remote_bytes - f0.remote_bytes);
    r.remote_s = f1.remote_s - f0.remote_s;
    r.disk_reads = (int64_t)(f1.local_reads - f0.local_reads);
    r.disk_bytes = (int64_t)(f1.local_bytes - f0.local_bytes);
    r.disk_s = f1.local_s - f0.local_s;
    r.device_hit_bytes = st.dev_hit_bytes;
    r.ram_hit_bytes = (int64_t)(f1.ram_hit_bytes - f0.ram_hit_bytes);
    r.prefetch_bytes = (int64_t)(f1.prefetch_bytes - f0.prefetch_bytes);
    r.prefetch_used_bytes = (int64_t)(f1.prefetch_used_bytes - f0.prefetch_used_bytes);
    /* the hint thread runs on its own: what it hinted since the last row */
    r.readahead_bytes = (int64_t)(f1.readahead_bytes - j->ra_seen);
    j->ra_seen = f1.readahead_bytes;
    r.corrupt_bricks = (int64_t)(f1.corrupt_bricks - f0.corrupt_bricks);
    r.cull_s = st.cull_s;
    r.fetch_s = st.fetch_s;
    r.upload_s = st.upload_s;
    r.kernel_s = st.kernel_s;
    r.readback_s = st.readback_s;
    r.write_s = write_s;
    r.frame_s = frame_s;
    r.peak_rss_mib = peak_rss_mib();
    r.anon_rss_mib = anon_rss_mib();
    r.lod_coarsened = j->lod ? j->cut.coarsened : 0;
    r.level_changes = j->lod && first ? j->cut.changes : 0;
    r.levels = pass < 0 ? a->level : pass;
    r.bricks_fetched = r.ram_hits + r.ram_misses;
    r.anon_rss_peak_mib = j->anon_peak > r.anon_rss_mib ? j->anon_peak : r.anon_rss_mib;
    char line[STATS_LINE_MAX];
    if ((rc = stats_format_row(&r, line, sizeof line)) < 0)
        return rc;
    j->last = r;
    if (a->stats && (rc = append_row(j, line)) < 0)
        return rc;
    if (final && !defer) {
        double slowest = frame_s;
        if (j->size > 1 && (rc = dist_max(frame_s, &slowest)) < 0)
            return rc;
        if (j->rank == 0 && !a->quiet)
            printf("frame %d: %.3f s (slowest rank), rank 0: %lld tiles, %lld bricks drawn, "
                   "%lld remote, %lld local reads\n", frame, slowest, (long long)st.tiles,
                   (long long)st.bricks_drawn, (long long)r.remote_gets,
                   (long long)r.disk_reads);
    }
    return aborted ? RENDER_ABORTED : 0;
}

/* The frame budget: 1 when pass p+1, predicted from pass p's time on the
 * slowest rank scaled by the bricks it draws, would end the frame after
 * --frame-budget.  Collective (the same answer on every rank). */
static int over_budget(struct job *j, int p, double pass_s, double frame_s, int *stop)
{
    *stop = 0;
    if (!(j->a.frame_budget_ms > 0) || p >= j->cut.deepest)
        return 0;
    double slow = pass_s, el = frame_s;
    int rc;
    if (j->size > 1 && ((rc = dist_max(pass_s, &slow)) < 0 || (rc = dist_max(frame_s, &el)) < 0))
        return rc;
    int64_t a = pass_bricks(&j->cut, p), b = pass_bricks(&j->cut, p + 1);
    double next = a > 0 ? slow * (double)b / (double)a : slow;
    *stop = (el + next) * 1e3 > j->a.frame_budget_ms;
    return 0;
}

/* The view of batch frame f: the --path camera at its time, or the scene's
 * camera (an orbit turns with the frames). */
static int frame_view(struct job *j, int f, struct view *v)
{
    double vlo[3], vhi[3];
    oct_volume_box(store_layout(j->s), vlo, vhi);
    if (!j->path)
        return scene_view(&j->sc, vlo, vhi, f, v);
    struct camera c;
    int rc = path_camera(j->path, path_frame_time(f, j->a.frames), &c);
    if (rc < 0)
        return rc;
    return camera_view(&c, vlo, vhi, 0, 1, j->sc.wall.view_angle, wall_canvas_w(&j->sc.wall),
                       wall_canvas_h(&j->sc.wall), v);
}

/* One batch frame: the fixed level, or the cut's passes (all of them with
 * --progressive, else the last only, unless --frame-budget stops earlier). */
static int render_frame(struct job *j, int frame)
{
    struct view v;
    int rc;
    if ((rc = frame_view(j, frame, &v)) < 0)
        return rc;
    /* the caches' frame-aware replacement counts frames (cachepol.h) */
    fetcher_frame_begin(j->fetch);
    renderer_frame_begin(j->r);
    int nframes = j->a.max_frames && j->a.max_frames < j->a.frames ? j->a.max_frames
                                                                     : j->a.frames;
    struct view next;
    if (j->lod && (rc = build_cut(j, &v, j->a.lod_error)) < 0)
        return rc;
    j->have_pred = 0;
    if (frame + 1 < nframes && j->a.prefetch &&
        ((rc = frame_view(j, frame + 1, &next)) < 0 || (rc = predict(j, &next, j->a.lod_error)) < 0))
        return rc;
    if ((rc = plan_readahead(j, &v, j->lod ? &j->cut : NULL, j->lod ? j->cut.deepest : 0)) < 0)
        return rc;
    if (!j->lod)
        return render_pass(j, frame, &v, -1, 1, 1, 0);
    int last = j->cut.deepest;
    int all = j->a.progressive || j->a.frame_budget_ms > 0;
    if (!all)   /* the last pass only: each tile written as it is done */
        return render_pass(j, frame, &v, last, 1, 1, 0);
    double t0 = bw_now();
    for (int p = all ? 0 : last; p <= last; p++) {
        double tp = bw_now();
        int stop = 0;
        if ((rc = render_pass(j, frame, &v, p, 1, p == last, 1)) < 0)
            return rc;
        if ((rc = over_budget(j, p, bw_now() - tp, bw_now() - t0, &stop)) < 0)
            return rc;
        /* every rank has drawn pass p before anyone publishes it */
        if (j->size > 1 && (j->a.progressive || stop) && (rc = dist_barrier()) < 0)
            return rc;
        const struct wall *w = &j->sc.wall;
        int final = p == last || stop;
        for (int t = 0; t < w->cols * w->rows; t++)
            if (j->tile_owner[t] == j->rank &&
                (rc = write_held(j, t, frame, p, final)) < 0)
                return rc;
        if (final)
            break;
    }
    return 0;
}

/* The wall mosaic, streamed: rank 0 writes the PNG row by row, taking one
 * row of tiles at a time (its own and the owners', sent as the same 8-bit
 * RGBA the tile PNGs hold), so it holds one band of tiles, not the wall
 * (84 MB instead of 420 MB for LambdaVision). */
struct mosaic_src {
    struct job *j;
    uint8_t *band;      /* one row of tiles: mosaic_w x tile_h RGBA */
    uint8_t *px;        /* one tile */
    int band_row;       /* the tile row in band, -1 none */
    int next;           /* the next tile index to take */
};

/* This rank's tile t as 8-bit RGBA into px. */
static void own_tile(struct job *j, int t, uint8_t *px)
{
    const struct wall *w = &j->sc.wall;
    memcpy(px, tile_rgba8(j, t), (size_t)w->tile_w * (size_t)w->tile_h * 4);
}

/* Takes tiles up to (not including) index end: rank 0 receives or copies
 * them into the band (when band is set). */
static int take_tiles(struct mosaic_src *m, int end, int into_band)
{
    struct job *j = m->j;
    const struct wall *w = &j->sc.wall;
    size_t row = (size_t)w->tile_w * 4, tile_bytes = row * (size_t)w->tile_h;
    for (; m->next < end; m->next++) {
        int t = m->next, owner = j->tile_owner[t], rc = 0;
        if (owner == 0)
            own_tile(j, t, m->px);
        else if ((rc = dist_recv_bytes(owner, t, m->px, tile_bytes)) < 0)
            return rc;
        if (!into_band)
            continue;
        int c = t % w->cols;
        size_t x0 = j->a.bezels ? (size_t)c * (size_t)(w->tile_w + w->mullion_x) : (size_t)c * (size_t)w->tile_w;
        for (int y = 0; y < w->tile_h; y++)
            memcpy(m->band + ((size_t)y * (size_t)j->mosaic_w + x0) * 4, m->px + (size_t)y * row,
                   row);
    }
    return 0;
}

static int mosaic_row(void *ctx, int y, uint8_t *out)
{
    struct mosaic_src *m = ctx;
    struct job *j = m->j;
    const struct wall *w = &j->sc.wall;
    int period = j->a.bezels ? w->tile_h + w->mullion_y : w->tile_h;
    int r = y / period, yy = y % period;
    size_t n = (size_t)j->mosaic_w * 4;
    if (yy >= w->tile_h) {   /* a bezel row: opaque dark grey */
        for (size_t i = 0; i < n; i += 4)
            out[i] = out[i + 1] = out[i + 2] = 64, out[i + 3] = 255;
        return 0;
    }
    if (r != m->band_row) {
        int rc = take_tiles(m, (r + 1) * w->cols, 1);
        if (rc < 0)
            return rc;
        m->band_row = r;
    }
    memcpy(out, m->band + (size_t)yy * n, n);
    return 0;
}

static int write_mosaic(struct job *j, int frame)
{
    const struct wall *w = &j->sc.wall;
    int ntiles = w->cols * w->rows, rc = 0;
    size_t tile_bytes = (size_t)w->tile_w * 4 * (size_t)w->tile_h;
    uint8_t *px = malloc(tile_bytes);
    if (!px)
        return bw_error(BW_ENOMEM, "--mosaic: no memory for a tile");
    if (j->rank != 0) {
        for (int t = 0; t < ntiles && rc == 0; t++)
            if (j->tile_owner[t] == j->rank) {
                own_tile(j, t, px);
                rc = dist_send_bytes(0, t, px, tile_bytes);
            }
        free(px);
        return rc;
    }
    struct mosaic_src m = {j, malloc((size_t)j->mosaic_w * 4 * (size_t)w->tile_h), px, -1, 0};
    if (!m.band) {
        free(px);
        return bw_error(BW_ENOMEM, "--mosaic: no memory for a row of tiles");
    }
    /* mullion columns of the band stay grey */
    for (size_t i = 0; i < (size_t)j->mosaic_w * (size_t)w->tile_h * 4; i += 4)
        m.band[i] = m.band[i + 1] = m.band[i + 2] = 64, m.band[i + 3] = 255;
    char path[4096];
    snprintf(path, sizeof path, "%s/wall_%05d.png", j->a.out, frame);
    rc = image_write_png_stream(path, j->mosaic_w, j->mosaic_h, mosaic_row, &m);
    /* on a failed write, still take what the owners send (they would wait) */
    int rc2 = take_tiles(&m, ntiles, 0);
    free(m.band);
    free(px);
    return rc < 0 ? rc : rc2;
}

/* ---- the live session ---- */

/* The queue's mark for a line that came from a key on rank 0's first
 * window (--display): it has no one to answer. */
static char keys_tag;
#define FROM_KEYS ((struct http_req *)(void *)&keys_tag)

/* The renderer's stop hook: a command is waiting.  Rank 0 reads the
 * control channel (lines queue up for the next sync; only a command that
 * changes the picture stops the pass) and notifies the others, which check
 * for the notice. */
static int queue_line(struct job *j, char *line, size_t len, struct http_req *req)
{
    if (j->nqueue == j->cap_queue) {
        int cap = j->cap_queue ? 2 * j->cap_queue : 16;
        char **q = realloc(j->queue, sizeof *q * (size_t)cap);
        size_t *ql = q ? realloc(j->queue_len, sizeof *ql * (size_t)cap) : NULL;
        struct http_req **qr = ql ? realloc(j->queue_req, sizeof *qr * (size_t)cap) : NULL;
        if (q)
            j->queue = q;
        if (ql)
            j->queue_len = ql;
        if (!q || !ql || !qr) {
            free(line);
            if (req && req != FROM_KEYS) {
                char ans[CONTROL_ANSWER_MAX];
                control_answer_error("no memory for a command queue", ans, sizeof ans);
                http_answer(j->http, req, ans);
            }
            return bw_error(BW_ENOMEM, "control: no memory for a command queue");
        }
        j->queue_req = qr;
        j->cap_queue = cap;
    }
    j->queue[j->nqueue] = line;
    j->queue_len[j->nqueue] = len;
    j->queue_req[j->nqueue] = req;
    j->nqueue++;
    return 0;
}

/* 1 when line is a command that changes the picture (not snapshot, record,
 * stats; a bad line changes nothing). */
static int line_redraws(const char *line, size_t len)
{
    struct control_cmd c;
    char err[8];
    if (control_parse(line, len, &c, err, sizeof err) < 0)
        return 0;
    int k = c.kind;
    control_cmd_free(&c);
    return k != CONTROL_SNAPSHOT && k != CONTROL_RECORD && k != CONTROL_STATS;
}

/* Queues what the console holds now (timeout_ms: how long to wait for the
 * first line); returns the lines queued, *redraw |= 1 when one redraws. */
static int read_console(struct job *j, int timeout_ms, int *redraw)
{
    int n = 0;
    for (;;) {
        char *line = NULL;
        size_t len = 0;
        int rc = control_poll(j->chan, timeout_ms, &line, &len);
        timeout_ms = 0;
        if (rc == CONTROL_LINE) {
            *redraw |= line_redraws(line, len);
            if (queue_line(j, line, len, NULL) < 0)
                break;
        } else if (rc == CONTROL_OVERLONG) {
            if (queue_line(j, NULL, len, NULL) < 0)   /* answered as an error */
                break;
        } else if (rc == CONTROL_EOF || rc < 0) {
            j->eof = 1;
            break;
        } else {
            break;
        }
        n++;
    }
    return n;
}

/* The same for the lines of the control room's requests (--http). */
static int read_http(struct job *j, int timeout_ms, int *redraw)
{
    int n = 0;
    for (;;) {
        char *line;
        size_t len;
        struct http_req *req;
        int rc = http_take(j->http, timeout_ms, &line, &len, &req);
        timeout_ms = 0;
        if (rc == 0)
            break;
        if (rc == CONTROL_LINE)
            *redraw |= line_redraws(line, len);
        if (queue_line(j, line, len, req) < 0)
            break;
        n++;
    }
    return n;
}

/* The same for the keys of rank 0's first window (--display). */
static int read_keys(struct job *j, int timeout_ms, int *redraw)
{
    char key[128];
    int n = 0;
    while (display_poll(j->disp, timeout_ms, key, sizeof key) == 1) {
        size_t len = strlen(key);
        char *line = malloc(len + 1);
        timeout_ms = 0;
        if (!line)
            break;
        memcpy(line, key, len + 1);
        *redraw |= line_redraws(line, len);
        if (queue_line(j, line, len, FROM_KEYS) < 0)
            break;
        n++;
    }
    return n;
}

/* Reads what the console, the control room and the keys hold now
 * (timeout_ms: how long to wait for the first line, < 0 without limit);
 * returns 1 when a line that redraws arrived.  Waiting on more than one,
 * or on the keys, they are polled in slices of 10 ms. */
static int read_channel(struct job *j, int timeout_ms)
{
    int redraw = 0, got = 0;
    for (;;) {
        int console = j->chan && !j->eof, keys = j->rank == 0 && j->disp != NULL;
        int slice = timeout_ms < 0 && (keys || (console && j->http)) ? 10 : timeout_ms;
        if (keys)
            got += read_keys(j, console || j->http ? 0 : slice, &redraw);
        if (console)
            got += read_console(j, slice, &redraw);
        if (j->http)
            got += read_http(j, console || j->eof ? 0 : slice, &redraw);
        if (got || timeout_ms >= 0 || j->eof || !(console || j->http || keys))
            break;
    }
    return redraw;
}

/* The stop hook proper (stop_hook): 1 when a command is waiting. */
static int command_waiting(struct job *j)
{
    if (j->rank == 0) {
        if ((!j->chan && !j->http && !j->disp) || j->eof)
            return 0;
        if (read_channel(j, 0)) {
            j->notified++;
            if (j->size > 1 && dist_notify(j->notified) < 0 && !j->fatal)
                j->fatal = -1;   /* reported after the pass */
            return 1;
        }
        return j->notified > j->applied;
    }
    uint32_t seq;
    int got = dist_notified(&seq);
    if (got < 0 && !j->fatal)
        j->fatal = -1;
    if (got == 1 && seq > j->notified)
        j->notified = seq;
    /* a notice at or below the applied count is stale (its commands came
     * with an earlier sync) */
    return j->notified > j->applied;
}

/* Asked before each brick: a waiting command stops the pass, and the
 * prefetch of the view it replaces stops with it (nothing of that
 * prediction is fetched after the command is seen). */
static int stop_hook(void *ctx)
{
    struct job *j = ctx;
    int stop = command_waiting(j);
    if (stop && j->pf_log)
        fprintf(j->pf_log, "C %d %lld\n", ++j->pf_epoch, (long long)fetcher_predict_left(j->fetch));
    if (stop)
        fetcher_predict_cancel(j->fetch);
    return stop;
}

/* {"stats":true}: every rank's last row, as JSON (rank 0; collective). */
static int stats_answer(struct job *j, int frame, int pass, int pictures, char **out)
{
    char line[STATS_LINE_MAX], *all = NULL;
    int rc = stats_format_row(&j->last, line, sizeof line);
    if (rc < 0)
        return rc;
    if (j->size > 1 && (rc = dist_gather_text(line, &all)) < 0)
        return rc;
    if (j->rank != 0)
        return 0;
    const char *rows = j->size > 1 ? all : line;
    size_t cap = strlen(rows) * 4 + 256;
    char *buf = malloc(cap);
    if (!buf) {
        free(all);
        return bw_error(BW_ENOMEM, "stats: no memory");
    }
    size_t o = (size_t)snprintf(buf, cap, "{\"frame\":%d,\"pass\":%d,\"pictures\":%d,\"ranks\":[",
                                frame, pass, pictures);
    const char *p = rows;
    for (int r = 0; *p; r++) {
        const char *e = strchr(p, '\n');
        size_t n = e ? (size_t)(e - p) : strlen(p);
        o += (size_t)snprintf(buf + o, cap - o, "%s{", r ? "," : "");
        const char *f = p;
        for (int c = 0; c < STATS_NCOLS; c++) {
            const char *comma = memchr(f, ',', n - (size_t)(f - p));
            size_t fl = comma ? (size_t)(comma - f) : n - (size_t)(f - p);
            o += (size_t)snprintf(buf + o, cap - o, "%s\"%s\":%.*s", c ? "," : "",
                                  stats_column(c)->name, (int)fl, f);
            f = comma ? comma + 1 : f + fl;
        }
        o += (size_t)snprintf(buf + o, cap - o, "}");
        p += n + (e != NULL);
    }
    snprintf(buf + o, cap - o, "]}\n");
    free(all);
    *out = buf;
    return 0;
}

/* Writes the last whole picture of this rank's tiles as NAME_c{col}_r{row}.png. */
static int write_snapshot(struct job *j, const char *name)
{
    const struct wall *w = &j->sc.wall;
    for (int t = 0; t < w->cols * w->rows; t++) {
        if (j->tile_owner[t] != j->rank || !j->have_shown)
            continue;
        char path[4096];
        snprintf(path, sizeof path, "%s/%s_c%d_r%d.png", j->a.out, name, t % w->cols,
                 t / w->cols);
        int rc = image_write_png_rgba8(j->shown[t], w->tile_w, w->tile_h, path);
        if (rc < 0)
            return rc;
    }
    return 0;
}

/* Publishing a whole pass: the 8-bit copy that snapshots write. */
static int keep_shown(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    for (int t = 0; t < w->cols * w->rows; t++) {
        if (j->tile_owner[t] != j->rank)
            continue;
        memcpy(j->shown[t], tile_rgba8(j, t), (size_t)w->tile_w * (size_t)w->tile_h * 4);
    }
    j->have_shown = 1;
    return 0;
}

/* ---- windows on the wall (--display) ---- */

/* This rank's windows: one per tile it draws, on the X display of its
 * tiles (one per rank: wall_assign_tiles), keys on rank 0's first. */
static int open_display(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    const char *xd = "";
    if (!(j->disp_tiles = malloc(sizeof *j->disp_tiles * (size_t)(w->cols * w->rows))))
        return bw_error(BW_ENOMEM, "no memory");
    for (int t = 0; t < w->cols * w->rows; t++)
        if (j->tile_owner[t] == j->rank) {
            const struct wall_display *d = wall_display_of(w, t % w->cols, t / w->cols);
            if (j->ndisp == 0 && d)
                xd = d->display;
            j->disp_tiles[j->ndisp++] = t;
        }
    if (!(j->disp = display_open(w, j->disp_tiles, j->ndisp, xd, j->rank == 0)))
        return -1;
    return 0;
}

/* Shows the pass just published (keep_shown) on every window of the wall
 * at once: each rank draws its windows' back buffers, all meet at a
 * barrier, then each swaps -- so no window shows a pass before every
 * tile has it.  Logs, unless --quiet, the moment the pass was ready here
 * and when its swap began and ended (bw_now(), one clock on one host),
 * the record tests/display.sh checks.  Collective. */
static int show_pass(struct job *j, int frame, int pass)
{
    int rc = 0;
    for (int i = 0; i < j->ndisp && rc == 0; i++)
        rc = display_draw(j->disp, i, j->shown[j->disp_tiles[i]]);
    double ready = bw_now();
    int ok = rc == 0;
    if (j->size > 1 && !dist_all_ok(ok))   /* the barrier, and a failure anywhere */
        return rc < 0 ? rc : bw_error(BW_EIO, "--display: another rank failed to draw");
    if (rc < 0)
        return rc;
    double t0 = bw_now();
    if ((rc = display_swap(j->disp)) < 0)
        return rc;
    if (!j->a.quiet)
        bw_log("display: frame %d pass %d: %d windows, ready %.6f, swap %.6f to %.6f", frame,
               pass, j->ndisp, ready, t0, bw_now());
    if (j->rank != 0)   /* rank 0 reads its windows' events with the commands */
        display_poll(j->disp, 0, NULL, 0);
    return 0;
}

/* ---- the control room (--http) ---- */

#define PREVIEW_MAX_W 1024

/* The preview's geometry and buffers (every rank: its tiles' blocks; rank
 * 0: the picture). */
static int open_preview(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    size_t most = 0;
    int rc = preview_init(&j->pv, wall_canvas_w(w), wall_canvas_h(w), PREVIEW_MAX_W);
    if (rc < 0)
        return rc;
    for (int t = 0; t < w->cols * w->rows; t++) {
        int64_t x0, y0;
        int bx, by, bw, bh;
        wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
        preview_block(&j->pv, x0, y0, w->tile_w, w->tile_h, &bx, &by, &bw, &bh);
        most = (size_t)bw * (size_t)bh > most ? (size_t)bw * (size_t)bh : most;
    }
    if (!(j->pv_block = malloc(most * 4 + 4)) ||
        (j->rank == 0 && !(j->pv_img = malloc((size_t)j->pv.w * (size_t)j->pv.h * 4))))
        return bw_error(BW_ENOMEM, "--http: no memory for a %dx%d preview", j->pv.w, j->pv.h);
    if (j->rank == 0)
        preview_clear(&j->pv, j->pv_img);
    return 0;
}

/* Rank 0: the control room, told what its page shows first (the canvas and
 * preview sizes, the TF and settings the session starts with, the
 * histogram).  NULL with the message recorded. */
static struct http_server *open_http(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    struct http_server *srv = NULL;
    struct histo h;
    struct control_cmd c = {.kind = CONTROL_TF};
    char *hist = NULL, *tf = NULL, *info = NULL;
    size_t tlen = 0;
    c.tf = j->sc.tf;   /* borrowed: encoded, never freed here */
    if (histo_store(j->s, -1, &h) < 0 || histo_json(&h, &hist) < 0 ||
        control_cmd_encode(&c, &tf, &tlen) < 0)
        goto out;
    size_t cap = tlen + 512;
    if (!(info = malloc(cap))) {
        bw_error(BW_ENOMEM, "--http: no memory");
        goto out;
    }
    /* tf holds {"tf":MAP}; the page wants MAP */
    snprintf(info, cap, "{\"canvas\":[%lld,%lld],\"preview\":[%d,%d],\"tiles\":[%d,%d],"
             "\"tile_px\":[%d,%d],\"mullion_px\":[%d,%d],\"ranks\":%d,\"sampling\":%.17g,"
             "\"lod_error\":%.17g,\"tf\":%.*s}", (long long)wall_canvas_w(w),
             (long long)wall_canvas_h(w), j->pv.w, j->pv.h, w->cols, w->rows, w->tile_w,
             w->tile_h, w->mullion_x, w->mullion_y, j->size, j->a.sampling, j->a.lod_error,
             (int)(tlen - 7), tf + 6);
    srv = http_open(j->a.http, info, hist);
    if (srv && j->a.http_token && http_set_token(srv, j->a.http_token) < 0) {
        http_close(srv);
        srv = NULL;
    }
out:
    free(hist);
    free(tf);
    free(info);
    return srv;
}

/* After a pass is published (keep_shown): every rank cuts the preview
 * blocks of its tiles and sends them to rank 0, which pastes them in and
 * hands the picture and the pass's event to the control room.
 * Collective. */
static int publish_preview(struct job *j, int frame, int pass)
{
    const struct wall *w = &j->sc.wall;
    int rc = 0;
    for (int t = 0; t < w->cols * w->rows && rc == 0; t++) {
        int owner = j->tile_owner[t];
        int64_t x0, y0;
        int bx, by, bw, bh;
        if (owner != j->rank && j->rank != 0)
            continue;
        wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
        preview_block(&j->pv, x0, y0, w->tile_w, w->tile_h, &bx, &by, &bw, &bh);
        size_t n = (size_t)bw * (size_t)bh * 4;
        if (n == 0)
            continue;
        if (owner == j->rank)
            preview_downscale(&j->pv, j->shown[t], x0, y0, w->tile_w, w->tile_h, j->pv_block);
        if (owner == j->rank && j->rank != 0) {
            rc = dist_send_bytes(0, t, j->pv_block, n);
        } else if (j->rank == 0) {
            if (owner != 0)
                rc = dist_recv_bytes(owner, t, j->pv_block, n);
            if (rc == 0)
                preview_paste(&j->pv, j->pv_img, bx, by, bw, bh, j->pv_block);
        }
    }
    if (rc == 0 && j->rank == 0 &&
        http_publish(j->http, frame, pass, j->pv_img, j->pv.w, j->pv.h) < 0)
        bw_log("--http: %s", bw_errmsg());
    return rc;
}

/* A record command from the control room may name only a file inside
 * --out (the browser is not trusted with the file system): its path, a
 * plain name (A-Z a-z 0-9 . _ -, not starting with '.'), becomes OUT/NAME.
 * 0, or -1 with the refusal in err. */
static int http_record_path(struct job *j, struct control_cmd *c, char *err, size_t n)
{
    if (c->kind != CONTROL_RECORD || !c->record)
        return 0;
    const char *s = c->record;
    size_t len = strlen(s), ok = s[0] != '.' && len <= 255;
    for (size_t i = 0; ok && i < len; i++)
        ok = (s[i] >= 'a' && s[i] <= 'z') || (s[i] >= 'A' && s[i] <= 'Z') ||
             (s[i] >= '0' && s[i] <= '9') || s[i] == '.' || s[i] == '_' || s[i] == '-';
    if (!ok) {
        snprintf(err, n, "field 'record': from the control room a file name in --out "
                 "(A-Z a-z 0-9 . _ -, not starting with '.', at most 255), got \"%.200s\"", s);
        return -1;
    }
    size_t cap = strlen(j->a.out) + len + 2;
    char *p = malloc(cap);
    if (!p) {
        snprintf(err, n, "field 'record': no memory");
        return -1;
    }
    snprintf(p, cap, "%s/%s", j->a.out, s);
    free(c->record);
    c->record = p;
    return 0;
}

/*
 * The sync point of the live session (collective).  Rank 0 takes what the
 * channel holds (waiting for a first line when idle), validates each line,
 * and broadcasts the valid ones, canonical, one per line; every rank applies
 * them in order; rank 0 answers each line.  *redraw: a command changed the
 * picture (restart at pass 0); *moved: one moved the camera; *quit.
 */
static int sync_commands(struct job *j, int idle, int frame, int pass, int pictures, int *redraw,
                         int *moved, int *quit)
{
    char *batch = NULL;
    size_t blen = 0;
    int rc = 0;
    *redraw = *moved = 0;
    char (*answers)[CONTROL_ANSWER_MAX] = NULL;
    int nlines = 0;
    if (j->rank == 0) {
        if (!j->eof)
            read_channel(j, idle && j->nqueue == 0 ? -1 : 0);
        nlines = j->nqueue;
        answers = calloc((size_t)(nlines + 1), sizeof *answers);
        size_t cap = 64;
        batch = malloc(cap);
        if (!answers || !batch) {
            rc = bw_error(BW_ENOMEM, "control: no memory");
            nlines = 0;
        } else {
            /* first line: the notices sent so far, which this batch answers */
            blen = (size_t)snprintf(batch, cap, "%u\n", (unsigned)j->notified);
        }
        for (int i = 0; i < nlines; i++) {
            struct control_cmd c;
            char err[CONTROL_ANSWER_MAX - 32], *enc = NULL;
            size_t elen = 0;
            if (!j->queue[i]) {
                snprintf(err, sizeof err, "line longer than %d bytes (%zu seen)",
                         CONTROL_MAX_LINE, j->queue_len[i]);
                control_answer_error(err, answers[i], sizeof answers[i]);
                continue;
            }
            if (control_parse(j->queue[i], j->queue_len[i], &c, err, sizeof err) < 0) {
                control_answer_error(err, answers[i], sizeof answers[i]);
                continue;
            }
            if (j->queue_req[i] && j->queue_req[i] != FROM_KEYS &&
                http_record_path(j, &c, err, sizeof err) < 0) {
                control_cmd_free(&c);
                control_answer_error(err, answers[i], sizeof answers[i]);
                continue;
            }
            int e = control_cmd_encode(&c, &enc, &elen);
            control_cmd_free(&c);
            if (e < 0) {
                control_answer_error(bw_errmsg(), answers[i], sizeof answers[i]);
                continue;
            }
            char *nb = blen + elen + 2 > cap ? realloc(batch, cap = 2 * (blen + elen + 2)) : batch;
            if (!nb) {
                free(enc);
                control_answer_error("no memory", answers[i], sizeof answers[i]);
                continue;
            }
            batch = nb;
            memcpy(batch + blen, enc, elen);
            blen += elen;
            batch[blen++] = '\n';
            free(enc);
            control_answer_ok(answers[i], sizeof answers[i]);
        }
        if (j->eof && nlines == 0 && idle) {
            /* end of input: quit once the current picture is done */
            static const char q[] = "{\"quit\":true}\n";
            char *nb = realloc(batch, blen + sizeof q);
            if (nb) {
                batch = nb;
                memcpy(batch + blen, q, sizeof q - 1);
                blen += sizeof q - 1;
            }
        }
    }
    if (j->size > 1) {
        int e = dist_bcast_bytes(&batch, &blen);
        if (e < 0 && rc == 0)
            rc = e;
    }
    /* every rank applies the batch in order */
    size_t o = 0;
    int k = 0;
    if (rc == 0 && blen > 0) {
        char *e = memchr(batch, '\n', blen);
        j->applied = (uint32_t)strtoul(batch, NULL, 10);
        if (j->notified < j->applied)
            j->notified = j->applied;
        o = e ? (size_t)(e - batch) + 1 : blen;
    }
    while (rc == 0 && o < blen) {
        char *e = memchr(batch + o, '\n', blen - o);
        size_t n = e ? (size_t)(e - (batch + o)) : blen - o;
        struct control_cmd c;
        char err[256];
        if (control_cmd_decode(batch + o, n, &c, err, sizeof err) < 0) {
            rc = bw_error(BW_EARG, "control: a broadcast command did not decode: %s", err);
            break;
        }
        o += n + 1;
        int ch = steer_apply(&j->st, &c);
        if (ch < 0) {
            /* refused by the state (e.g. an orbit onto the view up) */
            if (j->rank == 0)
                bw_log("control: %s", bw_errmsg());
            ch = 0;
        }
        if (ch & STEER_TF)
            rc = renderer_set_tf(j->r, &c.tf);
        if (ch & STEER_SAMPLING)
            rc = renderer_set_sampling(j->r, j->st.sampling);
        if (ch & STEER_CLIP)
            renderer_set_clip(j->r, &j->st.clip);
        *redraw |= ch != 0;
        *moved |= (ch & STEER_VIEW) != 0;
        if (c.kind == CONTROL_QUIT)
            *quit = 1;
        else if (c.kind == CONTROL_SNAPSHOT)
            rc = write_snapshot(j, c.snapshot);
        else if (c.kind == CONTROL_RECORD && j->rank == 0) {
            if (j->rec && (rc = path_record_close(j->rec)) < 0)
                bw_log("control: record: %s", bw_errmsg());
            j->rec = NULL;
            rc = 0;
            if (c.record && !(j->rec = path_record_open(c.record)))
                bw_log("control: record: %s", bw_errmsg());
            else if (j->rec)
                rc = path_record_add(j->rec, &j->st.cam, bw_now() - j->t_start);
        } else if (c.kind == CONTROL_STATS) {
            char *ans = NULL;
            rc = stats_answer(j, frame, pass, pictures, &ans);
            if (rc == 0 && j->rank == 0) {
                /* the stats answer replaces the ok of the k-th valid line
                 * (a valid line's answer is an ok, or an earlier stats
                 * answer that replaced one: queue_len (size_t)-1) */
                for (int i = 0, seen = 0; i < nlines; i++)
                    if ((j->queue_len[i] == (size_t)-1 || !strncmp(answers[i], "{\"ok\"", 5)) &&
                        seen++ == k) {
                        snprintf(answers[i], sizeof answers[i], "%s", "");
                        if (j->queue[i]) {
                            free(j->queue[i]);
                            j->queue[i] = ans;   /* sent below, in its turn */
                            j->queue_len[i] = (size_t)-1;
                            ans = NULL;
                        }
                        break;
                    }
            }
            free(ans);
        }
        control_cmd_free(&c);
        k++;
    }
    if (j->rank == 0) {
        for (int i = 0; i < nlines; i++) {
            const char *ans = j->queue_len[i] == (size_t)-1 ? j->queue[i] : answers[i];
            if (j->queue_req[i] == FROM_KEYS) {   /* a key: only a refusal is said */
                if (ans && strncmp(ans, "{\"ok\"", 5))
                    bw_log("display: a key's command was refused: %s", ans);
            } else if (j->queue_req[i]) {   /* the control room's request gets its own answer */
                http_answer(j->http, j->queue_req[i], ans ? ans : "");
            }
            else if (ans && *ans)
                control_reply(j->chan, ans);
            free(j->queue[i]);
        }
        j->nqueue = 0;
    }
    free(answers);
    free(batch);
    return rc;
}

/*
 * The live session: frames are pictures completed; each draws pass 0 (at
 * 1/motion_scale density after a camera move) up to the cut's deepest
 * pass (or the frame budget's), syncing commands after every pass.  A
 * command that changes the picture aborts the pass on every rank (stop
 * hook) and the frame restarts at pass 0.
 */
/* Live prefetch: the next view extrapolated from the last motion (the
 * camera's position and focal point moved again by as much as since the
 * view before; view up kept).  No motion, no prediction. */
static int predict_live(struct job *j, const double vlo[3], const double vhi[3])
{
    struct camera cur = j->st.cam, prev = j->prev_cam;
    int had = j->have_prev_cam, moved = 0;
    j->prev_cam = cur;
    j->have_prev_cam = 1;
    j->have_pred = 0;
    fetcher_predict_cancel(j->fetch);
    if (!j->a.prefetch || !had)
        return 0;
    struct steer next = j->st;
    for (int a = 0; a < 3; a++) {
        double dp = cur.position[a] - prev.position[a], df = cur.focal_point[a] - prev.focal_point[a];
        moved |= dp != 0 || df != 0;
        next.cam.position[a] = cur.position[a] + dp;
        next.cam.focal_point[a] = cur.focal_point[a] + df;
    }
    if (!moved)
        return 0;
    struct view v;
    if (steer_view(&next, vlo, vhi, &v) < 0) {
        bw_errclear();   /* an extrapolation that is no camera: no prediction */
        return 0;
    }
    return predict(j, &v, j->st.lod_error);
}

static int steer_session(struct job *j)
{
    const struct args *a = &j->a;
    const struct wall *w = &j->sc.wall;
    double vlo[3], vhi[3];
    int rc, quit = 0, frame = 0, moved = 0, idle = 0;
    int shown_frame = -1, shown_pass = -1;   /* the last pass published */
    oct_volume_box(store_layout(j->s), vlo, vhi);
    if ((rc = steer_init(&j->st, &j->sc.cam, vlo, vhi, w->view_angle, wall_canvas_w(w),
                         wall_canvas_h(w), a->sampling, a->lod_error, &a->clip)) < 0)
        return rc;
    if (a->motion_scale > 1 && !(j->coarse = image_new(w->tile_w, w->tile_h)))
        return bw_error(BW_ENOMEM, "no memory");
    renderer_set_abort(j->r, stop_hook, j);
    j->t_start = bw_now();
    while (!quit) {
        int redraw = 0;
        if (idle) {
            if ((rc = sync_commands(j, 1, shown_frame, shown_pass, frame, &redraw, &moved,
                                    &quit)) < 0)
                return rc;
            if (!redraw)
                continue;
            idle = 0;
        }
        struct view v;
        if ((rc = steer_view(&j->st, vlo, vhi, &v)) < 0 ||
            (rc = build_cut(j, &v, j->st.lod_error)) < 0)
            return rc;
        fetcher_frame_begin(j->fetch);
        renderer_frame_begin(j->r);
        if ((rc = predict_live(j, vlo, vhi)) < 0 ||
            (rc = plan_readahead(j, &v, &j->cut, j->cut.deepest)) < 0)
            return rc;
        int last = j->cut.deepest;
        double t0 = bw_now();
        for (int p = 0; p <= last && !quit; p++) {
            double tp = bw_now();
            int step = p == 0 && moved && last > 0 ? a->motion_scale : 1, stop = 0;
            int ab = render_pass(j, frame, &v, p, step, p == last, 1);
            if (ab < 0)
                return ab;
            if (j->fatal)
                return bw_error(BW_EMPI, "control: a steering notice failed between ranks");
            /* agree on the pass: aborted anywhere means aborted everywhere */
            int any = ab == RENDER_ABORTED;
            if (j->size > 1 && (rc = dist_any(any, &any)) < 0)
                return rc;
            if (!any && (rc = over_budget(j, p, bw_now() - tp, bw_now() - t0, &stop)) < 0)
                return rc;
            int final = !any && (p == last || stop);
            if (!any) {
                for (int t = 0; t < w->cols * w->rows; t++)
                    if (j->tile_owner[t] == j->rank &&
                        (rc = write_held(j, t, frame, p, final)) < 0)
                        return rc;
                if ((rc = keep_shown(j)) < 0 || (rc = flush_stats(j)) < 0 ||
                    (a->http && (rc = publish_preview(j, frame, p)) < 0) ||
                    (j->disp && (rc = show_pass(j, frame, p)) < 0))
                    return rc;
                shown_frame = frame;
                shown_pass = p;
                if (final && j->rank == 0 && j->rec &&
                    path_record_add(j->rec, &j->st.cam, bw_now() - j->t_start) < 0)
                    bw_log("control: record: %s", bw_errmsg());
            }
            if ((rc = sync_commands(j, 0, shown_frame, shown_pass, frame + final, &redraw,
                                    &moved, &quit)) < 0)
                return rc;
            if (final) {
                /* a whole picture: the next one is a new frame */
                frame++;
                moved = redraw ? moved : 0;
                idle = !redraw;
                break;
            }
            if (redraw || any)
                break;   /* restart at pass 0 with what the commands changed */
        }
    }
    if (j->rec) {
        rc = path_record_close(j->rec);
        j->rec = NULL;
        if (rc < 0)
            return rc;
    }
    return 0;
}

static void close_job(struct job *j)
{
    int ntiles = j->sc.wall.cols * j->sc.wall.rows;
    void **per_tile[4] = {(void **)j->held, (void **)j->half, (void **)j->rgba8,
                          (void **)j->shown};
    for (int k = 0; k < 4; k++) {
        if (per_tile[k])
            for (int t = 0; t < ntiles; t++)
                free(per_tile[k][t]);
        free(per_tile[k]);
    }
    image_free(j->work);
    image_free(j->coarse);
    renderer_destroy(j->r);
    lod_cut_free(&j->cut);
    lod_history_free(&j->hist);
    lod_cut_free(&j->cut_next);
    lod_history_free(&j->hist_next);
    cull_list_free(&j->tile_next);
    cull_list_free(&j->pred);
    free(j->ra_ids);
    free(j->ra_pos);
    free(j->hint);
    free(j->hrecv);
    free(j->hcount);
    free(j->tile_rect);
    free(j->tile_owner);
    free(j->hosts);
    free(j->disp_tiles);
    display_close(j->disp);
    fetcher_destroy(j->fetch);
    if (j->pf_log)
        fclose(j->pf_log);
    dist_mem_destroy(j->mem);
    path_free(j->path);
    path_record_discard(j->rec);
    http_close(j->http);
    control_close(j->chan);
    for (int i = 0; i < j->nqueue; i++)
        free(j->queue[i]);
    free(j->queue);
    free(j->queue_len);
    free(j->queue_req);
    free(j->pv_img);
    free(j->pv_block);
    scene_free(&j->sc);
    store_close(j->s);
    free(j->rows);
    if (j->stats)
        fclose(j->stats);
}

/* Per own tile of j, a buffer of n bytes in (*v)[t], touched now (so that
 * the tiles' memory is resident, and counted, from the first frame); 0 or
 * -BW_ENOMEM. */
static int per_own_tile(struct job *j, void ***v, size_t n)
{
    const struct wall *w = &j->sc.wall;
    int ntiles = w->cols * w->rows;
    if (!(*v = calloc((size_t)ntiles, sizeof **v)))
        return bw_error(BW_ENOMEM, "no memory");
    for (int t = 0; t < ntiles; t++)
        if (j->tile_owner[t] == j->rank) {
            if (!((*v)[t] = malloc(n)))
                return bw_error(BW_ENOMEM, "no memory for a %dx%d tile (%zu bytes)", w->tile_w,
                                w->tile_h, n);
            memset((*v)[t], 0, n);
        }
    return 0;
}

/* The tile memory of the job's mode (struct job). */
static int alloc_images(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    const struct args *a = &j->a;
    int direct = !a->progressive && !(a->frame_budget_ms > 0) && !a->live;
    size_t px = (size_t)w->tile_w * (size_t)w->tile_h;
    int rc;
    if (!(j->work = image_new(w->tile_w, w->tile_h)))
        return bw_error(BW_ENOMEM, "no memory for a %dx%d tile", w->tile_w, w->tile_h);
    if (direct) {
        if (a->mosaic && (rc = per_own_tile(j, (void ***)&j->rgba8, px * 4)) < 0)
            return rc;
    } else {
        if ((rc = per_own_tile(j, (void ***)&j->held, px * (a->png16 ? 8 : 4))) < 0 ||
            (a->exr && (rc = per_own_tile(j, (void ***)&j->half, px * 4 * sizeof **j->half)) < 0) ||
            (a->png16 && (a->mosaic || a->live) &&
             (rc = per_own_tile(j, (void ***)&j->rgba8, px * 4)) < 0) ||
            (a->live && (rc = per_own_tile(j, (void ***)&j->shown, px * 4)) < 0))
            return rc;
    }
    if (j->a.mosaic && j->rank == 0) {
        int64_t mw = j->a.bezels ? wall_canvas_w(w) : (int64_t)w->cols * w->tile_w;
        int64_t mh = j->a.bezels ? wall_canvas_h(w) : (int64_t)w->rows * w->tile_h;
        if (mw > INT32_MAX || mh > INT32_MAX)
            return bw_error(BW_EARG, "--mosaic: a %lldx%lld mosaic is too large for PNG",
                            (long long)mw, (long long)mh);
        j->mosaic_w = (int)mw;
        j->mosaic_h = (int)mh;
    }
    return 0;
}

int main(int argc, char **argv)
{
    struct job j;
    memset(&j, 0, sizeof j);
    if (dist_init(&argc, &argv, &j.rank, &j.size) < 0) {
        fprintf(stderr, "brickwall-render: %s\n", bw_errmsg());
        return 1;
    }
    bw_log_set_rank(j.size > 1 ? j.rank : -1);
    int rc = parse_args(argc, argv, &j.a);
    if (rc != 0) {
        if (j.rank == 0) {
            if (rc > 0)
                usage(stdout);
            else
                fprintf(stderr, "brickwall-render: %s\n", bw_errmsg());
        }
        dist_finalize();
        return rc > 0 ? 0 : 1;
    }
    if (j.a.log_dir && j.rank >= 0) {
        char p[4096];
        if (scene_mkdir_p(j.a.log_dir) == 0) {
            snprintf(p, sizeof p, "%s/rank_%d.log", j.a.log_dir, j.rank);
            if (!freopen(p, "w", stderr))
                fprintf(stdout, "brickwall-render: cannot open log %s\n", p);
        }
    }
    /* Everything that can fail on bad input fails here, before rendering, on
     * every rank together. */
    int ok = !j.a.display || dist_hostnames(&j.hosts) == 0;
    if (ok)
        ok = open_job(&j) == 0;
    if (ok)
        ok = alloc_images(&j) == 0;
    if (ok && j.a.control && j.rank == 0 && !(j.chan = control_open(j.a.control)))
        ok = 0;
    if (ok && j.a.http && (open_preview(&j) < 0 || (j.rank == 0 && !(j.http = open_http(&j)))))
        ok = 0;
    if (ok && j.a.display && open_display(&j) < 0)
        ok = 0;
    if (!ok)
        bw_log("brickwall-render: %s", bw_errmsg());
    if (j.size > 1 && !dist_all_ok(ok))
        ok = 0;
    if (ok) {
        ok = setup_render(&j) == 0;
        if (!ok)
            bw_log("brickwall-render: %s", bw_errmsg());
        if (j.size > 1 && !dist_all_ok(ok))
            ok = 0;
    }
    if (ok && j.a.live && !j.lod) {
        ok = 0;
        if (j.rank == 0)
            bw_log("brickwall-render: %s draws levels of detail: drop --level",
                   j.a.control ? "--control" : j.a.http ? "--http" : "--display");
    }
    /* with --control stdin, stdout carries the answers and nothing else */
    FILE *info = j.a.control && !strcmp(j.a.control, "stdin") ? stderr : stdout;
    if (ok && j.rank == 0 && !j.a.quiet) {
        fprintf(info, "brickwall-render: %d rank(s), wall %s (%dx%d tiles of %dx%d), device %s\n",
                j.size, j.sc.wall.name, j.sc.wall.cols, j.sc.wall.rows, j.sc.wall.tile_w,
                j.sc.wall.tile_h, renderer_device(j.r));
        fflush(info);
    }
    if (ok && j.rank == 0 && j.chan && control_port(j.chan) >= 0) {
        /* always said: a client needs the port (tcp:...:0 picks one) */
        fprintf(stderr, "brickwall-render: control on port %d\n", control_port(j.chan));
        fflush(stderr);
    }
    if (ok && j.rank == 0 && j.http) {
        fprintf(stderr, "brickwall-render: http on port %d\n", http_port(j.http));
        if (http_token(j.http) && !j.a.http_token)   /* made here: the user needs it */
            fprintf(stderr, "brickwall-render: http token %s (open http://HOST:%d/?token=%s)\n",
                    http_token(j.http), http_port(j.http), http_token(j.http));
        fflush(stderr);
    }
    double t0 = bw_now();
    int nframes = j.a.max_frames && j.a.max_frames < j.a.frames ? j.a.max_frames : j.a.frames;
    if (ok && j.a.live) {
        if (steer_session(&j) < 0) {
            bw_log("brickwall-render: %s", bw_errmsg());
            dist_abort(1);
        }
        nframes = 0;
    }
    for (int f = 0; ok && f < nframes; f++) {
        ok = render_frame(&j, f) == 0;
        if (ok && j.a.mosaic)
            ok = write_mosaic(&j, f) == 0;
        if (ok)
            ok = flush_stats(&j) == 0;
        if (!ok) {
            bw_log("brickwall-render: frame %d: %s", f, bw_errmsg());
            dist_abort(1);
        }
    }
    if (ok && j.rank == 0 && !j.a.quiet && nframes > 0)
        printf("brickwall-render: %d frame(s) in %.2f s (%.3f s a frame), tiles in %s\n",
               nframes, bw_now() - t0, (bw_now() - t0) / nframes, j.a.out);
    close_job(&j);
    dist_finalize();
    return ok ? 0 : 1;
}
