/* fuzz_path - libFuzzer harness for camera paths (src/path.c): the input is
 * written as path.json and read by path_load.  A path that loads must have
 * at least 2 keyframes at times 0 .. 1; its cameras at 33 times and at
 * frame times are taken with path_camera and resolved with camera_view. */
#include "fuzz_common.h"
#include "bw.h"
#include "path.h"

#include <math.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const double lo[3] = {0, 0, 0}, hi[3] = {1, 1, 1};
    struct cam_path *p = NULL;
    struct camera c;
    struct view v;
    double t;
    int n;

    bw_errclear();
    if (path_load(fuzz_write("path.json", data, size), &p) != 0) {
        FUZZ_CHECK(p == NULL, "path_load failed but returned a path");
        FUZZ_CHECK(bw_errmsg()[0] != '\0', "path_load failed without a message");
        return 0;
    }
    n = path_keyframes(p);
    FUZZ_CHECK(n >= 2, "a path of fewer than 2 keyframes");
    FUZZ_CHECK(path_keyframe(p, 0, &t, &c) == 0 && t == 0, "first keyframe not at 0");
    FUZZ_CHECK(path_keyframe(p, n - 1, &t, &c) == 0 && t == 1, "last keyframe not at 1");
    FUZZ_CHECK(path_keyframe(p, n, &t, &c) != 0, "a keyframe past the end");
    for (int i = 0; i <= 32 + 7; i++) {
        double time = i <= 32 ? i / 32.0 : path_frame_time(i - 33, 7);
        if (path_camera(p, time, &c) != 0)
            continue;
        FUZZ_CHECK(c.orbit == 0, "path_camera gave an orbit camera");
        for (int a = 0; a < 3; a++)
            FUZZ_CHECK(isfinite(c.position[a]) && isfinite(c.focal_point[a]) &&
                       isfinite(c.view_up[a]), "path_camera: not finite");
        camera_view(&c, lo, hi, 0, 1, 0, 640, 480, &v);
    }
    FUZZ_CHECK(path_camera(p, NAN, &c) != 0, "path_camera accepted NaN");
    FUZZ_CHECK(path_camera(p, 1.5, &c) != 0, "path_camera accepted 1.5");
    path_free(p);
    return 0;
}
