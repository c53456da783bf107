/* fuzz_camera - libFuzzer harness for camera specs (src/camera.c): input
 * that starts with "orbit" is an orbit string for camera_parse; any other is
 * written as camera.json for camera_parse (and so camera_parse_json).  A
 * camera that parses is resolved by camera_view for a few frames of an
 * orbit over a unit box on a 1920x1080 canvas; the view must be finite with
 * an orthonormal frame, and rays, frustum and projection are exercised. */
#include "fuzz_common.h"
#include "bw.h"
#include "camera.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static double dot(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void check_view(const struct view *v)
{
    const double *f[3] = {v->dir, v->right, v->up};
    for (int i = 0; i < 3; i++) {
        FUZZ_CHECK(isfinite(v->eye[i]), "camera_view: eye not finite");
        FUZZ_CHECK(fabs(dot(f[i], f[i]) - 1) < 1e-9, "camera_view: frame not unit");
        for (int j = 0; j < i; j++)
            FUZZ_CHECK(fabs(dot(f[i], f[j])) < 1e-9, "camera_view: frame not orthogonal");
    }
    FUZZ_CHECK(isfinite(v->tan_half) && v->tan_half > 0, "camera_view: bad tan_half");
}

static void resolve(const struct camera *c)
{
    static const double lo[3] = {0, 0, 0}, hi[3] = {1, 2, 0.5};
    for (int frame = 0; frame < 3; frame++) {
        struct view v;
        double d[3], planes[6][4], x, y, depth;
        if (camera_view(c, lo, hi, frame, 3, 0, 1920, 1080, &v) != 0) {
            FUZZ_CHECK(bw_errmsg()[0] != '\0', "camera_view failed without a message");
            continue;
        }
        check_view(&v);
        view_ray(&v, 960.5, 540.5, d);
        view_frustum(&v, 0, 0, 1920, 1080, 0.01, 100, planes);
        view_project(&v, hi, &x, &y, &depth);
        frustum_culls_box(planes, lo, hi);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct camera c;
    char *spec = NULL;
    const char *arg;
    int rc;

    if (size >= 5 && memcmp(data, "orbit", 5) == 0) {
        if (memchr(data, '\0', size))
            return 0;
        spec = malloc(size + 1);
        FUZZ_CHECK(spec != NULL, "out of memory");
        memcpy(spec, data, size);
        spec[size] = '\0';
        arg = spec;
    } else {
        arg = fuzz_write("camera.json", data, size);
    }
    bw_errclear();
    rc = camera_parse(arg, &c);
    free(spec);
    if (rc != 0) {
        FUZZ_CHECK(bw_errmsg()[0] != '\0', "camera_parse failed without a message");
        return 0;
    }
    resolve(&c);
    return 0;
}
