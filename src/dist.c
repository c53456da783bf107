/*
 * dist.c - everything MPI: ranks and tiles, go/no-go checks, steering
 * (broadcast, notifications), gathers, and the distributed brick memory.
 *
 * Distributed memory: shard k lives on rank k mod N, memory-mapped from its
 * local disk (the OS pages bricks in on demand) and exposed in RMA window k.
 * Any rank reads a brick with a passive-target MPI_Rget inside one
 * MPI_Win_lock_all epoch that lasts the whole run; serving touches none of
 * the owner's caches (thesis 3.5.2).
 *
 * Progress: with only TCP (osc pt2pt) a Get moves only while the target is
 * inside MPI, and a rendering rank sits in OpenCL for seconds.  So each rank
 * runs a progress thread that enters MPI (MPI_Iprobe) every PROGRESS_US
 * microseconds.  Open MPI's osc pt2pt refuses MPI_THREAD_MULTIPLE, so MPI is
 * initialised MPI_THREAD_SERIALIZED and every MPI call in this file holds
 * `mpi_lock`.  Waiting for other ranks is an MPI_Test loop that drops the
 * lock between tests (wait_req), so the progress thread -- and any other
 * thread of ours -- gets in while we wait; only MPI_Win_create/free (no
 * non-blocking form) and MPI_Init/Finalize block with the lock held.  If MPI
 * grants less than SERIALIZED there is no thread: dist_mem_remote() then
 * hands out a poll hook (fetch_remote.poll -> brick_source.poll, which the
 * renderer calls between brick launches), and that is all the progress
 * there is.
 *
 * Communicators: the caller's tagged messages (dist_send/recv_bytes) and the
 * windows use MPI_COMM_WORLD; collectives, notifications and the text
 * gather use `ctl`, a duplicate, so that no tag of ours can match a message
 * of theirs.
 *
 * Get slots: a handle is an index into dist_mem.req.  FREE -> BUSY on
 * MPI_Rget; BUSY -> FREE when MPI_Test says done (or failed and freed the
 * request); BUSY -> LOST when MPI_Test failed and left the request alive: the
 * Get may still write its buffer, so the slot is never reused and
 * pending_get() keeps telling the fetcher to hold the buffer until a later
 * MPI_Test completes it.
 */
#define _POSIX_C_SOURCE 200809L
#include "dist.h"

#include <errno.h>
#include <limits.h>
#include <mpi.h>
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define PROGRESS_US 200
#define MAX_INFLIGHT 64
#define WAIT_YIELDS 64        /* tests that yield before wait_req sleeps */
#define WAIT_SLEEP_NS 20000L  /* then 20 us between tests */
#define ABORT_LOCK_S 2
#define CHUNK (1 << 30)       /* MPI counts are ints: large buffers in pieces */
#define TAG_MAX 32767         /* the MPI_TAG_UB every MPI guarantees */
#define TAG_NOTIFY 1
#define TAG_GATHER 2

/* dist_exchange's per-rank counts and displacements (5 x nranks ints,
 * from dist_init to dist_finalize: no rank can fail to have them when the
 * others are already in the collective) */
static int *xcounts;
/* per rank, the lowest rank of its node (the ranks that share memory,
 * MPI_COMM_TYPE_SHARED); from dist_init to dist_finalize */
static int *node_of;

static pthread_mutex_t mpi_lock = PTHREAD_MUTEX_INITIALIZER;
#define LOCK() pthread_mutex_lock(&mpi_lock)
#define UNLOCK() pthread_mutex_unlock(&mpi_lock)

/* Set once by dist_init, read-only afterwards. */
static int thread_level = MPI_THREAD_SINGLE;
static int my_rank, nranks = 1;
static MPI_Comm ctl = MPI_COMM_NULL;

/* The progress thread, shared by every dist_mem (users counts them). */
static pthread_mutex_t progress_mx = PTHREAD_MUTEX_INITIALIZER;
static pthread_t progress_tid;
static int progress_users, progress_running;
static atomic_int progress_stop;
static atomic_int progress_err;   /* MPI error code that ended the thread */

static int mpi_fail(int err, const char *what)
{
    char msg[MPI_MAX_ERROR_STRING];
    int n = 0;
    if (MPI_Error_string(err, msg, &n) != MPI_SUCCESS)
        snprintf(msg, sizeof msg, "MPI error code %d", err);
    return bw_error(BW_EMPI, "%s failed: %s", what, msg);
}

/* Between two MPI_Tests: yield first (another rank may need this core),
 * then sleep briefly. */
static void backoff(int *spins)
{
    if (*spins < WAIT_YIELDS) {
        (*spins)++;
        sched_yield();
    } else {
        struct timespec ts = {0, WAIT_SLEEP_NS};
        nanosleep(&ts, NULL);
    }
}

/* Waits for *req with the lock dropped between tests.  On an MPI error the
 * operation's state is undefined (see dist.h: abort). */
static int wait_req(MPI_Request *req, const char *what)
{
    int spins = 0;
    for (;;) {
        int done = 0;
        LOCK();
        int err = MPI_Test(req, &done, MPI_STATUS_IGNORE);
        UNLOCK();
        if (err != MPI_SUCCESS)
            return mpi_fail(err, what);
        if (done)
            return 0;
        backoff(&spins);
    }
}

/* Finishes a non-blocking call that returned err and, when it started,
 * req: waits for it. */
static int finish(int err, MPI_Request *req, const char *what)
{
    return err != MPI_SUCCESS ? mpi_fail(err, what) : wait_req(req, what);
}

int dist_init(int *argc, char ***argv, int *rank, int *size)
{
    int err = MPI_Init_thread(argc, argv, MPI_THREAD_SERIALIZED, &thread_level);
    if (err != MPI_SUCCESS)
        return bw_error(BW_EMPI, "MPI_Init_thread failed (code %d)", err);
    if ((err = MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN)) != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Comm_set_errhandler");
    if ((err = MPI_Comm_rank(MPI_COMM_WORLD, &my_rank)) != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Comm_rank");
    if ((err = MPI_Comm_size(MPI_COMM_WORLD, &nranks)) != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Comm_size");
    if ((err = MPI_Comm_dup(MPI_COMM_WORLD, &ctl)) != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Comm_dup");
    if ((err = MPI_Comm_set_errhandler(ctl, MPI_ERRORS_RETURN)) != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Comm_set_errhandler");
    if (!(xcounts = malloc(sizeof *xcounts * 5 * (size_t)nranks)) ||
        !(node_of = malloc(sizeof *node_of * (size_t)nranks)))
        return bw_error(BW_ENOMEM, "no memory for %d ranks' counts", nranks);
    /* before the progress thread: blocking collectives are fine here */
    MPI_Comm node;
    int lowest = my_rank;
    if ((err = MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, my_rank, MPI_INFO_NULL,
                                   &node)) != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Comm_split_type");
    err = MPI_Allreduce(MPI_IN_PLACE, &lowest, 1, MPI_INT, MPI_MIN, node);
    MPI_Comm_free(&node);
    if (err != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Allreduce of the node's ranks");
    if ((err = MPI_Allgather(&lowest, 1, MPI_INT, node_of, 1, MPI_INT, ctl)) != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Allgather of the ranks' nodes");
    *rank = my_rank;
    *size = nranks;
    return 0;
}

int dist_serialized(void) { return thread_level >= MPI_THREAD_SERIALIZED; }

int dist_same_node(int rank)
{
    return rank == my_rank ||
           (node_of && rank >= 0 && rank < nranks && node_of[rank] == node_of[my_rank]);
}

/* ---- notifications (rank 0's pending sends) ---- */

/* One dist_notify: the value every send reads and its requests. */
struct notify_batch {
    struct notify_batch *next;
    uint32_t seq;
    int n;
    MPI_Request req[];
};
static struct notify_batch *notify_head;   /* rank 0's; under mpi_lock */

/* Frees the batches whose sends completed; under the lock.  A batch whose
 * test failed stays (MPI may still read its seq). */
static int notify_reap(void)
{
    int rc = 0;
    for (struct notify_batch **p = &notify_head; *p;) {
        struct notify_batch *b = *p;
        int done = 0;
        int err = MPI_Testall(b->n, b->req, &done, MPI_STATUSES_IGNORE);
        if (err != MPI_SUCCESS && rc == 0)
            rc = mpi_fail(err, "MPI_Testall on notifications");
        if (err == MPI_SUCCESS && done) {
            *p = b->next;
            free(b);
        } else {
            p = &b->next;
        }
    }
    return rc;
}

int dist_notify(uint32_t seq)
{
    if (my_rank != 0)
        return bw_error(BW_EARG, "dist_notify: called on rank %d (rank 0 only)", my_rank);
    if (nranks == 1)
        return 0;
    struct notify_batch *b = malloc(sizeof *b + sizeof b->req[0] * (size_t)(nranks - 1));
    LOCK();
    int rc = notify_reap();
    if (!b) {
        UNLOCK();
        return bw_error(BW_ENOMEM, "dist_notify: no memory for seq %u", (unsigned)seq);
    }
    b->seq = seq;
    b->n = 0;
    int err = MPI_SUCCESS;
    for (int r = 1; r < nranks && err == MPI_SUCCESS; r++) {
        err = MPI_Isend(&b->seq, 1, MPI_UINT32_T, r, TAG_NOTIFY, ctl, &b->req[b->n]);
        if (err == MPI_SUCCESS)
            b->n++;
    }
    /* the started sends read b->seq until they complete: keep b either way */
    b->next = notify_head;
    notify_head = b;
    UNLOCK();
    if (err != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Isend of a notification");
    return rc;
}

int dist_notified(uint32_t *seq)
{
    if (my_rank == 0 || nranks == 1)
        return 0;
    int got = 0, err = MPI_SUCCESS;
    uint32_t best = 0;
    LOCK();
    for (;;) {
        int flag = 0;
        MPI_Message msg;
        err = MPI_Improbe(0, TAG_NOTIFY, ctl, &flag, &msg, MPI_STATUS_IGNORE);
        if (err != MPI_SUCCESS || !flag)
            break;
        uint32_t v = 0;
        if ((err = MPI_Mrecv(&v, 1, MPI_UINT32_T, &msg, MPI_STATUS_IGNORE)) != MPI_SUCCESS)
            break;
        if (!got || v > best)
            best = v;
        got = 1;
    }
    UNLOCK();
    if (got)
        *seq = best;   /* also after an error: these were consumed */
    if (err != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Improbe/MPI_Mrecv of a notification");
    return got;
}

/* ---- the progress thread ---- */

static void *progress_main(void *arg)
{
    (void)arg;
    struct timespec ts = {0, PROGRESS_US * 1000L};
    while (!atomic_load(&progress_stop)) {
        int flag;
        LOCK();
        int err = MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag,
                             MPI_STATUS_IGNORE);
        UNLOCK();
        if (err != MPI_SUCCESS) {
            /* reported by the next start_get; the thread cannot go on */
            atomic_store(&progress_err, err);
            break;
        }
        nanosleep(&ts, NULL);
    }
    return NULL;
}

/* Takes a reference on the thread, starting it if needed; 1 when it runs. */
static int progress_acquire(void)
{
    pthread_mutex_lock(&progress_mx);
    if (!progress_running) {
        atomic_store(&progress_stop, 0);
        atomic_store(&progress_err, MPI_SUCCESS);
        if (pthread_create(&progress_tid, NULL, progress_main, NULL) == 0)
            progress_running = 1;
    }
    if (progress_running)
        progress_users++;
    int r = progress_running;
    pthread_mutex_unlock(&progress_mx);
    return r;
}

static void progress_join(void)
{
    atomic_store(&progress_stop, 1);
    pthread_join(progress_tid, NULL);
    progress_running = 0;
}

static void progress_release(void)
{
    pthread_mutex_lock(&progress_mx);
    if (progress_users > 0 && --progress_users == 0 && progress_running)
        progress_join();
    pthread_mutex_unlock(&progress_mx);
}

int dist_finalize(void)
{
    pthread_mutex_lock(&progress_mx);
    if (progress_running)
        progress_join();
    progress_users = 0;
    pthread_mutex_unlock(&progress_mx);
    LOCK();
    /* unanswered notification sends are left to MPI (their batches leak) */
    notify_reap();
    for (struct notify_batch *b = notify_head; b; b = b->next)
        for (int i = 0; i < b->n; i++)
            if (b->req[i] != MPI_REQUEST_NULL)
                MPI_Request_free(&b->req[i]);
    notify_head = NULL;
    free(xcounts);
    xcounts = NULL;
    free(node_of);
    node_of = NULL;
    int e1 = ctl != MPI_COMM_NULL ? MPI_Comm_free(&ctl) : MPI_SUCCESS;
    int e2 = MPI_Finalize();
    UNLOCK();
    /* no MPI_Error_string after MPI_Finalize (MPI-3): codes only */
    if (e1 != MPI_SUCCESS)
        return bw_error(BW_EMPI, "MPI_Comm_free failed (code %d)", e1);
    return e2 == MPI_SUCCESS ? 0 : bw_error(BW_EMPI, "MPI_Finalize failed (code %d)", e2);
}

void dist_abort(int code)
{
    atomic_store(&progress_stop, 1);
    /* Under SERIALIZED no other thread of ours may be inside MPI while we
     * abort; but one stuck in a blocking call must not keep the job alive. */
    struct timespec until;
    clock_gettime(CLOCK_REALTIME, &until);
    until.tv_sec += ABORT_LOCK_S;
    pthread_mutex_timedlock(&mpi_lock, &until);
    MPI_Abort(MPI_COMM_WORLD, code);
    abort();   /* MPI_Abort does not return; if it did, end this process */
}

/* ---- collectives ---- */

/* Collective MIN of an int over ctl: the go/no-go of every rank. */
static int all_min(int v, int *out)
{
    MPI_Request req;
    LOCK();
    int err = MPI_Iallreduce(&v, out, 1, MPI_INT, MPI_MIN, ctl, &req);
    UNLOCK();
    return finish(err, &req, "MPI_Iallreduce");
}

int dist_all_ok(int ok)
{
    int all = ok != 0;
    if (nranks > 1 && all_min(ok != 0, &all) < 0)
        return 0;
    return all;
}

int dist_barrier(void)
{
    if (nranks == 1)
        return 0;
    MPI_Request req;
    LOCK();
    int err = MPI_Ibarrier(ctl, &req);
    UNLOCK();
    return finish(err, &req, "MPI_Ibarrier");
}

int dist_any(int v, int *out)
{
    int mine = v != 0, any = mine;
    if (nranks > 1) {
        MPI_Request req;
        LOCK();
        int err = MPI_Iallreduce(&mine, &any, 1, MPI_INT, MPI_LOR, ctl, &req);
        UNLOCK();
        int rc = finish(err, &req, "MPI_Iallreduce");
        if (rc < 0)
            return rc;
    }
    *out = any;
    return 0;
}

int dist_max(double v, double *out)
{
    double m = v;
    if (nranks > 1) {
        MPI_Request req;
        LOCK();
        int err = MPI_Iallreduce(&v, &m, 1, MPI_DOUBLE, MPI_MAX, ctl, &req);
        UNLOCK();
        int rc = finish(err, &req, "MPI_Iallreduce");
        if (rc < 0)
            return rc;
    }
    *out = m;
    return 0;
}

/* Broadcast from rank 0 of n bytes at p, in pieces. */
static int bcast_chunks(char *p, uint64_t n)
{
    while (n > 0) {
        int c = n > CHUNK ? CHUNK : (int)n;
        MPI_Request req;
        LOCK();
        int err = MPI_Ibcast(p, c, MPI_BYTE, 0, ctl, &req);
        UNLOCK();
        int rc = finish(err, &req, "MPI_Ibcast");
        if (rc < 0)
            return rc;
        p += c;
        n -= (uint64_t)c;
    }
    return 0;
}

/* Broadcasts rank 0's verdict *ok to every rank. */
static int root_says(int *ok)
{
    MPI_Request req;
    LOCK();
    int err = MPI_Ibcast(ok, 1, MPI_INT, 0, ctl, &req);
    UNLOCK();
    return finish(err, &req, "MPI_Ibcast");
}

int dist_bcast_bytes(char **buf, size_t *len)
{
    if (nranks == 1)
        return 0;
    /* rank 0 sends the length, or UINT64_MAX for "no buffer" */
    uint64_t n = 0;
    if (my_rank == 0)
        n = *len > 0 && !*buf ? UINT64_MAX : (uint64_t)*len;
    else {
        *buf = NULL;
        *len = 0;
    }
    MPI_Request req;
    LOCK();
    int err = MPI_Ibcast(&n, 1, MPI_UINT64_T, 0, ctl, &req);
    UNLOCK();
    int rc = finish(err, &req, "MPI_Ibcast");
    if (rc < 0)
        return rc;
    if (n == UINT64_MAX)
        return bw_error(BW_EARG, "dist_bcast_bytes: rank 0 passed no buffer for %zu bytes",
                        my_rank == 0 ? *len : 0);
    char *copy = NULL;
    int ok = 1;
    if (my_rank != 0 && (n >= SIZE_MAX || !(copy = malloc((size_t)n + 1))))
        ok = 0;
    /* every rank learns whether all hold the bytes before they move */
    int all = 0;
    if ((rc = all_min(ok, &all)) < 0) {
        free(copy);
        return rc;
    }
    if (!all) {
        free(copy);
        return bw_error(BW_ENOMEM, "dist_bcast_bytes: %s no memory for %llu bytes",
                        ok ? "another rank has" : "this rank has", (unsigned long long)n);
    }
    if ((rc = bcast_chunks(my_rank == 0 ? *buf : copy, n)) < 0) {
        free(copy);
        return rc;
    }
    if (my_rank != 0) {
        copy[n] = '\0';
        *buf = copy;
        *len = (size_t)n;
    }
    return 0;
}

/* ---- point to point ---- */

static int send_chunks(const char *p, size_t n, int to, int tag, MPI_Comm comm)
{
    do {
        int c = n > CHUNK ? CHUNK : (int)n;
        MPI_Request req;
        LOCK();
        int err = MPI_Isend(p, c, MPI_BYTE, to, tag, comm, &req);
        UNLOCK();
        int rc = finish(err, &req, "MPI_Isend");
        if (rc < 0)
            return rc;
        p += c;
        n -= (size_t)c;
    } while (n > 0);
    return 0;
}

static int recv_chunks(char *p, size_t n, int from, int tag, MPI_Comm comm)
{
    do {
        int c = n > CHUNK ? CHUNK : (int)n;
        MPI_Request req;
        LOCK();
        int err = MPI_Irecv(p, c, MPI_BYTE, from, tag, comm, &req);
        UNLOCK();
        int rc = finish(err, &req, "MPI_Irecv");
        if (rc < 0)
            return rc;
        p += c;
        n -= (size_t)c;
    } while (n > 0);
    return 0;
}

int dist_hostnames(char **out)
{
    char mine[DIST_HOST_MAX];
    int ok = 1;
    memset(mine, 0, sizeof mine);
    *out = NULL;
    if (nranks > 1) {
        int len = 0;
        char name[MPI_MAX_PROCESSOR_NAME + 1];
        LOCK();
        int err = MPI_Get_processor_name(name, &len);
        UNLOCK();
        if (err != MPI_SUCCESS) {
            mpi_fail(err, "MPI_Get_processor_name");
            ok = 0;
            len = 0;
        }
        if (len < 0)
            len = 0;
        if (len > DIST_HOST_MAX - 1)
            len = DIST_HOST_MAX - 1;
        memcpy(mine, name, (size_t)len);   /* mine is zeroed: NUL-terminated */
    } else if (gethostname(mine, sizeof mine - 1) != 0) {
        return bw_error(BW_EIO, "gethostname: %s", strerror(errno));
    }
    char *all = ok ? malloc((size_t)nranks * DIST_HOST_MAX) : NULL;
    if (ok && !all)
        ok = bw_error(BW_ENOMEM, "no memory for %d host names", nranks) == 0;
    /* every rank learns of a failure anywhere, so none waits in the gather */
    if (nranks > 1 && !dist_all_ok(ok)) {
        free(all);
        return ok ? bw_error(BW_EMPI, "host names: another rank failed") : -BW_EMPI;
    }
    if (!ok)
        return -BW_ENOMEM;
    if (nranks == 1) {
        memcpy(all, mine, DIST_HOST_MAX);
    } else {
        MPI_Request req;
        LOCK();
        int err = MPI_Iallgather(mine, DIST_HOST_MAX, MPI_CHAR, all, DIST_HOST_MAX, MPI_CHAR,
                                 ctl, &req);
        UNLOCK();
        int rc = finish(err, &req, "MPI_Iallgather");
        if (rc < 0) {
            free(all);
            return rc;
        }
    }
    for (int r = 0; r < nranks; r++)
        all[(size_t)r * DIST_HOST_MAX + DIST_HOST_MAX - 1] = '\0';
    *out = all;
    return 0;
}

int dist_tile_owner(int t, int size) { return t % size; }
int dist_shard_owner(int shard, int size) { return shard % size; }

int dist_send_bytes(int to, int tag, const void *buf, size_t n)
{
    if (tag < 0 || tag > TAG_MAX)
        return bw_error(BW_ERANGE, "dist_send_bytes: tag %d outside [0, %d]", tag, TAG_MAX);
    return send_chunks(buf, n, to, tag, MPI_COMM_WORLD);
}

int dist_recv_bytes(int from, int tag, void *buf, size_t n)
{
    if (tag < 0 || tag > TAG_MAX)
        return bw_error(BW_ERANGE, "dist_recv_bytes: tag %d outside [0, %d]", tag, TAG_MAX);
    return recv_chunks(buf, n, from, tag, MPI_COMM_WORLD);
}

/* *recv grown to hold n records of rec bytes (capacity *cap records). */
static int grow_records(void **recv, int64_t *cap, int64_t n, size_t rec)
{
    if (bw_grow(recv, cap, n, rec, 1) < 0)
        return bw_error(BW_ENOMEM, "dist_exchange: no memory for %lld records", (long long)n);
    return 0;
}

int dist_exchange(const void *send, const int *scount, size_t rec, void **recv, int64_t *cap,
                  int64_t *n)
{
    *n = 0;
    if (nranks == 1) {
        int rc = grow_records(recv, cap, scount[0], rec);
        if (rc < 0)
            return rc;
        if (scount[0] > 0)
            memcpy(*recv, send, (size_t)scount[0] * rec);
        *n = scount[0];
        return 0;
    }
    int *rcount = xcounts, *sbytes = rcount + nranks, *sdispl = sbytes + nranks;
    int *rbytes = sdispl + nranks, *rdispl = rbytes + nranks;
    MPI_Request req;
    LOCK();
    int err = MPI_Ialltoall(scount, 1, MPI_INT, rcount, 1, MPI_INT, ctl, &req);
    UNLOCK();
    int rc = finish(err, &req, "MPI_Ialltoall");
    if (rc < 0)
        return rc;
    int64_t sent = 0, total = 0;
    for (int r = 0; r < nranks; r++) {
        sdispl[r] = (int)(sent * (int64_t)rec);
        rdispl[r] = (int)(total * (int64_t)rec);
        sbytes[r] = (int)((int64_t)scount[r] * (int64_t)rec);
        rbytes[r] = (int)((int64_t)rcount[r] * (int64_t)rec);
        sent += scount[r];
        total += rcount[r];
        if ((sent + 1) * (int64_t)rec > INT_MAX || (total + 1) * (int64_t)rec > INT_MAX) {
            rc = bw_error(BW_ERANGE, "dist_exchange: more than %d bytes of records", INT_MAX);
            break;
        }
    }
    if (rc == 0)
        rc = grow_records(recv, cap, total, rec);
    /* every rank goes on, or none */
    if (!dist_all_ok(rc == 0))
        return rc < 0 ? rc
                      : bw_error(BW_ENOMEM, "dist_exchange: another rank cannot take its records");
    LOCK();
    err = MPI_Ialltoallv(send, sbytes, sdispl, MPI_BYTE, *recv, rbytes, rdispl, MPI_BYTE, ctl,
                         &req);
    UNLOCK();
    if ((rc = finish(err, &req, "MPI_Ialltoallv")) < 0)
        return rc;
    *n = total;
    return 0;
}

int dist_gather_text(const char *mine, char **out)
{
    *out = NULL;
    size_t len = strlen(mine);
    if (nranks == 1) {
        if (!(*out = malloc(len + 1)))
            return bw_error(BW_ENOMEM, "dist_gather_text: no memory for %zu bytes", len);
        memcpy(*out, mine, len + 1);
        return 0;
    }
    uint64_t mylen = len, *lens = NULL, total = 0;
    char *all = NULL;
    int rc = 0;
    /* Rank 0's failures travel through root_says(), so every rank reaches
     * every collective and returns together. */
    if (my_rank == 0 && !(lens = malloc(sizeof *lens * (size_t)nranks)))
        rc = bw_error(BW_ENOMEM, "dist_gather_text: no memory for %d lengths", nranks);
    int go = rc == 0, e = root_says(&go);
    if (e < 0 || !go) {
        free(lens);
        return e < 0 ? e : rc < 0 ? rc : bw_error(BW_ENOMEM, "dist_gather_text: rank 0 has no memory");
    }
    MPI_Request req;
    LOCK();
    int err = MPI_Igather(&mylen, 1, MPI_UINT64_T, lens, 1, MPI_UINT64_T, 0, ctl, &req);
    UNLOCK();
    if ((rc = finish(err, &req, "MPI_Igather")) < 0) {
        free(lens);
        return rc;
    }
    if (my_rank == 0) {
        for (int r = 0; r < nranks && rc == 0; r++) {
            if (lens[r] >= SIZE_MAX - total)
                rc = bw_error(BW_ERANGE, "dist_gather_text: the texts exceed %zu bytes",
                              (size_t)SIZE_MAX);
            total += lens[r];
        }
        if (rc == 0 && !(all = malloc((size_t)total + 1)))
            rc = bw_error(BW_ENOMEM, "dist_gather_text: no memory for %llu bytes",
                          (unsigned long long)total);
    }
    go = rc == 0;
    if ((e = root_says(&go)) < 0 || !go) {
        free(lens);
        free(all);
        return e < 0 ? e : rc < 0 ? rc
                     : bw_error(BW_ENOMEM, "dist_gather_text: rank 0 cannot hold the texts");
    }
    if (my_rank != 0)
        return send_chunks(mine, len, 0, TAG_GATHER, ctl);
    memcpy(all, mine, len);
    size_t off = len;
    for (int r = 1; r < nranks && rc == 0; r++) {
        rc = recv_chunks(all + off, (size_t)lens[r], r, TAG_GATHER, ctl);
        off += (size_t)lens[r];
    }
    free(lens);
    if (rc < 0) {
        free(all);
        return rc;
    }
    all[off] = '\0';
    *out = all;
    return 0;
}

/* ---- distributed brick memory ---- */

enum { SLOT_FREE, SLOT_BUSY, SLOT_LOST };

struct dist_mem {
    struct store *s;
    int rank, size, nshards;
    MPI_Win *win;
    MPI_Request req[MAX_INFLIGHT];
    unsigned char slot[MAX_INFLIGHT];   /* SLOT_*; under mpi_lock */
    int progress;                       /* holds a reference on the thread */
};

/* Collective: ends the epochs and frees the windows of m (those this rank
 * could create).  The first failure is recorded as the message. */
static int free_windows(struct dist_mem *m)
{
    int rc = 0;
    for (int k = 0; k < m->nshards; k++) {
        if (m->win[k] == MPI_WIN_NULL)
            continue;
        LOCK();
        int e1 = MPI_Win_unlock_all(m->win[k]);
        int e2 = MPI_Win_free(&m->win[k]);
        UNLOCK();
        if (rc == 0 && e1 != MPI_SUCCESS)
            rc = mpi_fail(e1, "MPI_Win_unlock_all");
        if (rc == 0 && e2 != MPI_SUCCESS)
            rc = mpi_fail(e2, "MPI_Win_free");
    }
    return rc;
}

struct dist_mem *dist_mem_create(struct store *s)
{
    int nshards = store_meta(s)->nshards;
    struct dist_mem *m = calloc(1, sizeof *m);
    MPI_Win *win = calloc((size_t)nshards, sizeof *win);
    int ok = m && win;
    if (!ok)
        bw_error(BW_ENOMEM, "dist_mem_create: no memory for %d windows", nshards);
    const void **base = ok ? calloc((size_t)nshards, sizeof *base) : NULL;
    size_t *len = ok ? calloc((size_t)nshards, sizeof *len) : NULL;
    if (ok && (!base || !len)) {
        ok = 0;
        bw_error(BW_ENOMEM, "dist_mem_create: no memory for %d windows", nshards);
    }
    for (int k = 0; ok && k < nshards; k++)
        if (dist_shard_owner(k, nranks) == my_rank && store_map_shard(s, k, &base[k], &len[k]) < 0)
            ok = 0;
    /* Every rank knows whether all can go on before the first collective
     * window call, so a local failure makes all return NULL together. */
    if (!dist_all_ok(ok)) {
        if (ok)
            bw_error(BW_EMPI, "another rank could not expose its shards");
        free(base);
        free(len);
        free(win);
        free(m);
        return NULL;
    }
    m->s = s;
    m->rank = my_rank;
    m->size = nranks;
    m->nshards = nshards;
    m->win = win;
    for (int k = 0; k < nshards; k++) {
        /* MPI_Win_create is collective: every rank takes part even after a
         * failure, which is then reported collectively. */
        LOCK();
        int err = MPI_Win_create((void *)base[k], (MPI_Aint)len[k], 1, MPI_INFO_NULL,
                                 MPI_COMM_WORLD, &win[k]);
        if (err != MPI_SUCCESS) {
            if (ok)
                mpi_fail(err, "MPI_Win_create");
            ok = 0;
            win[k] = MPI_WIN_NULL;
        } else {
            if ((err = MPI_Win_set_errhandler(win[k], MPI_ERRORS_RETURN)) != MPI_SUCCESS && ok) {
                mpi_fail(err, "MPI_Win_set_errhandler");
                ok = 0;
            }
            if ((err = MPI_Win_lock_all(MPI_MODE_NOCHECK, win[k])) != MPI_SUCCESS && ok) {
                mpi_fail(err, "MPI_Win_lock_all");
                ok = 0;
            }
        }
        UNLOCK();
    }
    free(base);
    free(len);
    if (!dist_all_ok(ok)) {
        if (ok)
            bw_error(BW_EMPI, "another rank could not expose its shards");
        free_windows(m);
        free(m->win);
        free(m);
        return NULL;
    }
    /* BRICKWALL_NO_PROGRESS_THREAD=1 turns the thread off: a diagnostic that
     * shows (tests/mpi.sh) what TCP-only runs suffer without it. */
    const char *nothread = getenv("BRICKWALL_NO_PROGRESS_THREAD");
    if (dist_serialized() && !(nothread && !strcmp(nothread, "1")))
        m->progress = progress_acquire();
    return m;
}

int dist_mem_progress_thread(const struct dist_mem *m) { return m && m->progress; }

/* One MPI_Test of a LOST slot; under the lock.  1 while it may still run. */
static int lost_still_running(struct dist_mem *m, int h)
{
    int done = 0;
    int err = MPI_Test(&m->req[h], &done, MPI_STATUS_IGNORE);
    if ((err == MPI_SUCCESS && done) || m->req[h] == MPI_REQUEST_NULL) {
        m->slot[h] = SLOT_FREE;
        return 0;
    }
    return 1;
}

void dist_mem_destroy(struct dist_mem *m)
{
    if (!m)
        return;
    int lost = 0;
    for (int h = 0; h < MAX_INFLIGHT; h++) {
        if (m->slot[h] == SLOT_BUSY) {
            int rc = wait_req(&m->req[h], "MPI_Test on MPI_Rget");
            LOCK();
            m->slot[h] = rc == 0 || m->req[h] == MPI_REQUEST_NULL ? SLOT_FREE : SLOT_LOST;
            UNLOCK();
        }
        if (m->slot[h] == SLOT_LOST) {
            LOCK();
            lost += lost_still_running(m, h);
            UNLOCK();
        }
    }
    /* Everyone must be done reading before the windows go away; a Get that
     * may still run anywhere keeps them all (the job should abort). */
    int any_lost = 1;
    if (dist_any(lost, &any_lost) == 0 && !any_lost && dist_barrier() == 0)
        free_windows(m);
    if (m->progress)
        progress_release();
    free(m->win);
    free(m);
}

static int owns_shard(void *ctx, int shard)
{
    struct dist_mem *m = ctx;
    return dist_shard_owner(shard, m->size) == m->rank;
}

static int start_get(void *ctx, int64_t id, void *buf, size_t n)
{
    struct dist_mem *m = ctx;
    const struct store_brick *b = store_brick(m->s, id);
    if (!b)
        return bw_error(BW_EARG, "dist: brick %lld does not exist", (long long)id);
    if (n > (size_t)INT32_MAX)
        return bw_error(BW_ERANGE, "brick %lld: %zu bytes is too large for one MPI_Get",
                        (long long)id, n);
    int perr = atomic_load(&progress_err);
    if (m->progress && perr != MPI_SUCCESS)
        return mpi_fail(perr, "the progress thread's MPI_Iprobe");
    int owner = dist_shard_owner(b->shard, m->size);
    LOCK();
    int h = -1, lost = 0;
    for (int i = 0; i < MAX_INFLIGHT; i++) {
        if (m->slot[i] == SLOT_LOST)
            lost++;
        if (h < 0 && m->slot[i] == SLOT_FREE)
            h = i;
    }
    int err = MPI_SUCCESS;
    if (h >= 0) {
        err = MPI_Rget(buf, (int)n, MPI_BYTE, owner, (MPI_Aint)b->offset, (int)n, MPI_BYTE,
                       m->win[b->shard], &m->req[h]);
        if (err == MPI_SUCCESS)
            m->slot[h] = SLOT_BUSY;
    }
    UNLOCK();
    if (h < 0)
        return bw_error(BW_EMPI, "more than %d Gets in flight (%d of them failed)",
                        MAX_INFLIGHT, lost);
    if (err != MPI_SUCCESS)
        return mpi_fail(err, "MPI_Rget");
    return h;
}

static int wait_get(void *ctx, int h)
{
    struct dist_mem *m = ctx;
    if (h < 0 || h >= MAX_INFLIGHT || m->slot[h] != SLOT_BUSY)
        return bw_error(BW_EARG, "dist: wait on Get handle %d, which is not in flight", h);
    int spins = 0;
    for (;;) {
        int done = 0;
        LOCK();
        int err = MPI_Test(&m->req[h], &done, MPI_STATUS_IGNORE);
        if (err != MPI_SUCCESS) {
            /* a request MPI freed is over; one it kept may still write */
            m->slot[h] = m->req[h] == MPI_REQUEST_NULL ? SLOT_FREE : SLOT_LOST;
            UNLOCK();
            return mpi_fail(err, "MPI_Test on MPI_Rget");
        }
        if (done)
            m->slot[h] = SLOT_FREE;
        UNLOCK();
        if (done)
            return 0;
        backoff(&spins);
    }
}

static int pending_get(void *ctx, int h)
{
    struct dist_mem *m = ctx;
    if (h < 0 || h >= MAX_INFLIGHT)
        return 0;
    LOCK();
    int r = m->slot[h] == SLOT_BUSY || (m->slot[h] == SLOT_LOST && lost_still_running(m, h));
    UNLOCK();
    return r;
}

static void poll_mpi(void *ctx)
{
    dist_mem_poll(ctx);
}

void dist_mem_remote(struct dist_mem *m, struct fetch_remote *r)
{
    memset(r, 0, sizeof *r);
    r->ctx = m;
    r->owns_shard = owns_shard;
    r->start = start_get;
    r->wait = wait_get;
    r->pending = pending_get;
    r->poll = m->progress ? NULL : poll_mpi;
}

void dist_mem_poll(struct dist_mem *m)
{
    (void)m;
    int flag;
    LOCK();
    /* an error here reappears in the next Get's MPI_Test */
    MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, MPI_STATUS_IGNORE);
    UNLOCK();
}
