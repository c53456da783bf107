/*
 * dist.h - the MPI box: ranks, tile ownership, collective go/no-go checks,
 * the steering primitives (broadcast of a command, notification that one is
 * waiting), gathering per-rank rows and mosaic tiles, and the distributed
 * brick memory (RMA windows over the shards).  With render_main.c the only
 * code that includes <mpi.h>.
 *
 * Threads: MPI runs MPI_THREAD_SERIALIZED; every MPI call made here holds
 * one lock, so these functions may be called from any thread.  No function
 * holds the lock while it waits for other ranks (non-blocking MPI and an
 * MPI_Test loop that drops it between tests), except MPI_Win_create and
 * MPI_Win_free inside dist_mem_create/destroy, which have no non-blocking
 * form.  The collectives (dist_all_ok, dist_barrier, dist_any, dist_max,
 * dist_bcast_bytes, dist_gather_text, dist_mem_create/destroy) must be
 * called in the same order on every rank, so call them from one thread.
 * If MPI grants less than SERIALIZED (dist_init then says so through
 * dist_serialized() == 0), call everything from the thread that called
 * dist_init.
 *
 * Errors: functions return 0 or a negative BW_E* code with the MPI error
 * string in the message.  After an MPI error the state of MPI is undefined
 * (an MPI_Test that failed may leave its operation running): end the job
 * with dist_abort().  Local failures (no memory) are passed through the
 * collective, so every rank returns the error and none hangs.
 *
 * One rank (size 1): every function works without MPI traffic.
 */
#ifndef DIST_H
#define DIST_H

#include "fetch.h"
#include "store.h"

#include <stddef.h>
#include <stdint.h>

/* Initialises MPI (MPI_THREAD_SERIALIZED when granted); sets rank and size. */
int dist_init(int *argc, char ***argv, int *rank, int *size);
/* 1 when MPI granted MPI_THREAD_SERIALIZED (the progress thread can run). */
int dist_serialized(void);
/* 1 when rank shares this rank's node (its memory: MPI_COMM_TYPE_SHARED,
 * learnt in dist_init), itself included. */
int dist_same_node(int rank);
/* Stops the progress thread and ends MPI (0 or negative).  Call
 * dist_mem_destroy on every dist_mem first. */
int dist_finalize(void);
/* Ends the whole job with status code code (after printing).  Stops the
 * progress thread and takes the MPI lock first (waiting at most 2 s for it:
 * a call of ours stuck inside MPI must not keep the job alive). */
void dist_abort(int code);

/* Collective: 1 when every rank passed ok != 0; 0 otherwise, also when MPI
 * failed (message recorded). */
int dist_all_ok(int ok);
int dist_barrier(void);
/* Collective logical OR: *out = 1 when any rank passed v != 0, else 0. */
int dist_any(int v, int *out);
/* Collective maximum of v over the ranks into *out (untouched on failure). */
int dist_max(double v, double *out);

/* Collective broadcast of rank 0's buffer.  Rank 0 passes its buffer *buf
 * of *len bytes (len 0 allowed, *buf may then be NULL) and keeps it.  Every
 * other rank gets a malloc'ed copy in *buf (the caller frees it) with
 * (*buf)[*len] == '\0'; what *buf held before is not freed.  On failure
 * (any rank without memory, or MPI) every rank returns the error; other
 * ranks get *buf = NULL, *len = 0. */
int dist_bcast_bytes(char **buf, size_t *len);

/* Rank 0 only: tells every other rank, without waiting for them, that the
 * command with sequence number seq is waiting (a 4-byte message each, sent
 * in order; the sends are completed and freed by later calls).  0 on one
 * rank; -BW_EARG on a rank other than 0. */
int dist_notify(uint32_t seq);
/* Other ranks: non-blocking check for notifications from rank 0.  Consumes
 * every one that arrived and returns 1 with *seq set to the largest of
 * their sequence numbers; 0 (*seq untouched) when none arrived, on rank 0
 * and on one rank; negative on MPI failure.  Costs one MPI_Improbe when
 * nothing arrived (a few microseconds). */
int dist_notified(uint32_t *seq);

/* Collective: the host name of every rank (MPI_Get_processor_name), in
 * rank order: (*out)[r * DIST_HOST_MAX] is rank r's, NUL-terminated.  *out
 * is malloc'ed (the caller frees it).  One rank: gethostname.  On failure
 * *out = NULL on every rank. */
#define DIST_HOST_MAX 256
int dist_hostnames(char **out);

/* Owner rank of tile index t (row-major over the wall) among size ranks
 * (without --display; with it, wall_assign_tiles deals them by host). */
int dist_tile_owner(int t, int size);
/* Rank owning shard k. */
int dist_shard_owner(int shard, int size);

/* Sends (rank != 0) or receives (rank 0) whole byte buffers of any size
 * (sent in pieces of at most 1 GiB): rank 0 calls dist_recv_bytes(from, tag,
 * buf, n) for each remote tile.  tag in [0, 32767]. */
int dist_send_bytes(int to, int tag, const void *buf, size_t n);
int dist_recv_bytes(int from, int tag, void *buf, size_t n);
/* Collective: rank 0 receives a variable-length text from each rank (for
 * CSV rows).  On rank 0, *out is the malloc'ed concatenation of every
 * rank's text in rank order (the caller frees it); on other ranks and on
 * failure *out = NULL.  A rank 0 without memory makes every rank return
 * -BW_ENOMEM. */
int dist_gather_text(const char *mine, char **out);
/* Collective: every rank sends every rank a list of fixed-size records.
 * send holds scount[r] records of `rec` bytes for each rank r in rank
 * order; *recv (grown with realloc to *cap records; the caller frees it)
 * receives the records sent to this rank, rank by rank, *n of them.  0, or
 * negative with a message on every rank when one cannot hold its records
 * or the bytes exceed MPI's int counts. */
int dist_exchange(const void *send, const int *scount, size_t rec, void **recv, int64_t *cap,
                  int64_t *n);

/* ---- distributed brick memory ---- */
struct dist_mem;
/* Collective: exposes the shards this rank owns (store_map_shard) in RMA
 * windows, one per shard, and starts the progress thread (when MPI is
 * SERIALIZED and BRICKWALL_NO_PROGRESS_THREAD is not 1).  NULL with message
 * on every rank when any rank failed. */
struct dist_mem *dist_mem_create(struct store *s);
/* Collective: waits for this rank's Gets, then frees the windows once every
 * rank is done reading.  When a Get anywhere failed and may still be
 * running, the windows are left alone (the job should abort).  NULL is
 * ignored (but then must be NULL on every rank). */
void dist_mem_destroy(struct dist_mem *m);
/* The fetch_remote view for fetcher_create(): owns_shard, start, wait,
 * pending, and -- only when no progress thread runs -- poll, which lets MPI
 * serve Gets aimed at this rank; fetcher_source() hands it to the renderer
 * as brick_source.poll (called between brick launches). */
void dist_mem_remote(struct dist_mem *m, struct fetch_remote *r);
/* Lets MPI progress once (serve Gets aimed at us): the poll of
 * dist_mem_remote, for callers that wait outside the renderer. */
void dist_mem_poll(struct dist_mem *m);
/* 1 while the progress thread runs. */
int dist_mem_progress_thread(const struct dist_mem *m);

#endif
