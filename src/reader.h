/*
 * reader.h - brick reads off the rendering thread.  A few threads read
 * bricks from the store's files into buffers the caller holds, so that a
 * rank's reads of its own shards and of its node's (fetch.c) are in flight
 * while it draws, as its Gets are, and the disk has several reads queued
 * at once.  Each read is through the page cache (store_read_brick) or past
 * it (store_read_brick_direct, into the thread's own bounce buffer), then
 * its CRC is checked.  Reads start in the order they were queued.
 */
#ifndef BW_READER_H
#define BW_READER_H

#include "store.h"

#include <stddef.h>
#include <stdint.h>

struct reader;

/* nthreads threads (1 to 16), at most `slots` reads (1 to 64) queued or
 * under way at once.  NULL with message. */
#define READER_MAX_THREADS 16
#define READER_MAX_SLOTS 64
struct reader *reader_create(struct store *s, int nthreads, int slots);
/* Finishes the reads under way and drops those not started (their handles
 * are void), then stops the threads.  NULL is ignored. */
void reader_destroy(struct reader *r);
/* Queues a read of brick id into buf (bufsize bytes).  The brick's shard
 * must be open (store_open_shard): the threads never open a file.  A
 * handle >= 0, or -BW_ERANGE when every slot is taken (message recorded). */
int reader_start(struct reader *r, int64_t id, void *buf, size_t bufsize, int direct);
/* Waits for handle's read and gives the handle back: store_read_brick's
 * result (0 or negative), its message recorded on this thread. */
int reader_wait(struct reader *r, int handle);

#endif
