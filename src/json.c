/* json.c - reading JSON files and quoting JSON values in messages, for the
 * modules that parse user files (wall, camera, TF). */
#include "json.h"
#include "bw.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

static void append(char *buf, size_t n, size_t *pos, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static void append(char *buf, size_t n, size_t *pos, const char *fmt, ...)
{
    va_list ap;
    int k;
    if (*pos >= n)
        return;
    va_start(ap, fmt);
    k = vsnprintf(buf + *pos, n - *pos, fmt, ap);
    va_end(ap);
    if (k < 0)
        return;
    if ((size_t)k >= n - *pos) {
        *pos = n;
        if (n >= 4)
            memcpy(buf + n - 4, "...", 4);
        return;
    }
    *pos += (size_t)k;
}

static void fmt_value_at(const cJSON *v, char *buf, size_t n, size_t *pos)
{
    if (!v) {
        append(buf, n, pos, "nothing");
    } else if (cJSON_IsNumber(v)) {
        append(buf, n, pos, "%.15g", v->valuedouble);
    } else if (cJSON_IsString(v)) {
        append(buf, n, pos, "\"%s\"", v->valuestring);
    } else if (cJSON_IsBool(v)) {
        append(buf, n, pos, "%s", cJSON_IsTrue(v) ? "true" : "false");
    } else if (cJSON_IsNull(v)) {
        append(buf, n, pos, "null");
    } else if (cJSON_IsArray(v)) {
        const cJSON *e;
        int first = 1;
        append(buf, n, pos, "[");
        cJSON_ArrayForEach(e, v) {
            append(buf, n, pos, first ? "" : ", ");
            fmt_value_at(e, buf, n, pos);
            first = 0;
        }
        append(buf, n, pos, "]");
    } else {
        append(buf, n, pos, "{...}");
    }
}

const char *bw_json_fmt(const cJSON *v, char *buf, size_t n)
{
    size_t pos = 0;
    buf[0] = '\0';
    fmt_value_at(v, buf, n, &pos);
    return buf;
}

int bw_json_read(const char *path, cJSON **out, int *open_errno)
{
    FILE *f = NULL;
    char *text = NULL;
    size_t len = 0, cap = 4096;
    struct stat st;
    int rc = 0;
    *out = NULL;
    *open_errno = 0;
    f = fopen(path, "rb");
    if (!f) {
        *open_errno = errno;
        return -BW_EIO;
    }
    /* A buffer the file's size (and grown while it proves longer, up to
     * one byte past the limit), not the limit's 16 MiB for every file. */
    if (fstat(fileno(f), &st) == 0 && S_ISREG(st.st_mode) && st.st_size < MAX_JSON_BYTES)
        cap = (size_t)st.st_size + 1;
    for (;;) {
        char *t = realloc(text, cap + 1);
        if (!t) {
            rc = bw_error(BW_ENOMEM, "%s: out of memory reading the file", path);
            goto out;
        }
        text = t;
        len += fread(text + len, 1, cap - len, f);
        if (ferror(f)) {
            rc = bw_error(BW_EIO, "%s: read failed: %s", path, strerror(errno));
            goto out;
        }
        if (len < cap || cap == MAX_JSON_BYTES + 1)
            break;
        cap = cap > (MAX_JSON_BYTES + 1) / 2 ? MAX_JSON_BYTES + 1 : 2 * cap;
    }
    if (len > MAX_JSON_BYTES) {
        rc = bw_error(BW_EFORMAT, "%s: file is larger than %d bytes", path,
                      MAX_JSON_BYTES);
        goto out;
    }
    text[len] = '\0';
    *out = cJSON_ParseWithLength(text, len);
    if (!*out) {
        const char *at = cJSON_GetErrorPtr();
        int line = 1;
        if (at && at >= text && at <= text + len)
            for (const char *p = text; p < at; p++)
                line += *p == '\n';
        rc = bw_error(BW_EFORMAT, "%s: not valid JSON (line %d)", path, line);
        goto out;
    }
out:
    free(text);
    fclose(f);
    return rc;
}

const char *bw_json_unknown_key(const cJSON *obj, const char *const *known, size_t n)
{
    const cJSON *item;
    cJSON_ArrayForEach(item, obj) {
        size_t k = 0;
        while (k < n && strcmp(item->string, known[k]) != 0)
            k++;
        if (k == n)
            return item->string;
    }
    return NULL;
}

int bw_json_view_angle(const char *path, const cJSON *obj, double *out)
{
    const cJSON *item = cJSON_GetObjectItemCaseSensitive(obj, "view_angle");
    char got[256];
    if (!item)
        return 0;
    if (!cJSON_IsNumber(item) || !(item->valuedouble > 0) || !(item->valuedouble < 180))
        return bw_error(BW_EFORMAT, "%s: field 'view_angle': expected degrees in (0, 180), got %s",
                        path, bw_json_fmt(item, got, sizeof got));
    *out = item->valuedouble;
    return 0;
}
