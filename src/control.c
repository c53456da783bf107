/*
 * control.c - the live-steering protocol: validating command lines,
 * canonical re-printing, answers, and the stdin / TCP line source.
 *
 * cJSON is lenient (text after the value, raw control bytes in strings, a
 * \u0000 that cuts a string short) and its memory grows with the number of
 * values, so a line is judged in three passes: (1) a byte scan rejects
 * NUL, control bytes, invalid UTF-8 (strict: no overlong forms, surrogates
 * or code points past U+10FFFF), the escape \u0000 (cJSON would cut the
 * string there) and lines with more than CONTROL_MAX_VALUES values; (2)
 * cJSON parses, and nothing but whitespace may follow the value; (3) a walk
 * rejects a key given twice in any object, then the command's own parser
 * checks types, ranges and unknown keys.
 *
 * Line buffer (struct control_chan): pending bytes are buf[start, end);
 * buf[start, scanned) holds no '\n'.  The bytes of an unfinished line never
 * exceed CONTROL_MAX_LINE + 1 (a line and its '\r') plus one read of
 * READ_CHUNK: past that the line is reported as over-long and the channel
 * drops bytes up to the next '\n' (discarding = 1) instead of buffering
 * them, and a buffer grown past 1 MiB is freed once it is empty.
 */
#define _POSIX_C_SOURCE 200809L
#include "control.h"

#include "bw.h"
#include "json.h"

#include <arpa/inet.h>
#include <cjson/cJSON.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

/* Decoding accepts canonical text up to this length (CONTROL_MAX_VALUES
 * numbers of at most 25 bytes each, plus strings). */
#define MAX_ENCODED (64 << 20)
#define READ_CHUNK (64 << 10)
#define REPLY_TIMEOUT_MS 10000

static const char command_list[] =
    "camera, orbit, zoom, pan, tf, sampling, lod_error, snapshot, record, "
    "stats, quit, clip";

/* ---- bytes: UTF-8 and JSON escaping ---- */

/* Length (1..4) of the valid UTF-8 sequence at s (n bytes left), or 0. */
static size_t utf8_len(const unsigned char *s, size_t n)
{
    unsigned char c = s[0], lo = 0x80, hi = 0xBF;
    size_t k;
    if (c < 0x80)
        return 1;
    if (c >= 0xC2 && c <= 0xDF)
        k = 2;
    else if (c >= 0xE0 && c <= 0xEF)
        k = 3;
    else if (c >= 0xF0 && c <= 0xF4)
        k = 4;
    else
        return 0;
    if (n < k)
        return 0;
    /* The second byte's range excludes overlong forms, surrogates and
     * code points past U+10FFFF. */
    if (c == 0xE0)
        lo = 0xA0;
    else if (c == 0xED)
        hi = 0x9F;
    else if (c == 0xF0)
        lo = 0x90;
    else if (c == 0xF4)
        hi = 0x8F;
    if (s[1] < lo || s[1] > hi)
        return 0;
    for (size_t i = 2; i < k; i++)
        if (s[i] < 0x80 || s[i] > 0xBF)
            return 0;
    return k;
}

/* The JSON-string form of the character at s (n > 0 bytes left) into out
 * (at least 7 bytes); *used gets the bytes of s it stands for.  Returns
 * its length.  Bytes that are not UTF-8 become U+FFFD. */
static size_t escape_char(const unsigned char *s, size_t n, char out[8],
                          size_t *used)
{
    size_t k = utf8_len(s, n);
    *used = k ? k : 1;
    if (k == 0) {
        memcpy(out, "\\ufffd", 6);
        return 6;
    }
    if (k > 1) {
        memcpy(out, s, k);
        return k;
    }
    switch (s[0]) {
    case '"': memcpy(out, "\\\"", 2); return 2;
    case '\\': memcpy(out, "\\\\", 2); return 2;
    case '\n': memcpy(out, "\\n", 2); return 2;
    case '\r': memcpy(out, "\\r", 2); return 2;
    case '\t': memcpy(out, "\\t", 2); return 2;
    default:
        break;
    }
    if (s[0] < 0x20) {
        snprintf(out, 8, "\\u%04x", s[0]);
        return 6;
    }
    out[0] = (char)s[0];
    return 1;
}

/* ---- pass 1: the byte scan ---- */

/* Up to 32 bytes of text before byte at, as ", after '...'" (which names
 * the field when there is one), into out. */
static const char *before(const char *line, size_t at, char out[48])
{
    size_t from = at > 32 ? at - 32 : 0;
    if (at == 0)
        out[0] = '\0';
    else
        snprintf(out, 48, ", after '%.*s'", (int)(at - from), line + from);
    return out;
}

static int scan_line(const char *line, size_t len)
{
    const unsigned char *s = (const unsigned char *)line;
    size_t i = 0, values = 1;
    int in_string = 0;
    char ctx[48];

    while (i < len) {
        unsigned char c = s[i];
        if (c == 0)
            return bw_error(BW_EFORMAT, "byte %zu: embedded NUL byte%s (a "
                            "command line is UTF-8 JSON text)", i,
                            before(line, i, ctx));
        if (c < 0x20 && c != '\t')
            return bw_error(BW_EFORMAT, "byte %zu: control character "
                            "0x%02x%s (a command line is UTF-8 JSON text)",
                            i, c, before(line, i, ctx));
        if (c >= 0x80) {
            size_t k = utf8_len(s + i, len - i);
            if (k == 0)
                return bw_error(BW_EFORMAT, "byte %zu: 0x%02x is not valid "
                                "UTF-8%s", i, c, before(line, i, ctx));
            i += k;
            continue;
        }
        if (in_string) {
            if (c == '"') {
                in_string = 0;
            } else if (c == '\\' && i + 1 < len && s[i + 1] < 0x80) {
                if (s[i + 1] == 'u' && len - i >= 6 &&
                    memcmp(s + i + 2, "0000", 4) == 0)
                    return bw_error(BW_EFORMAT, "byte %zu: the escape "
                                    "\\u0000 (NUL) is not allowed in a "
                                    "string%s", i, before(line, i, ctx));
                i++;
            }
        } else if (c == '"') {
            in_string = 1;
        } else if (c == ',' || c == '[' || c == '{') {
            /* Every value but the first follows one of these. */
            if (++values > CONTROL_MAX_VALUES)
                return bw_error(BW_EFORMAT, "byte %zu: more than %d JSON "
                                "values in one line%s", i,
                                CONTROL_MAX_VALUES, before(line, i, ctx));
        }
        i++;
    }
    return 0;
}

/* ---- pass 3: keys given twice ---- */

static int cmp_names(const void *a, const void *b)
{
    return strcmp(*(const char *const *)a, *(const char *const *)b);
}

/* Fails on an object anywhere in v holding one key twice (cJSON keeps
 * both, and its lookups see only the first). */
static int check_duplicates(const cJSON *v)
{
    const cJSON *e;
    int rc = 0;
    if (cJSON_IsObject(v)) {
        size_t n = 0, i = 0;
        const char **names;
        cJSON_ArrayForEach(e, v)
            n++;
        if (n > 1) {
            names = malloc(n * sizeof *names);
            if (!names)
                return bw_error(BW_ENOMEM, "out of memory checking %zu keys",
                                n);
            cJSON_ArrayForEach(e, v)
                names[i++] = e->string;
            qsort(names, n, sizeof *names, cmp_names);
            for (i = 1; i < n && rc == 0; i++)
                if (strcmp(names[i - 1], names[i]) == 0)
                    rc = bw_error(BW_EFORMAT, "field '%.64s': given twice in "
                                  "one object", names[i]);
            free(names);
            if (rc)
                return rc;
        }
    }
    if (cJSON_IsObject(v) || cJSON_IsArray(v))
        cJSON_ArrayForEach(e, v)
            if ((rc = check_duplicates(e)) != 0)
                return rc;
    return 0;
}

/* ---- command parsers ---- */

/* A finite number in [lo, hi]; where names the field ("field 'zoom'",
 * "orbit: field 'azimuth'"). */
static int get_number(const char *where, const cJSON *v, double lo,
                      double hi, double *out)
{
    char got[256];
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble) ||
        !(v->valuedouble >= lo && v->valuedouble <= hi))
        return bw_error(BW_EFORMAT, "%s: expected a number in [%g, %g], got "
                        "%s", where, lo, hi, bw_json_fmt(v, got, sizeof got));
    *out = v->valuedouble;
    return 0;
}

/* An array of exactly n numbers in [-lim, lim] into out. */
static int get_numbers(const char *where, const cJSON *v, int n, double lim,
                       const char *shape, double *out)
{
    char got[256];
    int i = 0;
    const cJSON *e;
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != n)
        goto bad;
    cJSON_ArrayForEach(e, v) {
        if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble) ||
            !(fabs(e->valuedouble) <= lim))
            goto bad;
        out[i++] = e->valuedouble;
    }
    return 0;
bad:
    return bw_error(BW_EFORMAT, "%s: expected %s of numbers in [%g, %g], got "
                    "%s", where, shape, -lim, lim,
                    bw_json_fmt(v, got, sizeof got));
}

/* An object whose keys are among known (n of them, listed in list), with
 * at least one. */
static int check_object(const char *cmd, const cJSON *v,
                        const char *const *known, size_t n, const char *list)
{
    char got[256];
    const char *unknown;
    if (!cJSON_IsObject(v))
        return bw_error(BW_EFORMAT, "field '%s': expected an object with "
                        "%s, got %s", cmd, list,
                        bw_json_fmt(v, got, sizeof got));
    if (!v->child)
        return bw_error(BW_EFORMAT, "field '%s': expected at least one of "
                        "%s, got {}", cmd, list);
    unknown = bw_json_unknown_key(v, known, n);
    if (unknown)
        return bw_error(BW_EFORMAT, "%s: field '%.64s': unknown field "
                        "(known: %s)", cmd, unknown, list);
    return 0;
}

static int parse_camera(const cJSON *v, struct control_cmd *c)
{
    static const char *const names[3] = {"position", "focal_point",
                                         "view_up"};
    int rc = camera_parse_json("camera", v, &c->camera);
    if (rc)
        return rc;
    for (int k = 0; k < 3; k++) {
        const double *p = k == 0 ? c->camera.position
                          : k == 1 ? c->camera.focal_point : c->camera.view_up;
        for (int i = 0; i < 3; i++)
            if (!(fabs(p[i]) <= CONTROL_MAX_COORD))
                return bw_error(BW_EFORMAT, "camera: field '%s': [%.15g, "
                                "%.15g, %.15g] has a coordinate beyond "
                                "+-%g", names[k], p[0], p[1], p[2],
                                CONTROL_MAX_COORD);
    }
    return 0;
}

static int parse_orbit(const cJSON *v, struct control_cmd *c)
{
    static const char *const known[] = {"azimuth", "elevation"};
    const cJSON *a, *e;
    int rc;
    if ((rc = check_object("orbit", v, known, 2, "azimuth, elevation")))
        return rc;
    a = cJSON_GetObjectItemCaseSensitive(v, "azimuth");
    e = cJSON_GetObjectItemCaseSensitive(v, "elevation");
    if (a && (rc = get_number("orbit: field 'azimuth'", a, -3600, 3600,
                              &c->orbit.azimuth)))
        return rc;
    if (e && (rc = get_number("orbit: field 'elevation'", e, -3600, 3600,
                              &c->orbit.elevation)))
        return rc;
    return 0;
}

/* Cuts name back to whole UTF-8 characters (tf.name is a fixed buffer
 * that snprintf may have cut inside one). */
static void trim_utf8(char *name)
{
    size_t n = strlen(name), i = 0;
    while (i < n) {
        size_t k = utf8_len((const unsigned char *)name + i, n - i);
        if (k == 0) {
            name[i] = '\0';
            return;
        }
        i += k;
    }
}

static int parse_tf(const cJSON *v, struct control_cmd *c)
{
    int rc;
    if (cJSON_IsArray(v) && cJSON_GetArraySize(v) != 1)
        return bw_error(BW_EFORMAT, "field 'tf': expected a colour-map "
                        "object or a one-element array holding one, got an "
                        "array of %d elements", cJSON_GetArraySize(v));
    if ((rc = tf_parse_json("tf", v, &c->tf)))
        return rc;
    trim_utf8(c->tf.name);
    return 0;
}

static int parse_snapshot(const cJSON *v, struct control_cmd *c)
{
    char got[256];
    const char *s;
    size_t n;
    if (!cJSON_IsString(v))
        return bw_error(BW_EFORMAT, "field 'snapshot': expected a file-name "
                        "stem (a string), got %s",
                        bw_json_fmt(v, got, sizeof got));
    s = v->valuestring;
    n = strlen(s);
    if (n == 0 || n > CONTROL_MAX_SNAPSHOT)
        return bw_error(BW_EFORMAT, "field 'snapshot': %s has %zu bytes "
                        "(expected 1 to %d)", bw_json_fmt(v, got, sizeof got),
                        n, CONTROL_MAX_SNAPSHOT);
    if (s[0] == '.')
        return bw_error(BW_EFORMAT, "field 'snapshot': %s starts with '.'",
                        bw_json_fmt(v, got, sizeof got));
    for (size_t i = 0; i < n; i++) {
        unsigned char ch = (unsigned char)s[i];
        if (!((ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') ||
              (ch >= '0' && ch <= '9') || ch == '.' || ch == '_' ||
              ch == '-'))
            return bw_error(BW_EFORMAT, "field 'snapshot': %s: byte %zu "
                            "(0x%02x) is not one of A-Z a-z 0-9 . _ -",
                            bw_json_fmt(v, got, sizeof got), i, ch);
    }
    memcpy(c->snapshot, s, n + 1);
    return 0;
}

static int parse_record(const cJSON *v, struct control_cmd *c)
{
    char got[256];
    const char *s;
    size_t n;
    if (cJSON_IsNull(v)) {
        c->record = NULL;
        return 0;
    }
    if (!cJSON_IsString(v))
        return bw_error(BW_EFORMAT, "field 'record': expected a file path "
                        "(a string) or null, got %s",
                        bw_json_fmt(v, got, sizeof got));
    s = v->valuestring;
    n = strlen(s);
    if (n == 0 || n > CONTROL_MAX_PATH)
        return bw_error(BW_EFORMAT, "field 'record': %s has %zu bytes "
                        "(expected 1 to %d)", bw_json_fmt(v, got, sizeof got),
                        n, CONTROL_MAX_PATH);
    for (size_t i = 0; i < n; i++)
        if ((unsigned char)s[i] < 0x20 || s[i] == 0x7f)
            return bw_error(BW_EFORMAT, "field 'record': %s: byte %zu is the "
                            "control character 0x%02x",
                            bw_json_fmt(v, got, sizeof got), i,
                            (unsigned char)s[i]);
    c->record = malloc(n + 1);
    if (!c->record)
        return bw_error(BW_ENOMEM, "field 'record': out of memory for %zu "
                        "bytes", n);
    memcpy(c->record, s, n + 1);
    return 0;
}

static int parse_true(const char *cmd, const cJSON *v)
{
    char got[256];
    if (!cJSON_IsTrue(v))
        return bw_error(BW_EFORMAT, "field '%s': expected true, got %s", cmd,
                        bw_json_fmt(v, got, sizeof got));
    return 0;
}

static int parse_clip(const cJSON *v, struct control_cmd *c)
{
    static const char *const known[] = {"box", "planes"};
    struct control_clip *k = &c->clip;
    const cJSON *box, *planes, *e;
    char got[256];
    int rc, i = 0;

    if ((rc = check_object("clip", v, known, 2, "box, planes")))
        return rc;
    box = cJSON_GetObjectItemCaseSensitive(v, "box");
    planes = cJSON_GetObjectItemCaseSensitive(v, "planes");
    if (box) {
        k->set_box = 1;
        if (!cJSON_IsNull(box)) {
            if ((rc = get_numbers("clip: field 'box'", box, 6,
                                  CONTROL_MAX_COORD,
                                  "null or [x0, y0, z0, x1, y1, z1]", k->box)))
                return rc;
            for (int a = 0; a < 3; a++)
                if (!(k->box[a] <= k->box[a + 3]))
                    return bw_error(BW_EFORMAT, "clip: field 'box': %s: "
                                    "%c0 %.15g is greater than %c1 %.15g",
                                    bw_json_fmt(box, got, sizeof got),
                                    "xyz"[a], k->box[a], "xyz"[a],
                                    k->box[a + 3]);
            k->box_on = 1;
        }
    }
    if (planes) {
        k->set_planes = 1;
        if (cJSON_IsNull(planes))
            return 0;
        if (!cJSON_IsArray(planes) ||
            cJSON_GetArraySize(planes) > CONTROL_MAX_PLANES)
            return bw_error(BW_EFORMAT, "clip: field 'planes': expected null "
                            "or an array of at most %d planes [nx, ny, nz, "
                            "d], got %s", CONTROL_MAX_PLANES,
                            bw_json_fmt(planes, got, sizeof got));
        cJSON_ArrayForEach(e, planes) {
            char where[64];
            double *p = k->planes[i];
            snprintf(where, sizeof where, "clip: field 'planes' element %d",
                     i);
            if ((rc = get_numbers(where, e, 4, CONTROL_MAX_COORD,
                                  "[nx, ny, nz, d]", p)))
                return rc;
            if (p[0] == 0 && p[1] == 0 && p[2] == 0)
                return bw_error(BW_EFORMAT, "%s: %s: the normal (nx, ny, nz) "
                                "is zero", where,
                                bw_json_fmt(e, got, sizeof got));
            i++;
        }
        k->n_planes = i;
    }
    return 0;
}

static const struct {
    const char *name;
    enum control_kind kind;
} commands[] = {
    {"camera", CONTROL_CAMERA}, {"orbit", CONTROL_ORBIT},
    {"zoom", CONTROL_ZOOM}, {"pan", CONTROL_PAN}, {"tf", CONTROL_TF},
    {"sampling", CONTROL_SAMPLING}, {"lod_error", CONTROL_LOD_ERROR},
    {"snapshot", CONTROL_SNAPSHOT}, {"record", CONTROL_RECORD},
    {"stats", CONTROL_STATS}, {"quit", CONTROL_QUIT}, {"clip", CONTROL_CLIP},
};
#define N_COMMANDS ((int)(sizeof commands / sizeof commands[0]))

static int find_command(const char *name)
{
    for (int i = 0; i < N_COMMANDS; i++)
        if (strcmp(name, commands[i].name) == 0)
            return i;
    return -1;
}

static int parse_command(const cJSON *root, struct control_cmd *c)
{
    const cJSON *item, *v;
    char got[256];
    int rc, k;

    if (!cJSON_IsObject(root))
        return bw_error(BW_EFORMAT, "expected a JSON object with one command "
                        "key (%s), got %s", command_list,
                        bw_json_fmt(root, got, sizeof got));
    if (!root->child)
        return bw_error(BW_EFORMAT, "expected one command key (%s), got {}",
                        command_list);
    cJSON_ArrayForEach(item, root)
        if (find_command(item->string) < 0)
            return bw_error(BW_EFORMAT, "field '%.64s': unknown command "
                            "(known: %s)", item->string, command_list);
    if ((rc = check_duplicates(root)))
        return rc;
    v = root->child;
    if (v->next)
        return bw_error(BW_EFORMAT, "field '%s': one command per line, but "
                        "'%s' follows it in the same object", v->string,
                        v->next->string);
    k = find_command(v->string);
    c->kind = commands[k].kind;
    switch (c->kind) {
    case CONTROL_CAMERA:
        return parse_camera(v, c);
    case CONTROL_ORBIT:
        return parse_orbit(v, c);
    case CONTROL_ZOOM:
        return get_number("field 'zoom'", v, 1e-3, 1e3, &c->zoom);
    case CONTROL_PAN:
        return get_numbers("field 'pan'", v, 2, 1e7, "[dx, dy]", c->pan);
    case CONTROL_TF:
        return parse_tf(v, c);
    case CONTROL_SAMPLING:
        return get_number("field 'sampling'", v, 1e-3, 1e3, &c->sampling);
    case CONTROL_LOD_ERROR:
        return get_number("field 'lod_error'", v, 0, 1e3, &c->lod_error);
    case CONTROL_SNAPSHOT:
        return parse_snapshot(v, c);
    case CONTROL_RECORD:
        return parse_record(v, c);
    case CONTROL_STATS:
        return parse_true("stats", v);
    case CONTROL_QUIT:
        return parse_true("quit", v);
    case CONTROL_CLIP:
        return parse_clip(v, c);
    }
    return bw_error(BW_EFORMAT, "field '%s': not handled", v->string);
}

static int parse_limited(const char *line, size_t len, size_t limit,
                         struct control_cmd *out, char *err, size_t errlen)
{
    cJSON *root = NULL;
    const char *end = NULL;
    int rc;

    memset(out, 0, sizeof *out);
    if (err && errlen)
        err[0] = '\0';
    if (!line || len == 0) {
        rc = bw_error(BW_EFORMAT, "empty line: expected one command object, "
                      "e.g. {\"stats\":true}");
        goto out;
    }
    if (len > limit) {
        rc = bw_error(BW_EFORMAT, "line of %zu bytes is longer than the "
                      "limit of %zu bytes", len, limit);
        goto out;
    }
    if ((rc = scan_line(line, len)))
        goto out;
    root = cJSON_ParseWithLengthOpts(line, len, &end, 0);
    if (root && end)
        while (end < line + len && (*end == ' ' || *end == '\t'))
            end++;
    if (!root || !end || end != line + len) {
        /* The text at the error and the text before it. */
        size_t at = end && end >= line && end <= line + len
                    ? (size_t)(end - line) : 0;
        int show = (int)(len - at < 24 ? len - at : 24);
        char ctx[48];
        rc = bw_error(BW_EFORMAT, "not valid JSON at byte %zu (%s%.*s%s%s)%s",
                      at, show ? "'" : "", show, line + at,
                      show ? "'" : "the line ends", before(line, at, ctx),
                      root ? ": text after the object" : "");
        goto out;
    }
    rc = parse_command(root, out);
out:
    cJSON_Delete(root);
    if (rc) {
        control_cmd_free(out);
        if (err && errlen)
            snprintf(err, errlen, "%s", bw_errmsg());
    }
    return rc;
}

int control_parse(const char *line, size_t len, struct control_cmd *out,
                  char *err, size_t errlen)
{
    return parse_limited(line, len, CONTROL_MAX_LINE, out, err, errlen);
}

int control_cmd_decode(const char *buf, size_t len, struct control_cmd *out,
                       char *err, size_t errlen)
{
    return parse_limited(buf, len, MAX_ENCODED, out, err, errlen);
}

void control_cmd_free(struct control_cmd *c)
{
    if (!c)
        return;
    if (c->kind == CONTROL_TF)
        tf_free(&c->tf);
    else if (c->kind == CONTROL_RECORD)
        free(c->record);
    memset(c, 0, sizeof *c);
}

/* ---- canonical encoding ---- */

struct sbuf {
    char *p;
    size_t len, cap;
    int oom;
};

static void sb_put(struct sbuf *b, const char *s, size_t n)
{
    if (b->oom)
        return;
    if (b->len + n + 1 > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        char *p;
        while (cap < b->len + n + 1)
            cap *= 2;
        p = realloc(b->p, cap);
        if (!p) {
            b->oom = 1;
            return;
        }
        b->p = p;
        b->cap = cap;
    }
    memcpy(b->p + b->len, s, n);
    b->len += n;
    b->p[b->len] = '\0';
}

static void sb_puts(struct sbuf *b, const char *s) { sb_put(b, s, strlen(s)); }

/* The shortest of %.15g / %.17g that reads back as v (v is finite). */
static void sb_num(struct sbuf *b, double v)
{
    char t[40];
    snprintf(t, sizeof t, "%.15g", v);
    if (strtod(t, NULL) != v)
        snprintf(t, sizeof t, "%.17g", v);
    sb_puts(b, t);
}

static void sb_nums(struct sbuf *b, const double *v, int n)
{
    sb_puts(b, "[");
    for (int i = 0; i < n; i++) {
        if (i)
            sb_puts(b, ",");
        sb_num(b, v[i]);
    }
    sb_puts(b, "]");
}

static void sb_str(struct sbuf *b, const char *s)
{
    const unsigned char *u = (const unsigned char *)s;
    size_t n = strlen(s), i = 0;
    sb_puts(b, "\"");
    while (i < n) {
        char piece[8];
        size_t used, k = escape_char(u + i, n - i, piece, &used);
        sb_put(b, piece, k);
        i += used;
    }
    sb_puts(b, "\"");
}

static void encode_tf(struct sbuf *b, const struct tf *tf)
{
    static const char *const spaces[] = {"RGB", "HSV", "Lab", "Diverging"};
    sb_puts(b, "{\"Name\":");
    sb_str(b, tf->name);
    sb_puts(b, ",\"ColorSpace\":\"");
    sb_puts(b, (unsigned)tf->space < 4 ? spaces[tf->space] : "RGB");
    sb_puts(b, "\",\"RGBPoints\":[");
    for (int i = 0; i < tf->n_rgb; i++) {
        const struct tf_rgb_point *p = &tf->rgb[i];
        if (i)
            sb_puts(b, ",");
        sb_num(b, p->x); sb_puts(b, ",");
        sb_num(b, p->r); sb_puts(b, ",");
        sb_num(b, p->g); sb_puts(b, ",");
        sb_num(b, p->b);
    }
    sb_puts(b, "]");
    if (tf->n_alpha > 0) {
        sb_puts(b, ",\"Points\":[");
        for (int i = 0; i < tf->n_alpha; i++) {
            const struct tf_alpha_point *p = &tf->alpha[i];
            if (i)
                sb_puts(b, ",");
            sb_num(b, p->x); sb_puts(b, ",");
            sb_num(b, p->a); sb_puts(b, ",");
            sb_num(b, p->mid); sb_puts(b, ",");
            sb_num(b, p->sharp);
        }
        sb_puts(b, "]");
    }
    sb_puts(b, "}");
}

static void encode_clip(struct sbuf *b, const struct control_clip *k)
{
    sb_puts(b, "{");
    if (k->set_box) {
        sb_puts(b, "\"box\":");
        if (k->box_on)
            sb_nums(b, k->box, 6);
        else
            sb_puts(b, "null");
    }
    if (k->set_planes) {
        sb_puts(b, k->set_box ? ",\"planes\":[" : "\"planes\":[");
        for (int i = 0; i < k->n_planes && i < CONTROL_MAX_PLANES; i++) {
            if (i)
                sb_puts(b, ",");
            sb_nums(b, k->planes[i], 4);
        }
        sb_puts(b, "]");
    }
    sb_puts(b, "}");
}

int control_cmd_encode(const struct control_cmd *c, char **buf, size_t *len)
{
    struct sbuf b = {NULL, 0, 0, 0};
    int k;

    *buf = NULL;
    *len = 0;
    for (k = 0; k < N_COMMANDS && commands[k].kind != c->kind; k++)
        ;
    if (k == N_COMMANDS)
        return bw_error(BW_EARG, "control: command kind %d is not a command",
                        (int)c->kind);
    sb_puts(&b, "{\"");
    sb_puts(&b, commands[k].name);
    sb_puts(&b, "\":");
    switch (c->kind) {
    case CONTROL_CAMERA:
        sb_puts(&b, "{\"position\":");
        sb_nums(&b, c->camera.position, 3);
        sb_puts(&b, ",\"focal_point\":");
        sb_nums(&b, c->camera.focal_point, 3);
        sb_puts(&b, ",\"view_up\":");
        sb_nums(&b, c->camera.view_up, 3);
        if (c->camera.view_angle > 0) {
            sb_puts(&b, ",\"view_angle\":");
            sb_num(&b, c->camera.view_angle);
        }
        sb_puts(&b, "}");
        break;
    case CONTROL_ORBIT:
        sb_puts(&b, "{\"azimuth\":");
        sb_num(&b, c->orbit.azimuth);
        sb_puts(&b, ",\"elevation\":");
        sb_num(&b, c->orbit.elevation);
        sb_puts(&b, "}");
        break;
    case CONTROL_ZOOM:
        sb_num(&b, c->zoom);
        break;
    case CONTROL_PAN:
        sb_nums(&b, c->pan, 2);
        break;
    case CONTROL_TF:
        encode_tf(&b, &c->tf);
        break;
    case CONTROL_SAMPLING:
        sb_num(&b, c->sampling);
        break;
    case CONTROL_LOD_ERROR:
        sb_num(&b, c->lod_error);
        break;
    case CONTROL_SNAPSHOT:
        sb_str(&b, c->snapshot);
        break;
    case CONTROL_RECORD:
        if (c->record)
            sb_str(&b, c->record);
        else
            sb_puts(&b, "null");
        break;
    case CONTROL_STATS:
    case CONTROL_QUIT:
        sb_puts(&b, "true");
        break;
    case CONTROL_CLIP:
        encode_clip(&b, &c->clip);
        break;
    }
    sb_puts(&b, "}");
    if (b.oom) {
        free(b.p);
        return bw_error(BW_ENOMEM, "control: out of memory encoding a '%s' "
                        "command", commands[k].name);
    }
    *buf = b.p;
    *len = b.len;
    return 0;
}

/* ---- answers ---- */

int control_answer_ok(char *buf, size_t n)
{
    static const char ok[] = "{\"ok\":true}\n";
    if (n < sizeof ok)
        return -BW_ERANGE;
    memcpy(buf, ok, sizeof ok);
    return 0;
}

int control_answer_error(const char *msg, char *buf, size_t n)
{
    static const char head[] = "{\"error\":\"", tail[] = "\"}\n";
    const unsigned char *u = (const unsigned char *)(msg ? msg : "");
    size_t mlen = strlen((const char *)u), i = 0, pos, total = 0, room;
    char piece[8];

    if (n < sizeof head - 1 + sizeof tail)
        return -BW_ERANGE;
    room = n - (sizeof head - 1) - sizeof tail; /* bytes for the message */
    for (i = 0; i < mlen;) {
        size_t used;
        total += escape_char(u + i, mlen - i, piece, &used);
        i += used;
    }
    memcpy(buf, head, sizeof head - 1);
    pos = sizeof head - 1;
    if (total > room)
        room = room >= 3 ? room - 3 : 0; /* leave space for "..." */
    for (i = 0; i < mlen;) {
        size_t used, k = escape_char(u + i, mlen - i, piece, &used);
        if (pos - (sizeof head - 1) + k > room)
            break;
        memcpy(buf + pos, piece, k);
        pos += k;
        i += used;
    }
    if (i < mlen && n - pos >= 3 + sizeof tail) {
        memcpy(buf + pos, "...", 3);
        pos += 3;
    }
    memcpy(buf + pos, tail, sizeof tail);
    return 0;
}

/* ---- the line source ---- */

struct control_chan {
    int is_tcp;
    int fd_in, fd_out;   /* fd channel */
    int listen_fd;       /* TCP: the listening socket */
    int client_fd;       /* TCP: the client being served, or -1 */
    int port;
    int eof;             /* input ended / the client shut down sending */
    int discarding;      /* dropping the rest of an over-long line */
    char *buf;
    size_t start, end, scanned, cap;
};

static void reset_buffer(struct control_chan *ch)
{
    ch->start = ch->end = ch->scanned = 0;
    ch->discarding = 0;
}

static void drop_client(struct control_chan *ch)
{
    if (ch->client_fd >= 0)
        close(ch->client_fd);
    ch->client_fd = -1;
    ch->eof = 0;
    reset_buffer(ch);
}

static struct control_chan *chan_new(void)
{
    struct control_chan *ch = calloc(1, sizeof *ch);
    if (!ch) {
        bw_error(BW_ENOMEM, "control: out of memory for a channel");
        return NULL;
    }
    ch->fd_in = ch->fd_out = ch->listen_fd = ch->client_fd = -1;
    ch->port = -1;
    return ch;
}

struct control_chan *control_open_fd(int fd_in, int fd_out)
{
    struct control_chan *ch;
    if (fd_in < 0 || fd_out < 0) {
        bw_error(BW_EARG, "control: fds %d, %d are not open", fd_in, fd_out);
        return NULL;
    }
    ch = chan_new();
    if (!ch)
        return NULL;
    ch->fd_in = fd_in;
    ch->fd_out = fd_out;
    return ch;
}

static int set_flags(int fd)
{
    int fl = fcntl(fd, F_GETFL);
    if (fl < 0 || fcntl(fd, F_SETFL, fl | O_NONBLOCK) < 0 ||
        fcntl(fd, F_SETFD, FD_CLOEXEC) < 0)
        return -1;
    return 0;
}

static struct control_chan *open_tcp(const char *spec)
{
    const char *rest = spec + 4, *colon = strrchr(rest, ':');
    char addr[256], *end;
    struct addrinfo hints, *res = NULL, *ai;
    struct sockaddr_storage ss;
    socklen_t sl = sizeof ss;
    struct control_chan *ch = NULL;
    long port;
    int fd = -1, err = 0, gai, one = 1;

    snprintf(addr, sizeof addr, "127.0.0.1");
    if (colon) {
        size_t n = (size_t)(colon - rest);
        if (n >= sizeof addr || n == 0) {
            bw_error(BW_EARG, "control '%s': address '%.*s' is not a host "
                     "address", spec, (int)(n < 300 ? n : 300), rest);
            return NULL;
        }
        if (rest[0] == '[' && n >= 2 && rest[n - 1] == ']') {
            memcpy(addr, rest + 1, n - 2);
            addr[n - 2] = '\0';
        } else {
            memcpy(addr, rest, n);
            addr[n] = '\0';
        }
        rest = colon + 1;
    }
    errno = 0;
    port = strtol(rest, &end, 10);
    if (!(rest[0] >= '0' && rest[0] <= '9') || *end || errno ||
        port > 65535) {
        bw_error(BW_EARG, "control '%s': port '%s' is not a number in "
                 "[0, 65535]", spec, rest);
        return NULL;
    }
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_NUMERICSERV | AI_PASSIVE;
    gai = getaddrinfo(addr, rest, &hints, &res);
    if (gai) {
        bw_error(BW_EARG, "control '%s': address '%s': %s", spec, addr,
                 gai_strerror(gai));
        return NULL;
    }
    for (ai = res; ai; ai = ai->ai_next) {
        fd = socket(ai->ai_family, ai->ai_socktype, ai->ai_protocol);
        if (fd < 0) {
            err = errno;
            continue;
        }
        if (set_flags(fd) == 0 &&
            setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) == 0 &&
            bind(fd, ai->ai_addr, ai->ai_addrlen) == 0 && listen(fd, 4) == 0)
            break;
        err = errno;
        close(fd);
        fd = -1;
    }
    freeaddrinfo(res);
    if (fd < 0) {
        bw_error(BW_EIO, "control '%s': cannot listen on %s port %ld: %s",
                 spec, addr, port, strerror(err));
        return NULL;
    }
    if (getsockname(fd, (struct sockaddr *)&ss, &sl) < 0) {
        bw_error(BW_EIO, "control '%s': getsockname: %s", spec,
                 strerror(errno));
        close(fd);
        return NULL;
    }
    ch = chan_new();
    if (!ch) {
        close(fd);
        return NULL;
    }
    ch->is_tcp = 1;
    ch->listen_fd = fd;
    ch->port = ss.ss_family == AF_INET6
               ? ntohs(((struct sockaddr_in6 *)&ss)->sin6_port)
               : ntohs(((struct sockaddr_in *)&ss)->sin_port);
    return ch;
}

struct control_chan *control_open(const char *spec)
{
    if (!spec)
        spec = "";
    if (strcmp(spec, "stdin") == 0)
        return control_open_fd(0, 1);
    if (strncmp(spec, "tcp:", 4) == 0)
        return open_tcp(spec);
    bw_error(BW_EARG, "control '%s': expected stdin or tcp:[ADDR:]PORT",
             spec);
    return NULL;
}

int control_port(const struct control_chan *ch)
{
    return ch && ch->is_tcp ? ch->port : -1;
}

void control_close(struct control_chan *ch)
{
    if (!ch)
        return;
    if (ch->client_fd >= 0)
        close(ch->client_fd);
    if (ch->listen_fd >= 0)
        close(ch->listen_fd);
    free(ch->buf);
    free(ch);
}

/* Copies buf[start, start+n) out as a line. */
static int emit(struct control_chan *ch, size_t n, char **line, size_t *len)
{
    char *s = malloc(n + 1);
    if (!s)
        return bw_error(BW_ENOMEM, "control: out of memory for a line of "
                        "%zu bytes", n);
    memcpy(s, ch->buf + ch->start, n);
    s[n] = '\0';
    *line = s;
    *len = n;
    return CONTROL_LINE;
}

/* A complete line from the buffer: CONTROL_LINE, CONTROL_OVERLONG, 0 (none
 * yet) or -BW_ENOMEM. */
static int take_line(struct control_chan *ch, char **line, size_t *len)
{
    for (;;) {
        char *nl = ch->scanned < ch->end
                   ? memchr(ch->buf + ch->scanned, '\n',
                            ch->end - ch->scanned) : NULL;
        size_t n;
        if (!nl) {
            ch->scanned = ch->end;
            if (ch->discarding) {
                reset_buffer(ch);
                ch->discarding = 1;
            } else if (ch->end - ch->start > (size_t)CONTROL_MAX_LINE + 1) {
                *len = ch->end - ch->start;
                reset_buffer(ch);
                ch->discarding = 1;
                return CONTROL_OVERLONG;
            }
            return 0;
        }
        n = (size_t)(nl - (ch->buf + ch->start));
        if (ch->discarding) {
            ch->discarding = 0;
        } else {
            int rc;
            size_t m = n > 0 && nl[-1] == '\r' ? n - 1 : n;
            if (m > CONTROL_MAX_LINE) {
                *len = m;
                rc = CONTROL_OVERLONG;
            } else {
                rc = emit(ch, m, line, len);
            }
            ch->start = ch->scanned = ch->start + n + 1;
            return rc;
        }
        ch->start = ch->scanned = ch->start + n + 1;
    }
}

/* Room for one read (READ_CHUNK bytes) at buf + end. */
static int make_room(struct control_chan *ch)
{
    size_t need;
    if (ch->start == ch->end && ch->cap > (1 << 20)) {
        /* Give back the memory of an over-long line. */
        free(ch->buf);
        ch->buf = NULL;
        ch->cap = 0;
        ch->start = ch->end = ch->scanned = 0;
    }
    if (ch->start > 0) {
        memmove(ch->buf, ch->buf + ch->start, ch->end - ch->start);
        ch->end -= ch->start;
        ch->scanned -= ch->start;
        ch->start = 0;
    }
    need = ch->end + READ_CHUNK;
    if (need > ch->cap) {
        size_t cap = ch->cap ? ch->cap : READ_CHUNK;
        char *p;
        while (cap < need)
            cap *= 2;
        p = realloc(ch->buf, cap);
        if (!p)
            return bw_error(BW_ENOMEM, "control: out of memory for a %zu-byte "
                            "line buffer", cap);
        ch->buf = p;
        ch->cap = cap;
    }
    return 0;
}

/* Milliseconds left until deadline (>= 0). */
static int ms_left(double deadline)
{
    double left = deadline - bw_now();
    if (left <= 0)
        return 0;
    return left > 1e6 ? 1000000000 : (int)(left * 1000.0) + 1;
}

/* One readiness wait and read.  0 (maybe nothing happened), 1 timeout, or
 * a negative code. */
static int wait_and_read(struct control_chan *ch, int ms)
{
    struct pollfd p;
    int fd, n, rc;
    ssize_t got;

    if (ch->is_tcp)
        fd = ch->client_fd >= 0 ? ch->client_fd : ch->listen_fd;
    else
        fd = ch->fd_in;
    p.fd = fd;
    p.events = POLLIN;
    p.revents = 0;
    n = poll(&p, 1, ms);
    if (n < 0)
        return errno == EINTR ? 0
               : bw_error(BW_EIO, "control: poll: %s", strerror(errno));
    if (n == 0)
        return 1;
    if (p.revents & POLLNVAL)
        return bw_error(BW_EIO, "control: fd %d is not open", fd);
    if (ch->is_tcp && fd == ch->listen_fd) {
        int c = accept(ch->listen_fd, NULL, NULL);
        if (c < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR ||
                errno == ECONNABORTED || errno == EPROTO)
                return 0;
            return bw_error(BW_EIO, "control: accept on port %d: %s",
                            ch->port, strerror(errno));
        }
        if (set_flags(c) < 0) {
            close(c);
            return 0;
        }
        ch->client_fd = c;
        ch->eof = 0;
        reset_buffer(ch);
        return 0;
    }
    if ((rc = make_room(ch)))
        return rc;
    got = read(fd, ch->buf + ch->end, READ_CHUNK);
    if (got > 0) {
        ch->end += (size_t)got;
        return 0;
    }
    if (got == 0) {
        ch->eof = 1;
        return 0;
    }
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
        return 0;
    if (ch->is_tcp) {
        /* A client that reset: its partial line goes with it. */
        drop_client(ch);
        return 0;
    }
    return bw_error(BW_EIO, "control: read from fd %d: %s", fd,
                    strerror(errno));
}

int control_poll(struct control_chan *ch, int timeout_ms, char **line,
                 size_t *len)
{
    double deadline = bw_now() + (timeout_ms > 0 ? timeout_ms / 1000.0 : 0);
    int waited = 0;

    *line = NULL;
    *len = 0;
    for (;;) {
        int rc = take_line(ch, line, len);
        if (rc)
            return rc;
        if (ch->eof) {
            size_t n = ch->end - ch->start;
            int discarding = ch->discarding;
            if (!discarding && n > 0) {
                /* The unterminated last line. */
                size_t m = ch->buf[ch->end - 1] == '\r' ? n - 1 : n;
                if (m > CONTROL_MAX_LINE) {
                    *len = m;
                    rc = CONTROL_OVERLONG;
                } else {
                    rc = emit(ch, m, line, len);
                }
                ch->start = ch->scanned = ch->end;
                return rc;
            }
            reset_buffer(ch);
            if (!ch->is_tcp)
                return CONTROL_EOF;
            drop_client(ch);
        }
        if (waited && timeout_ms >= 0 && bw_now() >= deadline)
            return 0;
        rc = wait_and_read(ch, timeout_ms < 0 ? -1 : ms_left(deadline));
        if (rc < 0)
            return rc;
        if (rc == 1)
            return 0;
        waited = 1;
    }
}

/* Writes n bytes of s to fd (a socket when sock), waiting at most
 * REPLY_TIMEOUT_MS for room.  0, or -1 with errno (ETIMEDOUT). */
static int write_all(int fd, int sock, const char *s, size_t n)
{
    double deadline = bw_now() + REPLY_TIMEOUT_MS / 1000.0;
    while (n > 0) {
        ssize_t k = sock ? send(fd, s, n, MSG_NOSIGNAL) : write(fd, s, n);
        if (k > 0) {
            s += k;
            n -= (size_t)k;
            continue;
        }
        if (k < 0 && errno == EINTR)
            continue;
        if (k < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            struct pollfd p = {fd, POLLOUT, 0};
            int ms = ms_left(deadline);
            if (ms == 0 || poll(&p, 1, ms) == 0) {
                errno = ETIMEDOUT;
                return -1;
            }
            continue;
        }
        if (k == 0)
            errno = EIO;
        return -1;
    }
    return 0;
}

/* write_all to a pipe or file with SIGPIPE held back in this thread: a
 * SIGPIPE the write raises is taken off the pending set unless one was
 * pending already. */
static int write_nosigpipe(int fd, const char *s, size_t n)
{
    sigset_t pipe_set, old, pending;
    int rc, saved, was_pending;
    sigemptyset(&pipe_set);
    sigaddset(&pipe_set, SIGPIPE);
    pthread_sigmask(SIG_BLOCK, &pipe_set, &old);
    sigpending(&pending);
    was_pending = sigismember(&pending, SIGPIPE);
    rc = write_all(fd, 0, s, n);
    saved = errno;
    if (rc < 0 && saved == EPIPE && !was_pending) {
        struct timespec zero = {0, 0};
        while (sigtimedwait(&pipe_set, NULL, &zero) < 0 && errno == EINTR)
            ;
    }
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    errno = saved;
    return rc;
}

int control_reply(struct control_chan *ch, const char *answer)
{
    size_t n = strlen(answer);
    if (!ch->is_tcp) {
        if (write_nosigpipe(ch->fd_out, answer, n) < 0)
            return bw_error(BW_EIO, "control: writing the answer to fd %d: "
                            "%s", ch->fd_out, strerror(errno));
        return 0;
    }
    if (ch->client_fd < 0)
        return bw_error(BW_EIO, "control: port %d: no client to answer (it "
                        "disconnected)", ch->port);
    if (write_all(ch->client_fd, 1, answer, n) < 0) {
        int e = errno;
        drop_client(ch);
        return bw_error(BW_EIO, "control: port %d: answering the client: %s "
                        "(client dropped)", ch->port, strerror(e));
    }
    return 0;
}
