/*
 * cachepol.c - the brick caches' frame-aware replacement order (see
 * cachepol.h for the discipline and the layout).
 *
 * Invariants, asserted on entry (the cheap ones) and walked in full by
 * cachepol_check(), in frame F:
 *   - a node is on list k exactly when node->list == k; pinned nodes are on
 *     none;
 *   - stale holds used + 1 < F, prev used + 1 == F, fresh used == F and
 *     loaded == F, kept used == F and loaded < F;
 *   - on every list ticks fall strictly from head to tail, and no tick
 *     exceeds p->tick;
 *   - each list's count and bytes are those of its nodes;
 *   - start <= tick, prev_start + prev_len == start.
 * Every operation is O(1) except cachepol_frame_begin(), which merges the
 * fresh and kept lists by tick (O(entries used in the frame)).
 *
 * The eviction order walks five segments: stale from the tail; prev's
 * overdue tail segment from the tail; fresh from the head; the rest of
 * prev from the head; kept from the head.
 */
#include "cachepol.h"

#include "bw.h"

#include <assert.h>
#include <stddef.h>

static void assert_list(const struct cachepol_lst *l)
{
    assert((l->head == NULL) == (l->count == 0));
    assert((l->tail == NULL) == (l->count == 0));
    assert(l->head == NULL || l->head->prev == NULL);
    assert(l->tail == NULL || l->tail->next == NULL);
    assert(l->count > 0 || l->bytes == 0);
    (void)l;
}

static void assert_sane(const struct cachepol *p)
{
    assert(p != NULL);
    for (int k = 0; k < CACHEPOL_NLISTS; k++)
        assert_list(&p->l[k]);
    (void)p;
}

static void push_head(struct cachepol_lst *l, struct cachepol_node *n)
{
    n->prev = NULL;
    n->next = l->head;
    if (l->head != NULL)
        l->head->prev = n;
    else
        l->tail = n;
    l->head = n;
    l->count++;
    l->bytes += n->size;
}

static void push_tail(struct cachepol_lst *l, struct cachepol_node *n)
{
    n->next = NULL;
    n->prev = l->tail;
    if (l->tail != NULL)
        l->tail->next = n;
    else
        l->head = n;
    l->tail = n;
    l->count++;
    l->bytes += n->size;
}

static void unlink_node(struct cachepol_lst *l, struct cachepol_node *n)
{
    assert(l->count > 0 && l->bytes >= n->size);
    if (n->prev != NULL)
        n->prev->next = n->next;
    else
        l->head = n->next;
    if (n->next != NULL)
        n->next->prev = n->prev;
    else
        l->tail = n->prev;
    n->prev = n->next = NULL;
    l->count--;
    l->bytes -= n->size;
}

void cachepol_init(struct cachepol *p)
{
    for (int k = 0; k < CACHEPOL_NLISTS; k++)
        p->l[k] = (struct cachepol_lst){NULL, NULL, 0, 0};
    p->frame = 0;
    p->tick = 0;
    p->start = p->prev_start = p->prev_len = 0;
}

void cachepol_frame_begin(struct cachepol *p)
{
    struct cachepol_lst *stale = &p->l[CACHEPOL_STALE];
    struct cachepol_lst *prev = &p->l[CACHEPOL_PREV];
    struct cachepol_lst *fresh = &p->l[CACHEPOL_FRESH];
    struct cachepol_lst *kept = &p->l[CACHEPOL_KEPT];

    assert_sane(p);
    /* prev goes in front of stale: its ticks are all newer */
    if (prev->count > 0) {
        for (struct cachepol_node *n = prev->head; n != NULL; n = n->next)
            n->list = CACHEPOL_STALE;
        prev->tail->next = stale->head;
        if (stale->head != NULL)
            stale->head->prev = prev->tail;
        else
            stale->tail = prev->tail;
        stale->head = prev->head;
        stale->count += prev->count;
        stale->bytes += prev->bytes;
        *prev = (struct cachepol_lst){NULL, NULL, 0, 0};
    }
    /* fresh and kept merge into prev, newest tick first */
    while (fresh->head != NULL || kept->head != NULL) {
        struct cachepol_lst *from;
        if (kept->head == NULL ||
            (fresh->head != NULL && fresh->head->tick > kept->head->tick))
            from = fresh;
        else
            from = kept;
        struct cachepol_node *n = from->head;
        unlink_node(from, n);
        n->list = CACHEPOL_PREV;
        push_tail(prev, n);
    }
    p->frame++;
    p->prev_start = p->start;
    p->prev_len = p->tick - p->start;
    p->start = p->tick;
}

void cachepol_add(struct cachepol *p, struct cachepol_node *n, size_t size)
{
    assert_sane(p);
    n->prev = n->next = NULL;
    n->size = size;
    n->loaded = p->frame;
    n->used = p->frame;
    n->tick = 0;
    n->list = CACHEPOL_PINNED;
}

void cachepol_pin(struct cachepol *p, struct cachepol_node *n)
{
    assert_sane(p);
    assert(n->list >= 0 && n->list < CACHEPOL_NLISTS);
    unlink_node(&p->l[n->list], n);
    n->list = CACHEPOL_PINNED;
}

void cachepol_unpin(struct cachepol *p, struct cachepol_node *n)
{
    assert_sane(p);
    assert(n->list == CACHEPOL_PINNED);
    n->used = p->frame;
    n->tick = ++p->tick;
    n->list = n->loaded == p->frame ? CACHEPOL_FRESH : CACHEPOL_KEPT;
    push_head(&p->l[n->list], n);
}

void cachepol_remove(struct cachepol *p, struct cachepol_node *n)
{
    assert_sane(p);
    if (n->list != CACHEPOL_PINNED)
        cachepol_pin(p, n);
}

/* 1 when n (on prev) was used more than a quarter of the previous walk
 * behind this walk's position: 4 (pos_prev + len_prev / 4) < 4 pos_now. */
static int overdue(const struct cachepol *p, const struct cachepol_node *n)
{
    return 4 * (n->tick - p->prev_start) + p->prev_len < 4 * (p->tick - p->start);
}

enum { SEG_STALE, SEG_OVERDUE, SEG_FRESH, SEG_PREV, SEG_KEPT, SEG_N };

static int seg_of(const struct cachepol *p, const struct cachepol_node *n)
{
    switch (n->list) {
    case CACHEPOL_STALE: return SEG_STALE;
    case CACHEPOL_PREV: return overdue(p, n) ? SEG_OVERDUE : SEG_PREV;
    case CACHEPOL_FRESH: return SEG_FRESH;
    default: return SEG_KEPT;
    }
}

void cachepol_step(struct cachepol *p)
{
    p->tick++;
}

int cachepol_is_old(const struct cachepol *p, const struct cachepol_node *n)
{
    return n->list != CACHEPOL_PINNED && seg_of(p, n) <= SEG_OVERDUE;
}

/* The first node of segment g, or NULL when it is empty. */
static struct cachepol_node *seg_first(const struct cachepol *p, int g)
{
    struct cachepol_node *n;
    switch (g) {
    case SEG_STALE: return p->l[CACHEPOL_STALE].tail;
    case SEG_OVERDUE:
        n = p->l[CACHEPOL_PREV].tail;
        return n && overdue(p, n) ? n : NULL;
    case SEG_FRESH: return p->l[CACHEPOL_FRESH].head;
    case SEG_PREV:
        n = p->l[CACHEPOL_PREV].head;
        return n && !overdue(p, n) ? n : NULL;
    default: return p->l[CACHEPOL_KEPT].head;
    }
}

/* The node after n within its segment g, or NULL. */
static struct cachepol_node *seg_next(const struct cachepol *p, const struct cachepol_node *n,
                                      int g)
{
    switch (g) {
    case SEG_STALE: return n->prev;
    case SEG_OVERDUE: return n->prev && overdue(p, n->prev) ? n->prev : NULL;
    case SEG_PREV: return n->next && !overdue(p, n->next) ? n->next : NULL;
    default: return n->next;
    }
}

struct cachepol_node *cachepol_victim(const struct cachepol *p,
                                      const struct cachepol_node *after)
{
    int g = 0;

    assert_sane(p);
    if (after != NULL) {
        assert(after->list >= 0 && after->list < CACHEPOL_NLISTS);
        g = seg_of(p, after);
        struct cachepol_node *n = seg_next(p, after, g);
        if (n != NULL)
            return n;
        g++;
    }
    for (; g < SEG_N; g++) {
        struct cachepol_node *n = seg_first(p, g);
        if (n != NULL)
            return n;
    }
    return NULL;
}

size_t cachepol_unpinned_bytes(const struct cachepol *p)
{
    size_t b = 0;
    for (int k = 0; k < CACHEPOL_NLISTS; k++)
        b += p->l[k].bytes;
    return b;
}

size_t cachepol_unpinned_count(const struct cachepol *p)
{
    size_t c = 0;
    for (int k = 0; k < CACHEPOL_NLISTS; k++)
        c += p->l[k].count;
    return c;
}

/* 1 when node n may be on list k in frame f. */
static int frames_fit(int k, const struct cachepol_node *n, uint64_t f)
{
    switch (k) {
    case CACHEPOL_STALE: return n->used + 1 < f;
    case CACHEPOL_PREV: return n->used + 1 == f;
    case CACHEPOL_FRESH: return n->used == f && n->loaded == f;
    default: return n->used == f && n->loaded < f;
    }
}

int cachepol_check(const struct cachepol *p, const char *who)
{
    static const char *const names[CACHEPOL_NLISTS] = {"stale", "prev", "fresh", "kept"};

    for (int k = 0; k < CACHEPOL_NLISTS; k++) {
        const struct cachepol_lst *l = &p->l[k];
        const struct cachepol_node *prev = NULL;
        size_t count = 0, bytes = 0;
        for (const struct cachepol_node *n = l->head; n != NULL; n = n->next) {
            if (n->prev != prev)
                return bw_error(BW_ERANGE, "%s: %s list: link broken after %zu "
                                "entries", who, names[k], count);
            if (n->list != k)
                return bw_error(BW_ERANGE, "%s: %s list: an entry marked for "
                                "list %d", who, names[k], n->list);
            if (!frames_fit(k, n, p->frame))
                return bw_error(BW_ERANGE, "%s: %s list: an entry loaded in frame "
                                "%llu, used in %llu, in frame %llu", who, names[k],
                                (unsigned long long)n->loaded,
                                (unsigned long long)n->used,
                                (unsigned long long)p->frame);
            if (n->tick > p->tick || (prev != NULL && n->tick >= prev->tick))
                return bw_error(BW_ERANGE, "%s: %s list: tick %llu after %llu "
                                "(latest %llu): not newest first", who, names[k],
                                (unsigned long long)n->tick,
                                (unsigned long long)(prev ? prev->tick : 0),
                                (unsigned long long)p->tick);
            if (++count > l->count)
                return bw_error(BW_ERANGE, "%s: %s list longer than its count "
                                "%zu", who, names[k], l->count);
            bytes += n->size;
            prev = n;
        }
        if (prev != l->tail || count != l->count || bytes != l->bytes)
            return bw_error(BW_ERANGE, "%s: %s list holds %zu entries, %zu bytes; "
                            "recorded %zu, %zu", who, names[k], count, bytes,
                            l->count, l->bytes);
    }
    if (p->start > p->tick || p->prev_start + p->prev_len != p->start)
        return bw_error(BW_ERANGE, "%s: walk: frame starts at tick %llu, the previous "
                        "at %llu for %llu, latest tick %llu", who,
                        (unsigned long long)p->start, (unsigned long long)p->prev_start,
                        (unsigned long long)p->prev_len, (unsigned long long)p->tick);
    /* the eviction order: every unpinned entry once, segments in order */
    size_t seen = 0, total = cachepol_unpinned_count(p);
    int g = 0;
    for (const struct cachepol_node *n = cachepol_victim(p, NULL); n != NULL;
         n = cachepol_victim(p, n)) {
        int h = seg_of(p, n);
        if (h < g || ++seen > total)
            return bw_error(BW_ERANGE, "%s: eviction order: entry %zu in segment %d "
                            "after segment %d (%zu unpinned)", who, seen, h, g, total);
        g = h;
    }
    if (seen != total)
        return bw_error(BW_ERANGE, "%s: eviction order visits %zu of the %zu unpinned "
                        "entries", who, seen, total);
    return 0;
}
