/*
 * model_probe.c - the measurements perf/model.sh feeds the cost model with
 * that need the project's library: cold disk reads, uploads to the device,
 * and the work a frame does (samples and brick launches per rank, counted
 * from the geometry, not timed).
 *
 *   model_probe drop FILE...
 *       posix_fadvise(POSIX_FADV_DONTNEED) on each file: its clean pages
 *       leave the page cache, so the next read comes from the disk.
 *   model_probe disk STORE seq|random [LEVEL]
 *       drops every shard of STORE, then reads every sharded brick of LEVEL
 *       (default the finest) with store_read_brick (pread and CRC, as the
 *       renderer's fetcher does): in id order (seq: the order of the file,
 *       read-ahead helps) or in a fixed pseudo-random order (random: what a
 *       front-to-back walk over a Morton-ordered shard looks like to the
 *       disk).  prints "disk ORDER bricks N bytes B seconds S"
 *   model_probe upload STORE buffer|image [MAXBYTES]
 *       reads bricks of the finest level into memory (at most MAXBYTES,
 *       default 256 MiB), then uploads each once through the device cache
 *       (devcache_get on a cache that holds them all) and waits for the
 *       queue.  prints "upload MODE bricks N bytes B seconds S"
 *   model_probe samples STORE WALL CAMERA TF FRAME FRAMES LOD_ERROR SAMPLING RANKS
 *       the cut brickwall-render builds for frame FRAME of FRAMES at
 *       --lod-error LOD_ERROR (no budget rule: run the renderer with budgets
 *       above the cut), bricks transparent under TF dropped as the renderer
 *       drops them; for each rank's tiles (tile t belongs to rank t mod
 *       RANKS) and each leaf whose region meets the tile: the pixels of its
 *       screen rectangle whose ray crosses the region, and the samples of
 *       the leaf's lattice (lod_level_stride times the finest step, the
 *       half-open depth interval of the kernel) on those rays -- exactly the
 *       samples the kernel takes with early termination off.
 *       prints per rank "rank R tiles T pixels P samples S launches L
 *       leaves K bytes B" (launches: tile-leaf pairs with a non-empty
 *       rectangle, the stats' bricks_drawn; leaves and bytes: distinct
 *       leaves the rank's tiles need and their payload bytes)
 *
 * Exit 0, 1 on a failure (message on stderr), 2 on bad usage.
 */
#define _POSIX_C_SOURCE 200809L
#include "camera.h"
#include "cl.h"
#include "cull.h"
#include "devcache.h"
#include "lod.h"
#include "octree.h"
#include "render.h"
#include "scene.h"
#include "store.h"
#include "tf.h"

#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static int fail(const char *what)
{
    fprintf(stderr, "model_probe: %s: %s\n", what, bw_errmsg());
    return 1;
}

static int drop_file(const char *path)
{
    int fd = open(path, O_RDONLY);
    if (fd < 0) {
        perror(path);
        return -1;
    }
    int rc = posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED);
    close(fd);
    if (rc != 0) {
        fprintf(stderr, "model_probe: %s: posix_fadvise: %s\n", path, strerror(rc));
        return -1;
    }
    return 0;
}

static int cmd_drop(int argc, char **argv)
{
    int rc = 0;
    for (int i = 0; i < argc; i++)
        rc |= drop_file(argv[i]) < 0;
    return rc;
}

/* Drops the page cache of every shard file of s. */
static int drop_shards(struct store *s)
{
    const struct oct_layout *lay = store_layout(s);
    char *done = calloc((size_t)store_meta(s)->nshards, 1);
    if (!done)
        return -1;
    int rc = 0;
    for (int64_t id = 0; id < lay->nbricks && rc == 0; id++) {
        const struct store_brick *b = store_brick(s, id);
        if (b->shard == STORE_REPLICATED || done[b->shard])
            continue;
        done[b->shard] = 1;
        const char *path = store_brick_file(s, id);
        rc = path ? drop_file(path) : -1;
    }
    free(done);
    return rc;
}

static int cmd_disk(int argc, char **argv)
{
    if (argc < 2 || argc > 3 || (strcmp(argv[1], "seq") && strcmp(argv[1], "random")))
        return 2;
    struct store *s = store_open(argv[0]);
    if (!s)
        return fail(argv[0]);
    const struct oct_layout *lay = store_layout(s);
    int level = argc > 2 ? atoi(argv[2]) : lay->nlevels - 1;
    if (level < 0 || level >= lay->nlevels) {
        fprintf(stderr, "model_probe: level %d outside [0, %d]\n", level, lay->nlevels - 1);
        store_close(s);
        return 2;
    }
    int64_t count = lay->level[level].count;
    size_t cap = oct_brick_bytes(lay, lay->level[level].first, (int)bw_type_size(store_meta(s)->type));
    void *buf = malloc(cap);
    int64_t *order = malloc(sizeof *order * (size_t)count);
    int rc = buf && order && drop_shards(s) == 0 ? 0 : 1;
    for (int64_t i = 0; order && i < count; i++)
        order[i] = i;
    uint64_t x = 0x9E3779B97F4A7C15u;   /* xorshift64: the same order every run */
    for (int64_t i = count - 1; order && !strcmp(argv[1], "random") && i > 0; i--) {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        int64_t j = (int64_t)(x % (uint64_t)(i + 1)), t = order[i];
        order[i] = order[j];
        order[j] = t;
    }
    uint64_t n = 0, bytes = 0;
    double t0 = bw_now();
    for (int64_t i = 0; rc == 0 && i < count; i++) {
        int64_t id = lay->level[level].first + order[i];
        const struct store_brick *b = store_brick(s, id);
        if (b->shard == STORE_REPLICATED)
            continue;
        if (store_read_brick(s, id, buf, cap) < 0)
            rc = fail("store_read_brick");
        n++;
        bytes += b->size;
    }
    double dt = bw_now() - t0;
    if (rc == 0)
        printf("disk %s bricks %llu bytes %llu seconds %.6f\n", argv[1], (unsigned long long)n,
               (unsigned long long)bytes, dt);
    free(order);
    free(buf);
    store_close(s);
    return rc;
}

static int cmd_upload(int argc, char **argv)
{
    if (argc < 2 || argc > 3)
        return 2;
    enum bwcl_bricks mode;
    if (!strcmp(argv[1], "buffer"))
        mode = BWCL_BUFFER;
    else if (!strcmp(argv[1], "image"))
        mode = BWCL_IMAGE;
    else
        return 2;
    size_t max = argc > 2 ? (size_t)strtoull(argv[2], NULL, 10) : (size_t)256 << 20;
    struct store *s = store_open(argv[0]);
    if (!s)
        return fail(argv[0]);
    const struct oct_layout *lay = store_layout(s);
    const struct store_meta *m = store_meta(s);
    int fin = lay->nlevels - 1, vs = (int)bw_type_size(m->type);
    int64_t count = lay->level[fin].count;
    void **pay = calloc((size_t)count, sizeof *pay);
    struct bwcl_opts o = {-1, mode, m->type};
    struct bwcl *cl = NULL;
    struct devcache *dc = NULL;
    int rc = pay ? 0 : 1;
    int64_t n = 0;
    size_t bytes = 0;
    /* the payloads first, so that only the uploads are timed */
    for (; rc == 0 && n < count; n++) {
        int64_t id = lay->level[fin].first + n;
        size_t sz = oct_brick_bytes(lay, id, vs);
        if (bytes + sz > max)
            break;
        if (!(pay[n] = malloc(sz)))
            rc = 1;
        else if (store_read_brick(s, id, pay[n], sz) < 0)
            rc = fail("store_read_brick");
        bytes += sz;
    }
    if (rc == 0 && !(cl = bwcl_create(&o)))
        rc = fail("bwcl_create");
    if (rc == 0 && !(dc = devcache_create(cl, bytes + ((size_t)1 << 20))))
        rc = fail("devcache_create");
    double t0 = bw_now();
    for (int64_t i = 0; rc == 0 && i < n; i++) {
        int64_t id = lay->level[fin].first + i, g[3], v0[3], nv[3];
        int lv;
        oct_brick_coords(lay, id, &lv, g);
        oct_brick_voxels(lay, lv, g, v0, nv);
        int32_t dims[3] = {(int32_t)nv[0], (int32_t)nv[1], (int32_t)nv[2]};
        const struct devbrick *db;
        if (devcache_get(dc, id, dims, pay[i], &db) < 0)
            rc = fail("devcache_get");
    }
    if (rc == 0 && bwcl_finish(cl) < 0)
        rc = fail("bwcl_finish");
    double dt = bw_now() - t0;
    if (rc == 0)
        printf("upload %s bricks %lld bytes %zu seconds %.6f\n", argv[1], (long long)n, bytes, dt);
    devcache_destroy(dc);
    bwcl_destroy(cl);
    for (int64_t i = 0; pay && i < n; i++)
        free(pay[i]);
    free(pay);
    store_close(s);
    return rc;
}

/* Samples of lattice k*dz (half-open [tin, tout)) on the ray through canvas
 * point (x, y) inside box [lo, hi]; 0 when the ray misses it. */
static int64_t ray_samples(const struct view *v, double x, double y, const double lo[3],
                           const double hi[3], double dz)
{
    double d[3], t0 = 0.0, t1 = INFINITY;
    view_ray(v, x, y, d);
    for (int a = 0; a < 3; a++) {
        if (d[a] == 0.0) {
            if (v->eye[a] < lo[a] || v->eye[a] >= hi[a])
                return 0;
            continue;
        }
        double u = (lo[a] - v->eye[a]) / d[a], w = (hi[a] - v->eye[a]) / d[a];
        t0 = fmax(t0, fmin(u, w));
        t1 = fmin(t1, fmax(u, w));
    }
    if (!(t1 > t0))
        return 0;
    return (int64_t)ceil(t1 / dz) - (int64_t)ceil(t0 / dz);
}

static int cmd_samples(int argc, char **argv)
{
    if (argc != 9)
        return 2;
    int frame = atoi(argv[4]), frames = atoi(argv[5]), ranks = atoi(argv[8]);
    double T = atof(argv[6]), sampling = atof(argv[7]);
    if (frames < 1 || frame < 0 || ranks < 1 || !(T >= 0) || !(sampling > 0))
        return 2;
    struct store *s = store_open(argv[0]);
    struct scene sc;
    if (!s)
        return fail(argv[0]);
    if (scene_load(&sc, argv[1], argv[2], argv[3], frames) < 0) {
        store_close(s);
        return fail("scene");
    }
    const struct oct_layout *lay = store_layout(s);
    const struct store_meta *m = store_meta(s);
    double vlo, vhi, blo[3], bhi[3];
    store_value_range(s, &vlo, &vhi);
    scene_fit_tf(&sc, vlo, vhi, 0, m->input_type, NULL);
    oct_volume_box(lay, blo, bhi);
    struct tf_table tab = {0};
    struct cull_tf ctf = {0};
    struct view v;
    struct lod_cut cut = {0};
    int rc = 0;
    if (tf_table_build(&sc.tf, m->type, m->map_lo, m->map_hi, &tab) < 0 ||
        cull_tf_build(&tab, &ctf) < 0 || scene_view(&sc, blo, bhi, frame, &v) < 0)
        rc = fail("scene");
    struct lod_params lp = {0};
    lp.error_px = T;
    lp.hysteresis = 0.1;
    lp.max_level = -1;
    lp.ctf = &ctf;
    if (rc == 0 && lod_cut_build(s, &v, &lp, NULL, &cut) < 0)
        rc = fail("lod_cut_build");
    char *need = rc == 0 ? calloc((size_t)(cut.n ? cut.n : 1), 1) : NULL;
    if (rc == 0 && !need)
        rc = 1;
    const double dz0 = render_sample_step(lay, lay->nlevels - 1, sampling);
    const struct wall *w = &sc.wall;
    int vs = (int)bw_type_size(m->type);
    for (int r = 0; rc == 0 && r < ranks; r++) {
        int64_t tiles = 0, pixels = 0, samples = 0, launches = 0, leaves = 0;
        uint64_t bytes = 0;
        memset(need, 0, (size_t)cut.n);
        for (int t = r; t < w->cols * w->rows; t += ranks) {
            int64_t x0, y0;
            wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
            tiles++;
            pixels += (int64_t)w->tile_w * w->tile_h;
            for (int64_t i = 0; i < cut.n; i++) {
                const struct lod_node *nd = &cut.nodes[i];
                const struct store_brick *b = store_brick(s, nd->id);
                if (nd->state != LOD_LEAF || cull_tf_transparent(&ctf, b->vmin, b->vmax))
                    continue;
                double lo[3], hi[3];
                int i0, j0, i1, j1;
                lod_region(lay, nd->id, lo, hi);
                cull_box_rect(&v, lo, hi, (double)x0, (double)y0, w->tile_w, w->tile_h, &i0, &j0,
                              &i1, &j1);
                if (i1 <= i0 || j1 <= j0)
                    continue;
                double dz = dz0 * lod_level_stride(lay, nd->level);
                int64_t hit = 0;
                for (int j = j0; j < j1; j++)
                    for (int k = i0; k < i1; k++) {
                        int64_t n = ray_samples(&v, (double)x0 + k + 0.5, (double)y0 + j + 0.5,
                                                lo, hi, dz);
                        samples += n;
                        hit += n > 0;
                    }
                launches++;
                if (hit && !need[i]) {
                    need[i] = 1;
                    leaves++;
                    bytes += oct_brick_bytes(lay, nd->id, vs);
                }
            }
        }
        printf("rank %d tiles %lld pixels %lld samples %lld launches %lld leaves %lld bytes %llu\n",
               r, (long long)tiles, (long long)pixels, (long long)samples, (long long)launches,
               (long long)leaves, (unsigned long long)bytes);
    }
    free(need);
    lod_cut_free(&cut);
    cull_tf_free(&ctf);
    tf_table_free(&tab);
    scene_free(&sc);
    store_close(s);
    return rc;
}

int main(int argc, char **argv)
{
    int rc = 2;
    if (argc >= 2 && !strcmp(argv[1], "drop"))
        rc = cmd_drop(argc - 2, argv + 2);
    else if (argc >= 2 && !strcmp(argv[1], "disk"))
        rc = cmd_disk(argc - 2, argv + 2);
    else if (argc >= 2 && !strcmp(argv[1], "upload"))
        rc = cmd_upload(argc - 2, argv + 2);
    else if (argc >= 2 && !strcmp(argv[1], "samples"))
        rc = cmd_samples(argc - 2, argv + 2);
    if (rc == 2)
        fprintf(stderr, "usage: model_probe drop FILE... | disk STORE seq|random [LEVEL] | upload STORE "
                        "buffer|image [MAXBYTES] | samples STORE WALL CAMERA TF FRAME FRAMES "
                        "LOD_ERROR SAMPLING RANKS\n");
    return rc;
}
