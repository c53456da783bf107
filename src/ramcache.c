/*
 * ramcache.c - host-memory brick cache (hash by id, byte budget, the
 * replacement order of cachepol.h).
 *
 * Layout (the SQLite pcache1 pattern):
 *
 *   buckets[] --> entry --hnext--> entry --> NULL     chained hash by id
 *
 *   pol: four eviction lists threaded through the unpinned entries'
 *        nodes (stale, prev, fresh, kept; cachepol.h draws them)
 *
 *   one malloc per entry:  [ struct entry | pad ][ payload: size bytes ]
 *                          <-- RAMCACHE_ENTRY_OVERHEAD -->
 *
 *   spare --> entry --hnext--> entry --> NULL     evicted or dropped
 *        entries kept for reuse, their payload size in node.size
 *
 * Reuse: an evicted or dropped entry goes to the spare list instead of
 * back to malloc, and ramcache_alloc() takes a spare of the requested size
 * before it mallocs.  A store's bricks all have one byte size, so once the
 * budget has filled, a frame allocates nothing and the heap holds the same
 * blocks from frame to frame (freeing and mallocing brick-sized blocks
 * interleaved with other allocations fragments glibc's heap: anon RSS crept
 * 4-10% over a 1000-frame soak).  Bricks at a volume's edges are smaller:
 * with ramcache_set_block() every brick up to the block size takes (and is
 * charged) a whole block, so one spare fits any of them.  Spares of
 * another size are freed when their room is needed.
 *
 * Invariants, asserted on entry to every function and checked in full by
 * ramcache_check():
 *   - an entry is on an eviction list exactly when its pin count is 0;
 *   - bytes = sum of all payload sizes; bytes + spare_bytes <= budget
 *     (the spares' payloads count against the budget too);
 *   - the lists' bytes (the unpinned bytes) <= bytes;
 *   - entries = number of entries in the hash, the lists' count those
 *     unpinned.
 *
 * The hash doubles when it holds more entries than buckets; if that
 * allocation fails the chains just get longer.  Not thread safe.
 */
#include "ramcache.h"

#include "bw.h"
#include "cachepol.h"

#include <assert.h>
#include <stdalign.h>
#include <stdlib.h>
#include <string.h>

#define MIN_BUCKETS 64

struct entry {
    int64_t id;
    int pins;                   /* 0: on an eviction list */
    struct entry *hnext;        /* hash chain */
    struct cachepol_node node;  /* node.size: payload bytes */
};

static_assert(sizeof(struct entry) <= RAMCACHE_ENTRY_OVERHEAD,
              "entry header exceeds RAMCACHE_ENTRY_OVERHEAD");
static_assert(RAMCACHE_ENTRY_OVERHEAD % alignof(max_align_t) == 0,
              "payload would be misaligned");

struct ramcache {
    struct entry **buckets;
    size_t nbuckets;        /* a power of two */
    struct cachepol pol;
    size_t budget, bytes, peak_bytes;
    int64_t entries;
    size_t block;           /* ramcache_set_block(); 0: exact sizes */
    struct entry *spare;    /* reusable entries, chained by hnext */
    size_t spare_bytes;     /* their payload bytes */
    uint64_t hits, misses, evictions;
};

static void *payload(struct entry *e)
{
    return (unsigned char *)e + RAMCACHE_ENTRY_OVERHEAD;
}

static struct entry *entry_of(struct cachepol_node *n)
{
    return (struct entry *)(void *)((unsigned char *)n - offsetof(struct entry, node));
}

/* The cheap invariants, checked on entry to every function. */
static void assert_sane(const struct ramcache *c)
{
    assert(c != NULL);
    assert(c->bytes <= c->budget && c->spare_bytes <= c->budget - c->bytes);
    assert(cachepol_unpinned_bytes(&c->pol) <= c->bytes);
    assert(c->peak_bytes >= c->bytes);
    assert(c->entries >= 0 && cachepol_unpinned_count(&c->pol) <= (size_t)c->entries);
    assert(c->nbuckets >= MIN_BUCKETS && (c->nbuckets & (c->nbuckets - 1)) == 0);
    (void)c;
}

/* splitmix64's finaliser: brick ids are dense small integers, so the low
 * bits must depend on all of them. */
static size_t bucket_of(const struct ramcache *c, int64_t id)
{
    uint64_t z = (uint64_t)id + 0x9e3779b97f4a7c15u;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9u;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebu;
    z ^= z >> 31;
    return (size_t)(z & (c->nbuckets - 1));
}

static struct entry *find(const struct ramcache *c, int64_t id)
{
    struct entry *e = c->buckets[bucket_of(c, id)];
    while (e != NULL && e->id != id)
        e = e->hnext;
    return e;
}

static void hash_remove(struct ramcache *c, struct entry *e)
{
    struct entry **pp = &c->buckets[bucket_of(c, e->id)];
    while (*pp != e) {
        assert(*pp != NULL);
        pp = &(*pp)->hnext;
    }
    *pp = e->hnext;
}

/* Unlinks e from the hash and the policy and keeps it on the spare list
 * (its bytes move from bytes to spare_bytes: the sum stays within budget). */
static void unlink_spare(struct ramcache *c, struct entry *e)
{
    cachepol_remove(&c->pol, &e->node);
    hash_remove(c, e);
    c->bytes -= e->node.size;
    c->entries--;
    e->hnext = c->spare;
    c->spare = e;
    c->spare_bytes += e->node.size;
}

/* Takes a spare of exactly size payload bytes off the list; NULL if none. */
static struct entry *take_spare(struct ramcache *c, size_t size)
{
    for (struct entry **pp = &c->spare; *pp != NULL; pp = &(*pp)->hnext)
        if ((*pp)->node.size == size) {
            struct entry *e = *pp;
            *pp = e->hnext;
            c->spare_bytes -= size;
            return e;
        }
    return NULL;
}

/* Frees one spare (the first); 0 when there was none. */
static int free_spare(struct ramcache *c)
{
    struct entry *e = c->spare;
    if (e == NULL)
        return 0;
    c->spare = e->hnext;
    c->spare_bytes -= e->node.size;
    free(e);
    return 1;
}

/* Doubles the bucket array; on no memory keeps the old one. */
static void grow(struct ramcache *c)
{
    size_t n = c->nbuckets * 2;
    struct entry **old = c->buckets, **nb;
    size_t oldn = c->nbuckets;

    if (n > SIZE_MAX / sizeof *nb)
        return;
    nb = calloc(n, sizeof *nb);
    if (nb == NULL)
        return;
    c->buckets = nb;
    c->nbuckets = n;
    for (size_t i = 0; i < oldn; i++)
        for (struct entry *e = old[i], *next; e != NULL; e = next) {
            size_t b = bucket_of(c, e->id);
            next = e->hnext;
            e->hnext = nb[b];
            nb[b] = e;
        }
    free(old);
}

struct ramcache *ramcache_create(size_t budget)
{
    struct ramcache *c = calloc(1, sizeof *c);

    if (c == NULL) {
        bw_error(BW_ENOMEM, "ramcache: no memory for the cache");
        return NULL;
    }
    c->nbuckets = MIN_BUCKETS;
    c->buckets = calloc(c->nbuckets, sizeof *c->buckets);
    if (c->buckets == NULL) {
        free(c);
        bw_error(BW_ENOMEM, "ramcache: no memory for %d buckets", MIN_BUCKETS);
        return NULL;
    }
    cachepol_init(&c->pol);
    c->budget = budget;
    assert_sane(c);
    return c;
}

void ramcache_destroy(struct ramcache *c)
{
    if (c == NULL)
        return;
    assert_sane(c);
    for (size_t i = 0; i < c->nbuckets; i++)
        for (struct entry *e = c->buckets[i], *next; e != NULL; e = next) {
            next = e->hnext;
            free(e);
        }
    while (free_spare(c))
        ;
    free(c->buckets);
    free(c);
}

void ramcache_set_block(struct ramcache *c, size_t block)
{
    assert_sane(c);
    c->block = block;
}

void ramcache_frame_begin(struct ramcache *c)
{
    assert_sane(c);
    cachepol_frame_begin(&c->pol);
}

void *ramcache_get(struct ramcache *c, int64_t id)
{
    struct entry *e;

    assert_sane(c);
    e = find(c, id);
    if (e == NULL) {
        c->misses++;
        return NULL;
    }
    if (e->pins == 0)
        cachepol_pin(&c->pol, &e->node);
    e->pins++;
    c->hits++;
    return payload(e);
}

/* Enters e (room made) as id's pinned entry of size bytes; its payload. */
static void *insert(struct ramcache *c, struct entry *e, int64_t id, size_t size)
{
    if ((size_t)c->entries >= c->nbuckets)
        grow(c);
    e->id = id;
    e->pins = 1;
    cachepol_add(&c->pol, &e->node, size);
    e->hnext = c->buckets[bucket_of(c, id)];
    c->buckets[bucket_of(c, id)] = e;
    c->entries++;
    c->bytes += size;
    if (c->bytes > c->peak_bytes)
        c->peak_bytes = c->bytes;
    return payload(e);
}

void *ramcache_alloc(struct ramcache *c, int64_t id, size_t size)
{
    struct entry *e;
    size_t pinned, want = size;

    assert_sane(c);
    if (size <= c->block)
        size = c->block;     /* the block's room is what it holds */
    if (find(c, id) != NULL) {
        bw_error(BW_EARG, "ramcache: brick %lld: already cached", (long long)id);
        return NULL;
    }
    /* Fits once every unpinned entry is gone?  Decided before anything is
     * evicted, so that a failure leaves the cache as it was. */
    pinned = c->bytes - cachepol_unpinned_bytes(&c->pol);
    if (size > c->budget - pinned) {
        bw_error(BW_ENOMEM, "ramcache: brick %lld: %zu bytes (in a block of %zu) do not "
                 "fit the budget %zu with %zu bytes pinned", (long long)id, want, size,
                 c->budget, pinned);
        return NULL;
    }
    if (size > SIZE_MAX - RAMCACHE_ENTRY_OVERHEAD) {
        bw_error(BW_ENOMEM, "ramcache: brick %lld: %zu bytes is too large",
                 (long long)id, size);
        return NULL;
    }
    /* Room: a spare of this size is taken as it is; spares of other sizes
     * are freed first, then victims evicted into the spare list (one of
     * this size is taken at the next turn; one of another size freed),
     * until the budget has room for a new block. */
    while ((e = take_spare(c, size)) == NULL &&
           c->bytes + c->spare_bytes + size > c->budget) {
        if (free_spare(c))
            continue;
        struct cachepol_node *v = cachepol_victim(&c->pol, NULL);
        assert(v != NULL);   /* the pinned bytes were checked to leave room */
        unlink_spare(c, entry_of(v));
        c->evictions++;
    }
    if (e == NULL) {
        if ((e = malloc(RAMCACHE_ENTRY_OVERHEAD + size)) == NULL) {
            bw_error(BW_ENOMEM, "ramcache: brick %lld: no memory for %zu bytes",
                     (long long)id, size);
            return NULL;
        }
        /* Touched whole now: a block serves bricks of every size, and pages
         * first written by a later, larger brick would make the resident
         * memory creep up for as long as the run lasts. */
        memset(payload(e), 0, size);
    }
    return insert(c, e, id, size);
}

void *ramcache_alloc_spare(struct ramcache *c, int64_t id, size_t size)
{
    struct entry *e;

    assert_sane(c);
    if (size <= c->block)
        size = c->block;
    if (find(c, id) != NULL || size > c->budget || size > SIZE_MAX - RAMCACHE_ENTRY_OVERHEAD)
        return NULL;
    /* Room without evicting any entry: the free budget and the spares
     * (kept blocks, reused or freed). */
    if (c->bytes > c->budget - size)
        return NULL;
    while ((e = take_spare(c, size)) == NULL &&
           c->bytes + c->spare_bytes + size > c->budget) {
        int freed = free_spare(c);
        assert(freed);   /* bytes + size <= budget: spares make the rest */
        (void)freed;
    }
    if (e == NULL) {
        if ((e = malloc(RAMCACHE_ENTRY_OVERHEAD + size)) == NULL)
            return NULL;
        memset(payload(e), 0, size);   /* touched whole now: ramcache_alloc */
    }
    return insert(c, e, id, size);
}

void ramcache_unpin(struct ramcache *c, int64_t id)
{
    struct entry *e;

    assert_sane(c);
    e = find(c, id);
    if (e == NULL || e->pins == 0)
        return;
    if (--e->pins == 0)
        cachepol_unpin(&c->pol, &e->node);
}

void ramcache_drop(struct ramcache *c, int64_t id)
{
    struct entry *e;

    assert_sane(c);
    e = find(c, id);
    if (e != NULL)
        unlink_spare(c, e);
}

int ramcache_contains(const struct ramcache *c, int64_t id)
{
    assert_sane(c);
    return find(c, id) != NULL;
}

void ramcache_get_stats(const struct ramcache *c, struct ramcache_stats *s)
{
    assert_sane(c);
    s->hits = c->hits;
    s->misses = c->misses;
    s->evictions = c->evictions;
    s->frame = c->pol.frame;
    s->bytes = c->bytes;
    s->peak_bytes = c->peak_bytes;
    s->budget = c->budget;
    s->entries = c->entries;
}

int ramcache_check(const struct ramcache *c)
{
    size_t bytes = 0, unpinned = 0, unpinned_bytes = 0;
    int64_t entries = 0;
    int rc;

    for (size_t i = 0; i < c->nbuckets; i++)
        for (const struct entry *e = c->buckets[i]; e != NULL; e = e->hnext) {
            if (bucket_of(c, e->id) != i)
                return bw_error(BW_ERANGE, "ramcache: brick %lld in bucket %zu",
                                (long long)e->id, i);
            if (e->pins < 0)
                return bw_error(BW_ERANGE, "ramcache: brick %lld: pins %d",
                                (long long)e->id, e->pins);
            if (find(c, e->id) != e)
                return bw_error(BW_ERANGE, "ramcache: brick %lld twice",
                                (long long)e->id);
            if ((e->pins == 0) != (e->node.list != CACHEPOL_PINNED))
                return bw_error(BW_ERANGE, "ramcache: brick %lld: pins %d but "
                                "eviction list %d", (long long)e->id, e->pins,
                                e->node.list);
            bytes += e->node.size;
            if (e->pins == 0) {
                unpinned++;
                unpinned_bytes += e->node.size;
            }
            entries++;
        }
    size_t spare_bytes = 0;
    for (const struct entry *e = c->spare; e != NULL; e = e->hnext)
        spare_bytes += e->node.size;
    if (spare_bytes != c->spare_bytes || c->bytes + spare_bytes > c->budget)
        return bw_error(BW_ERANGE, "ramcache: spares hold %zu bytes, %zu recorded, "
                        "beside %zu bytes cached (budget %zu)", spare_bytes,
                        c->spare_bytes, c->bytes, c->budget);
    if ((rc = cachepol_check(&c->pol, "ramcache")) < 0)
        return rc;
    if (unpinned != cachepol_unpinned_count(&c->pol) ||
        unpinned_bytes != cachepol_unpinned_bytes(&c->pol))
        return bw_error(BW_ERANGE, "ramcache: eviction lists hold %zu entries, "
                        "%zu bytes; %zu unpinned entries of %zu bytes",
                        cachepol_unpinned_count(&c->pol),
                        cachepol_unpinned_bytes(&c->pol), unpinned, unpinned_bytes);
    if (bytes != c->bytes || entries != c->entries || c->bytes > c->budget ||
        c->peak_bytes < c->bytes)
        return bw_error(BW_ERANGE, "ramcache: %lld entries, %zu bytes counted; "
                        "%lld, %zu recorded (budget %zu, peak %zu)",
                        (long long)entries, bytes, (long long)c->entries,
                        c->bytes, c->budget, c->peak_bytes);
    return 0;
}
