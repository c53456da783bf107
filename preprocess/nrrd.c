/*
 * nrrd.c - the NRRD header reader (NRRD0001..NRRD0005, attached .nrrd and
 * detached .nhdr), as described by the teem NRRD format definition.
 *
 * Layout: a magic line "NRRD000N", then one field per line, "key: value";
 * "#" lines are comments and "key:=value" lines are key/value pairs (both
 * ignored).  An attached header ends at the first blank line and the data
 * follows it; a detached header ends at the end of its file and names the
 * data with "data file:" (relative to the header's directory).  In the data
 * file, "line skip" lines and then "byte skip" bytes precede the voxels
 * (byte skip -1: the voxels are the last bytes of the file; raw only).  With
 * gzip encoding the line skip is in the file and the byte skip inside the
 * decompressed stream.
 *
 * Fields are collected first and interpreted afterwards in a fixed order, so
 * that their order in the file does not matter.  Required: type, dimension,
 * sizes, encoding, and endian when the type is wider than one byte.
 */
#define _POSIX_C_SOURCE 200809L
#include "readers.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <unistd.h>

#define LINE_MAX_BYTES 65536

enum field {
    F_TYPE, F_DIMENSION, F_SIZES, F_ENCODING, F_ENDIAN, F_SPACINGS,
    F_DIRECTIONS, F_LINESKIP, F_BYTESKIP, F_DATAFILE, F_MIN, F_MAX, F_COUNT
};

/* Fields we interpret, and accepted fields we ignore (id F_COUNT). */
static const struct { const char *name; int id; } field_names[] = {
    {"type", F_TYPE}, {"dimension", F_DIMENSION}, {"sizes", F_SIZES},
    {"encoding", F_ENCODING}, {"endian", F_ENDIAN}, {"spacings", F_SPACINGS},
    {"space directions", F_DIRECTIONS}, {"line skip", F_LINESKIP},
    {"lineskip", F_LINESKIP}, {"byte skip", F_BYTESKIP},
    {"byteskip", F_BYTESKIP}, {"data file", F_DATAFILE},
    {"datafile", F_DATAFILE}, {"min", F_MIN}, {"max", F_MAX},
};

static const char *const field_label[F_COUNT] = {
    "type", "dimension", "sizes", "encoding", "endian", "spacings",
    "space directions", "line skip", "byte skip", "data file", "min", "max",
};

static const struct { const char *name; enum bw_type t; } type_names[] = {
    {"uchar", BW_U8}, {"unsigned char", BW_U8}, {"uint8", BW_U8},
    {"uint8_t", BW_U8},
    {"ushort", BW_U16}, {"unsigned short", BW_U16},
    {"unsigned short int", BW_U16}, {"uint16", BW_U16}, {"uint16_t", BW_U16},
    {"short", BW_I16}, {"short int", BW_I16}, {"signed short", BW_I16},
    {"signed short int", BW_I16}, {"int16", BW_I16}, {"int16_t", BW_I16},
    {"float", BW_F32},
};

struct header {
    const char *path;
    char *value[F_COUNT];
    int line[F_COUNT];
    int64_t end;               /* file offset just past the blank line */
    int attached;              /* ended at a blank line */
};

static int bad_value(const struct header *h, int f, const char *why)
{
    return bw_error(BW_EFORMAT, "%s: field '%s': bad value '%s'%s%s%s", h->path,
                    field_label[f], h->value[f], why ? " (" : "", why ? why : "",
                    why ? ")" : "");
}

/* One header line without its end of line, in buf.  1 for a line, 0 at the
 * end of file with nothing read, or -BW_E*. */
static int read_line(FILE *f, const char *path, int lineno, char *buf)
{
    size_t n = 0;
    int c;
    while ((c = getc(f)) != EOF && c != '\n') {
        if (c == '\0')
            return bw_error(BW_EFORMAT, "%s: header line %d holds a NUL byte "
                            "(binary data before the blank line?)", path, lineno);
        if (n == LINE_MAX_BYTES - 1)
            return bw_error(BW_EFORMAT, "%s: header line %d is longer than %d "
                            "bytes", path, lineno, LINE_MAX_BYTES - 1);
        buf[n++] = (char)c;
    }
    if (c == EOF && ferror(f))
        return bw_error(BW_EIO, "%s: read error: %s", path, strerror(errno));
    if (c == EOF && n == 0)
        return 0;
    if (n > 0 && buf[n - 1] == '\r')
        n--;
    buf[n] = '\0';
    return 1;
}

static char *trim(char *s)
{
    char *e;
    while (*s == ' ' || *s == '\t')
        s++;
    e = s + strlen(s);
    while (e > s && (e[-1] == ' ' || e[-1] == '\t'))
        e--;
    *e = '\0';
    return s;
}

static int add_field(struct header *h, char *line, int lineno)
{
    char *colon = strchr(line, ':');
    char *key, *value;

    if (colon == NULL)
        return bw_error(BW_EFORMAT, "%s: header line %d: not 'field: value': "
                        "'%.80s'", h->path, lineno, line);
    if (colon[1] == '=')
        return 0;
    *colon = '\0';
    key = trim(line);
    value = trim(colon + 1);
    for (size_t i = 0; i < sizeof field_names / sizeof field_names[0]; i++) {
        int f = field_names[i].id;
        if (strcasecmp(key, field_names[i].name) != 0)
            continue;
        if (h->value[f] != NULL)
            return bw_error(BW_EFORMAT, "%s: field '%s' given twice (lines %d "
                            "and %d)", h->path, field_label[f], h->line[f], lineno);
        h->value[f] = strdup(value);
        if (h->value[f] == NULL)
            return bw_error(BW_ENOMEM, "%s: out of memory", h->path);
        h->line[f] = lineno;
        return 0;
    }
    return 0; /* a field we accept and ignore (kinds, space, units, ...) */
}

static int read_header(struct header *h)
{
    char *buf = malloc(LINE_MAX_BYTES);
    FILE *f = fopen(h->path, "rb");
    int lineno = 1, rc;

    if (buf == NULL) {
        rc = bw_error(BW_ENOMEM, "%s: out of memory", h->path);
        goto out;
    }
    if (f == NULL) {
        rc = bw_error(BW_EIO, "%s: cannot open: %s", h->path, strerror(errno));
        goto out;
    }
    rc = read_line(f, h->path, lineno, buf);
    if (rc < 0)
        goto out;
    if (rc == 0 || strncmp(buf, "NRRD000", 7) != 0 || buf[7] < '1' ||
        buf[7] > '5' || buf[8] != '\0') {
        rc = bw_error(BW_EFORMAT, "%s: bad magic '%.16s' (expected NRRD0001.."
                      "NRRD0005)", h->path, rc == 0 ? "" : buf);
        goto out;
    }
    for (;;) {
        lineno++;
        rc = read_line(f, h->path, lineno, buf);
        if (rc < 0)
            goto out;
        if (rc == 0)
            break;
        if (buf[0] == '\0') {
            h->attached = 1;
            break;
        }
        if (buf[0] == '#')
            continue;
        if ((rc = add_field(h, buf, lineno)) < 0)
            goto out;
    }
    h->end = (int64_t)ftello(f);
    rc = 0;
out:
    if (f)
        fclose(f);
    free(buf);
    return rc;
}

static int parse_i64(const char *s, char **end, int64_t *v)
{
    long long x;
    errno = 0;
    x = strtoll(s, end, 10);
    if (*end == s)
        return -1;
    if (errno == ERANGE)
        return -2;
    *v = x;
    return 0;
}

/* A whole value that is one integer. */
static int parse_int_field(const struct header *h, int f, int64_t lo, int64_t *v)
{
    char *end;
    int r = parse_i64(h->value[f], &end, v);
    if (r < 0 || *trim(end) != '\0' || *v < lo)
        return bad_value(h, f, lo == 0 ? "an integer >= 0" : NULL);
    return 0;
}

static int parse_type(const struct header *h, enum bw_type *t)
{
    const char *v = h->value[F_TYPE];
    for (size_t i = 0; i < sizeof type_names / sizeof type_names[0]; i++)
        if (strcasecmp(v, type_names[i].name) == 0) {
            *t = type_names[i].t;
            return 0;
        }
    return bw_error(BW_EFORMAT, "%s: field 'type': unsupported value '%s' "
                    "(uchar, ushort, short, float)", h->path, v);
}

static int parse_sizes(const struct header *h, int dim, size_t tsize,
                       int64_t sizes[4])
{
    const char *s = h->value[F_SIZES];
    int64_t bytes = (int64_t)tsize;
    char *end;

    for (int a = 0; a < dim; a++) {
        int r = parse_i64(s, &end, &sizes[a]);
        if (r == -2)
            return bw_error(BW_ERANGE, "%s: field 'sizes': value '%s' overflows",
                            h->path, h->value[F_SIZES]);
        if (r < 0 || (*end != ' ' && *end != '\t' && *end != '\0'))
            return bad_value(h, F_SIZES, NULL);
        if (sizes[a] < 1)
            return bad_value(h, F_SIZES, "every size must be >= 1");
        s = end;
    }
    if (*trim(end) != '\0')
        return bad_value(h, F_SIZES, "more sizes than 'dimension'");
    for (int a = 0; a < dim; a++)
        if (vol__mul_i64(bytes, sizes[a], &bytes) < 0)
            return bw_error(BW_ERANGE, "%s: field 'sizes': value '%s' overflows "
                            "a 64-bit byte count", h->path, h->value[F_SIZES]);
    return 0;
}

/* 0 and non-finite spacings become 1, negative ones their magnitude. */
static double clean_spacing(double s)
{
    if (!isfinite(s) || s == 0.0)
        return 1.0;
    return fabs(s);
}

static int parse_spacings(const struct header *h, int dim, double sp[4])
{
    const char *s = h->value[F_SPACINGS];
    char *end;
    for (int a = 0; a < dim; a++) {
        sp[a] = strtod(s, &end);
        if (end == s || (*end != ' ' && *end != '\t' && *end != '\0'))
            return bad_value(h, F_SPACINGS, NULL);
        sp[a] = clean_spacing(sp[a]);
        s = end;
    }
    if (*trim(end) != '\0')
        return bad_value(h, F_SPACINGS, "more entries than 'dimension'");
    return 0;
}

/* Entries "none" or "(a,b,...)"; the spacing of an axis is its vector's norm. */
static int parse_directions(const struct header *h, int dim, double sp[4])
{
    const char *s = h->value[F_DIRECTIONS];
    int ncomp = -1;
    for (int a = 0; a < dim; a++) {
        double norm2 = 0.0;
        int n = 0;
        while (*s == ' ' || *s == '\t')
            s++;
        if (strncasecmp(s, "none", 4) == 0) {
            sp[a] = 1.0;
            s += 4;
            continue;
        }
        if (*s != '(')
            return bad_value(h, F_DIRECTIONS, NULL);
        s++;
        for (;;) {
            char *end;
            double c = strtod(s, &end);
            if (end == s || !isfinite(c))
                return bad_value(h, F_DIRECTIONS, NULL);
            norm2 += c * c;
            n++;
            s = end;
            while (*s == ' ' || *s == '\t')
                s++;
            if (*s == ')')
                break;
            if (*s != ',')
                return bad_value(h, F_DIRECTIONS, NULL);
            s++;
        }
        s++;
        if (ncomp >= 0 && n != ncomp)
            return bad_value(h, F_DIRECTIONS, "vectors of different lengths");
        ncomp = n;
        sp[a] = clean_spacing(sqrt(norm2));
    }
    while (*s == ' ' || *s == '\t')
        s++;
    if (*s != '\0')
        return bad_value(h, F_DIRECTIONS, "more entries than 'dimension'");
    return 0;
}

static int data_path(const struct header *h, char *out, size_t n)
{
    const char *df = h->value[F_DATAFILE];
    const char *slash;
    int len;

    if (strcmp(df, "LIST") == 0 || (strchr(df, '%') && strpbrk(df, " \t")))
        return bw_error(BW_EFORMAT, "%s: field 'data file': unsupported value "
                        "'%s' (only one data file is supported)", h->path, df);
    if (df[0] == '\0')
        return bad_value(h, F_DATAFILE, NULL);
    slash = strrchr(h->path, '/');
    if (df[0] == '/' || slash == NULL)
        len = snprintf(out, n, "%s", df);
    else
        len = snprintf(out, n, "%.*s/%s", (int)(slash - h->path), h->path, df);
    if (len < 0 || (size_t)len >= n)
        return bw_error(BW_EFORMAT, "%s: field 'data file': path '%s' too long",
                        h->path, df);
    return 0;
}

/* Moves *offset past `lines` lines of the data file. */
static int skip_lines(const struct header *h, const char *path, int64_t lines,
                      int64_t *offset)
{
    FILE *f = fopen(path, "rb");
    int rc = 0;
    if (f == NULL)
        return bw_error(BW_EIO, "%s: cannot open: %s", path, strerror(errno));
    if (fseeko(f, (off_t)*offset, SEEK_SET) != 0) {
        rc = bw_error(BW_EIO, "%s: cannot seek: %s", path, strerror(errno));
        goto out;
    }
    for (int64_t i = 0; i < lines; i++) {
        int c;
        while ((c = getc(f)) != EOF && c != '\n')
            ;
        if (c == EOF) {
            rc = bw_error(BW_EFORMAT, "%s: truncated: field 'line skip' %s "
                          "passes the end of %s", h->path, h->value[F_LINESKIP],
                          path);
            goto out;
        }
    }
    *offset = (int64_t)ftello(f);
out:
    fclose(f);
    return rc;
}

static int interpret(const struct header *h, struct vol_src *d)
{
    static const int required[] = {F_TYPE, F_DIMENSION, F_SIZES, F_ENCODING};
    int64_t dim, sizes[4], lineskip = 0, byteskip = 0, needed, fsize;
    double sp[4] = {1.0, 1.0, 1.0, 1.0};
    int first, rc;
    size_t tsize;
    const char *enc;

    for (size_t i = 0; i < sizeof required / sizeof required[0]; i++)
        if (h->value[required[i]] == NULL)
            return bw_error(BW_EFORMAT, "%s: field '%s' missing (required)",
                            h->path, field_label[required[i]]);
    if ((rc = parse_type(h, &d->type)) < 0)
        return rc;
    tsize = bw_type_size(d->type);
    if ((rc = parse_int_field(h, F_DIMENSION, 1, &dim)) < 0)
        return rc;
    if (dim != 3 && dim != 4)
        return bw_error(BW_EFORMAT, "%s: field 'dimension': unsupported value "
                        "'%s' (3, or 4 with a leading axis of size 1)", h->path,
                        h->value[F_DIMENSION]);
    if ((rc = parse_sizes(h, (int)dim, tsize, sizes)) < 0)
        return rc;
    if (dim == 4 && sizes[0] != 1)
        return bw_error(BW_EFORMAT, "%s: field 'sizes': unsupported value '%s' "
                        "(dimension 4 needs a leading axis of size 1)", h->path,
                        h->value[F_SIZES]);
    first = (int)dim - 3;

    enc = h->value[F_ENCODING];
    if (strcasecmp(enc, "raw") == 0)
        d->gzip = 0;
    else if (strcasecmp(enc, "gzip") == 0 || strcasecmp(enc, "gz") == 0)
        d->gzip = 1;
    else
        return bw_error(BW_EFORMAT, "%s: field 'encoding': unsupported value "
                        "'%s' (raw, gzip)", h->path, enc);

    d->big_endian = 0;
    if (h->value[F_ENDIAN] != NULL) {
        if (strcasecmp(h->value[F_ENDIAN], "little") == 0)
            d->big_endian = 0;
        else if (strcasecmp(h->value[F_ENDIAN], "big") == 0)
            d->big_endian = 1;
        else
            return bad_value(h, F_ENDIAN, "little, big");
    } else if (tsize > 1) {
        return bw_error(BW_EFORMAT, "%s: field 'endian' missing (required for "
                        "type '%s')", h->path, h->value[F_TYPE]);
    }

    if (h->value[F_SPACINGS] && h->value[F_DIRECTIONS])
        return bw_error(BW_EFORMAT, "%s: fields 'spacings' and 'space "
                        "directions' both given (use one)", h->path);
    if (h->value[F_SPACINGS] && (rc = parse_spacings(h, (int)dim, sp)) < 0)
        return rc;
    if (h->value[F_DIRECTIONS] && (rc = parse_directions(h, (int)dim, sp)) < 0)
        return rc;

    if (h->value[F_LINESKIP] &&
        (rc = parse_int_field(h, F_LINESKIP, 0, &lineskip)) < 0)
        return rc;
    if (h->value[F_BYTESKIP] &&
        (rc = parse_int_field(h, F_BYTESKIP, -1, &byteskip)) < 0)
        return rc;
    if (byteskip == -1 && d->gzip)
        return bw_error(BW_EFORMAT, "%s: field 'byte skip': value -1 is only "
                        "allowed with encoding raw", h->path);

    if (h->value[F_MIN] || h->value[F_MAX]) {
        /* The declared range of the values (12-bit data in 16 bits: min 0,
         * max 4095): it plays the part of --range. */
        double r[2];
        for (int k = 0; k < 2; k++) {
            int f = k ? F_MAX : F_MIN;
            char *end;
            if (h->value[f] == NULL)
                return bw_error(BW_EFORMAT, "%s: field '%s' given without '%s'",
                                h->path, field_label[k ? F_MIN : F_MAX],
                                field_label[f]);
            r[k] = strtod(h->value[f], &end);
            if (end == h->value[f] || *trim(end) != '\0' || !isfinite(r[k]))
                return bad_value(h, f, "a finite number");
        }
        if (!(r[0] < r[1]) || !isfinite(r[1] - r[0]))
            return bw_error(BW_EFORMAT, "%s: fields 'min' %s and 'max' %s: need "
                            "min < max", h->path, h->value[F_MIN], h->value[F_MAX]);
        d->have_range = 1;
        d->range[0] = r[0];
        d->range[1] = r[1];
    }

    for (int a = 0; a < 3; a++) {
        d->dims[a] = sizes[first + a];
        d->spacing[a] = sp[first + a];
    }
    needed = d->dims[0] * d->dims[1] * d->dims[2] * (int64_t)tsize;

    if (h->value[F_DATAFILE]) {
        if ((rc = data_path(h, d->data_path, sizeof d->data_path)) < 0)
            return rc;
        d->offset = 0;
    } else if (h->attached) {
        snprintf(d->data_path, sizeof d->data_path, "%s", h->path);
        d->offset = h->end;
    } else {
        return bw_error(BW_EFORMAT, "%s: no data: the header has neither a blank "
                        "line before attached data nor a 'data file' field",
                        h->path);
    }
    if (h->value[F_DATAFILE] && access(d->data_path, F_OK) != 0)
        return bw_error(BW_EIO, "%s: field 'data file': %s: cannot open: %s",
                        h->path, d->data_path, strerror(errno));
    if ((rc = vol__file_size(d->data_path, &fsize)) < 0)
        return rc;
    if (lineskip > 0 && (rc = skip_lines(h, d->data_path, lineskip, &d->offset)) < 0)
        return rc;
    if (d->gzip) {
        d->skip = byteskip;
        return 0;
    }
    if (byteskip == -1) {
        if (fsize - d->offset < needed)
            return bw_error(BW_EFORMAT, "%s: truncated: data needs %lld bytes "
                            "after offset %lld, file has %lld", d->data_path,
                            (long long)needed, (long long)d->offset,
                            (long long)fsize);
        d->offset = fsize - needed;
    } else if (byteskip > INT64_MAX - d->offset) {
        return bad_value(h, F_BYTESKIP, NULL);
    } else {
        d->offset += byteskip;
    }
    if (d->offset > fsize || fsize - d->offset < needed)
        return bw_error(BW_EFORMAT, "%s: truncated: data needs %lld bytes after "
                        "offset %lld, file has %lld", d->data_path,
                        (long long)needed, (long long)d->offset, (long long)fsize);
    return 0;
}

int vol__nrrd_describe(const char *path, struct vol_src *d)
{
    struct header h;
    int rc;

    memset(&h, 0, sizeof h);
    h.path = path;
    memset(d, 0, sizeof *d);
    d->format = "nrrd";
    if ((rc = read_header(&h)) == 0)
        rc = interpret(&h, d);
    for (int f = 0; f < F_COUNT; f++)
        free(h.value[f]);
    return rc;
}
