/*
 * readahead.c - the owner's hint thread; see readahead.h.
 *
 * The plan is an array of (pos, id) sorted by pos, one entry per brick,
 * with cum[i] the bytes of entries [0, i).  `cursor` is the first entry not
 * hinted yet.  The window ends at the last entry whose cum lies within
 * `window` bytes of the first entry past this rank's position
 * (ticks / own); the thread wakes when the window reaches `batch`
 * bytes past the cursor (or the plan's end), copies those ids out, and
 * hints them with the lock dropped.  A new plan is built in `stage` and
 * swapped in under the lock, so the thread never waits for a sort.
 */
#define _POSIX_C_SOURCE 200809L
#include "readahead.h"
#include "bw.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>

struct ra_entry {
    float pos;
    int64_t id;
};

struct ra_plan {
    struct ra_entry *e;
    int64_t *cum;
    int64_t n, cap;
};

struct readahead {
    struct store *s;
    int64_t window, min_batch;
    pthread_t thread;
    pthread_mutex_t mu;
    pthread_cond_t wake, idle;
    struct ra_plan plan, stage;
    int64_t cursor, ticks, own;
    uint64_t bytes;
    int busy, quit;
    int64_t *batch, batch_cap;   /* the thread's copy of the ids it hints */
    uint8_t *mark;               /* per brick, while deduplicating */
};

/* The window's end (an entry index) at the current position; under mu. */
static int64_t window_end(const struct readahead *ra)
{
    const struct ra_plan *p = &ra->plan;
    double frac = ra->own > 0 ? (double)ra->ticks / (double)ra->own : 2.0;
    int64_t lo = 0, hi = p->n;
    while (lo < hi) {   /* first entry past the position */
        int64_t mid = lo + (hi - lo) / 2;
        if (p->e[mid].pos <= frac)
            lo = mid + 1;
        else
            hi = mid;
    }
    int64_t limit = p->cum[lo] + ra->window, end = lo;
    hi = p->n;
    while (end < hi) {  /* last entry with cum <= limit */
        int64_t mid = end + (hi - end + 1) / 2;
        if (p->cum[mid] <= limit)
            end = mid;
        else
            hi = mid - 1;
    }
    return end;
}

/* 1 when the window holds a batch to hint; under mu. */
static int has_work(const struct readahead *ra, int64_t *end)
{
    if (ra->cursor >= ra->plan.n)
        return 0;
    int64_t e = window_end(ra);
    if (e <= ra->cursor ||
        (e < ra->plan.n && ra->plan.cum[e] - ra->plan.cum[ra->cursor] < ra->min_batch))
        return 0;
    *end = e;
    return 1;
}

static void *hint_thread(void *arg)
{
    struct readahead *ra = arg;
    pthread_mutex_lock(&ra->mu);
    for (;;) {
        int64_t end = 0;
        while (!ra->quit && !has_work(ra, &end))
            pthread_cond_wait(&ra->wake, &ra->mu);
        if (ra->quit)
            break;
        int64_t k = end - ra->cursor;
        if (k > ra->batch_cap) {
            int64_t *b = realloc(ra->batch, sizeof *b * (size_t)k);
            if (!b) {          /* no memory: these are skipped, hints are hints */
                ra->cursor = end;
                continue;
            }
            ra->batch = b;
            ra->batch_cap = k;
        }
        for (int64_t i = 0; i < k; i++)
            ra->batch[i] = ra->plan.e[ra->cursor + i].id;
        ra->cursor = end;
        ra->busy = 1;
        pthread_mutex_unlock(&ra->mu);
        int64_t got = store_advise(ra->s, ra->batch, k);
        pthread_mutex_lock(&ra->mu);
        ra->bytes += (uint64_t)got;
        ra->busy = 0;
        pthread_cond_broadcast(&ra->idle);
    }
    pthread_mutex_unlock(&ra->mu);
    return NULL;
}

static void plan_free(struct ra_plan *p)
{
    free(p->e);
    free(p->cum);
}

/* Frees ra, its thread joined or never started. */
static void release(struct readahead *ra)
{
    pthread_mutex_destroy(&ra->mu);
    pthread_cond_destroy(&ra->wake);
    pthread_cond_destroy(&ra->idle);
    plan_free(&ra->plan);
    plan_free(&ra->stage);
    free(ra->batch);
    free(ra->mark);
    free(ra);
}

struct readahead *readahead_create(struct store *s, int64_t window, int64_t batch)
{
    struct readahead *ra = calloc(1, sizeof *ra);
    if (!ra || !(ra->mark = calloc((size_t)store_layout(s)->nbricks, 1))) {
        free(ra);
        bw_error(BW_ENOMEM, "readahead: no memory");
        return NULL;
    }
    ra->s = s;
    ra->window = window;
    ra->min_batch = batch;
    pthread_mutex_init(&ra->mu, NULL);
    pthread_cond_init(&ra->wake, NULL);
    pthread_cond_init(&ra->idle, NULL);
    if (pthread_create(&ra->thread, NULL, hint_thread, ra) != 0) {
        release(ra);
        bw_error(BW_ENOMEM, "readahead: cannot start the hint thread");
        return NULL;
    }
    return ra;
}

void readahead_destroy(struct readahead *ra)
{
    if (!ra)
        return;
    pthread_mutex_lock(&ra->mu);
    ra->quit = 1;
    pthread_cond_signal(&ra->wake);
    pthread_mutex_unlock(&ra->mu);
    pthread_join(ra->thread, NULL);
    release(ra);
}

static int entry_cmp(const void *a, const void *b)
{
    const struct ra_entry *x = a, *y = b;
    if (x->pos != y->pos)
        return x->pos < y->pos ? -1 : 1;
    return x->id < y->id ? -1 : x->id > y->id;
}

/* Builds the sorted, deduplicated plan in ra->stage (the caller's thread
 * only: the hint thread never touches stage or mark).  0 or -BW_ENOMEM. */
static int stage_plan(struct readahead *ra, const int64_t *ids, const float *pos, int64_t n)
{
    struct ra_plan *p = &ra->stage;
    if (n > p->cap) {
        struct ra_entry *e = realloc(p->e, sizeof *e * (size_t)n);
        if (e)
            p->e = e;
        int64_t *c = e ? realloc(p->cum, sizeof *c * (size_t)(n + 1)) : NULL;
        if (!c)
            return bw_error(BW_ENOMEM, "readahead: no memory to plan %lld bricks", (long long)n);
        p->cum = c;
        p->cap = n;
    }
    for (int64_t i = 0; i < n; i++)
        p->e[i] = (struct ra_entry){pos[i], ids[i]};
    if (n > 0)
        qsort(p->e, (size_t)n, sizeof *p->e, entry_cmp);
    int64_t m = 0;   /* one entry per brick: its earliest position, sorted first */
    for (int64_t i = 0; i < n; i++)
        if (!ra->mark[p->e[i].id]) {
            ra->mark[p->e[i].id] = 1;
            p->e[m++] = p->e[i];
        }
    for (int64_t i = 0; i < m; i++)
        ra->mark[p->e[i].id] = 0;
    if (p->cum)
        p->cum[0] = 0;
    for (int64_t i = 0; i < m; i++) {
        const struct store_brick *b = store_brick(ra->s, p->e[i].id);
        p->cum[i + 1] = p->cum[i] + (b ? (int64_t)b->size : 0);
    }
    p->n = m;
    return 0;
}

int readahead_plan(struct readahead *ra, const int64_t *ids, const float *pos, int64_t n,
                   int64_t own)
{
    int rc = stage_plan(ra, ids, pos, n);
    pthread_mutex_lock(&ra->mu);
    if (rc == 0) {
        struct ra_plan t = ra->plan;
        ra->plan = ra->stage;
        ra->stage = t;
    } else {
        ra->plan.n = 0;
    }
    ra->cursor = ra->ticks = 0;
    ra->own = own;
    int64_t end;
    if (has_work(ra, &end))
        pthread_cond_signal(&ra->wake);
    pthread_mutex_unlock(&ra->mu);
    return rc;
}

void readahead_tick(struct readahead *ra)
{
    pthread_mutex_lock(&ra->mu);
    ra->ticks++;
    int64_t end;
    if (!ra->busy && has_work(ra, &end))
        pthread_cond_signal(&ra->wake);
    pthread_mutex_unlock(&ra->mu);
}

void readahead_sync(struct readahead *ra)
{
    pthread_mutex_lock(&ra->mu);
    int64_t end;
    while (ra->busy || has_work(ra, &end)) {
        pthread_cond_signal(&ra->wake);
        pthread_cond_wait(&ra->idle, &ra->mu);
    }
    pthread_mutex_unlock(&ra->mu);
}

uint64_t readahead_bytes(struct readahead *ra)
{
    pthread_mutex_lock(&ra->mu);
    uint64_t b = ra->bytes;
    pthread_mutex_unlock(&ra->mu);
    return b;
}
