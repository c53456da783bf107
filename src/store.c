/*
 * store.c - reading and writing the brick store (layout in store.h).
 *
 * Byte layout, all little-endian:
 *
 *   index.bwi   [header 160 B][level table: 64 B a level][brick table: 64 B a
 *               brick][JSON text]
 *     header:  0 magic "BWINDEX\0" | 8 u32 version | 12 u32 header size |
 *             16 u32 level entry size | 20 u32 brick entry size |
 *             24 u32 levels | 28 u32 shards | 32 u64 bricks | 40 i64 dims[3] |
 *             64 f64 spacing[3] | 88 u32 brick | 92 u32 stored type |
 *             96 u32 input type | 100 u32 replicated levels |
 *            104 f64 map_lo | 112 f64 map_hi | 120 uuid[16] |
 *            136 u64 json bytes | 144 u64 file bytes | 152 u32 body crc |
 *            156 u32 header crc (of bytes 0..155)
 *     level:   i64 dims[3] | i64 nbricks[3] | u64 bricks | u64 payload bytes
 *     brick:   i32 level | i32 g[3] | f32 box_lo[3] | f32 box_hi[3] |
 *              u16 vmin | u16 vmax | i32 shard | u64 offset | u32 size |
 *              u32 crc | u8 cmin[4] | u8 cmax[4]
 *              (72 B; version 1: 64 B, without cmin/cmax).  vmin/vmax are
 *              the value range (rgba8: [floor, ceil] of the luminance);
 *              cmin/cmax the r, g, b, a ranges (rgba8), zero otherwise.
 *   coarse.bwd, shard-NNNN.bwd   [header 64 B][zeros to 4096][payloads]
 *     header:  0 magic "BWSHARD\0" | 8 u32 version | 12 u32 header size |
 *             16 i32 shard (-1 = replicated) | 20 u32 shards | 24 uuid[16] |
 *             40 u64 file bytes | 48 u64 bricks | 56 u32 0 | 60 u32 crc
 *
 * The index is validated field by field against the octree layout that its
 * own dims/spacing/brick imply (under OCT_HALVE_NARROW, or OCT_HALVE_ALL for
 * a store made before that rule, whichever its level table shows), so a
 * reader never trusts an offset or size it has not checked.
 */
#define _GNU_SOURCE
#include "store.h"
#include "crc32c.h"

#include <cjson/cJSON.h>

#include <dirent.h>
#include <pthread.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define INDEX_MAGIC "BWINDEX"
#define SHARD_MAGIC "BWSHARD"
#define INDEX_HEADER 160
#define LEVEL_ENTRY 64
#define BRICK_ENTRY 72
#define BRICK_ENTRY_V1 64
#define SHARD_HEADER 64
#define PAYLOAD_BASE 4096
#define MAX_SHARDS 65536

/* ---- little-endian encoding ---- */

static void put16(unsigned char *p, uint16_t v) { p[0] = (unsigned char)v; p[1] = (unsigned char)(v >> 8); }
static void put32(unsigned char *p, uint32_t v) { for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i)); }
static void put64(unsigned char *p, uint64_t v) { for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i)); }
static void putf32(unsigned char *p, float f) { uint32_t v; memcpy(&v, &f, 4); put32(p, v); }
static void putf64(unsigned char *p, double f) { uint64_t v; memcpy(&v, &f, 8); put64(p, v); }
static uint16_t get16(const unsigned char *p) { return (uint16_t)(p[0] | p[1] << 8); }
static uint32_t get32(const unsigned char *p) { uint32_t v = 0; for (int i = 3; i >= 0; i--) v = v << 8 | p[i]; return v; }
static uint64_t get64(const unsigned char *p) { uint64_t v = 0; for (int i = 7; i >= 0; i--) v = v << 8 | p[i]; return v; }
static float getf32(const unsigned char *p) { uint32_t v = get32(p); float f; memcpy(&f, &v, 4); return f; }
static double getf64(const unsigned char *p) { uint64_t v = get64(p); double f; memcpy(&f, &v, 8); return f; }

static int write_all(int fd, const void *buf, size_t n, uint64_t off, const char *path)
{
    const char *p = buf;
    while (n > 0) {
        ssize_t w = pwrite(fd, p, n, (off_t)off);
        if (w < 0) {
            if (errno == EINTR)
                continue;
            return bw_error(BW_EIO, "%s: write of %zu bytes at offset %llu failed: %s",
                            path, n, (unsigned long long)off, strerror(errno));
        }
        p += w;
        n -= (size_t)w;
        off += (uint64_t)w;
    }
    return 0;
}

static int read_all(int fd, void *buf, size_t n, uint64_t off, const char *path)
{
    char *p = buf;
    while (n > 0) {
        ssize_t r = pread(fd, p, n, (off_t)off);
        if (r < 0) {
            if (errno == EINTR)
                continue;
            return bw_error(BW_EIO, "%s: read of %zu bytes at offset %llu failed: %s",
                            path, n, (unsigned long long)off, strerror(errno));
        }
        if (r == 0)
            return bw_error(BW_EFORMAT, "%s: truncated: needs %zu more bytes at offset %llu",
                            path, n, (unsigned long long)off);
        p += r;
        n -= (size_t)r;
        off += (uint64_t)r;
    }
    return 0;
}

/* ---- the planned layout, shared by reader and writer ---- */

struct store {
    char *dir;
    uint32_t version;               /* of the files as read */
    enum store_scalar scalar;       /* what vmin/vmax hold now */
    struct store_meta meta;
    struct oct_layout lay;
    struct store_brick *bricks;
    char *json;
    unsigned char *coarse;          /* whole coarse.bwd */
    size_t coarse_len;
    char *coarse_path;
    int nshards;
    char **shard_path;
    int *shard_fd;                  /* -1 = not open */
    int *direct_fd;                 /* O_DIRECT, opened with shard_fd; -1 = none */
    const unsigned char **shard_map;
    size_t *shard_len;
    int hinted;                     /* store_set_hinted */
    int direct;                     /* store_set_direct */
};

static uint32_t stored_max(enum bw_type t) { return t == BW_U16 ? 65535u : 255u; }

static int stored_type_ok(enum bw_type t)
{
    return t == BW_U8 || t == BW_U16 || t == BW_RGBA8;
}

/* Chooses replicated levels and deals the other bricks to shards along a
 * Morton curve per level, continuing the round robin across levels so the
 * totals stay within one brick of each other.  Offsets follow brick id order
 * within each file, which is the order prep writes them. */
struct morton_key { uint64_t key; int64_t id; };

static int cmp_morton(const void *a, const void *b)
{
    const struct morton_key *x = a, *y = b;
    return x->key < y->key ? -1 : x->key > y->key;
}

static int plan_layout(const struct oct_layout *lay, int vsize, int nshards,
                       size_t replicated_max, int *nreplicated,
                       struct store_brick *bricks, uint64_t *file_bytes)
{
    uint64_t total = 0;
    int nrep = 0;
    for (int l = 0; l < lay->nlevels; l++) {
        uint64_t lb = 0;
        for (int64_t i = 0; i < lay->level[l].count; i++)
            lb += oct_brick_bytes(lay, lay->level[l].first + i, vsize);
        if (l > 0 && total + lb > replicated_max)
            break;
        total += lb;
        nrep = l + 1;
    }
    *nreplicated = nrep;

    int64_t rr = 0;
    for (int l = 0; l < lay->nlevels; l++) {
        const struct oct_level *lv = &lay->level[l];
        struct morton_key *keys = NULL;
        if (l >= nrep) {
            keys = malloc(sizeof *keys * (size_t)lv->count);
            if (!keys)
                return bw_error(BW_ENOMEM, "store: no memory for %lld brick keys",
                                (long long)lv->count);
        }
        for (int64_t i = 0; i < lv->count; i++) {
            int64_t id = lv->first + i, g[3];
            int lev;
            oct_brick_coords(lay, id, &lev, g);
            struct store_brick *b = &bricks[id];
            double lo[3], hi[3];
            memset(b, 0, sizeof *b);
            b->level = lev;
            oct_data_box(lay, id, lo, hi);
            for (int a = 0; a < 3; a++) {
                b->g[a] = (int32_t)g[a];
                b->box_lo[a] = (float)lo[a];
                b->box_hi[a] = (float)hi[a];
            }
            b->size = oct_brick_bytes(lay, id, vsize);
            b->shard = STORE_REPLICATED;
            if (keys) {
                keys[i].key = oct_morton3((uint32_t)g[0], (uint32_t)g[1], (uint32_t)g[2]);
                keys[i].id = id;
            }
        }
        if (keys) {
            qsort(keys, (size_t)lv->count, sizeof *keys, cmp_morton);
            for (int64_t i = 0; i < lv->count; i++)
                bricks[keys[i].id].shard = (int32_t)((rr + i) % nshards);
            rr = (rr + lv->count) % nshards;
            free(keys);
        }
    }
    /* file_bytes[0] = coarse, [1 + s] = shard s */
    for (int f = 0; f <= nshards; f++)
        file_bytes[f] = PAYLOAD_BASE;
    for (int64_t id = 0; id < lay->nbricks; id++) {
        struct store_brick *b = &bricks[id];
        uint64_t *fb = &file_bytes[b->shard == STORE_REPLICATED ? 0 : 1 + b->shard];
        b->offset = *fb;
        *fb += b->size;
    }
    return 0;
}

static char *path_join(const char *dir, const char *name)
{
    size_t n = strlen(dir) + strlen(name) + 2;
    char *p = malloc(n);
    if (p)
        snprintf(p, n, "%s/%s", dir, name);
    return p;
}

static char *shard_name(const char *dir, int s)
{
    char name[32];
    snprintf(name, sizeof name, "shard-%04d.bwd", s);
    return path_join(dir, name);
}

static void encode_shard_header(unsigned char *h, int shard, int nshards,
                                const uint8_t uuid[16], uint64_t file_bytes,
                                uint64_t nbricks)
{
    memset(h, 0, SHARD_HEADER);
    memcpy(h, SHARD_MAGIC, 8);
    put32(h + 8, STORE_VERSION);
    put32(h + 12, SHARD_HEADER);
    put32(h + 16, (uint32_t)shard);
    put32(h + 20, (uint32_t)nshards);
    memcpy(h + 24, uuid, 16);
    put64(h + 40, file_bytes);
    put64(h + 48, nbricks);
    put32(h + 60, crc32c(0, h, 60));
}

/* Validates a shard/coarse header against the index. */
static int check_shard_header(const struct store *s, const unsigned char *h,
                              int shard, uint64_t actual_size, const char *path)
{
    if (memcmp(h, SHARD_MAGIC, 8) != 0)
        return bw_error(BW_EFORMAT, "%s: field 'magic': not a brickwall shard file", path);
    if (get32(h + 60) != crc32c(0, h, 60))
        return bw_error(BW_ECHECKSUM, "%s: field 'header crc': mismatch (0x%08x stored, 0x%08x computed)",
                        path, get32(h + 60), crc32c(0, h, 60));
    if (get32(h + 8) != s->version)
        return bw_error(BW_EFORMAT, "%s: field 'version': %u, but index.bwi is version %u",
                        path, get32(h + 8), s->version);
    if (get32(h + 12) != SHARD_HEADER)
        return bw_error(BW_EFORMAT, "%s: field 'header size': %u, expected %d", path,
                        get32(h + 12), SHARD_HEADER);
    if (memcmp(h + 24, s->meta.uuid, 16) != 0)
        return bw_error(BW_EFORMAT, "%s: field 'uuid': belongs to another store than %s/index.bwi",
                        path, s->dir);
    if ((int32_t)get32(h + 16) != shard || (int)get32(h + 20) != s->nshards)
        return bw_error(BW_EFORMAT, "%s: field 'shard': is shard %d of %u, expected %d of %d",
                        path, (int32_t)get32(h + 16), get32(h + 20), shard, s->nshards);
    uint64_t want = get64(h + 40);
    if (want != actual_size)
        return bw_error(BW_EFORMAT, "%s: field 'file bytes': header says %llu, file has %llu",
                        path, (unsigned long long)want, (unsigned long long)actual_size);
    for (int64_t id = 0; id < s->lay.nbricks; id++) {
        const struct store_brick *b = &s->bricks[id];
        if (b->shard == shard && (b->offset > actual_size || b->size > actual_size - b->offset))
            return bw_error(BW_EFORMAT, "%s: brick %lld at offset %llu size %llu lies past the end (%llu)",
                            path, (long long)id, (unsigned long long)b->offset,
                            (unsigned long long)b->size, (unsigned long long)actual_size);
    }
    return 0;
}

/* ---- reading ---- */

/* Version 3: the JSON's "no_data" {"stored": 0, "voxels": N}, when there,
 * makes stored 0 no data (u16 stores only). */
static int parse_nodata(struct store *s, const char *path)
{
    cJSON *root = cJSON_Parse(s->json), *nd, *st, *vox;
    int rc = 0;
    if (root == NULL)
        return bw_error(BW_EFORMAT, "%s: field 'JSON metadata': not valid JSON", path);
    nd = cJSON_GetObjectItemCaseSensitive(root, "no_data");
    if (nd != NULL) {
        st = cJSON_GetObjectItemCaseSensitive(nd, "stored");
        vox = cJSON_GetObjectItemCaseSensitive(nd, "voxels");
        if (!cJSON_IsNumber(st) || st->valuedouble != 0)
            rc = bw_error(BW_EFORMAT, "%s: field 'no_data.stored': must be 0", path);
        else if (!cJSON_IsNumber(vox) || !(vox->valuedouble >= 0) ||
                 vox->valuedouble > 9.007199254740992e15 ||
                 vox->valuedouble != floor(vox->valuedouble))
            rc = bw_error(BW_EFORMAT, "%s: field 'no_data.voxels': must be a whole "
                          "number >= 0", path);
        else if (s->meta.type != BW_U16)
            rc = bw_error(BW_EFORMAT, "%s: field 'no_data': only a u16 store has a "
                          "no-data value (stored type %s)", path,
                          bw_type_name(s->meta.type));
        else {
            s->meta.nodata = 1;
            s->meta.nodata_voxels = (int64_t)vox->valuedouble;
        }
    }
    cJSON_Delete(root);
    return rc;
}

/* 1 when the index's level count, brick count and level table (in buf of
 * len bytes) are those of lay. */
static int level_table_matches(const struct oct_layout *lay, uint32_t nlevels,
                               uint64_t nbricks, const unsigned char *buf, size_t len)
{
    if (nlevels != (uint32_t)lay->nlevels || nbricks != (uint64_t)lay->nbricks ||
        len < INDEX_HEADER + (size_t)lay->nlevels * LEVEL_ENTRY)
        return 0;
    const unsigned char *p = buf + INDEX_HEADER;
    for (int l = 0; l < lay->nlevels; l++, p += LEVEL_ENTRY)
        for (int a = 0; a < 3; a++)
            if ((int64_t)get64(p + 8 * a) != lay->level[l].dims[a])
                return 0;
    return 1;
}

static int parse_index(struct store *s, const unsigned char *buf, size_t len,
                       const char *path)
{
    if (len < INDEX_HEADER)
        return bw_error(BW_EFORMAT, "%s: truncated: %zu bytes, header needs %d", path, len, INDEX_HEADER);
    if (memcmp(buf, INDEX_MAGIC, 8) != 0)
        return bw_error(BW_EFORMAT, "%s: field 'magic': not a brickwall index", path);
    uint32_t hcrc = crc32c(0, buf, 156);
    if (get32(buf + 156) != hcrc)
        return bw_error(BW_ECHECKSUM, "%s: field 'header crc': mismatch (0x%08x stored, 0x%08x computed)",
                        path, get32(buf + 156), hcrc);
    s->version = get32(buf + 8);
    if (s->version < STORE_VERSION_MIN || s->version > STORE_VERSION)
        return bw_error(BW_EFORMAT, "%s: field 'version': %u, this build reads %d..%d%s", path,
                        s->version, STORE_VERSION_MIN, STORE_VERSION,
                        s->version > STORE_VERSION ? " (made by a newer brickwall-prep)" : "");
    int brick_entry = s->version >= 2 ? BRICK_ENTRY : BRICK_ENTRY_V1;
    if (get32(buf + 12) != INDEX_HEADER || get32(buf + 16) != LEVEL_ENTRY ||
        get32(buf + 20) != (uint32_t)brick_entry)
        return bw_error(BW_EFORMAT, "%s: field 'entry sizes': %u/%u/%u, expected %d/%d/%d for version %u",
                        path, get32(buf + 12), get32(buf + 16), get32(buf + 20),
                        INDEX_HEADER, LEVEL_ENTRY, brick_entry, s->version);
    uint64_t file_bytes = get64(buf + 144);
    if (file_bytes != len)
        return bw_error(BW_EFORMAT, "%s: field 'file bytes': header says %llu, file has %zu",
                        path, (unsigned long long)file_bytes, len);
    uint32_t bcrc = crc32c(0, buf + INDEX_HEADER, len - INDEX_HEADER);
    if (get32(buf + 152) != bcrc)
        return bw_error(BW_ECHECKSUM, "%s: field 'body crc': mismatch (0x%08x stored, 0x%08x computed)",
                        path, get32(buf + 152), bcrc);

    struct store_meta *m = &s->meta;
    uint32_t nlevels = get32(buf + 24), nshards = get32(buf + 28);
    uint64_t nbricks = get64(buf + 32);
    for (int a = 0; a < 3; a++) {
        m->dims[a] = (int64_t)get64(buf + 40 + 8 * a);
        m->spacing[a] = getf64(buf + 64 + 8 * a);
    }
    m->brick = (int)get32(buf + 88);
    m->type = (enum bw_type)get32(buf + 92);
    m->input_type = (enum bw_type)get32(buf + 96);
    m->nreplicated = (int)get32(buf + 100);
    m->map_lo = getf64(buf + 104);
    m->map_hi = getf64(buf + 112);
    memcpy(m->uuid, buf + 120, 16);
    uint64_t json_bytes = get64(buf + 136);

    if (!stored_type_ok(m->type) || (m->type == BW_RGBA8 && s->version < 2))
        return bw_error(BW_EFORMAT, "%s: field 'stored type': %d is not u8, u16 or rgba8%s", path,
                        (int)m->type, m->type == BW_RGBA8 ? " (rgba8 needs version 2)" : "");
    if (bw_type_size(m->input_type) == 0)
        return bw_error(BW_EFORMAT, "%s: field 'input type': unknown value %d", path, (int)m->input_type);
    if (!isfinite(m->map_lo) || !isfinite(m->map_hi) || m->map_hi == m->map_lo)
        return bw_error(BW_EFORMAT, "%s: field 'value mapping': [%g, %g] is not a range", path, m->map_lo, m->map_hi);
    if (oct_layout_init(&s->lay, m->dims, m->spacing, m->brick) < 0)
        return bw_error(BW_EFORMAT, "%s: %s", path, bw_errmsg());
    /* A store made before OCT_HALVE_NARROW has the layout of OCT_HALVE_ALL
     * (octree.h); the two differ only under anisotropic spacing, and the
     * level table says which (checked in full below). */
    if (!level_table_matches(&s->lay, nlevels, nbricks, buf, len)) {
        struct oct_layout old;
        if (oct_layout_init_policy(&old, m->dims, m->spacing, m->brick, OCT_HALVE_ALL) == 0 &&
            level_table_matches(&old, nlevels, nbricks, buf, len))
            s->lay = old;
    }
    m->policy = s->lay.policy;
    if (nlevels != (uint32_t)s->lay.nlevels)
        return bw_error(BW_EFORMAT, "%s: field 'levels': %u, the dims imply %d", path, nlevels, s->lay.nlevels);
    if (nbricks != (uint64_t)s->lay.nbricks)
        return bw_error(BW_EFORMAT, "%s: field 'bricks': %llu, the dims imply %lld", path,
                        (unsigned long long)nbricks, (long long)s->lay.nbricks);
    if (nshards < 1 || nshards > MAX_SHARDS)
        return bw_error(BW_EFORMAT, "%s: field 'shards': %u not in 1..%d", path, nshards, MAX_SHARDS);
    if (m->nreplicated < 1 || m->nreplicated > s->lay.nlevels)
        return bw_error(BW_EFORMAT, "%s: field 'replicated levels': %d not in 1..%d", path,
                        m->nreplicated, s->lay.nlevels);
    m->nshards = (int)nshards;
    s->nshards = (int)nshards;
    /* nlevels <= 32 and nbricks <= OCT_MAX_BRICKS (the layout says so), so
     * the tables' size cannot wrap; json_bytes is compared, not added. */
    uint64_t tables = INDEX_HEADER + (uint64_t)nlevels * LEVEL_ENTRY + nbricks * (uint64_t)brick_entry;
    if (tables > len || json_bytes != len - tables)
        return bw_error(BW_EFORMAT, "%s: field 'json bytes': tables need %llu bytes and JSON %llu, file has %zu",
                        path, (unsigned long long)tables, (unsigned long long)json_bytes, len);

    const unsigned char *p = buf + INDEX_HEADER;
    for (int l = 0; l < s->lay.nlevels; l++, p += LEVEL_ENTRY) {
        const struct oct_level *lv = &s->lay.level[l];
        for (int a = 0; a < 3; a++)
            if ((int64_t)get64(p + 8 * a) != lv->dims[a] ||
                (int64_t)get64(p + 24 + 8 * a) != lv->nbricks[a])
                return bw_error(BW_EFORMAT, "%s: level %d: field 'dims': does not match the octree layout", path, l);
        if ((int64_t)get64(p + 48) != lv->count)
            return bw_error(BW_EFORMAT, "%s: level %d: field 'bricks': %llu, expected %lld", path, l,
                            (unsigned long long)get64(p + 48), (long long)lv->count);
    }
    s->bricks = calloc((size_t)nbricks ? (size_t)nbricks : 1, sizeof *s->bricks);
    if (!s->bricks)
        return bw_error(BW_ENOMEM, "%s: no memory for %llu bricks", path, (unsigned long long)nbricks);
    int vsize = (int)bw_type_size(m->type);
    for (int64_t id = 0; id < (int64_t)nbricks; id++, p += brick_entry) {
        struct store_brick *b = &s->bricks[id];
        int lev;
        int64_t g[3];
        oct_brick_coords(&s->lay, id, &lev, g);
        b->level = (int32_t)get32(p);
        for (int a = 0; a < 3; a++) {
            b->g[a] = (int32_t)get32(p + 4 + 4 * a);
            b->box_lo[a] = getf32(p + 16 + 4 * a);
            b->box_hi[a] = getf32(p + 28 + 4 * a);
        }
        b->vmin = get16(p + 40);
        b->vmax = get16(p + 42);
        b->shard = (int32_t)get32(p + 44);
        b->offset = get64(p + 48);
        b->size = get32(p + 56);
        b->crc = get32(p + 60);
        if (s->version >= 2)
            for (int c = 0; c < 4; c++) {
                b->cmin[c] = p[64 + c];
                b->cmax[c] = p[68 + c];
            }
        b->lmin = b->vmin;
        b->lmax = b->vmax;
        if (b->level != lev || b->g[0] != g[0] || b->g[1] != g[1] || b->g[2] != g[2])
            return bw_error(BW_EFORMAT, "%s: brick %lld: field 'position': (%d; %d,%d,%d), expected (%d; %lld,%lld,%lld)",
                            path, (long long)id, b->level, b->g[0], b->g[1], b->g[2], lev,
                            (long long)g[0], (long long)g[1], (long long)g[2]);
        if (b->size != oct_brick_bytes(&s->lay, id, vsize))
            return bw_error(BW_EFORMAT, "%s: brick %lld: field 'size': %llu, expected %llu", path,
                            (long long)id, (unsigned long long)b->size,
                            (unsigned long long)oct_brick_bytes(&s->lay, id, vsize));
        int want_rep = lev < m->nreplicated;
        if (want_rep ? b->shard != STORE_REPLICATED : (b->shard < 0 || b->shard >= (int)nshards))
            return bw_error(BW_EFORMAT, "%s: brick %lld: field 'shard': %d is wrong for level %d",
                            path, (long long)id, b->shard, lev);
        if (b->vmin > b->vmax || b->vmax > stored_max(m->type))
            return bw_error(BW_EFORMAT, "%s: brick %lld: field 'range': [%u, %u] is invalid", path,
                            (long long)id, b->vmin, b->vmax);
        for (int c = 0; c < 4; c++)
            if (m->type == BW_RGBA8 ? b->cmin[c] > b->cmax[c] : (b->cmin[c] | b->cmax[c]) != 0)
                return bw_error(BW_EFORMAT, "%s: brick %lld: field 'channel range': %c [%u, %u] is invalid%s",
                                path, (long long)id, "rgba"[c], b->cmin[c], b->cmax[c],
                                m->type == BW_RGBA8 ? "" : " (grey store: must be 0)");
        if (b->offset < PAYLOAD_BASE)
            return bw_error(BW_EFORMAT, "%s: brick %lld: field 'offset': %llu is inside the header",
                            path, (long long)id, (unsigned long long)b->offset);
    }
    s->json = malloc(json_bytes + 1);
    if (!s->json)
        return bw_error(BW_ENOMEM, "%s: no memory for JSON", path);
    memcpy(s->json, p, json_bytes);
    s->json[json_bytes] = '\0';
    return s->version >= 3 ? parse_nodata(s, path) : 0;
}

static int slurp(const char *path, unsigned char **out, size_t *len)
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return bw_error(BW_EIO, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) < 0 || !S_ISREG(st.st_mode)) {
        close(fd);
        return bw_error(BW_EIO, "%s: not a regular file", path);
    }
    unsigned char *buf = malloc((size_t)st.st_size + 1);
    if (!buf) {
        close(fd);
        return bw_error(BW_ENOMEM, "%s: no memory for %lld bytes", path, (long long)st.st_size);
    }
    int rc = read_all(fd, buf, (size_t)st.st_size, 0, path);
    close(fd);
    if (rc < 0) {
        free(buf);
        return rc;
    }
    *out = buf;
    *len = (size_t)st.st_size;
    return 0;
}

struct store *store_open(const char *dir)
{
    struct store *s = calloc(1, sizeof *s);
    unsigned char *buf = NULL;
    size_t len = 0;
    char *ipath = NULL, *cpath = NULL;
    if (!s || !(s->dir = strdup(dir))) {
        bw_error(BW_ENOMEM, "%s: no memory", dir);
        goto fail;
    }
    struct stat st;
    if (stat(dir, &st) < 0 || !S_ISDIR(st.st_mode)) {
        bw_error(BW_EIO, "%s: not a store directory: %s", dir,
                 errno ? strerror(errno) : "not a directory");
        goto fail;
    }
    ipath = path_join(dir, "index.bwi");
    cpath = path_join(dir, "coarse.bwd");
    if (!ipath || !cpath || slurp(ipath, &buf, &len) < 0 || parse_index(s, buf, len, ipath) < 0)
        goto fail;
    free(buf);
    buf = NULL;

    s->shard_path = calloc((size_t)s->nshards, sizeof *s->shard_path);
    s->shard_fd = malloc(sizeof *s->shard_fd * (size_t)s->nshards);
    s->direct_fd = malloc(sizeof *s->direct_fd * (size_t)s->nshards);
    s->shard_map = calloc((size_t)s->nshards, sizeof *s->shard_map);
    s->shard_len = calloc((size_t)s->nshards, sizeof *s->shard_len);
    if (!s->shard_path || !s->shard_fd || !s->direct_fd || !s->shard_map || !s->shard_len) {
        bw_error(BW_ENOMEM, "%s: no memory for shard table", dir);
        goto fail;
    }
    for (int k = 0; k < s->nshards; k++)
        s->shard_fd[k] = s->direct_fd[k] = -1;

    if (slurp(cpath, &s->coarse, &s->coarse_len) < 0)
        goto fail;
    if (s->coarse_len < SHARD_HEADER) {
        bw_error(BW_EFORMAT, "%s: truncated: %zu bytes", cpath, s->coarse_len);
        goto fail;
    }
    if (check_shard_header(s, s->coarse, STORE_REPLICATED, s->coarse_len, cpath) < 0)
        goto fail;
    /* A damaged replicated brick does not stop the store from opening: its
     * CRC is checked on every store_read_brick(), which reports it, so a
     * renderer can draw around it and --verify can list it. */
    s->coarse_path = cpath;
    free(ipath);
    return s;
fail:
    free(buf);
    free(ipath);
    free(cpath);
    store_close(s);
    return NULL;
}

void store_close(struct store *s)
{
    if (!s)
        return;
    for (int k = 0; k < s->nshards && s->shard_fd; k++) {
        if (s->shard_map && s->shard_map[k])
            munmap((void *)s->shard_map[k], s->shard_len[k]);
        if (s->shard_fd[k] >= 0)
            close(s->shard_fd[k]);
        if (s->direct_fd && s->direct_fd[k] >= 0)
            close(s->direct_fd[k]);
        if (s->shard_path)
            free(s->shard_path[k]);
    }
    free(s->shard_path);
    free(s->shard_fd);
    free(s->direct_fd);
    free(s->shard_map);
    free(s->shard_len);
    free(s->coarse);
    free(s->coarse_path);
    free(s->json);
    free(s->bricks);
    free(s->dir);
    free(s);
}

const struct store_meta *store_meta(const struct store *s) { return &s->meta; }
const struct oct_layout *store_layout(const struct store *s) { return &s->lay; }
const char *store_json(const struct store *s) { return s->json; }
const char *store_dir(const struct store *s) { return s->dir; }

const struct store_brick *store_brick(const struct store *s, int64_t id)
{
    return id >= 0 && id < s->lay.nbricks ? &s->bricks[id] : NULL;
}

int store_scalar_parse(const char *name, enum store_scalar *c)
{
    static const char *const names[] = {"luminance", "r", "g", "b", "a"};
    for (int i = 0; i < 5; i++)
        if (strcmp(name, names[i]) == 0) {
            *c = (enum store_scalar)i;
            return 0;
        }
    return -BW_EARG;
}

const char *store_scalar_name(enum store_scalar c)
{
    static const char *const names[] = {"luminance", "r", "g", "b", "a"};
    return (unsigned)c < 5 ? names[c] : "?";
}

void store_scalar_weights(enum store_scalar c, float w[4])
{
    w[0] = w[1] = w[2] = w[3] = 0.0f;
    if (c == STORE_LUMINANCE) {
        w[0] = 0.2126f;
        w[1] = 0.7152f;
        w[2] = 0.0722f;
    } else if ((unsigned)c < 5) {
        w[c - 1] = 1.0f;
    }
}

uint32_t store_luminance_e4(const uint8_t rgba[4])
{
    return 2126u * rgba[0] + 7152u * rgba[1] + 722u * rgba[2];
}

int store_set_scalar(struct store *s, enum store_scalar c)
{
    if ((unsigned)c >= 5)
        return bw_error(BW_EARG, "%s: scalar %d is not luminance, r, g, b or a", s->dir, (int)c);
    if (s->meta.type != BW_RGBA8 && c != STORE_LUMINANCE)
        return bw_error(BW_EARG, "--opacity-from %s: %s is a grey store (%s), it has no "
                        "colour channels (only luminance, its value, applies)",
                        store_scalar_name(c), s->dir, bw_type_name(s->meta.type));
    for (int64_t id = 0; id < s->lay.nbricks; id++) {
        struct store_brick *b = &s->bricks[id];
        b->vmin = c == STORE_LUMINANCE ? b->lmin : b->cmin[c - 1];
        b->vmax = c == STORE_LUMINANCE ? b->lmax : b->cmax[c - 1];
    }
    s->scalar = c;
    return 0;
}

enum store_scalar store_get_scalar(const struct store *s) { return s->scalar; }

double store_to_input(const struct store *s, double v)
{
    return s->meta.map_lo + v / stored_max(s->meta.type) * (s->meta.map_hi - s->meta.map_lo);
}

double store_from_input(const struct store *s, double x)
{
    return (x - s->meta.map_lo) / (s->meta.map_hi - s->meta.map_lo) * stored_max(s->meta.type);
}

void store_value_range(const struct store *s, double *lo, double *hi)
{
    const struct oct_level *lv = &s->lay.level[s->lay.nlevels - 1];
    unsigned mn = 65535, mx = 0;
    for (int64_t i = 0; i < lv->count; i++) {
        const struct store_brick *b = &s->bricks[lv->first + i];
        if (s->meta.nodata && b->vmax == 0)
            continue;                   /* no data at all */
        if (s->meta.nodata && b->vmin == 0) {
            mn = 1 < mn ? 1 : mn;
            mx = b->vmax > mx ? b->vmax : mx;
            continue;
        }
        mn = b->vmin < mn ? b->vmin : mn;
        mx = b->vmax > mx ? b->vmax : mx;
    }
    *lo = store_to_input(s, mn);
    *hi = store_to_input(s, mx);
}

int store_set_shard_path(struct store *s, int shard, const char *path)
{
    if (shard < 0 || shard >= s->nshards)
        return bw_error(BW_EARG, "%s: shard %d does not exist (store has %d)", s->dir, shard, s->nshards);
    if (s->shard_fd[shard] >= 0)
        return bw_error(BW_EARG, "%s: shard %d is already open", s->dir, shard);
    char *p = strdup(path);
    if (!p)
        return bw_error(BW_ENOMEM, "no memory");
    free(s->shard_path[shard]);
    s->shard_path[shard] = p;
    return 0;
}

/* Hinted mode (store_set_hinted) or the kernel's defaults on shard k's file
 * and mapping, where they are open. */
static void hint_shard(struct store *s, int k)
{
    if (s->shard_fd[k] >= 0)
        (void)posix_fadvise(s->shard_fd[k], 0, 0,
                            s->hinted || s->direct ? POSIX_FADV_RANDOM : POSIX_FADV_NORMAL);
    if (s->shard_map[k])
        (void)madvise((void *)s->shard_map[k], s->shard_len[k],
                      s->hinted ? MADV_RANDOM : MADV_NORMAL);
}

/* Opens open shard k's file again for direct reads (store_set_direct); a
 * file system without O_DIRECT (tmpfs) leaves -1, and those reads go
 * through the page cache. */
static void open_direct(struct store *s, int k)
{
    if (s->direct_fd[k] < 0)
        s->direct_fd[k] = open(s->shard_path[k], O_RDONLY | O_CLOEXEC | O_DIRECT);
}

int store_open_shard(struct store *s, int shard)
{
    if (shard < 0 || shard >= s->nshards)
        return bw_error(BW_EARG, "%s: shard %d does not exist (store has %d)", s->dir, shard, s->nshards);
    if (s->shard_fd[shard] >= 0)
        return 0;
    if (!s->shard_path[shard] && !(s->shard_path[shard] = shard_name(s->dir, shard)))
        return bw_error(BW_ENOMEM, "no memory");
    const char *path = s->shard_path[shard];
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return bw_error(BW_EIO, "%s: cannot open shard %d: %s", path, shard, strerror(errno));
    struct stat st;
    unsigned char h[SHARD_HEADER];
    int rc = fstat(fd, &st) < 0 ? bw_error(BW_EIO, "%s: stat: %s", path, strerror(errno))
                                : read_all(fd, h, SHARD_HEADER, 0, path);
    if (rc == 0)
        rc = check_shard_header(s, h, shard, (uint64_t)st.st_size, path);
    if (rc < 0) {
        close(fd);
        return rc;
    }
    s->shard_fd[shard] = fd;
    s->shard_len[shard] = (size_t)st.st_size;
    if (s->direct)
        open_direct(s, shard);
    if (s->hinted || s->direct)
        hint_shard(s, shard);
    return 0;
}

void store_set_direct(struct store *s, int on)
{
    s->direct = on != 0;
    for (int k = 0; k < s->nshards; k++) {
        if (s->direct && s->shard_fd[k] >= 0)
            open_direct(s, k);
        hint_shard(s, k);
    }
}

void store_set_hinted(struct store *s, int on)
{
    s->hinted = on != 0;
    for (int k = 0; k < s->nshards; k++)
        hint_shard(s, k);
}

int store_map_shard(struct store *s, int shard, const void **base, size_t *len)
{
    int rc = store_open_shard(s, shard);
    if (rc < 0)
        return rc;
    if (!s->shard_map[shard]) {
        void *m = mmap(NULL, s->shard_len[shard], PROT_READ, MAP_SHARED, s->shard_fd[shard], 0);
        if (m == MAP_FAILED)
            return bw_error(BW_EIO, "%s: mmap of %zu bytes failed: %s", s->shard_path[shard],
                            s->shard_len[shard], strerror(errno));
        s->shard_map[shard] = m;
        if (s->hinted)
            hint_shard(s, shard);
    }
    *base = s->shard_map[shard];
    *len = s->shard_len[shard];
    return 0;
}

const void *store_replicated_payload(const struct store *s, int64_t id)
{
    const struct store_brick *b = store_brick(s, id);
    return b && b->shard == STORE_REPLICATED ? s->coarse + b->offset : NULL;
}

const char *store_brick_file(struct store *s, int64_t id)
{
    const struct store_brick *b = store_brick(s, id);
    if (!b)
        return NULL;
    if (b->shard == STORE_REPLICATED)
        return s->coarse_path;
    if (!s->shard_path[b->shard])
        s->shard_path[b->shard] = shard_name(s->dir, b->shard);
    return s->shard_path[b->shard];
}

int store_check_brick(const struct store *s, int64_t id, const void *buf)
{
    const struct store_brick *b = &s->bricks[id];
    uint32_t c = crc32c(0, buf, (size_t)b->size);
    if (c == b->crc)
        return 0;
    /* the file the payload lives in (a shard not opened here yet: its
     * default name) */
    char dflt[64] = "";
    const char *file = b->shard == STORE_REPLICATED ? s->coarse_path : s->shard_path[b->shard];
    if (!file)
        snprintf(dflt, sizeof dflt, "/shard-%04d.bwd", b->shard);
    return bw_error(BW_ECHECKSUM, "%s%s: offset %llu: brick %lld (level %d at %d,%d,%d): "
                    "CRC 0x%08x, index says 0x%08x", file ? file : s->dir, dflt,
                    (unsigned long long)b->offset, (long long)id, b->level, b->g[0], b->g[1],
                    b->g[2], c, b->crc);
}

int store_read_brick(struct store *s, int64_t id, void *buf, size_t bufsize)
{
    const struct store_brick *b = store_brick(s, id);
    if (!b)
        return bw_error(BW_EARG, "%s: brick %lld does not exist", s->dir, (long long)id);
    if (bufsize < b->size)
        return bw_error(BW_EARG, "brick %lld: buffer of %zu bytes, needs %llu", (long long)id,
                        bufsize, (unsigned long long)b->size);
    if (b->shard == STORE_REPLICATED) {
        memcpy(buf, s->coarse + b->offset, (size_t)b->size);
        return store_check_brick(s, id, buf);
    }
    int rc = store_open_shard(s, b->shard);
    if (rc < 0)
        return rc;
    if ((rc = read_all(s->shard_fd[b->shard], buf, (size_t)b->size, b->offset,
                       s->shard_path[b->shard])) < 0)
        return rc;
    return store_check_brick(s, id, buf);
}

/* x rounded up to a multiple of STORE_DIRECT_ALIGN. */
static uint64_t align_up(uint64_t x)
{
    return (x + STORE_DIRECT_ALIGN - 1) / STORE_DIRECT_ALIGN * STORE_DIRECT_ALIGN;
}

/* A direct read the file system refused: through the page cache, and the
 * brick's pages dropped behind it, as if it had not passed through. */
static int read_dropped(struct store *s, int64_t id, void *buf, size_t bufsize)
{
    int rc = store_read_brick(s, id, buf, bufsize);
    store_drop_brick(s, id);
    return rc;
}

/* len bytes at offset off of shard's file, past the page cache, into bounce
 * (aligned reads around them): 0 with *data at the first byte; 1 when the
 * file system refused (EINVAL at read time, or a short read mid-file): read
 * through the page cache instead; negative with message. */
static int pread_direct(struct store *s, int shard, uint64_t off, uint64_t len, void *bounce,
                        size_t bounce_size, const char **data)
{
    uint64_t lo = off / STORE_DIRECT_ALIGN * STORE_DIRECT_ALIGN, hi = align_up(off + len);
    if ((uintptr_t)bounce % STORE_DIRECT_ALIGN != 0 || bounce_size < hi - lo)
        return bw_error(BW_EARG, "%s: direct read of %llu bytes at offset %llu needs %llu "
                        "aligned bytes, bounce buffer has %zu", s->shard_path[shard],
                        (unsigned long long)len, (unsigned long long)off,
                        (unsigned long long)(hi - lo), bounce_size);
    const char *path = s->shard_path[shard];
    uint64_t need = off + len - lo, got = 0;
    while (got < need) {
        ssize_t r = pread(s->direct_fd[shard], (char *)bounce + got, (size_t)(hi - lo - got),
                          (off_t)(lo + got));
        if (r < 0 && errno == EINTR)
            continue;
        if (r < 0 && errno == EINVAL)
            return 1;
        if (r < 0)
            return bw_error(BW_EIO, "%s: direct read of %llu bytes at offset %llu failed: %s",
                            path, (unsigned long long)(hi - lo - got),
                            (unsigned long long)(lo + got), strerror(errno));
        if (r == 0)
            return bw_error(BW_EFORMAT, "%s: truncated: needs %llu more bytes at offset %llu",
                            path, (unsigned long long)(need - got),
                            (unsigned long long)(lo + got));
        got += (uint64_t)r;
        if (got % STORE_DIRECT_ALIGN != 0 && got < need)
            return 1;
    }
    *data = (const char *)bounce + (off - lo);
    return 0;
}

int store_read_brick_direct(struct store *s, int64_t id, void *buf, size_t bufsize,
                            void *bounce, size_t bounce_size)
{
    const struct store_brick *b = store_brick(s, id);
    if (!b || b->shard == STORE_REPLICATED || s->shard_fd[b->shard] < 0)
        return store_read_brick(s, id, buf, bufsize);
    if (s->direct_fd[b->shard] < 0)
        return read_dropped(s, id, buf, bufsize);
    if (bufsize < b->size)
        return bw_error(BW_EARG, "brick %lld: buffer of %zu bytes, needs %llu", (long long)id,
                        bufsize, (unsigned long long)b->size);
    const char *p;
    int rc = pread_direct(s, b->shard, b->offset, b->size, bounce, bounce_size, &p);
    if (rc > 0)
        return read_dropped(s, id, buf, bufsize);
    if (rc < 0)
        return rc;
    memcpy(buf, p, (size_t)b->size);
    return store_check_brick(s, id, buf);
}

/* Bytes of the run ids[0..n) when it can be one direct request: sharded
 * bricks of one shard open for direct reads, each at the offset where the
 * one before ends; else 0. */
static uint64_t run_bytes(const struct store *s, const int64_t *ids, int n)
{
    const struct store_brick *b0 = store_brick(s, ids[0]);
    if (!b0 || b0->shard == STORE_REPLICATED || s->shard_fd[b0->shard] < 0 ||
        s->direct_fd[b0->shard] < 0)
        return 0;
    uint64_t end = b0->offset + b0->size;
    for (int i = 1; i < n; i++) {
        const struct store_brick *b = store_brick(s, ids[i]);
        if (!b || b->shard != b0->shard || b->offset != end)
            return 0;
        end += b->size;
    }
    return end - b0->offset;
}

void store_read_run_direct(struct store *s, const int64_t *ids, int n, void *const *bufs,
                           void *bounce, size_t bounce_size,
                           void (*done)(void *ctx, int i, int rc), void *ctx)
{
    uint64_t len = n > 1 ? run_bytes(s, ids, n) : 0;
    const struct store_brick *b0 = store_brick(s, ids[0]);
    const char *p = NULL;
    int rc = len ? pread_direct(s, b0->shard, b0->offset, len, bounce, bounce_size, &p) : 1;
    for (int i = 0; i < n; i++) {
        const struct store_brick *b = store_brick(s, ids[i]);
        if (rc > 0) {               /* brick by brick, as store_read_brick_direct */
            size_t size = b ? (size_t)b->size : 0;
            done(ctx, i, len ? read_dropped(s, ids[i], bufs[i], size)
                             : store_read_brick_direct(s, ids[i], bufs[i], size, bounce,
                                                       bounce_size));
        } else if (rc < 0) {
            done(ctx, i, rc);       /* the message stays recorded */
        } else {
            memcpy(bufs[i], p, (size_t)b->size);
            p += b->size;
            done(ctx, i, store_check_brick(s, ids[i], bufs[i]));
        }
    }
}

size_t store_direct_bounce_size(const struct store *s)
{
    size_t m = 0;
    for (int64_t i = 0; i < s->lay.nbricks; i++)
        if (s->bricks[i].shard != STORE_REPLICATED && s->bricks[i].size > m)
            m = (size_t)s->bricks[i].size;
    return (size_t)align_up(m + STORE_DIRECT_ALIGN);   /* an unaligned start spans one more */
}

size_t store_direct_run_bounce_size(const struct store *s, size_t run_bytes)
{
    size_t one = store_direct_bounce_size(s);
    size_t run = (size_t)align_up((uint64_t)run_bytes + STORE_DIRECT_ALIGN);
    return run > one ? run : one;
}

void store_drop_brick(struct store *s, int64_t id)
{
    const struct store_brick *b = store_brick(s, id);
    if (b && b->shard != STORE_REPLICATED && s->shard_fd[b->shard] >= 0)
        (void)posix_fadvise(s->shard_fd[b->shard], (off_t)b->offset, (off_t)b->size,
                            POSIX_FADV_DONTNEED);
}

#define STORE_ADVISE_PIECE ((uint64_t)4 << 20)

struct advise_run {
    int shard;
    uint64_t lo, hi;
};

static int run_cmp(const void *a, const void *b)
{
    const struct advise_run *x = a, *y = b;
    if (x->shard != y->shard)
        return x->shard < y->shard ? -1 : 1;
    return x->lo < y->lo ? -1 : x->lo > y->lo;
}

int64_t store_advise(struct store *s, const int64_t *ids, int64_t n)
{
    if (n <= 0)
        return 0;
    struct advise_run *r = malloc(sizeof *r * (size_t)n);
    if (!r)
        return 0;
    int64_t m = 0;
    for (int64_t i = 0; i < n; i++) {
        const struct store_brick *b = store_brick(s, ids[i]);
        if (!b || b->shard == STORE_REPLICATED || s->shard_fd[b->shard] < 0)
            continue;
        r[m++] = (struct advise_run){b->shard, b->offset, b->offset + b->size};
    }
    qsort(r, (size_t)m, sizeof *r, run_cmp);
    int64_t bytes = 0;
    for (int64_t i = 0; i < m;) {
        struct advise_run u = r[i++];
        while (i < m && r[i].shard == u.shard && r[i].lo <= u.hi) {
            if (r[i].hi > u.hi)
                u.hi = r[i].hi;
            i++;
        }
        /* the kernel reads at most its readahead size (8 MiB here) of one
         * WILLNEED: longer runs go in pieces */
        for (uint64_t lo = u.lo; lo < u.hi; lo += STORE_ADVISE_PIECE) {
            uint64_t len = u.hi - lo < STORE_ADVISE_PIECE ? u.hi - lo : STORE_ADVISE_PIECE;
            (void)posix_fadvise(s->shard_fd[u.shard], (off_t)lo, (off_t)len, POSIX_FADV_WILLNEED);
        }
        bytes += (int64_t)(u.hi - u.lo);
    }
    free(r);
    return bytes;
}

/* ---- writing ---- */

/* Payload writes go through a queue to a writer thread, so copying into
 * the page cache overlaps the bricker's work on the other core.  At most
 * WRITE_QUEUE_BYTES wait in the queue; the first write error is kept and
 * reported by the next put or by the commit. */
#define WRITE_QUEUE_BYTES (16u << 20)

struct write_item {
    struct write_item *next;
    int f;                     /* file index */
    uint64_t off;
    size_t n;
    void *data;                /* malloc'ed; freed by the writer thread */
};

struct write_queue {
    pthread_mutex_t lock;
    pthread_cond_t nonempty, space;
    struct write_item *head, *tail;
    size_t bytes;
    int stop, failed, running;
    char msg[1024];
    pthread_t thread;
};

struct store_writer {
    char *dir, *tmp;
    struct store_meta meta;
    struct oct_layout lay;
    struct store_brick *bricks;
    uint64_t *file_bytes;      /* [0] coarse, [1+s] shard s */
    int *fd;                   /* same indexing */
    char **path;
    struct write_queue q;
    const volatile int *cancel;
};

static void *writer_main(void *arg)
{
    struct store_writer *w = arg;
    struct write_queue *q = &w->q;
    pthread_mutex_lock(&q->lock);
    for (;;) {
        while (!q->head && !q->stop)
            pthread_cond_wait(&q->nonempty, &q->lock);
        struct write_item *it = q->head;
        if (!it)
            break;
        q->head = it->next;
        if (!q->head)
            q->tail = NULL;
        int failed = q->failed;
        pthread_mutex_unlock(&q->lock);
        int rc = failed ? 0 : write_all(w->fd[it->f], it->data, it->n, it->off, w->path[it->f]);
        pthread_mutex_lock(&q->lock);
        if (rc < 0 && !q->failed) {
            q->failed = 1;
            snprintf(q->msg, sizeof q->msg, "%s", bw_errmsg());
        }
        q->bytes -= it->n;
        free(it->data);
        free(it);
        pthread_cond_signal(&q->space);
    }
    pthread_mutex_unlock(&q->lock);
    return NULL;
}

/* Waits until every queued write is done and stops the thread; returns the
 * first write error (with its message), if any. */
static int queue_finish(struct store_writer *w)
{
    struct write_queue *q = &w->q;
    if (!q->running)
        return 0;
    pthread_mutex_lock(&q->lock);
    q->stop = 1;
    pthread_cond_signal(&q->nonempty);
    pthread_mutex_unlock(&q->lock);
    pthread_join(q->thread, NULL);
    q->running = 0;
    pthread_mutex_destroy(&q->lock);
    pthread_cond_destroy(&q->nonempty);
    pthread_cond_destroy(&q->space);
    return q->failed ? bw_error(BW_EIO, "%s", q->msg) : 0;
}

static int remove_tree(const char *dir)
{
    DIR *d = opendir(dir);
    if (!d)
        return errno == ENOENT ? 0 : -1;
    struct dirent *e;
    while ((e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
            continue;
        char *p = path_join(dir, e->d_name);
        if (p) {
            unlink(p);
            free(p);
        }
    }
    closedir(d);
    return rmdir(dir);
}

static void random_uuid(uint8_t u[16])
{
    int fd = open("/dev/urandom", O_RDONLY | O_CLOEXEC);
    if (fd < 0 || read(fd, u, 16) != 16) {
        uint64_t t = (uint64_t)time(NULL) ^ (uint64_t)getpid() << 32;
        for (int i = 0; i < 16; i++)
            u[i] = (uint8_t)(t >> (8 * (i % 8))) ^ (uint8_t)(i * 37);
    }
    if (fd >= 0)
        close(fd);
}

static void writer_free(struct store_writer *w)
{
    if (!w)
        return;
    queue_finish(w);
    for (int f = 0; f <= w->meta.nshards && w->fd; f++) {
        if (w->fd[f] >= 0)
            close(w->fd[f]);
        if (w->path)
            free(w->path[f]);
    }
    free(w->fd);
    free(w->path);
    free(w->file_bytes);
    free(w->bricks);
    free(w->dir);
    free(w->tmp);
    free(w);
}

struct store_writer *store_writer_create(const char *dir, const struct store_meta *meta,
                                         size_t replicated_max, int force)
{
    struct store_writer *w = calloc(1, sizeof *w);
    if (!w) {
        bw_error(BW_ENOMEM, "no memory");
        return NULL;
    }
    w->meta = *meta;
    if (!stored_type_ok(meta->type)) {
        bw_error(BW_EARG, "%s: stored type %s is not u8, u16 or rgba8", dir, bw_type_name(meta->type));
        goto fail;
    }
    if (meta->nshards < 1 || meta->nshards > MAX_SHARDS) {
        bw_error(BW_EARG, "--shards: %d not in 1..%d", meta->nshards, MAX_SHARDS);
        goto fail;
    }
    if (oct_layout_init_policy(&w->lay, meta->dims, meta->spacing, meta->brick, meta->policy) < 0)
        goto fail;
    struct stat st;
    if (!force && lstat(dir, &st) == 0) {
        bw_error(BW_EIO, "%s: already exists (use --force to replace it)", dir);
        goto fail;
    }
    int nf = meta->nshards + 1;
    w->dir = strdup(dir);
    size_t tl = strlen(dir) + 32;
    w->tmp = malloc(tl);
    w->bricks = calloc((size_t)w->lay.nbricks, sizeof *w->bricks);
    w->file_bytes = calloc((size_t)nf, sizeof *w->file_bytes);
    w->fd = malloc(sizeof *w->fd * (size_t)nf);
    w->path = calloc((size_t)nf, sizeof *w->path);
    if (!w->dir || !w->tmp || !w->bricks || !w->file_bytes || !w->fd || !w->path) {
        bw_error(BW_ENOMEM, "%s: no memory for the brick table", dir);
        goto fail;
    }
    for (int f = 0; f < nf; f++)
        w->fd[f] = -1;
    snprintf(w->tmp, tl, "%s.tmp.%ld", dir, (long)getpid());
    int vsize = (int)bw_type_size(meta->type);
    if (plan_layout(&w->lay, vsize, meta->nshards, replicated_max, &w->meta.nreplicated,
                    w->bricks, w->file_bytes) < 0)
        goto fail;
    random_uuid(w->meta.uuid);

    remove_tree(w->tmp);
    if (mkdir(w->tmp, 0755) < 0) {
        bw_error(BW_EIO, "%s: cannot create: %s", w->tmp, strerror(errno));
        goto fail;
    }
    for (int f = 0; f < nf; f++) {
        w->path[f] = f == 0 ? path_join(w->tmp, "coarse.bwd") : shard_name(w->tmp, f - 1);
        if (!w->path[f]) {
            bw_error(BW_ENOMEM, "no memory");
            goto fail_rm;
        }
        w->fd[f] = open(w->path[f], O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
        if (w->fd[f] < 0 || ftruncate(w->fd[f], (off_t)w->file_bytes[f]) < 0) {
            bw_error(BW_EIO, "%s: cannot create %llu bytes: %s", w->path[f],
                     (unsigned long long)w->file_bytes[f], strerror(errno));
            goto fail_rm;
        }
    }
    pthread_mutex_init(&w->q.lock, NULL);
    pthread_cond_init(&w->q.nonempty, NULL);
    pthread_cond_init(&w->q.space, NULL);
    if (pthread_create(&w->q.thread, NULL, writer_main, w) != 0) {
        bw_error(BW_EIO, "%s: cannot start the writer thread", dir);
        pthread_mutex_destroy(&w->q.lock);
        pthread_cond_destroy(&w->q.nonempty);
        pthread_cond_destroy(&w->q.space);
        goto fail_rm;
    }
    w->q.running = 1;
    return w;
fail_rm:
    store_writer_abort(w);
    return NULL;
fail:
    writer_free(w);
    return NULL;
}

const struct oct_layout *store_writer_layout(const struct store_writer *w) { return &w->lay; }

const struct store_meta *store_writer_meta(const struct store_writer *w) { return &w->meta; }

const struct store_brick *store_writer_brick(const struct store_writer *w, int64_t id)
{
    return id >= 0 && id < w->lay.nbricks ? &w->bricks[id] : NULL;
}

uint64_t store_writer_bytes(const struct store_writer *w)
{
    uint64_t t = 0;
    for (int64_t i = 0; i < w->lay.nbricks; i++)
        t += w->bricks[i].size;
    return t;
}

int store_writer_put_owned(struct store_writer *w, int64_t id, uint64_t off, void *data,
                           size_t n)
{
    const struct store_brick *b = &w->bricks[id];
    struct write_item *it = NULL;
    if (off + n > b->size) {
        free(data);
        return bw_error(BW_ERANGE, "brick %lld: write of %zu bytes at %llu past its %llu bytes",
                        (long long)id, n, (unsigned long long)off, (unsigned long long)b->size);
    }
    if (!(it = malloc(sizeof *it))) {
        free(data);
        return bw_error(BW_ENOMEM, "no memory for a write");
    }
    it->next = NULL;
    it->f = b->shard == STORE_REPLICATED ? 0 : 1 + b->shard;
    it->off = b->offset + off;
    it->n = n;
    it->data = data;
    struct write_queue *q = &w->q;
    pthread_mutex_lock(&q->lock);
    while (q->bytes > WRITE_QUEUE_BYTES && !q->failed)
        pthread_cond_wait(&q->space, &q->lock);
    int failed = q->failed;
    if (!failed) {
        if (q->tail)
            q->tail->next = it;
        else
            q->head = it;
        q->tail = it;
        q->bytes += n;
        pthread_cond_signal(&q->nonempty);
    }
    pthread_mutex_unlock(&q->lock);
    if (failed) {
        free(it->data);
        free(it);
        return bw_error(BW_EIO, "%s", q->msg);
    }
    return 0;
}

int store_writer_put(struct store_writer *w, int64_t id, uint64_t off,
                     const void *data, size_t n)
{
    void *copy = malloc(n ? n : 1);
    if (!copy)
        return bw_error(BW_ENOMEM, "no memory for a %zu-byte write", n);
    memcpy(copy, data, n);
    return store_writer_put_owned(w, id, off, copy, n);
}

void store_writer_set_cancel(struct store_writer *w, const volatile int *flag)
{
    w->cancel = flag;
}

void store_writer_writeback(struct store_writer *w)
{
#ifdef SYNC_FILE_RANGE_WRITE
    for (int f = 0; f <= w->meta.nshards; f++)
        sync_file_range(w->fd[f], 0, 0, SYNC_FILE_RANGE_WRITE);
#else
    (void)w;
#endif
}

void store_writer_brick_channels(struct store_writer *w, int64_t id,
                                 const uint8_t cmin[4], const uint8_t cmax[4])
{
    memcpy(w->bricks[id].cmin, cmin, 4);
    memcpy(w->bricks[id].cmax, cmax, 4);
}

void store_writer_brick_done(struct store_writer *w, int64_t id, uint16_t vmin,
                             uint16_t vmax, uint32_t crc)
{
    w->bricks[id].vmin = vmin;
    w->bricks[id].vmax = vmax;
    w->bricks[id].crc = crc;
}

static int sync_dir(const char *dir)
{
    int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0)
        return bw_error(BW_EIO, "%s: cannot open directory: %s", dir, strerror(errno));
    int rc = fsync(fd);
    close(fd);
    return rc < 0 ? bw_error(BW_EIO, "%s: fsync: %s", dir, strerror(errno)) : 0;
}

static int write_index(struct store_writer *w, const char *json)
{
    const struct oct_layout *lay = &w->lay;
    size_t jn = strlen(json);
    size_t len = INDEX_HEADER + (size_t)lay->nlevels * LEVEL_ENTRY +
                 (size_t)lay->nbricks * BRICK_ENTRY + jn;
    unsigned char *buf = calloc(1, len);
    if (!buf)
        return bw_error(BW_ENOMEM, "no memory for a %zu-byte index", len);
    const struct store_meta *m = &w->meta;
    memcpy(buf, INDEX_MAGIC, 8);
    put32(buf + 8, STORE_VERSION);
    put32(buf + 12, INDEX_HEADER);
    put32(buf + 16, LEVEL_ENTRY);
    put32(buf + 20, BRICK_ENTRY);
    put32(buf + 24, (uint32_t)lay->nlevels);
    put32(buf + 28, (uint32_t)m->nshards);
    put64(buf + 32, (uint64_t)lay->nbricks);
    for (int a = 0; a < 3; a++) {
        put64(buf + 40 + 8 * a, (uint64_t)m->dims[a]);
        putf64(buf + 64 + 8 * a, m->spacing[a]);
    }
    put32(buf + 88, (uint32_t)m->brick);
    put32(buf + 92, (uint32_t)m->type);
    put32(buf + 96, (uint32_t)m->input_type);
    put32(buf + 100, (uint32_t)m->nreplicated);
    putf64(buf + 104, m->map_lo);
    putf64(buf + 112, m->map_hi);
    memcpy(buf + 120, m->uuid, 16);
    put64(buf + 136, jn);
    put64(buf + 144, len);
    unsigned char *p = buf + INDEX_HEADER;
    for (int l = 0; l < lay->nlevels; l++, p += LEVEL_ENTRY) {
        const struct oct_level *lv = &lay->level[l];
        uint64_t bytes = 0;
        for (int64_t i = 0; i < lv->count; i++)
            bytes += w->bricks[lv->first + i].size;
        for (int a = 0; a < 3; a++) {
            put64(p + 8 * a, (uint64_t)lv->dims[a]);
            put64(p + 24 + 8 * a, (uint64_t)lv->nbricks[a]);
        }
        put64(p + 48, (uint64_t)lv->count);
        put64(p + 56, bytes);
    }
    for (int64_t id = 0; id < lay->nbricks; id++, p += BRICK_ENTRY) {
        const struct store_brick *b = &w->bricks[id];
        put32(p, (uint32_t)b->level);
        for (int a = 0; a < 3; a++) {
            put32(p + 4 + 4 * a, (uint32_t)b->g[a]);
            putf32(p + 16 + 4 * a, b->box_lo[a]);
            putf32(p + 28 + 4 * a, b->box_hi[a]);
        }
        put16(p + 40, b->vmin);
        put16(p + 42, b->vmax);
        put32(p + 44, (uint32_t)b->shard);
        put64(p + 48, b->offset);
        put32(p + 56, (uint32_t)b->size);
        put32(p + 60, b->crc);
        memcpy(p + 64, b->cmin, 4);
        memcpy(p + 68, b->cmax, 4);
    }
    memcpy(p, json, jn);
    put32(buf + 152, crc32c(0, buf + INDEX_HEADER, len - INDEX_HEADER));
    put32(buf + 156, crc32c(0, buf, 156));

    char *path = path_join(w->tmp, "index.bwi");
    int rc = -BW_ENOMEM;
    int fd = path ? open(path, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644) : -1;
    if (!path)
        bw_error(BW_ENOMEM, "no memory");
    else if (fd < 0)
        rc = bw_error(BW_EIO, "%s: cannot create: %s", path, strerror(errno));
    else if ((rc = write_all(fd, buf, len, 0, path)) == 0 && fsync(fd) < 0)
        rc = bw_error(BW_EIO, "%s: fsync: %s", path, strerror(errno));
    if (fd >= 0)
        close(fd);
    free(path);
    free(buf);
    return rc;
}

int store_writer_commit(struct store_writer *w, const char *json)
{
    int rc = queue_finish(w);
    for (int f = 0; f <= w->meta.nshards && rc == 0; f++) {
        unsigned char h[SHARD_HEADER];
        uint64_t n = 0;
        for (int64_t i = 0; i < w->lay.nbricks; i++)
            n += (w->bricks[i].shard == (f == 0 ? STORE_REPLICATED : f - 1));
        encode_shard_header(h, f == 0 ? STORE_REPLICATED : f - 1, w->meta.nshards,
                            w->meta.uuid, w->file_bytes[f], n);
        rc = write_all(w->fd[f], h, SHARD_HEADER, 0, w->path[f]);
        if (rc == 0 && fsync(w->fd[f]) < 0)
            rc = bw_error(BW_EIO, "%s: fsync: %s", w->path[f], strerror(errno));
    }
    if (rc == 0)
        rc = write_index(w, json);
    if (rc == 0)
        rc = sync_dir(w->tmp);
    if (rc == 0 && w->cancel && *w->cancel)
        rc = bw_error(BW_EIO, "interrupted by signal %d; no store written", *w->cancel);
    char *old = NULL;
    struct stat st;
    if (rc == 0 && lstat(w->dir, &st) == 0) {
        /* --force: move the old store aside, put the new one in, drop the old. */
        size_t n = strlen(w->dir) + 32;
        old = malloc(n);
        if (!old)
            rc = bw_error(BW_ENOMEM, "no memory");
        else {
            snprintf(old, n, "%s.old.%ld", w->dir, (long)getpid());
            if (rename(w->dir, old) < 0)
                rc = bw_error(BW_EIO, "%s: cannot move the old store aside: %s", w->dir, strerror(errno));
        }
    }
    if (rc == 0 && rename(w->tmp, w->dir) < 0)
        rc = bw_error(BW_EIO, "%s: cannot rename %s into place: %s", w->dir, w->tmp, strerror(errno));
    if (rc == 0) {
        char *parent = strdup(w->dir);
        if (parent) {
            char *slash = strrchr(parent, '/');
            if (slash == parent)
                slash[1] = '\0';
            else if (slash)
                *slash = '\0';
            else
                strcpy(parent, ".");
            rc = sync_dir(parent);
            free(parent);
        }
        if (old)
            remove_tree(old);
        free(old);
        writer_free(w);
        return rc;
    }
    free(old);
    store_writer_abort(w);
    return rc;
}

void store_writer_abort(struct store_writer *w)
{
    if (!w)
        return;
    /* drop what is still queued and stop the writer before the files close;
     * the caller's error message stays as it is */
    if (w->q.running) {
        char keep[1024];
        snprintf(keep, sizeof keep, "%s", bw_errmsg());
        pthread_mutex_lock(&w->q.lock);
        w->q.failed = 1;
        pthread_mutex_unlock(&w->q.lock);
        queue_finish(w);
        bw_error(BW_EIO, "%s", keep);
    }
    for (int f = 0; f <= w->meta.nshards && w->fd; f++)
        if (w->fd[f] >= 0) {
            close(w->fd[f]);
            w->fd[f] = -1;
        }
    if (w->tmp)
        remove_tree(w->tmp);
    writer_free(w);
}
