/*
 * pagekeep.c - the page-cache ledger (see pagekeep.h).
 *
 * A record per held brick, found through a table of pointers indexed by
 * brick id (8 bytes a brick of the store: 0.7 MB for the 83 thousand
 * bricks of perf/outofcore.sh's 41 GB store), ordered by cachepol.  Every
 * held record is unpinned: a read pins and unpins at once.  Forgotten
 * records wait on a spare list for the next brick, so a steady frame
 * allocates nothing.
 */
#include "pagekeep.h"

#include "bw.h"
#include "cachepol.h"

#include <assert.h>
#include <stdio.h>
#include <stdlib.h>

struct keep {
    int64_t id;
    struct keep *spare;          /* next on the spare list */
    struct cachepol_node node;   /* node.size: the brick's bytes */
};

struct pagekeep {
    struct keep **slot;          /* by brick id; NULL: not held */
    struct keep *spare;          /* forgotten records, reused: no malloc once warm */
    int64_t nbricks;
    struct cachepol pol;
    size_t budget, bytes;
    void (*drop)(void *ctx, int64_t id);
    void *ctx;
    struct pagekeep_stats st;
};

static struct keep *keep_of(struct cachepol_node *n)
{
    return (struct keep *)(void *)((unsigned char *)n - offsetof(struct keep, node));
}

struct pagekeep *pagekeep_create(int64_t nbricks, size_t budget,
                                 void (*drop)(void *ctx, int64_t id), void *ctx)
{
    struct pagekeep *k = calloc(1, sizeof *k);
    if (!k || nbricks < 0 || !(k->slot = calloc(nbricks > 0 ? (size_t)nbricks : 1,
                                                sizeof *k->slot))) {
        free(k);
        bw_error(BW_ENOMEM, "pagekeep: no memory for a ledger of %lld bricks",
                 (long long)nbricks);
        return NULL;
    }
    k->nbricks = nbricks;
    k->budget = budget;
    k->drop = drop;
    k->ctx = ctx;
    cachepol_init(&k->pol);
    return k;
}

void pagekeep_destroy(struct pagekeep *k)
{
    if (!k)
        return;
    for (int64_t i = 0; i < k->nbricks; i++)
        free(k->slot[i]);
    while (k->spare) {
        struct keep *e = k->spare;
        k->spare = e->spare;
        free(e);
    }
    free(k->slot);
    free(k);
}

void pagekeep_frame_begin(struct pagekeep *k)
{
    cachepol_frame_begin(&k->pol);
}

static void drop(struct pagekeep *k, int64_t id, size_t size)
{
    k->drop(k->ctx, id);
    k->st.drops++;
    k->st.drop_bytes += size;
}

int pagekeep_read(struct pagekeep *k, int64_t id, size_t size)
{
    assert(id >= 0 && id < k->nbricks);
    k->st.reads++;
    k->st.read_bytes += size;
    struct keep *e = k->slot[id];
    if (e) {
        cachepol_pin(&k->pol, &e->node);
        cachepol_unpin(&k->pol, &e->node);
        k->st.hits++;
        k->st.hit_bytes += size;
        return 1;
    }
    if (size <= k->budget && (e = k->spare) != NULL)
        k->spare = e->spare;
    else if (size > k->budget || !(e = malloc(sizeof *e))) {
        drop(k, id, size);
        return 0;
    }
    e->id = id;
    cachepol_add(&k->pol, &e->node, size);   /* pinned: not its own victim */
    while (k->bytes + size > k->budget) {
        struct cachepol_node *v = cachepol_victim(&k->pol, NULL);
        assert(v != NULL);   /* all the others are unpinned, and size fits */
        struct keep *x = keep_of(v);
        cachepol_remove(&k->pol, v);
        k->bytes -= v->size;
        k->slot[x->id] = NULL;
        drop(k, x->id, v->size);
        x->spare = k->spare;
        k->spare = x;
    }
    k->bytes += size;
    k->slot[id] = e;
    cachepol_unpin(&k->pol, &e->node);
    return 0;
}

int pagekeep_admits(const struct pagekeep *k, int64_t id, size_t size)
{
    if (pagekeep_holds(k, id) || k->bytes + size <= k->budget)
        return 1;
    const struct cachepol_node *v = cachepol_victim(&k->pol, NULL);
    return size <= k->budget && v && cachepol_is_old(&k->pol, v);
}

void pagekeep_skip(struct pagekeep *k, size_t size)
{
    k->st.reads++;
    k->st.read_bytes += size;
    k->st.skips++;
    k->st.skip_bytes += size;
    cachepol_step(&k->pol);
}

int pagekeep_holds(const struct pagekeep *k, int64_t id)
{
    return id >= 0 && id < k->nbricks && k->slot[id] != NULL;
}

void pagekeep_get_stats(const struct pagekeep *k, struct pagekeep_stats *st)
{
    *st = k->st;
    st->bytes = k->bytes;
    st->budget = k->budget;
}

int pagekeep_check(const struct pagekeep *k)
{
    int rc = cachepol_check(&k->pol, "pagekeep");
    if (rc < 0)
        return rc;
    size_t bytes = 0, count = 0;
    for (int64_t i = 0; i < k->nbricks; i++) {
        const struct keep *e = k->slot[i];
        if (!e)
            continue;
        if (e->id != i || e->node.list == CACHEPOL_PINNED)
            return bw_error(BW_ERANGE, "pagekeep: slot %lld holds brick %lld (list %d)",
                            (long long)i, (long long)e->id, e->node.list);
        bytes += e->node.size;
        count++;
    }
    if (bytes != k->bytes || bytes != cachepol_unpinned_bytes(&k->pol) ||
        count != cachepol_unpinned_count(&k->pol))
        return bw_error(BW_ERANGE, "pagekeep: %zu records of %zu bytes, counted %zu bytes, "
                        "order holds %zu of %zu bytes", count, bytes, k->bytes,
                        cachepol_unpinned_count(&k->pol), cachepol_unpinned_bytes(&k->pol));
    if (k->bytes > k->budget)
        return bw_error(BW_ERANGE, "pagekeep: %zu bytes held over the budget %zu", k->bytes,
                        k->budget);
    return 0;
}

size_t pagekeep_auto_budget(size_t available, int ranks, size_t caches)
{
    size_t n = ranks < 1 ? 1 : (size_t)ranks;
    if (caches > available / n)
        return 0;
    return (available - n * caches) / 4 * 3 / n;
}

int pagekeep_mem_available(size_t *out)
{
    FILE *f = fopen("/proc/meminfo", "r");
    char line[256];
    int rc = -BW_EIO;
    unsigned long long kb;
    if (!f)
        return rc;
    while (fgets(line, sizeof line, f))
        if (sscanf(line, "MemAvailable: %llu kB", &kb) == 1) {
            *out = (size_t)kb * 1024;
            rc = 0;
            break;
        }
    fclose(f);
    return rc;
}
