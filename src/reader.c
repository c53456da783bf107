/*
 * reader.c - brick reads on a few threads; see reader.h.
 *
 * A slot is a brick's read: FREE -> QUEUED (reader_start_run, with the next
 * sequence number) -> BUSY (a thread took the queued slot with the lowest
 * number) -> DONE (its result and message kept) -> FREE (reader_wait).  A
 * run's first slot is QUEUED, the others MEMBER, linked by `next`: the
 * thread that takes the first reads them all in one request.  One mutex
 * guards the slots; `work` wakes the threads, `done` the waiters.  A
 * thread's message lives in its own thread-local buffer (bw_error), so it
 * is copied into the slot and recorded again by reader_wait.
 */
#include "reader.h"
#include "bw.h"

#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>

enum { FREE, QUEUED, MEMBER, BUSY, DONE };

struct slot {
    int state;
    uint64_t seq;
    int64_t id;
    void *buf;
    size_t size;
    int direct;
    int next;                           /* the run's next slot, or -1 */
    int rc;
    char msg[512];
};

struct reader {
    struct store *s;
    pthread_mutex_t mu;
    pthread_cond_t work, done;
    struct slot slot[READER_MAX_SLOTS];
    int nslots, nthreads, quit;
    uint64_t next_seq;
    pthread_t thread[READER_MAX_THREADS];
    struct worker { struct reader *r; void *bounce; } w[READER_MAX_THREADS];
    size_t bounce_size;                 /* each worker's, for direct reads */
};

/* A bounce buffer of size bytes (rounded up to BOUNCE_ALIGN), on huge pages where
 * the kernel gives them (MADV_HUGEPAGE; transparent huge pages are
 * "madvise" on this VM).  Why: the disk takes at most max_segments (254
 * on this VM's virtio disk) pieces of contiguous memory a request, so on
 * 4 KiB pages a direct read goes out in requests of about 1 MiB, and a
 * run of 4 MiB as four. */
#define BOUNCE_ALIGN ((size_t)2 << 20)   /* a huge page */
static void *bounce_alloc(size_t size)
{
    size = (size + BOUNCE_ALIGN - 1) / BOUNCE_ALIGN * BOUNCE_ALIGN;
    void *p = aligned_alloc(BOUNCE_ALIGN, size);
    if (p)
        (void)madvise(p, size, MADV_HUGEPAGE);   /* refused: small pages */
    return p;
}

/* The queued slot to start next (lowest sequence number), or -1; under mu. */
static int next_queued(const struct reader *r)
{
    int best = -1;
    for (int i = 0; i < r->nslots; i++)
        if (r->slot[i].state == QUEUED && (best < 0 || r->slot[i].seq < r->slot[best].seq))
            best = i;
    return best;
}

/* store_read_run_direct's report of one brick: into its slot (BUSY, so
 * this thread's alone until DONE). */
struct run { struct reader *r; int slot[READER_MAX_RUN]; };

static void brick_done(void *ctx, int i, int rc)
{
    struct run *run = ctx;
    struct slot *sl = &run->r->slot[run->slot[i]];
    sl->rc = rc;
    if (rc < 0)
        snprintf(sl->msg, sizeof sl->msg, "%s", bw_errmsg());
}

static void *read_thread(void *arg)
{
    struct reader *r = ((struct worker *)arg)->r;
    void *bounce = ((struct worker *)arg)->bounce;
    pthread_mutex_lock(&r->mu);
    for (;;) {
        int i = -1;
        while (!r->quit && (i = next_queued(r)) < 0)
            pthread_cond_wait(&r->work, &r->mu);
        if (r->quit)
            break;
        struct run run = {r, {0}};
        int64_t ids[READER_MAX_RUN];
        void *bufs[READER_MAX_RUN];
        int n = 0;
        for (int k = i; k >= 0; k = r->slot[k].next) {
            r->slot[k].state = BUSY;
            run.slot[n] = k;
            ids[n] = r->slot[k].id;
            bufs[n++] = r->slot[k].buf;
        }
        int direct = r->slot[i].direct;
        pthread_mutex_unlock(&r->mu);
        if (direct)
            store_read_run_direct(r->s, ids, n, bufs, bounce, r->bounce_size, brick_done, &run);
        else
            for (int k = 0; k < n; k++)
                brick_done(&run, k,
                           store_read_brick(r->s, ids[k], bufs[k], r->slot[run.slot[k]].size));
        pthread_mutex_lock(&r->mu);
        for (int k = 0; k < n; k++)
            r->slot[run.slot[k]].state = DONE;
        pthread_cond_broadcast(&r->done);
    }
    pthread_mutex_unlock(&r->mu);
    return NULL;
}

struct reader *reader_create(struct store *s, int nthreads, int slots, size_t run_bytes)
{
    if (nthreads < 1 || nthreads > READER_MAX_THREADS || slots < 1 || slots > READER_MAX_SLOTS) {
        bw_error(BW_EARG, "reader: %d threads, %d slots (1-%d, 1-%d)", nthreads, slots,
                 READER_MAX_THREADS, READER_MAX_SLOTS);
        return NULL;
    }
    struct reader *r = calloc(1, sizeof *r);
    if (!r) {
        bw_error(BW_ENOMEM, "reader: no memory");
        return NULL;
    }
    r->s = s;
    r->nslots = slots;
    pthread_mutex_init(&r->mu, NULL);
    pthread_cond_init(&r->work, NULL);
    pthread_cond_init(&r->done, NULL);
    r->bounce_size = store_direct_run_bounce_size(s, run_bytes);
    for (; r->nthreads < nthreads; r->nthreads++) {
        struct worker *w = &r->w[r->nthreads];
        w->r = r;
        if (!(w->bounce = bounce_alloc(r->bounce_size)) ||
            pthread_create(&r->thread[r->nthreads], NULL, read_thread, w) != 0)
            break;
    }
    if (r->nthreads == 0) {
        reader_destroy(r);
        bw_error(BW_ENOMEM, "reader: cannot start a thread");
        return NULL;
    }
    return r;
}

void reader_destroy(struct reader *r)
{
    if (!r)
        return;
    pthread_mutex_lock(&r->mu);
    r->quit = 1;
    pthread_cond_broadcast(&r->work);
    pthread_mutex_unlock(&r->mu);
    for (int i = 0; i < r->nthreads; i++)   /* a thread ends its read first */
        pthread_join(r->thread[i], NULL);
    for (int i = 0; i < READER_MAX_THREADS; i++)
        free(r->w[i].bounce);
    pthread_mutex_destroy(&r->mu);
    pthread_cond_destroy(&r->work);
    pthread_cond_destroy(&r->done);
    free(r);
}

int reader_start_run(struct reader *r, const int64_t *ids, void *const *bufs,
                     const size_t *sizes, int n, int direct, int *handles)
{
    if (n < 1 || n > READER_MAX_RUN)
        return bw_error(BW_EARG, "reader: a run of %d bricks (1-%d)", n, READER_MAX_RUN);
    pthread_mutex_lock(&r->mu);
    int got = 0;
    for (int i = 0; i < r->nslots && got < n; i++)
        if (r->slot[i].state == FREE)
            handles[got++] = i;
    if (got == n) {
        for (int k = n - 1; k >= 0; k--)
            r->slot[handles[k]] = (struct slot){.state = k ? MEMBER : QUEUED, .seq = r->next_seq,
                                                .id = ids[k], .buf = bufs[k], .size = sizes[k],
                                                .direct = direct,
                                                .next = k + 1 < n ? handles[k + 1] : -1};
        r->next_seq++;
        pthread_cond_signal(&r->work);
    }
    pthread_mutex_unlock(&r->mu);
    if (got < n)
        return bw_error(BW_ERANGE, "reader: %d reads in flight of %d, no room for %d more",
                        r->nslots - got, r->nslots, n);
    return 0;
}

int reader_start(struct reader *r, int64_t id, void *buf, size_t bufsize, int direct)
{
    int h = -1;
    int rc = reader_start_run(r, &id, &buf, &bufsize, 1, direct, &h);
    return rc < 0 ? rc : h;
}

int reader_wait(struct reader *r, int h)
{
    if (h < 0 || h >= r->nslots)
        return bw_error(BW_EARG, "reader: wait on handle %d (of %d)", h, r->nslots);
    pthread_mutex_lock(&r->mu);
    struct slot *sl = &r->slot[h];
    if (sl->state == FREE) {
        pthread_mutex_unlock(&r->mu);
        return bw_error(BW_EARG, "reader: wait on handle %d, which is not in flight", h);
    }
    while (sl->state != DONE)
        pthread_cond_wait(&r->done, &r->mu);
    int rc = sl->rc;
    char msg[sizeof sl->msg];
    snprintf(msg, sizeof msg, "%s", sl->msg);
    sl->state = FREE;
    pthread_mutex_unlock(&r->mu);
    return rc < 0 ? bw_error(-rc, "%s", msg) : 0;
}
