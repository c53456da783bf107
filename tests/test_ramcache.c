/*
 * test_ramcache.c - the host brick cache: the replacement order of
 * cachepol.h (plain LRU when every access is a frame of its own; the
 * frame-aware order otherwise), scan resistance (a walk repeated every
 * frame over more bricks than the budget keeps hitting about budget /
 * working set), pinning, the byte budget, statistics, and a randomised run
 * against a reference model of the policy.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bw.h"
#include "ramcache.h"

/* "Loads" id the way a renderer does: get; on a miss alloc and fill; then
 * unpin.  Returns 1 on a hit, 0 on a miss that was cached, -1 when the
 * alloc failed. */
static int load(struct ramcache *c, int64_t id, size_t size)
{
    unsigned char *p = ramcache_get(c, id);
    if (p != NULL) {
        ramcache_unpin(c, id);
        return 1;
    }
    p = ramcache_alloc(c, id, size);
    if (p == NULL)
        return -1;
    memset(p, (int)(id & 0xff), size);
    ramcache_unpin(c, id);
    return 0;
}

static void assert_consistent(const struct ramcache *c)
{
    if (ramcache_check(c) != 0) {
        print_error("ramcache_check: %s\n", bw_errmsg());
        fail();
    }
}

/* A sequence of loads "id" or "id:size" (default size 100) and frame
 * marks "|" (ramcache_frame_begin) under a budget, the ids that must remain
 * afterwards and the exact statistics. */
struct order_case {
    size_t budget;
    const char *loads;
    const char *remain;
    uint64_t hits, misses, evictions;
    size_t peak;
};

/* Run with a frame of its own before every load: plain LRU. */
static const struct order_case lru_cases[] = {
    {300, "1 2 3 4", "2 3 4", 0, 4, 1, 300},
    {300, "1 2 3 1 4", "1 3 4", 1, 4, 1, 300},
    {300, "1 2 3 3 2 1 4 5", "1 4 5", 3, 5, 2, 300},
    {300, "1 1 1 1", "1", 3, 1, 0, 100},
    {300, "1 2 3 4 1 2 3 4", "2 3 4", 0, 8, 5, 300},
    {300, "5 4 3 2 1 5", "1 2 5", 0, 6, 3, 300},
    {300, "1 2 1 3 1 4 1 5", "1 4 5", 3, 5, 2, 300},
    {300, "1:100 2:100 3:100 9:250", "9", 0, 4, 3, 300},
    {300, "1:100 2:50 3:150 4:100", "2 3 4", 0, 4, 1, 300},
    {300, "1:100 2:50 3:150 2 4:100", "2 3 4", 1, 4, 1, 300},
    {300, "1:100 2:50 3:150 1 4:100", "1 4", 1, 4, 2, 300},
    {300, "1:300 2:1", "2", 0, 2, 1, 300},
    {300, "1:301", "", 0, 1, 0, 0},
    {300, "1:200 2:301 3:50", "1 3", 0, 3, 0, 250},
    {0, "1:0 2:0 3:1", "1 2", 0, 3, 0, 0},
    {1, "1:1 2:1 1", "2", 0, 3, 1, 1},
    {1000, "1 2 3 4 5 6 7 8 9 10 11", "2 3 4 5 6 7 8 9 10 11", 0, 11, 1, 1000},
};

/* Run as written: the frame-aware order (cachepol.h). */
static const struct order_case frame_cases[] = {
    /* one frame: the brick loaded last gives way (fresh, newest first) */
    {300, "1 2 3 4", "1 2 4", 0, 4, 1, 300},
    {300, "1 2 3 4 5 6", "1 2 6", 0, 6, 3, 300},
    /* the previous frame's bricks: newest first */
    {300, "1 2 3 | 4", "1 2 4", 0, 4, 1, 300},
    {300, "1 2 3 | 3 4", "1 3 4", 1, 4, 1, 300},
    {300, "1 2 3 | 2 4 5", "2 4 5", 1, 5, 2, 300},
    /* older than the previous frame: least recent first */
    {300, "1 2 3 | | 4", "2 3 4", 0, 4, 1, 300},
    {300, "1 2 3 | 3 | 4 5", "3 4 5", 1, 5, 2, 300},
    /* stale first, then fresh before the previous frame's: 1, then 4 (LRU
     * would take 1, then 2) */
    {300, "1 | 2 3 | 4 5", "2 3 5", 0, 5, 2, 300},
    /* overdue: 1 was used at position 1 of 4; when 5 comes the walk is at
     * 3 (> 1 + 4/4), so 1 goes, not 4 (position 4, still ahead); then the
     * fresh 5 goes before 4 */
    {400, "1 2 3 4 | 2 3 2 5 6", "2 3 4 6", 3, 6, 2, 400},
    /* not overdue yet at position 1: the fresh list is empty, so the
     * previous frame's most recent goes */
    {400, "1 2 3 4 | 2 5", "1 2 3 5", 1, 5, 1, 400},
    /* kept (loaded before, used now) only when nothing else is left,
     * newest first */
    {300, "1 2 3 | 1 2 3 4", "1 2 4", 3, 4, 1, 300},
    {300, "1 2 3 | 3 1 2 4", "1 3 4", 3, 4, 1, 300},
    /* fresh before kept: 4 is fresh, 1 and 2 kept */
    {300, "1 2 3 | 1 2 4 5", "1 2 5", 2, 5, 2, 300},
    /* the repeated walk keeps its prefix: frame 2 hits 1 and 2 */
    {300, "1 2 3 4 5 | 1 2 3 4 5", "1 2 5", 2, 8, 5, 300},
    {300, "1 2 3 4 5 | 1 2 3 4 5 | 1 2 3 4 5", "1 2 5", 4, 11, 8, 300},
    /* sizes: a large brick clears several */
    {300, "1 2 3 | 4:250", "4", 0, 4, 3, 300},
    {300, "1 2 3 | 2 4:250", "4", 1, 4, 3, 300},
    {300, "1:50 2:50 3:200 | 1 4:150", "1 2 4", 1, 4, 1, 300},
};

static int has_id(const char *list, long id)
{
    char *end;
    for (const char *s = list; *s != '\0'; s = end) {
        long v = strtol(s, &end, 10);
        if (end == s)
            break;
        if (v == id)
            return 1;
    }
    return 0;
}

/* Runs the cases; each_frame: a frame begins before every load. */
static void run_order_cases(const struct order_case *cases, size_t n, int each_frame)
{
    for (size_t k = 0; k < n; k++) {
        struct ramcache *c = ramcache_create(cases[k].budget);
        struct ramcache_stats st;
        char *end;
        int64_t expect_entries = 0;
        uint64_t frames = 0;

        assert_non_null(c);
        for (const char *s = cases[k].loads; *s != '\0'; s = end) {
            while (*s == ' ')
                s++;
            if (*s == '|') {
                ramcache_frame_begin(c);
                frames++;
                end = (char *)s + 1;
                continue;
            }
            long id = strtol(s, &end, 10);
            size_t size = 100;
            if (end == s)
                break;
            if (*end == ':')
                size = (size_t)strtoul(end + 1, &end, 10);
            if (each_frame) {
                ramcache_frame_begin(c);
                frames++;
            }
            load(c, id, size);
            ramcache_get_stats(c, &st);
            assert_true(st.bytes <= st.budget);
            assert_consistent(c);
        }
        for (long id = 0; id <= 20; id++) {
            int want = has_id(cases[k].remain, id);
            if (ramcache_contains(c, id) != want) {
                print_error("case %zu (%s): id %ld present %d, expected %d\n", k,
                            cases[k].loads, id, !want, want);
                fail();
            }
            expect_entries += want;
        }
        ramcache_get_stats(c, &st);
        if (st.hits != cases[k].hits || st.misses != cases[k].misses ||
            st.evictions != cases[k].evictions ||
            st.peak_bytes != cases[k].peak) {
            print_error("case %zu (%s): hits %llu misses %llu evictions %llu "
                        "peak %zu\n", k, cases[k].loads,
                        (unsigned long long)st.hits,
                        (unsigned long long)st.misses,
                        (unsigned long long)st.evictions, st.peak_bytes);
            fail();
        }
        assert_int_equal(st.entries, expect_entries);
        assert_int_equal(st.budget, cases[k].budget);
        assert_int_equal(st.frame, frames);
        ramcache_destroy(c);
    }
}

static void test_lru_order_table(void **state)
{
    (void)state;
    run_order_cases(lru_cases, sizeof lru_cases / sizeof lru_cases[0], 1);
}

static void test_frame_order_table(void **state)
{
    (void)state;
    run_order_cases(frame_cases, sizeof frame_cases / sizeof frame_cases[0], 0);
}

static void test_pinned_never_evicted(void **state)
{
    struct ramcache *c = ramcache_create(300);
    struct ramcache_stats st;
    (void)state;

    assert_non_null(ramcache_alloc(c, 1, 100));   /* held pinned */
    assert_non_null(ramcache_alloc(c, 2, 100));   /* held pinned */
    for (int64_t id = 3; id < 20; id++) {
        assert_int_equal(load(c, id, 100), 0);
        assert_true(ramcache_contains(c, 1));
        assert_true(ramcache_contains(c, 2));
        assert_true(ramcache_contains(c, id));
        assert_false(ramcache_contains(c, id - 1) && id > 3);
        assert_consistent(c);
    }
    ramcache_get_stats(c, &st);
    assert_int_equal(st.evictions, 16);
    assert_int_equal(st.bytes, 300);
    /* A bigger brick only fits once a pinned one is released. */
    assert_null(ramcache_alloc(c, 50, 200));
    ramcache_unpin(c, 1);
    assert_non_null(ramcache_alloc(c, 50, 200));   /* evicts 1 and 19 */
    assert_false(ramcache_contains(c, 1));
    assert_false(ramcache_contains(c, 19));
    assert_true(ramcache_contains(c, 2));
    ramcache_destroy(c);
}

static void assert_stats_equal(const struct ramcache_stats *a,
                               const struct ramcache_stats *b)
{
    assert_int_equal(a->hits, b->hits);
    assert_int_equal(a->misses, b->misses);
    assert_int_equal(a->evictions, b->evictions);
    assert_int_equal(a->bytes, b->bytes);
    assert_int_equal(a->peak_bytes, b->peak_bytes);
    assert_int_equal(a->budget, b->budget);
    assert_int_equal(a->entries, b->entries);
}

static void test_alloc_fails_state_unchanged(void **state)
{
    struct ramcache *c = ramcache_create(300);
    struct ramcache_stats before, after;
    (void)state;

    /* Everything pinned. */
    for (int64_t id = 1; id <= 3; id++)
        assert_non_null(ramcache_alloc(c, id, 100));
    ramcache_get_stats(c, &before);
    bw_errclear();
    assert_null(ramcache_alloc(c, 4, 100));
    assert_true(bw_errmsg()[0] != '\0');
    assert_null(ramcache_alloc(c, 4, 1));
    ramcache_get_stats(c, &after);
    assert_stats_equal(&before, &after);
    assert_false(ramcache_contains(c, 4));
    assert_consistent(c);

    /* Partly pinned: 1 pinned (100), 2 and 3 unpinned.  250 more cannot fit
     * even with 2 and 3 gone, so neither may be evicted. */
    ramcache_unpin(c, 2);
    ramcache_unpin(c, 3);
    ramcache_get_stats(c, &before);
    assert_null(ramcache_alloc(c, 4, 250));
    ramcache_get_stats(c, &after);
    assert_stats_equal(&before, &after);
    assert_true(ramcache_contains(c, 2));
    assert_true(ramcache_contains(c, 3));

    /* Present id: refused, nothing changes (1 stays pinned once). */
    assert_null(ramcache_alloc(c, 1, 10));
    assert_null(ramcache_alloc(c, 2, 10));
    ramcache_get_stats(c, &after);
    assert_stats_equal(&before, &after);
    assert_consistent(c);

    /* 200 fits once both unpinned entries go. */
    assert_non_null(ramcache_alloc(c, 4, 200));
    assert_false(ramcache_contains(c, 2));
    assert_false(ramcache_contains(c, 3));
    ramcache_get_stats(c, &after);
    assert_int_equal(after.evictions, 2);
    assert_int_equal(after.bytes, 300);

    /* Larger than the whole budget. */
    ramcache_unpin(c, 1);
    ramcache_unpin(c, 4);
    assert_null(ramcache_alloc(c, 5, 301));
    assert_true(ramcache_contains(c, 1));
    assert_true(ramcache_contains(c, 4));
    assert_null(ramcache_alloc(c, 5, SIZE_MAX));
    assert_consistent(c);
    ramcache_destroy(c);
}

static void test_counts(void **state)
{
    struct ramcache *c = ramcache_create(1000);
    struct ramcache_stats st;
    unsigned char *p, *q;
    (void)state;

    ramcache_get_stats(c, &st);
    assert_int_equal(st.hits + st.misses + st.evictions, 0);
    assert_int_equal(st.bytes + st.peak_bytes, 0);
    assert_int_equal(st.entries, 0);
    assert_int_equal(st.budget, 1000);

    assert_null(ramcache_get(c, 7));
    assert_null(ramcache_get(c, 7));
    p = ramcache_alloc(c, 7, 400);
    assert_non_null(p);
    memset(p, 0xab, 400);
    ramcache_get_stats(c, &st);
    assert_int_equal(st.misses, 2);
    assert_int_equal(st.hits, 0);   /* alloc is neither */
    assert_int_equal(st.bytes, 400);
    q = ramcache_get(c, 7);         /* hit while pinned */
    assert_ptr_equal(p, q);
    ramcache_unpin(c, 7);
    ramcache_unpin(c, 7);
    q = ramcache_get(c, 7);
    assert_ptr_equal(p, q);
    assert_int_equal(q[0], 0xab);
    assert_int_equal(q[399], 0xab);
    ramcache_unpin(c, 7);
    assert_int_equal(ramcache_contains(c, 7), 1);
    assert_int_equal(ramcache_contains(c, 8), 0);
    ramcache_get_stats(c, &st);
    assert_int_equal(st.hits, 2);
    assert_int_equal(st.misses, 2);  /* contains() counts nothing */

    assert_non_null(ramcache_alloc(c, 8, 600));
    ramcache_unpin(c, 8);
    ramcache_get_stats(c, &st);
    assert_int_equal(st.bytes, 1000);
    assert_int_equal(st.peak_bytes, 1000);
    ramcache_drop(c, 8);            /* a drop is not an eviction */
    ramcache_get_stats(c, &st);
    assert_int_equal(st.bytes, 400);
    assert_int_equal(st.peak_bytes, 1000);
    assert_int_equal(st.evictions, 0);
    assert_int_equal(st.entries, 1);
    assert_non_null(ramcache_alloc(c, 9, 700));   /* evicts 7 */
    ramcache_get_stats(c, &st);
    assert_int_equal(st.evictions, 1);
    assert_int_equal(st.bytes, 700);
    assert_int_equal(st.entries, 1);

    /* Extreme ids are ordinary keys. */
    assert_non_null(ramcache_alloc(c, INT64_MIN, 1));
    assert_non_null(ramcache_alloc(c, INT64_MAX, 1));
    assert_non_null(ramcache_alloc(c, -1, 1));
    assert_true(ramcache_contains(c, INT64_MIN));
    assert_true(ramcache_contains(c, INT64_MAX));
    assert_true(ramcache_contains(c, -1));
    assert_false(ramcache_contains(c, 0));
    assert_consistent(c);
    ramcache_destroy(c);
    ramcache_destroy(NULL);
}

static void test_drop(void **state)
{
    struct ramcache *c = ramcache_create(500);
    struct ramcache_stats st;
    (void)state;

    for (int64_t id = 1; id <= 5; id++) {   /* a frame each: LRU order */
        ramcache_frame_begin(c);
        assert_int_equal(load(c, id, 100), 0);
    }
    assert_non_null(ramcache_get(c, 3));      /* 3 pinned */
    ramcache_drop(c, 3);                      /* pinned drop */
    ramcache_drop(c, 1);                      /* stale list's tail */
    ramcache_drop(c, 5);                      /* the fresh list's only one */
    ramcache_drop(c, 42);                     /* absent: no-op */
    assert_consistent(c);
    ramcache_get_stats(c, &st);
    assert_int_equal(st.entries, 2);
    assert_int_equal(st.bytes, 200);
    assert_false(ramcache_contains(c, 1));
    assert_false(ramcache_contains(c, 3));
    assert_false(ramcache_contains(c, 5));
    /* Left: 2 (stale), 4 (the previous frame's): a 400-byte brick evicts
     * only 2. */
    assert_int_equal(load(c, 6, 400), 0);
    assert_false(ramcache_contains(c, 2));
    assert_true(ramcache_contains(c, 4));
    ramcache_get_stats(c, &st);
    assert_int_equal(st.evictions, 1);
    /* Unpinning a dropped id is ignored. */
    ramcache_unpin(c, 3);
    /* An alloc that was never filled is dropped while pinned. */
    assert_non_null(ramcache_alloc(c, 7, 0));
    ramcache_drop(c, 7);
    assert_false(ramcache_contains(c, 7));
    /* The id can be cached again after a drop. */
    assert_int_equal(load(c, 3, 100), 0);
    assert_true(ramcache_contains(c, 3));
    assert_consistent(c);
    ramcache_destroy(c);
}

static void test_double_pin(void **state)
{
    struct ramcache *c = ramcache_create(300);
    (void)state;

    assert_non_null(ramcache_alloc(c, 1, 100));   /* pin 1 (writer) */
    assert_non_null(ramcache_get(c, 1));          /* pin 2 (a reader) */
    ramcache_unpin(c, 1);                         /* one pin left */
    for (int64_t id = 10; id < 15; id++) {       /* a frame each: LRU */
        ramcache_frame_begin(c);
        assert_int_equal(load(c, id, 100), 0);
        assert_true(ramcache_contains(c, 1));
    }
    assert_consistent(c);
    ramcache_unpin(c, 1);                         /* now used, after 14 */
    ramcache_unpin(c, 1);                         /* extra unpin: ignored */
    assert_consistent(c);
    /* Least recent first: 13, 14, 1 -> two loads keep 1, the third evicts
     * it. */
    ramcache_frame_begin(c);
    assert_int_equal(load(c, 20, 100), 0);
    ramcache_frame_begin(c);
    assert_int_equal(load(c, 21, 100), 0);
    assert_true(ramcache_contains(c, 1));
    ramcache_frame_begin(c);
    assert_int_equal(load(c, 22, 100), 0);
    assert_false(ramcache_contains(c, 1));
    assert_consistent(c);
    ramcache_destroy(c);
}

/* ------------------------------------------------ randomised vs model */

enum { NIDS = 200, BUDGET = 5000, STEPS = 40000 };

struct model_entry {
    int present;
    size_t size;
    int pins;
    uint64_t tick;     /* when last unpinned */
    uint64_t loaded;   /* frame of the alloc */
    uint64_t used;     /* frame of the last unpin */
};

struct model {
    struct model_entry e[NIDS];
    size_t bytes, peak;
    uint64_t hits, misses, evictions, tick, frame;
    uint64_t start, prev_start, prev_len;   /* ticks of the walks */
    uint64_t victims[5];   /* evictions by class (model_class) */
    int64_t entries;
};

/* cachepol.h's order, written out as a rank: a lower class goes first;
 * within stale and overdue the least recent, within the others the most
 * recent.  0 stale, 1 overdue, 2 fresh, 3 prev, 4 kept. */
static int model_class(const struct model *m, const struct model_entry *e)
{
    if (e->used + 1 < m->frame)
        return 0;
    if (e->used + 1 == m->frame) {
        double pos = (double)(e->tick - m->prev_start), now = (double)(m->tick - m->start);
        return pos + (double)m->prev_len / 4 < now ? 1 : 3;
    }
    return e->loaded == m->frame ? 2 : 4;
}

static int model_before(const struct model *m, int a, int b)
{
    int ca = model_class(m, &m->e[a]), cb = model_class(m, &m->e[b]);
    if (ca != cb)
        return ca < cb;
    return ca <= 1 ? m->e[a].tick < m->e[b].tick : m->e[a].tick > m->e[b].tick;
}

static void model_unpinned(struct model *m, struct model_entry *e)
{
    e->tick = ++m->tick;
    e->used = m->frame;
}

static uint64_t rng_state = 0x2545F4914F6CDD1Du;

static uint32_t rnd(uint32_t n)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (uint32_t)(rng_state % n);
}

static size_t model_pinned_bytes(const struct model *m)
{
    size_t b = 0;
    for (int i = 0; i < NIDS; i++)
        if (m->e[i].present && m->e[i].pins > 0)
            b += m->e[i].size;
    return b;
}

/* Returns 1 when the model accepts the allocation. */
static int model_alloc(struct model *m, int id, size_t size)
{
    if (m->e[id].present || model_pinned_bytes(m) + size > BUDGET)
        return 0;
    while (m->bytes + size > BUDGET) {
        int victim = -1;
        for (int i = 0; i < NIDS; i++)
            if (m->e[i].present && m->e[i].pins == 0 &&
                (victim < 0 || model_before(m, i, victim)))
                victim = i;
        assert_true(victim >= 0);
        m->victims[model_class(m, &m->e[victim])]++;
        m->e[victim].present = 0;
        m->bytes -= m->e[victim].size;
        m->entries--;
        m->evictions++;
    }
    m->e[id] = (struct model_entry){1, size, 1, 0, m->frame, m->frame};
    m->bytes += size;
    m->entries++;
    if (m->bytes > m->peak)
        m->peak = m->bytes;
    return 1;
}

static void check_against_model(const struct ramcache *c, const struct model *m)
{
    struct ramcache_stats st;
    ramcache_get_stats(c, &st);
    assert_int_equal(st.hits, m->hits);
    assert_int_equal(st.misses, m->misses);
    assert_int_equal(st.evictions, m->evictions);
    assert_int_equal(st.bytes, m->bytes);
    assert_int_equal(st.peak_bytes, m->peak);
    assert_int_equal(st.entries, m->entries);
    assert_true(st.bytes <= BUDGET);
}

static void test_random_against_model(void **state)
{
    struct ramcache *c = ramcache_create(BUDGET);
    static struct model m;
    int failed = 0;
    (void)state;

    memset(&m, 0, sizeof m);
    for (int step = 0; step < STEPS; step++) {
        int id = (int)rnd(NIDS);
        uint32_t op = rnd(100);
        struct model_entry *e = &m.e[id];

        if (op < 45) {                       /* get, alloc on a miss */
            unsigned char *p = ramcache_get(c, id);
            if (e->present) {
                assert_non_null(p);
                assert_int_equal(p[0], id & 0xff);
                assert_int_equal(p[e->size - 1], id & 0xff);
                m.hits++;
                e->pins++;
                if (rnd(4) != 0) {           /* most users let go at once */
                    ramcache_unpin(c, id);
                    if (--e->pins == 0)
                        model_unpinned(&m, e);
                }
            } else {
                /* Mostly small bricks, some large ones. */
                size_t size = rnd(10) == 0 ? 500 + rnd(1500) : 1 + rnd(120);
                assert_null(p);
                m.misses++;
                p = ramcache_alloc(c, id, size);
                assert_int_equal(p != NULL, model_alloc(&m, id, size));
                failed += p == NULL;
                if (p != NULL) {
                    memset(p, id & 0xff, size);
                    if (rnd(4) != 0) {
                        ramcache_unpin(c, id);
                        e->pins = 0;
                        model_unpinned(&m, e);
                    }
                }
            }
        } else if (op < 88) {                /* unpin */
            ramcache_unpin(c, id);
            if (e->present && e->pins > 0 && --e->pins == 0)
                model_unpinned(&m, e);
        } else if (op < 90) {                /* a new frame */
            ramcache_frame_begin(c);
            m.frame++;
            m.prev_start = m.start;
            m.prev_len = m.tick - m.start;
            m.start = m.tick;
        } else if (op < 97) {                /* drop */
            ramcache_drop(c, id);
            if (e->present) {
                e->present = 0;
                m.bytes -= e->size;
                m.entries--;
            }
        } else {                             /* contains, no side effect */
            assert_int_equal(ramcache_contains(c, id), e->present);
        }
        check_against_model(c, &m);
        if (step % 64 == 0) {
            for (int i = 0; i < NIDS; i++)
                assert_int_equal(ramcache_contains(c, i), m.e[i].present);
            assert_consistent(c);
        }
    }
    print_message("random run: %llu hits, %llu misses, %llu evictions, %d "
                  "failed allocs, peak %zu of %d bytes\n",
                  (unsigned long long)m.hits, (unsigned long long)m.misses,
                  (unsigned long long)m.evictions, failed, m.peak, BUDGET);
    print_message("victims: %llu stale, %llu overdue, %llu fresh, %llu prev, %llu kept; "
                  "%llu frames\n", (unsigned long long)m.victims[0],
                  (unsigned long long)m.victims[1], (unsigned long long)m.victims[2],
                  (unsigned long long)m.victims[3], (unsigned long long)m.victims[4],
                  (unsigned long long)m.frame);
    /* The run did exercise eviction from every class, and refusal. */
    assert_true(m.evictions > 1000);
    for (int k = 0; k < 5; k++)
        assert_true(m.victims[k] > 20);
    assert_true(failed > 10);
    assert_consistent(c);
    ramcache_destroy(c);
}

/* ------------------------------------------------ scan resistance */

/* A frame's walk, the renderer's way: get; on a miss alloc and fill; each
 * brick stays pinned until `hold` later bricks were fetched (the fetcher
 * keeps a few in flight), the rest let go at once.  Returns the bytes that
 * hit; *asked gets all the bytes asked for. */
static size_t walk(struct ramcache *c, const int64_t *ids, int n, size_t (*size_of)(int64_t),
                   int hold, size_t *asked)
{
    size_t hit = 0;
    *asked = 0;
    for (int i = 0; i < n; i++) {
        size_t size = size_of(ids[i]);
        unsigned char *p = ramcache_get(c, ids[i]);
        *asked += size;
        if (p != NULL) {
            assert_int_equal(p[0], ids[i] & 0xff);
            assert_int_equal(p[size - 1], ids[i] & 0xff);
            hit += size;
        } else {
            p = ramcache_alloc(c, ids[i], size);
            if (p == NULL) {
                print_error("walk: brick %lld: %s\n", (long long)ids[i], bw_errmsg());
                fail();
            }
            memset(p, (int)(ids[i] & 0xff), size);
        }
        if (hold == 0)
            ramcache_unpin(c, ids[i]);
        else if (i >= hold)
            ramcache_unpin(c, ids[i - hold]);
        struct ramcache_stats st;
        ramcache_get_stats(c, &st);
        assert_true(st.bytes <= st.budget);
    }
    for (int i = n - hold > 0 ? n - hold : 0; hold > 0 && i < n; i++)
        ramcache_unpin(c, ids[i]);
    return hit;
}

static size_t size_1000(int64_t id)
{
    (void)id;
    return 1000;
}

/* 500..1500 bytes, fixed per id */
static size_t size_mixed(int64_t id)
{
    uint64_t z = (uint64_t)id * 0x9e3779b97f4a7c15u;
    return 500 + (size_t)((z >> 40) % 1001);
}

enum { SCAN_MAX = 400 };

/* The walks a renderer makes: one list per frame of a similar view. */
enum scan_kind {
    SCAN_SAME,       /* bricks 0..W-1 in order, every frame */
    SCAN_SLIDE,      /* the window moves on by one brick a frame */
    SCAN_SLIDE_BACK, /* ... the other way: a new brick first each frame */
    SCAN_TILES,      /* 4 overlapping tiles of a 10 x W/10 grid, in turn */
    SCAN_MANHATTAN,  /* an 8x8x6 grid front to back (Manhattan distance from
                        the eye's brick) as the eye moves along x by one brick
                        a frame: the order changes every frame */
};

static int64_t manhattan_eye;   /* the eye's x brick index, for cmp_manhattan */

static int64_t manhattan_of(int64_t id)
{
    int64_t x = id % 8, y = id / 8 % 8, z = id / 64;
    return llabs(x - manhattan_eye) + llabs(y + 3) + llabs(z - 9);
}

static int cmp_manhattan(const void *a, const void *b)
{
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    int64_t dx = manhattan_of(x), dy = manhattan_of(y);
    if (dx != dy)
        return dx < dy ? -1 : 1;
    return x < y ? -1 : x > y;
}

/* Fills ids with frame f's walk; returns its length. */
static int scan_list(enum scan_kind k, int w, int f, int64_t *ids)
{
    int n = 0;
    switch (k) {
    case SCAN_SAME:
        for (int i = 0; i < w; i++)
            ids[n++] = i;
        break;
    case SCAN_SLIDE:
        for (int i = 0; i < w; i++)
            ids[n++] = f + i;
        break;
    case SCAN_SLIDE_BACK:
        for (int i = 0; i < w; i++)
            ids[n++] = 1000 - f + i;
        break;
    case SCAN_TILES: {
        /* grid 10 columns x w/10 rows; tiles are columns 0..5 and 4..9 of
         * rows 0..r/2+1 and r/2-1..r-1: the bricks on the seams are drawn
         * by two or four tiles */
        int rows = w / 10;
        for (int t = 0; t < 4; t++) {
            int c0 = t % 2 ? 4 : 0, r0 = t / 2 ? rows / 2 - 1 : 0;
            int r1 = t / 2 ? rows : rows / 2 + 1;
            for (int r = r0; r < r1; r++)
                for (int col = c0; col < c0 + 6; col++)
                    ids[n++] = r * 10 + col;
        }
        break;
    }
    case SCAN_MANHATTAN:
        for (int i = 0; i < 8 * 8 * 6; i++)
            ids[n++] = i;
        manhattan_eye = f % 8;
        qsort(ids, (size_t)n, sizeof *ids, cmp_manhattan);
        break;
    }
    assert_true(n <= SCAN_MAX);
    return n;
}

/* Frames of a repeated walk over W bricks with a budget of B bricks' worth
 * (B < W): after the first frame every frame hits at least B/W - 0.1 of
 * the bytes it asks for (plain LRU: 0).  W >= B: everything hits. */
static const struct {
    enum scan_kind kind;
    int w;                  /* distinct bricks a frame */
    double b;               /* budget, in bricks of the mean size */
    size_t (*size_of)(int64_t);
    int hold;               /* bricks pinned at once while walking */
} scan_cases[] = {
    {SCAN_SAME, 100, 40, size_1000, 0},
    {SCAN_SAME, 100, 90, size_1000, 0},
    {SCAN_SAME, 100, 99, size_1000, 0},
    {SCAN_SAME, 100, 10, size_1000, 0},
    {SCAN_SAME, 100, 67, size_1000, 0},   /* ~1.5x: the benchmark's ratio */
    {SCAN_SAME, 100, 67, size_mixed, 0},
    {SCAN_SAME, 100, 67, size_1000, 8},   /* the fetcher's pipeline depth */
    {SCAN_SAME, 300, 200, size_mixed, 8},
    {SCAN_SLIDE, 100, 67, size_1000, 0},
    {SCAN_SLIDE, 100, 67, size_mixed, 4},
    {SCAN_SLIDE_BACK, 100, 67, size_1000, 0},
    {SCAN_SLIDE_BACK, 100, 67, size_mixed, 4},
    {SCAN_TILES, 100, 67, size_1000, 0},
    {SCAN_TILES, 100, 40, size_mixed, 2},
    {SCAN_MANHATTAN, 384, 230, size_1000, 0},
    {SCAN_MANHATTAN, 384, 230, size_mixed, 4},
    {SCAN_SAME, 60, 60, size_1000, 0},    /* fits: all hits */
    {SCAN_SAME, 60, 100, size_mixed, 4},
    {SCAN_TILES, 100, 100, size_1000, 0},
};

enum { SCAN_FRAMES = 12 };

/* Runs case k for SCAN_FRAMES frames (lru: a frame of its own before every
 * brick, which makes the order plain LRU) and returns the lowest hit rate
 * of frames 1.. ; *goal gets B/W - 0.1 in bytes (1 when the walk fits). */
static double scan_run(size_t k, int lru, double *goal)
{
    static int64_t ids[SCAN_MAX];
    size_t (*size_of)(int64_t) = scan_cases[k].size_of;
    double worst = 1.0, mean = 0.0;
    /* the working set's bytes: the distinct bricks of frame 0 */
    int n = scan_list(scan_cases[k].kind, scan_cases[k].w, 0, ids);
    size_t wbytes = 0;
    for (int i = 0; i < n; i++) {
        int seen = 0;
        for (int j = 0; j < i; j++)
            seen |= ids[j] == ids[i];
        if (!seen)
            wbytes += size_of(ids[i]);
    }
    size_t budget = (size_t)(scan_cases[k].b * (double)wbytes / scan_cases[k].w);
    struct ramcache *c = ramcache_create(budget);
    assert_non_null(c);
    *goal = budget >= wbytes ? 1.0 : (double)budget / (double)wbytes - 0.1;
    for (int f = 0; f < SCAN_FRAMES; f++) {
        size_t asked, hit;
        n = scan_list(scan_cases[k].kind, scan_cases[k].w, f, ids);
        if (lru) {
            hit = 0;
            asked = 0;
            for (int i = 0; i < n; i++) {
                size_t a;
                ramcache_frame_begin(c);
                hit += walk(c, ids + i, 1, size_of, 0, &a);
                asked += a;
            }
        } else {
            ramcache_frame_begin(c);
            hit = walk(c, ids, n, size_of, scan_cases[k].hold, &asked);
        }
        assert_consistent(c);
        double rate = (double)hit / (double)asked;
        if (f > 0) {
            worst = rate < worst ? rate : worst;
            mean += rate / (SCAN_FRAMES - 1);
        }
    }
    print_message("scan case %zu (kind %d, W %d, B %.0f, hold %d)%s: worst frame %.3f, mean "
                  "%.3f, goal %.3f\n", k, (int)scan_cases[k].kind, scan_cases[k].w,
                  scan_cases[k].b, scan_cases[k].hold, lru ? " under LRU" : "", worst, mean,
                  *goal);
    ramcache_destroy(c);
    return worst;
}

static void test_scan_resistance(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof scan_cases / sizeof scan_cases[0]; k++) {
        double goal;
        double worst = scan_run(k, 0, &goal);
        if (worst < goal) {
            print_error("scan case %zu: a frame hit %.3f of its bytes, goal %.3f\n", k, worst,
                        goal);
            fail();
        }
    }
}

/* The failure the policy exists for: the same walks under plain LRU (the
 * order a frame per brick gives) hit nothing once they exceed the budget. */
static void test_scan_defeats_lru(void **state)
{
    (void)state;
    for (size_t k = 0; k < sizeof scan_cases / sizeof scan_cases[0]; k++) {
        double goal;
        if (scan_cases[k].kind != SCAN_SAME || scan_cases[k].b >= scan_cases[k].w)
            continue;
        assert_true(scan_run(k, 1, &goal) == 0.0);
    }
}

/* Many small entries: the hash grows past its initial size. */
static void test_many_entries(void **state)
{
    enum { N = 5000 };
    struct ramcache *c = ramcache_create(N * 8);
    struct ramcache_stats st;
    (void)state;

    for (int64_t id = 0; id < N; id++) {
        int64_t *p = ramcache_alloc(c, id * 7919, sizeof *p);
        assert_non_null(p);
        *p = id;
        if (id % 2 == 0)
            ramcache_unpin(c, id * 7919);
    }
    assert_consistent(c);
    for (int64_t id = 0; id < N; id++) {
        int64_t *p = ramcache_get(c, id * 7919);
        assert_non_null(p);
        assert_int_equal(*p, id);
    }
    ramcache_get_stats(c, &st);
    assert_int_equal(st.entries, N);
    assert_int_equal(st.hits, N);
    assert_int_equal(st.bytes, N * 8);
    assert_false(ramcache_contains(c, 1));
    ramcache_destroy(c);
}


/* Once the budget is full of same-sized bricks, every further allocation
 * reuses a block the cache already holds (no malloc: the heap stays as it
 * is frame after frame), through evictions and drops, and a block of
 * another size still fits after the spares of this size are given up. */
static void test_blocks_reused(void **state)
{
    (void)state;
    enum { N = 8, SZ = 1000 };
    struct ramcache *c = ramcache_create(N * SZ);
    assert_non_null(c);
    void *held[N];
    for (int i = 0; i < N; i++) {
        held[i] = ramcache_alloc(c, i, SZ);
        assert_non_null(held[i]);
        memset(held[i], i, SZ);
        ramcache_unpin(c, i);
    }
    for (int64_t id = N; id < 6 * N; id++) {
        if (id % 5 == 0)
            ramcache_drop(c, id - 1);
        void *p = ramcache_alloc(c, id, SZ);
        assert_non_null(p);
        int known = 0;
        for (int i = 0; i < N; i++)
            known |= p == held[i];
        if (!known)
            fail_msg("brick %lld: a new block %p, not one of the first %d", (long long)id, p, N);
        ramcache_unpin(c, id);
        assert_int_equal(ramcache_check(c), 0);
    }
    struct ramcache_stats st;
    ramcache_get_stats(c, &st);
    assert_true(st.bytes <= N * SZ);
    assert_non_null(ramcache_alloc(c, 1000, 3 * SZ));   /* spares are freed for it */
    ramcache_get_stats(c, &st);
    assert_true(st.bytes <= N * SZ && st.bytes >= 3 * SZ);
    assert_int_equal(ramcache_check(c), 0);
    ramcache_destroy(c);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_lru_order_table),
        cmocka_unit_test(test_frame_order_table),
        cmocka_unit_test(test_scan_resistance),
        cmocka_unit_test(test_scan_defeats_lru),
        cmocka_unit_test(test_pinned_never_evicted),
        cmocka_unit_test(test_alloc_fails_state_unchanged),
        cmocka_unit_test(test_counts),
        cmocka_unit_test(test_drop),
        cmocka_unit_test(test_double_pin),
        cmocka_unit_test(test_random_against_model),
        cmocka_unit_test(test_many_entries),
        cmocka_unit_test(test_blocks_reused),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
