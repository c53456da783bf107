/*
 * test_pagekeep.c - the page-cache ledger (pagekeep.h): what it holds and
 * drops, that each brick it forgets is dropped exactly once and a held one
 * never, scan resistance on a walk repeated every frame over 1.4x the
 * budget, the budget at every step, and render --page-mem auto's formula.
 * The drops' effect on the kernel's page cache is tested on real files by
 * tests/outofcore.sh (fincore).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <stdlib.h>
#include <string.h>

#include "bw.h"
#include "pagekeep.h"

#define NB 1000

/* The drop callback's record: how often each brick was dropped. */
struct drops {
    int count[NB];
    int total;
};

static void on_drop(void *ctx, int64_t id)
{
    struct drops *d = ctx;
    assert_true(id >= 0 && id < NB);
    d->count[id]++;
    d->total++;
}

static void assert_consistent(const struct pagekeep *k)
{
    if (pagekeep_check(k) != 0) {
        print_error("pagekeep_check: %s\n", bw_errmsg());
        fail();
    }
}

/* Everything read fits: all later reads hit and nothing is ever dropped
 * (the kernel's own policy stays in charge). */
static void test_fits_drops_nothing(void **state)
{
    (void)state;
    struct drops d = {{0}, 0};
    struct pagekeep *k = pagekeep_create(NB, 1000, on_drop, &d);
    assert_non_null(k);
    for (int f = 0; f < 3; f++) {
        pagekeep_frame_begin(k);
        for (int64_t id = 0; id < 10; id++)
            assert_int_equal(pagekeep_read(k, id, 100), f > 0);
        assert_consistent(k);
    }
    struct pagekeep_stats st;
    pagekeep_get_stats(k, &st);
    assert_int_equal(d.total, 0);
    assert_int_equal(st.drops, 0);
    assert_int_equal(st.reads, 30);
    assert_int_equal(st.hits, 20);
    assert_int_equal(st.hit_bytes, 2000);
    assert_int_equal(st.bytes, 1000);
    pagekeep_destroy(k);
}

/* One frame over 3 bricks of 100 under 250: the third read drops the
 * brick read just before it (the fresh list gives way first), and the
 * first stays; a brick larger than the budget is dropped at once. */
static void test_drops_behind_the_reads(void **state)
{
    (void)state;
    struct drops d = {{0}, 0};
    struct pagekeep *k = pagekeep_create(NB, 250, on_drop, &d);
    assert_non_null(k);
    assert_int_equal(pagekeep_read(k, 1, 100), 0);
    assert_int_equal(pagekeep_read(k, 2, 100), 0);
    assert_int_equal(d.total, 0);
    assert_int_equal(pagekeep_read(k, 3, 100), 0);
    assert_int_equal(d.total, 1);
    assert_int_equal(d.count[2], 1);
    assert_true(pagekeep_holds(k, 1) && !pagekeep_holds(k, 2) && pagekeep_holds(k, 3));
    assert_int_equal(pagekeep_read(k, 4, 300), 0);   /* over the budget: itself */
    assert_int_equal(d.count[4], 1);
    assert_false(pagekeep_holds(k, 4));
    assert_true(pagekeep_holds(k, 1) && pagekeep_holds(k, 3));
    assert_consistent(k);
    pagekeep_destroy(k);
}

/* A walk over 140 bricks of 1000 bytes repeated in 10 frames under a
 * budget of 100 bricks, in the same order and in an order rotated by 7
 * bricks each frame: after the first frame each frame hits at least
 * budget / working set - 10 points of its bytes (plain LRU: nothing);
 * every forgotten brick is dropped once per time it is forgotten, a held
 * one never, and the budget holds after every read. */
static void cyclic(int rotate)
{
    struct drops d = {{0}, 0};
    const int n = 140, size = 1000;
    const size_t budget = 100 * (size_t)size;
    struct pagekeep *k = pagekeep_create(NB, budget, on_drop, &d);
    assert_non_null(k);
    int held_before[NB] = {0};
    for (int f = 0; f < 10; f++) {
        pagekeep_frame_begin(k);
        struct pagekeep_stats a, b;
        pagekeep_get_stats(k, &a);
        for (int i = 0; i < n; i++) {
            int64_t id = (i + f * rotate) % n;
            for (int64_t x = 0; x < n; x++)
                held_before[x] = pagekeep_holds(k, x);
            memset(d.count, 0, sizeof d.count);
            int hit = pagekeep_read(k, id, (size_t)size);
            assert_int_equal(hit, held_before[id]);
            assert_true(pagekeep_holds(k, id));
            /* dropped by this read: once each, exactly the bricks it forgot */
            for (int64_t x = 0; x < n; x++)
                assert_int_equal(d.count[x], held_before[x] && !pagekeep_holds(k, x));
            pagekeep_get_stats(k, &b);
            assert_true(b.bytes <= budget);
        }
        assert_consistent(k);
        pagekeep_get_stats(k, &b);
        double rate = (double)(b.hit_bytes - a.hit_bytes) / (double)(b.read_bytes - a.read_bytes);
        if (f > 0 && rate < 100.0 / n - 0.10) {
            print_error("frame %d (rotate %d): hit %.3f of the bytes, want >= %.3f\n", f,
                        rotate, rate, 100.0 / n - 0.10);
            fail();
        }
    }
    pagekeep_destroy(k);
}

static void test_cyclic_same_order(void **state)
{
    (void)state;
    cyclic(0);
}

static void test_cyclic_rotating(void **state)
{
    (void)state;
    cyclic(7);
}

/* The stats count what the callback saw. */
static void test_stats_match_drops(void **state)
{
    (void)state;
    struct drops d = {{0}, 0};
    struct pagekeep *k = pagekeep_create(NB, 500, on_drop, &d);
    assert_non_null(k);
    for (int f = 0; f < 4; f++) {
        pagekeep_frame_begin(k);
        for (int64_t id = 0; id < 9; id++)
            pagekeep_read(k, id, 100);
    }
    struct pagekeep_stats st;
    pagekeep_get_stats(k, &st);
    assert_int_equal(st.drops, (uint64_t)d.total);
    assert_int_equal(st.drop_bytes, 100 * (uint64_t)d.total);
    assert_int_equal(st.read_bytes, 3600);
    assert_int_equal(st.bytes, 500);
    assert_int_equal(st.budget, 500);
    /* read_bytes = hits + what was read and then dropped or is held now */
    assert_int_equal(st.read_bytes - st.hit_bytes, st.drop_bytes + st.bytes);
    pagekeep_destroy(k);
}

/* Direct reads ask first (pagekeep_admits): a brick that fits, or would
 * evict a stale one, or is held, is worth the page cache; one that would
 * only take the streaming slot is not, and its skip is counted and held
 * nowhere. */
static void test_admits(void **state)
{
    (void)state;
    struct drops d = {{0}, 0};
    struct pagekeep *k = pagekeep_create(NB, 250, on_drop, &d);
    assert_non_null(k);
    assert_true(pagekeep_admits(k, 1, 100));
    pagekeep_read(k, 1, 100);
    assert_true(pagekeep_admits(k, 2, 100));
    pagekeep_read(k, 2, 100);
    assert_false(pagekeep_admits(k, 3, 100));   /* would evict 2, read just now */
    assert_false(pagekeep_admits(k, 4, 300));   /* larger than the budget */
    assert_true(pagekeep_admits(k, 1, 100));    /* held */
    pagekeep_skip(k, 100);
    assert_false(pagekeep_holds(k, 3));
    struct pagekeep_stats st;
    pagekeep_get_stats(k, &st);
    assert_int_equal(st.reads, 3);
    assert_int_equal(st.read_bytes, 300);
    assert_int_equal(st.skips, 1);
    assert_int_equal(st.skip_bytes, 100);
    assert_int_equal(st.bytes, 200);
    assert_int_equal(d.total, 0);
    /* two frames on, 1 and 2 are stale: a new brick may take their room */
    pagekeep_frame_begin(k);
    pagekeep_frame_begin(k);
    assert_true(pagekeep_admits(k, 3, 100));
    assert_consistent(k);
    pagekeep_destroy(k);
}

/* The walks of cyclic() read the way the fetcher reads with direct reads
 * on: through the page cache when pagekeep_admits() says so, else past it
 * (pagekeep_skip).  Every frame after the first hits at least what the
 * ledger that reads everything through the page cache hits, less 2
 * points, and at least budget / working set - 10 points; the budget holds,
 * and in the same order nothing is dropped at all after the first frame
 * (the streaming slot's pages were never there). */
static void cyclic_direct(int rotate)
{
    struct drops d = {{0}, 0}, d0 = {{0}, 0};
    const int n = 140, size = 1000;
    const size_t budget = 100 * (size_t)size;
    struct pagekeep *k = pagekeep_create(NB, budget, on_drop, &d);
    struct pagekeep *all = pagekeep_create(NB, budget, on_drop, &d0);
    assert_non_null(k);
    assert_non_null(all);
    for (int f = 0; f < 10; f++) {
        pagekeep_frame_begin(k);
        pagekeep_frame_begin(all);
        struct pagekeep_stats a, b, a0, b0;
        pagekeep_get_stats(k, &a);
        pagekeep_get_stats(all, &a0);
        int drops0 = d.total;
        for (int i = 0; i < n; i++) {
            int64_t id = (i + f * rotate) % n;
            if (pagekeep_admits(k, id, (size_t)size)) {
                pagekeep_read(k, id, (size_t)size);
                assert_true(pagekeep_holds(k, id));
            } else {
                pagekeep_skip(k, (size_t)size);
                assert_false(pagekeep_holds(k, id));
            }
            pagekeep_read(all, id, (size_t)size);
            pagekeep_get_stats(k, &b);
            assert_true(b.bytes <= budget);
        }
        assert_consistent(k);
        pagekeep_get_stats(k, &b);
        pagekeep_get_stats(all, &b0);
        double rate = (double)(b.hit_bytes - a.hit_bytes) / (double)(b.read_bytes - a.read_bytes);
        double rate0 = (double)(b0.hit_bytes - a0.hit_bytes) /
                       (double)(b0.read_bytes - a0.read_bytes);
        if (f > 0 && (rate < 100.0 / n - 0.10 || rate < rate0 - 0.02)) {
            print_error("frame %d (rotate %d): hit %.3f of the bytes (reading all through the "
                        "page cache %.3f), want >= %.3f\n", f, rotate, rate, rate0,
                        100.0 / n - 0.10);
            fail();
        }
        if (f > 0 && rotate == 0)
            assert_int_equal(d.total, drops0);
        assert_int_equal(b.read_bytes - a.read_bytes, (uint64_t)n * size);
    }
    pagekeep_destroy(k);
    pagekeep_destroy(all);
}

static void test_cyclic_direct_same_order(void **state)
{
    (void)state;
    cyclic_direct(0);
}

static void test_cyclic_direct_rotating(void **state)
{
    (void)state;
    cyclic_direct(7);
}

static void test_auto_budget(void **state)
{
    (void)state;
    const size_t G = (size_t)1 << 30, M = (size_t)1 << 20;
    /* perf/outofcore.sh: 22.5 GiB available, 4 ranks of 1G + 512M */
    assert_int_equal(pagekeep_auto_budget(22 * G + 512 * M, 4, G + 512 * M),
                     (22 * G + 512 * M - 6 * G) / 4 * 3 / 4);
    assert_int_equal(pagekeep_auto_budget(8 * G, 1, 2 * G), 6 * G / 4 * 3);
    assert_int_equal(pagekeep_auto_budget(8 * G, 0, 2 * G), 6 * G / 4 * 3);
    assert_int_equal(pagekeep_auto_budget(4 * G, 4, G + M), 0);   /* nothing left */
    size_t avail = 0;
    assert_int_equal(pagekeep_mem_available(&avail), 0);   /* Linux */
    assert_true(avail > 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fits_drops_nothing),
        cmocka_unit_test(test_drops_behind_the_reads),
        cmocka_unit_test(test_cyclic_same_order),
        cmocka_unit_test(test_cyclic_rotating),
        cmocka_unit_test(test_stats_match_drops),
        cmocka_unit_test(test_admits),
        cmocka_unit_test(test_cyclic_direct_same_order),
        cmocka_unit_test(test_cyclic_direct_rotating),
        cmocka_unit_test(test_auto_budget),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
