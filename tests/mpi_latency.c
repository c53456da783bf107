/*
 * mpi_latency.c - a Get to an owner that is busy computing must complete
 * quickly: the owner's progress thread serves it although its main thread
 * never enters MPI.  Run with 2 ranks (tests/mpi.sh does, over shared memory
 * and over TCP only).  Usage: mpi_latency STORE LIMIT_MS
 *
 * Rank 1 owns shard 1 and spins for BUSY_S seconds without calling MPI;
 * rank 0 waits until rank 1 is surely busy, then reads bricks of shard 1
 * one at a time and times each, starting Gets only while rank 1 is surely
 * still busy.  Each Get must return exactly the bytes of the brick (its
 * CRC, and rank 0's own read of it from the store), into a poisoned
 * buffer, and take a finite, positive time below MAX_S.  Exit 0 when every
 * Get did and the slowest beat the limit; 1 otherwise; 2 on bad usage or
 * when no Get could be timed.
 */
#include "dist.h"
#include "fetch.h"
#include "store.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define BUSY_S 2.0
#define MARGIN_S 0.25     /* no Get starts later than BUSY_S - MARGIN_S */
#define MAX_S 5.0         /* a Get that takes longer is broken, not slow */
#define BUF_BYTES (64u << 20)

static volatile double sink;

static void spin(double seconds)
{
    double t0 = bw_now(), x = 1.0;
    while (bw_now() - t0 < seconds)
        for (int i = 0; i < 100000; i++)
            x = x * 1.0000001 + 1e-9;
    sink = x;
}

int main(int argc, char **argv)
{
    int rank, size;
    if (dist_init(&argc, &argv, &rank, &size) < 0 || argc != 3 || size != 2) {
        fprintf(stderr, "usage: mpirun -np 2 mpi_latency STORE LIMIT_MS\n");
        return 2;
    }
    double limit = atof(argv[2]) / 1000.0;
    struct store *s = store_open(argv[1]);
    int ok = s != NULL && store_meta(s)->nshards >= 2;
    if (!dist_all_ok(ok)) {
        fprintf(stderr, "[rank %d] mpi_latency: %s\n", rank, s ? "need >= 2 shards" : bw_errmsg());
        dist_finalize();
        return 2;
    }
    struct dist_mem *m = dist_mem_create(s);
    if (!m) {
        fprintf(stderr, "[rank %d] mpi_latency: %s\n", rank, bw_errmsg());
        dist_finalize();
        return 2;
    }
    struct fetch_remote r;
    dist_mem_remote(m, &r);
    int rc = 0;
    dist_barrier();
    double t_start = bw_now();   /* rank 1 starts spinning about now */
    if (rank == 1) {
        spin(BUSY_S);
    } else {
        spin(0.3);   /* rank 1 is inside its spin by now */
        double worst = 0, total = 0;
        int n = 0, late = 0;
        unsigned char *buf = malloc(BUF_BYTES), *disk = malloc(BUF_BYTES);
        const struct oct_layout *lay = store_layout(s);
        for (int64_t id = 0; buf && disk && id < lay->nbricks && n < 20; id++) {
            const struct store_brick *b = store_brick(s, id);
            if (b->shard != 1)
                continue;
            if (b->size > BUF_BYTES) {
                fprintf(stderr, "mpi_latency: brick %lld: %llu bytes > buffer\n",
                        (long long)id, (unsigned long long)b->size);
                rc = 2;
                break;
            }
            double t0 = bw_now();
            if (t0 - t_start > BUSY_S - MARGIN_S) {
                late = 1;   /* rank 1 may be done: no longer a busy owner */
                break;
            }
            memset(buf, 0xA5, (size_t)b->size);
            int h = r.start(r.ctx, id, buf, (size_t)b->size);
            int e = h < 0 ? h : r.wait(r.ctx, h);
            double dt = bw_now() - t0;
            if (e < 0 || store_check_brick(s, id, buf) < 0) {
                fprintf(stderr, "mpi_latency: brick %lld: %s\n", (long long)id, bw_errmsg());
                rc = 1;
                break;
            }
            worst = dt > worst ? dt : worst;
            total += dt;
            n++;
            /* the bytes the owner serves are the store's: rank 0 reads the
             * same brick itself (after the timing) */
            if (store_read_brick(s, id, disk, BUF_BYTES) < 0) {
                fprintf(stderr, "mpi_latency: brick %lld: %s\n", (long long)id, bw_errmsg());
                rc = 1;
                break;
            }
            if (memcmp(buf, disk, (size_t)b->size) != 0) {
                fprintf(stderr, "mpi_latency: brick %lld: the Get's %llu bytes differ "
                        "from the store's\n", (long long)id, (unsigned long long)b->size);
                rc = 1;
                break;
            }
            if (!(dt > 0 && dt < MAX_S)) {   /* also false for NaN */
                fprintf(stderr, "mpi_latency: brick %lld: Get took %g s, not in (0, %g) s\n",
                        (long long)id, dt, MAX_S);
                rc = 1;
                break;
            }
        }
        if (!buf || !disk) {
            fprintf(stderr, "mpi_latency: no memory for %u-byte buffers\n", BUF_BYTES);
            rc = 2;
        }
        free(disk);
        free(buf);
        printf("mpi_latency: %d Gets to a busy owner, mean %.2f ms, worst %.2f ms (limit %.0f ms)\n",
               n, n ? 1e3 * total / n : 0.0, 1e3 * worst, 1e3 * limit);
        if (n == 0 && rc == 0) {
            fprintf(stderr, "mpi_latency: %s\n", late ? "no Get started while the owner was busy"
                                                      : "shard 1 holds no bricks");
            rc = 2;
        } else if (worst > limit) {
            rc = 1;
        }
        if (late)
            printf("mpi_latency: stopped after %d Gets: the owner's busy %.1f s were ending\n",
                   n, BUSY_S);
    }
    dist_mem_destroy(m);
    store_close(s);
    dist_finalize();
    return rc;
}
