/*
 * reader.c - brick reads on a few threads; see reader.h.
 *
 * A slot is a read: FREE -> QUEUED (reader_start, with the next sequence
 * number) -> BUSY (a thread took the queued slot with the lowest number)
 * -> DONE (its result and message kept) -> FREE (reader_wait).  One mutex
 * guards the slots; `work` wakes the threads, `done` the waiters.  A
 * thread's message lives in its own thread-local buffer (bw_error), so it
 * is copied into the slot and recorded again by reader_wait.
 */
#define _POSIX_C_SOURCE 200809L
#include "reader.h"
#include "bw.h"

#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>

enum { FREE, QUEUED, BUSY, DONE };

struct slot {
    int state;
    uint64_t seq;
    int64_t id;
    void *buf;
    size_t size;
    int direct;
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

/* The queued slot to start next (lowest sequence number), or -1; under mu. */
static int next_queued(const struct reader *r)
{
    int best = -1;
    for (int i = 0; i < r->nslots; i++)
        if (r->slot[i].state == QUEUED && (best < 0 || r->slot[i].seq < r->slot[best].seq))
            best = i;
    return best;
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
        struct slot *sl = &r->slot[i];
        sl->state = BUSY;
        pthread_mutex_unlock(&r->mu);
        int rc = sl->direct ? store_read_brick_direct(r->s, sl->id, sl->buf, sl->size, bounce,
                                                      r->bounce_size)
                            : store_read_brick(r->s, sl->id, sl->buf, sl->size);
        if (rc < 0)
            snprintf(sl->msg, sizeof sl->msg, "%s", bw_errmsg());
        pthread_mutex_lock(&r->mu);
        sl->rc = rc;
        sl->state = DONE;
        pthread_cond_broadcast(&r->done);
    }
    pthread_mutex_unlock(&r->mu);
    return NULL;
}

struct reader *reader_create(struct store *s, int nthreads, int slots)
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
    r->bounce_size = store_direct_bounce_size(s);
    for (; r->nthreads < nthreads; r->nthreads++) {
        struct worker *w = &r->w[r->nthreads];
        w->r = r;
        if (!(w->bounce = aligned_alloc(STORE_DIRECT_ALIGN, r->bounce_size)) ||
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

int reader_start(struct reader *r, int64_t id, void *buf, size_t bufsize, int direct)
{
    pthread_mutex_lock(&r->mu);
    int h = -1;
    for (int i = 0; i < r->nslots && h < 0; i++)
        if (r->slot[i].state == FREE)
            h = i;
    if (h >= 0) {
        r->slot[h] = (struct slot){.state = QUEUED, .seq = r->next_seq++, .id = id, .buf = buf,
                                   .size = bufsize, .direct = direct};
        pthread_cond_signal(&r->work);
    }
    pthread_mutex_unlock(&r->mu);
    if (h < 0)
        return bw_error(BW_ERANGE, "reader: all %d reads in flight", r->nslots);
    return h;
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
