/*
 * fetch.c - RAM cache -> local store -> remote owner; see fetch.h.
 *
 * Pipelining: prefetch() hands over the bricks the tile is about to draw.
 * Up to FETCH_AHEAD requests for them are kept in flight: each brick has a
 * pinned, not-yet-filled RAM cache entry and, in `ahead`, a Get handle or
 * (with direct reads on, fetcher_set_direct) a handle of a read on the
 * reader's threads.  A direct read takes with it, in one request, a run of
 * the bricks beside it in its shard's file that the list draws soon
 * (gather_run): they wait in `ahead` until drawn.  acquire() of such a
 * brick waits for it (usually long done) and tops the pipeline up again,
 * so the network and the disk work while the kernel draws.  A read always
 * ends in its wait; only Gets are parked.
 *
 * Damaged bricks (fetch.h): `stand`, allocated at the first one, holds per
 * brick NOT_DAMAGED or the brick drawn instead (an ancestor id, or -1).
 * Finding the ancestor acquires it, which may find it damaged too: the
 * recursion climbs at most one level a call, and the ancestor's line comes
 * first.
 */
#include "fetch.h"
#include "crc32c.h"
#include "ramcache.h"
#include "pagekeep.h"
#include "readahead.h"
#include "reader.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NOT_DAMAGED (-2)

#define FETCH_AHEAD 8
/* Runs: at most FETCH_RUN_BYTES a request (direct reads of 4 MiB got twice
 * the rate of 512 KiB ones here: perf/RESULTS.md, out of core: runs of
 * bricks), of bricks the list draws within FETCH_RUN_HORIZON places of the
 * one that starts it, with at most FETCH_AHEAD_BRICKS bricks, and a
 * sixteenth of the RAM budget, in `ahead` at once.  With prep's layout a
 * shard's next brick is two along x (bricks are dealt round robin in
 * Morton order), which the front-to-back order (cull.c) draws about 16
 * places later. */
#define FETCH_RUN_BYTES ((size_t)4 << 20)
#define FETCH_RUN_HORIZON 256
#define FETCH_AHEAD_BRICKS READER_MAX_SLOTS
/* Gets whose wait failed but which may still write their buffer (remote
 * pending()) are parked in `lost`, their entries pinned in the cache, never
 * dropped, never served, until pending() says they are over.  Every Get in
 * flight must have room there should it fail: nlost + the Gets in `ahead`
 * (+ 1 during a synchronous Get) <= FETCH_LOST. */
#define FETCH_LOST (2 * FETCH_AHEAD)

/* local: a read on the reader (direct: past the page cache); else a Get.
 * lead: the brick whose request this is (a run's others are not). */
struct inflight { int64_t id; int handle; void *buf; int local, direct, lead; };

struct fetcher {
    struct store *s;
    struct ramcache *rc;
    struct fetch_remote remote;
    int has_remote;
    uint8_t *node_read;                  /* per shard: 1 = read from its file here */
    struct fetch_stats st;
    int64_t *list, nlist, cap, cursor;   /* the prefetch list */
    struct inflight ahead[FETCH_AHEAD_BRICKS];
    int nahead;
    size_t ahead_bytes, ahead_cap;       /* bricks' bytes in `ahead`; the cap */
    struct inflight lost[FETCH_LOST];
    int nlost;
    int64_t *stand;                      /* see the file comment; NULL: none yet */
    /* prefetch by coherence (fetch.h): the prediction and how far it got */
    int64_t *next, nnext, next_cap, next_cursor;
    uint8_t *ahead_of_need;              /* per brick: 1 = prefetched, not yet used */
    int per_poll;
    /* the RAM cache evicted for a demand read in this frame, or in the one
     * before: its bricks exceed --ram-mem, and what prefetch would put in
     * the spare room is evicted again before use (fetch.h) */
    int evicted_now, evicted_before;
    void (*pf_hook)(void *ctx, int64_t id);
    void *pf_ctx;
    /* owner readahead (fetch.h): NULL until the first plan with it on */
    struct readahead *ra;
    int ra_on;
    int fail_rc;                         /* last acquire failure not a damage */
    struct pagekeep *pk;                 /* --page-mem's ledger; NULL: off */
    /* direct reads (fetcher_set_direct): the reader, and this thread's
     * bounce buffer for the reads it makes itself */
    struct reader *rd;
    void *bounce;
    size_t bounce_size;
    /* runs (gather_run): per brick, its neighbours in its shard's file
     * (the brick ending where it starts, the one starting where it ends;
     * -1: none) and its place in the list (-1: not in it) */
    int64_t *file_prev, *file_next, *lpos;
};

static const void *acquire(void *ctx, int64_t id);
static void release(void *ctx, int64_t id);

static int is_damaged(const struct fetcher *f, int64_t id)
{
    return f->stand && f->stand[id] != NOT_DAMAGED;
}

struct fetcher *fetcher_create(struct store *s, size_t ram_budget,
                               const struct fetch_remote *remote)
{
    struct fetcher *f = calloc(1, sizeof *f);
    if (!f || !(f->rc = ramcache_create(ram_budget))) {
        free(f);
        bw_error(BW_ENOMEM, "fetch: no memory for a RAM cache");
        return NULL;
    }
    f->s = s;
    f->ahead_cap = ram_budget / 16;
    /* one block size for every brick, so that blocks are reused for any */
    size_t largest = 0;
    for (int64_t i = 0; i < store_layout(s)->nbricks; i++) {
        const struct store_brick *b = store_brick(s, i);
        if (b && b->size > largest)
            largest = (size_t)b->size;
    }
    ramcache_set_block(f->rc, largest);
    if (remote) {
        f->remote = *remote;
        f->has_remote = 1;
    }
    return f;
}

/* After a failed wait: 1 when in's Get may still write in.buf, which is then
 * parked (its entry stays pinned); 0 when the Get is over (the caller drops
 * the entry). */
static int park(struct fetcher *f, struct inflight in)
{
    if (in.local || !f->remote.pending || !f->remote.pending(f->remote.ctx, in.handle))
        return 0;
    f->lost[f->nlost++] = in;   /* room: FETCH_LOST */
    return 1;
}

/* Drops the parked entries whose Gets are over. */
static void reap_lost(struct fetcher *f)
{
    for (int i = 0; i < f->nlost;) {
        if (f->remote.pending(f->remote.ctx, f->lost[i].handle)) {
            i++;
            continue;
        }
        ramcache_drop(f->rc, f->lost[i].id);
        f->lost[i] = f->lost[--f->nlost];
    }
}

static int is_lost(struct fetcher *f, int64_t id)
{
    reap_lost(f);
    for (int i = 0; i < f->nlost; i++)
        if (f->lost[i].id == id)
            return 1;
    return 0;
}

/* The ledger's account of a shard read that ended well (pagekeep.h):
 * through the page cache, pagekeep_read (a hit counted); past it, a skip. */
static void ledger_note(struct fetcher *f, int64_t id, const struct store_brick *b, int direct)
{
    if (!f->pk || b->shard == STORE_REPLICATED)
        return;
    if (direct)
        pagekeep_skip(f->pk, (size_t)b->size);
    else if (pagekeep_read(f->pk, id, (size_t)b->size))
        f->st.page_hit_bytes += b->size;
}

/* Waits for in-flight brick in: 0 when its bytes are in in->buf (a read's
 * CRC checked, its ledger told). */
static int wait_inflight(struct fetcher *f, const struct inflight *in)
{
    if (!in->local)
        return f->remote.wait(f->remote.ctx, in->handle);
    int rc = reader_wait(f->rd, in->handle);
    if (rc == 0)
        ledger_note(f, in->id, store_brick(f->s, in->id), in->direct);
    return rc;
}

static void drain(struct fetcher *f)
{
    for (int i = 0; i < f->nahead; i++)
        if (wait_inflight(f, &f->ahead[i]) == 0 || !park(f, f->ahead[i]))
            ramcache_drop(f->rc, f->ahead[i].id);
    f->nahead = 0;
    f->ahead_bytes = 0;
    if (f->nlost > 0)
        reap_lost(f);
}

void fetcher_destroy(struct fetcher *f)
{
    if (!f)
        return;
    drain(f);
    reader_destroy(f->rd);
    free(f->bounce);
    /* with Gets that may still write into it the cache is leaked on purpose
     * (the job is failing anyway) */
    if (f->nlost == 0)
        ramcache_destroy(f->rc);
    free(f->list);
    free(f->next);
    readahead_destroy(f->ra);
    pagekeep_destroy(f->pk);
    free(f->node_read);
    free(f->ahead_of_need);
    free(f->stand);
    free(f->file_prev);
    free(f->file_next);
    free(f->lpos);
    free(f);
}

static int is_local(const struct fetcher *f, const struct store_brick *b)
{
    return b->shard == STORE_REPLICATED || !f->has_remote ||
           (f->node_read && f->node_read[b->shard]) ||
           f->remote.owns_shard(f->remote.ctx, b->shard);
}

int fetcher_read_shard(struct fetcher *f, int shard)
{
    int n = store_meta(f->s)->nshards;
    if (shard < 0 || shard >= n)
        return bw_error(BW_EARG, "fetch: shard %d does not exist (store has %d)", shard, n);
    if (!f->node_read && !(f->node_read = calloc((size_t)n, 1)))
        return bw_error(BW_ENOMEM, "fetch: no memory for %d shard marks", n);
    f->node_read[shard] = 1;
    return 0;
}

/* A pinned entry for brick id (ramcache_alloc), noting whether it evicted
 * a brick: a frame whose bricks exceed --ram-mem leaves no room for
 * prefetch (fetcher_prefetch). */
static void *alloc_entry(struct fetcher *f, int64_t id, size_t size)
{
    struct ramcache_stats e0, e1;
    ramcache_get_stats(f->rc, &e0);
    void *p = ramcache_alloc(f->rc, id, size);
    ramcache_get_stats(f->rc, &e1);
    f->evicted_now |= e1.evictions != e0.evictions;
    return p;
}

/* Counts a read of local brick b (direct: past the page cache). */
static void count_read(struct fetcher *f, const struct store_brick *b, int direct)
{
    f->st.local_reads++;
    f->st.local_bytes += b->size;
    f->st.direct_bytes += direct ? b->size : 0;
}

/* Gets and requests in `ahead` (a run is one request: its lead's). */
static int gets_ahead(const struct fetcher *f)
{
    int n = 0;
    for (int i = 0; i < f->nahead; i++)
        n += !f->ahead[i].local;
    return n;
}

static int requests_ahead(const struct fetcher *f)
{
    int n = 0;
    for (int i = 0; i < f->nahead; i++)
        n += f->ahead[i].lead;
    return n;
}

/* 1 when sharded brick id is to be read past the page cache: direct reads
 * are on and the ledger (if any) would not keep it (pagekeep_admits). */
static int wants_direct(const struct fetcher *f, int64_t id, const struct store_brick *b)
{
    return f->rd && b->shard != STORE_REPLICATED &&
           !(f->pk && pagekeep_admits(f->pk, id, (size_t)b->size));
}

/* 1 when brick c may join a run started at the list's cursor (gather_run),
 * its bytes then added to *bytes: the list draws it within
 * FETCH_RUN_HORIZON places, it is neither cached nor in flight nor
 * damaged, it is to be read past the page cache too, and the run and
 * `ahead` keep their caps. */
static int run_member(const struct fetcher *f, int64_t c, size_t *bytes)
{
    const struct store_brick *b = store_brick(f->s, c);
    int64_t p = f->lpos[c];
    if (p <= f->cursor || p >= f->cursor + FETCH_RUN_HORIZON ||
        *bytes + b->size > FETCH_RUN_BYTES || f->ahead_bytes + *bytes + b->size > f->ahead_cap ||
        ramcache_contains(f->rc, c) || is_damaged(f, c) || !wants_direct(f, c, b))
        return 0;
    *bytes += b->size;
    return 1;
}

/* The run of brick id (the list's cursor, to be read past the page cache)
 * in run[], in file order: id and its file neighbours on either side that
 * run_member() takes.  Returns its length (1: id alone). */
static int gather_run(const struct fetcher *f, int64_t id, int64_t run[READER_MAX_RUN])
{
    if (!f->file_next)
        return run[0] = id, 1;
    int room = FETCH_AHEAD_BRICKS - f->nahead;
    room = room < READER_MAX_RUN ? room : READER_MAX_RUN;
    size_t bytes = store_brick(f->s, id)->size;
    int64_t back[READER_MAX_RUN];
    int nb = 0, n = 0;
    for (int64_t c = f->file_prev[id]; c >= 0 && 1 + nb < room && run_member(f, c, &bytes);
         c = f->file_prev[c])
        back[nb++] = c;
    while (nb > 0)
        run[n++] = back[--nb];
    run[n++] = id;
    for (int64_t c = f->file_next[id]; c >= 0 && n < room && run_member(f, c, &bytes);
         c = f->file_next[c])
        run[n++] = c;
    return n;
}

/* Starts the direct read of brick id (its entry buf) with its run: 0, or
 * negative when nothing was started (the entries given back). */
static int start_run(struct fetcher *f, int64_t id, void *buf)
{
    int64_t run[READER_MAX_RUN];
    void *bufs[READER_MAX_RUN];
    size_t sizes[READER_MAX_RUN];
    int handles[READER_MAX_RUN];
    int n = gather_run(f, id, run);
    for (int k = 0; k < n; k++) {
        sizes[k] = (size_t)store_brick(f->s, run[k])->size;
        bufs[k] = run[k] == id ? buf : alloc_entry(f, run[k], sizes[k]);
        if (!bufs[k]) {      /* no room for the run: the brick alone */
            for (int j = 0; j < k; j++)
                if (run[j] != id)
                    ramcache_drop(f->rc, run[j]);
            run[0] = id;
            bufs[0] = buf;
            sizes[0] = (size_t)store_brick(f->s, id)->size;
            n = 1;
            break;
        }
    }
    int rc = reader_start_run(f->rd, run, bufs, sizes, n, 1, handles);
    for (int k = 0; k < n; k++) {
        if (rc < 0) {
            ramcache_drop(f->rc, run[k]);
            continue;
        }
        f->ahead[f->nahead++] = (struct inflight){run[k], handles[k], bufs[k], 1, 1, run[k] == id};
        f->ahead_bytes += sizes[k];
        count_read(f, store_brick(f->s, run[k]), 1);
    }
    f->st.direct_reads += rc == 0;
    return rc;
}

/* Starts Gets, and with direct reads on reads, for the next bricks of the
 * list (not the replicated part's: those are in memory), up to
 * FETCH_AHEAD requests in flight, while the RAM budget allows. */
static void top_up(struct fetcher *f)
{
    while (requests_ahead(f) < FETCH_AHEAD && f->nahead < FETCH_AHEAD_BRICKS &&
           f->cursor < f->nlist) {
        int64_t id = f->list[f->cursor];
        const struct store_brick *b = store_brick(f->s, id);
        int local = b && is_local(f, b);
        if (!b || (local && (!f->rd || b->shard == STORE_REPLICATED)) ||
            ramcache_contains(f->rc, id) || is_damaged(f, id)) {
            f->cursor++;
            continue;
        }
        if (!local && f->nlost + gets_ahead(f) + 1 >= FETCH_LOST)
            return;
        /* the reader's threads never open a file: acquire() reports */
        if (local && store_open_shard(f->s, b->shard) < 0) {
            bw_errclear();
            f->cursor++;
            continue;
        }
        void *buf = alloc_entry(f, id, (size_t)b->size);
        if (!buf)
            return;          /* budget full of pinned bricks: later */
        int direct = local && wants_direct(f, id, b);
        if (direct) {
            if (start_run(f, id, buf) < 0) {
                bw_errclear();
                return;      /* acquire() will try again and report */
            }
            f->cursor++;
            continue;
        }
        int h = local ? reader_start(f->rd, id, buf, (size_t)b->size, 0)
                      : f->remote.start(f->remote.ctx, id, buf, (size_t)b->size);
        if (h < 0) {
            ramcache_drop(f->rc, id);
            bw_errclear();
            return;          /* acquire() will try again and report */
        }
        f->ahead[f->nahead++] = (struct inflight){id, h, buf, local, 0, 1};
        f->ahead_bytes += b->size;
        if (local) {
            count_read(f, b, 0);
        } else {
            f->st.remote_gets++;
            f->st.remote_bytes += b->size;
        }
        f->cursor++;
    }
}

static void prefetch(void *ctx, const int64_t *ids, int64_t n)
{
    struct fetcher *f = ctx;
    drain(f);
    if (f->lpos)
        for (int64_t i = 0; i < f->nlist; i++)
            f->lpos[f->list[i]] = -1;
    f->nlist = f->cursor = 0;
    if ((!f->has_remote && !f->rd) || n == 0)
        return;
    if (n > f->cap) {
        int64_t *p = realloc(f->list, sizeof *p * (size_t)n);
        if (!p)
            return;          /* no pipelining; acquire() still works */
        f->list = p;
        f->cap = n;
    }
    memcpy(f->list, ids, sizeof *ids * (size_t)n);
    f->nlist = n;
    if (f->lpos)
        for (int64_t i = 0; i < n; i++)
            f->lpos[ids[i]] = i;
    top_up(f);
}

/* Brick id's payload in buf (its pinned, filled cache entry) failed its CRC:
 * drops the entry, records the brick as damaged with its nearest intact
 * ancestor, counts and reports it (fetch.h).  0, or the failure that stopped
 * the search for the ancestor (message kept; the brick stays unrecorded). */
static int damaged(struct fetcher *f, int64_t id, const void *buf, int remote)
{
    const struct oct_layout *lay = store_layout(f->s);
    const struct store_brick *b = store_brick(f->s, id);
    uint32_t got = crc32c(0, buf, (size_t)b->size);
    ramcache_drop(f->rc, id);
    if (!f->stand) {
        if (!(f->stand = malloc(sizeof *f->stand * (size_t)lay->nbricks)))
            return bw_error(BW_ENOMEM, "fetch: no memory to record damaged bricks");
        for (int64_t i = 0; i < lay->nbricks; i++)
            f->stand[i] = NOT_DAMAGED;
    }
    int64_t anc = oct_parent(lay, id);
    if (anc >= 0) {
        if (acquire(f, anc))
            release(f, anc);
        else if (is_damaged(f, anc))
            anc = f->stand[anc];       /* its stand-in is ours */
        else
            return f->fail_rc;
    }
    f->stand[id] = anc;
    f->st.corrupt_bricks++;
    const char *file = store_brick_file(f->s, id);
    char what[96] = "no intact ancestor: drawn empty";
    if (anc >= 0) {
        int l;
        int64_t g[3];
        oct_brick_coords(lay, anc, &l, g);
        snprintf(what, sizeof what, "drawn from ancestor %lld level %d", (long long)anc, l);
    }
    /* one line, and it names the rank even on a single-rank run */
    bw_log("%scorrupt brick %lld level %d (%d,%d,%d): %s offset %llu: expected CRC 0x%08x, "
           "got 0x%08x (%s); %s", bw_log_rank() < 0 ? "[rank 0] " : "", (long long)id,
           b->level, b->g[0], b->g[1], b->g[2], file ? file : store_dir(f->s),
           (unsigned long long)b->offset, b->crc, got, remote ? "MPI Get" : "local read", what);
    return 0;
}

/* Records a failure of acquire() that is not a damaged brick (for
 * stand_in()); returns NULL. */
static void *failed(struct fetcher *f, int rc)
{
    f->fail_rc = rc < 0 ? rc : -BW_EIO;
    return NULL;
}

static void *take_inflight(struct fetcher *f, int64_t id)
{
    for (int i = 0; i < f->nahead; i++) {
        if (f->ahead[i].id != id)
            continue;
        struct inflight in = f->ahead[i];
        f->ahead[i] = f->ahead[--f->nahead];
        f->ahead_bytes -= (size_t)store_brick(f->s, id)->size;
        double t0 = bw_now();
        int rc = wait_inflight(f, &in);
        int kept = rc < 0 && park(f, in);   /* the Get may still write in.buf */
        if (rc == 0 && !in.local)           /* a read checked its own */
            rc = store_check_brick(f->s, id, in.buf);
        *(in.local ? &f->st.local_s : &f->st.remote_s) += bw_now() - t0;
        f->st.ram_misses++;
        if (kept)
            return failed(f, rc);
        if (rc == -BW_ECHECKSUM) {
            rc = damaged(f, id, in.buf, !in.local);
            return rc < 0 ? failed(f, rc) : NULL;
        }
        if (rc < 0) {
            ramcache_drop(f->rc, id);
            return failed(f, rc);
        }
        return in.buf;
    }
    return NULL;
}

/* Reads local brick id into p, past the page cache where wants_direct()
 * says so, and counts and times it; a sharded brick read intact then has
 * the page-cache ledger's turn (pagekeep.h). */
static int read_local(struct fetcher *f, int64_t id, const struct store_brick *b, void *p)
{
    double t0 = bw_now();
    int direct = wants_direct(f, id, b);
    int rc = direct ? store_read_brick_direct(f->s, id, p, (size_t)b->size, f->bounce,
                                              f->bounce_size)
                    : store_read_brick(f->s, id, p, (size_t)b->size);
    count_read(f, b, direct);
    f->st.direct_reads += direct;
    f->st.local_s += bw_now() - t0;
    if (rc == 0)
        ledger_note(f, id, b, direct);
    return rc;
}

static const void *acquire(void *ctx, int64_t id)
{
    struct fetcher *f = ctx;
    for (int i = 0; i < f->nahead; i++)
        if (f->ahead[i].id == id) {
            void *q = take_inflight(f, id);
            top_up(f);
            return q;
        }
    if (f->nlost > 0 && is_lost(f, id)) {   /* its entry holds no payload */
        bw_error(BW_EMPI, "fetch: brick %lld: its failed Get may still be writing", (long long)id);
        return failed(f, -BW_EMPI);
    }
    void *p = ramcache_get(f->rc, id);
    if (p) {
        const struct store_brick *hb = store_brick(f->s, id);
        f->st.ram_hits++;
        f->st.ram_hit_bytes += hb ? hb->size : 0;
        if (f->ahead_of_need && f->ahead_of_need[id]) {
            f->ahead_of_need[id] = 0;
            f->st.prefetch_used_bytes += hb ? hb->size : 0;
        }
        return p;
    }
    const struct store_brick *b = store_brick(f->s, id);
    if (!b) {
        bw_error(BW_EARG, "fetch: brick %lld does not exist", (long long)id);
        return failed(f, -BW_EARG);
    }
    if (is_damaged(f, id)) {   /* found before and reported: never read again */
        bw_error(BW_ECHECKSUM, "fetch: brick %lld is damaged", (long long)id);
        return NULL;
    }
    f->st.ram_misses++;
    if (f->ahead_of_need)
        f->ahead_of_need[id] = 0;   /* prefetched and evicted unused: not a use */
    p = alloc_entry(f, id, (size_t)b->size);
    if (!p && f->nahead > 0) {
        drain(f);            /* prefetched bricks hold the budget: give it back */
        f->cursor = f->nlist;
        p = ramcache_alloc(f->rc, id, (size_t)b->size);
    }
    if (!p) {
        bw_error(BW_ENOMEM, "--ram-mem: cannot hold brick %lld (%llu bytes) with the pinned bricks",
                 (long long)id, (unsigned long long)b->size);
        return failed(f, -BW_ENOMEM);
    }
    int rc;
    if (is_local(f, b)) {
        rc = read_local(f, id, b, p);
    } else {
        double t0 = bw_now();
        int h = f->nlost + gets_ahead(f) < FETCH_LOST
                    ? f->remote.start(f->remote.ctx, id, p, (size_t)b->size)
                    : bw_error(BW_EMPI, "fetch: brick %lld: %d failed Gets may still be writing; "
                               "no more remote reads", (long long)id, f->nlost);
        rc = h < 0 ? h : f->remote.wait(f->remote.ctx, h);
        if (h >= 0 && rc < 0 && park(f, (struct inflight){id, h, p, 0, 0, 1}))
            return failed(f, rc);   /* the Get may still write p: p stays */
        if (rc == 0)
            rc = store_check_brick(f->s, id, p);
        f->st.remote_gets++;
        f->st.remote_bytes += b->size;
        f->st.remote_s += bw_now() - t0;
    }
    if (rc == -BW_ECHECKSUM) {
        rc = damaged(f, id, p, !is_local(f, b));
        return rc < 0 ? failed(f, rc) : NULL;
    }
    if (rc < 0) {
        ramcache_drop(f->rc, id);
        return failed(f, rc);
    }
    top_up(f);
    struct ramcache_stats rs;
    ramcache_get_stats(f->rc, &rs);
    if (rs.peak_bytes > f->st.ram_peak)
        f->st.ram_peak = rs.peak_bytes;
    return p;
}

static void release(void *ctx, int64_t id)
{
    struct fetcher *f = ctx;
    ramcache_unpin(f->rc, id);
}

static int stand_in(void *ctx, int64_t id, int64_t *anc)
{
    struct fetcher *f = ctx;
    if (!is_damaged(f, id))
        return f->fail_rc < 0 ? f->fail_rc : -BW_EIO;   /* acquire's message stands */
    *anc = f->stand[id];
    return 0;
}

int fetcher_has(const struct fetcher *f, int64_t id)
{
    return ramcache_contains(f->rc, id) || (f->pk && pagekeep_holds(f->pk, id));
}

int fetcher_reads_itself(const struct fetcher *f, int64_t id)
{
    const struct store_brick *b = store_brick(f->s, id);
    return f->rd && b && b->shard != STORE_REPLICATED && is_local(f, b);
}

int fetcher_readahead(struct fetcher *f, const int64_t *ids, const float *pos, int64_t n,
                      int64_t own_bricks)
{
    if (!f->ra_on)
        return 0;
    if (!f->ra && !(f->ra = readahead_create(f->s, READAHEAD_WINDOW, READAHEAD_BATCH)))
        return -BW_ENOMEM;
    return readahead_plan(f->ra, ids, pos, n, own_bricks);
}

void fetcher_readahead_sync(struct fetcher *f)
{
    if (f->ra)
        readahead_sync(f->ra);
}

static void poll_remote(void *ctx)
{
    struct fetcher *f = ctx;
    if (f->has_remote && f->remote.poll)
        f->remote.poll(f->remote.ctx);
    if (f->ra && f->ra_on)
        readahead_tick(f->ra);
    if (f->per_poll > 0)
        fetcher_prefetch(f, f->per_poll);
}

int fetcher_predict(struct fetcher *f, const int64_t *ids, int64_t n)
{
    f->nnext = f->next_cursor = 0;
    if (n > f->next_cap) {
        int64_t *p = realloc(f->next, sizeof *p * (size_t)n);
        if (!p)
            return bw_error(BW_ENOMEM, "fetch: no memory to predict %lld bricks", (long long)n);
        f->next = p;
        f->next_cap = n;
    }
    if (!f->ahead_of_need) {
        int64_t nb = store_layout(f->s)->nbricks;
        if (!(f->ahead_of_need = calloc((size_t)nb, 1)))
            return bw_error(BW_ENOMEM, "fetch: no memory for %lld prefetch marks", (long long)nb);
    }
    if (n > 0)
        memcpy(f->next, ids, sizeof *ids * (size_t)n);
    f->nnext = n;
    return 0;
}

void fetcher_predict_cancel(struct fetcher *f)
{
    f->nnext = f->next_cursor = 0;
}

int64_t fetcher_predict_left(const struct fetcher *f)
{
    return f->nnext - f->next_cursor;
}

void fetcher_set_prefetch_per_poll(struct fetcher *f, int n)
{
    f->per_poll = n > 0 ? n : 0;
}

void fetcher_set_readahead(struct fetcher *f, int on)
{
    f->ra_on = on != 0;
    if (!f->ra_on && f->ra)
        (void)readahead_plan(f->ra, NULL, NULL, 0, 0);
}

void fetcher_set_prefetch_hook(struct fetcher *f, void (*hook)(void *ctx, int64_t id), void *ctx)
{
    f->pf_hook = hook;
    f->pf_ctx = ctx;
}

/* Reads brick id (not cached, not damaged) ahead of need into a spare
 * entry: 1 done, 0 no room (stop for now), -1 failed (skip it: the
 * acquire() that needs it will try again and report). */
static int prefetch_one(struct fetcher *f, int64_t id, const struct store_brick *b)
{
    int local = is_local(f, b);
    if (!local && f->nlost + gets_ahead(f) + 1 >= FETCH_LOST)
        return 0;
    void *p = ramcache_alloc_spare(f->rc, id, (size_t)b->size);
    if (!p)
        return 0;
    int rc;
    if (local) {
        rc = read_local(f, id, b, p);
    } else {
        double t0 = bw_now();
        int h = f->remote.start(f->remote.ctx, id, p, (size_t)b->size);
        rc = h < 0 ? h : f->remote.wait(f->remote.ctx, h);
        if (h >= 0 && rc < 0 && park(f, (struct inflight){id, h, p, 0, 0, 1}))
            return -1;      /* the Get may still write p: p stays pinned */
        if (rc == 0)
            rc = store_check_brick(f->s, id, p);
        f->st.remote_gets++;
        f->st.remote_bytes += b->size;
        f->st.remote_s += bw_now() - t0;
    }
    if (rc < 0) {
        ramcache_drop(f->rc, id);
        bw_errclear();      /* not this frame's failure: acquire() reports it */
        return -1;
    }
    ramcache_unpin(f->rc, id);
    f->ahead_of_need[id] = 1;
    f->st.prefetch_bricks++;
    f->st.prefetch_bytes += b->size;
    if (f->pf_hook)
        f->pf_hook(f->pf_ctx, id);
    return 1;
}

int64_t fetcher_prefetch(struct fetcher *f, int64_t max)
{
    int64_t done = 0;
    if (f->evicted_now || f->evicted_before)
        return 0;           /* streaming: the prediction stays for later */
    while (done < max && f->next_cursor < f->nnext) {
        int64_t id = f->next[f->next_cursor];
        const struct store_brick *b = store_brick(f->s, id);
        if (!b || ramcache_contains(f->rc, id) || is_damaged(f, id) ||
            (f->nlost > 0 && is_lost(f, id))) {
            f->next_cursor++;
            continue;
        }
        int rc = prefetch_one(f, id, b);
        if (rc == 0)
            break;          /* no spare room now: try again at the next poll */
        f->next_cursor++;
        done += rc > 0;
    }
    return done;
}

void fetcher_source(struct fetcher *f, struct brick_source *src)
{
    memset(src, 0, sizeof *src);
    src->ctx = f;
    src->acquire = acquire;
    src->release = release;
    src->prefetch = prefetch;
    if ((f->has_remote && f->remote.poll) || f->per_poll > 0 || f->ra_on)
        src->poll = poll_remote;
    src->stand_in = stand_in;
}

void fetcher_get_stats(const struct fetcher *f, struct fetch_stats *st)
{
    *st = f->st;
    st->readahead_bytes = f->ra ? readahead_bytes(f->ra) : 0;
}

void fetcher_frame_begin(struct fetcher *f)
{
    f->evicted_before = f->evicted_now;
    f->evicted_now = 0;
    ramcache_frame_begin(f->rc);
    if (f->pk)
        pagekeep_frame_begin(f->pk);
}

static void drop_pages(void *ctx, int64_t id)
{
    struct fetcher *f = ctx;
    store_drop_brick(f->s, id);
}

struct file_key { int64_t shard, id; uint64_t offset; };

static int cmp_file_key(const void *a, const void *b)
{
    const struct file_key *x = a, *y = b;
    if (x->shard != y->shard)
        return x->shard < y->shard ? -1 : 1;
    return x->offset < y->offset ? -1 : x->offset > y->offset;
}

/* file_prev, file_next and lpos (the fetcher's comment), for runs; lpos
 * fills with the next list (fetcher_set_direct has just ended this one). */
static int link_files(struct fetcher *f)
{
    int64_t n = store_layout(f->s)->nbricks, nk = 0;
    struct file_key *k = malloc(sizeof *k * (size_t)(n + 1));
    f->file_prev = malloc(sizeof *f->file_prev * (size_t)(n + 1));
    f->file_next = malloc(sizeof *f->file_next * (size_t)(n + 1));
    f->lpos = malloc(sizeof *f->lpos * (size_t)(n + 1));
    if (!k || !f->file_prev || !f->file_next || !f->lpos) {
        free(k);
        free(f->file_prev);
        free(f->file_next);
        free(f->lpos);
        f->file_prev = f->file_next = f->lpos = NULL;
        return bw_error(BW_ENOMEM, "fetch: no memory for the order of %lld bricks", (long long)n);
    }
    for (int64_t i = 0; i < n; i++) {
        const struct store_brick *b = store_brick(f->s, i);
        f->file_prev[i] = f->file_next[i] = f->lpos[i] = -1;
        if (b->shard != STORE_REPLICATED)
            k[nk++] = (struct file_key){b->shard, i, b->offset};
    }
    qsort(k, (size_t)nk, sizeof *k, cmp_file_key);
    for (int64_t i = 1; i < nk; i++)
        if (k[i].shard == k[i - 1].shard &&
            k[i].offset == k[i - 1].offset + store_brick(f->s, k[i - 1].id)->size) {
            f->file_next[k[i - 1].id] = k[i].id;
            f->file_prev[k[i].id] = k[i - 1].id;
        }
    free(k);
    return 0;
}

int fetcher_set_direct(struct fetcher *f, int nthreads)
{
    drain(f);
    f->cursor = f->nlist;
    reader_destroy(f->rd);
    f->rd = NULL;
    free(f->bounce);
    f->bounce = NULL;
    store_set_direct(f->s, nthreads > 0);
    if (nthreads <= 0)
        return 0;
    f->bounce_size = store_direct_bounce_size(f->s);
    if (!(f->bounce = aligned_alloc(STORE_DIRECT_ALIGN, f->bounce_size)))
        return bw_error(BW_ENOMEM, "fetch: no memory for a %zu-byte read buffer", f->bounce_size);
    if (!(f->rd = reader_create(f->s, nthreads, FETCH_AHEAD_BRICKS, FETCH_RUN_BYTES)))
        return -BW_ENOMEM;
    return f->file_next ? 0 : link_files(f);
}

int fetcher_set_page_budget(struct fetcher *f, size_t budget)
{
    pagekeep_destroy(f->pk);
    f->pk = NULL;
    if (budget && !(f->pk = pagekeep_create(store_layout(f->s)->nbricks, budget, drop_pages, f)))
        return -BW_ENOMEM;
    return 0;
}
