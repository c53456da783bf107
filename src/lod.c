/* lod.c - the level-of-detail cut; see lod.h. */
#include "lod.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int lod_history_init(struct lod_history *h, const struct oct_layout *lay)
{
    memset(h, 0, sizeof *h);
    h->refined_at = malloc(sizeof *h->refined_at * (size_t)lay->nbricks);
    if (!h->refined_at)
        return bw_error(BW_ENOMEM, "lod: no memory for %lld bricks", (long long)lay->nbricks);
    for (int64_t i = 0; i < lay->nbricks; i++)
        h->refined_at[i] = -2;
    h->nbricks = lay->nbricks;
    return 0;
}

void lod_history_free(struct lod_history *h)
{
    free(h->refined_at);
    memset(h, 0, sizeof *h);
}

void lod_cut_free(struct lod_cut *cut)
{
    free(cut->nodes);
    for (int k = 0; k < 5; k++)
        free(cut->scratch[k]);
    memset(cut, 0, sizeof *cut);
}

void lod_region(const struct oct_layout *lay, int64_t id, double lo[3], double hi[3])
{
    int l, F = lay->nlevels - 1;
    int64_t g[3];
    oct_brick_coords(lay, id, &l, g);
    const struct oct_level *fl = &lay->level[F];
    for (int a = 0; a < 3; a++) {
        /* the finest descendants along a, by oct_children's rule */
        int64_t f0 = g[a], f1 = g[a];
        for (int k = l; k < F; k++) {
            const struct oct_level *c = &lay->level[k], *f = &lay->level[k + 1];
            int halved = f->shift[a] < c->shift[a];
            int last = f1 == c->nbricks[a] - 1;
            f0 = halved ? 2 * f0 : f0;
            f1 = last ? f->nbricks[a] - 1 : halved ? 2 * f1 + 1 : f1;
            if (f1 > f->nbricks[a] - 1)
                f1 = f->nbricks[a] - 1;
        }
        /* their owner boxes, as oct_owner_box() writes them */
        double w = ldexp(lay->spacing[a], fl->shift[a]);
        double ulo = f0 == 0 ? 0.0 : (double)(f0 * (lay->brick - 1)) + 0.5;
        double uhi = f1 == fl->nbricks[a] - 1 ? (double)fl->dims[a]
                                                : (double)((f1 + 1) * (lay->brick - 1)) + 0.5;
        lo[a] = ulo * w;
        hi[a] = uhi * w;
        double top = (double)lay->dims[a] * lay->spacing[a];
        if (hi[a] > top)
            hi[a] = top;
        if (lo[a] > top)
            lo[a] = top;
    }
}

static double box_distance(const double e[3], const double lo[3], const double hi[3])
{
    double d2 = 0;
    for (int a = 0; a < 3; a++) {
        double d = e[a] < lo[a] ? lo[a] - e[a] : e[a] > hi[a] ? e[a] - hi[a] : 0.0;
        d2 += d * d;
    }
    return sqrt(d2);
}

double lod_brick_error(const struct oct_layout *lay, const struct view *v, int64_t id,
                       double *dist)
{
    int l;
    int64_t g[3];
    double lo[3], hi[3], w[3];
    oct_brick_coords(lay, id, &l, g);
    lod_region(lay, id, lo, hi);
    oct_level_voxel_size(lay, l, w);
    double d = box_distance(v->eye, lo, hi);
    if (dist)
        *dist = d;
    double wmax = fmax(w[0], fmax(w[1], w[2]));
    if (!(d > 0))
        return INFINITY;
    return wmax * (double)v->canvas_h / (2.0 * v->tan_half * d);
}

int lod_level_stride(const struct oct_layout *lay, int level)
{
    double wl[3], wf[3];
    oct_level_voxel_size(lay, level, wl);
    oct_level_voxel_size(lay, lay->nlevels - 1, wf);
    double r = fmin(wl[0], fmin(wl[1], wl[2])) / fmin(wf[0], fmin(wf[1], wf[2]));
    int s = 1;
    while (s < (1 << 20) && 2.0 * s <= r * (1.0 + 1e-12))
        s *= 2;
    return s;
}

static int push_node(struct lod_cut *c, const struct lod_node *n)
{
    if (bw_grow(&c->nodes, &c->cap, c->n + 1, sizeof *c->nodes, 1024) < 0)
        return bw_error(BW_ENOMEM, "lod: no memory for %lld nodes", (long long)c->n + 1);
    c->nodes[c->n++] = *n;
    return 0;
}

/* 1 when the box lies wholly outside the clip box or one clip plane. */
static int clipped_away(const struct lod_params *p, const double lo[3], const double hi[3])
{
    if (p->clip_box)
        for (int a = 0; a < 3; a++)
            if (hi[a] <= p->clip_lo[a] || lo[a] >= p->clip_hi[a])
                return 1;
    for (int c = 0; c < p->nplanes; c++) {
        int inside = 0;
        for (int k = 0; k < 8 && !inside; k++) {
            double x = k & 1 ? hi[0] : lo[0], y = k & 2 ? hi[1] : lo[1], z = k & 4 ? hi[2] : lo[2];
            inside = p->planes[c][0] * x + p->planes[c][1] * y + p->planes[c][2] * z +
                         p->planes[c][3] >= 0;
        }
        if (!inside)
            return 1;
    }
    return 0;
}

struct child { int64_t id, key; };

static int cmp_child_desc(const void *a, const void *b)
{
    const struct child *x = a, *y = b;
    if (x->key != y->key)
        return x->key > y->key ? -1 : 1;
    return x->id > y->id ? -1 : x->id < y->id;
}

/* Orders the children of a node front to back (nearest last, for the
 * stack): Manhattan distance in the children's grid from the eye's cell. */
static void order_children(const struct oct_layout *lay, const struct view *v, int64_t *ids,
                           int n, struct child *out)
{
    int64_t g0[3] = {INT64_MAX, INT64_MAX, INT64_MAX}, gn[3] = {0, 0, 0}, e[3] = {0, 0, 0};
    int64_t gc[OCT_MAX_CHILDREN][3];
    for (int i = 0; i < n; i++) {
        int l;
        oct_brick_coords(lay, ids[i], &l, gc[i]);
        for (int a = 0; a < 3; a++) {
            g0[a] = gc[i][a] < g0[a] ? gc[i][a] : g0[a];
            gn[a] = gc[i][a] > gn[a] ? gc[i][a] : gn[a];
        }
    }
    for (int i = 0; i < n; i++) {
        double lo[3], hi[3];
        lod_region(lay, ids[i], lo, hi);
        for (int a = 0; a < 3; a++)
            if (hi[a] <= v->eye[a] && gc[i][a] - g0[a] + 1 > e[a])
                e[a] = gc[i][a] - g0[a] + 1;
    }
    for (int a = 0; a < 3; a++)
        if (e[a] > gn[a] - g0[a])
            e[a] = gn[a] - g0[a];
    for (int i = 0; i < n; i++) {
        int64_t d = 0;
        for (int a = 0; a < 3; a++)
            d += llabs(gc[i][a] - g0[a] - e[a]);
        out[i].id = ids[i];
        out[i].key = d;
    }
    qsort(out, (size_t)n, sizeof *out, cmp_child_desc);
}

struct frame_stack { int64_t id; int32_t parent; };

/* Scratch block k of cut, at least n bytes, zeroed when zero is set; its
 * contents are kept when it grows.  NULL on no memory. */
static void *scratch(struct lod_cut *c, int k, size_t n, int zero)
{
    if (n == 0)
        n = 1;
    if (n > c->scratch_cap[k]) {
        void *p = realloc(c->scratch[k], n);
        if (!p)
            return NULL;
        c->scratch[k] = p;
        c->scratch_cap[k] = n;
    }
    if (zero)
        memset(c->scratch[k], 0, n);
    return c->scratch[k];
}

/* Per-rank bytes of the leaves; collapses the farthest collapsible nodes
 * until every rank fits the budget (lod.h).  masks: one bit per rank and
 * node, nw words per node. */
static int fit_budget(const struct store *s, const struct view *v, const struct lod_params *p,
                      struct lod_cut *c)
{
    const struct oct_layout *lay = store_layout(s);
    const struct lod_tiles *t = p->tiles;
    int nr = t->nranks, nw = (nr + 63) / 64, rc = 0;
    int vsize = (int)bw_type_size(store_meta(s)->type);
    uint64_t *mask = scratch(c, 1, sizeof *mask * (size_t)c->n * (size_t)nw, 1);
    uint64_t *need = scratch(c, 2, sizeof *need * (size_t)nr, 1);
    double (*planes)[6][4] = scratch(c, 3, sizeof *planes * (size_t)(t->ntiles ? t->ntiles : 1), 0);
    int64_t *cand = scratch(c, 4, sizeof *cand * (size_t)(c->n + 1), 0);
    if (!mask || !need || !planes || !cand) {
        rc = bw_error(BW_ENOMEM, "lod: no memory for the budget rule");
        goto out;
    }
    for (int i = 0; i < t->ntiles; i++)
        cull_tile_frustum(lay, v, t->rect[i][0], t->rect[i][1], t->rect[i][2], t->rect[i][3],
                          planes[i]);

    /* the ranks each node's region meets, and its bytes (0 if transparent) */
    for (int64_t i = 0; i < c->n; i++) {
        const struct lod_node *nd = &c->nodes[i];
        if (nd->state == LOD_DROPPED)
            continue;
        const struct store_brick *b = store_brick(s, nd->id);
        if (p->ctf && cull_tf_transparent(p->ctf, b->vmin, b->vmax))
            continue;
        double lo[3], hi[3];
        lod_region(lay, nd->id, lo, hi);
        for (int k = 0; k < t->ntiles; k++)
            if (!frustum_culls_box((const double (*)[4])planes[k], lo, hi))
                mask[i * nw + t->owner[k] / 64] |= 1ull << (t->owner[k] % 64);
    }
#define HAS(i, r) ((mask[(i) * nw + (r) / 64] >> ((r) % 64)) & 1)
    for (int64_t i = 0; i < c->n; i++)
        if (c->nodes[i].state == LOD_LEAF)
            for (int r = 0; r < nr; r++)
                if (HAS(i, r))
                    need[r] += oct_brick_bytes(lay, c->nodes[i].id, vsize);
    for (;;) {
        uint64_t worst = 0;
        for (int r = 0; r < nr; r++)
            worst = need[r] > worst ? need[r] : worst;
        c->leaf_bytes_max = worst;
        if (worst <= p->budget_bytes)
            break;
        /* collapsible: interior nodes whose listed children are all leaves
         * (or interior with nothing listed below them) */
        int64_t nc = 0;
        for (int64_t i = 0; i < c->n; i++) {
            if (c->nodes[i].state != LOD_INTERIOR)
                continue;
            int ok = 1;
            /* the subtree follows in pre-order, up to the next node of a
             * level no finer than this one */
            for (int64_t k = i + 1; k < c->n && ok; k++) {
                const struct lod_node *ch = &c->nodes[k];
                if (ch->level <= c->nodes[i].level)
                    break;
                if (ch->state == LOD_DROPPED)
                    continue;
                if (ch->parent != i || (ch->state == LOD_INTERIOR && ch->nchildren > 0))
                    ok = 0;
            }
            if (ok)
                cand[nc++] = i;
        }
        if (nc == 0)
            break;
        /* farthest first (then by id: the same on every rank) */
        for (int64_t a = 1; a < nc; a++) {
            int64_t x = cand[a], b = a;
            while (b > 0 && (c->nodes[cand[b - 1]].dist < c->nodes[x].dist ||
                             (c->nodes[cand[b - 1]].dist == c->nodes[x].dist &&
                              c->nodes[cand[b - 1]].id > c->nodes[x].id))) {
                cand[b] = cand[b - 1];
                b--;
            }
            cand[b] = x;
        }
        for (int64_t a = 0; a < nc; a++) {
            uint64_t w2 = 0;
            for (int r = 0; r < nr; r++)
                w2 = need[r] > w2 ? need[r] : w2;
            if (w2 <= p->budget_bytes)
                break;
            int64_t i = cand[a];
            for (int64_t k = i + 1; k < c->n; k++) {
                struct lod_node *ch = &c->nodes[k];
                if (ch->level <= c->nodes[i].level)
                    break;
                if (ch->state == LOD_DROPPED)
                    continue;
                if (ch->state == LOD_LEAF)
                    for (int r = 0; r < nr; r++)
                        if (HAS(k, r))
                            need[r] -= oct_brick_bytes(lay, ch->id, vsize);
                ch->state = LOD_DROPPED;
            }
            c->nodes[i].state = LOD_LEAF;
            for (int r = 0; r < nr; r++)
                if (HAS(i, r))
                    need[r] += oct_brick_bytes(lay, c->nodes[i].id, vsize);
            c->coarsened++;
        }
    }
#undef HAS
out:
    return rc;
}

int lod_cut_build(const struct store *s, const struct view *v, const struct lod_params *p,
                  struct lod_history *hist, struct lod_cut *cut)
{
    const struct oct_layout *lay = store_layout(s);
    int maxl = p->max_level < 0 || p->max_level >= lay->nlevels ? lay->nlevels - 1 : p->max_level;
    double T = p->error_px, h = p->hysteresis;
    int32_t cutno = hist ? hist->cuts : 0;
    int have_prev = hist && cutno > 0;
    cut->n = 0;
    cut->deepest = 0;
    cut->leaves = cut->coarsened = cut->changes = 0;
    cut->leaf_bytes_max = 0;

    double planes[6][4];
    cull_tile_frustum(lay, v, 0, 0, (double)v->canvas_w, (double)v->canvas_h, planes);

    int64_t cap = cut->scratch_cap[0] / sizeof(struct frame_stack), top = 0;
    if (cap < 1024)
        cap = 1024;
    struct frame_stack *st = scratch(cut, 0, sizeof *st * (size_t)cap, 0);
    if (!st)
        return bw_error(BW_ENOMEM, "lod: no memory");
    int rc = 0;
    st[top++] = (struct frame_stack){0, -1};
    while (top > 0 && rc == 0) {
        struct frame_stack f = st[--top];
        const struct store_brick *b = store_brick(s, f.id);
        double dlo[3] = {b->box_lo[0], b->box_lo[1], b->box_lo[2]};
        double dhi[3] = {b->box_hi[0], b->box_hi[1], b->box_hi[2]};
        if (frustum_culls_box((const double (*)[4])planes, dlo, dhi))
            continue;
        double lo[3], hi[3];
        lod_region(lay, f.id, lo, hi);
        if (clipped_away(p, lo, hi))
            continue;
        int l;
        int64_t g[3], kids[OCT_MAX_CHILDREN];
        oct_brick_coords(lay, f.id, &l, g);
        int nk = l < maxl ? oct_children(lay, f.id, kids) : 0;
        double dist;
        double err = lod_brick_error(lay, v, f.id, &dist);
        int prev = have_prev && hist->refined_at[f.id] == cutno - 1;
        int refine = 0;
        if (nk > 0) {
            if (!(T > 0))
                refine = 1;
            else
                refine = err > (have_prev ? (prev ? T * (1 - h) : T * (1 + h)) : T);
        }
        if (have_prev && refine != prev)
            cut->changes++;
        struct lod_node n = {f.id, l, f.parent, refine ? LOD_INTERIOR : LOD_LEAF, 0, dist};
        if ((rc = push_node(cut, &n)) < 0)
            break;
        if (f.parent >= 0)
            cut->nodes[f.parent].nchildren++;
        if (!refine)
            continue;
        struct child ord[OCT_MAX_CHILDREN];
        order_children(lay, v, kids, nk, ord);
        if (top + nk > cap) {
            cap = 2 * (top + nk);
            struct frame_stack *q = scratch(cut, 0, sizeof *q * (size_t)cap, 0);
            if (!q) {
                rc = bw_error(BW_ENOMEM, "lod: no memory");
                break;
            }
            st = q;
        }
        for (int i = 0; i < nk; i++)
            st[top++] = (struct frame_stack){ord[i].id, (int32_t)(cut->n - 1)};
    }
    if (rc == 0 && p->budget_bytes > 0 && T > 0 && p->tiles && p->tiles->ntiles > 0)
        rc = fit_budget(s, v, p, cut);
    if (rc < 0)
        return rc;
    for (int64_t i = 0; i < cut->n; i++) {
        const struct lod_node *n = &cut->nodes[i];
        if (n->state == LOD_LEAF) {
            cut->leaves++;
            cut->deepest = n->level > cut->deepest ? n->level : cut->deepest;
        }
        if (hist && n->state == LOD_INTERIOR)
            hist->refined_at[n->id] = cutno;
    }
    if (hist)
        hist->cuts++;
    return 0;
}
