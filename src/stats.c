/*
 * stats.c - the --stats CSV columns: the table generated from STATS_COLUMNS,
 * the header and row formats, summing over ranks, and the documentation.
 *
 * Every value lives in its named field of struct stats_row; the table
 * records each field's offset and type, so the generic code below reaches a
 * column by position without a switch over the columns.
 */
#include "stats.h"

#include <assert.h>
#include <stdarg.h>
#include <string.h>

#include "bw.h"

static const struct stats_column columns[STATS_NCOLS] = {
#define X_ROW(id, name, type, sum, fmt, meaning) \
    {#name, STATS_##type, STATS_##sum, fmt, meaning, offsetof(struct stats_row, name)},
    STATS_COLUMNS(X_ROW)
#undef X_ROW
};

const struct stats_column *stats_column(int col)
{
    return col >= 0 && col < STATS_NCOLS ? &columns[col] : NULL;
}

int stats_column_index(const char *name)
{
    if (!name)
        return -1;
    for (int c = 0; c < STATS_NCOLS; c++)
        if (strcmp(columns[c].name, name) == 0)
            return c;
    return -1;
}

static const void *field(const struct stats_row *r, int col)
{
    return (const char *)r + columns[col].offset;
}

static void *field_mut(struct stats_row *r, int col)
{
    return (char *)r + columns[col].offset;
}

int64_t stats_get_i64(const struct stats_row *r, int col)
{
    assert(col >= 0 && col < STATS_NCOLS && columns[col].type == STATS_I64);
    int64_t v;
    memcpy(&v, field(r, col), sizeof v);
    return v;
}

double stats_get_f64(const struct stats_row *r, int col)
{
    assert(col >= 0 && col < STATS_NCOLS && columns[col].type == STATS_F64);
    double v;
    memcpy(&v, field(r, col), sizeof v);
    return v;
}

void stats_set_i64(struct stats_row *r, int col, int64_t v)
{
    assert(col >= 0 && col < STATS_NCOLS && columns[col].type == STATS_I64);
    memcpy(field_mut(r, col), &v, sizeof v);
}

void stats_set_f64(struct stats_row *r, int col, double v)
{
    assert(col >= 0 && col < STATS_NCOLS && columns[col].type == STATS_F64);
    memcpy(field_mut(r, col), &v, sizeof v);
}

double stats_value(const struct stats_row *r, int col)
{
    assert(col >= 0 && col < STATS_NCOLS);
    return columns[col].type == STATS_I64 ? (double)stats_get_i64(r, col)
                                          : stats_get_f64(r, col);
}

/* Appends to buf[*len..n); on overflow returns -1 and leaves *len alone. */
static int append(char *buf, size_t n, size_t *len, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int append(char *buf, size_t n, size_t *len, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(buf + *len, n - *len, fmt, ap);
    va_end(ap);
    if (k < 0 || (size_t)k >= n - *len)
        return -1;
    *len += (size_t)k;
    return 0;
}

int stats_format_header(char *buf, size_t n)
{
    size_t len = 0;
    if (!buf || n == 0)
        return bw_error(BW_ERANGE, "stats: header: no buffer (%zu bytes)", n);
    buf[0] = '\0';
    for (int c = 0; c < STATS_NCOLS; c++)
        if (append(buf, n, &len, "%s%s", c ? "," : "", columns[c].name) < 0 ||
            (c == STATS_NCOLS - 1 && append(buf, n, &len, "\n") < 0)) {
            buf[0] = '\0';
            return bw_error(BW_ERANGE, "stats: header: buffer of %zu bytes too small", n);
        }
    return (int)len;
}

int stats_header(FILE *f)
{
    char line[STATS_LINE_MAX];
    int len = stats_format_header(line, sizeof line);
    if (len < 0)
        return len;
    if (fwrite(line, 1, (size_t)len, f) != (size_t)len)
        return bw_error(BW_EIO, "stats: header: write failed");
    return 0;
}

/* The format strings come from the table, so -Wformat cannot see them; the
 * table test checks each format against its column's type. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wformat-nonliteral"
static int append_value(char *buf, size_t n, size_t *len, const struct stats_row *r, int col)
{
    char v[512];
    int k = columns[col].type == STATS_I64
                ? snprintf(v, sizeof v, columns[col].format, stats_get_i64(r, col))
                : snprintf(v, sizeof v, columns[col].format, stats_get_f64(r, col));
    if (k < 0 || (size_t)k >= sizeof v)
        return -1;
    return append(buf, n, len, "%s%s", col ? "," : "", v);
}
#pragma GCC diagnostic pop

int stats_format_row(const struct stats_row *r, char *buf, size_t n)
{
    size_t len = 0;
    if (!buf || n == 0)
        return bw_error(BW_ERANGE, "stats: row: no buffer (%zu bytes)", n);
    buf[0] = '\0';
    for (int c = 0; c < STATS_NCOLS; c++)
        if (append_value(buf, n, &len, r, c) < 0) {
            buf[0] = '\0';
            return bw_error(BW_ERANGE, "stats: row: buffer of %zu bytes too small at column '%s'",
                            n, columns[c].name);
        }
    if (append(buf, n, &len, "\n") < 0) {
        buf[0] = '\0';
        return bw_error(BW_ERANGE, "stats: row: buffer of %zu bytes too small", n);
    }
    return (int)len;
}

int stats_sum_ranks(const struct stats_row *rows, int n, struct stats_row *out)
{
    if (!rows || !out || n < 1)
        return bw_error(BW_EARG, "stats: sum over ranks: %d rows", n);
    *out = rows[0];
    for (int c = 0; c < STATS_NCOLS; c++) {
        if (columns[c].sum == STATS_NONE)
            continue;
        int is_max = columns[c].sum == STATS_MAX;
        if (columns[c].type == STATS_I64) {
            int64_t acc = stats_get_i64(&rows[0], c);
            for (int i = 1; i < n; i++) {
                int64_t v = stats_get_i64(&rows[i], c);
                acc = is_max ? (v > acc ? v : acc) : acc + v;
            }
            stats_set_i64(out, c, acc);
        } else {
            double acc = stats_get_f64(&rows[0], c);
            for (int i = 1; i < n; i++) {
                double v = stats_get_f64(&rows[i], c);
                acc = is_max ? (v > acc ? v : acc) : acc + v;
            }
            stats_set_f64(out, c, acc);
        }
    }
    return 0;
}

int stats_write_doc(FILE *f)
{
    static const char *const sum_word[] = {[STATS_NONE] = "key", [STATS_SUM] = "sum",
                                           [STATS_MAX] = "max"};
    int bad = fputs("| column | type | over ranks | meaning |\n"
                    "|---|---|---|---|\n", f) < 0;
    for (int c = 0; c < STATS_NCOLS && !bad; c++)
        bad = fprintf(f, "| `%s` | %s | %s | %s |\n", columns[c].name,
                      columns[c].type == STATS_I64 ? "int" : "real", sum_word[columns[c].sum],
                      columns[c].meaning) < 0;
    if (bad || fflush(f) != 0)
        return bw_error(BW_EIO, "stats: documentation: write failed");
    return 0;
}
