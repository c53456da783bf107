/*
 * renderlib.h - what the renderer's cmocka tests share: a scratch
 * directory holding synthetic stores made once per binary, views from orbit
 * or explicit cameras, fitted presets, one-tile renders at a fixed level
 * (render) or of a LOD cut's pass (render_pass), the float64 reference, and
 * image metrics.  Header-only; include after <cmocka.h>.
 */
#ifndef TESTS_RENDERLIB_H
#define TESTS_RENDERLIB_H

#include "camera.h"
#include "fetch.h"
#include "image.h"
#include "lod.h"
#include "prep.h"
#include "refrender.h"
#include "render.h"
#include "store.h"
#include "tf.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char tmpdir[256];

static inline int setup(void **state)
{
    (void)state;
    snprintf(tmpdir, sizeof tmpdir, "/tmp/bw_test_render_XXXXXX");
    return mkdtemp(tmpdir) ? 0 : -1;
}

static inline int teardown(void **state)
{
    (void)state;
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", tmpdir);
    return system(cmd) == 0 ? 0 : -1;
}

/* Opens the store at dir, or makes it first with o (o->out = dir). */
static inline struct store *open_or_prep(const char *dir, struct prep_opts *o, const char *what)
{
    struct store *s = store_open(dir);
    if (s)
        return s;
    o->out = dir;
    struct prep_result r;
    if (prep_store(o, &r) < 0)
        fail_msg("prep %s: %s", what, bw_errmsg());
    if (!(s = store_open(dir)))
        fail_msg("open %s: %s", dir, bw_errmsg());
    return s;
}

/* A store of synthetic spec with brick size B (made once, reused). */
static inline struct store *make_store(const char *spec, int brick)
{
    char dir[512];
    snprintf(dir, sizeof dir, "%s/%s_%d", tmpdir, spec, brick);
    for (char *p = dir + strlen(tmpdir) + 1; *p; p++)
        if (*p == ':' || *p == ',')
            *p = '_';
    struct prep_opts o = {0};
    o.vol.synthetic = spec;
    o.brick = brick;
    o.shards = 3;
    o.replicated_max = 1;   /* root only: the rest comes from shards */
    return open_or_prep(dir, &o, spec);
}

/* A store of the input file path (e.g. the MRI) named name, made once. */
static inline struct store *make_store_file(const char *path, const char *name, int brick)
{
    char dir[512];
    snprintf(dir, sizeof dir, "%s/%s_%d", tmpdir, name, brick);
    struct prep_opts o = {0};
    o.vol.path = path;
    o.brick = brick;
    o.shards = 2;
    return open_or_prep(dir, &o, path);
}

struct cam { const char *name; double az, el, dist; int explicit_cam; double pos[3], focal[3]; };

static inline void make_view(const struct store *s, const struct cam *c, int64_t W, int64_t H,
                      struct view *v)
{
    struct camera cam = {0};
    double lo[3], hi[3];
    oct_volume_box(store_layout(s), lo, hi);
    if (c->explicit_cam) {
        memcpy(cam.position, c->pos, sizeof cam.position);
        memcpy(cam.focal_point, c->focal, sizeof cam.focal_point);
        cam.view_up[2] = 1;
    } else {
        cam.orbit = 1;
        cam.azimuth = c->az;
        cam.elevation = c->el;
        cam.distance = c->dist;
    }
    cam.view_angle = 30;
    assert_int_equal(camera_view(&cam, lo, hi, 0, 1, 0, W, H, v), 0);
}

static inline struct tf the_tf(const struct store *s, const char *preset)
{
    struct tf tf;
    assert_int_equal(tf_parse(preset, &tf), 0);
    double lo, hi;
    store_value_range(s, &lo, &hi);
    tf_rescale(&tf, lo, hi);
    return tf;
}

struct rset { int level; double sampling; double ert; enum bwcl_bricks bricks; int skip; };
/* Classification and jitter (render_opts); NULL where a call takes one:
 * post, no jitter. */
struct rmode { int classify, jitter, preint_n; };

static inline struct render_opts rset_opts(const struct rset *rs, const struct rmode *m,
                                           size_t mem)
{
    struct render_opts o = {.level = rs->level, .sampling = rs->sampling, .ert = rs->ert,
                            .device_mem = mem, .bricks = rs->bricks, .device = -1,
                            .empty_skip = rs->skip};
    if (m) {
        o.classify = m->classify;
        o.jitter = m->jitter;
        o.preint_n = m->preint_n;
    }
    return o;
}

/* One tile at the fixed level of rs, classified and jittered as m says. */
static inline struct image *render_mode(struct store *s, const struct tf *tf,
                                        const struct view *v, int64_t x0, int64_t y0, int w,
                                        int h, const struct rset *rs, const struct rmode *m,
                                        struct render_stats *st_out)
{
    struct fetcher *f = fetcher_create(s, 64u << 20, NULL);
    assert_non_null(f);
    struct brick_source src;
    fetcher_source(f, &src);
    struct render_opts o = rset_opts(rs, m, 64u << 20);
    struct renderer *r = renderer_create(s, &o, &src);
    if (!r)
        fail_msg("renderer_create: %s", bw_errmsg());
    assert_int_equal(renderer_set_tf(r, tf), 0);
    struct image *im = image_new(w, h);
    struct render_stats st = {0};
    if (renderer_tile(r, v, x0, y0, im, &st) < 0)
        fail_msg("renderer_tile: %s", bw_errmsg());
    if (st_out)
        *st_out = st;
    renderer_destroy(r);
    fetcher_destroy(f);
    return im;
}

static inline struct image *render(struct store *s, const struct tf *tf, const struct view *v,
                            int64_t x0, int64_t y0, int w, int h, const struct rset *rs,
                            struct render_stats *st_out)
{
    return render_mode(s, tf, v, x0, y0, w, h, rs, NULL, st_out);
}

static inline struct image *reference(struct store *s, const struct tf *tf, const struct view *v,
                               int64_t x0, int64_t y0, int w, int h, int level)
{
    const struct oct_layout *lay = store_layout(s);
    struct refsrc *src = refsrc_from_store(s, level < 0 ? lay->nlevels - 1 : level);
    assert_non_null(src);
    double s0 = refsrc_s0(src);
    struct image *im = image_new(w, h);
    assert_int_equal(refrender_tile(src, tf, v, x0, y0, w, h, s0, s0 / 16, 0, im->rgba), 0);
    refsrc_free(src);
    return im;
}

static inline double max_abs(const struct image *a, const struct image *b)
{
    struct image_diff d;
    assert_int_equal(image_compare(a, b, &d), 0);
    return d.max_abs;
}

static inline double psnr(const struct image *a, const struct image *b)
{
    struct image_diff d;
    assert_int_equal(image_compare(a, b, &d), 0);
    return d.psnr;
}

static inline double alpha_sum(const struct image *a)
{
    double t = 0;
    for (int i = 0; i < a->w * a->h; i++)
        t += a->rgba[4 * i + 3];
    return t;
}

/* One tile of pass `pass` (< 0: the deepest) of the cut c, built here with
 * parameters lp when build is set; classified and jittered as m says. */
static inline struct image *render_pass_mode(struct store *s, const struct tf *tf,
                                             const struct view *v, int64_t x0, int64_t y0,
                                             int w, int h, const struct rset *rs,
                                             const struct rmode *m,
                                             const struct lod_params *lp, struct lod_cut *c,
                                             int pass, struct render_stats *st_out)
{
    struct fetcher *f = fetcher_create(s, 256u << 20, NULL);
    assert_non_null(f);
    struct brick_source src;
    fetcher_source(f, &src);
    struct render_opts o = rset_opts(rs, m, 256u << 20);
    struct renderer *r = renderer_create(s, &o, &src);
    if (!r)
        fail_msg("renderer_create: %s", bw_errmsg());
    assert_int_equal(renderer_set_tf(r, tf), 0);
    if (lp) {
        struct lod_params q = *lp;
        if (!q.ctf)
            q.ctf = renderer_cull_tf(r);
        assert_int_equal(lod_cut_build(s, v, &q, NULL, c), 0);
    }
    struct image *im = image_new(w, h);
    struct render_stats st = {0};
    if (renderer_tile_pass(r, v, c, pass < 0 ? c->deepest : pass, x0, y0, w, h, 1, im, &st) < 0)
        fail_msg("renderer_tile_pass: %s", bw_errmsg());
    if (st_out)
        *st_out = st;
    renderer_destroy(r);
    fetcher_destroy(f);
    return im;
}

static inline struct image *render_pass(struct store *s, const struct tf *tf, const struct view *v,
                                 int64_t x0, int64_t y0, int w, int h, const struct rset *rs,
                                 const struct lod_params *lp, struct lod_cut *c, int pass,
                                 struct render_stats *st_out)
{
    return render_pass_mode(s, tf, v, x0, y0, w, h, rs, NULL, lp, c, pass, st_out);
}

#endif
