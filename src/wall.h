/*
 * wall.h - display wall configuration: tiles, pixels, mullions.
 *
 * The virtual canvas is cols*w + (cols-1)*mx by rows*h + (rows-1)*my pixels;
 * tile (c, r) shows the canvas rectangle starting at (c*(w+mx), r*(h+my)),
 * columns from the left, rows from the top.  Mullion pixels are never shown:
 * the picture runs on behind the bezels.
 */
#ifndef WALL_H
#define WALL_H

#include <stdint.h>

#define WALL_HOST_MAX 256     /* bytes of a host name, with its NUL */
#define WALL_XDISPLAY_MAX 64  /* bytes of an X display name, with its NUL */

/* Where one tile is shown with --display (an entry of "displays"). */
struct wall_display {
    int col, row;                   /* the tile */
    char host[WALL_HOST_MAX];       /* the host driving it; "" = rank 0's */
    char display[WALL_XDISPLAY_MAX];/* X display name; "" = $DISPLAY */
    int has_window;                 /* "window" given: */
    int x, y;                       /* the window's top-left on its screen */
};

struct wall {
    char name[64];          /* preset name or file name */
    int cols, rows;         /* tiles */
    int tile_w, tile_h;     /* pixels per tile */
    int mullion_x, mullion_y; /* pixels hidden between tiles */
    double view_angle;      /* vertical FOV of the whole canvas, degrees;
                               0 when the wall does not say */
    int ndisplays;          /* entries of "displays" (0: none given) */
    struct wall_display *displays;  /* malloc'ed, owned: wall_free() */
};

/* Parses spec: a preset ("desktop" 1x1 of 1920x1080, "2x2" 2x2 of 512x384
 * with 16 px mullions, "lambdatable" 3x2 of 2560x1600, "lambdavision" 11x5
 * of 1600x1200) or a JSON file with "tiles": [cols, rows], "tile_px": [w, h],
 * and either "mullion_px": [mx, my] or "mullion_mm": [mx, my] together with
 * "tile_mm": [w_mm, h_mm] (pixel pitch = tile mm / tile px, rounded to whole
 * pixels), optional "view_angle", and optional "displays": an array of
 * {"tile": [col, row], "host": "node3", "display": ":0.0", "window": [x, y]}
 * (only "tile" required; each tile at most once; a display name is
 * [HOST]:N or [HOST]:N.S).  Returns 0, or -BW_EARG / -BW_EIO / -BW_EFORMAT
 * with a message naming the file, field and value; on failure *w is left
 * alone.  A parsed wall owns its displays: release with wall_free. */
int wall_parse(const char *spec, struct wall *w);
/* Frees what wall_parse allocated (the displays); NULL and presets are
 * fine.  The wall's fields other than the displays stay valid. */
void wall_free(struct wall *w);

/* The "displays" entry of tile (col, row), or NULL when it has none. */
const struct wall_display *wall_display_of(const struct wall *w, int col, int row);
/* Where the window of tile (col, row) opens on its X screen: its entry's
 * "window", else where its column and row put it (col * tile_w,
 * row * tile_h: screens side by side, no mullions). */
void wall_window_pos(const struct wall *w, int col, int row, int *x, int *y);

/*
 * The tiles of --display, dealt to the ranks by host: owner[t] (t = row *
 * cols + col) gets the rank that shows tile t.  hosts[r] is the host name
 * rank r runs on (nranks of them; names match when equal, or when one is
 * the other up to its first '.').  A tile's host is its entry's "host",
 * else rank 0's; its X display is its entry's "display", else "" ($DISPLAY).
 * Each rank serves one X display: the displays a host drives (in the order
 * of their first tiles) take its ranks in turn (rank order), and the tiles
 * of one display are dealt round-robin (tile order) over the ranks serving
 * it.  Without "displays" entries and on one host this is t mod nranks.
 * Every rank computes the same table from the same hosts.  Returns 0, or
 * -BW_EARG naming the wall, the field and the host when a host runs no rank
 * or drives more X displays than it runs ranks.
 */
int wall_assign_tiles(const struct wall *w, int nranks, const char *const *hosts, int *owner);

int64_t wall_canvas_w(const struct wall *w);
int64_t wall_canvas_h(const struct wall *w);
/* Canvas pixel of the top-left corner of tile (col, row). */
void wall_tile_origin(const struct wall *w, int col, int row, int64_t *x0,
                      int64_t *y0);

#endif
