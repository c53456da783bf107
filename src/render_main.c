/*
 * brickwall-render - renders a brick store onto a display wall, one MPI rank
 * per set of tiles.
 *
 *   mpirun -np N brickwall-render --store S --wall W --camera C --tf T --out DIR
 *
 * main(): init MPI, parse, open (store, scene, device) with a collective
 * go/no-go, then either the batch frames (each: the level-of-detail cut of
 * its view, its passes on the tiles this rank owns, the tiles written, the
 * mosaic and the stats rows gathered) or, with --control, --http and/or
 * --display, the live session (render_live.c).  What a frame draws and
 * fetches is planned in render_plan.c; the state the three share is in
 * render_job.h.
 */
#define _POSIX_C_SOURCE 200809L
#include "render_job.h"
#include "args.h"
#include "control.h"
#include "dist.h"
#include "display.h"
#include "fetch.h"
#include "http.h"
#include "image.h"
#include "pagekeep.h"
#include "path.h"
#include "reader.h"
#include "render.h"
#include "scene.h"
#include "stats.h"
#include "store.h"

#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <unistd.h>

/* --direct-io on: reader threads a rank */
#define DIRECT_IO_THREADS 4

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
        "                       the frame's tiles will ask for next, exactly those, 256 MiB\n"
        "                       ahead (posix_fadvise WILLNEED; off: the kernel's own\n"
        "                       read-around, which reads up to twice the bytes) (default on)\n"
        "  --node-read on|off   read the shards whose owners share this node straight from\n"
        "                       their files (the same page cache); off: by MPI_Get, as from\n"
        "                       other nodes (default on)\n"
        "  --page-mem SIZE|auto|off  page-cache budget per rank: this much of the shard\n"
        "                       bricks a rank reads stays in the kernel's page cache, in\n"
        "                       the brick caches' order, and the pages of the others are\n"
        "                       dropped behind the reads, so that a frame larger than the\n"
        "                       page cache still reads a stable part from memory; auto:\n"
        "                       3/4 of what MemAvailable leaves after the node's ranks'\n"
        "                       --ram-mem and --device-mem, shared by them; off: the\n"
        "                       kernel's own policy (default auto)\n"
        "  --direct-io on|off|N  read the shard bricks the page-cache budget would not\n"
        "                       keep past the page cache (O_DIRECT), on N reader threads\n"
        "                       a rank (on: %d) that read a tile's bricks ahead of need;\n"
        "                       off: every read through the page cache (default on)\n"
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
        "  -h, --help           this text\n", DIRECT_IO_THREADS);
}

static int parse_args(int argc, char **argv, struct args *a)
{
    enum { O_STORE = 256, O_WALL, O_CAMERA, O_TF, O_OUT, O_FRAMES, O_LEVEL, O_SAMPLING,
           O_ERT, O_MAXF, O_DEVICE, O_DBRICKS, O_DMEM, O_RMEM, O_SHARDDIR, O_PNG16, O_EXR,
           O_MOSAIC, O_BEZELS, O_BG, O_STATS, O_LOGDIR, O_RESCALE, O_NOSKIP, O_QUIET,
           O_LOD, O_PROG, O_CLIPBOX, O_CLIPPLANE, O_CONTROL, O_MOTION, O_FBUDGET, O_PATH,
           O_HTTP, O_CLASSIFY, O_JITTER, O_WINDOW, O_DISPLAY,
           O_HTTP_TOKEN, O_PREFETCH, O_READAHEAD, O_NODE_READ, O_OPACITY_FROM, O_OPUNIT,
           O_PAGE_MEM, O_DIRECT_IO };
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
        {"node-read", 1, 0, O_NODE_READ}, {"page-mem", 1, 0, O_PAGE_MEM},
        {"direct-io", 1, 0, O_DIRECT_IO},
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
    a->node_read = 1;   /* no Gets' page pinning, no faults: perf/RESULTS.md, node reads */
    a->page_auto = 1;
    a->direct_io = DIRECT_IO_THREADS;   /* 0.81x the frame at level 6: perf/RESULTS.md */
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
        case O_PAGE_MEM:
            a->page_auto = !strcmp(optarg, "auto");
            a->page_mem = 0;
            if (!a->page_auto && strcmp(optarg, "off") &&
                (args_size(optarg, &a->page_mem) < 0 || !a->page_mem))
                return bw_error(BW_EARG, "--page-mem: bad value '%s' (a size such as 4G, auto "
                                "or off)", optarg);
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
        case O_NODE_READ:
            if (strcmp(optarg, "on") && strcmp(optarg, "off"))
                return bw_error(BW_EARG, "--node-read: bad value '%s' (on or off)", optarg);
            a->node_read = !strcmp(optarg, "on");
            break;
        case O_DIRECT_IO: {
            char *end;
            long n = strtol(optarg, &end, 10);
            if (!strcmp(optarg, "on") || !strcmp(optarg, "off"))
                a->direct_io = !strcmp(optarg, "on") ? DIRECT_IO_THREADS : 0;
            else if (end != optarg && !*end && n >= 1 && n <= READER_MAX_THREADS)
                a->direct_io = (int)n;
            else
                return bw_error(BW_EARG, "--direct-io: bad value '%s' (on, off, or reader "
                                "threads 1-%d)", optarg, READER_MAX_THREADS);
            break;
        }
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
        shard_path(p, sizeof p, a->shard_dir, a->store, dist_shard_owner(k, j->size), k);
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

/* --node-read: the shards whose owners share this node are read from their
 * files here (fetcher_read_shard).  A file this rank cannot open is left
 * to MPI_Get, and said once. */
static int node_reads(struct job *j)
{
    for (int k = 0; k < store_meta(j->s)->nshards; k++) {
        int owner = dist_shard_owner(k, j->size), rc;
        if (owner == j->rank || !dist_same_node(owner))
            continue;
        if ((rc = store_open_shard(j->s, k)) == -BW_ENOMEM)
            return rc;
        if (rc < 0) {
            bw_log("shard %d: read from rank %d by MPI_Get: %s", k, owner, bw_errmsg());
            bw_errclear();
        } else if ((rc = fetcher_read_shard(j->fetch, k)) < 0) {
            return rc;
        }
    }
    return 0;
}

/* --page-mem: the page-cache ledger's budget (pagekeep.h); auto shares
 * what MemAvailable leaves after the caches of this node's ranks. */
static size_t page_budget(const struct job *j)
{
    const struct args *a = &j->a;
    size_t avail;
    if (!a->page_auto)
        return a->page_mem;
    if (pagekeep_mem_available(&avail) < 0)
        return 0;            /* no /proc/meminfo: the kernel's own policy */
    int here = 0;
    for (int r = 0; r < j->size; r++)
        here += dist_same_node(r);   /* this rank included */
    return pagekeep_auto_budget(avail, here, a->ram_mem + a->device_mem);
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
    int rc;
    if (have_remote && a->node_read && (rc = node_reads(j)) < 0)
        return rc;
    j->page_budget = page_budget(j);
    if ((rc = fetcher_set_page_budget(j->fetch, j->page_budget)) < 0 ||
        (rc = fetcher_set_direct(j->fetch, a->direct_io)) < 0)
        return rc;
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
int job_flush_stats(struct job *j)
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
int job_write_held(struct job *j, int t, int frame, int pass, int final)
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
const uint8_t *job_tile_rgba8(const struct job *j, int t)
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
 * job_write_held() once every rank has finished the pass.  Returns 0, RENDER_ABORTED, or a
 * negative error.
 */
int job_render_pass(struct job *j, int frame, const struct view *v, int pass, int step,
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
    r.page_hit_bytes = (int64_t)(f1.page_hit_bytes - f0.page_hit_bytes);
    r.direct_bytes = (int64_t)(f1.direct_bytes - f0.direct_bytes);
    r.direct_reads = (int64_t)(f1.direct_reads - f0.direct_reads);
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
int job_over_budget(struct job *j, int p, double pass_s, double frame_s, int *stop)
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
    if (j->lod && (rc = job_build_cut(j, &v, j->a.lod_error)) < 0)
        return rc;
    j->have_pred = 0;
    if (frame + 1 < nframes && j->a.prefetch &&
        ((rc = frame_view(j, frame + 1, &next)) < 0 || (rc = job_predict(j, &next, j->a.lod_error)) < 0))
        return rc;
    if ((rc = job_plan_readahead(j, &v, j->lod ? &j->cut : NULL, j->lod ? j->cut.deepest : 0)) < 0)
        return rc;
    if (!j->lod)
        return job_render_pass(j, frame, &v, -1, 1, 1, 0);
    int last = j->cut.deepest;
    int all = j->a.progressive || j->a.frame_budget_ms > 0;
    if (!all)   /* the last pass only: each tile written as it is done */
        return job_render_pass(j, frame, &v, last, 1, 1, 0);
    double t0 = bw_now();
    for (int p = all ? 0 : last; p <= last; p++) {
        double tp = bw_now();
        int stop = 0;
        if ((rc = job_render_pass(j, frame, &v, p, 1, p == last, 1)) < 0)
            return rc;
        if ((rc = job_over_budget(j, p, bw_now() - tp, bw_now() - t0, &stop)) < 0)
            return rc;
        /* every rank has drawn pass p before anyone publishes it */
        if (j->size > 1 && (j->a.progressive || stop) && (rc = dist_barrier()) < 0)
            return rc;
        const struct wall *w = &j->sc.wall;
        int final = p == last || stop;
        for (int t = 0; t < w->cols * w->rows; t++)
            if (j->tile_owner[t] == j->rank &&
                (rc = job_write_held(j, t, frame, p, final)) < 0)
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
    memcpy(px, job_tile_rgba8(j, t), (size_t)w->tile_w * (size_t)w->tile_h * 4);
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
    for (int64_t i = 0; i < j->nqueue; i++)
        free(j->queue[i].line);
    free(j->queue);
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
    if (ok && j.a.http && (job_open_preview(&j) < 0 || (j.rank == 0 && !(j.http = job_open_http(&j)))))
        ok = 0;
    if (ok && j.a.display && job_open_display(&j) < 0)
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
        char dio[48] = "off";
        if (j.a.direct_io)
            snprintf(dio, sizeof dio, "on, reader threads %d", j.a.direct_io);
        fprintf(info, "brickwall-render: %d rank(s), wall %s (%dx%d tiles of %dx%d), device %s, "
                "page-cache budget %s%.0f MiB a rank, direct reads %s\n", j.size,
                j.sc.wall.name, j.sc.wall.cols, j.sc.wall.rows, j.sc.wall.tile_w, j.sc.wall.tile_h,
                renderer_device(j.r), j.a.page_auto ? "(auto) " : "",
                (double)j.page_budget / 1048576, dio);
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
        if (job_steer_session(&j) < 0) {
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
            ok = job_flush_stats(&j) == 0;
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
