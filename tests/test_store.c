/*
 * test_store.c - the brick store and the bricker, without any reader:
 * volumes are made in memory, bricked, committed, reopened and compared
 * voxel for voxel (u8, u16, rgba8 channel by channel); checksums must catch
 * every single flipped bit; version-1 stores still open.
 */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "bricker.h"
#include "crc32c.h"
#include "octree.h"
#include "store.h"

#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <math.h>

static char tmpdir[256];

static int setup_dir(void **state)
{
    (void)state;
    snprintf(tmpdir, sizeof tmpdir, "/tmp/bw_test_store_XXXXXX");
    return mkdtemp(tmpdir) ? 0 : -1;
}

static int teardown_dir(void **state)
{
    (void)state;
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", tmpdir);
    return system(cmd) == 0 ? 0 : -1;
}

static uint32_t lcg(uint32_t *s) { return *s = *s * 1664525u + 1013904223u; }

/* A volume with smooth structure plus noise, so averages are not trivial. */
static void *make_volume(const int64_t d[3], int vsize, uint32_t seed)
{
    size_t n = (size_t)(d[0] * d[1] * d[2]);
    void *v = malloc(n * (size_t)vsize + 1);
    for (size_t i = 0; i < n; i++) {
        uint32_t r = lcg(&seed) >> 16;
        uint32_t val = (uint32_t)((i * 37) % 1000) * 50 + (r & 0x3ff);
        if (vsize == 4)
            for (int c = 0; c < 4; c++)  /* channels of unlike structure */
                ((uint8_t *)v)[4 * i + (size_t)c] =
                    (uint8_t)((val >> (4 + c)) + (uint32_t)c * 77u + (r >> (2 * c) & 7));
        else if (vsize == 1)
            ((uint8_t *)v)[i] = (uint8_t)(val >> 8);
        else
            ((uint16_t *)v)[i] = (uint16_t)val;
    }
    return v;
}

static int row_mode;   /* test_round_trip_* run both bricker modes */

static struct store *build(const char *name, const int64_t d[3], int vsize, int brick,
                           int shards, const void *vol, size_t repl)
{
    char dir[400];
    snprintf(dir, sizeof dir, "%s/%s", tmpdir, name);
    struct store_meta m = {0};
    memcpy(m.dims, d, sizeof m.dims);
    m.spacing[0] = 1.0; m.spacing[1] = 0.5; m.spacing[2] = 2.0;
    m.brick = brick;
    m.type = vsize == 1 ? BW_U8 : vsize == 4 ? BW_RGBA8 : BW_U16;
    m.input_type = m.type;
    m.map_hi = vsize == 2 ? 65535 : 255;
    m.nshards = shards;
    struct store_writer *w = store_writer_create(dir, &m, repl, 1);
    assert_non_null(w);
    struct bricker *b = bricker_create(w, m.type, row_mode);
    assert_non_null(b);
    size_t slice = (size_t)(d[0] * d[1]) * (size_t)vsize;
    for (int64_t z = 0; z < d[2]; z++)
        assert_int_equal(bricker_slice(b, (const char *)vol + (size_t)z * slice), 0);
    assert_int_equal(bricker_finish(b), 0);
    bricker_destroy(b);
    assert_int_equal(store_writer_commit(w, "{\"test\":true}"), 0);
    struct store *s = store_open(dir);
    if (!s)
        fail_msg("store_open: %s", bw_errmsg());
    return s;
}

static unsigned get_voxel(const void *p, int vsize, size_t i)
{
    if (vsize == 4) {
        uint32_t v;
        memcpy(&v, (const uint8_t *)p + 4 * i, 4);
        return v;
    }
    return vsize == 1 ? ((const uint8_t *)p)[i] : ((const uint16_t *)p)[i];
}

/* Channel c of voxel i (grey: c = 0, the value). */
static unsigned get_chan(const void *p, int vsize, size_t i, int c)
{
    return vsize == 4 ? ((const uint8_t *)p)[4 * i + (size_t)c] : get_voxel(p, vsize, i);
}

/* Reassembles level l from its bricks, checking shared voxels agree. */
static void *assemble(struct store *s, int l)
{
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[l];
    int vsize = (int)bw_type_size(store_meta(s)->type);
    size_t n = (size_t)(lv->dims[0] * lv->dims[1] * lv->dims[2]);
    void *out = calloc(n, (size_t)vsize);
    char *seen = calloc(n, 1);
    size_t cap = (size_t)lay->brick * lay->brick * lay->brick * (size_t)vsize;
    void *buf = malloc(cap);
    for (int64_t i = 0; i < lv->count; i++) {
        int64_t id = lv->first + i, g[3], v0[3], c[3];
        int lev;
        assert_int_equal(store_read_brick(s, id, buf, cap), 0);
        oct_brick_coords(lay, id, &lev, g);
        oct_brick_voxels(lay, lev, g, v0, c);
        unsigned lo = 65535, hi = 0, clo[4] = {255, 255, 255, 255}, chi[4] = {0, 0, 0, 0};
        uint32_t llo = UINT32_MAX, lhi = 0;
        for (int64_t z = 0; z < c[2]; z++)
            for (int64_t y = 0; y < c[1]; y++)
                for (int64_t x = 0; x < c[0]; x++) {
                    unsigned v = get_voxel(buf, vsize, (size_t)((z * c[1] + y) * c[0] + x));
                    size_t k = (size_t)(((v0[2] + z) * lv->dims[1] + v0[1] + y) * lv->dims[0] + v0[0] + x);
                    if (seen[k])
                        assert_int_equal(get_voxel(out, vsize, k), v); /* shared voxel */
                    seen[k] = 1;
                    if (vsize == 4) {
                        uint8_t px[4];
                        memcpy(px, &v, 4);
                        memcpy((uint8_t *)out + 4 * k, px, 4);
                        /* luminance x 10000 from the Rec. 709 weights */
                        uint32_t lum = 2126u * px[0] + 7152u * px[1] + 722u * px[2];
                        llo = lum < llo ? lum : llo;
                        lhi = lum > lhi ? lum : lhi;
                        for (int ch = 0; ch < 4; ch++) {
                            clo[ch] = px[ch] < clo[ch] ? px[ch] : clo[ch];
                            chi[ch] = px[ch] > chi[ch] ? px[ch] : chi[ch];
                        }
                        continue;
                    }
                    if (vsize == 1)
                        ((uint8_t *)out)[k] = (uint8_t)v;
                    else
                        ((uint16_t *)out)[k] = (uint16_t)v;
                    lo = v < lo ? v : lo;
                    hi = v > hi ? v : hi;
                }
        const struct store_brick *sb = store_brick(s, id);
        if (vsize == 4) {
            lo = llo / 10000;
            hi = (lhi + 9999) / 10000;
            for (int ch = 0; ch < 4; ch++) {
                assert_int_equal(sb->cmin[ch], clo[ch]);
                assert_int_equal(sb->cmax[ch], chi[ch]);
            }
        } else {
            for (int ch = 0; ch < 4; ch++)
                assert_true(sb->cmin[ch] == 0 && sb->cmax[ch] == 0);
        }
        assert_int_equal(sb->vmin, lo);
        assert_int_equal(sb->vmax, hi);
    }
    for (size_t k = 0; k < n; k++)
        assert_true(seen[k]);
    free(seen);
    free(buf);
    return out;
}

static void check_store(const int64_t d[3], int vsize, int brick, int shards)
{
    void *vol = make_volume(d, vsize, (uint32_t)(d[0] * 7 + d[1] * 3 + d[2] + brick));
    struct store *s = build("rt", d, vsize, brick, shards, vol, 1024);
    const struct oct_layout *lay = store_layout(s);
    int L = lay->nlevels - 1;
    void *fine = assemble(s, L);
    assert_memory_equal(fine, vol, (size_t)(d[0] * d[1] * d[2]) * (size_t)vsize);
    /* each coarse voxel is the rounded mean of its (up to 8) children */
    for (int l = L; l > 0; l--) {
        void *coarse = assemble(s, l - 1);
        const struct oct_level *f = &lay->level[l], *c = &lay->level[l - 1];
        int hx = c->shift[0] > f->shift[0], hy = c->shift[1] > f->shift[1], hz = c->shift[2] > f->shift[2];
        for (int64_t z = 0; z < c->dims[2]; z++)
            for (int64_t y = 0; y < c->dims[1]; y++)
                for (int64_t x = 0; x < c->dims[0]; x++)
                for (int ch = 0; ch < (vsize == 4 ? 4 : 1); ch++) {
                    unsigned sum = 0, cnt = 0;
                    for (int dz = 0; dz <= hz; dz++)
                        for (int dy = 0; dy <= hy; dy++)
                            for (int dx = 0; dx <= hx; dx++) {
                                int64_t fx = hx ? 2 * x + dx : x, fy = hy ? 2 * y + dy : y,
                                        fz = hz ? 2 * z + dz : z;
                                if (fx >= f->dims[0] || fy >= f->dims[1] || fz >= f->dims[2])
                                    continue;
                                sum += get_chan(fine, vsize, (size_t)((fz * f->dims[1] + fy) * f->dims[0] + fx), ch);
                                cnt++;
                            }
                    unsigned want = (sum + cnt / 2) / cnt;
                    assert_int_equal(get_chan(coarse, vsize,
                                              (size_t)((z * c->dims[1] + y) * c->dims[0] + x), ch), want);
                }
        free(fine);
        fine = coarse;
    }
    free(fine);
    free(vol);
    store_close(s);
}

static void test_round_trip_table(void **state)
{
    (void)state;
    static const struct { int64_t d[3]; int vsize, brick, shards; } cases[] = {
        {{1, 1, 1}, 2, 8, 1},   {{1, 1, 1}, 1, 64, 3},  {{7, 300, 5}, 2, 8, 2},
        {{7, 300, 5}, 1, 16, 4}, {{33, 17, 9}, 2, 4, 3}, {{2, 2, 2}, 2, 2, 1},
        {{64, 64, 64}, 2, 64, 1}, {{65, 64, 63}, 1, 32, 5}, {{40, 3, 1}, 2, 8, 2},
        {{1, 1, 1}, 4, 8, 1},   {{33, 17, 9}, 4, 4, 3}, {{65, 31, 20}, 4, 16, 2},
        {{40, 3, 1}, 4, 8, 2},
    };
    for (row_mode = 0; row_mode <= 1; row_mode++)
        for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
            check_store(cases[i].d, cases[i].vsize, cases[i].brick, cases[i].shards);
}

static void test_round_trip_257(void **state)
{
    (void)state;
    int64_t d[3] = {257, 257, 257};
    row_mode = 1;
    check_store(d, 2, 64, 3);
    row_mode = 0;
    check_store(d, 2, 64, 3);
}

static char *file_path(const char *name, const char *file)
{
    static char p[600];
    snprintf(p, sizeof p, "%s/%s/%s", tmpdir, name, file);
    return p;
}

static void flip_bit(const char *path, long byte, int bit)
{
    int fd = open(path, O_RDWR);
    assert_true(fd >= 0);
    unsigned char c;
    assert_int_equal(pread(fd, &c, 1, byte), 1);
    c ^= (unsigned char)(1u << bit);
    assert_int_equal(pwrite(fd, &c, 1, byte), 1);
    close(fd);
}

static void test_checksums_catch_every_bit(void **state)
{
    (void)state;
    int64_t d[3] = {9, 8, 7};
    void *vol = make_volume(d, 2, 99);
    struct store *s = build("crc", d, 2, 4, 2, vol, 0);  /* only the root replicated */
    /* a sharded brick: flip each bit of its payload in turn */
    int64_t id = store_layout(s)->nbricks - 1;
    const struct store_brick *b = store_brick(s, id);
    assert_true(b->shard >= 0);
    char shard[32];
    snprintf(shard, sizeof shard, "shard-%04d.bwd", b->shard);
    char *sp = strdup(file_path("crc", shard));
    size_t cap = 4096;
    void *buf = malloc(cap);
    assert_int_equal(store_read_brick(s, id, buf, cap), 0);
    for (uint64_t byte = 0; byte < b->size; byte++)
        for (int bit = 0; bit < 8; bit++) {
            flip_bit(sp, (long)(b->offset + byte), bit);
            assert_int_equal(store_read_brick(s, id, buf, cap), -BW_ECHECKSUM);
            assert_non_null(strstr(bw_errmsg(), "CRC"));
            assert_int_equal(strncmp(bw_errmsg(), sp, strlen(sp)), 0);  /* file once */
            assert_null(strstr(bw_errmsg() + strlen(sp), sp));
            flip_bit(sp, (long)(b->offset + byte), bit);
        }
    assert_int_equal(store_read_brick(s, id, buf, cap), 0);
    store_close(s);
    /* every bit of the index: the store must refuse to open */
    char *ip = strdup(file_path("crc", "index.bwi"));
    struct stat st;
    assert_int_equal(stat(ip, &st), 0);
    for (long byte = 0; byte < st.st_size; byte++)
        for (int bit = 0; bit < 8; bit++) {
            flip_bit(ip, byte, bit);
            struct store *bad = store_open(file_path("crc", ""));
            if (bad)
                fail_msg("index bit %ld.%d flipped but the store opened", byte, bit);
            flip_bit(ip, byte, bit);
        }
    /* and every bit of the replicated part: a header bit refuses the store,
     * a payload bit is the brick's CRC mismatch when it is read, named by
     * file and offset (the store still opens, so a renderer can draw
     * around the brick) */
    char *cp = strdup(file_path("crc", "coarse.bwd"));
    s = store_open(file_path("crc", ""));
    assert_non_null(s);
    const struct store_brick *root = store_brick(s, 0);
    uint64_t roff = root->offset, rsize = root->size;
    char want[512];
    assert_non_null(strstr(store_brick_file(s, 0), "/coarse.bwd"));
    snprintf(want, sizeof want, "%s: offset %llu: brick 0 (level 0 at 0,0,0): CRC 0x",
             store_brick_file(s, 0), (unsigned long long)roff);
    store_close(s);
    for (uint64_t byte = 0; byte < 64 + rsize; byte++) {
        long at = (long)(byte < 64 ? byte : roff + byte - 64);
        for (int bit = 0; bit < 8; bit++) {
            flip_bit(cp, at, bit);
            struct store *c = store_open(file_path("crc", ""));
            if (byte < 64) {
                assert_null(c);
            } else {
                assert_non_null(c);
                assert_int_equal(store_read_brick(c, 0, buf, cap), -BW_ECHECKSUM);
                assert_memory_equal(bw_errmsg(), want, strlen(want));
                store_close(c);
            }
            flip_bit(cp, at, bit);
        }
    }
    assert_non_null(s = store_open(file_path("crc", "")));
    store_close(s);
    free(ip);
    free(cp);
    free(sp);
    free(buf);
    free(vol);
}

static void test_shards_balanced(void **state)
{
    (void)state;
    for (int S = 2; S <= 8; S++) {
        struct store_meta m = {0};
        m.dims[0] = m.dims[1] = m.dims[2] = 512;
        m.spacing[0] = m.spacing[1] = m.spacing[2] = 1;
        m.brick = 64;
        m.type = m.input_type = BW_U16;
        m.map_hi = 65535;
        m.nshards = S;
        char dir[400];
        snprintf(dir, sizeof dir, "%s/bal%d", tmpdir, S);
        struct store_writer *w = store_writer_create(dir, &m, STORE_REPLICATED_MAX, 1);
        assert_non_null(w);
        const struct oct_layout *lay = store_writer_layout(w);
        int64_t count[8] = {0};
        for (int64_t id = 0; id < lay->nbricks; id++) {
            int sh = store_writer_brick(w, id)->shard;
            if (sh >= 0)
                count[sh]++;
        }
        int64_t lo = count[0], hi = count[0];
        for (int k = 1; k < S; k++) {
            lo = count[k] < lo ? count[k] : lo;
            hi = count[k] > hi ? count[k] : hi;
        }
        assert_true(lo > 0);
        assert_true((double)hi / (double)lo <= 1.1);
        /* any aligned 2x2x2 block of leaf bricks touches min(8, S) shards */
        const struct oct_level *lv = &lay->level[lay->nlevels - 1];
        for (int64_t z = 0; z + 1 < lv->nbricks[2]; z += 2)
            for (int64_t y = 0; y + 1 < lv->nbricks[1]; y += 2)
                for (int64_t x = 0; x + 1 < lv->nbricks[0]; x += 2) {
                    int mask = 0;
                    for (int k = 0; k < 8; k++) {
                        int64_t g[3] = {x + (k & 1), y + (k >> 1 & 1), z + (k >> 2)};
                        mask |= 1 << store_writer_brick(w, oct_brick_id(lay, lay->nlevels - 1, g))->shard;
                    }
                    assert_int_equal(__builtin_popcount((unsigned)mask), S < 8 ? S : 8);
                }
        store_writer_abort(w);
        struct stat st;
        assert_int_not_equal(stat(dir, &st), 0);  /* nothing left behind */
    }
}

static void test_flat_volume_layout(void **state)
{
    (void)state;
    struct oct_layout o;
    int64_t d[3] = {4000, 3000, 23};
    double sp[3] = {1, 1, 1};
    assert_int_equal(oct_layout_init(&o, d, sp, 64), 0);
    /* 4000 -> 2000 -> 1000 -> 500 -> 250 -> 125 -> 63: seven levels, no more */
    assert_int_equal(o.nlevels, 7);
    assert_int_equal(o.level[0].count, 1);
    assert_true(o.level[1].dims[0] > 64);
    const struct oct_level *f = &o.level[6];
    assert_int_equal(f->nbricks[0], 64);   /* ceil(3999/63) */
    assert_int_equal(f->nbricks[1], 48);   /* ceil(2999/63) */
    assert_int_equal(f->nbricks[2], 1);    /* 23 voxels deep: one brick, not padded */
    assert_int_equal(oct_brick_bytes(&o, f->first, 2), 64 * 64 * 23 * 2);
    /* z keeps halving until it is 1, then stays */
    assert_int_equal(o.level[0].dims[2], 1);
    assert_int_equal(o.level[2].dims[2], 2);
    /* total payload stays within the overlap + pyramid overhead (< 1.25x) */
    uint64_t total = 0;
    for (int64_t id = 0; id < o.nbricks; id++)
        total += oct_brick_bytes(&o, id, 2);
    assert_true((double)total < 1.25 * 4000.0 * 3000 * 23 * 2);
}

static void test_owner_boxes_tile_the_volume(void **state)
{
    (void)state;
    static const int64_t dims[][3] = {{1, 1, 1}, {7, 300, 5}, {65, 64, 63}, {100, 9, 2}, {32, 32, 32}, {31, 33, 47}};
    for (size_t c = 0; c < sizeof dims / sizeof dims[0]; c++) {
        struct oct_layout o;
        double sp[3] = {0.5, 1, 2};
        assert_int_equal(oct_layout_init(&o, dims[c], sp, 16), 0);
        double vlo[3], vhi[3];
        oct_volume_box(&o, vlo, vhi);
        int *parents = calloc((size_t)o.nbricks, sizeof *parents);
        for (int l = 0; l < o.nlevels; l++) {
            double vol = 0;
            for (int64_t i = 0; i < o.level[l].count; i++) {
                double lo[3], hi[3], dlo[3], dhi[3];
                oct_owner_box(&o, o.level[l].first + i, lo, hi);
                oct_data_box(&o, o.level[l].first + i, dlo, dhi);
                for (int a = 0; a < 3; a++) {
                    assert_true(lo[a] < hi[a]);
                    assert_true(dlo[a] <= lo[a] && hi[a] <= dhi[a]);
                }
                vol += (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
                /* children's data boxes nest inside the parent's */
                int64_t ch[OCT_MAX_CHILDREN];
                int nc = oct_children(&o, o.level[l].first + i, ch);
                for (int k = 0; k < nc; k++)
                    parents[ch[k]]++;
                for (int k = 0; k < nc; k++) {
                    double clo[3], chi[3];
                    oct_data_box(&o, ch[k], clo, chi);
                    for (int a = 0; a < 3; a++)
                        assert_true(clo[a] >= dlo[a] && chi[a] <= dhi[a]);
                }
            }
            double want = (vhi[0] - vlo[0]) * (vhi[1] - vlo[1]) * (vhi[2] - vlo[2]);
            assert_true(fabs(vol - want) <= 1e-9 * want);
        }
        /* every brick below the root has exactly one parent */
        for (int64_t id = 1; id < o.nbricks; id++)
            assert_int_equal(parents[id], 1);
        free(parents);
    }
}

static void test_bad_store_inputs(void **state)
{
    (void)state;
    assert_null(store_open("/nonexistent/store"));
    assert_non_null(strstr(bw_errmsg(), "/nonexistent/store"));
    /* a store that exists is not replaced without force */
    int64_t d[3] = {4, 4, 4};
    void *vol = make_volume(d, 1, 5);
    struct store *s = build("exists", d, 1, 4, 1, vol, 4096);
    store_close(s);
    struct store_meta m = {0};
    memcpy(m.dims, d, sizeof d);
    m.spacing[0] = m.spacing[1] = m.spacing[2] = 1;
    m.brick = 4; m.type = m.input_type = BW_U8; m.map_hi = 255; m.nshards = 1;
    char dir[400];
    snprintf(dir, sizeof dir, "%s/exists", tmpdir);
    assert_null(store_writer_create(dir, &m, 0, 0));
    assert_non_null(strstr(bw_errmsg(), "already exists"));
    /* unwritable location */
    assert_null(store_writer_create("/proc/brickwall/store", &m, 0, 0));
    assert_non_null(strstr(bw_errmsg(), "/proc/brickwall/store"));
    /* a foreign shard: copy another store's shard over ours */
    struct store *a = build("fa", d, 1, 2, 2, vol, 0);
    struct store *b = build("fb", d, 1, 2, 2, vol, 0);
    store_close(a);
    store_close(b);
    char cmd[1200];
    snprintf(cmd, sizeof cmd, "cp '%s/fb/shard-0001.bwd' '%s/fa/shard-0001.bwd'", tmpdir, tmpdir);
    assert_int_equal(system(cmd), 0);
    a = store_open(file_path("fa", ""));
    assert_non_null(a);
    assert_int_equal(store_open_shard(a, 0), 0);
    assert_true(store_open_shard(a, 1) < 0);
    assert_non_null(strstr(bw_errmsg(), "uuid"));
    store_close(a);
    /* a truncated shard */
    snprintf(cmd, sizeof cmd, "truncate -s -1 '%s/fb/shard-0000.bwd'", tmpdir);
    assert_int_equal(system(cmd), 0);
    b = store_open(file_path("fb", ""));
    assert_non_null(b);
    assert_true(store_open_shard(b, 0) < 0);
    assert_non_null(strstr(bw_errmsg(), "file bytes"));
    store_close(b);
    free(vol);
}

/* Rewrites store `name` (grey) as version 1 wrote it: 64-byte brick entries,
 * version 1 in every header, checksums recomputed. */
static void make_version1(const char *name, int nshards)
{
    char *ip = strdup(file_path(name, "index.bwi"));
    FILE *f = fopen(ip, "rb");
    assert_non_null(f);
    unsigned char *b = malloc(1 << 20);
    size_t n = fread(b, 1, 1 << 20, f);
    fclose(f);
    uint32_t nlevels, nbricks;
    memcpy(&nlevels, b + 24, 4);
    memcpy(&nbricks, b + 32, 4);
    unsigned char *o = malloc(n);
    size_t head = 160 + (size_t)nlevels * 64, m = head;
    memcpy(o, b, head);
    for (uint32_t i = 0; i < nbricks; i++, m += 64)
        memcpy(o + m, b + head + (size_t)i * 72, 64);
    memcpy(o + m, b + head + (size_t)nbricks * 72, n - head - (size_t)nbricks * 72);
    m += n - head - (size_t)nbricks * 72;
    uint32_t v1 = 1, e64 = 64, c;
    uint64_t len = m;
    memcpy(o + 8, &v1, 4);
    memcpy(o + 20, &e64, 4);
    memcpy(o + 144, &len, 8);
    c = crc32c(0, o + 160, m - 160);
    memcpy(o + 152, &c, 4);
    c = crc32c(0, o, 156);
    memcpy(o + 156, &c, 4);
    assert_non_null(f = fopen(ip, "wb"));
    assert_int_equal(fwrite(o, 1, m, f), m);
    fclose(f);
    for (int k = -1; k < nshards; k++) {
        char nm[32];
        snprintf(nm, sizeof nm, k < 0 ? "coarse.bwd" : "shard-%04d.bwd", k);
        int fd = open(file_path(name, nm), O_RDWR);
        unsigned char h[64];
        assert_true(fd >= 0);
        assert_int_equal(pread(fd, h, 64, 0), 64);
        memcpy(h + 8, &v1, 4);
        c = crc32c(0, h, 60);
        memcpy(h + 60, &c, 4);
        assert_int_equal(pwrite(fd, h, 64, 0), 64);
        close(fd);
    }
    free(ip);
    free(b);
    free(o);
}

/* A version-1 grey store opens and reads the same voxels and ranges; a
 * version from the future is refused in one line naming the field. */
static void test_version1_store(void **state)
{
    (void)state;
    int64_t d[3] = {21, 10, 9};
    void *vol = make_volume(d, 2, 17);
    row_mode = 1;
    struct store *s = build("v1", d, 2, 8, 2, vol, 0);
    void *want = assemble(s, store_layout(s)->nlevels - 1);
    store_close(s);
    make_version1("v1", 2);
    s = store_open(file_path("v1", ""));
    if (!s)
        fail_msg("version-1 store refused: %s", bw_errmsg());
    void *got = assemble(s, store_layout(s)->nlevels - 1);
    assert_memory_equal(got, vol, (size_t)(d[0] * d[1] * d[2]) * 2);
    assert_memory_equal(got, want, (size_t)(d[0] * d[1] * d[2]) * 2);
    store_close(s);
    free(got);
    free(want);

    /* a version from the future: refused, one line naming index.bwi and
     * 'version' */
    char *ip = strdup(file_path("v1", "index.bwi"));
    int fd = open(ip, O_RDWR);
    unsigned char h[160];
    uint32_t v3 = STORE_VERSION + 1, c;
    assert_true(fd >= 0);
    assert_int_equal(pread(fd, h, 160, 0), 160);
    memcpy(h + 8, &v3, 4);
    c = crc32c(0, h, 156);
    memcpy(h + 156, &c, 4);
    assert_int_equal(pwrite(fd, h, 160, 0), 160);
    close(fd);
    assert_null(store_open(file_path("v1", "")));
    char want_msg[128];
    snprintf(want_msg, sizeof want_msg, "index.bwi: field 'version': %d, this build reads 1..%d",
             STORE_VERSION + 1, STORE_VERSION);
    assert_non_null(strstr(bw_errmsg(), want_msg));
    assert_null(strchr(bw_errmsg(), '\n'));
    free(ip);
    free(vol);
}

/* A u16 store with stored 0 as no data (version 3): the meta and count
 * come back from the JSON, every coarser level is the rounded mean of the
 * valid voxels under it (0 where none), the value range is the valid one;
 * a no_data entry that is not stored 0, or on a u8 store, is refused in
 * one line. */
static struct store *build_nodata(const char *name, const int64_t d[3], int vsize,
                                  const void *vol, const char *json)
{
    char dir[400];
    snprintf(dir, sizeof dir, "%s/%s", tmpdir, name);
    struct store_meta m = {0};
    memcpy(m.dims, d, sizeof m.dims);
    m.spacing[0] = m.spacing[1] = m.spacing[2] = 1.0;
    m.brick = 4;
    m.type = vsize == 1 ? BW_U8 : BW_U16;
    m.input_type = BW_F32;
    m.map_lo = -1;
    m.map_hi = 65534;              /* stored s = s - 1 + ... input */
    m.nshards = 1;
    m.nodata = vsize == 2;
    struct store_writer *w = store_writer_create(dir, &m, 0, 1);
    assert_non_null(w);
    struct bricker *b = bricker_create(w, m.type, 1);
    assert_non_null(b);
    size_t slice = (size_t)(d[0] * d[1]) * (size_t)vsize;
    for (int64_t z = 0; z < d[2]; z++)
        assert_int_equal(bricker_slice(b, (const char *)vol + (size_t)z * slice), 0);
    assert_int_equal(bricker_finish(b), 0);
    bricker_destroy(b);
    assert_int_equal(store_writer_commit(w, json), 0);
    return store_open(dir);
}

static void test_nodata_store(void **state)
{
    (void)state;
    int64_t d[3] = {9, 7, 5};
    size_t n = (size_t)(d[0] * d[1] * d[2]);
    uint16_t *vol = malloc(n * 2);
    int64_t holes = 0;
    assert_non_null(vol);
    for (size_t i = 0; i < n; i++) {
        /* holes in a pattern that leaves some 2x2x2 blocks empty, some mixed */
        int64_t x = (int64_t)i % d[0], y = (int64_t)i / d[0] % d[1];
        int hole = x < 2 || (x + y) % 3 == 0;
        vol[i] = hole ? 0 : (uint16_t)(1 + (i * 7919) % 60000);
        holes += hole;
    }
    vol[40] = 1;                   /* the valid minimum, stored 1 */
    char json[128];
    snprintf(json, sizeof json, "{\"no_data\":{\"stored\":0,\"voxels\":%lld}}",
             (long long)holes);
    struct store *s = build_nodata("nd", d, 2, vol, json);
    if (!s)
        fail_msg("store_open: %s", bw_errmsg());
    assert_int_equal(store_meta(s)->nodata, 1);
    assert_int_equal(store_meta(s)->nodata_voxels, holes);
    double lo, hi;
    store_value_range(s, &lo, &hi);
    assert_true(fabs(lo - store_to_input(s, 1)) < 1e-9);
    const struct oct_layout *lay = store_layout(s);
    int L = lay->nlevels - 1;
    uint16_t *fine = assemble(s, L);
    assert_memory_equal(fine, vol, n * 2);
    int mixed = 0;
    for (int l = L - 1; l >= 0; l--) {
        const struct oct_level *f = &lay->level[l + 1], *c = &lay->level[l];
        uint16_t *got = assemble(s, l);
        int sh[3];
        for (int a = 0; a < 3; a++)
            sh[a] = c->dims[a] < f->dims[a];
        for (int64_t z = 0; z < c->dims[2]; z++)
            for (int64_t y = 0; y < c->dims[1]; y++)
                for (int64_t x = 0; x < c->dims[0]; x++) {
                    uint32_t sum = 0, cnt = 0, all = 0;
                    for (int k = 0; k <= sh[2]; k++)
                        for (int j = 0; j <= sh[1]; j++)
                            for (int i = 0; i <= sh[0]; i++) {
                                int64_t fx = (sh[0] ? 2 * x : x) + i;
                                int64_t fy = (sh[1] ? 2 * y : y) + j;
                                int64_t fz = (sh[2] ? 2 * z : z) + k;
                                if (fx >= f->dims[0] || fy >= f->dims[1] || fz >= f->dims[2])
                                    continue;
                                uint16_t v = fine[(fz * f->dims[1] + fy) * f->dims[0] + fx];
                                sum += v;
                                cnt += v != 0;
                                all++;
                            }
                    mixed += cnt > 0 && cnt < all;
                    assert_int_equal(got[(z * c->dims[1] + y) * c->dims[0] + x],
                                     cnt ? (sum + cnt / 2) / cnt : 0);
                }
        free(fine);
        fine = got;
    }
    assert_true(mixed > 0);
    free(fine);
    store_close(s);

    /* Refused: no_data other than stored 0, a bad count, a u8 store. */
    static const struct { const char *json; int vsize; const char *msg; } bad[] = {
        {"{\"no_data\":{\"stored\":5,\"voxels\":1}}", 2, "field 'no_data.stored': must be 0"},
        {"{\"no_data\":{\"stored\":0,\"voxels\":-1}}", 2,
         "field 'no_data.voxels': must be a whole number >= 0"},
        {"{\"no_data\":{\"stored\":0,\"voxels\":1.5}}", 2,
         "field 'no_data.voxels': must be a whole number >= 0"},
        {"{\"no_data\":{\"stored\":0,\"voxels\":3}}", 1,
         "field 'no_data': only a u16 store has a no-data value (stored type u8)"},
    };
    uint8_t *vol8 = calloc(n, 1);
    assert_non_null(vol8);
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        assert_null(build_nodata("ndbad", d, bad[i].vsize, bad[i].vsize == 1 ?
                                 (const void *)vol8 : (const void *)vol, bad[i].json));
        assert_non_null(strstr(bw_errmsg(), bad[i].msg));
        assert_non_null(strstr(bw_errmsg(), "index.bwi"));
        assert_null(strchr(bw_errmsg(), '\n'));
    }
    free(vol8);
    free(vol);
}

/* store_set_scalar: vmin/vmax follow the chosen channel of an rgba8 store
 * and come back to luminance; a grey store takes only luminance. */
static void test_scalar_ranges(void **state)
{
    (void)state;
    int64_t d[3] = {19, 12, 10};
    void *vol = make_volume(d, 4, 3);
    row_mode = 0;
    struct store *s = build("scalar", d, 4, 8, 1, vol, 1 << 20);
    const struct oct_layout *lay = store_layout(s);
    assert_int_equal(store_get_scalar(s), STORE_LUMINANCE);
    for (int c = STORE_R; c <= STORE_A; c++) {
        assert_int_equal(store_set_scalar(s, (enum store_scalar)c), 0);
        for (int64_t id = 0; id < lay->nbricks; id++) {
            const struct store_brick *b = store_brick(s, id);
            assert_int_equal(b->vmin, b->cmin[c - 1]);
            assert_int_equal(b->vmax, b->cmax[c - 1]);
        }
    }
    assert_int_equal(store_set_scalar(s, STORE_LUMINANCE), 0);
    for (int64_t id = 0; id < lay->nbricks; id++) {
        const struct store_brick *b = store_brick(s, id);
        assert_true(b->vmin == b->lmin && b->vmax == b->lmax && b->lmin <= b->lmax);
    }
    float w[4];
    store_scalar_weights(STORE_LUMINANCE, w);
    assert_true(w[0] == 0.2126f && w[1] == 0.7152f && w[2] == 0.0722f && w[3] == 0.0f);
    store_scalar_weights(STORE_B, w);
    assert_true(w[0] == 0.0f && w[1] == 0.0f && w[2] == 1.0f && w[3] == 0.0f);
    enum store_scalar sc;
    assert_int_equal(store_scalar_parse("a", &sc), 0);
    assert_int_equal(sc, STORE_A);
    assert_int_equal(store_scalar_parse("lum", &sc), -BW_EARG);
    store_close(s);
    free(vol);
    vol = make_volume(d, 1, 3);
    s = build("scalar8", d, 1, 8, 1, vol, 1 << 20);
    assert_int_equal(store_set_scalar(s, STORE_LUMINANCE), 0);
    assert_int_equal(store_set_scalar(s, STORE_G), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "--opacity-from g: "));
    assert_non_null(strstr(bw_errmsg(), "scalar8 is a grey store (u8)"));
    store_close(s);
    free(vol);
}

/* A store made under the old rule (every axis halved, OCT_HALVE_ALL) at a
 * spacing where the rules differ opens with that layout, and one made now
 * with OCT_HALVE_NARROW's; each round-trips its voxels at every level. */
static void test_layout_policies_open(void **state)
{
    (void)state;
    int64_t d[3] = {40, 36, 20};
    uint16_t *vol = malloc((size_t)(d[0] * d[1] * d[2]) * 2);
    assert_non_null(vol);
    for (int64_t i = 0; i < d[0] * d[1] * d[2]; i++)
        vol[i] = (uint16_t)(i * 2654435761u >> 16);
    for (int pol = 0; pol < 2; pol++) {
        struct store_meta m = {0};
        memcpy(m.dims, d, sizeof m.dims);
        m.spacing[0] = 1; m.spacing[1] = 1; m.spacing[2] = 4;
        m.brick = 8;
        m.type = m.input_type = BW_U16;
        m.map_hi = 65535;
        m.nshards = 2;
        m.policy = pol ? OCT_HALVE_ALL : OCT_HALVE_NARROW;
        char dir[400];
        snprintf(dir, sizeof dir, "%s/policy%d", tmpdir, pol);
        struct store_writer *w = store_writer_create(dir, &m, 4096, 1);
        assert_non_null(w);
        struct bricker *b = bricker_create(w, m.type, 0);
        assert_non_null(b);
        for (int64_t z = 0; z < d[2]; z++)
            assert_int_equal(bricker_slice(b, vol + z * d[0] * d[1]), 0);
        assert_int_equal(bricker_finish(b), 0);
        bricker_destroy(b);
        assert_int_equal(store_writer_commit(w, "{}"), 0);
        struct store *s = store_open(dir);
        if (!s)
            fail_msg("store_open: %s", bw_errmsg());
        struct oct_layout want;
        assert_int_equal(oct_layout_init_policy(&want, d, m.spacing, 8, m.policy), 0);
        const struct oct_layout *lay = store_layout(s);
        assert_int_equal(store_meta(s)->policy, m.policy);
        assert_int_equal(lay->policy, m.policy);
        assert_int_equal(lay->nlevels, want.nlevels);
        for (int l = 0; l < want.nlevels; l++)
            for (int a = 0; a < 3; a++) {
                assert_int_equal(lay->level[l].dims[a], want.level[l].dims[a]);
                assert_int_equal(lay->level[l].shift[a], want.level[l].shift[a]);
            }
        /* z is 4x wider: NARROW keeps it at 20 voxels for two levels, ALL
         * halves it at once (20, 10, 5) */
        int F = lay->nlevels - 1;
        assert_int_equal(lay->level[F - 1].dims[2], pol ? 10 : 20);
        assert_int_equal(lay->level[F - 2].dims[2], pol ? 5 : 20);
        /* every level's bricks agree with their neighbours and the finest is
         * the input */
        void *fine = assemble(s, F);
        assert_memory_equal(fine, vol, (size_t)(d[0] * d[1] * d[2]) * 2);
        free(fine);
        for (int l = 0; l < F; l++)
            free(assemble(s, l));
        store_close(s);
    }
    free(vol);
}

static void test_crc32c_known_value(void **state)
{
    (void)state;
    assert_int_equal(crc32c(0, "123456789", 9), 0xE3069283u);
    /* incremental equals one shot */
    unsigned char buf[1000];
    for (int i = 0; i < 1000; i++)
        buf[i] = (unsigned char)(i * 7 + 3);
    uint32_t one = crc32c(0, buf, 1000), inc = crc32c(crc32c(0, buf, 333), buf + 333, 667);
    assert_int_equal(one, inc);
    /* RFC 3720's vectors, by both paths */
    unsigned char z[32] = {0}, f[32];
    memset(f, 0xff, sizeof f);
    assert_int_equal(crc32c(0, z, 32), 0x8A9136AAu);
    assert_int_equal(crc32c_portable(0, z, 32), 0x8A9136AAu);
    assert_int_equal(crc32c(0, f, 32), 0x62A8AB43u);
    assert_int_equal(crc32c_portable(0, f, 32), 0x62A8AB43u);
}

/* The three-lane path (buffers of 24 KiB and more) gives what the table
 * gives, at every length around its block edges, from odd addresses, and
 * continued from any split. */
static void test_crc32c_long_buffers(void **state)
{
    (void)state;
    enum { N = 5 * 24576 + 4096 };
    unsigned char *buf = malloc(N + 8);
    assert_non_null(buf);
    uint32_t x = 12345;
    for (int i = 0; i < N + 8; i++) {
        x = x * 1103515245u + 12345u;
        buf[i] = (unsigned char)(x >> 16);
    }
    const size_t lens[] = {24575, 24576, 24577, 24583, 49151, 49152, 49160, 73728 + 3,
                           5 * 24576, N};
    for (size_t l = 0; l < sizeof lens / sizeof *lens; l++)
        for (int off = 0; off < 8; off += 3) {
            uint32_t want = crc32c_portable(0, buf + off, lens[l]);
            assert_int_equal(crc32c(0, buf + off, lens[l]), want);
            size_t cut = lens[l] / 3 + 5;   /* continued: a lane block on each side or not */
            assert_int_equal(crc32c(crc32c(0, buf + off, cut), buf + off + cut, lens[l] - cut), want);
        }
    free(buf);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_crc32c_known_value),
        cmocka_unit_test(test_crc32c_long_buffers),
        cmocka_unit_test(test_flat_volume_layout),
        cmocka_unit_test(test_owner_boxes_tile_the_volume),
        cmocka_unit_test(test_round_trip_table),
        cmocka_unit_test(test_round_trip_257),
        cmocka_unit_test(test_checksums_catch_every_bit),
        cmocka_unit_test(test_shards_balanced),
        cmocka_unit_test(test_bad_store_inputs),
        cmocka_unit_test(test_version1_store),
        cmocka_unit_test(test_scalar_ranges),
        cmocka_unit_test(test_layout_policies_open),
        cmocka_unit_test(test_nodata_store),
    };
    return cmocka_run_group_tests(tests, setup_dir, teardown_dir);
}
