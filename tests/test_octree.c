/*
 * test_octree.c - oct_parent() is the inverse of oct_children(), over a
 * table of layouts that once broke things: clipped last bricks that adopt
 * three children, axes that stop halving (flat volumes), one-voxel axes,
 * a single-brick store.  And what drawing a damaged brick from its
 * ancestor relies on: a brick's owner box and LOD region lie inside every
 * ancestor's data box and region.
 */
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

static void init(struct oct_layout *o, size_t k)
{
    double sp[3] = {1.0, 0.5, 2.0};
    assert_int_equal(oct_layout_init(o, layouts[k].d, sp, layouts[k].brick), 0);
}

static void test_parent_inverts_children(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof layouts / sizeof layouts[0]; k++) {
        struct oct_layout o;
        init(&o, k);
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
    for (size_t k = 0; k < sizeof layouts / sizeof layouts[0]; k++) {
        struct oct_layout o;
        init(&o, k);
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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_parent_inverts_children),
        cmocka_unit_test(test_ancestors_cover_the_brick),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
