/*
 * test_fetch.c - the fetcher's damaged-brick path, without MPI or a device:
 * a payload whose CRC fails (read from the local store, or through the
 * remote callbacks, with and without the prefetch pipeline) is reported in
 * one stderr line, counted once, never read again, and stood in for by its
 * nearest intact ancestor (damaged ancestors skipped); a damaged root has
 * none; a failure that is not damage is passed on, not stood in for.
 * Prefetch by coherence: a prediction is read in order, counted, used, and
 * cancelled; it takes free budget only, and nothing while frames evict.
 * Owner readahead: exactly the planned bytes are hinted, each brick once,
 * a window ahead of the position; hinted access reads the same bytes.
 * Direct reads: every brick's bytes as the page cache gives them, with its
 * pages left out of the page cache; a tile's list read ahead on the
 * reader's threads, in order, the pipeline as deep as promised, a damaged
 * brick stood in for as without them; with the page-cache ledger, the
 * bricks it keeps through the page cache and the rest past it.
 *
 * The store: demo 48^3 in bricks of 16 (3 levels: 1, 8 and 64 bricks), the
 * root alone in coarse.bwd, the rest in 3 shards.
 */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "fetch.h"
#include "prep.h"
#include "pagekeep.h"
#include "readahead.h"
#include "reader.h"
#include "store.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

static char dir[256];

static int setup(void **state)
{
    (void)state;
    char tmp[] = "/tmp/bw_test_fetch_XXXXXX";
    if (!mkdtemp(tmp))
        return -1;
    snprintf(dir, sizeof dir, "%s/s", tmp);
    struct prep_opts o = {0};
    o.vol.synthetic = "demo:48";
    o.out = dir;
    o.brick = 16;
    o.shards = 3;
    o.replicated_max = 1;
    struct prep_result r;
    return prep_store(&o, &r) < 0 ? -1 : 0;
}

static int teardown(void **state)
{
    (void)state;
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf '%.*s'", (int)(strlen(dir) - 2), dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* Flips bit 3 of byte `at` of brick id's payload on disk (twice restores). */
static void flip(struct store *s, int64_t id, uint64_t at)
{
    const struct store_brick *b = store_brick(s, id);
    int fd = open(store_brick_file(s, id), O_RDWR);
    assert_true(fd >= 0);
    unsigned char c;
    assert_int_equal(pread(fd, &c, 1, (off_t)(b->offset + at)), 1);
    c ^= 8;
    assert_int_equal(pwrite(fd, &c, 1, (off_t)(b->offset + at)), 1);
    close(fd);
}

/* stderr into a file between begin and end; end returns its text
 * (malloc'ed). */
static int saved_fd = -1;
static char cap_path[300];

static void capture_begin(void)
{
    snprintf(cap_path, sizeof cap_path, "%s.stderr", dir);
    fflush(stderr);
    saved_fd = dup(2);
    int fd = open(cap_path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    assert_true(fd >= 0 && saved_fd >= 0);
    dup2(fd, 2);
    close(fd);
}

static char *capture_end(void)
{
    fflush(stderr);
    dup2(saved_fd, 2);
    close(saved_fd);
    FILE *f = fopen(cap_path, "r");
    assert_non_null(f);
    char *text = calloc(1, 8192);
    assert_non_null(text);
    size_t n = fread(text, 1, 8191, f);
    text[n] = '\0';
    fclose(f);
    return text;
}

static int count_lines(const char *t)
{
    int n = 0;
    for (; *t; t++)
        n += *t == '\n';
    return n;
}

/* The line fetch.h promises for brick id, up to the CRCs' source. */
static void expect_line(const char *text, struct store *s, int64_t id, const char *how,
                        const char *what)
{
    const struct store_brick *b = store_brick(s, id);
    char want[1024];
    snprintf(want, sizeof want, "[rank 0] corrupt brick %lld level %d (%d,%d,%d): %s offset %llu: "
             "expected CRC 0x%08x, got 0x", (long long)id, b->level, b->g[0], b->g[1], b->g[2],
             store_brick_file(s, id), (unsigned long long)b->offset, b->crc);
    const char *at = strstr(text, want);
    if (!at)
        fail_msg("no line starting '%s' in:\n%s", want, text);
    const char *eol = strchr(at, '\n');
    char tail[256];
    snprintf(tail, sizeof tail, " (%s); %s", how, what);
    assert_non_null(eol);
    assert_true((size_t)(eol - at) > strlen(tail));
    assert_memory_equal(eol - strlen(tail), tail, strlen(tail));
}

/* A finest brick in a shard whose parent lies in a shard too. */
static int64_t finest_brick(struct store *s, int k)
{
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    for (int64_t i = 0; i < lv->count; i++) {
        int64_t id = lv->first + i;
        if (store_brick(s, id)->shard >= 0 && k-- == 0)
            return id;
    }
    fail_msg("no finest brick %d", k);
    return -1;
}

static void test_local_damage_stands_in_from_ancestors(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    const struct oct_layout *lay = store_layout(s);
    assert_int_equal(lay->nlevels, 3);
    int64_t a = finest_brick(s, 5), b = finest_brick(s, 40);
    int64_t pa = oct_parent(lay, a), pb = oct_parent(lay, b);
    assert_true(pa != pb && store_brick(s, pa)->shard >= 0);
    assert_int_equal(oct_parent(lay, pa), 0);
    /* a and its parent damaged: a stands in from the root; b from its
     * parent */
    flip(s, a, 17);
    flip(s, pa, 3);
    flip(s, b, store_brick(s, b)->size - 1);
    struct fetcher *f = fetcher_create(s, 16u << 20, NULL);
    assert_non_null(f);
    struct brick_source src;
    fetcher_source(f, &src);
    assert_non_null(src.stand_in);
    int64_t anc = -5;

    capture_begin();
    const void *p = src.acquire(src.ctx, a);
    char *text = capture_end();
    assert_null(p);
    assert_int_equal(src.stand_in(src.ctx, a, &anc), 0);
    assert_int_equal(anc, 0);
    /* the parent was found damaged while looking, and reported first */
    assert_int_equal(count_lines(text), 2);
    expect_line(text, s, pa, "local read", "drawn from ancestor 0 level 0");
    expect_line(text, s, a, "local read", "drawn from ancestor 0 level 0");
    assert_true(strstr(text, "brick 0 level") == NULL);
    free(text);

    capture_begin();
    assert_null(src.acquire(src.ctx, b));
    text = capture_end();
    assert_int_equal(src.stand_in(src.ctx, b, &anc), 0);
    assert_int_equal(anc, pb);
    char what[64];
    snprintf(what, sizeof what, "drawn from ancestor %lld level 1", (long long)pb);
    assert_int_equal(count_lines(text), 1);
    expect_line(text, s, b, "local read", what);
    free(text);

    /* found once: asking again reads nothing and says nothing */
    struct fetch_stats st0, st1;
    fetcher_get_stats(f, &st0);
    assert_int_equal(st0.corrupt_bricks, 3);
    capture_begin();
    for (int k = 0; k < 3; k++) {
        assert_null(src.acquire(src.ctx, a));
        assert_null(src.acquire(src.ctx, b));
        assert_null(src.acquire(src.ctx, pa));
    }
    text = capture_end();
    assert_string_equal(text, "");
    free(text);
    fetcher_get_stats(f, &st1);
    assert_int_equal(st1.corrupt_bricks, 3);
    assert_int_equal(st1.local_reads, st0.local_reads);
    assert_int_equal(src.stand_in(src.ctx, pa, &anc), 0);
    assert_int_equal(anc, 0);
    /* the stand-ins themselves are there, intact */
    assert_non_null(src.acquire(src.ctx, pb));
    src.release(src.ctx, pb);
    /* an intact brick is not damaged: stand_in refuses it */
    int64_t ok = finest_brick(s, 20);
    assert_non_null(src.acquire(src.ctx, ok));
    src.release(src.ctx, ok);
    assert_int_equal(src.stand_in(src.ctx, ok, &anc), -BW_EIO);
    fetcher_destroy(f);
    flip(s, a, 17);
    flip(s, pa, 3);
    flip(s, b, store_brick(s, b)->size - 1);
    store_close(s);
}

/* Pages wholly inside brick id's bytes that are in the page cache
 * (mincore on a fresh mapping), and how many there are (*npages > 0: the
 * pages at its ends may hold a neighbour's bytes too, and are not
 * counted). */
static int resident_pages(struct store *s, int64_t id, int *npages)
{
    const struct store_brick *b = store_brick(s, id);
    uint64_t pg = (uint64_t)sysconf(_SC_PAGESIZE);
    int fd = open(store_brick_file(s, id), O_RDONLY);
    assert_true(fd >= 0);
    uint64_t lo = (b->offset + pg - 1) / pg * pg, hi = (b->offset + b->size) / pg * pg;
    assert_true(hi > lo);
    size_t len = (size_t)(hi - lo);
    void *m = mmap(NULL, len, PROT_READ, MAP_SHARED, fd, (off_t)lo);
    assert_true(m != MAP_FAILED);
    *npages = (int)(len / pg);
    unsigned char vec[64];
    assert_true(*npages <= 64);
    assert_int_equal(mincore(m, len, vec), 0);
    int n = 0;
    for (int i = 0; i < *npages; i++)
        n += vec[i] & 1;
    munmap(m, len);
    close(fd);
    return n;
}

/* Drops every page of the store's shard files from the page cache (after
 * writing back the ones a flip() left dirty). */
static void drop_shards(struct store *s)
{
    for (int k = 0; k < store_meta(s)->nshards; k++) {
        char p[300];
        snprintf(p, sizeof p, "%s/shard-%04d.bwd", dir, k);
        int fd = open(p, O_RDONLY);
        assert_true(fd >= 0);
        assert_int_equal(fsync(fd), 0);
        assert_int_equal(posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED), 0);
        close(fd);
    }
}

/* store_read_brick_direct: every sharded brick's bytes as store_read_brick
 * gives them, from unaligned offsets through an aligned bounce buffer;
 * a bounce buffer misaligned or too small is refused; the brick's pages
 * are not in the page cache after the read, both past it (O_DIRECT, where
 * the file system takes it) and through it with the pages dropped behind
 * (a store without store_set_direct, or a file system without O_DIRECT);
 * a plain read leaves them in. */
static void test_direct_reads(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    store_set_direct(s, 1);
    size_t bsz = store_direct_bounce_size(s);
    assert_int_equal(bsz % STORE_DIRECT_ALIGN, 0);
    unsigned char *bounce = aligned_alloc(STORE_DIRECT_ALIGN, bsz + STORE_DIRECT_ALIGN);
    size_t largest = 0;
    for (int64_t id = 0; id < store_layout(s)->nbricks; id++)
        largest = store_brick(s, id)->size > largest ? store_brick(s, id)->size : largest;
    unsigned char *got = malloc(largest), *want = malloc(largest);
    assert_non_null(bounce);
    assert_non_null(got);
    assert_non_null(want);
    int unaligned = 0, nsharded = 0;
    for (int64_t id = 0; id < store_layout(s)->nbricks; id++) {
        const struct store_brick *b = store_brick(s, id);
        assert_int_equal(store_read_brick(s, id, want, largest), 0);
        memset(got, 0xA5, largest);
        assert_int_equal(store_read_brick_direct(s, id, got, largest, bounce, bsz), 0);
        assert_memory_equal(got, want, b->size);
        unaligned += b->offset % STORE_DIRECT_ALIGN != 0;
        nsharded += b->shard >= 0;
    }
    assert_true(unaligned > 0 && nsharded > 20);
    int64_t id = -1;   /* a full-size one, with whole pages of its own */
    for (int k = 0; id < 0; k++)
        if (store_brick(s, finest_brick(s, k))->size >= 2 * (uint64_t)sysconf(_SC_PAGESIZE))
            id = finest_brick(s, k);
    assert_int_equal(store_read_brick_direct(s, id, got, largest, bounce + 8, bsz),
                     -BW_EARG);
    assert_int_equal(store_read_brick_direct(s, id, got, largest, bounce, 100), -BW_EARG);
    /* the page cache: dropped, read direct, read through it */
    char p[300];
    snprintf(p, sizeof p, "%s", store_brick_file(s, id));
    int dfd = open(p, O_RDONLY | O_DIRECT);
    int direct_ok = dfd >= 0;
    if (dfd >= 0)
        close(dfd);
    int npages = 0;
    for (int how = 0; how < 2; how++) {   /* past the page cache, then through it */
        store_set_direct(s, how == 0);
        drop_shards(s);
        assert_int_equal(resident_pages(s, id, &npages), 0);
        memset(got, 0xA5, largest);
        assert_int_equal(store_read_brick_direct(s, id, got, largest, bounce, bsz), 0);
        assert_int_equal(store_read_brick(s, id, want, largest), 0);
        assert_memory_equal(got, want, store_brick(s, id)->size);
        drop_shards(s);
        assert_int_equal(store_read_brick_direct(s, id, got, largest, bounce, bsz), 0);
        assert_int_equal(resident_pages(s, id, &npages), 0);
        assert_int_equal(store_read_brick(s, id, got, largest), 0);
        assert_int_equal(resident_pages(s, id, &npages), npages);
    }
    print_message("direct reads: O_DIRECT %s on %s\n", direct_ok ? "taken" : "refused (fallback)",
                  dir);
    free(bounce);
    free(got);
    free(want);
    store_close(s);
}

/* The tile's list read ahead on 2 reader threads, direct: each request
 * takes the run of bricks before it in its shard's file (the list walks
 * the files backwards), so the whole list is in flight at once in a few
 * requests; each acquire gets the store's bytes, every brick is read once
 * and counted as direct (no ledger), and a damaged brick in a run is
 * reported once and stood in for by its parent. */
static void test_reader_pipeline(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    int64_t ids[64], n = 0, bytes = 0;
    size_t largest = 0;
    for (int64_t i = lv->count - 1; i >= 0 && n < 64; i--)   /* against the file order */
        if (store_brick(s, lv->first + i)->shard >= 0) {
            const struct store_brick *b = store_brick(s, lv->first + i);
            ids[n++] = lv->first + i;
            bytes += (int64_t)b->size;
            largest = b->size > largest ? b->size : largest;
        }
    assert_true(n > 20);
    int64_t bad = ids[13], parent = oct_parent(lay, bad);
    flip(s, bad, 5);
    struct fetcher *f = fetcher_create(s, 16u << 20, NULL);
    assert_non_null(f);
    assert_int_equal(fetcher_set_direct(f, 2), 0);
    assert_true(fetcher_reads_itself(f, ids[0]));
    assert_false(fetcher_reads_itself(f, 0));   /* the root: replicated */
    struct brick_source src;
    fetcher_source(f, &src);
    struct fetch_stats st;
    src.prefetch(src.ctx, ids, n);
    fetcher_get_stats(f, &st);
    /* The finest level ends each shard's file, so a shard's bricks of the
     * list are one run of the file: READER_MAX_RUN bricks a request. */
    int per_shard[8] = {0}, runs = 0;
    assert_true(store_meta(s)->nshards <= 8);
    for (int64_t i = 0; i < n; i++)
        per_shard[store_brick(s, ids[i])->shard]++;
    for (int k = 0; k < 8; k++)
        runs += (per_shard[k] + READER_MAX_RUN - 1) / READER_MAX_RUN;
    assert_true(runs <= 8 && runs < n);
    assert_int_equal(st.direct_reads, runs);   /* all of the list in flight */
    assert_int_equal(st.local_reads, n);
    unsigned char *want = malloc(largest);
    assert_non_null(want);
    capture_begin();
    for (int64_t i = 0; i < n; i++) {
        const void *p = src.acquire(src.ctx, ids[i]);
        if (i == 0) {   /* one taken, one more started */
            fetcher_get_stats(f, &st);
            assert_int_equal(st.direct_reads, runs);   /* nothing left to start */
        }
        if (ids[i] == bad) {
            assert_null(p);
            continue;
        }
        assert_non_null(p);
        const struct store_brick *b = store_brick(s, ids[i]);
        assert_int_equal(store_read_brick(s, ids[i], want, b->size), 0);
        assert_memory_equal(p, want, b->size);
        src.release(src.ctx, ids[i]);
    }
    char *text = capture_end();
    int64_t anc = -5;
    assert_int_equal(src.stand_in(src.ctx, bad, &anc), 0);
    assert_int_equal(anc, parent);
    char what[64];
    snprintf(what, sizeof what, "drawn from ancestor %lld level 1", (long long)parent);
    assert_int_equal(count_lines(text), 1);
    expect_line(text, s, bad, "local read", what);
    free(text);
    fetcher_get_stats(f, &st);
    /* every brick of the list once, and the parent, read when standing in */
    int64_t all = bytes + (int64_t)store_brick(s, parent)->size;
    assert_int_equal(st.local_reads, n + 1);
    assert_int_equal(st.local_bytes, all);
    assert_int_equal(st.direct_bytes, all);
    assert_true(st.direct_reads < st.local_reads);
    assert_int_equal(st.corrupt_bricks, 1);
    fetcher_destroy(f);
    free(want);
    flip(s, bad, 5);
    store_close(s);
}

/* Bricks no two of which are neighbours in a shard's file (every other
 * one of each shard's finest bricks): no runs, so the pipeline's depth
 * shows: FETCH_AHEAD (8) requests start with the list, one more with each
 * acquire, each one brick. */
static void test_reader_pipeline_depth(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    const struct oct_level *lv = &store_layout(s)->level[store_layout(s)->nlevels - 1];
    int64_t ids[64], n = 0;
    int seen[8] = {0};
    for (int64_t i = 0; i < lv->count; i++) {
        int k = store_brick(s, lv->first + i)->shard;
        if (k >= 0 && seen[k]++ % 2 == 0)
            ids[n++] = lv->first + i;
    }
    assert_true(n > 12);
    struct fetcher *f = fetcher_create(s, 16u << 20, NULL);
    assert_non_null(f);
    assert_int_equal(fetcher_set_direct(f, 2), 0);
    struct brick_source src;
    fetcher_source(f, &src);
    struct fetch_stats st;
    src.prefetch(src.ctx, ids, n);
    fetcher_get_stats(f, &st);
    assert_int_equal(st.direct_reads, 8);
    assert_int_equal(st.local_reads, 8);
    for (int64_t i = 0; i < n; i++) {
        const void *p = src.acquire(src.ctx, ids[i]);
        assert_non_null(p);
        assert_int_equal(store_check_brick(s, ids[i], p), 0);
        src.release(src.ctx, ids[i]);
        fetcher_get_stats(f, &st);
        assert_int_equal(st.local_reads, i + 9 < n ? i + 9 : n);
    }
    assert_int_equal(st.direct_reads, n);
    fetcher_destroy(f);
    store_close(s);
}

/* The reader alone: its slots bound what is in flight, reads land whole,
 * through the page cache or past it. */
static void test_reader_slots(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    int64_t a = finest_brick(s, 3), b = finest_brick(s, 30), c = finest_brick(s, 50);
    for (int64_t id = 0; id < store_layout(s)->nbricks; id++)
        if (store_brick(s, id)->shard >= 0)
            assert_int_equal(store_open_shard(s, store_brick(s, id)->shard), 0);
    assert_null(reader_create(s, 0, 4, 0));
    assert_null(reader_create(s, 1, READER_MAX_SLOTS + 1, 0));
    struct reader *r = reader_create(s, 1, 2, 0);
    assert_non_null(r);
    size_t n = 0;   /* room for the largest brick */
    for (int64_t id = 0; id < store_layout(s)->nbricks; id++)
        n = store_brick(s, id)->size > n ? store_brick(s, id)->size : n;
    unsigned char *buf = malloc(3 * n), *want = malloc(n);
    assert_non_null(buf);
    assert_non_null(want);
    int ha = reader_start(r, a, buf, n, 0), hb = reader_start(r, b, buf + n, n, 1);
    assert_true(ha >= 0 && hb >= 0 && ha != hb);
    assert_int_equal(reader_start(r, c, buf + 2 * n, n, 1), -BW_ERANGE);
    assert_int_equal(reader_wait(r, hb), 0);
    assert_int_equal(reader_wait(r, hb), -BW_EARG);   /* given back */
    int hc = reader_start(r, c, buf + 2 * n, n, 1);
    assert_true(hc >= 0);
    assert_int_equal(reader_wait(r, ha), 0);
    assert_int_equal(reader_wait(r, hc), 0);
    int64_t got[3] = {a, b, c};
    for (int k = 0; k < 3; k++) {
        assert_int_equal(store_read_brick(s, got[k], want, n), 0);
        assert_memory_equal(buf + (size_t)k * n, want, store_brick(s, got[k])->size);
    }
    /* a damaged brick, either way: the CRC's failure and its message */
    flip(s, a, 9);
    for (int direct = 0; direct < 2; direct++) {
        ha = reader_start(r, a, buf, n, direct);
        assert_int_equal(reader_wait(r, ha), -BW_ECHECKSUM);
        assert_non_null(strstr(bw_errmsg(), "CRC"));
    }
    flip(s, a, 9);
    reader_destroy(r);
    free(buf);
    free(want);
    store_close(s);
}

/* Runs on the reader: three bricks that follow one another in a shard's
 * file in one request, the middle one damaged, and three that do not
 * (read one by one); each brick's own result and bytes. */
static void test_reader_runs(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    const struct oct_level *lv = &store_layout(s)->level[store_layout(s)->nlevels - 1];
    int64_t run[3], apart[3];
    int nr = 0, na = 0, seen1 = 0;
    for (int64_t i = 0; i < lv->count; i++) {
        const struct store_brick *b = store_brick(s, lv->first + i);
        if (b->shard == 0 && nr < 3)
            run[nr++] = lv->first + i;
        else if (b->shard == 1 && na < 3 && seen1++ % 2 == 0)   /* every other one */
            apart[na++] = lv->first + i;
    }
    assert_int_equal(nr, 3);
    assert_int_equal(na, 3);
    for (int k = 1; k < 3; k++)   /* not neighbours in the file */
        assert_true(store_brick(s, apart[k])->offset >
                    store_brick(s, apart[k - 1])->offset + store_brick(s, apart[k - 1])->size);
    size_t size[3], bytes = 0;
    for (int k = 0; k < 3; k++) {
        size[k] = (size_t)store_brick(s, run[k])->size;
        bytes += size[k];
        if (k > 0)
            assert_int_equal(store_brick(s, run[k])->offset,
                             store_brick(s, run[k - 1])->offset + size[k - 1]);
    }
    assert_int_equal(store_open_shard(s, 0), 0);
    assert_int_equal(store_open_shard(s, 1), 0);
    store_set_direct(s, 1);
    struct reader *r = reader_create(s, 1, 6, bytes);
    assert_non_null(r);
    size_t m = 0;
    for (int64_t id = 0; id < store_layout(s)->nbricks; id++)
        m = store_brick(s, id)->size > m ? store_brick(s, id)->size : m;
    unsigned char *buf = malloc(6 * m), *want = malloc(m);
    assert_non_null(buf);
    assert_non_null(want);
    void *bufs[6];
    size_t sizes[6];
    for (int k = 0; k < 6; k++) {
        bufs[k] = buf + (size_t)k * m;
        sizes[k] = m;
    }
    flip(s, run[1], 7);
    int h[6];
    assert_int_equal(reader_start_run(r, run, bufs, sizes, 3, 1, h), 0);
    assert_int_equal(reader_start_run(r, apart, bufs + 3, sizes + 3, 3, 1, h + 3), 0);
    assert_int_equal(reader_start_run(r, run, bufs, sizes, 1, 1, h), -BW_ERANGE);   /* full */
    assert_int_equal(reader_start_run(r, run, bufs, sizes, READER_MAX_RUN + 1, 1, h), -BW_EARG);
    for (int k = 0; k < 6; k++) {
        int64_t id = k < 3 ? run[k] : apart[k - 3];
        if (k == 1) {
            assert_int_equal(reader_wait(r, h[k]), -BW_ECHECKSUM);
            assert_non_null(strstr(bw_errmsg(), "CRC"));
            continue;
        }
        assert_int_equal(reader_wait(r, h[k]), 0);
        assert_int_equal(store_read_brick(s, id, want, m), 0);
        assert_memory_equal(bufs[k], want, store_brick(s, id)->size);
    }
    flip(s, run[1], 7);
    reader_destroy(r);
    free(buf);
    free(want);
    store_close(s);
}

/* Direct reads with the page-cache ledger, on demand: a RAM cache of one
 * brick, a ledger of 5, a walk over 20 full-size finest bricks (the store's
 * bricks are cropped at the volume's faces) twice.  The first frame reads
 * the 5 that fit through the page cache and 15 past it; the second finds
 * those 5 kept (page hits) and reads the other 15 past the page cache
 * again, and their pages are not in it. */
static void test_direct_with_ledger(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    int64_t ids[20];
    int n = 0;
    uint64_t size = 0;
    for (int64_t i = 0; i < lv->count; i++)
        size = store_brick(s, lv->first + i)->size > size ? store_brick(s, lv->first + i)->size
                                                           : size;
    for (int64_t i = 0; i < lv->count && n < 20; i++)
        if (store_brick(s, lv->first + i)->size == size)
            ids[n++] = lv->first + i;
    assert_int_equal(n, 20);
    struct fetcher *f = fetcher_create(s, (size_t)size, NULL);
    assert_non_null(f);
    assert_int_equal(fetcher_set_page_budget(f, 5 * (size_t)size), 0);
    assert_int_equal(fetcher_set_direct(f, 1), 0);
    struct brick_source src;
    fetcher_source(f, &src);
    struct fetch_stats a, b;
    drop_shards(s);
    for (int frame = 0; frame < 2; frame++) {
        fetcher_frame_begin(f);
        fetcher_get_stats(f, &a);
        for (int i = 0; i < n; i++) {
            assert_non_null(src.acquire(src.ctx, ids[i]));
            src.release(src.ctx, ids[i]);
        }
        fetcher_get_stats(f, &b);
        assert_int_equal(b.local_bytes - a.local_bytes, 20 * size);
        assert_int_equal(b.direct_bytes - a.direct_bytes, 15 * size);
        assert_int_equal(b.page_hit_bytes - a.page_hit_bytes, frame == 0 ? 0 : 5 * size);
    }
    for (int i = 0; i < 5; i++)
        assert_true(fetcher_has(f, ids[i]));
    for (int i = 5; i < 19; i++) {   /* the last may be in the RAM cache */
        int npages;
        assert_false(fetcher_has(f, ids[i]));
        assert_int_equal(resident_pages(s, ids[i], &npages), 0);
    }
    for (int i = 0; i < 5; i++) {
        int npages, in = resident_pages(s, ids[i], &npages);
        assert_int_equal(in, npages);
    }
    fetcher_destroy(f);
    store_close(s);
}

static void test_damaged_root_has_no_stand_in(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);   /* a damaged coarse brick does not stop the open */
    flip(s, 0, 100);
    store_close(s);
    assert_non_null(s = store_open(dir));
    const struct oct_layout *lay = store_layout(s);
    int64_t c = lay->level[1].first + 3;
    flip(s, c, 0);
    struct fetcher *f = fetcher_create(s, 16u << 20, NULL);
    struct brick_source src;
    fetcher_source(f, &src);
    int64_t anc = 5;
    capture_begin();
    assert_null(src.acquire(src.ctx, c));
    char *text = capture_end();
    assert_int_equal(src.stand_in(src.ctx, c, &anc), 0);
    assert_int_equal(anc, -1);
    assert_int_equal(src.stand_in(src.ctx, 0, &anc), 0);
    assert_int_equal(anc, -1);
    assert_int_equal(count_lines(text), 2);
    expect_line(text, s, 0, "local read", "no intact ancestor: drawn empty");
    expect_line(text, s, c, "local read", "no intact ancestor: drawn empty");
    assert_non_null(strstr(text, "/coarse.bwd offset "));
    free(text);
    struct fetch_stats st;
    fetcher_get_stats(f, &st);
    assert_int_equal(st.corrupt_bricks, 2);
    fetcher_destroy(f);
    flip(s, c, 0);
    flip(s, 0, 100);
    store_close(s);
}

/* ---- the remote side: shard 1 is another rank's, its bytes copied from
 * the mapped file (a Get), or failing with fail_code ---- */
struct fake { struct store *s; int fail_code; int gets; };

static int fake_owns(void *ctx, int shard) { (void)ctx; return shard != 1; }

static int fake_start(void *ctx, int64_t id, void *buf, size_t n)
{
    struct fake *fk = ctx;
    const struct store_brick *b = store_brick(fk->s, id);
    const void *base;
    size_t len;
    if (fk->fail_code)
        return bw_error(fk->fail_code, "fake Get of brick %lld failed", (long long)id);
    assert_int_equal(store_map_shard(fk->s, b->shard, &base, &len), 0);
    assert_true(b->offset + n <= len);
    memcpy(buf, (const char *)base + b->offset, n);
    fk->gets++;
    return 0;
}

static int fake_wait(void *ctx, int handle) { (void)ctx; return handle >= 0 ? 0 : -BW_EMPI; }

static void test_remote_damage(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    struct store *raw = store_open(dir);
    assert_non_null(s);
    assert_non_null(raw);
    const struct oct_layout *lay = store_layout(s);
    /* two remote (shard 1) finest bricks with intact parents */
    int64_t ids[2], n = 0;
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    for (int64_t i = 0; i < lv->count && n < 2; i++) {
        int64_t id = lv->first + i;
        if (store_brick(s, id)->shard == 1 && (n == 0 || oct_parent(lay, id) != oct_parent(lay, ids[0])))
            ids[n++] = id;
    }
    assert_int_equal(n, 2);
    flip(s, ids[0], 9);
    flip(s, ids[1], 1000);
    struct fake fk = {raw, 0, 0};
    struct fetch_remote rem = {.ctx = &fk, .owns_shard = fake_owns, .start = fake_start,
                               .wait = fake_wait};
    struct fetcher *f = fetcher_create(s, 16u << 20, &rem);
    struct brick_source src;
    fetcher_source(f, &src);
    char what[2][64];
    for (int k = 0; k < 2; k++)
        snprintf(what[k], sizeof what[k], "drawn from ancestor %lld level 1",
                 (long long)oct_parent(lay, ids[k]));
    /* ids[0] through the prefetch pipeline, ids[1] by acquire alone */
    capture_begin();
    src.prefetch(src.ctx, ids, 1);
    assert_null(src.acquire(src.ctx, ids[0]));
    assert_null(src.acquire(src.ctx, ids[1]));
    char *text = capture_end();
    assert_int_equal(count_lines(text), 2);
    expect_line(text, s, ids[0], "MPI Get", what[0]);
    expect_line(text, s, ids[1], "MPI Get", what[1]);
    free(text);
    int64_t anc;
    for (int k = 0; k < 2; k++) {
        assert_int_equal(src.stand_in(src.ctx, ids[k], &anc), 0);
        assert_int_equal(anc, oct_parent(lay, ids[k]));
    }
    /* prefetching a known damaged brick starts no Get */
    int gets = fk.gets;
    src.prefetch(src.ctx, ids, 2);
    assert_null(src.acquire(src.ctx, ids[0]));
    assert_int_equal(fk.gets, gets);
    struct fetch_stats st;
    fetcher_get_stats(f, &st);
    assert_int_equal(st.corrupt_bricks, 2);
    /* a Get that fails is an error, not damage */
    fk.fail_code = BW_EMPI;
    int64_t other = -1;
    for (int64_t i = 0; i < lv->count; i++) {
        int64_t id = lv->first + i;
        if (store_brick(s, id)->shard == 1 && id != ids[0] && id != ids[1]) {
            other = id;
            break;
        }
    }
    assert_null(src.acquire(src.ctx, other));
    assert_int_equal(src.stand_in(src.ctx, other, &anc), -BW_EMPI);
    assert_non_null(strstr(bw_errmsg(), "fake Get"));
    fetcher_get_stats(f, &st);
    assert_int_equal(st.corrupt_bricks, 2);
    fetcher_destroy(f);
    flip(s, ids[0], 9);
    flip(s, ids[1], 1000);
    store_close(raw);
    store_close(s);
}

/* Prefetch by coherence (fetch.h): the prediction is read in its order into
 * the RAM cache, counted as prefetched and, once acquired, as used; a
 * cancelled prediction fetches nothing more; prefetch takes free budget
 * only, evicts nothing, stops while frames evict, and the budget holds. */
static int64_t hook_ids[64];
static int hook_n;

static void hook(void *ctx, int64_t id)
{
    (void)ctx;
    if (hook_n < 64)
        hook_ids[hook_n] = id;
    hook_n++;
}

static void test_prefetch_and_cancel(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    assert_int_equal(lv->count, 64);
    int64_t ids[64];
    for (int i = 0; i < 64; i++)
        ids[i] = lv->first + 63 - i;   /* not store order */
    struct fetcher *f = fetcher_create(s, 16u << 20, NULL);
    assert_non_null(f);
    struct brick_source src;
    fetcher_set_prefetch_per_poll(f, 2);   /* before fetcher_source: the poll hook */
    fetcher_source(f, &src);
    assert_non_null(src.poll);
    hook_n = 0;
    fetcher_set_prefetch_hook(f, hook, NULL);
    assert_int_equal(fetcher_predict(f, ids, 64), 0);
    assert_int_equal(fetcher_predict_left(f), 64);
    assert_int_equal(fetcher_prefetch(f, 5), 5);
    assert_int_equal(hook_n, 5);
    for (int i = 0; i < 5; i++)
        assert_int_equal(hook_ids[i], ids[i]);
    /* the poll hook fetches per_poll bricks */
    src.poll(src.ctx);
    assert_int_equal(hook_n, 7);
    assert_int_equal(hook_ids[6], ids[6]);
    /* a view change: nothing of the old prediction after it */
    fetcher_predict_cancel(f);
    assert_int_equal(fetcher_predict_left(f), 0);
    assert_int_equal(fetcher_prefetch(f, INT64_MAX), 0);
    src.poll(src.ctx);
    assert_int_equal(hook_n, 7);
    struct fetch_stats st;
    fetcher_get_stats(f, &st);
    uint64_t bytes = 0;
    for (int i = 0; i < 7; i++)
        bytes += store_brick(s, ids[i])->size;
    assert_int_equal(st.prefetch_bricks, 7);
    assert_int_equal(st.prefetch_bytes, bytes);
    assert_int_equal(st.local_bytes, bytes);       /* a source of its own too */
    assert_int_equal(st.ram_misses, 0);
    /* the prefetched ones are hits, counted as used; the 8th is a miss */
    uint64_t used = 0;
    for (int i = 0; i < 8; i++) {
        const void *p = src.acquire(src.ctx, ids[i]);
        assert_non_null(p);
        src.release(src.ctx, ids[i]);
        if (i < 7)
            used += store_brick(s, ids[i])->size;
    }
    fetcher_get_stats(f, &st);
    assert_int_equal(st.ram_hits, 7);
    assert_int_equal(st.ram_misses, 1);
    assert_int_equal(st.prefetch_used_bytes, used);
    /* used once: acquiring again adds no used bytes */
    assert_non_null(src.acquire(src.ctx, ids[0]));
    src.release(src.ctx, ids[0]);
    fetcher_get_stats(f, &st);
    assert_int_equal(st.prefetch_used_bytes, used);
    fetcher_destroy(f);
    store_close(s);
}

static void test_prefetch_spares_the_frames_bricks(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    /* ten finest bricks of one size: a budget of four */
    int64_t ids[10];
    int n = 0;
    uint64_t size = store_brick(s, lv->first)->size;
    for (int64_t i = 0; i < lv->count && n < 10; i++)
        if (store_brick(s, lv->first + i)->size == size)
            ids[n++] = lv->first + i;
    assert_int_equal(n, 10);
    struct fetcher *f = fetcher_create(s, 4 * (size_t)size, NULL);
    assert_non_null(f);
    struct brick_source src;
    fetcher_source(f, &src);
    hook_n = 0;
    fetcher_set_prefetch_hook(f, hook, NULL);
    fetcher_frame_begin(f);
    for (int i = 0; i < 2; i++) {   /* half the budget used */
        assert_non_null(src.acquire(src.ctx, ids[i]));
        src.release(src.ctx, ids[i]);
    }
    /* free room for two: two are prefetched, the rest waits */
    assert_int_equal(fetcher_predict(f, ids + 4, 4), 0);
    assert_int_equal(fetcher_prefetch(f, INT64_MAX), 2);
    assert_int_equal(fetcher_predict_left(f), 2);
    /* a full cache: nothing is evicted for a prefetch, in any later frame */
    for (int k = 0; k < 3; k++) {
        fetcher_frame_begin(f);
        assert_int_equal(fetcher_prefetch(f, INT64_MAX), 0);
    }
    assert_int_equal(hook_n, 2);
    struct fetch_stats st;
    fetcher_get_stats(f, &st);
    assert_int_equal(st.prefetch_bytes, 2 * size);
    for (int i = 0; i < 2; i++) {   /* still there: hits */
        assert_non_null(src.acquire(src.ctx, ids[4 + i]));
        src.release(src.ctx, ids[4 + i]);
    }
    fetcher_get_stats(f, &st);
    assert_int_equal(st.ram_hits, 2);
    assert_int_equal(st.prefetch_used_bytes, 2 * size);
    /* a frame whose reads evict (its bricks exceed the budget) prefetches
     * nothing, in it and in the next frame, even with free room */
    fetcher_frame_begin(f);
    for (int i = 6; i < 10; i++) {
        assert_non_null(src.acquire(src.ctx, ids[i]));
        src.release(src.ctx, ids[i]);
    }
    fetcher_get_stats(f, &st);
    assert_true(st.ram_peak <= 4 * size);
    fetcher_predict_cancel(f);
    assert_int_equal(fetcher_predict(f, ids, 2), 0);
    fetcher_frame_begin(f);   /* the evicting frame was the one before */
    assert_int_equal(fetcher_prefetch(f, INT64_MAX), 0);
    assert_int_equal(fetcher_predict_left(f), 2);
    fetcher_destroy(f);
    store_close(s);
}

/* The store with its shards open, and a plan of its 64 finest bricks out
 * of id order (37 i mod 64) at pos i/64; cum[i] = the bytes of plan
 * entries [0, i). */
static struct store *open_plan64(int64_t ids[64], float pos[64], int64_t cum[65])
{
    struct store *s = store_open(dir);
    assert_non_null(s);
    for (int k = 0; k < store_meta(s)->nshards; k++)
        assert_int_equal(store_open_shard(s, k), 0);
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[lay->nlevels - 1];
    cum[0] = 0;
    for (int i = 0; i < 64; i++) {
        ids[i] = lv->first + (i * 37) % 64;
        pos[i] = (float)i / 64.0f;
        cum[i + 1] = cum[i] + (int64_t)store_brick(s, ids[i])->size;
    }
    return s;
}

/* Owner readahead: a plan over the local shards hints every planned brick
 * (the window is larger than this store), each shard's bricks in merged
 * runs; an empty plan is fine; off plans nothing. */
static void test_readahead(void **state)
{
    (void)state;
    int64_t ids[64], cum[65];
    float pos[64];
    struct store *s = open_plan64(ids, pos, cum);
    uint64_t sum = (uint64_t)cum[64];
    struct fetcher *f = fetcher_create(s, 16u << 20, NULL);
    assert_non_null(f);
    struct brick_source src;
    fetcher_source(f, &src);
    assert_null(src.poll);                 /* nothing to poll for */
    assert_int_equal(fetcher_readahead(f, ids, pos, 64, 64), 0);
    struct fetch_stats st;
    fetcher_get_stats(f, &st);
    assert_int_equal(st.readahead_bytes, 0);   /* off */
    fetcher_set_readahead(f, 1);
    fetcher_source(f, &src);
    assert_non_null(src.poll);
    assert_int_equal(fetcher_readahead(f, ids, pos, 0, 0), 0);
    assert_int_equal(fetcher_readahead(f, ids, pos, 64, 64), 0);
    fetcher_readahead_sync(f);
    fetcher_get_stats(f, &st);
    /* the window (1 GiB) holds the whole plan: every planned byte, and no
     * byte between planned bricks */
    assert_int_equal(st.readahead_bytes, sum);
    /* hinted once: polls add nothing */
    for (int i = 0; i < 64; i++)
        src.poll(src.ctx);
    fetcher_readahead_sync(f);
    fetcher_get_stats(f, &st);
    assert_int_equal(st.readahead_bytes, sum);
    fetcher_destroy(f);
    store_close(s);
}

/* The bytes of entries [0, e) of a plan in pos order, e the window's end
 * at position t/64 (readahead.c's rule; pos[i] = i/64, so the first entry
 * past the position is t + 1). */
static int64_t window_bytes(const int64_t *cum, int n, int t, int64_t window)
{
    int lo = t + 1 < n ? t + 1 : n, e = lo;
    while (e < n && cum[e + 1] <= cum[lo] + window)
        e++;
    return cum[e];
}

/* The hint thread: a window of 8 bricks moves with the ticks, a brick
 * listed twice is hinted once, a plan without own bricks is hinted whole,
 * and a new plan starts again from its beginning. */
static void test_readahead_window(void **state)
{
    (void)state;
    int64_t ids[128], cum[65];
    float pos[128];
    struct store *s = open_plan64(ids, pos, cum);
    for (int i = 0; i < 64; i++) {
        ids[64 + i] = ids[i];          /* again, later: hinted at pos[i] only */
        pos[64 + i] = 0.5f + pos[i] / 2;
    }
    int64_t window = 8 * (int64_t)store_brick(s, ids[0])->size;
    struct readahead *ra = readahead_create(s, window, 1);
    assert_non_null(ra);
    assert_int_equal(readahead_plan(ra, ids, pos, 128, 64), 0);
    readahead_sync(ra);
    int64_t want = window_bytes(cum, 64, 0, window);
    assert_true(want < cum[64]);
    assert_int_equal((int64_t)readahead_bytes(ra), want);
    for (int t = 1; t <= 64; t++) {
        readahead_tick(ra);
        if (t % 16 == 0) {
            readahead_sync(ra);
            assert_int_equal((int64_t)readahead_bytes(ra), window_bytes(cum, 64, t, window));
        }
    }
    assert_int_equal((int64_t)readahead_bytes(ra), cum[64]);
    /* a new plan, no own bricks: all of it at once */
    assert_int_equal(readahead_plan(ra, ids, pos, 64, 0), 0);
    readahead_sync(ra);
    assert_int_equal((int64_t)readahead_bytes(ra), 2 * cum[64]);
    /* an empty plan hints nothing */
    assert_int_equal(readahead_plan(ra, ids, pos, 0, 64), 0);
    readahead_tick(ra);
    readahead_sync(ra);
    assert_int_equal((int64_t)readahead_bytes(ra), 2 * cum[64]);
    readahead_destroy(ra);
    store_close(s);
}

/* Hinted access (no kernel read-around, reads by pread) reads every brick
 * with its CRC intact, mapped or not. */
static void test_hinted_reads(void **state)
{
    (void)state;
    struct store *s = store_open(dir);
    assert_non_null(s);
    store_set_hinted(s, 1);
    const void *base;
    size_t len;
    assert_int_equal(store_map_shard(s, 0, &base, &len), 0);
    const struct oct_layout *lay = store_layout(s);
    static unsigned char buf[1 << 16];
    for (int64_t id = 0; id < lay->nbricks; id++) {
        const struct store_brick *b = store_brick(s, id);
        assert_true(b->size <= sizeof buf);
        assert_int_equal(store_read_brick(s, id, buf, sizeof buf), 0);
        if (b->shard == 0)
            assert_memory_equal(buf, (const unsigned char *)base + b->offset, b->size);
    }
    store_set_hinted(s, 0);
    store_close(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_local_damage_stands_in_from_ancestors),
        cmocka_unit_test(test_damaged_root_has_no_stand_in),
        cmocka_unit_test(test_direct_reads),
        cmocka_unit_test(test_reader_pipeline),
        cmocka_unit_test(test_reader_pipeline_depth),
        cmocka_unit_test(test_reader_runs),
        cmocka_unit_test(test_reader_slots),
        cmocka_unit_test(test_direct_with_ledger),
        cmocka_unit_test(test_remote_damage),
        cmocka_unit_test(test_prefetch_and_cancel),
        cmocka_unit_test(test_prefetch_spares_the_frames_bricks),
        cmocka_unit_test(test_readahead),
        cmocka_unit_test(test_readahead_window),
        cmocka_unit_test(test_hinted_reads),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
