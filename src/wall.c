/*
 * wall.c - display wall presets and JSON wall files.
 *
 * A wall is a grid of cols x rows tiles of tile_w x tile_h pixels with
 * mullion_x / mullion_y hidden pixels between neighbouring tiles (see wall.h
 * for the canvas model).  JSON walls give mullions in pixels or in
 * millimetres; millimetres are converted with the tile's own pixel pitch
 * (tile_mm / tile_px per axis) and rounded to the nearest whole pixel, halves
 * away from zero.  Every axis of the canvas must stay below 2^31 pixels so
 * that canvas coordinates fit the kernel's int32 tile origins.
 */
#define _POSIX_C_SOURCE 200809L
#include "wall.h"

#include "bw.h"
#include "json.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>


static const struct wall presets[] = {
    {"desktop", 1, 1, 1920, 1080, 0, 0, 0.0, 0, NULL},
    {"2x2", 2, 2, 512, 384, 16, 16, 0.0, 0, NULL},
    {"lambdatable", 3, 2, 2560, 1600, 0, 0, 0.0, 0, NULL},
    {"lambdavision", 11, 5, 1600, 1200, 0, 0, 0.0, 0, NULL},
};

/* Appends printf output at *pos in buf (size n), never overflowing; a
 * truncated result ends in "...". */

/* Reads a 2-array of integers >= min (and <= INT32_MAX) into out.  A missing
 * field sets *present = 0 and is not an error here. */
static int get_int_pair(const char *file, const cJSON *root, const char *key,
                        const char *what, int min, int out[2], int *present)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, key);
    char got[256];
    *present = v != NULL;
    if (!v)
        return 0;
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != 2)
        goto bad;
    for (int i = 0; i < 2; i++) {
        const cJSON *e = cJSON_GetArrayItem(v, i);
        double d;
        if (!cJSON_IsNumber(e))
            goto bad;
        d = e->valuedouble;
        if (!isfinite(d) || d != floor(d) || d < min || d > 2147483647.0)
            goto bad;
        out[i] = (int)d;
    }
    return 0;
bad:
    return bw_error(BW_EFORMAT, "%s: field '%s': expected %s, got %s", file,
                    key, what, bw_json_fmt(v, got, sizeof got));
}

/* Reads a 2-array of finite numbers, each > 0 (positive) or >= 0. */
static int get_num_pair(const char *file, const cJSON *root, const char *key,
                        const char *what, int positive, double out[2],
                        int *present)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, key);
    char got[256];
    *present = v != NULL;
    if (!v)
        return 0;
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != 2)
        goto bad;
    for (int i = 0; i < 2; i++) {
        const cJSON *e = cJSON_GetArrayItem(v, i);
        double d;
        if (!cJSON_IsNumber(e))
            goto bad;
        d = e->valuedouble;
        if (!isfinite(d) || (positive ? !(d > 0) : !(d >= 0)))
            goto bad;
        out[i] = d;
    }
    return 0;
bad:
    return bw_error(BW_EFORMAT, "%s: field '%s': expected %s, got %s", file,
                    key, what, bw_json_fmt(v, got, sizeof got));
}

/* Pixels hidden by a mullion of mm millimetres on tiles of px pixels over
 * tile_mm millimetres.  0 or -BW_EFORMAT when the result is not an int. */
static int mm_to_px(const char *file, double mm, int px, double tile_mm,
                    int *out)
{
    double v = mm * (double)px / tile_mm;
    if (!isfinite(v) || v > 2147483647.0)
        return bw_error(BW_EFORMAT,
                        "%s: field 'mullion_mm': %.15g mm is %.15g px at "
                        "%.15g mm per %d px, too many", file, mm, v, tile_mm,
                        px);
    *out = (int)lround(v);
    return 0;
}

static int check_canvas(const char *file, const struct wall *w)
{
    int64_t cw = wall_canvas_w(w), ch = wall_canvas_h(w);
    if (cw > INT32_MAX || ch > INT32_MAX)
        return bw_error(BW_EFORMAT,
                        "%s: field 'tiles': canvas of %lld x %lld px "
                        "(tiles [%d, %d], tile_px [%d, %d], mullions [%d, %d] "
                        "px) exceeds 2147483647 px per axis", file,
                        (long long)cw, (long long)ch, w->cols, w->rows,
                        w->tile_w, w->tile_h, w->mullion_x, w->mullion_y);
    return 0;
}

/* A string member key of entry e of "displays" (i) into out (n bytes):
 * absent leaves out "", else 1..n-1 printable ASCII bytes. */
static int get_display_str(const char *file, const cJSON *e, int i, const char *key,
                           char *out, size_t n)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(e, key);
    char got[256];
    out[0] = '\0';
    if (!v)
        return 0;
    if (!cJSON_IsString(v) || !v->valuestring[0] || strlen(v->valuestring) >= n)
        goto bad;
    for (const char *c = v->valuestring; *c; c++)
        if (*c <= ' ' || *c > '~')
            goto bad;
    memcpy(out, v->valuestring, strlen(v->valuestring) + 1);
    return 0;
bad:
    return bw_error(BW_EFORMAT, "%s: field 'displays[%d].%s': expected a non-empty "
                    "string of at most %zu printable characters without spaces, got %s",
                    file, i, key, n - 1, bw_json_fmt(v, got, sizeof got));
}

/* An X display name: [HOST]:N or [HOST]:N.S, N and S decimal. */
static int xdisplay_ok(const char *d)
{
    const char *c = strrchr(d, ':');
    int digits = 0;
    if (!c)
        return 0;
    for (c++; *c >= '0' && *c <= '9'; c++)
        digits++;
    if (!digits)
        return 0;
    if (*c == '.') {
        digits = 0;
        for (c++; *c >= '0' && *c <= '9'; c++)
            digits++;
        if (!digits)
            return 0;
    }
    return *c == '\0';
}

/* A 2-array of integers in [lo, hi] from entry e (field key of
 * displays[i]). */
static int get_display_pair(const char *file, const cJSON *e, int i, const char *key,
                            const char *what, double lo, const double hi[2], int out[2],
                            int *present)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(e, key);
    char got[256];
    *present = v != NULL;
    if (!v)
        return 0;
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != 2)
        goto bad;
    for (int k = 0; k < 2; k++) {
        const cJSON *x = cJSON_GetArrayItem(v, k);
        if (!cJSON_IsNumber(x) || !isfinite(x->valuedouble) ||
            x->valuedouble != floor(x->valuedouble) || x->valuedouble < lo ||
            x->valuedouble > hi[k])
            goto bad;
        out[k] = (int)x->valuedouble;
    }
    return 0;
bad:
    return bw_error(BW_EFORMAT, "%s: field 'displays[%d].%s': expected %s, got %s", file, i,
                    key, what, bw_json_fmt(v, got, sizeof got));
}

#define WINDOW_POS_MAX 1000000.0

/* "displays": where tiles are shown with --display (wall.h).  Fills
 * w->displays (malloc'ed) on success; on failure w->displays is NULL. */
static int parse_displays(const char *path, const cJSON *root, struct wall *w)
{
    static const char *known[] = {"tile", "host", "display", "window", "comment"};
    const cJSON *arr = cJSON_GetObjectItemCaseSensitive(root, "displays");
    char got[256], what[96];
    int n, rc = 0;
    if (!arr)
        return 0;
    if (!cJSON_IsArray(arr))
        return bw_error(BW_EFORMAT, "%s: field 'displays': expected an array of {\"tile\": "
                        "[col, row], \"host\", \"display\", \"window\"}, got %s", path,
                        bw_json_fmt(arr, got, sizeof got));
    n = cJSON_GetArraySize(arr);
    if (n > w->cols * w->rows)
        return bw_error(BW_EFORMAT, "%s: field 'displays': %d entries for %d tiles (each "
                        "tile at most once)", path, n, w->cols * w->rows);
    if (n == 0)
        return 0;
    if (!(w->displays = calloc((size_t)n, sizeof *w->displays)))
        return bw_error(BW_ENOMEM, "%s: field 'displays': no memory for %d entries", path, n);
    for (int i = 0; i < n && rc == 0; i++) {
        const cJSON *e = cJSON_GetArrayItem(arr, i);
        struct wall_display *d = &w->displays[i];
        const char *unknown;
        int present;
        if (!cJSON_IsObject(e)) {
            rc = bw_error(BW_EFORMAT, "%s: field 'displays[%d]': expected an object with "
                          "\"tile\", got %s", path, i, bw_json_fmt(e, got, sizeof got));
            break;
        }
        if ((unknown = bw_json_unknown_key(e, known, sizeof known / sizeof known[0]))) {
            rc = bw_error(BW_EFORMAT, "%s: field 'displays[%d].%s': unknown field (known: "
                          "tile, host, display, window)", path, i, unknown);
            break;
        }
        double tile_hi[2] = {w->cols - 1, w->rows - 1};
        int pair[2];
        snprintf(what, sizeof what, "[col, row] of a tile of the %dx%d wall", w->cols,
                 w->rows);
        if ((rc = get_display_pair(path, e, i, "tile", what, 0, tile_hi, pair, &present)))
            break;
        if (!present) {
            rc = bw_error(BW_EFORMAT, "%s: field 'displays[%d].tile': missing (expected "
                          "[col, row])", path, i);
            break;
        }
        d->col = pair[0];
        d->row = pair[1];
        for (int k = 0; k < i; k++)
            if (w->displays[k].col == d->col && w->displays[k].row == d->row) {
                rc = bw_error(BW_EFORMAT, "%s: field 'displays[%d].tile': tile [%d, %d] "
                              "already listed as displays[%d]", path, i, d->col, d->row, k);
                break;
            }
        if (rc)
            break;
        if ((rc = get_display_str(path, e, i, "host", d->host, sizeof d->host)) ||
            (rc = get_display_str(path, e, i, "display", d->display, sizeof d->display)))
            break;
        if (d->display[0] && !xdisplay_ok(d->display)) {
            rc = bw_error(BW_EFORMAT, "%s: field 'displays[%d].display': expected an X "
                          "display name [HOST]:N or [HOST]:N.S, got \"%s\"", path, i,
                          d->display);
            break;
        }
        double pos_hi[2] = {WINDOW_POS_MAX, WINDOW_POS_MAX};
        if ((rc = get_display_pair(path, e, i, "window",
                                   "[x, y] of integers within +-1000000 (screen pixels)",
                                   -WINDOW_POS_MAX, pos_hi, pair, &d->has_window)))
            break;
        if (d->has_window) {
            d->x = pair[0];
            d->y = pair[1];
        }
    }
    if (rc) {
        free(w->displays);
        w->displays = NULL;
        return rc;
    }
    w->ndisplays = n;
    return 0;
}

static int parse_file(const char *path, const cJSON *root, struct wall *w)
{
    static const char *known[] = {"tiles", "tile_px", "mullion_px",
                                  "mullion_mm", "tile_mm", "view_angle",
                                  "name", "comment", "displays"};
    const cJSON *item;
    int pair[2], present, has_mpx, has_mmm, has_tmm, rc;
    double mm[2], tile_mm[2];
    char got[256];

    if (!cJSON_IsObject(root))
        return bw_error(BW_EFORMAT,
                        "%s: expected a JSON object with \"tiles\" and "
                        "\"tile_px\", got %s", path,
                        bw_json_fmt(root, got, sizeof got));
    const char *unknown = bw_json_unknown_key(root, known, sizeof known / sizeof known[0]);
    if (unknown)
        return bw_error(BW_EFORMAT,
                        "%s: field '%s': unknown field (known: tiles, "
                        "tile_px, mullion_px, mullion_mm, tile_mm, "
                        "view_angle, displays)", path, unknown);

    memset(w, 0, sizeof *w);
    snprintf(w->name, sizeof w->name, "%s", path);

    rc = get_int_pair(path, root, "tiles", "[cols, rows] of positive integers",
                      1, pair, &present);
    if (rc)
        return rc;
    if (!present)
        return bw_error(BW_EFORMAT,
                        "%s: field 'tiles': missing (expected [cols, rows] of "
                        "positive integers)", path);
    w->cols = pair[0];
    w->rows = pair[1];

    rc = get_int_pair(path, root, "tile_px", "[w, h] of positive integers", 1,
                      pair, &present);
    if (rc)
        return rc;
    if (!present)
        return bw_error(BW_EFORMAT,
                        "%s: field 'tile_px': missing (expected [w, h] of "
                        "positive integers)", path);
    w->tile_w = pair[0];
    w->tile_h = pair[1];

    rc = get_int_pair(path, root, "mullion_px",
                      "[mx, my] of non-negative integers", 0, pair, &has_mpx);
    if (rc)
        return rc;
    if (has_mpx) {
        w->mullion_x = pair[0];
        w->mullion_y = pair[1];
    }
    rc = get_num_pair(path, root, "mullion_mm",
                      "[mx, my] of non-negative millimetres", 0, mm, &has_mmm);
    if (rc)
        return rc;
    rc = get_num_pair(path, root, "tile_mm",
                      "[w_mm, h_mm] of positive millimetres", 1, tile_mm,
                      &has_tmm);
    if (rc)
        return rc;
    if (has_mpx && has_mmm)
        return bw_error(BW_EFORMAT,
                        "%s: field 'mullion_mm': give mullions either in "
                        "'mullion_px' or in 'mullion_mm', not both", path);
    if (has_mmm) {
        if (!has_tmm)
            return bw_error(BW_EFORMAT,
                            "%s: field 'mullion_mm': needs 'tile_mm' "
                            "(the tile's size in mm) to find the pixel pitch",
                            path);
        rc = mm_to_px(path, mm[0], w->tile_w, tile_mm[0], &w->mullion_x);
        if (rc)
            return rc;
        rc = mm_to_px(path, mm[1], w->tile_h, tile_mm[1], &w->mullion_y);
        if (rc)
            return rc;
    }

    if ((rc = bw_json_view_angle(path, root, &w->view_angle)) != 0)
        return rc;
    item = cJSON_GetObjectItemCaseSensitive(root, "name");
    if (item && !cJSON_IsString(item))
        return bw_error(BW_EFORMAT, "%s: field 'name': expected a string, "
                        "got %s", path, bw_json_fmt(item, got, sizeof got));
    if ((rc = check_canvas(path, w)) != 0)
        return rc;
    return parse_displays(path, root, w);   /* last: nothing fails after it */
}

int wall_parse(const char *spec, struct wall *w)
{
    cJSON *root = NULL;
    int rc, open_errno;

    if (!spec || !*spec)
        return bw_error(BW_EARG, "wall '': empty wall spec (a preset: desktop, "
                        "2x2, lambdatable, lambdavision, or a JSON file)");
    for (size_t i = 0; i < sizeof presets / sizeof presets[0]; i++)
        if (strcmp(spec, presets[i].name) == 0) {
            *w = presets[i];
            return 0;
        }
    rc = bw_json_read(spec, &root, &open_errno);
    if (rc && open_errno)
        rc = bw_error(open_errno == ENOENT ? BW_EARG : BW_EIO,
                      "wall '%s': not a preset (desktop, 2x2, lambdatable, "
                      "lambdavision) and cannot open file: %s", spec,
                      strerror(open_errno));
    if (rc == 0) {
        struct wall tmp = {0};
        rc = parse_file(spec, root, &tmp);
        if (rc == 0)
            *w = tmp;
    }
    cJSON_Delete(root);
    return rc;
}

int64_t wall_canvas_w(const struct wall *w)
{
    return (int64_t)w->cols * w->tile_w + (int64_t)(w->cols - 1) * w->mullion_x;
}

int64_t wall_canvas_h(const struct wall *w)
{
    return (int64_t)w->rows * w->tile_h + (int64_t)(w->rows - 1) * w->mullion_y;
}

void wall_tile_origin(const struct wall *w, int col, int row, int64_t *x0,
                      int64_t *y0)
{
    *x0 = (int64_t)col * ((int64_t)w->tile_w + w->mullion_x);
    *y0 = (int64_t)row * ((int64_t)w->tile_h + w->mullion_y);
}

void wall_free(struct wall *w)
{
    if (!w)
        return;
    free(w->displays);
    w->displays = NULL;
    w->ndisplays = 0;
}

const struct wall_display *wall_display_of(const struct wall *w, int col, int row)
{
    for (int i = 0; i < w->ndisplays; i++)
        if (w->displays[i].col == col && w->displays[i].row == row)
            return &w->displays[i];
    return NULL;
}

void wall_window_pos(const struct wall *w, int col, int row, int *x, int *y)
{
    const struct wall_display *d = wall_display_of(w, col, row);
    if (d && d->has_window) {
        *x = d->x;
        *y = d->y;
        return;
    }
    /* clamped: a huge wall's far tiles stay representable */
    int64_t px = (int64_t)col * w->tile_w, py = (int64_t)row * w->tile_h;
    *x = px > INT32_MAX ? INT32_MAX : (int)px;
    *y = py > INT32_MAX ? INT32_MAX : (int)py;
}

/* Host names match when equal, or when one is the other up to its first
 * '.' (node3 and node3.cluster.org). */
static int host_match(const char *a, const char *b)
{
    size_t la = strcspn(a, "."), lb = strcspn(b, ".");
    if (!strcmp(a, b))
        return 1;
    if (a[la] == '\0' && lb == la && !strncmp(a, b, la))
        return 1;
    return b[lb] == '\0' && la == lb && !strncmp(a, b, lb);
}

int wall_assign_tiles(const struct wall *w, int nranks, const char *const *hosts, int *owner)
{
    int ntiles = w->cols * w->rows, rc = 0;
    /* per tile: its host (the lowest rank there) and its display group
     * (the first tile sharing host and display) */
    int *host = malloc(sizeof *host * (size_t)ntiles);
    int *group = malloc(sizeof *group * (size_t)ntiles);
    int *dealt = calloc((size_t)ntiles, sizeof *dealt);
    const char **disp = malloc(sizeof *disp * (size_t)ntiles);
    if (!host || !group || !dealt || !disp) {
        rc = bw_error(BW_ENOMEM, "wall '%s': no memory to assign %d tiles", w->name, ntiles);
        goto out;
    }
    for (int t = 0; t < ntiles && rc == 0; t++) {
        const struct wall_display *d = wall_display_of(w, t % w->cols, t / w->cols);
        host[t] = 0;
        disp[t] = d ? d->display : "";
        if (d && d->host[0]) {
            host[t] = -1;
            for (int r = 0; r < nranks && host[t] < 0; r++)
                if (host_match(d->host, hosts[r]))
                    host[t] = r;
            if (host[t] < 0) {
                char seen[512];
                size_t o = 0;
                seen[0] = '\0';
                for (int r = 0; r < nranks && o < sizeof seen - 1; r++)
                    o += (size_t)snprintf(seen + o, sizeof seen - o, "%s%s", r ? ", " : "",
                                          hosts[r]);
                rc = bw_error(BW_EARG, "%s: field 'displays[%d].host': no rank runs on host "
                              "'%s' (the ranks run on %s)", w->name, (int)(d - w->displays),
                              d->host, seen);
            }
        }
        /* the ranks of one host all carry the name of its lowest rank */
        for (int r = 0; r < nranks && rc == 0; r++)
            if (!strcmp(hosts[r], hosts[host[t]])) {
                host[t] = r;
                break;
            }
        group[t] = t;
        for (int u = 0; u < t; u++)
            if (host[u] == host[t] && !strcmp(disp[u], disp[t])) {
                group[t] = group[u];
                break;
            }
    }
    /* each group: its index k among its host's groups, the host's group
     * count g and rank count m; it is served by the host's ranks k, k+g, ... */
    for (int t = 0; t < ntiles && rc == 0; t++) {
        int h = host[t], k = 0, g = 0, m = 0;
        for (int u = 0; u < ntiles; u++)
            if (host[u] == h && group[u] == u) {
                if (u < group[t])
                    k++;
                g++;
            }
        int ranks[1024], nr = 0;   /* of this group, in rank order */
        for (int r = 0; r < nranks; r++)
            if (!strcmp(hosts[r], hosts[h])) {
                if (m % g == k && nr < (int)(sizeof ranks / sizeof ranks[0]))
                    ranks[nr++] = r;
                m++;
            }
        if (m < g) {
            rc = bw_error(BW_EARG, "%s: field 'displays': host '%s' drives %d X displays "
                          "but runs %d rank(s); each rank serves one X display (start at "
                          "least %d ranks there)", w->name, hosts[h], g, m, g);
            break;
        }
        owner[t] = ranks[dealt[group[t]]++ % nr];
    }
out:
    free(host);
    free(group);
    free(dealt);
    free(disp);
    return rc;
}
