/* cull.c - frustum and empty-space culling, front-to-back order; see cull.h. */
#include "cull.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int cull_tf_build(const struct tf_table *t, struct cull_tf *c)
{
    c->n = t->n;
    c->lo = t->lo;
    c->scale = t->scale;
    c->prefix = malloc(sizeof *c->prefix * (size_t)(t->n + 1));
    if (!c->prefix)
        return bw_error(BW_ENOMEM, "cull: no memory for %d TF entries", t->n);
    c->prefix[0] = 0;
    for (int i = 0; i < t->n; i++)
        c->prefix[i + 1] = c->prefix[i] + (t->rgbl[4 * i + 3] < 0.0f);
    return 0;
}

void cull_tf_free(struct cull_tf *c)
{
    free(c->prefix);
    c->prefix = NULL;
}

int cull_tf_transparent(const struct cull_tf *c, unsigned vmin, unsigned vmax)
{
    /* Values in [vmin, vmax] interpolate between entries floor(x(vmin)) and
     * ceil(x(vmax)), clamped to the table. */
    double a = floor(((double)vmin - c->lo) * c->scale);
    double b = ceil(((double)vmax - c->lo) * c->scale);
    int i0 = a < 0 ? 0 : a > c->n - 1 ? c->n - 1 : (int)a;
    int i1 = b < 0 ? 0 : b > c->n - 1 ? c->n - 1 : (int)b;
    return c->prefix[i1 + 1] - c->prefix[i0] == 0;
}

int cull_list_push(struct cull_list *l, int64_t id)
{
    if (bw_grow(&l->ids, &l->cap, l->n + 1, sizeof *l->ids, 256) < 0)
        return bw_error(BW_ENOMEM, "cull: no memory for %lld bricks", (long long)l->n + 1);
    l->ids[l->n++] = id;
    return 0;
}

int cull_list_append(struct cull_list *a, const struct cull_list *b)
{
    if (bw_grow(&a->ids, &a->cap, a->n + b->n, sizeof *a->ids, 256) < 0)
        return bw_error(BW_ENOMEM, "cull: no memory for %lld bricks", (long long)(a->n + b->n));
    if (b->n > 0)
        memcpy(a->ids + a->n, b->ids, sizeof *b->ids * (size_t)b->n);
    a->n += b->n;
    return 0;
}

struct order_key { int64_t d[3], id; };

/* Front to back: by |dz|, then |dy|, then |dx| from the eye's cell, then
 * id (see cull_tile). */
static int cmp_key(const void *a, const void *b)
{
    const struct order_key *x = a, *y = b;
    for (int k = 2; k >= 0; k--)
        if (x->d[k] != y->d[k])
            return x->d[k] < y->d[k] ? -1 : 1;
    return x->id < y->id ? -1 : x->id > y->id;
}

void cull_tile_frustum(const struct oct_layout *lay, const struct view *v, double x0, double y0,
                       double w, double h, double planes[6][4])
{
    double vlo[3], vhi[3];
    oct_volume_box(lay, vlo, vhi);
    /* far: beyond the farthest box corner; near: just in front of the eye */
    double far = 0;
    for (int k = 0; k < 8; k++) {
        double c[3] = {k & 1 ? vhi[0] : vlo[0], k & 2 ? vhi[1] : vlo[1], k & 4 ? vhi[2] : vlo[2]};
        double dz = 0;
        for (int a = 0; a < 3; a++)
            dz += (c[a] - v->eye[a]) * v->dir[a];
        far = dz > far ? dz : far;
    }
    view_frustum(v, x0, y0, w, h, 0.0, far * 1.001 + 1e-9, planes);
}

int cull_tile(const struct store *s, const struct view *v, double x0, double y0,
              double w, double h, int level, const struct cull_tf *ctf,
              struct cull_list *list)
{
    const struct oct_layout *lay = store_layout(s);
    double planes[6][4];
    cull_tile_frustum(lay, v, x0, y0, w, h, planes);

    list->n = 0;
    list->visited = list->culled_frustum = list->culled_empty = 0;
    /* BFS level by level: `cur` holds the visible bricks of one level. */
    int64_t *cur = malloc(sizeof *cur), *next = NULL;
    int64_t ncur = 0, nnext = 0;
    if (!cur)
        return bw_error(BW_ENOMEM, "cull: no memory");
    int rc = 0;
    cur[ncur++] = 0;
    for (int l = 0; l <= level && ncur > 0; l++) {
        int64_t keep = 0;
        for (int64_t i = 0; i < ncur; i++) {
            const struct store_brick *b = store_brick(s, cur[i]);
            double lo[3] = {b->box_lo[0], b->box_lo[1], b->box_lo[2]};
            double hi[3] = {b->box_hi[0], b->box_hi[1], b->box_hi[2]};
            list->visited++;
            if (frustum_culls_box((const double (*)[4])planes, lo, hi)) {
                list->culled_frustum++;
                continue;
            }
            cur[keep++] = cur[i];
        }
        ncur = keep;
        if (l == level)
            break;
        free(next);
        next = malloc(sizeof *next * (size_t)(OCT_MAX_CHILDREN * ncur + 1));
        if (!next) {
            rc = bw_error(BW_ENOMEM, "cull: no memory");
            goto out;
        }
        nnext = 0;
        for (int64_t i = 0; i < ncur; i++)
            nnext += oct_children(lay, cur[i], next + nnext);
        int64_t *t = cur;
        cur = next;
        next = t;
        ncur = nnext;
    }

    /* Empty-space culling and the front-to-back order at the level drawn. */
    double wv[3];
    int64_t e[3];
    oct_level_voxel_size(lay, level, wv);
    for (int a = 0; a < 3; a++)
        e[a] = (int64_t)floor((v->eye[a] / wv[a] - 0.5) / (double)(lay->brick - 1));
    struct order_key *keys = malloc(sizeof *keys * (size_t)(ncur + 1));
    if (!keys) {
        rc = bw_error(BW_ENOMEM, "cull: no memory");
        goto out;
    }
    int64_t nk = 0;
    for (int64_t i = 0; i < ncur; i++) {
        const struct store_brick *b = store_brick(s, cur[i]);
        if (ctf && cull_tf_transparent(ctf, b->vmin, b->vmax)) {
            list->culled_empty++;
            continue;
        }
        for (int a = 0; a < 3; a++)
            keys[nk].d[a] = llabs((int64_t)b->g[a] - e[a]);
        keys[nk].id = cur[i];
        nk++;
    }
    qsort(keys, (size_t)nk, sizeof *keys, cmp_key);
    for (int64_t i = 0; i < nk && rc == 0; i++)
        rc = cull_list_push(list, keys[i].id);
    free(keys);
out:
    free(cur);
    free(next);
    return rc;
}

void cull_list_free(struct cull_list *list)
{
    free(list->ids);
    memset(list, 0, sizeof *list);
}

void cull_brick_rect(const struct oct_layout *lay, const struct view *v, int64_t id,
                     double x0, double y0, int w, int h, int *i0, int *j0, int *i1,
                     int *j1)
{
    double lo[3], hi[3];
    oct_owner_box(lay, id, lo, hi);
    cull_box_rect(v, lo, hi, x0, y0, w, h, i0, j0, i1, j1);
}

void cull_box_rect(const struct view *v, const double lo[3], const double hi[3], double x0,
                   double y0, int w, int h, int *i0, int *j0, int *i1, int *j1)
{
    double minx = INFINITY, miny = INFINITY, maxx = -INFINITY, maxy = -INFINITY;
    for (int k = 0; k < 8; k++) {
        double c[3] = {k & 1 ? hi[0] : lo[0], k & 2 ? hi[1] : lo[1], k & 4 ? hi[2] : lo[2]};
        double px, py, depth;
        if (!view_project(v, c, &px, &py, &depth) || depth < 1e-9) {
            *i0 = *j0 = 0;
            *i1 = w;
            *j1 = h;
            return;
        }
        minx = fmin(minx, px); maxx = fmax(maxx, px);
        miny = fmin(miny, py); maxy = fmax(maxy, py);
    }
    /* pixel i covers canvas [x0+i, x0+i+1); keep a one-pixel margin */
    double a = floor(minx - x0) - 1, b = ceil(maxx - x0) + 1;
    double c = floor(miny - y0) - 1, d = ceil(maxy - y0) + 1;
    *i0 = a < 0 ? 0 : a > w ? w : (int)a;
    *i1 = b < 0 ? 0 : b > w ? w : (int)b;
    *j0 = c < 0 ? 0 : c > h ? h : (int)c;
    *j1 = d < 0 ? 0 : d > h ? h : (int)d;
}
