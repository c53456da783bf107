/* fuzz_store - libFuzzer harness for the brick store reader (src/store.c:
 * store_open's index validation, the coarse and shard headers, brick reads).
 *
 * Input: one flags byte, then segments, each a little-endian u16 length and
 * that many bytes: index.bwi, coarse.bwd, shard-0000.bwd .. shard-0003.bwd
 * (a segment the input lacks is a file the store lacks).  A coarse or shard
 * segment of 64 bytes or more is its header, then the file's payload from
 * byte 4096 on (the harness writes the zeros between), so inputs stay small.
 *
 * So that mutations reach the fields behind the checksums, the harness
 * recomputes them as the writer would, unless a flags bit says to keep the
 * input's: shard headers' 'file bytes' and CRC (bit 3 keeps), each brick
 * entry's payload CRC when the payload lies in a file (bit 4), the index's
 * 'file bytes' (bit 2), body CRC (bit 1) and header CRC (bit 0).
 *
 * A store that opens is read through: every brick (up to 4096) by
 * store_read_brick, compared with the replicated payload or the mapped
 * shard. */
#include "fuzz_common.h"
#include "bw.h"
#include "crc32c.h"
#include "store.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NSEG 6                  /* index, coarse, 4 shards */
#define INDEX_HEADER 160
#define LEVEL_ENTRY 64
#define BRICK_ENTRY 72           /* versions 2 and 3; 64 in version 1 */
#define SHARD_HEADER 64
#define PAYLOAD_BASE 4096
#define MAX_BRICKS_READ 4096

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void put32(unsigned char *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (unsigned char)(v >> (8 * i));
}

static void put64(unsigned char *p, uint64_t v)
{
    for (int i = 0; i < 8; i++)
        p[i] = (unsigned char)(v >> (8 * i));
}

static uint32_t get32(const unsigned char *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 |
           (uint32_t)p[3] << 24;
}

static uint64_t get64(const unsigned char *p)
{
    return (uint64_t)get32(p) | (uint64_t)get32(p + 4) << 32;
}

struct file {
    unsigned char *b;
    size_t n;
    int present;
};

static const char *seg_name(int k, char buf[32])
{
    if (k == 0)
        return "store/index.bwi";
    if (k == 1)
        return "store/coarse.bwd";
    snprintf(buf, 32, "store/shard-%04d.bwd", k - 2);
    return buf;
}

/* A coarse/shard segment as its file: header, zeros to 4096, payload. */
static void expand(const uint8_t *seg, size_t n, int flags, struct file *f)
{
    f->present = 1;
    f->n = n < SHARD_HEADER ? n : PAYLOAD_BASE + (n - SHARD_HEADER);
    f->b = calloc(f->n ? f->n : 1, 1);
    FUZZ_CHECK(f->b != NULL, "out of memory");
    if (n < SHARD_HEADER) {
        memcpy(f->b, seg, n);
        return;
    }
    memcpy(f->b, seg, SHARD_HEADER);
    memcpy(f->b + PAYLOAD_BASE, seg + SHARD_HEADER, n - SHARD_HEADER);
    if (!(flags & 8)) {
        put64(f->b + 40, f->n);
        put32(f->b + 60, crc32c(0, f->b, 60));
    }
}

/* The writer's checksums over the index (see the file comment). */
static void fix_index(struct file *ix, const struct file *files, int flags)
{
    unsigned char *b = ix->b;
    if (ix->n < INDEX_HEADER)
        return;
    if (!(flags & 16)) {
        uint64_t nlevels = get32(b + 24), nbricks = get64(b + 32);
        size_t room = ix->n - INDEX_HEADER, entry = get32(b + 8) == 1 ? 64 : BRICK_ENTRY;
        if (nlevels <= room / LEVEL_ENTRY) {
            size_t at = INDEX_HEADER + (size_t)nlevels * LEVEL_ENTRY;
            for (uint64_t i = 0; i < nbricks && ix->n - at >= entry;
                 i++, at += entry) {
                unsigned char *e = b + at;
                int32_t shard = (int32_t)get32(e + 44);
                uint64_t off = get64(e + 48), sz = get32(e + 56);
                const struct file *f = shard == -1 ? &files[1]
                                       : shard >= 0 && shard < NSEG - 2
                                       ? &files[2 + shard] : NULL;
                if (f && f->present && off <= f->n && sz <= f->n - off)
                    put32(e + 60, crc32c(0, f->b + off, (size_t)sz));
            }
        }
    }
    if (!(flags & 4))
        put64(b + 144, ix->n);
    if (!(flags & 2))
        put32(b + 152, crc32c(0, b + INDEX_HEADER, ix->n - INDEX_HEADER));
    if (!(flags & 1))
        put32(b + 156, crc32c(0, b, 156));
}

static void read_through(struct store *s)
{
    const struct oct_layout *lay = store_layout(s);
    const struct store_meta *m = store_meta(s);
    double lo, hi;

    FUZZ_CHECK(lay->nlevels >= 1 && lay->nbricks >= 1, "store: empty layout");
    FUZZ_CHECK(m->nshards >= 1 && m->nreplicated >= 1 &&
               m->nreplicated <= lay->nlevels, "store: bad shard/level counts");
    FUZZ_CHECK(store_json(s) != NULL, "store: no JSON");
    store_value_range(s, &lo, &hi);
    for (int64_t id = 0; id < lay->nbricks && id < MAX_BRICKS_READ; id++) {
        const struct store_brick *b = store_brick(s, id);
        const void *rep = store_replicated_payload(s, id);
        unsigned char *buf;
        int rc;

        FUZZ_CHECK(b != NULL, "store: brick missing");
        FUZZ_CHECK((b->shard == STORE_REPLICATED) == (rep != NULL),
                   "store: replicated payload mismatch");
        /* A shard's header check bounds the brick by the file, so the
         * buffer is sized only after it. */
        if (b->shard != STORE_REPLICATED && store_open_shard(s, b->shard) < 0)
            continue;
        buf = malloc(b->size ? (size_t)b->size : 1);
        FUZZ_CHECK(buf != NULL, "out of memory");
        rc = store_read_brick(s, id, buf, (size_t)b->size);
        if (rc == 0 && rep)
            FUZZ_CHECK(memcmp(buf, rep, (size_t)b->size) == 0,
                       "store: replicated read differs from the payload");
        if (rc == 0 && !rep) {
            const void *base;
            size_t len;
            if (store_map_shard(s, b->shard, &base, &len) == 0) {
                FUZZ_CHECK(b->offset <= len && b->size <= len - b->offset,
                           "store: brick outside its mapped shard");
                FUZZ_CHECK(memcmp(buf, (const unsigned char *)base + b->offset,
                                  (size_t)b->size) == 0,
                           "store: read differs from the mapped shard");
            }
        }
        free(buf);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct file files[NSEG];
    size_t pos = 1;
    int flags = size > 0 ? data[0] : 0;
    char name[32];
    struct store *s;

    memset(files, 0, sizeof files);
    for (int k = 0; k < NSEG && pos + 2 <= size; k++) {
        size_t n = (size_t)data[pos] | (size_t)data[pos + 1] << 8;
        pos += 2;
        if (n > size - pos)
            n = size - pos;
        if (k == 0) {
            files[0].present = 1;
            files[0].n = n;
            files[0].b = malloc(n ? n : 1);
            FUZZ_CHECK(files[0].b != NULL, "out of memory");
            memcpy(files[0].b, data + pos, n);
        } else {
            expand(data + pos, n, flags, &files[k]);
        }
        pos += n;
    }
    fix_index(&files[0], files, flags);
    for (int k = 0; k < NSEG; k++) {
        if (files[k].present)
            fuzz_write(seg_name(k, name), files[k].b, files[k].n);
        else
            fuzz_remove(seg_name(k, name));
        free(files[k].b);
    }
    bw_errclear();
    s = store_open(fuzz_path("store"));
    if (s == NULL) {
        FUZZ_CHECK(bw_errmsg()[0] != '\0', "store_open failed without a message");
        return 0;
    }
    read_through(s);
    store_close(s);
    return 0;
}
