/* test_stats.c - the --stats CSV schema: names and order, the row format
 * read back, summing over ranks by each column's rule, lookup by name, the
 * documentation (and that README.md holds it).  The expected names and rules
 * are written out here, not taken from the table under test. */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bw.h"
#include "stats.h"

/* The original 24 columns with pass after rank, then the appended ones. */
static const char *const want_names[] = {
    "frame", "rank", "pass", "tiles", "bricks_visible", "bricks_drawn", "dev_hits",
    "dev_misses", "ram_hits", "ram_misses", "remote_gets", "remote_bytes", "remote_s",
    "disk_reads", "disk_bytes", "disk_s", "cull_s", "fetch_s", "upload_s", "kernel_s",
    "readback_s", "write_s", "frame_s", "peak_rss_mib", "anon_rss_mib",
    "lod_coarsened", "level_changes", "levels", "bricks_fetched", "corrupt_bricks",
    "prefetch_bytes", "prefetch_used_bytes", "anon_rss_peak_mib", "device_hit_bytes",
    "ram_hit_bytes", "readahead_bytes", "page_hit_bytes",
    "direct_bytes", "direct_reads",
};
#define NWANT ((int)(sizeof want_names / sizeof want_names[0]))

static const char *const key_names[] = {"frame", "rank", "pass"};
static const char *const max_names[] = {"frame_s", "peak_rss_mib", "anon_rss_mib", "levels",
                                        "lod_coarsened", "level_changes",
                                        "anon_rss_peak_mib"};
static const char *const real_names[] = {
    "remote_s", "disk_s", "cull_s", "fetch_s", "upload_s", "kernel_s", "readback_s",
    "write_s", "frame_s", "peak_rss_mib", "anon_rss_mib", "anon_rss_peak_mib"};

static int in_list(const char *name, const char *const *list, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (strcmp(name, list[i]) == 0)
            return 1;
    return 0;
}
#define IN(name, list) in_list(name, list, sizeof list / sizeof list[0])

static int decimals_of(const char *name)
{
    return strstr(name, "_mib") ? 1 : 6;
}

static void test_header_names(void **state)
{
    (void)state;
    assert_int_equal(STATS_NCOLS, NWANT);
    char want[STATS_LINE_MAX] = "";
    for (int c = 0; c < NWANT; c++) {
        strcat(want, c ? "," : "");
        strcat(want, want_names[c]);
    }
    strcat(want, "\n");
    char buf[STATS_LINE_MAX];
    int len = stats_format_header(buf, sizeof buf);
    assert_int_equal(len, (int)strlen(want));
    assert_string_equal(buf, want);

    /* the same line through a FILE */
    FILE *f = tmpfile();
    assert_non_null(f);
    assert_int_equal(stats_header(f), 0);
    rewind(f);
    char got[STATS_LINE_MAX];
    assert_non_null(fgets(got, sizeof got, f));
    assert_string_equal(got, want);
    assert_int_equal(fgetc(f), EOF);
    fclose(f);

    /* one byte short (no room for the NUL): refused, nothing partial */
    bw_errclear();
    assert_int_equal(stats_format_header(buf, strlen(want)), -BW_ERANGE);
    assert_string_equal(buf, "");
    assert_non_null(strstr(bw_errmsg(), "too small"));
    assert_int_equal(stats_format_header(buf, strlen(want) + 1), (int)strlen(want));
}

/* Each column's enum name, lower-cased, is its CSV name. */
static void test_table(void **state)
{
    (void)state;
    static const char *const ids[] = {
#define ID_NAME(id, name, type, sum, fmt, meaning) #id,
        STATS_COLUMNS(ID_NAME)
#undef ID_NAME
    };
    assert_int_equal((int)(sizeof ids / sizeof ids[0]), STATS_NCOLS);
    assert_null(stats_column(-1));
    assert_null(stats_column(STATS_NCOLS));
    for (int c = 0; c < STATS_NCOLS; c++) {
        const struct stats_column *col = stats_column(c);
        assert_non_null(col);
        assert_string_equal(col->name, want_names[c]);
        char lower[64];
        size_t k = 0;
        for (; ids[c][k] && k + 1 < sizeof lower; k++)
            lower[k] = (char)tolower((unsigned char)ids[c][k]);
        lower[k] = '\0';
        if (strcmp(lower, col->name) != 0)
            fail_msg("column %d: enum STAT_%s but name '%s'", c, ids[c], col->name);
        for (const char *p = col->name; *p; p++)
            if (!(islower((unsigned char)*p) || isdigit((unsigned char)*p) || *p == '_'))
                fail_msg("column '%s': character '%c' in the name", col->name, *p);
        for (int d = 0; d < c; d++)
            if (strcmp(stats_column(d)->name, col->name) == 0)
                fail_msg("columns %d and %d are both '%s'", d, c, col->name);
        if (!col->meaning[0] || strpbrk(col->meaning, "|\n"))
            fail_msg("column '%s': meaning '%s' empty or not one table cell", col->name,
                     col->meaning);
        /* type, rule and format as this file expects them */
        int real = IN(col->name, real_names);
        assert_int_equal(col->type, real ? STATS_F64 : STATS_I64);
        enum stats_sum rule = IN(col->name, key_names)   ? STATS_NONE
                              : IN(col->name, max_names) ? STATS_MAX
                                                         : STATS_SUM;
        if (col->sum != rule)
            fail_msg("column '%s': rule %d, wanted %d", col->name, col->sum, rule);
        if (real) {
            char f[8];
            snprintf(f, sizeof f, "%%.%df", decimals_of(col->name));
            assert_string_equal(col->format, f);
        } else {
            assert_string_equal(col->format, "%" PRId64);
        }
    }
}

/* The named fields and access by position reach the same storage. */
static void test_fields(void **state)
{
    (void)state;
    struct stats_row r;
    memset(&r, 0, sizeof r);
    r.frame = 7;
    r.pass = 2;
    r.remote_bytes = (int64_t)1 << 40;
    r.kernel_s = 0.125;
    r.anon_rss_peak_mib = 99.5;
    assert_int_equal(stats_get_i64(&r, STAT_FRAME), 7);
    assert_int_equal(stats_get_i64(&r, STAT_PASS), 2);
    assert_int_equal(stats_get_i64(&r, STAT_REMOTE_BYTES), (int64_t)1 << 40);
    assert_true(stats_get_f64(&r, STAT_KERNEL_S) == 0.125);
    assert_true(stats_get_f64(&r, STAT_ANON_RSS_PEAK_MIB) == 99.5);
    assert_true(stats_value(&r, STAT_REMOTE_BYTES) == 1099511627776.0);
    stats_set_f64(&r, STAT_FRAME_S, 3.25);
    stats_set_i64(&r, STAT_LEVELS, 4);
    assert_true(r.frame_s == 3.25);
    assert_int_equal(r.levels, 4);
    /* the columns tile the struct: no two share a field */
    for (int c = 0; c < STATS_NCOLS; c++)
        for (int d = 0; d < c; d++)
            assert_int_not_equal(stats_column(c)->offset, stats_column(d)->offset);
    assert_int_equal(stats_column_index("frame"), STAT_FRAME);
    assert_int_equal(stats_column_index("anon_rss_peak_mib"), STAT_ANON_RSS_PEAK_MIB);
}

/* Distinct values per column: ints past 2^32 and negative ones, reals with
 * as many decimals as the column prints. */
static void fill(struct stats_row *r, int seed)
{
    for (int c = 0; c < STATS_NCOLS; c++) {
        if (stats_column(c)->type == STATS_I64)
            stats_set_i64(r, c, (c % 5 == 4 ? -1 : 1) * ((int64_t)(c + 1) * 5000000011LL + seed));
        else if (decimals_of(stats_column(c)->name) == 1)
            stats_set_f64(r, c, (c + 1) * 10.5 + seed);
        else
            stats_set_f64(r, c, (c + 1) * 0.001953 + seed);
    }
}

static void test_row_round_trip(void **state)
{
    (void)state;
    struct stats_row r;
    fill(&r, 3);
    char line[STATS_LINE_MAX];
    int len = stats_format_row(&r, line, sizeof line);
    assert_int_equal(len, (int)strlen(line));
    assert_true(len > 0 && line[len - 1] == '\n');
    line[len - 1] = '\0';
    int c = 0;
    char *save = NULL;
    for (char *tok = strtok_r(line, ",", &save); tok; tok = strtok_r(NULL, ",", &save), c++) {
        assert_true(c < STATS_NCOLS);
        char *end;
        if (stats_column(c)->type == STATS_I64) {
            long long v = strtoll(tok, &end, 10);
            if (*end || v != stats_get_i64(&r, c))
                fail_msg("column '%s': '%s', wanted %" PRId64, want_names[c], tok,
                         stats_get_i64(&r, c));
        } else {
            double v = strtod(tok, &end);
            int dec = decimals_of(want_names[c]);
            const char *dot = strchr(tok, '.');
            if (*end || !dot || (int)strlen(dot + 1) != dec ||
                fabs(v - stats_get_f64(&r, c)) > 0.5 * pow(10, -dec) * (1 + 1e-9))
                fail_msg("column '%s': '%s', wanted %.9f", want_names[c], tok,
                         stats_get_f64(&r, c));
        }
    }
    assert_int_equal(c, STATS_NCOLS);

    /* an all-zero row, exactly */
    struct stats_row z;
    memset(&z, 0, sizeof z);
    assert_true(stats_format_row(&z, line, sizeof line) > 0);
    assert_string_equal(line, "0,0,0,0,0,0,0,0,0,0,0,0,0.000000,0,0,0.000000,0.000000,"
                              "0.000000,0.000000,0.000000,0.000000,0.000000,0.000000,0.0,0.0,"
                              "0,0,0,0,0,0,0,0.0,0,0,0,0,0,0\n");
    /* too small: refused with the column named, no partial line */
    bw_errclear();
    assert_int_equal(stats_format_row(&z, line, 8), -BW_ERANGE);
    assert_string_equal(line, "");
    assert_non_null(strstr(bw_errmsg(), "'bricks_visible'"));
    assert_int_equal(stats_format_row(&z, line, 0), -BW_ERANGE);
}

static void test_sum_ranks(void **state)
{
    (void)state;
    /* per column k: rank 0 has 2k, rank 1 7k, rank 2 3k, so the first, the
     * largest and the sum (12k) all differ */
    struct stats_row rows[3], out;
    const double mult[3] = {2, 7, 3};
    for (int i = 0; i < 3; i++)
        for (int c = 0; c < STATS_NCOLS; c++) {
            double k = c + 1;
            if (stats_column(c)->type == STATS_I64)
                stats_set_i64(&rows[i], c, (int64_t)(mult[i] * k) * 1000000000LL);
            else
                stats_set_f64(&rows[i], c, mult[i] * k * 0.25);
        }
    memset(&out, 0xff, sizeof out);
    assert_int_equal(stats_sum_ranks(rows, 3, &out), 0);
    for (int c = 0; c < STATS_NCOLS; c++) {
        const char *name = want_names[c];
        double k = c + 1, f = IN(name, real_names) ? 0.25 : 1e9;
        double want = IN(name, key_names) ? 2 * k * f : IN(name, max_names) ? 7 * k * f : 12 * k * f;
        if (stats_value(&out, c) != want)
            fail_msg("column '%s': %.17g over 3 ranks, wanted %.17g", name,
                     stats_value(&out, c), want);
    }
    /* one rank: the row itself */
    assert_int_equal(stats_sum_ranks(&rows[1], 1, &out), 0);
    assert_memory_equal(&out, &rows[1], sizeof out);
    /* no rows */
    assert_int_equal(stats_sum_ranks(rows, 0, &out), -BW_EARG);
    assert_int_equal(stats_sum_ranks(NULL, 3, &out), -BW_EARG);
}

static void test_column_index(void **state)
{
    (void)state;
    for (int c = 0; c < NWANT; c++)
        if (stats_column_index(want_names[c]) != c)
            fail_msg("'%s' at %d, wanted %d", want_names[c], stats_column_index(want_names[c]),
                     c);
    static const char *const unknown[] = {"", "Frame", "frame ", " frame", "frame_", "kernel",
                                          "anon_rss_peak", "frame,rank", "nope"};
    for (size_t i = 0; i < sizeof unknown / sizeof unknown[0]; i++)
        if (stats_column_index(unknown[i]) != -1)
            fail_msg("'%s' found at %d", unknown[i], stats_column_index(unknown[i]));
    assert_int_equal(stats_column_index(NULL), -1);
}

static char *slurp(FILE *f)
{
    size_t cap = 4096, n = 0, k;
    char *s = malloc(cap);
    assert_non_null(s);
    while ((k = fread(s + n, 1, cap - n - 1, f)) > 0) {
        n += k;
        if (n + 1 == cap) {
            s = realloc(s, cap *= 2);
            assert_non_null(s);
        }
    }
    s[n] = '\0';
    return s;
}

static void test_doc(void **state)
{
    (void)state;
    FILE *f = tmpfile();
    assert_non_null(f);
    assert_int_equal(stats_write_doc(f), 0);
    rewind(f);
    char *doc = slurp(f);
    fclose(f);
    /* header, rule, one line per column in order */
    const char *p = doc;
    int lines = 0;
    for (const char *q; (q = strchr(p, '\n')); p = q + 1, lines++) {
        static const char head[] = "| column | type | over ranks | meaning |\n";
        if (lines == 0)
            assert_true(strncmp(p, head, strlen(head)) == 0);
        if (lines >= 2) {
            char want[96];
            int c = lines - 2;
            assert_true(c < NWANT);
            snprintf(want, sizeof want, "| `%s` | %s | %s | ", want_names[c],
                     IN(want_names[c], real_names) ? "real" : "int",
                     IN(want_names[c], key_names)   ? "key"
                     : IN(want_names[c], max_names) ? "max"
                                                    : "sum");
            if (strncmp(p, want, strlen(want)) != 0)
                fail_msg("doc line %d: '%.60s', wanted it to start '%s'", lines, p, want);
        }
    }
    assert_int_equal(lines, NWANT + 2);
    assert_string_equal(p, "");

    /* README.md carries this table (run from the repository root) */
    FILE *rd = fopen("README.md", "r");
    if (!rd) {
        free(doc);
        skip();
    }
    char *readme = slurp(rd);
    fclose(rd);
    int found = strstr(readme, doc) != NULL;
    free(readme);
    if (!found) {
        free(doc);
        fail_msg("README.md does not hold the stats table; paste the output of "
                 "stats_write_doc() under \"Stats columns\"");
    }
    free(doc);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_header_names),
        cmocka_unit_test(test_table),
        cmocka_unit_test(test_fields),
        cmocka_unit_test(test_row_round_trip),
        cmocka_unit_test(test_sum_ranks),
        cmocka_unit_test(test_column_index),
        cmocka_unit_test(test_doc),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
