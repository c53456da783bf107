/*
 * test_steer.c - the steered state (src/steer.c): camera commands against
 * what they mean on the canvas, and the other commands against the state.
 */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "steer.h"

#include <math.h>
#include <string.h>

static const double lo[3] = {0, 0, 0}, hi[3] = {100, 80, 60};

static void start(struct steer *st)
{
    struct camera c = {0};
    c.orbit = 1;
    c.azimuth = 30;
    c.elevation = 20;
    c.distance = 1.5;
    assert_int_equal(steer_init(st, &c, lo, hi, 0, 640, 480, 1, 1, NULL), 0);
}

static struct control_cmd parse(const char *line)
{
    struct control_cmd c;
    char err[256];
    if (control_parse(line, strlen(line), &c, err, sizeof err) < 0)
        fail_msg("%s: %s", line, err);
    return c;
}

static int apply(struct steer *st, const char *line)
{
    struct control_cmd c = parse(line);
    int rc = steer_apply(st, &c);
    control_cmd_free(&c);
    return rc;
}

static double dist3(const double a[3], const double b[3])
{
    return sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                (a[2] - b[2]) * (a[2] - b[2]));
}

/* The orbit start is the orbit camera's frame 0, exactly as camera_view
 * resolves it. */
static void test_init_matches_orbit(void **state)
{
    (void)state;
    struct steer st;
    start(&st);
    struct camera c = {0};
    c.orbit = 1;
    c.azimuth = 30;
    c.elevation = 20;
    c.distance = 1.5;
    struct view a, b;
    assert_int_equal(camera_view(&c, lo, hi, 0, 1, 0, 640, 480, &a), 0);
    assert_int_equal(steer_view(&st, lo, hi, &b), 0);
    for (int k = 0; k < 3; k++) {
        assert_true(fabs(a.eye[k] - b.eye[k]) < 1e-9);
        assert_true(fabs(a.dir[k] - b.dir[k]) < 1e-12);
        assert_true(fabs(a.up[k] - b.up[k]) < 1e-12);
    }
    assert_true(fabs(a.tan_half - b.tan_half) < 1e-15);
}

/* Orbits keep the distance to the focal point; 36 azimuth steps of 10
 * degrees come back; an azimuth of 90 turns the eye a quarter about the up;
 * elevation 90 then -90 comes back. */
static void test_orbit(void **state)
{
    (void)state;
    struct steer st, s0;
    start(&st);
    s0 = st;
    double d0 = dist3(st.cam.position, st.cam.focal_point);
    for (int i = 0; i < 36; i++)
        assert_int_equal(apply(&st, "{\"orbit\":{\"azimuth\":10}}"), STEER_VIEW);
    for (int k = 0; k < 3; k++)
        assert_true(fabs(st.cam.position[k] - s0.cam.position[k]) < 1e-9);
    assert_int_equal(apply(&st, "{\"orbit\":{\"azimuth\":90}}"), STEER_VIEW);
    double a[3], b[3], dot = 0;
    for (int k = 0; k < 3; k++) {
        a[k] = s0.cam.position[k] - s0.cam.focal_point[k];
        b[k] = st.cam.position[k] - st.cam.focal_point[k];
    }
    /* the parts orthogonal to the up are at right angles */
    double ua = 0, ub = 0;
    for (int k = 0; k < 3; k++) {
        ua += a[k] * s0.cam.view_up[k];
        ub += b[k] * s0.cam.view_up[k];
    }
    for (int k = 0; k < 3; k++)
        dot += (a[k] - ua * s0.cam.view_up[k]) * (b[k] - ub * s0.cam.view_up[k]);
    assert_true(fabs(dot) < 1e-9 * d0 * d0);
    assert_true(fabs(dist3(st.cam.position, st.cam.focal_point) - d0) < 1e-9);
    st = s0;
    assert_int_equal(apply(&st, "{\"orbit\":{\"elevation\":90}}"), STEER_VIEW);
    assert_int_equal(apply(&st, "{\"orbit\":{\"elevation\":-90}}"), STEER_VIEW);
    for (int k = 0; k < 3; k++)
        assert_true(fabs(st.cam.position[k] - s0.cam.position[k]) < 1e-9);
    struct view v;
    assert_int_equal(steer_view(&st, lo, hi, &v), 0);
}

/* Zoom divides the distance; pan moves the picture by the pixels asked:
 * the old focal point lands (dx, dy) pixels left of and above the centre. */
static void test_zoom_pan(void **state)
{
    (void)state;
    struct steer st, s0;
    start(&st);
    s0 = st;
    double d0 = dist3(st.cam.position, st.cam.focal_point);
    assert_int_equal(apply(&st, "{\"zoom\":2}"), STEER_VIEW);
    assert_true(fabs(dist3(st.cam.position, st.cam.focal_point) - d0 / 2) < 1e-9);
    assert_int_equal(apply(&st, "{\"zoom\":0.5}"), STEER_VIEW);
    assert_true(fabs(dist3(st.cam.position, st.cam.focal_point) - d0) < 1e-9);
    assert_int_equal(apply(&st, "{\"pan\":[40,-25]}"), STEER_VIEW);
    struct view v;
    assert_int_equal(steer_view(&st, lo, hi, &v), 0);
    double x, y, depth;
    assert_int_equal(view_project(&v, s0.cam.focal_point, &x, &y, &depth), 1);
    print_message("old focal point at (%.6f, %.6f), centre (320, 240)\n", x, y);
    assert_true(fabs(x - (320 - 40)) < 1e-6 && fabs(y - (240 + 25)) < 1e-6);
    assert_true(fabs(dist3(st.cam.position, st.cam.focal_point) - d0) < 1e-9);
}

/* An explicit camera replaces the state (keeping the view angle when it
 * gives none); the other commands set their values and say so. */
static void test_other_commands(void **state)
{
    (void)state;
    struct steer st;
    start(&st);
    double va = st.cam.view_angle;
    assert_int_equal(apply(&st, "{\"camera\":{\"position\":[50,-200,30],\"focal_point\":"
                                "[50,40,30],\"view_up\":[0,0,1]}}"), STEER_VIEW);
    assert_true(st.cam.position[1] == -200 && st.cam.view_angle == va);
    assert_int_equal(apply(&st, "{\"sampling\":4}"), STEER_SAMPLING);
    assert_true(st.sampling == 4);
    assert_int_equal(apply(&st, "{\"lod_error\":0}"), STEER_LOD);
    assert_true(st.lod_error == 0);
    assert_int_equal(apply(&st, "{\"clip\":{\"box\":[1,2,3,4,5,6]}}"), STEER_CLIP);
    assert_true(st.clip.box && st.clip.lo[2] == 3 && st.clip.hi[0] == 4 && st.clip.nplanes == 0);
    assert_int_equal(apply(&st, "{\"clip\":{\"planes\":[[1,0,0,-5],[0,1,0,-2]]}}"), STEER_CLIP);
    assert_true(st.clip.box && st.clip.nplanes == 2 && st.clip.planes[1][3] == -2);
    assert_int_equal(apply(&st, "{\"clip\":{\"box\":null}}"), STEER_CLIP);
    assert_true(!st.clip.box && st.clip.nplanes == 2);
    assert_int_equal(apply(&st, "{\"snapshot\":\"a\"}"), 0);
    assert_int_equal(apply(&st, "{\"stats\":true}"), 0);
    assert_int_equal(apply(&st, "{\"quit\":true}"), 0);
    assert_int_equal(apply(&st, "{\"tf\":{\"RGBPoints\":[0,0,0,0,1,1,1,1]}}"), STEER_TF);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_init_matches_orbit),
        cmocka_unit_test(test_orbit),
        cmocka_unit_test(test_zoom_pan),
        cmocka_unit_test(test_other_commands),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
