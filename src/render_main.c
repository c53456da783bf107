/*
 * brickwall-render - renders a brick store onto a display wall, one MPI rank
 * per set of tiles.
 *
 *   mpirun -np N brickwall-render --store S --wall W --camera C --tf T --out DIR
 *
 * main(): init MPI, parse, open (store, scene, device) with a collective
 * go/no-go, then for each frame render the tiles this rank owns, write them,
 * gather the mosaic and the stats rows, report.
 */
#define _POSIX_C_SOURCE 200809L
#include "args.h"
#include "dist.h"
#include "fetch.h"
#include "image.h"
#include "render.h"
#include "scene.h"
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
    double sampling, ert, lod_error;
    int progressive;
    struct render_clip clip;
    size_t device_mem, ram_mem;
    enum bwcl_bricks bricks;
    float bg[3];
    int empty_skip;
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
        "  --tf TF              ParaView colour-map JSON or preset: grey, ct-bone, rainbow,\n"
        "                       cool-warm (default grey)\n"
        "  --tf-rescale         fit a TF file's range to the data range (presets always fit)\n"
        "  --out DIR            output directory (required)\n"
        "  --frames K           frames; an orbit advances 360/K degrees a frame (default 1)\n"
        "  --max-frames M       render only the first M of the K frames (default all)\n"
        "  --lod-error T        level of detail: each brick at the coarsest level whose voxel\n"
        "                       covers at most T pixels (default 1; 0 = the finest everywhere)\n"
        "  --level L            draw exactly octree level L, 0 = root (instead of --lod-error)\n"
        "  --progressive        also write every refinement pass as\n"
        "                       DIR/tile_c{col}_r{row}_{frame:05d}_p{pass}.png\n"
        "  --clip-box X0,Y0,Z0,X1,Y1,Z1  draw only inside this box (world units)\n"
        "  --clip-plane NX,NY,NZ,D       draw only where NX*x+NY*y+NZ*z+D >= 0 (up to 6)\n"
        "  --sampling F         samples per voxel of the level drawn (default 1)\n"
        "  --ert A              early ray termination opacity (default 1 - q/2 for the\n"
        "                       finest output quantum q: 8-bit PNG 0.99804, 16-bit PNG\n"
        "                       0.9999924, with --exr 0.99976; 1 = off)\n"
        "  --no-empty-skip      draw bricks that are transparent under the TF\n"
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
           O_LOD, O_PROG, O_CLIPBOX, O_CLIPPLANE };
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
        {"help", 0, 0, 'h'}, {0, 0, 0, 0}};
    memset(a, 0, sizeof *a);
    a->wall = "desktop";
    a->camera = "orbit:azimuth=30,elevation=20,distance=1.5";
    a->tf = "grey";
    a->frames = 1;
    a->level = -1;
    a->sampling = 1;
    a->lod_error = 1;
    a->ert = -1;   /* chosen from the outputs below */
    a->device = -1;
    a->device_mem = (size_t)512 << 20;
    a->ram_mem = (size_t)1 << 30;
    a->bricks = BWCL_AUTO;
    a->empty_skip = 1;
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
        case O_NOSKIP: a->empty_skip = 0; break;
        case O_QUIET: a->quiet = 1; break;
        case O_LOD:
            if (args_double(optarg, 0, 1e3, &a->lod_error) < 0)
                return bw_error(BW_EARG, "--lod-error: bad value '%s' (0..1000 pixels)", optarg);
            break;
        case O_PROG: a->progressive = 1; break;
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
    if (a->ert < 0)
        a->ert = render_default_ert(a->png16, a->exr);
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
    struct image **tiles;    /* per tile index; only this rank's are allocated */
    uint8_t *mosaic;         /* rank 0: 8-bit RGBA of the whole wall */
    int mosaic_w, mosaic_h;
    char *rows;              /* stats CSV rows of this rank */
    size_t rows_len;
    /* level of detail (--level not given) */
    int lod;
    struct lod_history hist;
    struct lod_cut cut;
    struct lod_tiles lt;
    double (*tile_rect)[4];
    int *tile_owner;
};

static int open_job(struct job *j)
{
    const struct args *a = &j->a;
    int rc;
    if (!(j->s = store_open(a->store)))
        return -1;
    const struct store_meta *m = store_meta(j->s);
    for (int k = 0; k < m->nshards; k++) {
        char p[4096];
        shard_path(p, sizeof p, a->shard_dir, a->store, j->rank, k);
        if ((rc = store_set_shard_path(j->s, k, p)) < 0)
            return rc;
        if (dist_shard_owner(k, j->size) == j->rank && (rc = store_open_shard(j->s, k)) < 0)
            return rc;
    }
    if ((rc = scene_load(&j->sc, a->wall, a->camera, a->tf, a->frames)) < 0)
        return rc;
    double lo, hi;
    store_value_range(j->s, &lo, &hi);
    scene_fit_tf(&j->sc, lo, hi, a->tf_rescale);
    if ((rc = scene_mkdir_p(a->out)) < 0)
        return rc;
    return 0;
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
    struct brick_source src;
    fetcher_source(j->fetch, &src);
    struct render_opts ro = {a->level, a->sampling, a->ert, a->device_mem, a->bricks,
                             a->device, a->empty_skip};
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
        j->tile_owner = malloc(sizeof *j->tile_owner * (size_t)ntiles);
        if (!j->tile_rect || !j->tile_owner)
            return bw_error(BW_ENOMEM, "no memory");
        for (int t = 0; t < ntiles; t++) {
            int64_t x0, y0;
            wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
            j->tile_rect[t][0] = (double)x0;
            j->tile_rect[t][1] = (double)y0;
            j->tile_rect[t][2] = w->tile_w;
            j->tile_rect[t][3] = w->tile_h;
            j->tile_owner[t] = dist_tile_owner(t, j->size);
        }
        j->lt = (struct lod_tiles){ntiles, j->size, (const double (*)[4])j->tile_rect,
                                   j->tile_owner};
    }
    return renderer_set_tf(j->r, &j->sc.tf);
}

/* The cut of view v for this frame (lod.h), the same on every rank. */
static int build_cut(struct job *j, const struct view *v)
{
    const struct args *a = &j->a;
    struct lod_params lp = {0};
    lp.error_px = a->lod_error;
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
    return lod_cut_build(j->s, v, &lp, &j->hist, &j->cut);
}

static int append_row(struct job *j, const char *row)
{
    size_t n = strlen(row);
    char *p = realloc(j->rows, j->rows_len + n + 1);
    if (!p)
        return bw_error(BW_ENOMEM, "no memory for stats");
    memcpy(p + j->rows_len, row, n + 1);
    j->rows = p;
    j->rows_len += n;
    return 0;
}

/* Renders one pass of frame `frame` on this rank's tiles (pass < 0: the
 * fixed --level), writes them -- the pass files with --progressive, the
 * frame's own names for the final pass -- and appends the stats row. */
static int render_pass(struct job *j, int frame, const struct view *v, int pass, int final)
{
    const struct args *a = &j->a;
    const struct wall *w = &j->sc.wall;
    double t0 = bw_now(), write_s = 0, last_note = 0;
    struct render_stats st = {0};
    struct fetch_stats f0, f1;
    int rc;
    fetcher_get_stats(j->fetch, &f0);
    int ntiles = w->cols * w->rows;
    for (int t = 0; t < ntiles; t++) {
        if (dist_tile_owner(t, j->size) != j->rank)
            continue;
        int col = t % w->cols, row = t / w->cols;
        int64_t x0, y0;
        wall_tile_origin(w, col, row, &x0, &y0);
        struct image *im = j->tiles[t];
        rc = pass < 0 ? renderer_tile(j->r, v, x0, y0, im, &st)
                      : renderer_tile_pass(j->r, v, &j->cut, pass, x0, y0, im->w, im->h, 1, im,
                                           &st);
        if (rc < 0)
            return rc;
        double tw = bw_now();
        char path[4096];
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
        write_s += bw_now() - tw;
        /* a progress line for long frames (rank 0's tiles stand for all) */
        double el = bw_now() - t0;
        if (j->rank == 0 && !a->quiet && el > 5.0 && el - last_note > 5.0) {
            fprintf(stderr, "frame %d: %.0f s, rank 0 finished tile %d of %d\n", frame, el, t + 1,
                    ntiles);
            last_note = el;
        }
    }
    double frame_s = bw_now() - t0;
    fetcher_get_stats(j->fetch, &f1);
    int first = pass <= 0 || !a->progressive;
    char line[1024];
    snprintf(line, sizeof line,
             "%d,%d,%d,%lld,%lld,%lld,%lld,%lld,%llu,%llu,%llu,%llu,%.6f,%llu,%llu,%.6f,"
             "%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.1f,%.1f,%lld,%lld\n",
             frame, j->rank, pass < 0 ? a->level : pass, (long long)st.tiles,
             (long long)st.bricks_visible,
             (long long)st.bricks_drawn, (long long)st.dev_hits, (long long)st.dev_misses,
             (unsigned long long)(f1.ram_hits - f0.ram_hits),
             (unsigned long long)(f1.ram_misses - f0.ram_misses),
             (unsigned long long)(f1.remote_gets - f0.remote_gets),
             (unsigned long long)(f1.remote_bytes - f0.remote_bytes), f1.remote_s - f0.remote_s,
             (unsigned long long)(f1.local_reads - f0.local_reads),
             (unsigned long long)(f1.local_bytes - f0.local_bytes), f1.local_s - f0.local_s,
             st.cull_s, st.fetch_s, st.upload_s, st.kernel_s, st.readback_s, write_s, frame_s,
             peak_rss_mib(), anon_rss_mib(), (long long)(j->lod ? j->cut.coarsened : 0),
             (long long)(j->lod && first ? j->cut.changes : 0));
    if ((rc = append_row(j, line)) < 0)
        return rc;
    if (final) {
        double slowest = j->size > 1 ? dist_max_double(frame_s) : frame_s;
        if (j->rank == 0 && !a->quiet)
            printf("frame %d: %.3f s (slowest rank), rank 0: %lld tiles, %lld bricks drawn, "
                   "%llu remote, %llu local reads\n", frame, slowest, (long long)st.tiles,
                   (long long)st.bricks_drawn,
                   (unsigned long long)(f1.remote_gets - f0.remote_gets),
                   (unsigned long long)(f1.local_reads - f0.local_reads));
    }
    return 0;
}

/* One batch frame: the fixed level, or the cut's passes (all of them with
 * --progressive, else the last only). */
static int render_frame(struct job *j, int frame)
{
    double vlo[3], vhi[3];
    struct view v;
    int rc;
    oct_volume_box(store_layout(j->s), vlo, vhi);
    if ((rc = scene_view(&j->sc, vlo, vhi, frame, &v)) < 0)
        return rc;
    if (!j->lod)
        return render_pass(j, frame, &v, -1, 1);
    if ((rc = build_cut(j, &v)) < 0)
        return rc;
    int last = j->cut.deepest;
    for (int p = j->a.progressive ? 0 : last; p <= last; p++) {
        /* every rank has drawn pass p-1 before anyone publishes pass p */
        if (j->a.progressive && j->size > 1 && p > 0 && (rc = dist_barrier()) < 0)
            return rc;
        if ((rc = render_pass(j, frame, &v, p, p == last)) < 0)
            return rc;
    }
    return 0;
}

/* Rank 0 assembles the wall from every tile, sent as the same 8-bit RGBA the
 * tile PNGs hold (a quarter of the float pixels: 420 MB for LambdaVision). */
static int write_mosaic(struct job *j, int frame)
{
    const struct wall *w = &j->sc.wall;
    int ntiles = w->cols * w->rows, rc = 0;
    size_t row = (size_t)w->tile_w * 4, tile_bytes = row * (size_t)w->tile_h;
    uint8_t *px = malloc(tile_bytes);
    if (!px)
        return bw_error(BW_ENOMEM, "--mosaic: no memory for a tile");
    for (int t = 0; t < ntiles && rc == 0; t++) {
        int owner = dist_tile_owner(t, j->size);
        if (owner == j->rank)
            image_to_rgba8(j->tiles[t], j->a.bg, px);
        if (j->rank != 0 && owner == j->rank)
            rc = dist_send_bytes(0, t, px, tile_bytes);
        else if (j->rank == 0) {
            if (owner != 0)
                rc = dist_recv_bytes(owner, t, px, tile_bytes);
            int64_t x0, y0;
            wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
            if (!j->a.bezels) {
                x0 = (int64_t)(t % w->cols) * w->tile_w;
                y0 = (int64_t)(t / w->cols) * w->tile_h;
            }
            for (int y = 0; y < w->tile_h; y++)
                memcpy(j->mosaic + ((size_t)(y0 + y) * (size_t)j->mosaic_w + (size_t)x0) * 4,
                       px + (size_t)y * row, row);
        }
    }
    free(px);
    if (rc == 0 && j->rank == 0) {
        char path[4096];
        snprintf(path, sizeof path, "%s/wall_%05d.png", j->a.out, frame);
        rc = image_write_png_rgba8(j->mosaic, j->mosaic_w, j->mosaic_h, path);
    }
    return rc;
}

static void close_job(struct job *j)
{
    int ntiles = j->sc.wall.cols * j->sc.wall.rows;
    if (j->tiles)
        for (int t = 0; t < ntiles; t++)
            image_free(j->tiles[t]);
    free(j->tiles);
    free(j->mosaic);
    renderer_destroy(j->r);
    lod_cut_free(&j->cut);
    lod_history_free(&j->hist);
    free(j->tile_rect);
    free(j->tile_owner);
    fetcher_destroy(j->fetch);
    dist_mem_destroy(j->mem);
    scene_free(&j->sc);
    store_close(j->s);
    free(j->rows);
}

static int alloc_images(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    int ntiles = w->cols * w->rows;
    if (!(j->tiles = calloc((size_t)ntiles, sizeof *j->tiles)))
        return bw_error(BW_ENOMEM, "no memory");
    for (int t = 0; t < ntiles; t++)
        if (dist_tile_owner(t, j->size) == j->rank &&
            !(j->tiles[t] = image_new(w->tile_w, w->tile_h)))
            return bw_error(BW_ENOMEM, "no memory for a %dx%d tile", w->tile_w, w->tile_h);
    if (j->a.mosaic && j->rank == 0) {
        int64_t mw = j->a.bezels ? wall_canvas_w(w) : (int64_t)w->cols * w->tile_w;
        int64_t mh = j->a.bezels ? wall_canvas_h(w) : (int64_t)w->rows * w->tile_h;
        if (mw > INT32_MAX || mh > INT32_MAX || mw * mh > ((int64_t)1 << 32) ||
            !(j->mosaic = malloc((size_t)(mw * mh * 4))))
            return bw_error(BW_ENOMEM, "--mosaic: no memory for a %lldx%lld mosaic",
                            (long long)mw, (long long)mh);
        j->mosaic_w = (int)mw;
        j->mosaic_h = (int)mh;
        /* bezels: opaque dark grey */
        for (int64_t i = 0; i < mw * mh; i++) {
            uint8_t *p = j->mosaic + 4 * i;
            p[0] = p[1] = p[2] = 64;
            p[3] = 255;
        }
    }
    return 0;
}

static int write_stats(struct job *j)
{
    char *all = NULL;
    int rc = j->size > 1 ? dist_gather_text(j->rows ? j->rows : "", &all) : 0;
    if (rc < 0 || j->rank != 0)
        return rc;
    FILE *f = fopen(j->a.stats, "w");
    if (!f) {
        free(all);
        return bw_error(BW_EIO, "--stats: %s: cannot create: %s", j->a.stats, strerror(errno));
    }
    fprintf(f, "frame,rank,pass,tiles,bricks_visible,bricks_drawn,dev_hits,dev_misses,ram_hits,"
               "ram_misses,remote_gets,remote_bytes,remote_s,disk_reads,disk_bytes,disk_s,"
               "cull_s,fetch_s,upload_s,kernel_s,readback_s,write_s,frame_s,peak_rss_mib,"
               "anon_rss_mib,lod_coarsened,level_changes\n");
    fputs(j->size > 1 ? all : (j->rows ? j->rows : ""), f);
    free(all);
    if (fclose(f) != 0)
        return bw_error(BW_EIO, "--stats: %s: write failed", j->a.stats);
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
    int ok = open_job(&j) == 0;
    if (ok)
        ok = alloc_images(&j) == 0;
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
    if (ok && j.rank == 0 && !j.a.quiet)
        printf("brickwall-render: %d rank(s), wall %s (%dx%d tiles of %dx%d), device %s\n",
               j.size, j.sc.wall.name, j.sc.wall.cols, j.sc.wall.rows, j.sc.wall.tile_w,
               j.sc.wall.tile_h, renderer_device(j.r));
    double t0 = bw_now();
    int nframes = j.a.max_frames && j.a.max_frames < j.a.frames ? j.a.max_frames : j.a.frames;
    for (int f = 0; ok && f < nframes; f++) {
        ok = render_frame(&j, f) == 0;
        if (ok && j.a.mosaic)
            ok = write_mosaic(&j, f) == 0;
        if (!ok) {
            bw_log("brickwall-render: frame %d: %s", f, bw_errmsg());
            dist_abort(1);
        }
    }
    if (ok && j.a.stats && write_stats(&j) < 0) {
        bw_log("brickwall-render: %s", bw_errmsg());
        ok = 0;
    }
    if (ok && j.rank == 0 && !j.a.quiet)
        printf("brickwall-render: %d frame(s) in %.2f s (%.3f s a frame), tiles in %s\n",
               nframes, bw_now() - t0, (bw_now() - t0) / nframes, j.a.out);
    close_job(&j);
    dist_finalize();
    return ok ? 0 : 1;
}
