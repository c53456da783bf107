/* fuzz_wall - libFuzzer harness for wall JSON files (src/wall.c): the input
 * is written as wall.json and read by wall_parse; a wall that parses must
 * keep wall.h's promises (at least one tile of at least one pixel,
 * mullions >= 0, canvas axes below 2^31, view angle 0 or in (0, 180);
 * "displays" entries on tiles of the grid, each tile once, window positions
 * within +-1000000, and the tiles dealt by wall_assign_tiles to ranks that
 * exist). */
#include "fuzz_common.h"
#include "bw.h"
#include "wall.h"

#include <stdint.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct wall w;
    int64_t x0, y0;

    bw_errclear();
    if (wall_parse(fuzz_write("wall.json", data, size), &w) != 0) {
        FUZZ_CHECK(bw_errmsg()[0] != '\0', "wall_parse failed without a message");
        return 0;
    }
    FUZZ_CHECK(w.cols >= 1 && w.rows >= 1 && w.tile_w >= 1 && w.tile_h >= 1,
               "wall: an empty grid or tile");
    FUZZ_CHECK(w.mullion_x >= 0 && w.mullion_y >= 0, "wall: a negative mullion");
    FUZZ_CHECK(wall_canvas_w(&w) <= INT32_MAX && wall_canvas_h(&w) <= INT32_MAX,
               "wall: canvas axis of 2^31 px or more");
    FUZZ_CHECK(w.view_angle == 0 || (w.view_angle > 0 && w.view_angle < 180),
               "wall: view angle outside (0, 180)");
    wall_tile_origin(&w, w.cols - 1, w.rows - 1, &x0, &y0);
    FUZZ_CHECK(x0 + w.tile_w == wall_canvas_w(&w) && y0 + w.tile_h == wall_canvas_h(&w),
               "wall: the last tile does not end the canvas");
    FUZZ_CHECK(w.ndisplays >= 0 && w.ndisplays <= w.cols * w.rows &&
               (w.ndisplays == 0) == (w.displays == NULL), "wall: a bad displays table");
    for (int i = 0; i < w.ndisplays; i++) {
        const struct wall_display *d = &w.displays[i];
        FUZZ_CHECK(d->col >= 0 && d->col < w.cols && d->row >= 0 && d->row < w.rows,
                   "wall: a display entry off the grid");
        FUZZ_CHECK(wall_display_of(&w, d->col, d->row) == d, "wall: a tile listed twice");
        FUZZ_CHECK(!d->has_window || (d->x >= -1000000 && d->x <= 1000000 &&
                                      d->y >= -1000000 && d->y <= 1000000),
                   "wall: a window position out of range");
    }
    if ((int64_t)w.cols * w.rows <= 4096) {
        /* two ranks on the first display entry's host, one elsewhere */
        static int owner[4096];
        const char *hosts[3] = {"fuzzhost", "fuzzhost", "other"};
        if (w.ndisplays && w.displays[0].host[0])
            hosts[0] = hosts[1] = w.displays[0].host;
        if (wall_assign_tiles(&w, 3, hosts, owner) == 0) {
            for (int t = 0; t < w.cols * w.rows; t++)
                FUZZ_CHECK(owner[t] >= 0 && owner[t] < 3, "wall: a tile dealt to no rank");
        } else {
            FUZZ_CHECK(bw_errmsg()[0] != '\0', "wall_assign_tiles failed without a message");
        }
    }
    wall_free(&w);
    return 0;
}
