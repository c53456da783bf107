/*
 * display.c - the tiles' windows (display.h) with SDL2's window surfaces:
 * each window's surface is its back buffer (display_draw converts the tile's
 * RGBA into the surface's format), SDL_UpdateWindowSurface puts it on the
 * screen (XPutImage or XShmPutImage, then XSync on X11), so what the window
 * shows is exactly the tile's pixels: no scaling, no filtering, no GPU.
 */
#define _POSIX_C_SOURCE 200809L
#include "display.h"

#include "bw.h"

#include <SDL.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

struct display {
    int n, tile_w, tile_h, keys;
    SDL_Window **win;
    Uint32 key_window;      /* the window id that takes keys (0: none) */
    int video;              /* SDL video started */
    char name[WALL_XDISPLAY_MAX];  /* for messages: the X display */
};

struct display *display_open(const struct wall *w, const int *tiles, int n,
                             const char *xdisplay, int keys)
{
    struct display *d = calloc(1, sizeof *d);
    if (!d || (n > 0 && !(d->win = calloc((size_t)n, sizeof *d->win)))) {
        free(d);
        bw_error(BW_ENOMEM, "--display: no memory for %d windows", n);
        return NULL;
    }
    d->n = n;
    d->tile_w = w->tile_w;
    d->tile_h = w->tile_h;
    d->keys = keys;
    if (xdisplay && *xdisplay)
        snprintf(d->name, sizeof d->name, "%s", xdisplay);
    else
        snprintf(d->name, sizeof d->name, "%s", getenv("DISPLAY") ? getenv("DISPLAY") : "");
    if (n == 0)
        return d;
    /* SDL's X11 driver opens $DISPLAY: one X display per process */
    if (xdisplay && *xdisplay && setenv("DISPLAY", xdisplay, 1) != 0) {
        bw_error(BW_EIO, "--display: cannot set DISPLAY=%s", xdisplay);
        goto fail;
    }
    SDL_SetHint(SDL_HINT_NO_SIGNAL_HANDLERS, "1");   /* Ctrl-C stays a signal */
    /* X only (the wall names X displays); $SDL_VIDEODRIVER still overrides */
    SDL_SetHint(SDL_HINT_VIDEODRIVER, "x11");
    SDL_SetHint(SDL_HINT_VIDEO_ALLOW_SCREENSAVER, "1");
    if (SDL_Init(SDL_INIT_VIDEO) != 0) {
        bw_error(BW_EIO, "--display: X display '%s': cannot start video: %s", d->name,
                 SDL_GetError());
        goto fail;
    }
    d->video = 1;
    for (int i = 0; i < n; i++) {
        int col = tiles[i] % w->cols, row = tiles[i] / w->cols, x, y;
        char title[64];
        wall_window_pos(w, col, row, &x, &y);
        snprintf(title, sizeof title, "brickwall tile c%d r%d", col, row);
        d->win[i] = SDL_CreateWindow(title, x, y, w->tile_w, w->tile_h,
                                     SDL_WINDOW_BORDERLESS | SDL_WINDOW_SHOWN);
        SDL_Surface *s = d->win[i] ? SDL_GetWindowSurface(d->win[i]) : NULL;
        if (!s) {
            bw_error(BW_EIO, "--display: X display '%s': tile [%d, %d]: cannot open a %dx%d "
                     "window at %d,%d: %s", d->name, col, row, w->tile_w, w->tile_h, x, y,
                     SDL_GetError());
            goto fail;
        }
        SDL_FillRect(s, NULL, SDL_MapRGB(s->format, 0, 0, 0));
        SDL_UpdateWindowSurface(d->win[i]);
    }
    if (keys)
        d->key_window = SDL_GetWindowID(d->win[0]);
    return d;
fail:
    display_close(d);
    return NULL;
}

int display_draw(struct display *d, int i, const uint8_t *rgba)
{
    SDL_Surface *s = SDL_GetWindowSurface(d->win[i]);
    int rc = s ? 0 : -1;
    if (s && SDL_MUSTLOCK(s))
        rc = SDL_LockSurface(s);
    if (rc == 0) {
        /* the surface may be smaller while the window is being resized by
         * someone else: copy what fits */
        int w = s->w < d->tile_w ? s->w : d->tile_w, h = s->h < d->tile_h ? s->h : d->tile_h;
        rc = SDL_ConvertPixels(w, h, SDL_PIXELFORMAT_RGBA32, rgba, d->tile_w * 4,
                               s->format->format, s->pixels, s->pitch);
        if (SDL_MUSTLOCK(s))
            SDL_UnlockSurface(s);
    }
    if (rc != 0)
        return bw_error(BW_EIO, "--display: X display '%s': window %d: cannot draw: %s",
                        d->name, i, SDL_GetError());
    return 0;
}

int display_swap(struct display *d)
{
    for (int i = 0; i < d->n; i++)
        if (SDL_UpdateWindowSurface(d->win[i]) != 0)
            return bw_error(BW_EIO, "--display: X display '%s': window %d: cannot show: %s",
                            d->name, i, SDL_GetError());
    return 0;
}

/* The protocol line of a key, or NULL for a key that does nothing. */
static const char *key_line(SDL_Keycode k, char *buf, size_t cap)
{
    double az = 0, el = 0;
    switch (k) {
    case SDLK_LEFT: az = -DISPLAY_ORBIT_DEG; break;
    case SDLK_RIGHT: az = DISPLAY_ORBIT_DEG; break;
    case SDLK_UP: el = DISPLAY_ORBIT_DEG; break;
    case SDLK_DOWN: el = -DISPLAY_ORBIT_DEG; break;
    case SDLK_PLUS: case SDLK_EQUALS: case SDLK_KP_PLUS:
        snprintf(buf, cap, "{\"zoom\":%.17g}", DISPLAY_ZOOM);
        return buf;
    case SDLK_MINUS: case SDLK_KP_MINUS:
        snprintf(buf, cap, "{\"zoom\":%.17g}", 1.0 / DISPLAY_ZOOM);
        return buf;
    case SDLK_q: case SDLK_ESCAPE:
        snprintf(buf, cap, "{\"quit\":true}");
        return buf;
    default:
        return NULL;
    }
    snprintf(buf, cap, "{\"orbit\":{\"azimuth\":%g,\"elevation\":%g}}", az, el);
    return buf;
}

int display_poll(struct display *d, int timeout_ms, char *line, size_t cap)
{
    SDL_Event e;
    if (!d || !d->video) {
        struct timespec ts = {timeout_ms / 1000, (long)(timeout_ms % 1000) * 1000000L};
        if (timeout_ms > 0)
            nanosleep(&ts, NULL);
        return 0;
    }
    Uint32 until = SDL_GetTicks() + (Uint32)(timeout_ms > 0 ? timeout_ms : 0);
    for (;;) {
        int left = (int)(until - SDL_GetTicks());
        int got = left > 0 ? SDL_WaitEventTimeout(&e, left) : SDL_PollEvent(&e);
        if (!got)
            return 0;
        if (e.type == SDL_WINDOWEVENT && e.window.event == SDL_WINDOWEVENT_EXPOSED) {
            SDL_Window *win = SDL_GetWindowFromID(e.window.windowID);
            if (win)
                SDL_UpdateWindowSurface(win);
        } else if (d->keys && e.type == SDL_WINDOWEVENT &&
                   e.window.event == SDL_WINDOWEVENT_CLOSE) {
            snprintf(line, cap, "{\"quit\":true}");
            return 1;
        } else if (d->keys && e.type == SDL_QUIT) {
            snprintf(line, cap, "{\"quit\":true}");
            return 1;
        } else if (d->keys && e.type == SDL_KEYDOWN && e.key.windowID == d->key_window &&
                   key_line(e.key.keysym.sym, line, cap)) {
            return 1;
        }
    }
}

void display_close(struct display *d)
{
    if (!d)
        return;
    for (int i = 0; i < d->n; i++)
        if (d->win && d->win[i])
            SDL_DestroyWindow(d->win[i]);
    if (d->video)
        SDL_Quit();
    free(d->win);
    free(d);
}
