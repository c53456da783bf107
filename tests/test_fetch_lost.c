/*
 * test_fetch_lost.c - the fetcher never frees or reuses a buffer that a
 * failed Get may still write (fetch_remote.pending), and passes the remote
 * side's poll hook on to the renderer.  No MPI: a fake remote side whose
 * Gets fail on demand and then stay "running" until the test ends them, and
 * which writes into a Get's buffer late, as a stuck MPI_Rget could (a freed
 * buffer would be a heap-use-after-free under `make test SANITIZE=address`).
 *
 * The store: demo 48^3 in bricks of 16, everything but the root in 3 shards;
 * the fake says this rank owns no shard, so every sharded brick is remote.
 */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "fetch.h"
#include "prep.h"
#include "store.h"

#define NH 64

static char dir[256];

static int setup(void **state)
{
    (void)state;
    char tmp[] = "/tmp/bw_test_fetch_lost_XXXXXX";
    if (!mkdtemp(tmp))
        return -1;
    snprintf(dir, sizeof dir, "%s/s", tmp);
    struct prep_opts o = {0};
    o.vol.synthetic = "demo:48";
    o.out = dir;
    o.brick = 16;
    o.shards = 3;
    o.replicated_max = 1;
    struct prep_result r;
    return prep_store(&o, &r) < 0 ? -1 : 0;
}

static int teardown(void **state)
{
    (void)state;
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf '%.*s'", (int)(strlen(dir) - 2), dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* The fake remote side: handle h is slot h. */
struct fake {
    struct store *raw;              /* reads the bytes a Get returns */
    int fail_waits;                 /* this many next waits fail */
    int used[NH], running[NH];      /* running: failed, may still write */
    int64_t id[NH];
    void *buf[NH];
    size_t n[NH];
    int starts, polls;
};

static int fake_owns(void *ctx, int shard)
{
    (void)ctx;
    (void)shard;
    return 0;
}

static int fake_start(void *ctx, int64_t id, void *buf, size_t n)
{
    struct fake *fk = ctx;
    for (int h = 0; h < NH; h++)
        if (!fk->used[h]) {
            fk->used[h] = 1;
            fk->id[h] = id;
            fk->buf[h] = buf;
            fk->n[h] = n;
            fk->starts++;
            return h;
        }
    return bw_error(BW_EMPI, "fake: no handle left");
}

static int fake_wait(void *ctx, int h)
{
    struct fake *fk = ctx;
    assert_true(h >= 0 && h < NH && fk->used[h] && !fk->running[h]);
    if (fk->fail_waits > 0) {
        fk->fail_waits--;
        fk->running[h] = 1;    /* the handle stays held */
        return bw_error(BW_EMPI, "fake: MPI_Test failed on handle %d", h);
    }
    fk->used[h] = 0;
    return store_read_brick(fk->raw, fk->id[h], fk->buf[h], fk->n[h]);
}

static int fake_pending(void *ctx, int h)
{
    struct fake *fk = ctx;
    assert_true(h >= 0 && h < NH);
    if (!fk->running[h])
        assert_false(fk->used[h]);   /* only asked after a failed wait */
    return fk->running[h];
}

static void fake_poll(void *ctx)
{
    struct fake *fk = ctx;
    fk->polls++;
}

/* The stuck Gets write into their buffers late, then end. */
static int fake_finish(struct fake *fk)
{
    int n = 0;
    for (int h = 0; h < NH; h++)
        if (fk->running[h]) {
            memset(fk->buf[h], 0x5A, fk->n[h]);
            fk->running[h] = fk->used[h] = 0;
            n++;
        }
    return n;
}

/* The first n remote (sharded) bricks. */
static int64_t remote_bricks(struct store *s, int64_t *ids, int64_t n)
{
    const struct oct_layout *lay = store_layout(s);
    int64_t k = 0;
    for (int64_t id = 0; id < lay->nbricks && k < n; id++)
        if (store_brick(s, id)->shard >= 0)
            ids[k++] = id;
    return k;
}

static void open_all(struct store **s, struct fake *fk, struct fetcher **f,
                     struct brick_source *src)
{
    *s = store_open(dir);
    assert_non_null(*s);
    memset(fk, 0, sizeof *fk);
    fk->raw = store_open(dir);
    assert_non_null(fk->raw);
    struct fetch_remote rem = {.ctx = fk, .owns_shard = fake_owns, .start = fake_start,
                               .wait = fake_wait, .pending = fake_pending, .poll = fake_poll};
    *f = fetcher_create(*s, 16u << 20, &rem);
    assert_non_null(*f);
    fetcher_source(*f, src);
}

static void close_all(struct store *s, struct fake *fk, struct fetcher *f)
{
    fetcher_destroy(f);
    store_close(fk->raw);
    store_close(s);
}

/* acquire() alone: the failed Get's entry is kept, refused, and given back
 * once the Get is over; then the brick is fetched anew and intact. */
static void test_sync_get_fails(void **state)
{
    (void)state;
    struct store *s;
    struct fake fk;
    struct fetcher *f;
    struct brick_source src;
    open_all(&s, &fk, &f, &src);
    int64_t id;
    assert_int_equal(remote_bricks(s, &id, 1), 1);
    fk.fail_waits = 1;
    assert_null(src.acquire(src.ctx, id));
    assert_non_null(strstr(bw_errmsg(), "fake: MPI_Test failed"));
    /* still running: refused, no new Get, the buffer still allocated */
    assert_null(src.acquire(src.ctx, id));
    assert_non_null(strstr(bw_errmsg(), "failed Get may still be writing"));
    assert_int_equal(fk.starts, 1);
    assert_int_equal(fake_finish(&fk), 1);   /* writes into the kept buffer */
    const unsigned char *p = src.acquire(src.ctx, id);
    assert_non_null(p);
    assert_int_equal(fk.starts, 2);
    assert_int_equal(store_check_brick(s, id, p), 0);
    src.release(src.ctx, id);
    close_all(s, &fk, f);
}

/* The prefetch pipeline: Gets whose wait fails (in acquire, and when the next
 * prefetch drains the rest) are parked, not dropped. */
static void test_pipeline_gets_fail(void **state)
{
    (void)state;
    struct store *s;
    struct fake fk;
    struct fetcher *f;
    struct brick_source src;
    open_all(&s, &fk, &f, &src);
    int64_t ids[8];
    assert_int_equal(remote_bricks(s, ids, 8), 8);
    src.prefetch(src.ctx, ids, 8);
    int started = fk.starts;
    assert_true(started >= 2);
    fk.fail_waits = NH;              /* every wait fails from now on */
    assert_null(src.acquire(src.ctx, ids[0]));
    src.prefetch(src.ctx, ids, 0);   /* drains the rest: they fail too */
    int running = 0;
    for (int h = 0; h < NH; h++)
        running += fk.running[h];
    assert_int_equal(running, started);
    /* none of them is served or fetched again while it may be written */
    for (int k = 0; k < started; k++)
        assert_null(src.acquire(src.ctx, ids[k]));
    assert_int_equal(fk.starts, started);
    fk.fail_waits = 0;
    assert_int_equal(fake_finish(&fk), started);
    for (int k = 0; k < 8; k++) {
        const void *p = src.acquire(src.ctx, ids[k]);
        assert_non_null(p);
        assert_int_equal(store_check_brick(s, ids[k], p), 0);
        src.release(src.ctx, ids[k]);
    }
    close_all(s, &fk, f);
}

/* With every parking place held by a Get that may still write, no new Get
 * starts (each must have a place should it fail). */
static void test_no_get_without_a_place(void **state)
{
    (void)state;
    struct store *s;
    struct fake fk;
    struct fetcher *f;
    struct brick_source src;
    open_all(&s, &fk, &f, &src);
    int64_t ids[40];
    int64_t n = remote_bricks(s, ids, 40);
    assert_true(n >= 20);
    fk.fail_waits = NH;
    int64_t k = 0, refused = -1;
    for (; k < n && refused < 0; k++) {
        assert_null(src.acquire(src.ctx, ids[k]));
        if (strstr(bw_errmsg(), "no more remote reads"))
            refused = k;
    }
    assert_true(refused >= 8 && refused < 40);
    assert_int_equal(fk.starts, refused);
    fk.fail_waits = 0;
    assert_int_equal(fake_finish(&fk), refused);
    const void *p = src.acquire(src.ctx, ids[refused]);
    assert_non_null(p);
    src.release(src.ctx, ids[refused]);
    close_all(s, &fk, f);
}

/* fetch_remote.poll reaches the renderer as brick_source.poll; without it
 * the source has none. */
static void test_poll_passed_on(void **state)
{
    (void)state;
    struct store *s;
    struct fake fk;
    struct fetcher *f;
    struct brick_source src;
    open_all(&s, &fk, &f, &src);
    assert_non_null(src.poll);
    src.poll(src.ctx);
    src.poll(src.ctx);
    assert_int_equal(fk.polls, 2);
    fetcher_destroy(f);
    struct fetch_remote rem = {.ctx = &fk, .owns_shard = fake_owns, .start = fake_start,
                               .wait = fake_wait};
    assert_non_null(f = fetcher_create(s, 1u << 20, &rem));
    fetcher_source(f, &src);
    assert_null(src.poll);
    fetcher_destroy(f);
    assert_non_null(f = fetcher_create(s, 1u << 20, NULL));
    fetcher_source(f, &src);
    assert_null(src.poll);
    close_all(s, &fk, f);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sync_get_fails),
        cmocka_unit_test(test_pipeline_gets_fail),
        cmocka_unit_test(test_no_get_without_a_place),
        cmocka_unit_test(test_poll_passed_on),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
