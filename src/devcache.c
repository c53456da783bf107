/*
 * devcache.c - the device brick cache (see devcache.h).
 *
 * Layout (the same as ramcache.c, the SQLite pcache1 pattern):
 *
 *   hash[bucket(id)] -> entry -> entry -> ...      chains via hnext
 *
 *   pol: four eviction lists threaded through the unpinned entries'
 *        nodes (stale, prev, fresh, kept; cachepol.h draws them)
 *
 *   last: the entry the previous devcache_get() returned -- pinned, on no
 *         list; the caller may still queue launches that use it
 *   recent: the entry last unpinned (the one before last), while resident:
 *         its launches were queued last, so eviction passes over it
 *
 * Invariants, asserted on entry to every function and checked in full by
 * devcache_check():
 *   - an entry is on an eviction list exactly when it is not last;
 *   - bytes = the sum of the entries' payload bytes <= budget, and every
 *     memory object the cache ever created is either an entry's or was
 *     released after the launches that use it finished (busy_until below);
 *   - count = the entries in the hash.
 *
 * spare: evicted entries kept for reuse (chained by hnext), each with its
 * host block (cl_internal.h: a buffer brick on a CPU device lives in it)
 * and its memory object released.  A store's bricks have one size, so
 * once the budget has filled an upload allocates nothing, here or in the
 * driver: the heap holds the same blocks frame after frame.  Their payload
 * bytes count against the budget: bytes + spare_bytes <= budget.
 *
 * busy_until: when an entry is unpinned, the launches queued so far (all
 * that may use it, since the caller draws it only while it is pinned).  It
 * is idle once bwcl__launches_done(busy_until) says so.  Not thread safe.
 */
#include "devcache.h"
#include "cachepol.h"
#include "cl_internal.h"

#include <assert.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#define MIN_BUCKETS 64

struct entry {
    int64_t id;
    struct devbrick b;
    struct entry *hnext;            /* hash chain */
    struct cachepol_node node;      /* node.size = charge */
    size_t charge;                  /* budget bytes: b.bytes, or the whole
                                       block (devcache_set_block) */
    uint64_t busy_until;            /* launches below this may use b */
    void *block;                    /* host block of block_bytes, or NULL */
    size_t block_bytes;
};

struct devcache {
    struct bwcl *cl;
    struct entry **hash;
    size_t nbuckets;                /* power of two */
    size_t count;
    struct cachepol pol;
    struct entry *last;             /* pinned; NULL when none */
    struct entry *recent;           /* the last one unpinned, while resident */
    struct entry *spare;            /* see the file comment */
    size_t spare_bytes;
    size_t block;                   /* devcache_set_block(); 0: none */
    void *staging;                  /* upload copy where the device copies */
    size_t staging_bytes;
    struct devcache_stats st;
};

static struct entry *entry_of(struct cachepol_node *n)
{
    return (struct entry *)(void *)((unsigned char *)n - offsetof(struct entry, node));
}

/* The cheap invariants, checked on entry to every function. */
static void assert_sane(const struct devcache *c)
{
    assert(c != NULL);
    assert(c->st.bytes <= c->st.budget && c->spare_bytes <= c->st.budget - c->st.bytes);
    assert(c->st.peak_bytes >= c->st.bytes);
    assert(cachepol_unpinned_count(&c->pol) + (c->last != NULL) == c->count);
    assert(cachepol_unpinned_bytes(&c->pol) + (c->last ? c->last->charge : 0) ==
           c->st.bytes);
    assert(c->last == NULL || c->last->node.list == CACHEPOL_PINNED);
    assert(c->nbuckets >= MIN_BUCKETS && (c->nbuckets & (c->nbuckets - 1)) == 0);
    (void)c;
}

static size_t bucket(const struct devcache *c, int64_t id)
{
    uint64_t h = (uint64_t)id * 0x9e3779b97f4a7c15ULL;
    return (size_t)(h >> 32) & (c->nbuckets - 1);
}

static struct entry *lookup(const struct devcache *c, int64_t id)
{
    for (struct entry *e = c->hash[bucket(c, id)]; e; e = e->hnext)
        if (e->id == id)
            return e;
    return NULL;
}

/* Doubles the table when it is fuller than one entry per bucket; a failed
 * allocation just keeps the longer chains. */
static void maybe_grow(struct devcache *c)
{
    if (c->count < c->nbuckets)
        return;
    size_t n = c->nbuckets * 2;
    struct entry **h = calloc(n, sizeof *h);
    if (!h)
        return;
    struct entry **old = c->hash;
    size_t oldn = c->nbuckets;
    c->hash = h;
    c->nbuckets = n;
    for (size_t i = 0; i < oldn; i++)
        for (struct entry *e = old[i], *nx; e; e = nx) {
            nx = e->hnext;
            size_t k = bucket(c, e->id);
            e->hnext = h[k];
            h[k] = e;
        }
    free(old);
}

/* Unpins the brick the previous get returned: from here on only the
 * launches queued so far use it. */
static void unpin_last(struct devcache *c)
{
    if (!c->last)
        return;
    c->last->busy_until = bwcl__launches(c->cl);
    cachepol_unpin(&c->pol, &c->last->node);
    c->recent = c->last;
    c->last = NULL;
}

/* Releases unpinned e, whose launches have finished. */
static void evict(struct devcache *c, struct entry *e)
{
    struct entry **pp = &c->hash[bucket(c, e->id)];
    while (*pp != e)
        pp = &(*pp)->hnext;
    *pp = e->hnext;
    cachepol_remove(&c->pol, &e->node);
    if (c->recent == e)
        c->recent = NULL;
    c->st.bytes -= e->charge;
    c->st.evictions++;
    c->count--;
    bwcl__brick_release(&e->b);
    e->hnext = c->spare;
    c->spare = e;
    c->spare_bytes += e->charge;
}

static void free_entry(struct entry *e)
{
    free(e->block);
    free(e);
}

/* Takes a spare charged bytes off the list; NULL if none. */
static struct entry *take_spare(struct devcache *c, size_t bytes)
{
    for (struct entry **pp = &c->spare; *pp; pp = &(*pp)->hnext)
        if ((*pp)->charge == bytes) {
            struct entry *e = *pp;
            *pp = e->hnext;
            c->spare_bytes -= bytes;
            return e;
        }
    return NULL;
}

/* Frees the first spare; 0 when there was none. */
static int free_spare(struct devcache *c)
{
    struct entry *e = c->spare;
    if (!e)
        return 0;
    c->spare = e->hnext;
    c->spare_bytes -= e->charge;
    free_entry(e);
    return 1;
}

/* A new entry with a host block of block_bytes (none for 0) aligned to
 * align; NULL. */
static struct entry *new_entry(size_t block_bytes, size_t align)
{
    struct entry *e = calloc(1, sizeof *e);
    if (e && block_bytes > 0) {
        if (posix_memalign(&e->block, align, block_bytes) != 0) {
            free(e);
            return NULL;
        }
        /* touched whole now, not page by page as larger bricks come (the
         * resident memory would creep up for as long as the run lasts) */
        memset(e->block, 0, block_bytes);
        e->block_bytes = block_bytes;
    }
    return e;
}

/* Evicts one brick: the first in the replacement order, passing over the
 * brick the previous get returned while another is left; waits for its
 * launches first when they may still run. */
static int evict_one(struct devcache *c)
{
    struct cachepol_node *n = cachepol_victim(&c->pol, NULL);
    assert(n != NULL);
    if (entry_of(n) == c->recent) {
        struct cachepol_node *next = cachepol_victim(&c->pol, n);
        if (next)
            n = next;
    }
    struct entry *v = entry_of(n);
    int rc = bwcl__launches_done(c->cl, v->busy_until);
    if (rc < 0)
        return rc;
    if (rc == 0) {
        double t0 = bw_now();
        rc = bwcl__wait_launches(c->cl, v->busy_until);
        c->st.wait_seconds += bw_now() - t0;
        c->st.waits++;
        if (rc < 0)
            return rc;
    }
    evict(c, v);
    return 0;
}

struct devcache *devcache_create(struct bwcl *cl, size_t budget)
{
    struct devcache *c = calloc(1, sizeof *c);
    if (!c) {
        bw_error(BW_ENOMEM, "devcache_create: no memory");
        return NULL;
    }
    c->nbuckets = MIN_BUCKETS;
    c->hash = calloc(c->nbuckets, sizeof *c->hash);
    if (!c->hash) {
        free(c);
        bw_error(BW_ENOMEM, "devcache_create: no memory");
        return NULL;
    }
    c->cl = cl;
    cachepol_init(&c->pol);
    c->st.budget = budget;
    assert_sane(c);
    return c;
}

void devcache_destroy(struct devcache *c)
{
    if (!c)
        return;
    assert_sane(c);
    /* queued launches may still read the host blocks */
    bwcl_finish(c->cl);
    for (size_t i = 0; i < c->nbuckets; i++)
        for (struct entry *e = c->hash[i], *nx; e; e = nx) {
            nx = e->hnext;
            bwcl__brick_release(&e->b);
            free_entry(e);
        }
    while (free_spare(c))
        ;
    free(c->staging);
    free(c->hash);
    free(c);
}

void devcache_set_block(struct devcache *c, size_t block)
{
    assert_sane(c);
    c->block = block;
}

void devcache_frame_begin(struct devcache *c)
{
    assert_sane(c);
    unpin_last(c);
    cachepol_frame_begin(&c->pol);
    c->st.frame = c->pol.frame;
}

int devcache_contains(const struct devcache *c, int64_t id)
{
    assert_sane(c);
    return lookup(c, id) != NULL;
}

int devcache_get(struct devcache *c, int64_t id, const int32_t dims[3],
                 const void *payload, const struct devbrick **out)
{
    assert_sane(c);
    unpin_last(c);
    struct entry *e = lookup(c, id);
    if (e) {
        for (int a = 0; a < 3; a++)
            if (e->b.dims[a] != dims[a])
                return bw_error(BW_EARG, "devcache_get: brick %lld requested "
                                "as %dx%dx%d but resident as %dx%dx%d",
                                (long long)id, (int)dims[0], (int)dims[1],
                                (int)dims[2], (int)e->b.dims[0],
                                (int)e->b.dims[1], (int)e->b.dims[2]);
        cachepol_pin(&c->pol, &e->node);
        c->st.hits++;
        c->last = e;
        *out = &e->b;
        return 0;
    }

    c->st.misses++;
    if (!payload)
        return bw_error(BW_EARG, "devcache_get: brick %lld is not resident and "
                        "no payload was given", (long long)id);
    uint64_t bytes = bwcl__voxel_bytes(c->cl);
    for (int a = 0; a < 3; a++) {
        if (dims[a] < 1)
            return bw_error(BW_ERANGE, "devcache_get: brick %lld dims "
                            "%dx%dx%d: each must be >= 1", (long long)id,
                            (int)dims[0], (int)dims[1], (int)dims[2]);
        bytes *= (uint64_t)dims[a];  /* < 2^31 * 2^31 * 2^31 * 2: no wrap */
    }
    if (bytes > c->st.budget)
        return bw_error(BW_ENOMEM, "devcache_get: brick %lld needs %llu bytes, "
                        "more than the whole device cache budget of %zu bytes",
                        (long long)id, (unsigned long long)bytes,
                        c->st.budget);

    /* Room first, so that the new object never lives beside one that is
     * already over the budget: a spare of this size is taken as it is;
     * spares of other sizes are freed first, then victims evicted into the
     * spare list. */
    /* In host memory (a CPU device) each brick lives in its entry's block,
     * a whole block of devcache_set_block() bytes when it fits one (and
     * charged so); elsewhere the device copies from one staging block. */
    int in_host = bwcl__brick_in_host(c->cl);
    size_t charge = in_host && bytes <= c->block ? c->block : (size_t)bytes;
    if (charge > c->st.budget)
        return bw_error(BW_ENOMEM, "devcache_get: brick %lld needs a block of %zu bytes, "
                        "more than the whole device cache budget of %zu bytes",
                        (long long)id, charge, c->st.budget);
    size_t block_bytes = in_host ? charge + BWCL_BRICK_PAD : 0;
    while ((e = take_spare(c, charge)) == NULL &&
           c->st.bytes + c->spare_bytes + charge > c->st.budget) {
        if (free_spare(c))
            continue;
        int rc = evict_one(c);
        if (rc < 0)
            return rc;
    }
    if (e && e->block_bytes != block_bytes) {
        free_entry(e);
        e = NULL;
    }
    if (!e && !(e = new_entry(block_bytes, bwcl__host_align(c->cl))))
        return bw_error(BW_ENOMEM, "devcache_get: no memory for brick %lld (%zu bytes)",
                        (long long)id, block_bytes);
    void *host = e->block;
    size_t stage = bwcl__brick_host_bytes(c->cl, dims);
    if (!in_host && stage > 0) {
        if (stage > c->staging_bytes) {
            void *p = realloc(c->staging, stage);
            if (!p) {
                free_entry(e);
                return bw_error(BW_ENOMEM, "devcache_get: no memory to stage brick %lld "
                                "(%zu bytes)", (long long)id, stage);
            }
            c->staging = p;
            c->staging_bytes = stage;
        }
        host = c->staging;
    }
    double t0 = bw_now();
    int rc = bwcl__brick_upload(c->cl, dims, payload, host, &e->b);
    if (rc < 0) {
        free_entry(e);
        return rc;
    }
    e->charge = charge;
    c->st.upload_seconds += bw_now() - t0;
    c->st.bytes_uploaded += bytes;
    assert(e->b.bytes == bytes);

    e->id = id;
    size_t k = bucket(c, id);
    e->hnext = c->hash[k];
    c->hash[k] = e;
    cachepol_add(&c->pol, &e->node, e->charge);
    c->count++;
    c->st.bytes += e->charge;
    if (c->st.bytes > c->st.peak_bytes)
        c->st.peak_bytes = c->st.bytes;
    c->last = e;
    maybe_grow(c);
    *out = &e->b;
    return 0;
}

void devcache_get_stats(const struct devcache *c, struct devcache_stats *s)
{
    assert_sane(c);
    *s = c->st;
}

int devcache_check(const struct devcache *c)
{
    size_t count = 0, bytes = 0, unpinned = 0, unpinned_bytes = 0;
    int rc;

    for (size_t i = 0; i < c->nbuckets; i++)
        for (const struct entry *e = c->hash[i]; e; e = e->hnext) {
            if (bucket(c, e->id) != i)
                return bw_error(BW_ERANGE, "devcache: brick %lld in bucket %zu",
                                (long long)e->id, i);
            if (lookup(c, e->id) != e)
                return bw_error(BW_ERANGE, "devcache: brick %lld twice",
                                (long long)e->id);
            if (!e->b.mem || e->node.size != e->charge || e->charge < e->b.bytes)
                return bw_error(BW_ERANGE, "devcache: brick %lld: %s, %zu bytes "
                                "counted for %zu charged, %zu payload", (long long)e->id,
                                e->b.mem ? "resident" : "no memory object",
                                e->node.size, e->charge, e->b.bytes);
            if ((e == c->last) != (e->node.list == CACHEPOL_PINNED))
                return bw_error(BW_ERANGE, "devcache: brick %lld: %s but on "
                                "eviction list %d", (long long)e->id,
                                e == c->last ? "pinned" : "unpinned", e->node.list);
            if (e != c->last) {
                unpinned++;
                unpinned_bytes += e->charge;
            }
            count++;
            bytes += e->charge;
        }
    if (c->last && lookup(c, c->last->id) != c->last)
        return bw_error(BW_ERANGE, "devcache: the pinned brick %lld is not in "
                        "the hash", (long long)c->last->id);
    size_t spare_bytes = 0;
    for (const struct entry *e = c->spare; e; e = e->hnext) {
        if (e->b.mem)
            return bw_error(BW_ERANGE, "devcache: spare brick %lld still holds "
                            "its memory object", (long long)e->id);
        spare_bytes += e->charge;
    }
    if (spare_bytes != c->spare_bytes || c->st.bytes + spare_bytes > c->st.budget)
        return bw_error(BW_ERANGE, "devcache: spares hold %zu bytes, %zu recorded, "
                        "beside %zu resident (budget %zu)", spare_bytes,
                        c->spare_bytes, c->st.bytes, c->st.budget);
    if ((rc = cachepol_check(&c->pol, "devcache")) < 0)
        return rc;
    if (unpinned != cachepol_unpinned_count(&c->pol) ||
        unpinned_bytes != cachepol_unpinned_bytes(&c->pol))
        return bw_error(BW_ERANGE, "devcache: eviction lists hold %zu bricks, "
                        "%zu bytes; %zu unpinned bricks of %zu bytes",
                        cachepol_unpinned_count(&c->pol),
                        cachepol_unpinned_bytes(&c->pol), unpinned, unpinned_bytes);
    if (count != c->count || bytes != c->st.bytes || c->st.bytes > c->st.budget ||
        c->st.peak_bytes < c->st.bytes)
        return bw_error(BW_ERANGE, "devcache: %zu bricks, %zu bytes counted; "
                        "%zu, %zu recorded (budget %zu, peak %zu)", count, bytes,
                        c->count, c->st.bytes, c->st.budget, c->st.peak_bytes);
    return 0;
}
