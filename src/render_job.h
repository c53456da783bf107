/*
 * render_job.h - brickwall-render's own state, shared by its three files
 * and by nothing else (they are not in libbrickwall.a):
 *
 *   render_main.c  main(), the options, the job's setup and teardown, the
 *                  batch frames and their passes, tiles, stats and mosaic;
 *   render_plan.c  what a frame draws and fetches: the level-of-detail
 *                  cut, the owners' readahead hints and the prediction of
 *                  the next view for prefetch;
 *   render_live.c  the live session (--control, --http, --display): the
 *                  command channel, the windows, the preview and the
 *                  steering loop.
 *
 * One job a process, made and freed by main().  The functions return 0 or
 * a negative project error code with the message recorded (bw.h) unless
 * they say otherwise.  Those that say "collective" must be called by
 * every rank in the same order.  Output: the tiles and --stats files; the
 * live session's answers on its channel (stdout with --control stdin);
 * and, from job_render_pass, rank 0's progress notes on long frames
 * (stderr, not with --quiet).
 */
#ifndef RENDER_JOB_H
#define RENDER_JOB_H

#include "control.h"
#include "dist.h"
#include "display.h"
#include "fetch.h"
#include "http.h"
#include "image.h"
#include "lod.h"
#include "path.h"
#include "preview.h"
#include "render.h"
#include "scene.h"
#include "stats.h"
#include "steer.h"
#include "store.h"

#include <stdint.h>
#include <stdio.h>

/* The command line (parse_args, render_main.c). */
struct args {
    const char *store, *wall, *camera, *tf, *out, *stats, *shard_dir, *log_dir;
    int frames, max_frames, level, png16, exr, mosaic, bezels, tf_rescale, device, quiet;
    int have_window;
    double window[2];       /* --window CENTER,WIDTH, input units */
    double sampling, ert, lod_error, frame_budget_ms, opacity_unit;
    int progressive, motion_scale;
    struct render_clip clip;
    const char *control, *path, *http, *http_token;
    int display;             /* --display: windows on the wall */
    int live;                /* --control, --http or --display: the live session */
    size_t device_mem, ram_mem;
    enum bwcl_bricks bricks;
    float bg[3];
    int empty_skip;
    int classify, jitter, preint_n;
    int prefetch;            /* --prefetch on|off */
    int readahead;           /* --readahead on|off */
    int node_read;           /* --node-read on|off */
    int page_auto;           /* --page-mem auto (the default) */
    size_t page_mem;         /* --page-mem SIZE; 0: off */
    int direct_io;           /* --direct-io: reader threads, 0 = off */
    enum store_scalar opacity_from;  /* colour stores: the TF's scalar */
};

struct hint;   /* a readahead record (render_plan.c) */

struct job {
    struct args a;
    int rank, size;
    size_t page_budget;      /* --page-mem's, per rank (0: off) */
    struct store *s;
    struct scene sc;
    struct fetcher *fetch;
    struct dist_mem *mem;
    struct renderer *r;
    /* Tile memory: every tile is rendered into the one float image `work`.
     * A batch frame drawn in one pass (no --progressive, --frame-budget or
     * live session: "direct") writes it at once, keeping only an 8-bit
     * copy per own tile when there is a mosaic (rgba8).  Otherwise the
     * pass must be complete on every rank before it is published, so each
     * own tile waits in the compact form its files take: held[t], packed
     * as the PNG stores it (8 or 16 bits), half[t] with --exr, and an
     * 8-bit copy in rgba8[t] only where held is 16-bit and the mosaic or
     * a live session needs one.  The buffers are made once and reused by
     * every pass and frame.  Per rank, over T own tile pixels and P pixels
     * of one tile: 16 P (work) + T x (4, or 8 with --png16; + 8 with
     * --exr; + 4 with --png16 and a mosaic or live session; + 4 in a live
     * session: shown) + 16 P / motion_scale^2 (coarse, live) bytes, plus
     * one band of the mosaic on rank 0 and the device's tile buffers. */
    struct image *work;
    uint8_t **held;          /* per own tile, not direct: the pass's PNG bytes */
    uint16_t **half;         /* per own tile, not direct, with --exr */
    uint8_t **rgba8;         /* per own tile, 8-bit RGBA (see above) */
    struct image *coarse;    /* the pass drawn at 1/motion_scale density */
    uint8_t **shown;         /* per own tile: 8-bit RGBA of the last whole pass */
    int have_shown;          /* shown holds a pass (one was published) */
    int mosaic_w, mosaic_h;  /* the --mosaic picture (streamed: write_mosaic) */
    FILE *stats;             /* rank 0: the --stats file, a row per rank and pass */
    char *rows;              /* this rank's rows not yet gathered */
    size_t rows_len, rows_cap;
    struct stats_row last;   /* this rank's last row (for {"stats":true}) */
    double anon_peak;        /* highest RssAnon sampled in the pass */
    /* level of detail (--level not given) */
    int lod;
    struct lod_history hist;
    struct lod_cut cut;
    /* prefetch by coherence: the next frame's cut (built from a copy of
     * hist, so the current history is untouched) and bricks */
    struct lod_history hist_next;
    struct lod_cut cut_next;
    struct cull_list tile_next, pred;
    struct camera prev_cam;  /* live: the camera of the frame before */
    int64_t *ra_ids, ra_cap; /* owner readahead plan (plan_readahead) */
    struct hint *hint, *hrecv;   /* this rank's hints, and those sent to it */
    int64_t nhint, hint_cap, hrecv_cap;
    int *hcount;             /* hints for each rank (assign_tiles) */
    uint64_t ra_seen;        /* readahead_bytes at the last stats row */
    struct view pred_view;   /* the view predict() predicted, when have_pred */
    int have_pred;
    FILE *pf_log;            /* BRICKWALL_PREFETCH_LOG (setup_render) */
    int pf_epoch;            /* passes a command stopped so far */
    float *ra_pos;
    int have_prev_cam;
    struct lod_tiles lt;
    double (*tile_rect)[4];
    int *tile_owner;         /* per tile index: the rank drawing it */
    char *hosts;             /* --display: every rank's host (dist_hostnames) */
    struct display *disp;    /* --display: this rank's windows */
    int *disp_tiles, ndisp;  /* the tiles of those windows, in order */
    struct cam_path *path;
    /* live session */
    struct steer st;
    struct control_chan *chan;
    struct path_recorder *rec;
    double t_start;
    uint32_t notified;       /* rank 0: the last notice sent; others: received */
    uint32_t applied;        /* commands applied (same on every rank) */
    int eof;                 /* rank 0: the control input ended */
    int fatal;               /* a notice failed in the stop hook (MPI error) */
    struct queued {          /* rank 0: lines read, not yet handed out */
        char *line;
        size_t len;
        struct http_req *req;     /* the line's HTTP request; NULL: console */
    } *queue;
    int64_t nqueue, cap_queue;
    /* --http: the control room (rank 0) and the preview (every rank) */
    struct http_server *http;
    struct preview pv;
    uint8_t *pv_img;         /* rank 0: the preview picture */
    uint8_t *pv_block;       /* one tile's block */
};

/* ---- render_main.c ---- */

/* One pass of frame `frame` (view v) on this rank's tiles; pass < 0: the
 * fixed --level; step > 1: at 1/step density.  Writes the tiles, or with
 * `defer` holds them for job_write_held(), and appends the stats row.
 * 0, RENDER_ABORTED (the stop hook said a command waits), or an error. */
int job_render_pass(struct job *j, int frame, const struct view *v, int pass, int step,
                    int final, int defer);
/* Writes own tile t, held by a deferred pass, as that pass's files. */
int job_write_held(struct job *j, int t, int frame, int pass, int final);
/* Own tile t as 8-bit RGBA, owned by the job. */
const uint8_t *job_tile_rgba8(const struct job *j, int t);
/* Collective: the stats rows since the last call, appended to --stats by
 * rank 0. */
int job_flush_stats(struct job *j);
/* Collective: *stop = 1 when pass p + 1 would end the frame after
 * --frame-budget (pass p took pass_s, the frame so far frame_s). */
int job_over_budget(struct job *j, int p, double pass_s, double frame_s, int *stop);

/* ---- render_plan.c ---- */

/* The level-of-detail cut of view v into j->cut (updating j->hist): the
 * same on every rank. */
int job_build_cut(struct job *j, const struct view *v, double lod_error);
/* Collective: sends each owner the bricks this rank will fetch for view v
 * (cut c's pass `pass`; c NULL: the fixed level) and then for the
 * predicted view, and plans this rank's readahead from what it receives.
 * Nothing without --readahead. */
int job_plan_readahead(struct job *j, const struct view *v, const struct lod_cut *c, int pass);
/* Hands the fetcher the bricks this rank's tiles draw in view `next`
 * (prefetch by coherence); nothing without --prefetch. */
int job_predict(struct job *j, const struct view *next, double lod_error);

/* ---- render_live.c ---- */

/* This rank's windows (--display). */
int job_open_display(struct job *j);
/* The preview's buffers (--http). */
int job_open_preview(struct job *j);
/* Rank 0: the control room (--http); NULL with the message recorded. */
struct http_server *job_open_http(struct job *j);
/* Collective: the live session, until a quit command or the input's end. */
int job_steer_session(struct job *j);

#endif
