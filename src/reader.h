/*
 * reader.h - brick reads off the rendering thread.  A few threads read
 * bricks from the store's files into buffers the caller holds, so that a
 * rank's reads of its own shards and of its node's (fetch.c) are in flight
 * while it draws, as its Gets are, and the disk has several reads queued
 * at once.  Each read is through the page cache (store_read_brick) or past
 * it (store_read_brick_direct, into the thread's own bounce buffer), then
 * its CRC is checked.  A run of bricks that follow one another in a shard
 * file is read past the page cache in one request (store_read_run_direct):
 * this disk serves large requests at twice one brick's rate.  Reads start
 * in the order they were queued.
 */
#ifndef BW_READER_H
#define BW_READER_H

#include "store.h"

#include <stddef.h>
#include <stdint.h>

struct reader;

/* nthreads threads (1 to 16), at most `slots` bricks (1 to 64) queued or
 * under way at once, runs of up to run_bytes bytes (each thread's bounce
 * buffer holds one).  NULL with message. */
#define READER_MAX_THREADS 16
#define READER_MAX_SLOTS 64
#define READER_MAX_RUN 16
struct reader *reader_create(struct store *s, int nthreads, int slots, size_t run_bytes);
/* Finishes the reads under way and drops those not started (their handles
 * are void), then stops the threads.  NULL is ignored. */
void reader_destroy(struct reader *r);
/* Queues a read of brick id into buf (bufsize bytes).  The brick's shard
 * must be open (store_open_shard): the threads never open a file.  A
 * handle >= 0, or -BW_ERANGE when every slot is taken (message recorded). */
int reader_start(struct reader *r, int64_t id, void *buf, size_t bufsize, int direct);
/* Queues a run: bricks ids[0..n) (n up to READER_MAX_RUN) into bufs[i]
 * (sizes[i] bytes each), read in one request where they follow one another
 * in their shard's file and direct is set (store_read_run_direct), else
 * one by one on the same thread; their results come one by one too.  The
 * run's bytes must fit reader_create's run_bytes.  0 with a handle per
 * brick in handles[0..n), each waited for with reader_wait; or -BW_ERANGE
 * when fewer than n slots are free, -BW_EARG for a bad n (message
 * recorded, nothing queued). */
int reader_start_run(struct reader *r, const int64_t *ids, void *const *bufs,
                     const size_t *sizes, int n, int direct, int *handles);
/* Waits for handle's read and gives the handle back: store_read_brick's
 * result (0 or negative), its message recorded on this thread. */
int reader_wait(struct reader *r, int handle);

#endif
