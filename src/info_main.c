/*
 * brickwall-info - describes, verifies and exports a brick store.
 *
 *   brickwall-info STORE                   summary
 *   brickwall-info STORE --verify          every brick's CRC, its value (and,
 *                                          rgba8, channel) ranges against its
 *                                          voxels, and every shared boundary
 *                                          against its neighbour
 *   brickwall-info STORE --bricks          the brick table, one line a brick
 *   brickwall-info STORE --export L F.raw  level L as a raw little-endian
 *                                          volume of the stored type
 */
#define _POSIX_C_SOURCE 200809L
#include "store.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static void usage(FILE *f)
{
    fprintf(f, "usage: brickwall-info STORE [--verify | --bricks | --export LEVEL FILE.raw]\n"
               "  --verify             check every brick's checksum, value ranges (rgba8:\n"
               "                       luminance and each channel) and shared boundaries;\n"
               "                       exit 0 when clean, 1 listing every bad brick\n"
               "  --bricks             list every brick: id level gx gy gz shard offset size\n"
               "                       crc vmin vmax file (shard -1 = coarse.bwd); rgba8\n"
               "                       stores add rmin rmax gmin gmax bmin bmax amin amax\n"
               "                       (vmin vmax: the luminance's floor and ceiling)\n"
               "  --export LEVEL FILE  write level LEVEL (0 = root) as raw little-endian\n"
               "                       voxels of the stored type, x fastest (rgba8: 4 bytes\n"
               "                       r g b a a voxel)\n");
}

static void summary(const struct store *s)
{
    const struct store_meta *m = store_meta(s);
    const struct oct_layout *lay = store_layout(s);
    uint64_t total = 0;
    printf("store      %s\n", store_dir(s));
    printf("dims       %lld x %lld x %lld\n", (long long)m->dims[0], (long long)m->dims[1],
           (long long)m->dims[2]);
    printf("type       %s (input %s)\n", bw_type_name(m->type), bw_type_name(m->input_type));
    printf("spacing    %g %g %g\n", m->spacing[0], m->spacing[1], m->spacing[2]);
    if (m->type == BW_RGBA8)
        printf("mapping    colour: TF over luminance (Rec. 709) or one channel, 0..255\n");
    else if (m->nodata)
        printf("mapping    stored 1 = %.9g, stored 65535 = %.9g (input units)\n"
               "no data    %lld voxels (NaN in the input), stored as 0, transparent\n",
               store_to_input(s, 1), m->map_hi, (long long)m->nodata_voxels);
    else
        printf("mapping    stored 0 = %g, stored %d = %g (input units)\n", m->map_lo,
               m->type == BW_U8 ? 255 : 65535, m->map_hi);
    printf("brick      %d\n", m->brick);
    printf("shards     %d (+ replicated levels 0..%d)\n", m->nshards, m->nreplicated - 1);
    printf("levels     %d\n", lay->nlevels);
    printf("  level  dims                    bricks            count        bytes  where\n");
    for (int l = 0; l < lay->nlevels; l++) {
        const struct oct_level *lv = &lay->level[l];
        uint64_t bytes = 0;
        for (int64_t i = 0; i < lv->count; i++)
            bytes += store_brick(s, lv->first + i)->size;
        total += bytes;
        char d[64], b[64];
        snprintf(d, sizeof d, "%lldx%lldx%lld", (long long)lv->dims[0], (long long)lv->dims[1],
                 (long long)lv->dims[2]);
        snprintf(b, sizeof b, "%lldx%lldx%lld", (long long)lv->nbricks[0],
                 (long long)lv->nbricks[1], (long long)lv->nbricks[2]);
        printf("  %5d  %-22s  %-16s %6lld %12llu  %s\n", l, d, b, (long long)lv->count,
               (unsigned long long)bytes, l < m->nreplicated ? "replicated" : "shards");
    }
    printf("bytes      %llu\n", (unsigned long long)total);
    printf("metadata   %s\n", store_json(s));
}

/* The brick table, one line a brick, after a header line naming the
 * columns (for scripts: where each brick's bytes are). */
static int list_bricks(struct store *s)
{
    const struct oct_layout *lay = store_layout(s);
    printf("id level gx gy gz shard offset size crc vmin vmax file%s\n",
           store_meta(s)->type == BW_RGBA8 ? " rmin rmax gmin gmax bmin bmax amin amax" : "");
    for (int64_t id = 0; id < lay->nbricks; id++) {
        const struct store_brick *b = store_brick(s, id);
        const char *file = store_brick_file(s, id);
        printf("%lld %d %d %d %d %d %llu %llu 0x%08x %u %u %s", (long long)id, b->level,
               b->g[0], b->g[1], b->g[2], b->shard, (unsigned long long)b->offset,
               (unsigned long long)b->size, b->crc, b->vmin, b->vmax, file ? file : "?");
        if (store_meta(s)->type == BW_RGBA8)
            for (int c = 0; c < 4; c++)
                printf(" %u %u", b->cmin[c], b->cmax[c]);
        putchar('\n');
    }
    return 0;
}

static size_t brick_buf_bytes(const struct store *s)
{
    size_t b = (size_t)store_meta(s)->brick;
    return b * b * b * bw_type_size(store_meta(s)->type);
}

static uint32_t voxel(const void *p, int vsize, size_t i)
{
    if (vsize == 4) {
        uint32_t v;
        memcpy(&v, (const unsigned char *)p + 4 * i, 4);
        return v;
    }
    return vsize == 1 ? ((const uint8_t *)p)[i] : ((const uint16_t *)p)[i];
}

/* 0 when brick id's index ranges are those of its payload p; else prints
 * a BAD line and returns 1. */
static int check_ranges(const struct store *s, int64_t id, const void *p)
{
    const struct store_brick *b = store_brick(s, id);
    int vsize = (int)bw_type_size(store_meta(s)->type);
    size_t n = (size_t)b->size / (size_t)vsize;
    unsigned lo = 65535, hi = 0;
    uint8_t cmin[4] = {255, 255, 255, 255}, cmax[4] = {0, 0, 0, 0};
    uint32_t llo = UINT32_MAX, lhi = 0;
    for (size_t i = 0; i < n; i++) {
        if (vsize == 4) {
            const uint8_t *v = (const uint8_t *)p + 4 * i;
            uint32_t y = store_luminance_e4(v);
            for (int c = 0; c < 4; c++) {
                cmin[c] = v[c] < cmin[c] ? v[c] : cmin[c];
                cmax[c] = v[c] > cmax[c] ? v[c] : cmax[c];
            }
            llo = y < llo ? y : llo;
            lhi = y > lhi ? y : lhi;
        } else {
            unsigned v = voxel(p, vsize, i);
            lo = v < lo ? v : lo;
            hi = v > hi ? v : hi;
        }
    }
    if (vsize == 4) {
        lo = llo / 10000;
        hi = (lhi + 9999) / 10000;
    }
    if (lo != b->lmin || hi != b->lmax) {
        printf("BAD brick %lld (level %d at %d,%d,%d): index range [%u, %u], voxels span "
               "[%u, %u]\n", (long long)id, b->level, b->g[0], b->g[1], b->g[2], b->lmin,
               b->lmax, lo, hi);
        return 1;
    }
    if (vsize == 4 && (memcmp(cmin, b->cmin, 4) != 0 || memcmp(cmax, b->cmax, 4) != 0)) {
        int c = 0;
        while (cmin[c] == b->cmin[c] && cmax[c] == b->cmax[c])
            c++;
        printf("BAD brick %lld (level %d at %d,%d,%d): channel %c: index range [%u, %u], "
               "voxels span [%u, %u]\n", (long long)id, b->level, b->g[0], b->g[1], b->g[2],
               "rgba"[c], b->cmin[c], b->cmax[c], cmin[c], cmax[c]);
        return 1;
    }
    return 0;
}

/* Compares brick a's last plane along axis with brick b's first plane. */
static int faces_equal(const void *pa, const int64_t na[3], const void *pb,
                       const int64_t nb[3], int axis, int vsize)
{
    int u = (axis + 1) % 3, v = (axis + 2) % 3;
    for (int64_t j = 0; j < na[v]; j++)
        for (int64_t i = 0; i < na[u]; i++) {
            int64_t ca[3], cb[3];
            ca[axis] = na[axis] - 1;
            cb[axis] = 0;
            ca[u] = cb[u] = i;
            ca[v] = cb[v] = j;
            size_t ia = (size_t)((ca[2] * na[1] + ca[1]) * na[0] + ca[0]);
            size_t ib = (size_t)((cb[2] * nb[1] + cb[1]) * nb[0] + cb[0]);
            if (voxel(pa, vsize, ia) != voxel(pb, vsize, ib))
                return 0;
        }
    return 1;
}

static int verify(struct store *s)
{
    const struct oct_layout *lay = store_layout(s);
    int vsize = (int)bw_type_size(store_meta(s)->type);
    size_t cap = brick_buf_bytes(s);
    void *a = malloc(cap), *b = malloc(cap);
    int64_t bad = 0;
    char *badmark = calloc((size_t)lay->nbricks, 1);
    if (!a || !b || !badmark) {
        fprintf(stderr, "brickwall-info: no memory\n");
        free(a); free(b); free(badmark);
        return 2;
    }
    for (int64_t id = 0; id < lay->nbricks; id++)
        if (store_read_brick(s, id, a, cap) < 0) {
            printf("BAD brick %lld: %s\n", (long long)id, bw_errmsg());
            badmark[id] = 1;
            bad++;
        } else if (check_ranges(s, id, a)) {
            bad++;
        }
    for (int64_t id = 0; id < lay->nbricks; id++) {
        if (badmark[id])
            continue;
        int l;
        int64_t g[3], v0[3], na[3];
        oct_brick_coords(lay, id, &l, g);
        oct_brick_voxels(lay, l, g, v0, na);
        int loaded = 0;
        for (int axis = 0; axis < 3; axis++) {
            int64_t h[3] = {g[0], g[1], g[2]}, nb[3];
            h[axis]++;
            int64_t nid = oct_brick_id(lay, l, h);
            if (nid < 0 || badmark[nid])
                continue;
            if (!loaded && store_read_brick(s, id, a, cap) < 0)
                break;
            loaded = 1;
            oct_brick_voxels(lay, l, h, v0, nb);
            if (store_read_brick(s, nid, b, cap) < 0)
                continue;
            if (!faces_equal(a, na, b, nb, axis, vsize)) {
                printf("BAD brick %lld (level %d at %lld,%lld,%lld): shared %c face differs "
                       "from brick %lld\n", (long long)id, l, (long long)g[0], (long long)g[1],
                       (long long)g[2], "xyz"[axis], (long long)nid);
                bad++;
            }
        }
    }
    free(a);
    free(b);
    free(badmark);
    if (bad) {
        printf("%s: %lld problem(s) found\n", store_dir(s), (long long)bad);
        return 1;
    }
    printf("%s: %lld bricks verified, all checksums, value ranges and shared boundaries match\n",
           store_dir(s), (long long)lay->nbricks);
    return 0;
}

static int export_level(struct store *s, int level, const char *path)
{
    const struct oct_layout *lay = store_layout(s);
    if (level < 0 || level >= lay->nlevels) {
        fprintf(stderr, "brickwall-info: --export: level %d not in 0..%d\n", level, lay->nlevels - 1);
        return 2;
    }
    const struct oct_level *lv = &lay->level[level];
    size_t vsize = bw_type_size(store_meta(s)->type), cap = brick_buf_bytes(s);
    size_t tl = strlen(path) + 32;
    char *tmp = malloc(tl);
    void *buf = malloc(cap);
    int fd = -1, rc = 2;
    if (!tmp || !buf) {
        fprintf(stderr, "brickwall-info: no memory\n");
        goto out;
    }
    snprintf(tmp, tl, "%s.tmp.%ld", path, (long)getpid());
    if ((fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644)) < 0) {
        fprintf(stderr, "brickwall-info: %s: cannot create: %s\n", path, strerror(errno));
        goto out;
    }
    for (int64_t i = 0; i < lv->count; i++) {
        int64_t id = lv->first + i, g[3], v0[3], n[3];
        int l;
        if (store_read_brick(s, id, buf, cap) < 0) {
            fprintf(stderr, "brickwall-info: %s\n", bw_errmsg());
            goto out;
        }
        oct_brick_coords(lay, id, &l, g);
        oct_brick_voxels(lay, l, g, v0, n);
        for (int64_t z = 0; z < n[2]; z++)
            for (int64_t y = 0; y < n[1]; y++) {
                off_t off = (off_t)((((v0[2] + z) * lv->dims[1] + v0[1] + y) * lv->dims[0] + v0[0]) *
                                    (int64_t)vsize);
                size_t row = (size_t)n[0] * vsize;
                const char *src = (const char *)buf + (size_t)((z * n[1] + y) * n[0]) * vsize;
                if (pwrite(fd, src, row, off) != (ssize_t)row) {
                    fprintf(stderr, "brickwall-info: %s: write failed: %s\n", path, strerror(errno));
                    goto out;
                }
            }
    }
    if (fsync(fd) < 0 || close(fd) < 0) {
        fd = -1;
        fprintf(stderr, "brickwall-info: %s: %s\n", path, strerror(errno));
        goto out;
    }
    fd = -1;
    if (rename(tmp, path) < 0) {
        fprintf(stderr, "brickwall-info: %s: rename: %s\n", path, strerror(errno));
        goto out;
    }
    printf("%s: level %d, %lld x %lld x %lld %s little-endian\n", path, level,
           (long long)lv->dims[0], (long long)lv->dims[1], (long long)lv->dims[2],
           bw_type_name(store_meta(s)->type));
    rc = 0;
out:
    if (fd >= 0)
        close(fd);
    if (rc && tmp)
        unlink(tmp);
    free(tmp);
    free(buf);
    return rc;
}

int main(int argc, char **argv)
{
    const char *dir = NULL, *export_path = NULL;
    int do_verify = 0, do_bricks = 0, level = -1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            usage(stdout);
            return 0;
        } else if (!strcmp(argv[i], "--verify")) {
            do_verify = 1;
        } else if (!strcmp(argv[i], "--bricks")) {
            do_bricks = 1;
        } else if (!strcmp(argv[i], "--export")) {
            char *end;
            if (i + 2 >= argc || (level = (int)strtol(argv[i + 1], &end, 10), *end)) {
                fprintf(stderr, "brickwall-info: --export needs LEVEL FILE.raw\n");
                return 2;
            }
            export_path = argv[i + 2];
            i += 2;
        } else if (argv[i][0] == '-' || dir) {
            fprintf(stderr, "brickwall-info: unexpected argument '%s' (see --help)\n", argv[i]);
            return 2;
        } else {
            dir = argv[i];
        }
    }
    if (!dir) {
        usage(stderr);
        return 2;
    }
    struct store *s = store_open(dir);
    if (!s) {
        fprintf(stderr, "brickwall-info: %s\n", bw_errmsg());
        return 2;
    }
    int rc = 0;
    if (export_path)
        rc = export_level(s, level, export_path);
    else if (do_verify)
        rc = verify(s);
    else if (do_bricks)
        rc = list_bricks(s);
    else
        summary(s);
    store_close(s);
    return rc;
}
