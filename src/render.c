/* render.c - cull, fetch, upload, draw, read back one tile; see render.h. */
#include "render.h"
#include "cull.h"
#include "devcache.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

struct renderer {
    struct store *s;
    struct render_opts o;
    struct brick_source src;
    struct bwcl *cl;
    struct devcache *dc;
    struct tf_table tab;
    struct cull_tf ctf;
    struct cull_list list;
    int64_t *miss, miss_cap;   /* bricks of the tile not on the device */
    int have_tf;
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
    struct bwcl_opts co = {o->device, o->bricks, store_meta(s)->type};
    if (!(r->cl = bwcl_create(&co)) || !(r->dc = devcache_create(r->cl, o->device_mem)))
        goto fail;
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
    cull_tf_free(&r->ctf);
    cull_list_free(&r->list);
    free(r->miss);
    free(r);
}

const char *renderer_device(const struct renderer *r) { return bwcl_device_name(r->cl); }

int renderer_set_tf(struct renderer *r, const struct tf *tf)
{
    const struct store_meta *m = store_meta(r->s);
    tf_table_free(&r->tab);
    cull_tf_free(&r->ctf);
    r->have_tf = 0;
    int rc = tf_table_build(tf, m->type, m->map_lo, m->map_hi, &r->tab);
    if (rc == 0)
        rc = cull_tf_build(&r->tab, &r->ctf);
    if (rc == 0)
        rc = bwcl_set_tf(r->cl, &r->tab);
    r->have_tf = rc == 0;
    return rc;
}

static void set_view_params(bw_brick_params *p, const struct view *v, const struct renderer *r,
                            int64_t x0, int64_t y0, int w, int h)
{
    const struct oct_layout *lay = store_layout(r->s);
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
    double dz = render_sample_step(lay, r->o.level, r->o.sampling);
    p->dz = (float)dz;
    p->ratio_scale = (float)(dz / render_s0(lay));
    p->ert = (float)r->o.ert;
    p->tf_lo = r->tab.lo;
    p->tf_scale = r->tab.scale;
    p->tf_n = r->tab.n;
    p->tile_x0 = (int32_t)x0;
    p->tile_y0 = (int32_t)y0;
    p->tile_w = w;
    p->tile_h = h;
}

static void set_brick_params(bw_brick_params *p, const struct oct_layout *lay, int64_t id)
{
    int l;
    int64_t g[3], v0[3], n[3];
    double lo[3], hi[3], w[3];
    oct_brick_coords(lay, id, &l, g);
    oct_brick_voxels(lay, l, g, v0, n);
    oct_owner_box(lay, id, lo, hi);
    oct_level_voxel_size(lay, l, w);
    for (int a = 0; a < 3; a++) {
        p->owner_lo[a] = (float)lo[a];
        p->owner_hi[a] = (float)hi[a];
        p->origin[a] = (float)(((double)v0[a] + 0.5) * w[a]);
        p->inv_voxel[a] = (float)(1.0 / w[a]);
        p->dims[a] = (int32_t)n[a];
    }
}

int renderer_tile(struct renderer *r, const struct view *v, int64_t x0, int64_t y0,
                  struct image *out, struct render_stats *st)
{
    if (!r->have_tf)
        return bw_error(BW_EARG, "renderer: no transfer function set");
    const struct oct_layout *lay = store_layout(r->s);
    int w = out->w, h = out->h, rc;
    double t0 = bw_now();
    rc = cull_tile(r->s, v, (double)x0, (double)y0, w, h, r->o.level,
                   r->o.empty_skip ? &r->ctf : NULL, &r->list);
    if (rc < 0)
        return rc;
    double t1 = bw_now();
    st->cull_s += t1 - t0;
    st->tiles++;
    st->bricks_visible += r->list.n;
    if ((rc = bwcl_tile_begin(r->cl, w, h)) < 0)
        return rc;
    bw_brick_params p;
    set_view_params(&p, v, r, x0, y0, w, h);
    /* The bricks to draw are those whose screen rectangle is not empty; the
     * ones not on the device are announced so their fetches overlap. */
    int64_t ndraw = 0, nmiss = 0;
    for (int64_t i = 0; i < r->list.n; i++) {
        int64_t id = r->list.ids[i];
        int i0, j0, i1, j1;
        cull_brick_rect(lay, v, id, (double)x0, (double)y0, w, h, &i0, &j0, &i1, &j1);
        if (i1 <= i0 || j1 <= j0)
            continue;
        r->list.ids[ndraw++] = id;
    }
    r->list.n = ndraw;
    if (r->src.prefetch) {
        if ((rc = ensure_miss_cap(r, ndraw)) < 0)
            return rc;
        for (int64_t i = 0; i < ndraw; i++)
            if (!devcache_contains(r->dc, r->list.ids[i]))
                r->miss[nmiss++] = r->list.ids[i];
        r->src.prefetch(r->src.ctx, r->miss, nmiss);
    }

    struct devcache_stats before, after;
    devcache_get_stats(r->dc, &before);
    double fetch = 0, draw_start = bw_now();
    for (int64_t i = 0; i < r->list.n; i++) {
        int64_t id = r->list.ids[i];
        int i0, j0, i1, j1;
        cull_brick_rect(lay, v, id, (double)x0, (double)y0, w, h, &i0, &j0, &i1, &j1);
        set_brick_params(&p, lay, id);
        p.rect_x0 = i0;
        p.rect_y0 = j0;
        p.rect_w = i1 - i0;
        p.rect_h = j1 - j0;
        const struct devbrick *db;
        if (devcache_contains(r->dc, id)) {
            rc = devcache_get(r->dc, id, p.dims, NULL, &db);
        } else {
            double f0 = bw_now();
            const void *payload = r->src.acquire(r->src.ctx, id);
            fetch += bw_now() - f0;
            if (!payload)
                return -BW_EIO;
            rc = devcache_get(r->dc, id, p.dims, payload, &db);
            r->src.release(r->src.ctx, id);
        }
        if (rc < 0)
            return rc;
        if ((rc = bwcl_draw(r->cl, db, &p)) < 0)
            return rc;
        st->bricks_drawn++;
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
