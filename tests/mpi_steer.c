/*
 * mpi_steer.c - the steering primitives of dist.h on any number of ranks,
 * beside the RMA windows and the progress thread of a dist_mem over STORE
 * (tests/mpi.sh runs it at 1-4 ranks over shared memory and TCP only).
 * Usage: mpirun -np N mpi_steer STORE
 *
 * Checks, each on every rank:
 *   - dist_bcast_bytes of 0, 1, 1 MiB and 40 MiB: every byte of rank 0's
 *     pattern arrives, NUL-terminated, rank 0's buffer untouched;
 *   - dist_notify(1..5), 20 ms apart, while the other ranks loop on
 *     dist_notified and read remote bricks with Gets between the calls:
 *     every rank ends at 5, never sees a sequence number go backwards or
 *     beyond what was sent; then 6..10 at once: the largest (10) arrives,
 *     possibly in fewer calls; then nothing more; misuse is refused;
 *   - dist_any with only rank k set is 1 everywhere (every k), with none 0;
 *     dist_max of distinct values is the largest;
 *   - dist_gather_text of texts of different lengths (rank r sends r * 3000
 *     + 1 bytes) arrives in rank order on rank 0;
 *   - dist_notified with nothing waiting costs under NOTIFIED_MAX_US a call
 *     (median of batches; it is called between brick launches).
 * Prints one line per check from rank 0; exit 0 when every rank passed
 * every check, 1 otherwise, 2 on bad usage.
 */
#include "dist.h"
#include "fetch.h"
#include "store.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define NOTIFY_GAP_S 0.02
#define DEADLINE_S 20.0
#define NOTIFIED_CALLS 20000
#define NOTIFIED_BATCHES 100
#define NOTIFIED_MAX_US 50.0

static int rank, size, fails;

static void fail(const char *what, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void fail(const char *what, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "[rank %d] mpi_steer: FAIL %s: ", rank, what);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    fails++;
}

/* Every rank's verdict on one check; rank 0 prints it. */
static void report(const char *what, int local_fails, const char *detail)
{
    int any = 1;
    if (dist_any(local_fails, &any) < 0) {
        fprintf(stderr, "[rank %d] mpi_steer: dist_any: %s\n", rank, bw_errmsg());
        fails++;
    }
    if (rank == 0)
        printf("mpi_steer np=%d: %s %s%s%s\n", size, any ? "FAIL" : "ok  ", what,
               detail ? ": " : "", detail ? detail : "");
}

static unsigned char pattern(size_t i, size_t n) { return (unsigned char)((i * 131u + n * 7u) >> 3); }

static void sleep_s(double s)
{
    struct timespec ts = {(time_t)s, (long)((s - (double)(time_t)s) * 1e9)};
    nanosleep(&ts, NULL);
}

static void check_bcast(size_t n)
{
    int f0 = fails;
    char *buf = NULL;
    size_t len = 0;
    if (rank == 0) {
        len = n;
        if (n > 0 && !(buf = malloc(n))) {
            fail("bcast", "no memory for %zu bytes", n);
            len = 0;
        }
        for (size_t i = 0; buf && i < n; i++)
            buf[i] = (char)pattern(i, n);
    } else {
        buf = (char *)&len;   /* an input the call must not free */
    }
    int rc = dist_bcast_bytes(&buf, &len);
    if (rc < 0) {
        fprintf(stderr, "[rank %d] mpi_steer: dist_bcast_bytes(%zu): %s\n", rank, n, bw_errmsg());
        fails++;
    } else if (len != n) {
        fail("bcast length", "got %zu bytes, sent %zu", len, n);
    } else if (!buf && !(rank == 0 && n == 0)) {   /* rank 0 keeps its NULL */
        fail("bcast", "no buffer for %zu bytes", n);
    } else {
        size_t bad = 0, first = 0;
        for (size_t i = 0; i < n; i++)
            if ((unsigned char)buf[i] != pattern(i, n) && bad++ == 0)
                first = i;
        if (bad)
            fail("bcast bytes", "%zu of %zu bytes differ, the first at %zu", bad, n, first);
        if (rank != 0 && buf[n] != '\0')
            fail("bcast terminator", "byte %zu after the bytes is not NUL", n);
    }
    if (rank == 0 || rc == 0)
        free(buf);
    char what[64];
    snprintf(what, sizeof what, "bcast %zu bytes", n);
    report(what, fails - f0, NULL);
}

/* Remote bricks this rank can read (shards it does not own). */
struct gets {
    struct dist_mem *ctx;
    struct fetch_remote r;
    struct store *s;
    int64_t next, nbricks, done;
    unsigned char *buf;
};

/* One Get of the next remote brick, checked against its CRC. */
static void one_get(struct gets *g)
{
    if (!g->buf)
        return;
    for (int64_t tries = 0; tries < g->nbricks; tries++) {
        int64_t id = g->next;
        g->next = (g->next + 1) % g->nbricks;
        const struct store_brick *b = store_brick(g->s, id);
        if (b->shard == STORE_REPLICATED || g->r.owns_shard(g->r.ctx, b->shard) ||
            b->size > (64u << 20))
            continue;
        memset(g->buf, 0xA5, (size_t)b->size);
        int h = g->r.start(g->r.ctx, id, g->buf, (size_t)b->size);
        int rc = h < 0 ? h : g->r.wait(g->r.ctx, h);
        if (rc == 0)
            rc = store_check_brick(g->s, id, g->buf);
        if (rc < 0) {
            fprintf(stderr, "[rank %d] mpi_steer: Get of brick %lld: %s\n", rank, (long long)id,
                    bw_errmsg());
            fails++;
        }
        g->done++;
        return;
    }
}

/* The other ranks wait for notification `want`, reading bricks meanwhile;
 * returns the number of dist_notified calls that returned 1. */
static int await(uint32_t want, uint32_t *last, struct gets *g)
{
    int hits = 0;
    double t0 = bw_now(), tg = 0;
    while (*last < want && bw_now() - t0 < DEADLINE_S) {
        uint32_t s = 0;
        int rc = dist_notified(&s);
        if (rc < 0) {
            fprintf(stderr, "[rank %d] mpi_steer: dist_notified: %s\n", rank, bw_errmsg());
            fails++;
            break;
        }
        if (rc == 1) {
            hits++;
            if (s <= *last || s > want)
                fail("notified order", "seq %u after %u", (unsigned)s, (unsigned)*last);
            *last = s;
        }
        if (bw_now() - tg > 0.002) {   /* a Get every 2 ms, as a renderer would */
            one_get(g);
            tg = bw_now();
        }
    }
    if (*last != want)
        fail("notified", "ended at seq %u, want %u", (unsigned)*last, (unsigned)want);
    return hits;
}

static void check_notify(struct gets *g)
{
    int f0 = fails;
    uint32_t last = 0;
    char detail[160] = "";
    if (dist_barrier() < 0) {
        fprintf(stderr, "[rank %d] mpi_steer: dist_barrier: %s\n", rank, bw_errmsg());
        fails++;
    }
    if (rank == 0) {
        for (uint32_t s = 1; s <= 5; s++) {
            if (dist_notify(s) < 0) {
                fprintf(stderr, "[rank 0] mpi_steer: dist_notify(%u): %s\n", s, bw_errmsg());
                fails++;
            }
            sleep_s(NOTIFY_GAP_S);
        }
        uint32_t s = 99;
        int rc = dist_notified(&s);
        if (rc != 0 || s != 99)
            fail("notified on rank 0", "dist_notified returned %d (seq %u)", rc, (unsigned)s);
    } else {
        int hits = await(5, &last, g);
        snprintf(detail, sizeof detail, "seq 1..5 20 ms apart: rank %d saw %d of them, %lld Gets "
                 "meanwhile", rank, hits, (long long)g->done);
        if (dist_notify(7) != -BW_EARG)
            fail("notify misuse", "dist_notify on rank %d was not refused", rank);
    }
    /* a burst: 6..10 without pause, consumed in one call or a few */
    if (dist_barrier() < 0)
        fails++;
    if (rank == 0) {
        for (uint32_t s = 6; s <= 10; s++)
            if (dist_notify(s) < 0) {
                fprintf(stderr, "[rank 0] mpi_steer: dist_notify(%u): %s\n", s, bw_errmsg());
                fails++;
            }
    } else {
        int hits = await(10, &last, g);
        if (hits < 1 || hits > 5)
            fail("notified burst", "%d calls returned 1 for 5 notifications", hits);
    }
    if (dist_barrier() < 0)
        fails++;
    uint32_t s = 0;
    int rc = dist_notified(&s);
    if (rc != 0)
        fail("notified empty", "dist_notified returned %d (seq %u) with nothing sent", rc, (unsigned)s);
    /* rank 1 prints its detail through rank 0's line */
    report("notify/notified", fails - f0, size > 1 ? "every rank ends at 5, then 10, in order"
                                                   : "one rank: no traffic, nothing notified");
    if (rank == 1)
        printf("mpi_steer np=%d:      %s\n", size, detail);
}

static void check_any_max(void)
{
    int f0 = fails;
    for (int k = -1; k < size; k++) {
        int out = -1;
        if (dist_any(rank == k, &out) < 0) {
            fprintf(stderr, "[rank %d] mpi_steer: dist_any: %s\n", rank, bw_errmsg());
            fails++;
        } else if (out != (k >= 0)) {
            fail("dist_any", "only rank %d set (-1: none): got %d", k, out);
        }
    }
    double m = -1;
    if (dist_max(rank == size / 2 ? 7.5 : -(double)rank, &m) < 0 || m != 7.5)
        fail("dist_max", "got %g, want 7.5", m);
    if (dist_max(1.5 * rank, &m) < 0 || m != 1.5 * (size - 1))
        fail("dist_max", "got %g, want %g", m, 1.5 * (size - 1));
    if (!dist_all_ok(1) || dist_all_ok(rank != size - 1))
        fail("dist_all_ok", "dist_all_ok wrong");
    report("dist_any, dist_max, dist_all_ok", fails - f0, NULL);
}

static void check_gather(void)
{
    int f0 = fails;
    size_t n = (size_t)rank * 3000 + 1;
    char *mine = malloc(n + 1), *all = NULL;
    if (!mine) {
        fail("gather", "no memory");
        return;
    }
    for (size_t i = 0; i < n; i++)
        mine[i] = (char)('a' + (rank + (int)i) % 26);
    mine[n] = '\0';
    if (dist_gather_text(mine, &all) < 0) {
        fprintf(stderr, "[rank %d] mpi_steer: dist_gather_text: %s\n", rank, bw_errmsg());
        fails++;
    } else if (rank != 0 && all) {
        fail("gather", "rank %d got a text", rank);
    } else if (rank == 0) {
        size_t off = 0;
        for (int r = 0; r < size; r++) {
            size_t nr = (size_t)r * 3000 + 1;
            for (size_t i = 0; i < nr; i++)
                if (all[off + i] != (char)('a' + (r + (int)i) % 26)) {
                    fail("gather", "rank %d's text differs at byte %zu", r, i);
                    break;
                }
            off += nr;
        }
        if (strlen(all) != off)
            fail("gather", "length %zu, want %zu", strlen(all), off);
    }
    free(all);
    free(mine);
    report("dist_gather_text", fails - f0, NULL);
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* The cost is the median over NOTIFIED_BATCHES batches of calls, so that a
 * batch the scheduler preempted (these machines are shared) does not count
 * as the call's cost. */
static void check_notified_cost(void)
{
    int f0 = fails;
    double batch_us[NOTIFIED_BATCHES] = {0};
    uint32_t s;
    for (int b = 0; b < NOTIFIED_BATCHES; b++) {
        double t0 = bw_now();
        for (int i = 0; i < NOTIFIED_CALLS / NOTIFIED_BATCHES; i++)
            if (dist_notified(&s) != 0) {
                fail("notified cost", "call %d returned non-zero", i);
                b = NOTIFIED_BATCHES;
                break;
            }
        if (b < NOTIFIED_BATCHES)
            batch_us[b] = (bw_now() - t0) / (NOTIFIED_CALLS / NOTIFIED_BATCHES) * 1e6;
    }
    qsort(batch_us, NOTIFIED_BATCHES, sizeof batch_us[0], cmp_double);
    double us = batch_us[NOTIFIED_BATCHES / 2], worst = us;
    if (rank != 0 && us > NOTIFIED_MAX_US)
        fail("notified cost", "%.2f us a call (median batch), limit %.0f us", us, NOTIFIED_MAX_US);
    dist_max(rank == 0 && size > 1 ? 0 : us, &worst);
    char detail[112];
    snprintf(detail, sizeof detail, "%.2f us a call (median batch) on the slowest rank (limit %.0f us)",
             worst, NOTIFIED_MAX_US);
    report("dist_notified with nothing waiting", fails - f0, detail);
}

static volatile double sink;

/* A rank busy computing still serves Gets: with the progress thread it never
 * enters MPI; without it (BRICKWALL_NO_PROGRESS_THREAD=1) it calls the poll
 * hook that fetcher_source() hands the renderer, every POLL_EVERY_S, as the
 * renderer does between brick launches.  Rank 1 (owner of shard 1) computes
 * for BUSY_S; rank 0 times Gets of shard 1's bricks meanwhile. */
#define BUSY_S 3.0
#define POLL_EVERY_S 0.0005
#define SERVE_MAX_MS 1000.0  /* without progress >= 2.5 s; room for a loaded machine */
static void check_serve(struct gets *g)
{
    int f0 = fails;
    struct fetcher *f = NULL;
    struct brick_source src = {0};
    if (rank == 1) {
        if (!(f = fetcher_create(g->s, 1u << 20, &g->r)))
            fail("serve", "fetcher_create: %s", bw_errmsg());
        else
            fetcher_source(f, &src);
        if (f && (src.poll != NULL) == dist_mem_progress_thread(g->ctx))
            fail("serve", "brick_source.poll %s with the progress thread %s",
                 src.poll ? "set" : "NULL", dist_mem_progress_thread(g->ctx) ? "on" : "off");
    }
    if (dist_barrier() < 0)
        fails++;
    double t0 = bw_now(), worst = 0;
    int n = 0;
    if (rank == 1) {
        double x = 1, tp = t0;
        while (bw_now() - t0 < BUSY_S) {
            for (int i = 0; i < 1000; i++)
                x = x * 1.0000001 + 1e-9;
            if (src.poll && bw_now() - tp > POLL_EVERY_S) {
                src.poll(src.ctx);
                tp = bw_now();
            }
        }
        sink = x;
    } else if (rank == 0) {
        while (bw_now() - t0 < 0.2)
            ;   /* rank 1 is computing by now */
        for (int64_t id = 0; id < g->nbricks && bw_now() - t0 < BUSY_S - 0.3; id++) {
            const struct store_brick *b = store_brick(g->s, id);
            if (b->shard != 1 || b->size > (64u << 20))
                continue;
            double t1 = bw_now();
            int h = g->r.start(g->r.ctx, id, g->buf, (size_t)b->size);
            int rc = h < 0 ? h : g->r.wait(g->r.ctx, h);
            if (rc == 0)
                rc = store_check_brick(g->s, id, g->buf);
            double dt = bw_now() - t1;
            if (rc < 0) {
                fail("serve", "brick %lld: %s", (long long)id, bw_errmsg());
                break;
            }
            worst = dt > worst ? dt : worst;
            n++;
        }
        if (n == 0)
            fail("serve", "no Get was timed");
        else if (worst * 1e3 > SERVE_MAX_MS)
            fail("serve", "worst Get %.1f ms to a busy owner, limit %.0f ms", worst * 1e3,
                 SERVE_MAX_MS);
    }
    fetcher_destroy(f);
    char detail[128];
    snprintf(detail, sizeof detail, "%d Gets to rank 1 busy %s, worst %.2f ms (limit %.0f ms)", n,
             dist_mem_progress_thread(g->ctx) ? "without entering MPI" : "calling brick_source.poll",
             worst * 1e3, SERVE_MAX_MS);
    report("a busy owner serves", fails - f0, detail);
}

int main(int argc, char **argv)
{
    if (dist_init(&argc, &argv, &rank, &size) < 0 || argc != 2) {
        fprintf(stderr, "usage: mpirun -np N mpi_steer STORE\n");
        return 2;
    }
    struct store *s = store_open(argv[1]);
    if (!dist_all_ok(s != NULL)) {
        fprintf(stderr, "[rank %d] mpi_steer: %s\n", rank, s ? "another rank failed" : bw_errmsg());
        dist_finalize();
        return 2;
    }
    /* One rank needs no windows (the renderer makes none): Open MPI 4.1's
     * default one-sided components even refuse MPI_Win_create at -np 1. */
    struct dist_mem *m = size > 1 ? dist_mem_create(s) : NULL;
    if (size > 1 && !m) {
        fprintf(stderr, "[rank %d] mpi_steer: %s\n", rank, bw_errmsg());
        dist_finalize();
        return 2;
    }
    struct gets g = {.s = s, .nbricks = store_layout(s)->nbricks};
    if (m) {
        g.ctx = m;
        dist_mem_remote(m, &g.r);
        g.buf = malloc(64u << 20);
    }
    g.next = (int64_t)rank * 7 % g.nbricks;
    if (rank == 0)
        printf("mpi_steer np=%d: progress thread %s, MPI %s\n", size,
               !m ? "not needed (no windows)" : dist_mem_progress_thread(m) ? "running"
                                                                         : "off (poll hook)",
               dist_serialized() ? "SERIALIZED" : "below SERIALIZED");
    if (m && dist_mem_progress_thread(m) == (g.r.poll != NULL))
        fail("fetch_remote.poll", "progress thread %d, poll hook %d", dist_mem_progress_thread(m), g.r.poll != NULL);
    size_t sizes[] = {0, 1, 1u << 20, 40u << 20};
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++)
        check_bcast(sizes[i]);
    check_notify(&g);
    check_any_max();
    check_gather();
    check_notified_cost();
    if (m)
        check_serve(&g);
    free(g.buf);
    int any = 1;
    if (dist_any(fails, &any) < 0)
        any = 1;
    dist_mem_destroy(m);
    store_close(s);
    dist_finalize();
    if (rank == 0)
        printf("mpi_steer np=%d: %s\n", size, any ? "FAILED" : "all passed");
    return any ? 1 : 0;
}
