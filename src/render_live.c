/*
 * render_live.c - brickwall-render's live session (render_job.h): with
 * --control, --http and/or --display, passes are drawn until a command
 * arrives (from the console, the control room's page or a key on rank 0's
 * first window); rank 0 reads it and every rank receives and applies it
 * before drawing again from pass 0.  A stop hook ends a pass early when a
 * command would change the picture.
 */
#define _POSIX_C_SOURCE 200809L
#include "render_job.h"
#include "bw.h"
#include "histo.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The queue's mark for a line that came from a key on rank 0's first
 * window (--display): it has no one to answer. */
static char keys_tag;
#define FROM_KEYS ((struct http_req *)(void *)&keys_tag)

/* The renderer's stop hook: a command is waiting.  Rank 0 reads the
 * control channel (lines queue up for the next sync; only a command that
 * changes the picture stops the pass) and notifies the others, which check
 * for the notice. */
static int queue_line(struct job *j, char *line, size_t len, struct http_req *req)
{
    if (bw_grow(&j->queue, &j->cap_queue, j->nqueue + 1, sizeof *j->queue, 16) < 0) {
        free(line);
        if (req && req != FROM_KEYS) {
            char ans[CONTROL_ANSWER_MAX];
            control_answer_error("no memory for a command queue", ans, sizeof ans);
            http_answer(j->http, req, ans);
        }
        return bw_error(BW_ENOMEM, "control: no memory for a command queue");
    }
    j->queue[j->nqueue++] = (struct queued){line, len, req};
    return 0;
}

/* 1 when line is a command that changes the picture (not snapshot, record,
 * stats; a bad line changes nothing). */
static int line_redraws(const char *line, size_t len)
{
    struct control_cmd c;
    char err[8];
    if (control_parse(line, len, &c, err, sizeof err) < 0)
        return 0;
    int k = c.kind;
    control_cmd_free(&c);
    return k != CONTROL_SNAPSHOT && k != CONTROL_RECORD && k != CONTROL_STATS;
}

/* Queues what the console holds now (timeout_ms: how long to wait for the
 * first line); returns the lines queued, *redraw |= 1 when one redraws. */
static int read_console(struct job *j, int timeout_ms, int *redraw)
{
    int n = 0;
    for (;;) {
        char *line = NULL;
        size_t len = 0;
        int rc = control_poll(j->chan, timeout_ms, &line, &len);
        timeout_ms = 0;
        if (rc == CONTROL_LINE) {
            *redraw |= line_redraws(line, len);
            if (queue_line(j, line, len, NULL) < 0)
                break;
        } else if (rc == CONTROL_OVERLONG) {
            if (queue_line(j, NULL, len, NULL) < 0)   /* answered as an error */
                break;
        } else if (rc == CONTROL_EOF || rc < 0) {
            j->eof = 1;
            break;
        } else {
            break;
        }
        n++;
    }
    return n;
}

/* The same for the lines of the control room's requests (--http). */
static int read_http(struct job *j, int timeout_ms, int *redraw)
{
    int n = 0;
    for (;;) {
        char *line;
        size_t len;
        struct http_req *req;
        int rc = http_take(j->http, timeout_ms, &line, &len, &req);
        timeout_ms = 0;
        if (rc == 0)
            break;
        if (rc == CONTROL_LINE)
            *redraw |= line_redraws(line, len);
        if (queue_line(j, line, len, req) < 0)
            break;
        n++;
    }
    return n;
}

/* The same for the keys of rank 0's first window (--display). */
static int read_keys(struct job *j, int timeout_ms, int *redraw)
{
    char key[128];
    int n = 0;
    while (display_poll(j->disp, timeout_ms, key, sizeof key) == 1) {
        size_t len = strlen(key);
        char *line = malloc(len + 1);
        timeout_ms = 0;
        if (!line)
            break;
        memcpy(line, key, len + 1);
        *redraw |= line_redraws(line, len);
        if (queue_line(j, line, len, FROM_KEYS) < 0)
            break;
        n++;
    }
    return n;
}

/* Reads what the console, the control room and the keys hold now
 * (timeout_ms: how long to wait for the first line, < 0 without limit);
 * returns 1 when a line that redraws arrived.  Waiting on more than one,
 * or on the keys, they are polled in slices of 10 ms. */
static int read_channel(struct job *j, int timeout_ms)
{
    int redraw = 0, got = 0;
    for (;;) {
        int console = j->chan && !j->eof, keys = j->rank == 0 && j->disp != NULL;
        int slice = timeout_ms < 0 && (keys || (console && j->http)) ? 10 : timeout_ms;
        if (keys)
            got += read_keys(j, console || j->http ? 0 : slice, &redraw);
        if (console)
            got += read_console(j, slice, &redraw);
        if (j->http)
            got += read_http(j, console || j->eof ? 0 : slice, &redraw);
        if (got || timeout_ms >= 0 || j->eof || !(console || j->http || keys))
            break;
    }
    return redraw;
}

/* The stop hook proper (stop_hook): 1 when a command is waiting. */
static int command_waiting(struct job *j)
{
    if (j->rank == 0) {
        if ((!j->chan && !j->http && !j->disp) || j->eof)
            return 0;
        if (read_channel(j, 0)) {
            j->notified++;
            if (j->size > 1 && dist_notify(j->notified) < 0 && !j->fatal)
                j->fatal = -1;   /* reported after the pass */
            return 1;
        }
        return j->notified > j->applied;
    }
    uint32_t seq;
    int got = dist_notified(&seq);
    if (got < 0 && !j->fatal)
        j->fatal = -1;
    if (got == 1 && seq > j->notified)
        j->notified = seq;
    /* a notice at or below the applied count is stale (its commands came
     * with an earlier sync) */
    return j->notified > j->applied;
}

/* Asked before each brick: a waiting command stops the pass, and the
 * prefetch of the view it replaces stops with it (nothing of that
 * prediction is fetched after the command is seen). */
static int stop_hook(void *ctx)
{
    struct job *j = ctx;
    int stop = command_waiting(j);
    if (stop && j->pf_log)
        fprintf(j->pf_log, "C %d %lld\n", ++j->pf_epoch, (long long)fetcher_predict_left(j->fetch));
    if (stop)
        fetcher_predict_cancel(j->fetch);
    return stop;
}

/* {"stats":true}: every rank's last row, as JSON (rank 0; collective). */
static int stats_answer(struct job *j, int frame, int pass, int pictures, char **out)
{
    char line[STATS_LINE_MAX], *all = NULL;
    int rc = stats_format_row(&j->last, line, sizeof line);
    if (rc < 0)
        return rc;
    if (j->size > 1 && (rc = dist_gather_text(line, &all)) < 0)
        return rc;
    if (j->rank != 0)
        return 0;
    const char *rows = j->size > 1 ? all : line;
    /* each row's values, and per row each column's name, quotes, colon,
     * comma and the braces */
    size_t names = 0, nrows = 1;
    for (int c = 0; c < STATS_NCOLS; c++)
        names += strlen(stats_column(c)->name) + 4;
    for (const char *q = rows; *q; q++)
        nrows += *q == '\n';
    size_t cap = strlen(rows) + nrows * (names + 3) + 256;
    char *buf = malloc(cap);
    if (!buf) {
        free(all);
        return bw_error(BW_ENOMEM, "stats: no memory");
    }
    size_t o = (size_t)snprintf(buf, cap, "{\"frame\":%d,\"pass\":%d,\"pictures\":%d,\"ranks\":[",
                                frame, pass, pictures);
    const char *p = rows;
    for (int r = 0; *p; r++) {
        const char *e = strchr(p, '\n');
        size_t n = e ? (size_t)(e - p) : strlen(p);
        o += (size_t)snprintf(buf + o, cap - o, "%s{", r ? "," : "");
        const char *f = p;
        for (int c = 0; c < STATS_NCOLS; c++) {
            const char *comma = memchr(f, ',', n - (size_t)(f - p));
            size_t fl = comma ? (size_t)(comma - f) : n - (size_t)(f - p);
            o += (size_t)snprintf(buf + o, cap - o, "%s\"%s\":%.*s", c ? "," : "",
                                  stats_column(c)->name, (int)fl, f);
            f = comma ? comma + 1 : f + fl;
        }
        o += (size_t)snprintf(buf + o, cap - o, "}");
        p += n + (e != NULL);
    }
    snprintf(buf + o, cap - o, "]}\n");
    free(all);
    *out = buf;
    return 0;
}

/* Writes the last whole picture of this rank's tiles as NAME_c{col}_r{row}.png. */
static int write_snapshot(struct job *j, const char *name)
{
    const struct wall *w = &j->sc.wall;
    for (int t = 0; t < w->cols * w->rows; t++) {
        if (j->tile_owner[t] != j->rank || !j->have_shown)
            continue;
        char path[4096];
        snprintf(path, sizeof path, "%s/%s_c%d_r%d.png", j->a.out, name, t % w->cols,
                 t / w->cols);
        int rc = image_write_png_rgba8(j->shown[t], w->tile_w, w->tile_h, path);
        if (rc < 0)
            return rc;
    }
    return 0;
}

/* Publishing a whole pass: the 8-bit copy that snapshots write. */
static int keep_shown(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    for (int t = 0; t < w->cols * w->rows; t++) {
        if (j->tile_owner[t] != j->rank)
            continue;
        memcpy(j->shown[t], job_tile_rgba8(j, t), (size_t)w->tile_w * (size_t)w->tile_h * 4);
    }
    j->have_shown = 1;
    return 0;
}

/* ---- windows on the wall (--display) ---- */

/* This rank's windows: one per tile it draws, on the X display of its
 * tiles (one per rank: wall_assign_tiles), keys on rank 0's first. */
int job_open_display(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    const char *xd = "";
    if (!(j->disp_tiles = malloc(sizeof *j->disp_tiles * (size_t)(w->cols * w->rows))))
        return bw_error(BW_ENOMEM, "no memory");
    for (int t = 0; t < w->cols * w->rows; t++)
        if (j->tile_owner[t] == j->rank) {
            const struct wall_display *d = wall_display_of(w, t % w->cols, t / w->cols);
            if (j->ndisp == 0 && d)
                xd = d->display;
            j->disp_tiles[j->ndisp++] = t;
        }
    if (!(j->disp = display_open(w, j->disp_tiles, j->ndisp, xd, j->rank == 0)))
        return -1;
    return 0;
}

/* Shows the pass just published (keep_shown) on every window of the wall
 * at once: each rank draws its windows' back buffers, all meet at a
 * barrier, then each swaps -- so no window shows a pass before every
 * tile has it.  Logs, unless --quiet, the moment the pass was ready here
 * and when its swap began and ended (bw_now(), one clock on one host),
 * the record tests/display.sh checks.  Collective. */
static int show_pass(struct job *j, int frame, int pass)
{
    int rc = 0;
    for (int i = 0; i < j->ndisp && rc == 0; i++)
        rc = display_draw(j->disp, i, j->shown[j->disp_tiles[i]]);
    double ready = bw_now();
    int ok = rc == 0;
    if (j->size > 1 && !dist_all_ok(ok))   /* the barrier, and a failure anywhere */
        return rc < 0 ? rc : bw_error(BW_EIO, "--display: another rank failed to draw");
    if (rc < 0)
        return rc;
    double t0 = bw_now();
    if ((rc = display_swap(j->disp)) < 0)
        return rc;
    if (!j->a.quiet)
        bw_log("display: frame %d pass %d: %d windows, ready %.6f, swap %.6f to %.6f", frame,
               pass, j->ndisp, ready, t0, bw_now());
    if (j->rank != 0)   /* rank 0 reads its windows' events with the commands */
        display_poll(j->disp, 0, NULL, 0);
    return 0;
}

/* ---- the control room (--http) ---- */

#define PREVIEW_MAX_W 1024

/* The preview's geometry and buffers (every rank: its tiles' blocks; rank
 * 0: the picture). */
int job_open_preview(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    size_t most = 0;
    int rc = preview_init(&j->pv, wall_canvas_w(w), wall_canvas_h(w), PREVIEW_MAX_W);
    if (rc < 0)
        return rc;
    for (int t = 0; t < w->cols * w->rows; t++) {
        int64_t x0, y0;
        int bx, by, bw, bh;
        wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
        preview_block(&j->pv, x0, y0, w->tile_w, w->tile_h, &bx, &by, &bw, &bh);
        most = (size_t)bw * (size_t)bh > most ? (size_t)bw * (size_t)bh : most;
    }
    if (!(j->pv_block = malloc(most * 4 + 4)) ||
        (j->rank == 0 && !(j->pv_img = malloc((size_t)j->pv.w * (size_t)j->pv.h * 4))))
        return bw_error(BW_ENOMEM, "--http: no memory for a %dx%d preview", j->pv.w, j->pv.h);
    if (j->rank == 0)
        preview_clear(&j->pv, j->pv_img);
    return 0;
}

/* Rank 0: the control room, told what its page shows first (the canvas and
 * preview sizes, the TF and settings the session starts with, the
 * histogram).  NULL with the message recorded. */
struct http_server *job_open_http(struct job *j)
{
    const struct wall *w = &j->sc.wall;
    struct http_server *srv = NULL;
    struct histo h;
    struct control_cmd c = {.kind = CONTROL_TF};
    char *hist = NULL, *tf = NULL, *info = NULL;
    size_t tlen = 0;
    c.tf = j->sc.tf;   /* borrowed: encoded, never freed here */
    if (histo_store(j->s, -1, &h) < 0 || histo_json(&h, &hist) < 0 ||
        control_cmd_encode(&c, &tf, &tlen) < 0)
        goto out;
    size_t cap = tlen + 512;
    if (!(info = malloc(cap))) {
        bw_error(BW_ENOMEM, "--http: no memory");
        goto out;
    }
    /* tf holds {"tf":MAP}; the page wants MAP */
    snprintf(info, cap, "{\"canvas\":[%lld,%lld],\"preview\":[%d,%d],\"tiles\":[%d,%d],"
             "\"tile_px\":[%d,%d],\"mullion_px\":[%d,%d],\"ranks\":%d,\"sampling\":%.17g,"
             "\"lod_error\":%.17g,\"tf\":%.*s}", (long long)wall_canvas_w(w),
             (long long)wall_canvas_h(w), j->pv.w, j->pv.h, w->cols, w->rows, w->tile_w,
             w->tile_h, w->mullion_x, w->mullion_y, j->size, j->a.sampling, j->a.lod_error,
             (int)(tlen - 7), tf + 6);
    srv = http_open(j->a.http, info, hist);
    if (srv && j->a.http_token && http_set_token(srv, j->a.http_token) < 0) {
        http_close(srv);
        srv = NULL;
    }
out:
    free(hist);
    free(tf);
    free(info);
    return srv;
}

/* After a pass is published (keep_shown): every rank cuts the preview
 * blocks of its tiles and sends them to rank 0, which pastes them in and
 * hands the picture and the pass's event to the control room.
 * Collective. */
static int publish_preview(struct job *j, int frame, int pass)
{
    const struct wall *w = &j->sc.wall;
    int rc = 0;
    for (int t = 0; t < w->cols * w->rows && rc == 0; t++) {
        int owner = j->tile_owner[t];
        int64_t x0, y0;
        int bx, by, bw, bh;
        if (owner != j->rank && j->rank != 0)
            continue;
        wall_tile_origin(w, t % w->cols, t / w->cols, &x0, &y0);
        preview_block(&j->pv, x0, y0, w->tile_w, w->tile_h, &bx, &by, &bw, &bh);
        size_t n = (size_t)bw * (size_t)bh * 4;
        if (n == 0)
            continue;
        if (owner == j->rank)
            preview_downscale(&j->pv, j->shown[t], x0, y0, w->tile_w, w->tile_h, j->pv_block);
        if (owner == j->rank && j->rank != 0) {
            rc = dist_send_bytes(0, t, j->pv_block, n);
        } else if (j->rank == 0) {
            if (owner != 0)
                rc = dist_recv_bytes(owner, t, j->pv_block, n);
            if (rc == 0)
                preview_paste(&j->pv, j->pv_img, bx, by, bw, bh, j->pv_block);
        }
    }
    if (rc == 0 && j->rank == 0 &&
        http_publish(j->http, frame, pass, j->pv_img, j->pv.w, j->pv.h) < 0)
        bw_log("--http: %s", bw_errmsg());
    return rc;
}

/* A record command from the control room may name only a file inside
 * --out (the browser is not trusted with the file system): its path, a
 * plain name (A-Z a-z 0-9 . _ -, not starting with '.'), becomes OUT/NAME.
 * 0, or -1 with the refusal in err. */
static int http_record_path(struct job *j, struct control_cmd *c, char *err, size_t n)
{
    if (c->kind != CONTROL_RECORD || !c->record)
        return 0;
    const char *s = c->record;
    size_t len = strlen(s), ok = s[0] != '.' && len <= 255;
    for (size_t i = 0; ok && i < len; i++)
        ok = (s[i] >= 'a' && s[i] <= 'z') || (s[i] >= 'A' && s[i] <= 'Z') ||
             (s[i] >= '0' && s[i] <= '9') || s[i] == '.' || s[i] == '_' || s[i] == '-';
    if (!ok) {
        snprintf(err, n, "field 'record': from the control room a file name in --out "
                 "(A-Z a-z 0-9 . _ -, not starting with '.', at most 255), got \"%.200s\"", s);
        return -1;
    }
    size_t cap = strlen(j->a.out) + len + 2;
    char *p = malloc(cap);
    if (!p) {
        snprintf(err, n, "field 'record': no memory");
        return -1;
    }
    snprintf(p, cap, "%s/%s", j->a.out, s);
    free(c->record);
    c->record = p;
    return 0;
}

/*
 * The sync point of the live session (collective).  Rank 0 takes what the
 * channel holds (waiting for a first line when idle), validates each line,
 * and broadcasts the valid ones, canonical, one per line; every rank applies
 * them in order; rank 0 answers each line.  *redraw: a command changed the
 * picture (restart at pass 0); *moved: one moved the camera; *quit.
 */
static int sync_commands(struct job *j, int idle, int frame, int pass, int pictures, int *redraw,
                         int *moved, int *quit)
{
    char *batch = NULL;
    size_t blen = 0;
    int rc = 0;
    *redraw = *moved = 0;
    char (*answers)[CONTROL_ANSWER_MAX] = NULL;
    int nlines = 0;
    if (j->rank == 0) {
        if (!j->eof)
            read_channel(j, idle && j->nqueue == 0 ? -1 : 0);
        nlines = (int)j->nqueue;
        answers = calloc((size_t)(nlines + 1), sizeof *answers);
        size_t cap = 64;
        batch = malloc(cap);
        if (!answers || !batch) {
            rc = bw_error(BW_ENOMEM, "control: no memory");
            nlines = 0;
        } else {
            /* first line: the notices sent so far, which this batch answers */
            blen = (size_t)snprintf(batch, cap, "%u\n", (unsigned)j->notified);
        }
        for (int i = 0; i < nlines; i++) {
            struct control_cmd c;
            char err[CONTROL_ANSWER_MAX - 32], *enc = NULL;
            size_t elen = 0;
            if (!j->queue[i].line) {
                snprintf(err, sizeof err, "line longer than %d bytes (%zu seen)",
                         CONTROL_MAX_LINE, j->queue[i].len);
                control_answer_error(err, answers[i], sizeof answers[i]);
                continue;
            }
            if (control_parse(j->queue[i].line, j->queue[i].len, &c, err, sizeof err) < 0) {
                control_answer_error(err, answers[i], sizeof answers[i]);
                continue;
            }
            if (j->queue[i].req && j->queue[i].req != FROM_KEYS &&
                http_record_path(j, &c, err, sizeof err) < 0) {
                control_cmd_free(&c);
                control_answer_error(err, answers[i], sizeof answers[i]);
                continue;
            }
            int e = control_cmd_encode(&c, &enc, &elen);
            control_cmd_free(&c);
            if (e < 0) {
                control_answer_error(bw_errmsg(), answers[i], sizeof answers[i]);
                continue;
            }
            char *nb = blen + elen + 2 > cap ? realloc(batch, cap = 2 * (blen + elen + 2)) : batch;
            if (!nb) {
                free(enc);
                control_answer_error("no memory", answers[i], sizeof answers[i]);
                continue;
            }
            batch = nb;
            memcpy(batch + blen, enc, elen);
            blen += elen;
            batch[blen++] = '\n';
            free(enc);
            control_answer_ok(answers[i], sizeof answers[i]);
        }
        if (j->eof && nlines == 0 && idle) {
            /* end of input: quit once the current picture is done */
            static const char q[] = "{\"quit\":true}\n";
            char *nb = realloc(batch, blen + sizeof q);
            if (nb) {
                batch = nb;
                memcpy(batch + blen, q, sizeof q - 1);
                blen += sizeof q - 1;
            }
        }
    }
    if (j->size > 1) {
        int e = dist_bcast_bytes(&batch, &blen);
        if (e < 0 && rc == 0)
            rc = e;
    }
    /* every rank applies the batch in order */
    size_t o = 0;
    int k = 0;
    if (rc == 0 && blen > 0) {
        char *e = memchr(batch, '\n', blen);
        j->applied = (uint32_t)strtoul(batch, NULL, 10);
        if (j->notified < j->applied)
            j->notified = j->applied;
        o = e ? (size_t)(e - batch) + 1 : blen;
    }
    while (rc == 0 && o < blen) {
        char *e = memchr(batch + o, '\n', blen - o);
        size_t n = e ? (size_t)(e - (batch + o)) : blen - o;
        struct control_cmd c;
        char err[256];
        if (control_cmd_decode(batch + o, n, &c, err, sizeof err) < 0) {
            rc = bw_error(BW_EARG, "control: a broadcast command did not decode: %s", err);
            break;
        }
        o += n + 1;
        int ch = steer_apply(&j->st, &c);
        if (ch < 0) {
            /* refused by the state (e.g. an orbit onto the view up) */
            if (j->rank == 0)
                bw_log("control: %s", bw_errmsg());
            ch = 0;
        }
        if (ch & STEER_TF)
            rc = renderer_set_tf(j->r, &c.tf);
        if (ch & STEER_SAMPLING)
            rc = renderer_set_sampling(j->r, j->st.sampling);
        if (ch & STEER_CLIP)
            renderer_set_clip(j->r, &j->st.clip);
        *redraw |= ch != 0;
        *moved |= (ch & STEER_VIEW) != 0;
        if (c.kind == CONTROL_QUIT)
            *quit = 1;
        else if (c.kind == CONTROL_SNAPSHOT)
            rc = write_snapshot(j, c.snapshot);
        else if (c.kind == CONTROL_RECORD && j->rank == 0) {
            if (j->rec && (rc = path_record_close(j->rec)) < 0)
                bw_log("control: record: %s", bw_errmsg());
            j->rec = NULL;
            rc = 0;
            if (c.record && !(j->rec = path_record_open(c.record)))
                bw_log("control: record: %s", bw_errmsg());
            else if (j->rec)
                rc = path_record_add(j->rec, &j->st.cam, bw_now() - j->t_start);
        } else if (c.kind == CONTROL_STATS) {
            char *ans = NULL;
            rc = stats_answer(j, frame, pass, pictures, &ans);
            if (rc == 0 && j->rank == 0) {
                /* the stats answer replaces the ok of the k-th valid line
                 * (a valid line's answer is an ok, or an earlier stats
                 * answer that replaced one: len (size_t)-1) */
                for (int i = 0, seen = 0; i < nlines; i++)
                    if ((j->queue[i].len == (size_t)-1 || !strncmp(answers[i], "{\"ok\"", 5)) &&
                        seen++ == k) {
                        snprintf(answers[i], sizeof answers[i], "%s", "");
                        if (j->queue[i].line) {
                            free(j->queue[i].line);
                            j->queue[i].line = ans;   /* sent below, in its turn */
                            j->queue[i].len = (size_t)-1;
                            ans = NULL;
                        }
                        break;
                    }
            }
            free(ans);
        }
        control_cmd_free(&c);
        k++;
    }
    if (j->rank == 0) {
        for (int i = 0; i < nlines; i++) {
            const char *ans = j->queue[i].len == (size_t)-1 ? j->queue[i].line : answers[i];
            if (j->queue[i].req == FROM_KEYS) {   /* a key: only a refusal is said */
                if (ans && strncmp(ans, "{\"ok\"", 5))
                    bw_log("display: a key's command was refused: %s", ans);
            } else if (j->queue[i].req) {   /* the control room's request gets its own answer */
                http_answer(j->http, j->queue[i].req, ans ? ans : "");
            }
            else if (ans && *ans)
                control_reply(j->chan, ans);
            free(j->queue[i].line);
        }
        j->nqueue = 0;
    }
    free(answers);
    free(batch);
    return rc;
}

/*
 * The live session: frames are pictures completed; each draws pass 0 (at
 * 1/motion_scale density after a camera move) up to the cut's deepest
 * pass (or the frame budget's), syncing commands after every pass.  A
 * command that changes the picture aborts the pass on every rank (stop
 * hook) and the frame restarts at pass 0.
 */
/* Live prefetch: the next view extrapolated from the last motion (the
 * camera's position and focal point moved again by as much as since the
 * view before; view up kept).  No motion, no prediction. */
static int predict_live(struct job *j, const double vlo[3], const double vhi[3])
{
    struct camera cur = j->st.cam, prev = j->prev_cam;
    int had = j->have_prev_cam, moved = 0;
    j->prev_cam = cur;
    j->have_prev_cam = 1;
    j->have_pred = 0;
    fetcher_predict_cancel(j->fetch);
    if (!j->a.prefetch || !had)
        return 0;
    struct steer next = j->st;
    for (int a = 0; a < 3; a++) {
        double dp = cur.position[a] - prev.position[a], df = cur.focal_point[a] - prev.focal_point[a];
        moved |= dp != 0 || df != 0;
        next.cam.position[a] = cur.position[a] + dp;
        next.cam.focal_point[a] = cur.focal_point[a] + df;
    }
    if (!moved)
        return 0;
    struct view v;
    if (steer_view(&next, vlo, vhi, &v) < 0) {
        bw_errclear();   /* an extrapolation that is no camera: no prediction */
        return 0;
    }
    return job_predict(j, &v, j->st.lod_error);
}

int job_steer_session(struct job *j)
{
    const struct args *a = &j->a;
    const struct wall *w = &j->sc.wall;
    double vlo[3], vhi[3];
    int rc, quit = 0, frame = 0, moved = 0, idle = 0;
    int shown_frame = -1, shown_pass = -1;   /* the last pass published */
    oct_volume_box(store_layout(j->s), vlo, vhi);
    if ((rc = steer_init(&j->st, &j->sc.cam, vlo, vhi, w->view_angle, wall_canvas_w(w),
                         wall_canvas_h(w), a->sampling, a->lod_error, &a->clip)) < 0)
        return rc;
    if (a->motion_scale > 1 && !(j->coarse = image_new(w->tile_w, w->tile_h)))
        return bw_error(BW_ENOMEM, "no memory");
    renderer_set_abort(j->r, stop_hook, j);
    j->t_start = bw_now();
    while (!quit) {
        int redraw = 0;
        if (idle) {
            if ((rc = sync_commands(j, 1, shown_frame, shown_pass, frame, &redraw, &moved,
                                    &quit)) < 0)
                return rc;
            if (!redraw)
                continue;
            idle = 0;
        }
        struct view v;
        if ((rc = steer_view(&j->st, vlo, vhi, &v)) < 0 ||
            (rc = job_build_cut(j, &v, j->st.lod_error)) < 0)
            return rc;
        fetcher_frame_begin(j->fetch);
        renderer_frame_begin(j->r);
        if ((rc = predict_live(j, vlo, vhi)) < 0 ||
            (rc = job_plan_readahead(j, &v, &j->cut, j->cut.deepest)) < 0)
            return rc;
        int last = j->cut.deepest;
        double t0 = bw_now();
        for (int p = 0; p <= last && !quit; p++) {
            double tp = bw_now();
            int step = p == 0 && moved && last > 0 ? a->motion_scale : 1, stop = 0;
            int ab = job_render_pass(j, frame, &v, p, step, p == last, 1);
            if (ab < 0)
                return ab;
            if (j->fatal)
                return bw_error(BW_EMPI, "control: a steering notice failed between ranks");
            /* agree on the pass: aborted anywhere means aborted everywhere */
            int any = ab == RENDER_ABORTED;
            if (j->size > 1 && (rc = dist_any(any, &any)) < 0)
                return rc;
            if (!any && (rc = job_over_budget(j, p, bw_now() - tp, bw_now() - t0, &stop)) < 0)
                return rc;
            int final = !any && (p == last || stop);
            if (!any) {
                for (int t = 0; t < w->cols * w->rows; t++)
                    if (j->tile_owner[t] == j->rank &&
                        (rc = job_write_held(j, t, frame, p, final)) < 0)
                        return rc;
                if ((rc = keep_shown(j)) < 0 || (rc = job_flush_stats(j)) < 0 ||
                    (a->http && (rc = publish_preview(j, frame, p)) < 0) ||
                    (j->disp && (rc = show_pass(j, frame, p)) < 0))
                    return rc;
                shown_frame = frame;
                shown_pass = p;
                if (final && j->rank == 0 && j->rec &&
                    path_record_add(j->rec, &j->st.cam, bw_now() - j->t_start) < 0)
                    bw_log("control: record: %s", bw_errmsg());
            }
            if ((rc = sync_commands(j, 0, shown_frame, shown_pass, frame + final, &redraw,
                                    &moved, &quit)) < 0)
                return rc;
            if (final) {
                /* a whole picture: the next one is a new frame */
                frame++;
                moved = redraw ? moved : 0;
                idle = !redraw;
                break;
            }
            if (redraw || any)
                break;   /* restart at pass 0 with what the commands changed */
        }
    }
    if (j->rec) {
        rc = path_record_close(j->rec);
        j->rec = NULL;
        if (rc < 0)
            return rc;
    }
    return 0;
}

