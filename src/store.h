/*
 * store.h - the on-disk brick store: one index, one replicated part, shards.
 *
 * A store is a directory:
 *   STORE/index.bwi        header, level table, brick table, JSON metadata.
 *                          Small; replicated on every node.
 *   STORE/coarse.bwd       payload of the coarsest levels (a few MB), loaded
 *                          whole by every rank.
 *   STORE/shard-NNNN.bwd   payload of the other levels, S files; bricks of each
 *                          level are dealt to shards round-robin along a
 *                          Morton curve, so any region draws on all shards.
 * Every file starts with magic, version, sizes, the store's 16-byte uuid and a
 * CRC32C of its header; the index also carries a CRC32C of its body and every
 * brick entry a CRC32C of its payload.  All integers little-endian.
 *
 * A brick payload is its voxels, x fastest, then y, then z, in the stored
 * type (u8, u16 little-endian, or rgba8: four bytes r, g, b, a a voxel); see
 * octree.h for which voxels.
 *
 * Colour (rgba8) stores: the scalar that the TF classifies is computed from
 * the colour at render time -- luminance, Rec. 709 weights
 * Y = 0.2126 r + 0.7152 g + 0.0722 b (0..255), or one channel
 * (store_set_scalar).  Each brick keeps the exact min/max of every channel
 * and [floor, ceil] of its voxels' luminance, so empty-space skipping works
 * on whichever scalar is chosen.  The value mapping is the identity 0..255.
 *
 * No data (version 3): a grey u16 store whose JSON metadata has
 *   "no_data": {"stored": 0, "voxels": N}
 * reserves stored value 0 for voxels without data (NaN in a float input:
 * N of them); valid voxels are stored 1..65535, and the value mapping's
 * map_lo is the (never drawn) value of stored 0, one step below the valid
 * minimum.  Coarser levels average only the valid voxels under a coarse
 * one (0 where there are none); a brick's vmin is 0 when it holds no data.
 * The renderer's TF table makes stored 0 fully transparent
 * (tf_table_build_nodata), so a sample interpolated between a valid voxel
 * and no data is classified as it would be were the no-data voxel a valid
 * one at that transparent value.
 *
 * Versions: 3 (this one) is 2 with the no-data metadata; 2 has 72-byte
 * brick entries (the channel ranges); version-1 stores (64-byte entries,
 * grey only) and version 2 still open read-only.
 *
 * Writing is atomic: everything is written into STORE.tmp.PID/, fsynced, and
 * renamed to STORE only when complete.
 */
#ifndef STORE_H
#define STORE_H

#include "bw.h"
#include "octree.h"

#include <stdint.h>
#include <stddef.h>

#define STORE_VERSION 3
#define STORE_VERSION_MIN 1  /* oldest version store_open() reads */
#define STORE_REPLICATED (-1)     /* shard number of the replicated part */
#define STORE_REPLICATED_MAX (4u << 20)  /* default budget of coarse.bwd */

struct store_meta {
    int64_t dims[3];
    double spacing[3];
    int brick;
    enum bw_type type;          /* stored: BW_U8, BW_U16 or BW_RGBA8 */
    enum bw_type input_type;    /* what the input held */
    /* Value mapping: input = map_lo + stored / stored_max * (map_hi - map_lo),
     * stored_max = 255 (u8, rgba8) or 65535.  Identity for u8/u16/rgb(a)
     * input: 0..255/65535. */
    double map_lo, map_hi;
    int nshards;
    int nreplicated;            /* levels 0..nreplicated-1 live in coarse.bwd */
    uint8_t uuid[16];
    int nodata;                 /* stored 0 is no data (u16 only; see above) */
    int64_t nodata_voxels;      /* input voxels without data (NaN) */
    /* Which axes coarser levels halve (octree.h): OCT_HALVE_NARROW (0) for
     * every new store; a reader reports OCT_HALVE_ALL for a store made
     * before that rule whose level table shows it (anisotropic spacing);
     * the writer takes it only so tests can make such a store. */
    enum oct_policy policy;
};

struct store_brick {
    int32_t level;
    int32_t g[3];
    float box_lo[3], box_hi[3]; /* data box, world units */
    uint16_t vmin, vmax;        /* exact stored-value range of the payload; for
                                   rgba8, of the scalar store_set_scalar() chose
                                   (luminance: [floor, ceil] of its range) */
    uint8_t cmin[4], cmax[4];   /* rgba8: exact range of r, g, b, a; grey: 0 */
    uint16_t lmin, lmax;        /* rgba8: the luminance range as stored */
    int32_t shard;              /* 0..S-1, or STORE_REPLICATED */
    uint64_t offset;            /* byte offset in its file */
    uint64_t size;              /* payload bytes */
    uint32_t crc;               /* CRC32C of the payload */
};

struct store;

/* Opens the store directory dir: reads and validates the index, loads the
 * replicated part whole (its header checked; a brick's CRC is checked when
 * it is read, so a damaged replicated brick is reported by
 * store_read_brick() and does not stop the store opening).  Shard files are opened
 * lazily on first access, at dir/shard-NNNN.bwd unless store_set_shard_path()
 * said otherwise.  Returns NULL with the error recorded (naming the file and
 * field) on any problem. */
struct store *store_open(const char *dir);
void store_close(struct store *s);

const struct store_meta *store_meta(const struct store *s);
const struct oct_layout *store_layout(const struct store *s);
/* The JSON metadata text (provenance, spacing, value mapping). */
const char *store_json(const struct store *s);
const struct store_brick *store_brick(const struct store *s, int64_t id);
const char *store_dir(const struct store *s);

/* The scalar a colour store's TF classifies (--opacity-from). */
enum store_scalar { STORE_LUMINANCE = 0, STORE_R, STORE_G, STORE_B, STORE_A };
/* Parses "luminance", "r", "g", "b", "a"; 0 or -BW_EARG (no message). */
int store_scalar_parse(const char *name, enum store_scalar *c);
const char *store_scalar_name(enum store_scalar c);
/* The weights w with scalar = w . (r, g, b, a), in stored units (0..255). */
void store_scalar_weights(enum store_scalar c, float w[4]);
/* Luminance of one rgba8 voxel times 10000, exactly (integer weights
 * 2126, 7152, 722). */
uint32_t store_luminance_e4(const uint8_t rgba[4]);
/* Makes every brick's vmin/vmax the range of scalar c (rgba8 stores; the
 * default is luminance).  On a grey store only STORE_LUMINANCE (its value)
 * is accepted: -BW_EARG naming the store, its type and c otherwise. */
int store_set_scalar(struct store *s, enum store_scalar c);
enum store_scalar store_get_scalar(const struct store *s);

/* Maps a stored value to input units. */
double store_to_input(const struct store *s, double stored);
/* Maps an input-unit value to stored units (not clamped, not rounded). */
double store_from_input(const struct store *s, double input);

/* Exact value range of the finest level (from the bricks' min/max), in
 * input units; in a store with no data, of the valid values (a brick's
 * vmin 0 counts as 1, the valid minimum, so it is exact when no --range
 * was given at prep). */
void store_value_range(const struct store *s, double *lo, double *hi);

/* Overrides where shard k is opened from (before it is first used). */
int store_set_shard_path(struct store *s, int shard, const char *path);
/* Opens and validates shard k now (header, uuid, size). 0 or -BW_E*. */
int store_open_shard(struct store *s, int shard);
/* Maps shard k read-only and returns its base and length (the whole file,
 * header included, so brick offsets index it directly).  The mapping lives
 * until store_close(). */
int store_map_shard(struct store *s, int shard, const void **base, size_t *len);
/* Payload of a replicated brick, in memory (NULL for a sharded brick); its
 * CRC is not checked here. */
const void *store_replicated_payload(const struct store *s, int64_t id);
/* Path of the file that holds brick id (coarse.bwd or its shard, as
 * store_set_shard_path() left it); valid until that path changes or
 * store_close().  NULL for no such brick or no memory. */
const char *store_brick_file(struct store *s, int64_t id);

/* Reads brick id's payload into buf (bufsize >= size) from wherever it lives
 * and checks its CRC.  0, -BW_EIO, or -BW_ECHECKSUM with the message
 * "FILE: offset O: brick ID (level L at X,Y,Z): CRC 0xACTUAL, index says
 * 0xEXPECTED". */
int store_read_brick(struct store *s, int64_t id, void *buf, size_t bufsize);
/* Checks a payload against brick id's CRC: 0 or -BW_ECHECKSUM (the message
 * as store_read_brick's). */
int store_check_brick(const struct store *s, int64_t id, const void *buf);
/* Direct reads (O_DIRECT): the disk's bytes land in the caller's memory
 * without passing through the page cache, so they cost the kernel no page
 * allocation, reclaim or copy.  On this machine buffered reads of a
 * streaming frame cost about a CPU-second of system time a GB
 * (perf/RESULTS.md, out of core: direct reads).  Reads are aligned to
 * STORE_DIRECT_ALIGN bytes, so they go through `bounce` (aligned to it,
 * at least store_direct_bounce_size() bytes) and are copied into buf.
 * Otherwise as store_read_brick, whose path is taken for a replicated
 * brick (in memory); a shard whose file refused O_DIRECT (tmpfs), a read
 * the file system refuses (EINVAL) or a store without store_set_direct()
 * reads through the page cache and drops the brick's pages behind it
 * (store_drop_brick), so that the page cache holds what it would have.  The
 * shard must be open (store_open_shard): then this only reads the store's
 * tables, so threads may call it at once with bounce buffers of their
 * own. */
#define STORE_DIRECT_ALIGN 4096
int store_read_brick_direct(struct store *s, int64_t id, void *buf, size_t bufsize,
                            void *bounce, size_t bounce_size);
/* Bytes a bounce buffer needs for any sharded brick of s (a multiple of
 * STORE_DIRECT_ALIGN, as aligned_alloc wants). */
size_t store_direct_bounce_size(const struct store *s);
/* A run of bricks read past the page cache in one request, where they can
 * be: ids[0..n) sharded bricks of one shard, each at the offset in its
 * file where the one before ends, into bufs[i] (room for brick ids[i]'s
 * bytes).  This disk serves large direct requests at twice the rate of
 * one brick's: 4 MiB ones at 1.3-1.6 GB/s where 512 KiB ones got 0.6-0.9
 * (perf/RESULTS.md, out of core: runs of bricks).  bounce (aligned) needs
 * store_direct_run_bounce_size() of the run's bytes.  Then each brick's
 * CRC is checked, and done(ctx, i, rc) is called once for each brick, in
 * order, with store_read_brick_direct's result for it (its message
 * recorded on this thread while done runs).  Bricks that are not such a
 * run, or a file system that refuses, are read one by one as
 * store_read_brick_direct reads them.  Thread safe as that one. */
void store_read_run_direct(struct store *s, const int64_t *ids, int n, void *const *bufs,
                           void *bounce, size_t bounce_size,
                           void (*done)(void *ctx, int i, int rc), void *ctx);
/* Bytes a bounce buffer needs for runs of up to run_bytes bytes and for
 * any single brick (a multiple of STORE_DIRECT_ALIGN). */
size_t store_direct_run_bounce_size(const struct store *s, size_t run_bytes);
/* On: shard files are also opened for direct reads (now and when opened
 * later), and the kernel's readahead is off on their buffered reads
 * (POSIX_FADV_RANDOM, as store_set_hinted does, but not on their
 * mappings): a brick read through the page cache beside direct reads is
 * one the caller means to keep there, and costs its own bytes only, not a
 * read-around that the caller does not account for.  Off: no new direct
 * opens, and the buffered reads as store_set_hinted leaves them. */
void store_set_direct(struct store *s, int on);
/* Asks the kernel to drop the page-cache pages of sharded brick id's bytes
 * from its open shard file (posix_fadvise DONTNEED: clean pages nobody maps
 * go at once; mapped ones stay).  For the page-cache ledger (pagekeep.h).
 * A replicated brick, a shard not open here, or a failure of the advice
 * does nothing: the pages then stay for the kernel to reclaim. */
void store_drop_brick(struct store *s, int64_t id);
/* Hinted access, for a reader that says what it will read (store_advise,
 * readahead.h): on, the kernel's own readahead is off on the shards --
 * POSIX_FADV_RANDOM on their files, MADV_RANDOM on their mappings (now and
 * when opened or mapped later) -- so a brick read or faulted in costs the
 * disk its own bytes and no more.  Off (the default) restores the
 * kernel's heuristics, whose read-around (8 MiB a fault on this machine)
 * read a frame larger than the page cache twice (perf/RESULTS.md, out of
 * core).  With it on, a page nobody hinted is faulted in 4 KiB at a time:
 * turn it on only with a readahead plan. */
void store_set_hinted(struct store *s, int on);
/* Readahead: asks the kernel to read bricks ids[0..n) of the shards open
 * in this process into the page cache now (posix_fadvise WILLNEED on the
 * shard file, which its mapping shares), their byte ranges sorted and
 * merged into runs (only adjacent bricks joined: reading a gap would cost a
 * disk-bound frame its bytes), so the disk sees large reads instead of
 * page faults one at a time.
 * Replicated bricks and shards not open here are skipped.  Returns the
 * bytes hinted (the runs' lengths); hints are only hints: a failing one is
 * no error, and without memory for the sort nothing is hinted (0). */
int64_t store_advise(struct store *s, const int64_t *ids, int64_t n);

/* ---- writing (used by brickwall-prep) ---- */

struct store_writer;

/* Plans a store for meta (dims, spacing, brick, type, mapping, nshards) and
 * creates dir.tmp.PID with all files sized.  Levels are replicated from the
 * root while their running total stays <= replicated_max bytes (level 0
 * always).  Fails (NULL, message) if dir exists and !force, or on I/O. */
struct store_writer *store_writer_create(const char *dir,
                                         const struct store_meta *meta,
                                         size_t replicated_max, int force);
const struct oct_layout *store_writer_layout(const struct store_writer *w);
/* The meta the writer was created with. */
const struct store_meta *store_writer_meta(const struct store_writer *w);
/* The planned entry of brick id (shard, offset, size; range and CRC once
 * done). */
const struct store_brick *store_writer_brick(const struct store_writer *w,
                                             int64_t id);
/* Total payload bytes of the store. */
uint64_t store_writer_bytes(const struct store_writer *w);
/* Writes n bytes at byte offset off within brick id's payload.  Writes are
 * queued to a writer thread (at most 16 MiB waiting); a failure is reported
 * by a later put or by the commit. */
int store_writer_put(struct store_writer *w, int64_t id, uint64_t off,
                     const void *data, size_t n);
/* The same, taking ownership of data (malloc'ed; freed whatever happens). */
int store_writer_put_owned(struct store_writer *w, int64_t id, uint64_t off,
                           void *data, size_t n);
/* Starts writing back what was written so far (asynchronously, where the
 * system can); the commit's fsync then has less to wait for. */
void store_writer_writeback(struct store_writer *w);
/* Records an rgba8 brick's channel ranges (before its brick_done). */
void store_writer_brick_channels(struct store_writer *w, int64_t id,
                                 const uint8_t cmin[4], const uint8_t cmax[4]);
/* Records brick id's value range and payload CRC. */
void store_writer_brick_done(struct store_writer *w, int64_t id, uint16_t vmin,
                             uint16_t vmax, uint32_t crc);
/* Makes the commit give up (-BW_EIO, no store) when *flag is non-zero just
 * before the rename: a signal that arrives while the files are synced still
 * leaves no store.  flag may be NULL. */
void store_writer_set_cancel(struct store_writer *w, const volatile int *flag);
/* Writes the index with json, fsyncs every file and the directory, renames
 * into place.  Frees w whether or not it succeeds (on failure the temporary
 * directory is removed). */
int store_writer_commit(struct store_writer *w, const char *json);
/* Removes the temporary directory and frees w.  Accepts NULL. */
void store_writer_abort(struct store_writer *w);

#endif
