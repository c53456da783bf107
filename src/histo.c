/*
 * histo.c - the value histogram of a store's replicated levels (histo.h).
 * A lookup table maps each stored value to its bin, so counting is one
 * table read a voxel.
 */
#include "histo.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The exact stored range of the finest level, from the brick table. */
static void finest_range(const struct store *s, unsigned *mn, unsigned *mx)
{
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    *mn = 65535;
    *mx = 0;
    for (int64_t i = 0; i < lv->count; i++) {
        const struct store_brick *b = store_brick(s, lv->first + i);
        *mn = b->vmin < *mn ? b->vmin : *mn;
        *mx = b->vmax > *mx ? b->vmax : *mx;
    }
    if (*mx < *mn)
        *mx = *mn;
}

int histo_store(struct store *s, int level, struct histo *h)
{
    const struct store_meta *m = store_meta(s);
    const struct oct_layout *lay = store_layout(s);
    memset(h, 0, sizeof *h);
    if (level < 0)
        level = m->nreplicated - 1;
    if (level < 0 || level >= m->nreplicated || level >= lay->nlevels)
        return bw_error(BW_EARG, "%s: histogram: level %d is not replicated (levels 0..%d "
                        "are)", store_dir(s), level, m->nreplicated - 1);
    const struct oct_level *lv = &lay->level[level];
    size_t vsize = bw_type_size(m->type), nvals = m->type == BW_U16 ? 65536 : 256;
    enum store_scalar sc = store_get_scalar(s);
    unsigned mn, mx;
    finest_range(s, &mn, &mx);
    uint16_t *bin = malloc(nvals * sizeof *bin);
    void *buf = malloc((size_t)m->brick * (size_t)m->brick * (size_t)m->brick * vsize);
    if (!bin || !buf) {
        free(bin);
        free(buf);
        return bw_error(BW_ENOMEM, "%s: histogram: no memory", store_dir(s));
    }
    for (size_t v = 0; v < nvals; v++) {
        int64_t b = v <= mn ? 0 : mx == mn ? 0
                  : (int64_t)(v - mn) * HISTO_BINS / (int64_t)(mx - mn);
        bin[v] = (uint16_t)(b < HISTO_BINS ? b : HISTO_BINS - 1);
    }
    h->level = level;
    memcpy(h->dims, lv->dims, sizeof h->dims);
    h->lo = store_to_input(s, mn);
    h->hi = store_to_input(s, mx);
    for (int64_t i = 0; i < lv->count; i++) {
        int64_t id = lv->first + i, g[3], v0[3], n[3];
        int lvl;
        const struct store_brick *b = store_brick(s, id);
        oct_brick_coords(lay, id, &lvl, g);
        oct_brick_voxels(lay, level, g, v0, n);
        if (store_read_brick(s, id, buf, (size_t)b->size) < 0) {
            h->damaged_bricks++;
            continue;
        }
        /* a brick's first voxel along an axis is its predecessor's last */
        int64_t k0 = g[2] > 0, j0 = g[1] > 0, i0 = g[0] > 0;
        for (int64_t z = k0; z < n[2]; z++)
            for (int64_t y = j0; y < n[1]; y++) {
                size_t row = ((size_t)z * (size_t)n[1] + (size_t)y) * (size_t)n[0];
                if (vsize == 4) {
                    /* colour: the scalar the TF reads (store_set_scalar);
                     * luminance rounded down, as its range is */
                    const uint8_t *p = (const uint8_t *)buf + 4 * row;
                    for (int64_t x = i0; x < n[0]; x++)
                        h->bins[bin[sc == STORE_LUMINANCE
                                    ? store_luminance_e4(p + 4 * x) / 10000
                                    : p[4 * x + (int)sc - 1]]]++;
                } else if (vsize == 1) {
                    const uint8_t *p = (const uint8_t *)buf + row;
                    for (int64_t x = i0; x < n[0]; x++)
                        h->bins[bin[p[x]]]++;
                } else {
                    const uint8_t *p = (const uint8_t *)buf + 2 * row;
                    for (int64_t x = i0; x < n[0]; x++)
                        h->bins[bin[p[2 * x] | (unsigned)p[2 * x + 1] << 8]]++;
                }
                h->voxels += n[0] - i0;
            }
    }
    free(bin);
    free(buf);
    return 0;
}

int histo_json(const struct histo *h, char **out)
{
    size_t cap = 256 + HISTO_BINS * 22;
    char *buf = malloc(cap);
    *out = NULL;
    if (!buf)
        return bw_error(BW_ENOMEM, "histogram: no memory");
    size_t o = (size_t)snprintf(buf, cap, "{\"level\":%d,\"dims\":[%lld,%lld,%lld],"
                                "\"voxels\":%lld,\"damaged_bricks\":%lld,\"lo\":%.17g,"
                                "\"hi\":%.17g,\"bins\":[", h->level, (long long)h->dims[0],
                                (long long)h->dims[1], (long long)h->dims[2],
                                (long long)h->voxels, (long long)h->damaged_bricks, h->lo,
                                h->hi);
    for (int i = 0; i < HISTO_BINS && o < cap; i++)
        o += (size_t)snprintf(buf + o, cap - o, "%s%lld", i ? "," : "", (long long)h->bins[i]);
    if (o < cap)
        snprintf(buf + o, cap - o, "]}");
    *out = buf;
    return 0;
}
