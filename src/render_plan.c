/*
 * render_plan.c - what a frame of brickwall-render draws and fetches
 * (render_job.h): the level-of-detail cut of a view, the readahead hints
 * each rank sends the owners of the bricks it will fetch, and the
 * prediction of the next view that prefetch fills the RAM cache from.
 */
#define _POSIX_C_SOURCE 200809L
#include "render_job.h"
#include "bw.h"

#include <stdlib.h>
#include <string.h>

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
int job_build_cut(struct job *j, const struct view *v, double lod_error)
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
 * (replicated, or cached here: in the device or the RAM cache now, or in
 * pages the page-cache ledger keeps; or read here ahead of need, with
 * direct reads on). */
static int add_hint(struct job *j, int64_t id, double k)
{
    const struct store_brick *b = store_brick(j->s, id);
    if (!b || b->shard < 0 || renderer_has(j->r, id) || fetcher_has(j->fetch, id) ||
        fetcher_reads_itself(j->fetch, id))
        return 0;
    if (bw_grow(&j->hint, &j->hint_cap, j->nhint + 1, sizeof *j->hint, 1024) < 0)
        return bw_error(BW_ENOMEM, "no memory to plan readahead");
    int32_t dest = (int32_t)dist_shard_owner(b->shard, j->size);
    j->hint[j->nhint++] = (struct hint){id, (float)k, dest};
    return 0;
}

/* Tile t's bricks in view v (cut c's pass, or the fixed level with c
 * NULL), in drawing order, into j->tile_next. */
static int tile_bricks(struct job *j, int t, const struct view *v, const struct lod_cut *c,
                       int pass)
{
    const struct wall *w = &j->sc.wall;
    int64_t x0, y0;
    wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
    return renderer_tile_bricks(j->r, v, c, pass, x0, y0, w->tile_w, w->tile_h, &j->tile_next);
}

/* This rank's hints for view v (cut c's pass, or the fixed level with c
 * NULL) and for the view job_predict() predicted; *own = the bricks its tiles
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
        if ((rc = tile_bricks(j, t, v, c, pass)) < 0)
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
 * view v that it holds in neither cache nor kept pages, then those of the
 * view job_predict() predicted (which it prefetches while v draws: with
 * the kernel's read-around off, a Get of a page nobody hinted reads 4 KiB
 * at a time), and sends each owner its part (dist_exchange); each owner
 * plans what it receives.  An owner hinting every brick any tile draws
 * read 12-15% of a level-6 frame's disk bytes for bricks already cached
 * (perf/RESULTS.md).  A brick cached now but evicted before it is drawn
 * goes unhinted (0-10 bricks a rank and frame at level 6). */
int job_plan_readahead(struct job *j, const struct view *v, const struct lod_cut *c, int pass)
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
    /* the two arrays share ra_cap, raised only once both have grown */
    int64_t pos_cap = j->ra_cap;
    if (bw_grow(&j->ra_pos, &pos_cap, n, sizeof *j->ra_pos, 1024) < 0 ||
        bw_grow(&j->ra_ids, &j->ra_cap, n, sizeof *j->ra_ids, 1024) < 0)
        return bw_error(BW_ENOMEM, "no memory to plan readahead");
    for (int64_t i = 0; i < n; i++) {
        j->ra_ids[i] = j->hrecv[i].id;
        j->ra_pos[i] = j->hrecv[i].pos;
    }
    return fetcher_readahead(j->fetch, j->ra_ids, j->ra_pos, n, own);
}

/* Prefetch by coherence: hands the fetcher the bricks this rank's tiles
 * will draw in view `next` (its last pass with levels of detail: that cut
 * is built exactly as the next frame will build it, hysteresis included,
 * from a copy of the history, which stays as it was).  Called after the
 * current frame's cut is built and before its first tile. */
int job_predict(struct job *j, const struct view *next, double lod_error)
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
        if ((rc = tile_bricks(j, t, next, c, pass)) < 0)
            return rc;
        if ((rc = cull_list_append(&j->pred, &j->tile_next)) < 0)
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

