/*
 * display.h - windows on the wall (--display): one borderless SDL2 window
 * per tile a rank shows, on one X display, drawn into a back buffer and
 * shown together by display_swap.  The one file that includes SDL; linked
 * into brickwall-render only, and nothing here runs (no video is
 * initialised, no X server is needed) unless display_open is called.
 *
 * A pass is shown in two steps so that a caller can hold every rank of the
 * wall at a barrier between them: display_draw copies each tile's pixels
 * into its window's surface (nothing visible changes), display_swap hands
 * every surface to the X server at once and waits until it has them.
 *
 * Keys (only when opened with keys != 0, on the first window): arrows
 * orbit, + and - zoom, q (or Escape, or closing a window) quits; each comes
 * back from display_poll as one control-protocol line (control.h), so it
 * takes the same path as a console's or the control room's command.
 *
 * Threads: call everything from the thread that called display_open.
 */
#ifndef DISPLAY_H
#define DISPLAY_H

#include "wall.h"

#include <stddef.h>
#include <stdint.h>

struct display;

/* Degrees an arrow key orbits and the factor + zooms by (- by its
 * inverse). */
#define DISPLAY_ORBIT_DEG 5.0
#define DISPLAY_ZOOM 1.25

/* Opens the windows of the n tiles tiles[] (indexes row * cols + col of
 * wall w, ascending) on X display xdisplay ("" or NULL: $DISPLAY; set as
 * $DISPLAY before video starts, so one process serves one X display), each
 * tile_w x tile_h at wall_window_pos, titled "brickwall tile c{col} r{row}",
 * black until the first swap.  keys: the first window takes keys.  NULL
 * with the message recorded (naming the X display and SDL's reason) when
 * video or a window cannot start; n may be 0 (no window, no video). */
struct display *display_open(const struct wall *w, const int *tiles, int n,
                             const char *xdisplay, int keys);
/* Copies tile i's (0 <= i < n, the order of tiles[]) 8-bit RGBA pixels,
 * tile_w x tile_h, rows top down, into its window's back buffer; alpha is
 * not shown.  0, or -BW_EIO with SDL's reason. */
int display_draw(struct display *d, int i, const uint8_t *rgba);
/* Shows what display_draw put in every window, and waits until the X
 * server has it.  0, or -BW_EIO with SDL's reason. */
int display_swap(struct display *d);
/* Handles window events (a window uncovered is shown again) and, when the
 * display takes keys, the first key command: waits at most timeout_ms
 * (0: only what is queued) for one and writes it as a control-protocol
 * line (no newline) into line (cap bytes).  Returns 1 with a line, 0 when
 * none came. */
int display_poll(struct display *d, int timeout_ms, char *line, size_t cap);
/* Closes the windows and stops video.  NULL is fine. */
void display_close(struct display *d);

#endif
