/*
 * test_histo.c - the store histogram (src/histo.h).  Raw volumes of odd
 * sizes (u8 random, u16 random, a constant) are made into stores whose
 * levels are all replicated: the finest level's histogram must equal the
 * one counted straight from the input file, and every coarser level's the
 * one counted from that level assembled whole from its bricks (shared
 * voxels written twice, counted once).  Also: the default level is the
 * finest replicated one, a level in the shards is refused, a damaged
 * replicated brick is left out and counted, and the JSON says the same.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "histo.h"
#include "prep.h"
#include "scratch.h"

#include <cjson/cJSON.h>
#include <stdint.h>
#include <string.h>

struct rawcase {
    const char *name;
    int64_t dims[3];
    enum bw_type type;
    int brick;
    int constant;          /* every voxel this value (when > 0) */
};

static const struct rawcase cases[] = {
    {"u8", {37, 29, 23}, BW_U8, 8, 0},
    {"u16", {33, 17, 41}, BW_U16, 16, 0},
    {"flat", {40, 30, 1}, BW_U16, 8, 0},
    {"const", {19, 19, 19}, BW_U8, 8, 77},
};

static uint32_t lcg(uint32_t *s)
{
    *s = *s * 1664525u + 1013904223u;
    return *s >> 8;
}

/* Writes the raw input; returns its values as u16 (the caller frees). */
static uint16_t *write_raw(const struct rawcase *c, const char *path)
{
    size_t n = (size_t)(c->dims[0] * c->dims[1] * c->dims[2]), vs = bw_type_size(c->type);
    uint16_t *v = malloc(n * sizeof *v);
    unsigned char *b = malloc(n * vs);
    uint32_t s = 12345;
    assert_true(v && b);
    for (size_t i = 0; i < n; i++) {
        /* a smooth part and noise, so averaging spreads the values */
        unsigned x = c->type == BW_U8 ? (unsigned)((i % 200) + lcg(&s) % 56)
                                      : (unsigned)(((i * 37) % 50000) + lcg(&s) % 15000);
        v[i] = (uint16_t)(c->constant ? (unsigned)c->constant : x);
        if (vs == 1) {
            b[i] = (unsigned char)v[i];
        } else {
            b[2 * i] = (unsigned char)(v[i] & 255);
            b[2 * i + 1] = (unsigned char)(v[i] >> 8);
        }
    }
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(b, vs, n, f), n);
    fclose(f);
    free(b);
    return v;
}

static struct store *make(const struct rawcase *c, size_t replicated_max, uint16_t **vals)
{
    char raw[256], dir[256];
    snprintf(raw, sizeof raw, "%s/%s.raw", scratch, c->name);
    snprintf(dir, sizeof dir, "%s/%s_%zu.store", scratch, c->name, replicated_max);
    uint16_t *v = write_raw(c, raw);
    struct prep_opts o = {0};
    o.vol.path = raw;
    memcpy(o.vol.dims, c->dims, sizeof o.vol.dims);
    o.vol.type = c->type;
    o.out = dir;
    o.brick = c->brick;
    o.shards = 2;
    o.replicated_max = replicated_max;
    o.force = 1;
    struct prep_result r;
    if (prep_store(&o, &r) < 0)
        fail_msg("prep %s: %s", c->name, bw_errmsg());
    struct store *s = store_open(dir);
    if (!s)
        fail_msg("open %s: %s", dir, bw_errmsg());
    if (vals)
        *vals = v;
    else
        free(v);
    return s;
}

/* The header's binning, written out again. */
static int bin_of(unsigned v, unsigned mn, unsigned mx)
{
    if (mx == mn || v <= mn)
        return 0;
    long b = (long)(v - mn) * HISTO_BINS / (long)(mx - mn);
    return b > HISTO_BINS - 1 ? HISTO_BINS - 1 : (int)b;
}

/* Level `level` assembled from its bricks (every voxel written by each
 * brick holding it), as u16. */
static uint16_t *assemble(struct store *s, int level)
{
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[level];
    size_t vs = bw_type_size(store_meta(s)->type);
    uint16_t *out = malloc(sizeof *out * (size_t)(lv->dims[0] * lv->dims[1] * lv->dims[2]));
    unsigned char *buf = malloc((size_t)lay->brick * (size_t)lay->brick * (size_t)lay->brick * 2);
    assert_true(out && buf);
    for (int64_t id = lv->first; id < lv->first + lv->count; id++) {
        int l;
        int64_t g[3], v0[3], n[3];
        oct_brick_coords(lay, id, &l, g);
        oct_brick_voxels(lay, l, g, v0, n);
        assert_int_equal(store_read_brick(s, id, buf, store_brick(s, id)->size), 0);
        for (int64_t z = 0; z < n[2]; z++)
            for (int64_t y = 0; y < n[1]; y++)
                for (int64_t x = 0; x < n[0]; x++) {
                    size_t k = (size_t)((z * n[1] + y) * n[0] + x);
                    unsigned v = vs == 1 ? buf[k] : (unsigned)(buf[2 * k] | buf[2 * k + 1] << 8);
                    out[((v0[2] + z) * lv->dims[1] + v0[1] + y) * lv->dims[0] + v0[0] + x] =
                        (uint16_t)v;
                }
    }
    free(buf);
    return out;
}

static void count(const uint16_t *v, int64_t n, unsigned mn, unsigned mx, int64_t *bins)
{
    memset(bins, 0, sizeof *bins * HISTO_BINS);
    for (int64_t i = 0; i < n; i++)
        bins[bin_of(v[i], mn, mx)]++;
}

static void test_levels_match_oracles(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof cases / sizeof *cases; k++) {
        const struct rawcase *c = &cases[k];
        uint16_t *in;
        struct store *s = make(c, (size_t)64 << 20, &in);   /* every level replicated */
        const struct oct_layout *lay = store_layout(s);
        assert_int_equal(store_meta(s)->nreplicated, lay->nlevels);
        int64_t nin = c->dims[0] * c->dims[1] * c->dims[2];
        unsigned mn = 65535, mx = 0;
        for (int64_t i = 0; i < nin; i++) {
            mn = in[i] < mn ? in[i] : mn;
            mx = in[i] > mx ? in[i] : mx;
        }
        int64_t want[HISTO_BINS];
        struct histo h;
        /* the default: the finest replicated level, here the input itself */
        assert_int_equal(histo_store(s, -1, &h), 0);
        assert_int_equal(h.level, lay->nlevels - 1);
        assert_int_equal(h.voxels, nin);
        assert_int_equal(h.damaged_bricks, 0);
        assert_true(h.lo == mn && h.hi == mx);   /* identity mapping */
        count(in, nin, mn, mx, want);
        assert_memory_equal(h.bins, want, sizeof want);
        for (int l = 0; l < lay->nlevels; l++) {
            const struct oct_level *lv = &lay->level[l];
            int64_t n = lv->dims[0] * lv->dims[1] * lv->dims[2];
            uint16_t *whole = assemble(s, l);
            assert_int_equal(histo_store(s, l, &h), 0);
            assert_int_equal(h.level, l);
            assert_memory_equal(h.dims, lv->dims, sizeof h.dims);
            assert_int_equal(h.voxels, n);
            count(whole, n, mn, mx, want);
            assert_memory_equal(h.bins, want, sizeof want);
            free(whole);
        }
        if (c->constant)
            assert_int_equal(h.bins[0], h.voxels);
        free(in);
        store_close(s);
    }
}

static void test_shards_refused_and_json(void **state)
{
    (void)state;
    struct store *s = make(&cases[0], 1, NULL);   /* the root only */
    struct histo h;
    assert_int_equal(store_meta(s)->nreplicated, 1);
    assert_int_equal(histo_store(s, 1, &h), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "level 1 is not replicated"));
    assert_int_equal(histo_store(s, -1, &h), 0);
    assert_int_equal(h.level, 0);
    char *js = NULL;
    assert_int_equal(histo_json(&h, &js), 0);
    cJSON *j = cJSON_Parse(js);
    assert_non_null(j);
    cJSON *bins = cJSON_GetObjectItem(j, "bins");
    assert_int_equal(cJSON_GetArraySize(bins), HISTO_BINS);
    double sum = 0;
    for (int i = 0; i < HISTO_BINS; i++) {
        double b = cJSON_GetArrayItem(bins, i)->valuedouble;
        assert_true(b == (double)h.bins[i]);
        sum += b;
    }
    assert_true(sum == (double)h.voxels);
    assert_true(cJSON_GetObjectItem(j, "voxels")->valuedouble == (double)h.voxels);
    assert_int_equal(cJSON_GetObjectItem(j, "level")->valueint, 0);
    assert_true(cJSON_GetObjectItem(j, "lo")->valuedouble == h.lo);
    assert_true(cJSON_GetObjectItem(j, "hi")->valuedouble == h.hi);
    cJSON_Delete(j);
    free(js);
    store_close(s);
}

static void test_damaged_brick_left_out(void **state)
{
    (void)state;
    const struct rawcase *c = &cases[1];
    struct store *s = make(c, (size_t)64 << 20, NULL);
    const struct oct_layout *lay = store_layout(s);
    int level = lay->nlevels - 1;
    int64_t id = lay->level[level].first;   /* brick (0,0,0): all its voxels its own */
    const struct store_brick *b = store_brick(s, id);
    int64_t g[3] = {0, 0, 0}, v0[3], n[3];
    oct_brick_voxels(lay, level, g, v0, n);
    uint64_t off = b->offset + 5;
    char dir[256], path[300];
    snprintf(dir, sizeof dir, "%s", store_dir(s));
    store_close(s);
    /* flip one byte of that brick in coarse.bwd */
    snprintf(path, sizeof path, "%s/coarse.bwd", dir);
    FILE *f = fopen(path, "r+b");
    assert_non_null(f);
    assert_int_equal(fseek(f, (long)off, SEEK_SET), 0);
    int ch = fgetc(f);
    assert_int_equal(fseek(f, (long)off, SEEK_SET), 0);
    fputc(ch ^ 0x40, f);
    fclose(f);
    assert_non_null(s = store_open(dir));
    struct histo h;
    assert_int_equal(histo_store(s, level, &h), 0);
    assert_int_equal(h.damaged_bricks, 1);
    assert_int_equal(h.voxels, c->dims[0] * c->dims[1] * c->dims[2] - n[0] * n[1] * n[2]);
    int64_t sum = 0;
    for (int i = 0; i < HISTO_BINS; i++)
        sum += h.bins[i];
    assert_int_equal(sum, h.voxels);
    store_close(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_levels_match_oracles),
        cmocka_unit_test(test_shards_refused_and_json),
        cmocka_unit_test(test_damaged_brick_left_out),
    };
    return cmocka_run_group_tests(tests, scratch_setup, scratch_teardown);
}
