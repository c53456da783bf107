/* fuzz_wall - libFuzzer harness for wall JSON files (src/wall.c): the input
 * is written as wall.json and read by wall_parse; a wall that parses must
 * keep wall.h's promises (at least one tile of at least one pixel,
 * mullions >= 0, canvas axes below 2^31, view angle 0 or in (0, 180)). */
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
    return 0;
}
