/*
 * stats.h - the renderer's --stats CSV: its columns, defined once.
 *
 * STATS_COLUMNS is the schema: one X(ID, name, type, sum, format, meaning)
 * per column, in file order.  Everything else is generated from it: the
 * column enum (STAT_<ID>, the column's 0-based position), the fields of
 * struct stats_row (one typed field per column, so that writing a value is
 * `row.kernel_s = t`), the header line, the row format, the per-rank
 * summing rule and the Markdown documentation in README.md.  Scripts read
 * the file by column name (tools/csvcol.sh), never by position, so a column
 * can be added here (at the end) without touching them.
 *
 *   type    I64 (int64_t, printed "%" PRId64) or F64 (double, the format
 *           given: seconds with 6 decimals, MiB with 1)
 *   sum     how one row for the whole job is made from one row per rank:
 *           SUM (counts, bytes, rank-seconds), MAX (the slowest rank's frame
 *           time, the largest memory, the deepest level), NONE (keys: the
 *           first row's value is kept)
 *   meaning one line, no '|' (it goes into a Markdown table)
 *
 * The first 25 columns are the 24 of the original file with `pass` after
 * `rank`; later columns are appended, never inserted.
 */
#ifndef STATS_H
#define STATS_H

#include <inttypes.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#define STATS_FMT_I64 "%" PRId64

#define STATS_COLUMNS(X)                                                                    \
    X(FRAME, frame, I64, NONE, STATS_FMT_I64, "frame number, from 0")                       \
    X(RANK, rank, I64, NONE, STATS_FMT_I64, "MPI rank that wrote the row")                  \
    X(PASS, pass, I64, NONE, STATS_FMT_I64, "render pass within the frame, from 0")         \
    X(TILES, tiles, I64, SUM, STATS_FMT_I64, "tiles this rank rendered")                    \
    X(BRICKS_VISIBLE, bricks_visible, I64, SUM, STATS_FMT_I64,                              \
      "bricks left after frustum culling and empty skipping, summed over tiles")            \
    X(BRICKS_DRAWN, bricks_drawn, I64, SUM, STATS_FMT_I64,                                  \
      "bricks drawn (non-empty screen rectangle), summed over tiles")                       \
    X(DEV_HITS, dev_hits, I64, SUM, STATS_FMT_I64, "device cache hits")                     \
    X(DEV_MISSES, dev_misses, I64, SUM, STATS_FMT_I64, "device cache misses (uploads)")     \
    X(RAM_HITS, ram_hits, I64, SUM, STATS_FMT_I64, "RAM cache hits")                        \
    X(RAM_MISSES, ram_misses, I64, SUM, STATS_FMT_I64, "RAM cache misses")                  \
    X(REMOTE_GETS, remote_gets, I64, SUM, STATS_FMT_I64,                                    \
      "bricks fetched from another rank (MPI Get)")                                         \
    X(REMOTE_BYTES, remote_bytes, I64, SUM, STATS_FMT_I64, "bytes of those Gets")           \
    X(REMOTE_S, remote_s, F64, SUM, "%.6f", "seconds spent in those Gets")                  \
    X(DISK_READS, disk_reads, I64, SUM, STATS_FMT_I64,                                      \
      "bricks read from shard files by this rank: its own, its node's (--node-read), the coarse part") \
    X(DISK_BYTES, disk_bytes, I64, SUM, STATS_FMT_I64, "bytes of those reads")              \
    X(DISK_S, disk_s, F64, SUM, "%.6f", "seconds spent in those reads")                     \
    X(CULL_S, cull_s, F64, SUM, "%.6f", "seconds culling the octree")                       \
    X(FETCH_S, fetch_s, F64, SUM, "%.6f",                                                   \
      "seconds waiting for bricks not on the device (RAM, disk, remote)")                   \
    X(UPLOAD_S, upload_s, F64, SUM, "%.6f", "seconds uploading bricks to the device")       \
    X(KERNEL_S, kernel_s, F64, SUM, "%.6f",                                                 \
      "seconds drawing, less fetch and upload")                                             \
    X(READBACK_S, readback_s, F64, SUM, "%.6f", "seconds reading tiles back")               \
    X(WRITE_S, write_s, F64, SUM, "%.6f", "seconds writing tile files (PNG, EXR)")          \
    X(FRAME_S, frame_s, F64, MAX, "%.6f",                                                   \
      "wall-clock seconds of the frame on this rank")                                       \
    X(PEAK_RSS_MIB, peak_rss_mib, F64, MAX, "%.1f",                                         \
      "peak resident set size of the process so far (getrusage), MiB")                      \
    X(ANON_RSS_MIB, anon_rss_mib, F64, MAX, "%.1f",                                         \
      "anonymous resident memory (RssAnon) at the end of the frame, MiB")                   \
    X(LOD_COARSENED, lod_coarsened, I64, MAX, STATS_FMT_I64,                                \
      "bricks of the frame's cut coarsened to fit the budgets (the same on every rank)")    \
    X(LEVEL_CHANGES, level_changes, I64, MAX, STATS_FMT_I64,                                \
      "bricks whose refinement changed since the previous cut (first pass; every rank)")    \
    X(LEVELS, levels, I64, MAX, STATS_FMT_I64,                                              \
      "deepest octree level drawn in the pass (0 = the root)")                                          \
    X(BRICKS_FETCHED, bricks_fetched, I64, SUM, STATS_FMT_I64,                              \
      "bricks the fetcher delivered (RAM, disk or remote)")                                 \
    X(CORRUPT_BRICKS, corrupt_bricks, I64, SUM, STATS_FMT_I64,                              \
      "bricks whose checksum did not match")                                                \
    X(PREFETCH_BYTES, prefetch_bytes, I64, SUM, STATS_FMT_I64,                              \
      "bytes fetched ahead of need")                                                        \
    X(PREFETCH_USED_BYTES, prefetch_used_bytes, I64, SUM, STATS_FMT_I64,                    \
      "prefetched bytes that were then drawn")                                              \
    X(ANON_RSS_PEAK_MIB, anon_rss_peak_mib, F64, MAX, "%.1f",                               \
      "highest RssAnon sampled during the frame, MiB")                                     \
    X(DEVICE_HIT_BYTES, device_hit_bytes, I64, SUM, STATS_FMT_I64,                          \
      "store bytes of the bricks found on the device (dev_hits)")                        \
    X(RAM_HIT_BYTES, ram_hit_bytes, I64, SUM, STATS_FMT_I64,                                \
      "store bytes of the bricks found in the RAM cache (ram_hits)")                       \
    X(READAHEAD_BYTES, readahead_bytes, I64, SUM, STATS_FMT_I64,                            \
      "bytes of this rank's shards the readahead thread hinted to the kernel "              \
      "since the last row (--readahead)")                                                   \
    X(PAGE_HIT_BYTES, page_hit_bytes, I64, SUM, STATS_FMT_I64,                              \
      "of disk_bytes: bytes the page-cache budget had kept from an earlier read (--page-mem): " \
      "read from memory, not the disk")                                                    \
    X(DIRECT_BYTES, direct_bytes, I64, SUM, STATS_FMT_I64,                                  \
      "of disk_bytes: bytes read past the page cache (--direct-io)")                       \
    X(DIRECT_READS, direct_reads, I64, SUM, STATS_FMT_I64,                                  \
      "requests that read direct_bytes (a run of bricks adjacent in a shard file is one)")

enum stats_type { STATS_I64, STATS_F64 };
enum stats_sum { STATS_NONE, STATS_SUM, STATS_MAX };

/* STAT_FRAME = 0, STAT_RANK = 1, ... : a column's position in the file. */
enum stats_col {
#define STATS_X_ENUM(id, name, type, sum, fmt, meaning) STAT_##id,
    STATS_COLUMNS(STATS_X_ENUM)
#undef STATS_X_ENUM
    STATS_NCOLS
};

#define STATS_CTYPE_I64 int64_t
#define STATS_CTYPE_F64 double

/* One row: one field per column, named and typed as the column. */
struct stats_row {
#define STATS_X_FIELD(id, name, type, sum, fmt, meaning) STATS_CTYPE_##type name;
    STATS_COLUMNS(STATS_X_FIELD)
#undef STATS_X_FIELD
};

struct stats_column {
    const char *name;
    enum stats_type type;
    enum stats_sum sum;
    const char *format;      /* printf format of one value */
    const char *meaning;
    size_t offset;           /* of the field in struct stats_row */
};

/* A line of the file is at most this long with realistic values; the
 * format functions report a buffer that is too small, never truncate. */
#define STATS_LINE_MAX 2048

/* Column col (0 <= col < STATS_NCOLS); NULL when out of range. */
const struct stats_column *stats_column(int col);
/* The position of the column called name, or -1 when there is none. */
int stats_column_index(const char *name);

/* The value of column col of r.  col must be an I64 (resp. F64) column
 * (asserted: asking for the wrong type is a programming error). */
int64_t stats_get_i64(const struct stats_row *r, int col);
double stats_get_f64(const struct stats_row *r, int col);
void stats_set_i64(struct stats_row *r, int col, int64_t v);
void stats_set_f64(struct stats_row *r, int col, double v);
/* Any column as a double (I64 values converted). */
double stats_value(const struct stats_row *r, int col);

/* Writes the header line "frame,rank,...\n" into buf (NUL-terminated).
 * Returns its length, or -BW_ERANGE with a message when n is too small. */
int stats_format_header(char *buf, size_t n);
/* Writes the header line to f; 0, or -BW_EIO with a message. */
int stats_header(FILE *f);
/* Writes r as one CSV line, '\n' included, into buf (NUL-terminated).
 * Returns its length, or -BW_ERANGE with a message when n is too small
 * (buf then holds no partial line: buf[0] is NUL). */
int stats_format_row(const struct stats_row *r, char *buf, size_t n);

/* One row for the whole job from n rows (one per rank, same frame and
 * pass), column by column: SUM adds, MAX takes the largest, NONE keeps
 * rows[0]'s value.  out may not alias rows.  0, or -BW_EARG when n < 1. */
int stats_sum_ranks(const struct stats_row *rows, int n, struct stats_row *out);

/* Writes the column documentation as a Markdown table (column, type, over
 * ranks, meaning), one row per column in file order; README.md holds its
 * output.  0, or -BW_EIO with a message. */
int stats_write_doc(FILE *f);

#endif
