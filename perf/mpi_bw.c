/*
 * mpi_bw.c - RAM-to-RAM bandwidth between ranks as the renderer sees it:
 * MPI_Get of whole bricks from the owner's shard windows (dist.c), for
 * perf/model.sh.  Run on 2 ranks, under tools/mpirun.sh (shared memory by
 * default, BRICKWALL_TRANSPORT=tcp for TCP only).
 *
 *   mpirun -np 2 mpi_bw STORE [LEVEL]
 *
 * Rank 1 drops the page cache of the shards it owns (posix_fadvise
 * POSIX_FADV_DONTNEED, before its windows map them), then waits.  Rank 0
 * Gets every brick of LEVEL (default the finest) held in those shards, one
 * at a time, in a fixed pseudo-random order (as a front-to-back walk meets
 * a Morton-ordered shard: the owner's read-ahead does not help), twice: round "cold" (the owner's pages come from its disk, the
 * thesis's worst case: disk to RAM, then RAM to RAM) and round "warm" (the
 * owner's page cache holds them: RAM to RAM only).  Every Get is checked
 * against the brick's CRC.  Rank 0 prints one line a round:
 *   "mpi_bw ROUND gets N bytes B seconds S"
 * Exit 0; 1 on a failed or corrupt Get; 2 on bad usage.
 */
#define _POSIX_C_SOURCE 200809L
#include "dist.h"
#include "fetch.h"
#include "store.h"

#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* Drops the page cache of the shards rank 1 of 2 owns. */
static void drop_owned(struct store *s)
{
    const struct oct_layout *lay = store_layout(s);
    int done[4096] = {0};
    for (int64_t id = 0; id < lay->nbricks; id++) {
        const struct store_brick *b = store_brick(s, id);
        if (b->shard == STORE_REPLICATED || b->shard >= 4096 || done[b->shard] ||
            dist_shard_owner(b->shard, 2) != 1)
            continue;
        done[b->shard] = 1;
        const char *path = store_brick_file(s, id);
        int fd = path ? open(path, O_RDONLY) : -1;
        if (fd >= 0) {
            posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED);
            close(fd);
        }
    }
}

int main(int argc, char **argv)
{
    int rank, size;
    if (dist_init(&argc, &argv, &rank, &size) < 0 || argc < 2 || argc > 3 || size != 2) {
        fprintf(stderr, "usage: mpirun -np 2 mpi_bw STORE [LEVEL]\n");
        return 2;
    }
    struct store *s = store_open(argv[1]);
    int ok = s != NULL && store_meta(s)->nshards >= 2;
    if (!dist_all_ok(ok)) {
        fprintf(stderr, "[rank %d] mpi_bw: %s\n", rank, s ? "need >= 2 shards" : bw_errmsg());
        dist_finalize();
        return 2;
    }
    const struct oct_layout *lay = store_layout(s);
    int level = argc > 2 ? atoi(argv[2]) : lay->nlevels - 1;
    if (level < 0 || level >= lay->nlevels)
        level = lay->nlevels - 1;
    if (rank == 1)
        drop_owned(s);
    struct dist_mem *m = dist_mem_create(s);
    if (!m) {
        fprintf(stderr, "[rank %d] mpi_bw: %s\n", rank, bw_errmsg());
        dist_finalize();
        return 2;
    }
    struct fetch_remote r;
    dist_mem_remote(m, &r);
    int rc = 0;
    dist_barrier();
    if (rank == 0) {
        size_t cap = oct_brick_bytes(lay, lay->level[level].first,
                                     (int)bw_type_size(store_meta(s)->type));
        int64_t count = lay->level[level].count;
        unsigned char *buf = malloc(cap);
        int64_t *order = malloc(sizeof *order * (size_t)count);
        for (int64_t i = 0; order && i < count; i++)
            order[i] = i;
        uint64_t x = 0x9E3779B97F4A7C15u;   /* xorshift64: the same order every run */
        for (int64_t i = count - 1; order && i > 0; i--) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            int64_t j = (int64_t)(x % (uint64_t)(i + 1)), t = order[i];
            order[i] = order[j];
            order[j] = t;
        }
        static const char *round_name[2] = {"cold", "warm"};
        for (int round = 0; buf && order && round < 2 && rc == 0; round++) {
            uint64_t n = 0, bytes = 0;
            double t0 = bw_now();
            for (int64_t i = 0; i < count && rc == 0; i++) {
                int64_t id = lay->level[level].first + order[i];
                const struct store_brick *b = store_brick(s, id);
                if (b->shard == STORE_REPLICATED || dist_shard_owner(b->shard, 2) != 1)
                    continue;
                memset(buf, 0xA5, (size_t)b->size);
                int h = r.start(r.ctx, id, buf, (size_t)b->size);
                int e = h < 0 ? h : r.wait(r.ctx, h);
                if (e < 0 || store_check_brick(s, id, buf) < 0) {
                    fprintf(stderr, "mpi_bw: brick %lld: %s\n", (long long)id, bw_errmsg());
                    rc = 1;
                }
                n++;
                bytes += b->size;
            }
            double dt = bw_now() - t0;
            if (rc == 0)
                printf("mpi_bw %s gets %llu bytes %llu seconds %.6f\n", round_name[round],
                       (unsigned long long)n, (unsigned long long)bytes, dt);
        }
        if (!buf || !order) {
            fprintf(stderr, "mpi_bw: no memory for a %zu-byte buffer\n", cap);
            rc = 1;
        }
        free(order);
        free(buf);
    }
    dist_mem_destroy(m);
    store_close(s);
    dist_finalize();
    return rc;
}
