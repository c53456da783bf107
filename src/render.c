/* render.c - cull, fetch, upload, draw, read back one tile; see render.h. */
#include "render.h"
#include "cull.h"
#include "devcache.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Launches queued at most while a stop hook is set (renderer_set_abort). */
#define STOP_QUEUE 2

struct renderer {
    struct store *s;
    struct render_opts o;
    struct brick_source src;
    struct bwcl *cl;
    struct devcache *dc;
    struct tf_table tab;
    struct tf_preint pre;      /* with classify pre */
    struct cull_tf ctf;
    struct cull_list list;
    int64_t *miss, miss_cap;   /* bricks of the tile not on the device */
    int32_t (*rect)[4];        /* per r->list entry: its pixels on the tile, */
    int64_t rect_cap;          /* [i0, i1) x [j0, j1) (keep_visible) */
    int have_tf;
    struct render_clip clip;
    int (*stop)(void *ctx);
    void *stop_ctx;
};

static int ensure_miss_cap(struct renderer *r, int64_t n)
{
    if (n <= r->miss_cap)
        return 0;
    int64_t *p = realloc(r->miss, sizeof *p * (size_t)n);
    if (!p)
        return bw_error(BW_ENOMEM, "renderer: no memory for %lld brick ids", (long long)n);
    r->miss = p;
    r->miss_cap = n;
    return 0;
}

double render_default_ert(int png16, int exr)
{
    double q = png16 ? 1.0 / 65535.0 : 1.0 / 255.0;
    if (exr && ldexp(1.0, -11) < q)
        q = ldexp(1.0, -11);
    return 1.0 - q / 2.0;
}

double render_s0(const struct oct_layout *lay)
{
    return fmin(lay->spacing[0], fmin(lay->spacing[1], lay->spacing[2]));
}

double render_sample_step(const struct oct_layout *lay, int level, double sampling)
{
    double w[3];
    oct_level_voxel_size(lay, level, w);
    return fmin(w[0], fmin(w[1], w[2])) / sampling;
}

struct renderer *renderer_create(struct store *s, const struct render_opts *o,
                                 const struct brick_source *src)
{
    struct renderer *r = calloc(1, sizeof *r);
    if (!r) {
        bw_error(BW_ENOMEM, "renderer: no memory");
        return NULL;
    }
    r->s = s;
    r->o = *o;
    r->src = *src;
    const struct oct_layout *lay = store_layout(s);
    if (r->o.level < 0)
        r->o.level = lay->nlevels - 1;
    if (r->o.level >= lay->nlevels) {
        bw_error(BW_EARG, "--level: %d not in 0..%d (the store has %d levels)", o->level,
                 lay->nlevels - 1, lay->nlevels);
        goto fail;
    }
    if (!(r->o.sampling > 0) || !isfinite(r->o.sampling)) {
        bw_error(BW_EARG, "--sampling: %g must be > 0", o->sampling);
        goto fail;
    }
    if (o->classify != BW_CLASSIFY_POST && o->classify != BW_CLASSIFY_PRE) {
        bw_error(BW_EARG, "--classify: bad value %d (post %d, pre %d)", o->classify,
                 BW_CLASSIFY_POST, BW_CLASSIFY_PRE);
        goto fail;
    }
    if (o->preint_n != 0 && (o->preint_n < 2 || o->preint_n > 4096)) {
        bw_error(BW_EARG, "render_opts.preint_n: %d entries per axis (want 0 or "
                 "2..4096)", o->preint_n);
        goto fail;
    }
    if (o->classify == BW_CLASSIFY_PRE && store_meta(s)->type == BW_RGBA8) {
        /* the table integrates the TF's colour along a segment; a colour
         * store's colour comes from the data, so it does not apply */
        bw_error(BW_EARG, "--classify pre: %s is a colour store (rgba8): its colour "
                 "comes from the data, which pre-integration tables do not hold; "
                 "use --classify post", store_dir(s));
        goto fail;
    }
    struct bwcl_opts co = {o->device, o->bricks, store_meta(s)->type};
    if (!(r->cl = bwcl_create(&co)) || !(r->dc = devcache_create(r->cl, o->device_mem)))
        goto fail;
    /* one block size for every brick, so that blocks are reused for any */
    size_t largest = 0;
    for (int64_t i = 0; i < store_layout(s)->nbricks; i++) {
        const struct store_brick *b = store_brick(s, i);
        if (b && b->size > largest)
            largest = (size_t)b->size;
    }
    devcache_set_block(r->dc, largest);
    return r;
fail:
    renderer_destroy(r);
    return NULL;
}

void renderer_destroy(struct renderer *r)
{
    if (!r)
        return;
    devcache_destroy(r->dc);
    bwcl_destroy(r->cl);
    tf_table_free(&r->tab);
    tf_preint_free(&r->pre);
    cull_tf_free(&r->ctf);
    cull_list_free(&r->list);
    free(r->miss);
    free(r->rect);
    free(r);
}

const char *renderer_device(const struct renderer *r) { return bwcl_device_name(r->cl); }

void renderer_set_abort(struct renderer *r, int (*stop)(void *ctx), void *ctx)
{
    r->stop = stop;
    r->stop_ctx = ctx;
}

void renderer_frame_begin(struct renderer *r) { devcache_frame_begin(r->dc); }

int renderer_set_sampling(struct renderer *r, double sampling)
{
    if (!(sampling > 0) || !isfinite(sampling))
        return bw_error(BW_EARG, "sampling: %g must be > 0", sampling);
    r->o.sampling = sampling;
    return 0;
}

void renderer_set_clip(struct renderer *r, const struct render_clip *c)
{
    if (c)
        r->clip = *c;
    else
        memset(&r->clip, 0, sizeof r->clip);
}

const struct render_clip *renderer_clip(const struct renderer *r) { return &r->clip; }

int renderer_brick_empty(const struct renderer *r, int64_t id)
{
    const struct store_brick *b = store_brick(r->s, id);
    return r->o.empty_skip && r->have_tf && cull_tf_transparent(&r->ctf, b->vmin, b->vmax);
}

const struct cull_tf *renderer_cull_tf(const struct renderer *r)
{
    return r->o.empty_skip && r->have_tf ? &r->ctf : NULL;
}

int renderer_has(const struct renderer *r, int64_t id)
{
    return devcache_contains(r->dc, id);
}

int renderer_set_tf(struct renderer *r, const struct tf *tf)
{
    const struct store_meta *m = store_meta(r->s);
    tf_table_free(&r->tab);
    tf_preint_free(&r->pre);
    cull_tf_free(&r->ctf);
    r->have_tf = 0;
    /* colour: the TF reads a scalar in 0..255, as for u8 data */
    int rc = (m->nodata ? tf_table_build_nodata : tf_table_build)(
        tf, m->type == BW_RGBA8 ? BW_U8 : m->type, m->map_lo, m->map_hi, &r->tab);
    if (rc == 0)
        rc = cull_tf_build(&r->tab, &r->ctf);
    if (rc == 0 && r->o.classify == BW_CLASSIFY_PRE) {
        /* over every value a sample can take: the 1D table's span and the
         * data's, so no segment is clamped short (u8: all 256 values) */
        double lo = 0, hi = 255;
        int n = TF_PREINT_N8;
        if (m->type != BW_U8) {
            double dlo, dhi;
            store_value_range(r->s, &dlo, &dhi);
            dlo = store_from_input(r->s, dlo);
            dhi = store_from_input(r->s, dhi);
            lo = fmin((double)r->tab.lo, fmin(dlo, dhi));
            hi = fmax((double)r->tab.lo + (r->tab.n - 1) / (double)r->tab.scale,
                      fmax(dlo, dhi));
            n = r->o.preint_n ? r->o.preint_n : TF_PREINT_N16;
        }
        rc = tf_preint_build(&r->tab, lo, hi, n, &r->pre);
        if (rc == 0)
            rc = bwcl_set_preint(r->cl, &r->pre);
    } else if (rc == 0) {
        rc = bwcl_set_tf(r->cl, &r->tab);
    }
    r->have_tf = rc == 0;
    return rc;
}

static void set_view_params(bw_brick_params *p, const struct view *v, const struct renderer *r,
                            int64_t x0, int64_t y0, int w, int h, int step)
{
    memset(p, 0, sizeof *p);
    for (int a = 0; a < 3; a++) {
        p->eye[a] = (float)v->eye[a];
        p->dir[a] = (float)v->dir[a];
        p->right[a] = (float)v->right[a];
        p->up[a] = (float)v->up[a];
    }
    double T = v->tan_half, A = v->aspect;
    p->ndc_sx = (float)(2.0 * A * T / (double)v->canvas_w);
    p->ndc_ax = (float)(A * T);
    p->ndc_sy = (float)(2.0 * T / (double)v->canvas_h);
    p->ndc_ay = (float)T;
    p->ert = (float)r->o.ert;
    p->classify = r->o.classify;
    store_scalar_weights(store_get_scalar(r->s), p->scalar_w);
    if (r->o.classify == BW_CLASSIFY_PRE) {
        p->tf_lo = r->pre.lo;
        p->tf_scale = r->pre.scale;
        p->tf_n = r->pre.n;
    } else {
        p->tf_lo = r->tab.lo;
        p->tf_scale = r->tab.scale;
        p->tf_n = r->tab.n;
    }
    p->tile_x0 = (int32_t)x0;
    p->tile_y0 = (int32_t)y0;
    p->tile_w = w;
    p->tile_h = h;
    p->pixel_step = step > 1 ? (float)step : 0.0f;
    p->nclip = r->clip.nplanes;
    for (int c = 0; c < r->clip.nplanes; c++)
        for (int k = 0; k < 4; k++)
            p->clip[c][k] = (float)r->clip.planes[c][k];
}

/* The brick's box (owner box, or its LOD region) clipped by the clip box;
 * 0 when nothing is left. */
static int brick_box(const struct renderer *r, int64_t id, int lod, double lo[3], double hi[3])
{
    const struct oct_layout *lay = store_layout(r->s);
    if (lod)
        lod_region(lay, id, lo, hi);
    else
        oct_owner_box(lay, id, lo, hi);
    int ok = 1;
    for (int a = 0; a < 3; a++) {
        if (r->clip.box) {
            lo[a] = fmax(lo[a], r->clip.lo[a]);
            hi[a] = fmin(hi[a], r->clip.hi[a]);
        }
        ok &= lo[a] < hi[a];
    }
    return ok;
}

/* The faces of box [lo, hi) on the boundary of what is drawn (the volume
 * box, clipped by the clip box), as kernels/shared.h's outer bits: a ray
 * leaving the box there leaves for good. */
static int outer_faces(const struct renderer *r, const double lo[3], const double hi[3])
{
    double vlo[3], vhi[3];
    oct_volume_box(store_layout(r->s), vlo, vhi);
    int bits = 0;
    for (int a = 0; a < 3; a++) {
        double olo = r->clip.box ? fmax(vlo[a], r->clip.lo[a]) : vlo[a];
        double ohi = r->clip.box ? fmin(vhi[a], r->clip.hi[a]) : vhi[a];
        if (lo[a] <= olo)
            bits |= 1 << (2 * a);
        if (hi[a] >= ohi)
            bits |= 2 << (2 * a);
    }
    return bits;
}

/* Brick parameters: the box it draws, its voxels, and (lod) the nested
 * lattice of its level (kernels/shared.h). */
static void set_brick_params(bw_brick_params *p, const struct renderer *r, int64_t id, int lod)
{
    const struct oct_layout *lay = store_layout(r->s);
    int l;
    int64_t g[3], v0[3], n[3];
    double lo[3], hi[3], w[3], vlo[3], vhi[3];
    oct_brick_coords(lay, id, &l, g);
    oct_brick_voxels(lay, l, g, v0, n);
    brick_box(r, id, lod, lo, hi);
    oct_level_voxel_size(lay, l, w);
    oct_volume_box(lay, vlo, vhi);
    for (int a = 0; a < 3; a++) {
        double origin = ((double)v0[a] + 0.5) * w[a];
        p->owner_lo[a] = (float)lo[a];
        p->owner_hi[a] = (float)hi[a];
        p->origin[a] = (float)origin;
        p->inv_voxel[a] = (float)(1.0 / w[a]);
        p->dims[a] = (int32_t)n[a];
        /* a LOD region may start before the first voxel centre (lod.h):
         * extrapolate there, except at the volume's own faces (clamped) */
        double u = (lo[a] - origin) / w[a];
        p->u_lo[a] = lod && lo[a] > vlo[a] && u < 0 ? (float)fmax(u, -0.5) : 0.0f;
    }
    p->outer = outer_faces(r, lo, hi);
    double s0 = r->o.opacity_unit > 0 ? r->o.opacity_unit : render_s0(lay);
    if (lod) {
        int ks = lod_level_stride(lay, l);
        double dz = render_sample_step(lay, lay->nlevels - 1, r->o.sampling) * ks;
        p->kstride = ks;
        p->dz = (float)dz;
        p->ratio_scale = (float)(dz / s0);
        p->jitter = r->o.jitter ? (float)(dz / ks) : 0.0f;
    } else {
        double dz = render_sample_step(lay, r->o.level, r->o.sampling);
        p->kstride = 1;
        p->dz = (float)dz;
        p->ratio_scale = (float)(dz / s0);
        p->jitter = r->o.jitter ? (float)dz : 0.0f;
    }
}

/* A damaged brick id drawn from its ancestor anc: anc's voxels, origin and
 * lattice over id's box.  id's box lies inside anc's data (data boxes and
 * LOD regions nest), so u_lo is recomputed for anc's grid against that box
 * as set_brick_params() does; a sample may then fall anywhere in anc. */
static void set_stand_in_params(bw_brick_params *p, const struct renderer *r, int64_t id,
                                int64_t anc, int lod)
{
    const struct oct_layout *lay = store_layout(r->s);
    int l;
    int64_t g[3], v0[3], n[3];
    double lo[3], hi[3], w[3], vlo[3], vhi[3];
    set_brick_params(p, r, anc, lod);
    brick_box(r, id, lod, lo, hi);
    oct_brick_coords(lay, anc, &l, g);
    oct_brick_voxels(lay, l, g, v0, n);
    oct_level_voxel_size(lay, l, w);
    oct_volume_box(lay, vlo, vhi);
    for (int a = 0; a < 3; a++) {
        double u = (lo[a] - ((double)v0[a] + 0.5) * w[a]) / w[a];
        p->owner_lo[a] = (float)lo[a];
        p->owner_hi[a] = (float)hi[a];
        p->u_lo[a] = lod && lo[a] > vlo[a] && u < 0 ? (float)fmax(u, -0.5) : 0.0f;
    }
    p->outer = outer_faces(r, lo, hi);
}

/* The brick-local sample frame (kernels/shared.h) of a launch drawing the
 * voxels of brick data over p's rectangle, in double from the view: its
 * grid and the step of its lattice as set_brick_params() gives them. */
static void set_frame(bw_brick_params *p, const struct renderer *r, const struct view *v,
                      int64_t data, int lod)
{
    const struct oct_layout *lay = store_layout(r->s);
    int l;
    int64_t g[3], v0[3], n[3];
    double w[3], origin[3];
    oct_brick_coords(lay, data, &l, g);
    oct_brick_voxels(lay, l, g, v0, n);
    oct_level_voxel_size(lay, l, w);
    struct bwcl_camera c;
    for (int a = 0; a < 3; a++) {
        origin[a] = ((double)v0[a] + 0.5) * w[a];
        c.eye[a] = v->eye[a];
        c.dir[a] = v->dir[a];
        c.right[a] = v->right[a];
        c.up[a] = v->up[a];
    }
    double T = v->tan_half, A = v->aspect;
    c.ndc_sx = 2.0 * A * T / (double)v->canvas_w;
    c.ndc_ax = A * T;
    c.ndc_sy = 2.0 * T / (double)v->canvas_h;
    c.ndc_ay = T;
    double dz = lod ? render_sample_step(lay, lay->nlevels - 1, r->o.sampling) *
                          lod_level_stride(lay, l)
                    : render_sample_step(lay, r->o.level, r->o.sampling);
    bwcl_set_frame(p, &c, origin, w, dz);
}

/* Draws the bricks of r->list (front to back, each with its non-empty
 * rectangle r->rect on the tile, from keep_visible) into out. */
static int draw_list(struct renderer *r, const struct view *v, int lod, int64_t x0, int64_t y0,
                     int step, struct image *out, struct render_stats *st)
{
    int ow = out->w, oh = out->h, rc;
    st->tiles++;
    st->bricks_visible += r->list.n;
    if ((rc = bwcl_tile_begin(r->cl, ow, oh)) < 0)
        return rc;
    bw_brick_params p;
    set_view_params(&p, v, r, x0, y0, ow, oh, step);
    /* the ones not on the device are announced so their fetches overlap */
    if (r->src.prefetch) {
        int64_t nmiss = 0;
        if ((rc = ensure_miss_cap(r, r->list.n)) < 0)
            return rc;
        for (int64_t i = 0; i < r->list.n; i++)
            if (!devcache_contains(r->dc, r->list.ids[i]))
                r->miss[nmiss++] = r->list.ids[i];
        r->src.prefetch(r->src.ctx, r->miss, nmiss);
    }

    struct devcache_stats before, after;
    devcache_get_stats(r->dc, &before);
    double fetch = 0, draw_start = bw_now();
    for (int64_t i = 0; i < r->list.n; i++) {
        int64_t id = r->list.ids[i];
        int i0 = r->rect[i][0], j0 = r->rect[i][1], i1 = r->rect[i][2], j1 = r->rect[i][3];
        if (r->stop && r->stop(r->stop_ctx)) {
            if ((rc = bwcl_finish(r->cl)) < 0)
                return rc;
            return RENDER_ABORTED;
        }
        set_brick_params(&p, r, id, lod);
        /* full-density pixels [i0, i1) are coarse pixels [i0/step, ceil(i1/step)) */
        p.rect_x0 = i0 / step;
        p.rect_y0 = j0 / step;
        p.rect_w = (i1 + step - 1) / step - p.rect_x0;
        p.rect_h = (j1 + step - 1) / step - p.rect_y0;
        const struct devbrick *db;
        /* data: the brick whose voxels are drawn -- id, or for a damaged id
         * (the source's stand_in(), which reported it) its nearest intact
         * ancestor over id's box; none: id's region stays empty */
        int64_t data = id;
        const void *payload = NULL;
        if (!devcache_contains(r->dc, id)) {
            double f0 = bw_now();
            rc = 0;
            if (!(payload = r->src.acquire(r->src.ctx, id))) {
                rc = r->src.stand_in ? r->src.stand_in(r->src.ctx, id, &data) : -BW_EIO;
                if (rc == 0 && data >= 0) {
                    set_stand_in_params(&p, r, id, data, lod);
                    if (!devcache_contains(r->dc, data) &&
                        !(payload = r->src.acquire(r->src.ctx, data)))
                        rc = -BW_EIO;
                }
            }
            fetch += bw_now() - f0;
            if (rc < 0)
                return rc;
            if (data < 0)
                continue;
        } else {
            const struct store_brick *sb = store_brick(r->s, id);
            st->dev_hit_bytes += sb ? (int64_t)sb->size : 0;
        }
        set_frame(&p, r, v, data, lod);
        rc = devcache_get(r->dc, data, p.dims, payload, &db);
        if (payload)
            r->src.release(r->src.ctx, data);
        if (rc < 0)
            return rc;
        if ((rc = bwcl_draw(r->cl, db, &p)) < 0)
            return rc;
        st->bricks_drawn++;
        /* with a stop hook, at most STOP_QUEUE launches wait in the queue,
         * so a stop lands within that many brick launches */
        if (r->stop && st->bricks_drawn % STOP_QUEUE == 0 && (rc = bwcl_finish(r->cl)) < 0)
            return rc;
        if (r->src.poll)
            r->src.poll(r->src.ctx);
    }
    if ((rc = bwcl_finish(r->cl)) < 0)
        return rc;
    double t2 = bw_now();
    if ((rc = bwcl_tile_read(r->cl, out->rgba)) < 0)
        return rc;
    double t3 = bw_now();
    devcache_get_stats(r->dc, &after);
    double upload = after.upload_seconds - before.upload_seconds;
    st->fetch_s += fetch;
    st->upload_s += upload;
    /* launches are asynchronous: the kernel time is the draw loop without
     * fetch and upload, plus the wait for the queue to drain */
    st->kernel_s += (t2 - draw_start) - fetch - upload;
    st->readback_s += t3 - t2;
    st->dev_hits += (int64_t)(after.hits - before.hits);
    st->dev_misses += (int64_t)(after.misses - before.misses);
    st->bytes_uploaded += (int64_t)(after.bytes_uploaded - before.bytes_uploaded);
    return 0;
}

/* Keeps the bricks of r->list whose (clipped) box covers some pixel of the
 * tile, and their pixel rectangles (r->rect) for draw_list.  0 or
 * -BW_ENOMEM. */
static int keep_visible(struct renderer *r, const struct view *v, int lod, int64_t x0,
                        int64_t y0, int w, int h)
{
    if (r->list.n > r->rect_cap) {
        int32_t (*q)[4] = realloc(r->rect, sizeof *q * (size_t)r->list.n);
        if (!q)
            return bw_error(BW_ENOMEM, "renderer: no memory for %lld brick rectangles",
                            (long long)r->list.n);
        r->rect = q;
        r->rect_cap = r->list.n;
    }
    int64_t ndraw = 0;
    for (int64_t i = 0; i < r->list.n; i++) {
        int64_t id = r->list.ids[i];
        int i0, j0, i1, j1;
        double lo[3], hi[3];
        if (!brick_box(r, id, lod, lo, hi))
            continue;
        cull_box_rect(v, lo, hi, (double)x0, (double)y0, w, h, &i0, &j0, &i1, &j1);
        if (i1 <= i0 || j1 <= j0)
            continue;
        r->rect[ndraw][0] = i0;
        r->rect[ndraw][1] = j0;
        r->rect[ndraw][2] = i1;
        r->rect[ndraw][3] = j1;
        r->list.ids[ndraw++] = id;
    }
    r->list.n = ndraw;
    return 0;
}

/* The bricks of the fixed level that tile (x0, y0, w, h) draws, into
 * r->list and r->rect. */
static int select_level(struct renderer *r, const struct view *v, int64_t x0, int64_t y0, int w,
                        int h)
{
    int rc = cull_tile(r->s, v, (double)x0, (double)y0, w, h, r->o.level,
                       r->o.empty_skip ? &r->ctf : NULL, &r->list);
    if (rc < 0)
        return rc;
    return keep_visible(r, v, 0, x0, y0, w, h);
}

int renderer_tile(struct renderer *r, const struct view *v, int64_t x0, int64_t y0,
                  struct image *out, struct render_stats *st)
{
    if (!r->have_tf)
        return bw_error(BW_EARG, "renderer: no transfer function set");
    double t0 = bw_now();
    int rc = select_level(r, v, x0, y0, out->w, out->h);
    if (rc < 0)
        return rc;
    st->cull_s += bw_now() - t0;
    return draw_list(r, v, 0, x0, y0, 1, out, st);
}


/* The bricks of cut c's pass that tile (x0, y0, w, h) draws, into r->list
 * and r->rect. */
static int select_pass(struct renderer *r, const struct view *v, const struct lod_cut *c,
                       int pass, int64_t x0, int64_t y0, int w, int h)
{
    const struct oct_layout *lay = store_layout(r->s);
    double planes[6][4];
    cull_tile_frustum(lay, v, (double)x0, (double)y0, w, h, planes);
    r->list.n = 0;
    r->list.visited = r->list.culled_frustum = r->list.culled_empty = 0;
    int rc = 0;
    for (int64_t i = 0; i < c->n && rc == 0; i++) {
        if (!lod_in_pass(c, i, pass))
            continue;
        int64_t id = c->nodes[i].id;
        double lo[3], hi[3];
        r->list.visited++;
        lod_region(lay, id, lo, hi);
        if (frustum_culls_box((const double (*)[4])planes, lo, hi)) {
            r->list.culled_frustum++;
            continue;
        }
        if (renderer_brick_empty(r, id)) {
            r->list.culled_empty++;
            continue;
        }
        rc = cull_list_push(&r->list, id);
    }
    if (rc < 0)
        return rc;
    return keep_visible(r, v, 1, x0, y0, w, h);
}

int renderer_tile_pass(struct renderer *r, const struct view *v, const struct lod_cut *c,
                       int pass, int64_t x0, int64_t y0, int w, int h, int step,
                       struct image *out, struct render_stats *st)
{
    if (!r->have_tf)
        return bw_error(BW_EARG, "renderer: no transfer function set");
    if (step < 1 || out->w != (w + step - 1) / step || out->h != (h + step - 1) / step)
        return bw_error(BW_EARG, "renderer: a %dx%d tile at step %d needs a %dx%d image, not %dx%d",
                        w, h, step, (w + step - 1) / step, (h + step - 1) / step, out->w, out->h);
    double t0 = bw_now();
    int rc = select_pass(r, v, c, pass, x0, y0, w, h);
    if (rc < 0)
        return rc;
    st->cull_s += bw_now() - t0;
    return draw_list(r, v, 1, x0, y0, step, out, st);
}

int renderer_tile_bricks(struct renderer *r, const struct view *v, const struct lod_cut *c,
                         int pass, int64_t x0, int64_t y0, int w, int h, struct cull_list *out)
{
    if (!r->have_tf)
        return bw_error(BW_EARG, "renderer: no transfer function set");
    int rc = c ? select_pass(r, v, c, pass, x0, y0, w, h) : select_level(r, v, x0, y0, w, h);
    if (rc < 0)
        return rc;
    out->n = 0;
    for (int64_t i = 0; i < r->list.n && rc == 0; i++)
        rc = cull_list_push(out, r->list.ids[i]);
    return rc;
}
