/*
 * test_octree.c - oct_parent() is the inverse of oct_children(), over a
 * table of layouts that once broke things: clipped last bricks that adopt
 * three children, axes that stop halving (flat volumes), one-voxel axes,
 * a single-brick store -- each under both halving rules and spacings
 * where they differ.  And what drawing a damaged brick from its ancestor
 * relies on: a brick's owner box and LOD region lie inside every
 * ancestor's data box and region.  Then the halving rule (octree.h): the
 * same layout as before wherever voxels are within a factor 2 of cubes,
 * hand-worked layouts of thin and anisotropic volumes, and what it saves.
 */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <cmocka.h>

#include "lod.h"
#include "octree.h"

static const struct { int64_t d[3]; int brick; } layouts[] = {
    {{1, 1, 1}, 2},
    {{16, 16, 16}, 16},        /* one brick, no parent anywhere */
    {{32, 32, 32}, 16},        /* 3 bricks under 1 along each axis */
    {{96, 96, 96}, 16},        /* the corruption test's store */
    {{9, 8, 7}, 4},
    {{17, 1, 300}, 4},         /* y never halves */
    {{509, 503, 3}, 16},       /* z stops halving early */
    {{4000, 3000, 23}, 64},    /* flat */
    {{65, 2, 129}, 3},
};

static int contains(const int64_t *ids, int n, int64_t id)
{
    for (int i = 0; i < n; i++)
        if (ids[i] == id)
            return 1;
    return 0;
}

/* Variant v of layout k: spacing 1,0.5,2 or 1,1,16, either rule. */
static void init(struct oct_layout *o, size_t k, int v)
{
    static const double sp[2][3] = {{1.0, 0.5, 2.0}, {1.0, 1.0, 16.0}};
    assert_int_equal(oct_layout_init_policy(o, layouts[k].d, sp[v & 1], layouts[k].brick,
                                            v & 2 ? OCT_HALVE_ALL : OCT_HALVE_NARROW), 0);
}
#define VARIANTS 4

static void test_parent_inverts_children(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof layouts / sizeof layouts[0] * VARIANTS; k++) {
        struct oct_layout o;
        init(&o, k / VARIANTS, (int)(k % VARIANTS));
        assert_int_equal(oct_parent(&o, 0), -1);
        /* every child's parent is the brick whose list holds it */
        int64_t *parent_of = malloc(sizeof *parent_of * (size_t)o.nbricks);
        assert_non_null(parent_of);
        for (int64_t i = 0; i < o.nbricks; i++)
            parent_of[i] = -1;
        for (int64_t id = 0; id < o.nbricks; id++) {
            int64_t ch[OCT_MAX_CHILDREN];
            int n = oct_children(&o, id, ch);
            for (int c = 0; c < n; c++) {
                assert_int_equal(parent_of[ch[c]], -1);   /* one list only */
                parent_of[ch[c]] = id;
                assert_int_equal(oct_parent(&o, ch[c]), id);
            }
        }
        /* and every brick below the root is in some list, the parent's */
        for (int64_t id = 1; id < o.nbricks; id++) {
            int64_t p = oct_parent(&o, id), ch[OCT_MAX_CHILDREN];
            int lp, lc;
            int64_t g[3];
            assert_true(p >= 0 && p < id);
            oct_brick_coords(&o, p, &lp, g);
            oct_brick_coords(&o, id, &lc, g);
            assert_int_equal(lp, lc - 1);
            assert_int_equal(parent_of[id], p);
            assert_true(contains(ch, oct_children(&o, p, ch), id));
        }
        free(parent_of);
    }
}

static void test_ancestors_cover_the_brick(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof layouts / sizeof layouts[0] * VARIANTS; k++) {
        struct oct_layout o;
        init(&o, k / VARIANTS, (int)(k % VARIANTS));
        for (int64_t id = 1; id < o.nbricks; id++) {
            double olo[3], ohi[3], rlo[3], rhi[3];
            oct_owner_box(&o, id, olo, ohi);
            lod_region(&o, id, rlo, rhi);
            for (int64_t a = oct_parent(&o, id); a >= 0; a = oct_parent(&o, a)) {
                double dlo[3], dhi[3], alo[3], ahi[3];
                oct_data_box(&o, a, dlo, dhi);
                lod_region(&o, a, alo, ahi);
                for (int x = 0; x < 3; x++) {
                    assert_true(dlo[x] <= olo[x] && ohi[x] <= dhi[x]);
                    assert_true(dlo[x] <= rlo[x] && rhi[x] <= dhi[x]);
                    assert_true(alo[x] <= rlo[x] && rhi[x] <= ahi[x]);
                }
            }
        }
    }
}

static void same_layout(const struct oct_layout *a, const struct oct_layout *b)
{
    assert_int_equal(a->nlevels, b->nlevels);
    assert_int_equal(a->nbricks, b->nbricks);
    for (int l = 0; l < a->nlevels; l++)
        for (int x = 0; x < 3; x++) {
            assert_int_equal(a->level[l].dims[x], b->level[l].dims[x]);
            assert_int_equal(a->level[l].shift[x], b->level[l].shift[x]);
            assert_int_equal(a->level[l].nbricks[x], b->level[l].nbricks[x]);
        }
}

/* Stores of ordinary shapes keep their levels: with voxels within a factor
 * 2 of cubes both rules give one layout, so prep writes the same bytes. */
static void test_near_cubes_keep_their_layout(void **state)
{
    (void)state;
    static const double sps[][3] = {
        {1, 1, 1}, {0.5, 0.5, 0.9}, {2, 1.5, 1.2}, {0.7, 1.3, 1.0}, {1, 1, 1.99},
    };
    static const int64_t more[][3] = {
        {512, 512, 1871}, {1024, 1024, 2450}, {1664, 2080, 109}, {256, 256, 256},
        {301, 370, 316}, {34664, 22043, 23},
    };
    for (size_t k = 0; k < sizeof layouts / sizeof layouts[0] + 6; k++)
        for (size_t s = 0; s < sizeof sps / sizeof sps[0]; s++) {
            const int64_t *d = k < sizeof layouts / sizeof layouts[0] ? layouts[k].d
                                   : more[k - sizeof layouts / sizeof layouts[0]];
            int B = k < sizeof layouts / sizeof layouts[0] ? layouts[k].brick : 64;
            struct oct_layout a, b;
            assert_int_equal(oct_layout_init(&a, d, sps[s], B), 0);
            assert_int_equal(oct_layout_init_policy(&b, d, sps[s], B, OCT_HALVE_ALL), 0);
            same_layout(&a, &b);
        }
}

static int64_t level_voxels(const struct oct_layout *o, int l)
{
    int64_t n = 1;
    for (int a = 0; a < 3; a++) {
        int64_t s = 0;
        for (int64_t g = 0; g < o->level[l].nbricks[a]; g++) {
            int64_t v0 = g * (o->brick - 1), e = v0 + o->brick;
            s += (e > o->level[l].dims[a] ? o->level[l].dims[a] : e) - v0;
        }
        n *= s;
    }
    return n;
}

static double widest(const struct oct_layout *o, int l)
{
    double w[3];
    oct_level_voxel_size(o, l, w);
    return fmax(w[0], fmax(w[1], w[2]));
}

/* Layouts worked out by hand from the rule (octree.h), finest level first:
 * z dims per level, bricks per level; and what the rule buys. */
static void test_thin_and_anisotropic_layouts(void **state)
{
    (void)state;
    static const struct {
        int64_t d[3];
        double sp[3];
        int nlevels;
        int64_t nbricks;
        int64_t z[11];          /* z dims, finest first */
        int64_t count[11];      /* bricks per level, finest first */
    } t[] = {
        /* the test stores of tests/shape.sh: a thin axis halved with the
         * others, then the same shape with slices 16x thicker: z kept */
        {{4000, 300, 23}, {1, 1, 1}, 7, 463, {23, 12, 6, 3, 2, 1, 1},
         {320, 96, 32, 8, 4, 2, 1}},
        {{4000, 300, 23}, {1, 1, 16}, 7, 463, {23, 23, 23, 23, 23, 12, 6},
         {320, 96, 32, 8, 4, 2, 1}},
        /* the rat kidney's shape: 11 levels, as x needs, either spacing */
        {{34664, 22043, 23}, {1, 1, 1}, 11, 257376, {23, 12, 6, 3, 2, 1, 1, 1, 1, 1, 1},
         {192850, 48300, 12144, 3036, 770, 198, 54, 15, 6, 2, 1}},
        {{34664, 22043, 23}, {0.5, 0.5, 20}, 11, 257376,
         {23, 23, 23, 23, 23, 23, 12, 6, 3, 2, 1},
         {192850, 48300, 12144, 3036, 770, 198, 54, 15, 6, 2, 1}},
        /* a long coarse axis waits: 8 levels where halving all gave 6 */
        {{256, 256, 2000}, {1, 1, 10}, 8, 1151, {2000, 2000, 2000, 1000, 500, 250, 125, 63},
         {800, 288, 32, 16, 8, 4, 2, 1}},
    };
    for (size_t k = 0; k < sizeof t / sizeof t[0]; k++) {
        struct oct_layout o, all;
        assert_int_equal(oct_layout_init(&o, t[k].d, t[k].sp, 64), 0);
        assert_int_equal(oct_layout_init_policy(&all, t[k].d, t[k].sp, 64, OCT_HALVE_ALL), 0);
        assert_int_equal(o.nlevels, t[k].nlevels);
        assert_int_equal(o.nbricks, t[k].nbricks);
        int64_t payload = 0;
        for (int i = 0; i < o.nlevels; i++) {
            int l = o.nlevels - 1 - i;
            assert_int_equal(o.level[l].dims[2], t[k].z[i]);
            assert_int_equal(o.level[l].count, t[k].count[i]);
            /* fewer bricks at every coarser level */
            if (l > 0)
                assert_true(o.level[l - 1].count < o.level[l].count);
            payload += level_voxels(&o, l);
        }
        /* the index (72 bytes a brick, 64 a level, 160 of header) stays
         * under 0.1% of a u16 payload: 18.5 MB for the kidney's 20.8 G
         * voxels (0.04%; 0.02% of its rgba8 store) */
        int64_t index = 160 + 64 * o.nlevels + 72 * o.nbricks;
        assert_true(index * 1000 < 2 * payload);
        /* The LOD rule measures a level by its widest voxel edge: level by
         * level from the finest, this rule's is never wider than halving
         * every axis gives (compared where both have the level). */
        int n = o.nlevels < all.nlevels ? o.nlevels : all.nlevels;
        for (int i = 0; i < n; i++)
            assert_true(widest(&o, o.nlevels - 1 - i) <= widest(&all, all.nlevels - 1 - i));
    }
    /* thick slices: the levels above the finest whose widest edge is no
     * wider than the finest's (so the LOD rule draws them wherever it would
     * draw the finest) hold 1/4, 1/16 ... of its voxels, where halving every
     * axis has none: 4000x300x23 at 1,1,16 draws at 16 units from level 2
     * (1/257 of the finest's bytes) */
    struct oct_layout o;
    int64_t d[3] = {4000, 300, 23};
    double sp[3] = {1, 1, 16};
    assert_int_equal(oct_layout_init(&o, d, sp, 64), 0);
    assert_true(widest(&o, 2) == 16.0 && widest(&o, 1) == 32.0);
    assert_true(level_voxels(&o, 6) > 256 * level_voxels(&o, 2));
    struct oct_layout all;
    assert_int_equal(oct_layout_init_policy(&all, d, sp, 64, OCT_HALVE_ALL), 0);
    assert_true(widest(&all, 5) == 32.0);
    /* and the LOD rule reads the real per-axis size: a brick's error is its
     * widest edge (z, 16 units at levels 2..6; x at level 1, 32) over the
     * world size of a pixel at its distance */
    struct view v = {.eye = {2000, 150, 368 + 1000}, .tan_half = 0.25, .canvas_h = 1000};
    for (int l = 0; l < o.nlevels; l++) {
        double dist, e = lod_brick_error(&o, &v, o.level[l].first, &dist);
        double want = (l >= 2 ? 16.0 : 32.0 * (l == 1 ? 1 : 2)) * 1000.0 / (2 * 0.25 * dist);
        assert_true(dist > 0 && fabs(e - want) <= 1e-9 * want);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_parent_inverts_children),
        cmocka_unit_test(test_ancestors_cover_the_brick),
        cmocka_unit_test(test_near_cubes_keep_their_layout),
        cmocka_unit_test(test_thin_and_anisotropic_layouts),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
