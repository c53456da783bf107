/* test_path.c - camera paths: interpolation through the keys, C1, lines,
 * circles, the up vector, end tangents, bad files, and the recorder. */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bw.h"
#include "camera.h"
#include "path.h"

#define PI 3.14159265358979323846

#include "scratch.h"

static double dot(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

static void normalize(double a[3])
{
    double n = sqrt(dot(a, a));
    for (int i = 0; i < 3; i++)
        a[i] /= n;
}

static double dist(const double a[3], const double b[3])
{
    double d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
    return sqrt(dot(d, d));
}

static void assert_near3(const double got[3], const double want[3],
                         double tol, const char *what, double t)
{
    if (!(dist(got, want) <= tol))
        fail_msg("%s at t=%.17g: got (%.17g, %.17g, %.17g), wanted "
                 "(%.17g, %.17g, %.17g)", what, t, got[0], got[1], got[2],
                 want[0], want[1], want[2]);
}

/* The unit up camera_view gives view_up k for the view from pos to foc. */
static void view_up_of(const double pos[3], const double foc[3],
                       const double k[3], double up[3])
{
    double d[3], kk[3] = {k[0], k[1], k[2]}, r[3];
    for (int i = 0; i < 3; i++)
        d[i] = foc[i] - pos[i];
    normalize(d);
    normalize(kk);
    cross(d, kk, r);
    normalize(r);
    cross(r, d, up);
}

/* Writes a path file of n keys to scratch/name. */
struct k {
    double t, pos[3], foc[3], up[3], angle;
};

static const char *write_keys(const char *name, const struct k *k, int n)
{
    char text[8192];
    size_t at = 0;
    at += (size_t)snprintf(text + at, sizeof text - at, "{\"keyframes\": [");
    for (int i = 0; i < n; i++) {
        at += (size_t)snprintf(
            text + at, sizeof text - at,
            "%s{\"time\": %.17g, \"position\": [%.17g, %.17g, %.17g], "
            "\"focal_point\": [%.17g, %.17g, %.17g], "
            "\"view_up\": [%.17g, %.17g, %.17g]",
            i ? ", " : "", k[i].t, k[i].pos[0], k[i].pos[1], k[i].pos[2],
            k[i].foc[0], k[i].foc[1], k[i].foc[2], k[i].up[0], k[i].up[1],
            k[i].up[2]);
        if (k[i].angle > 0)
            at += (size_t)snprintf(text + at, sizeof text - at,
                                   ", \"view_angle\": %.17g", k[i].angle);
        at += (size_t)snprintf(text + at, sizeof text - at, "}");
    }
    snprintf(text + at, sizeof text - at, "]}\n");
    assert_true(at < sizeof text - 8);
    return scratch_write(name, text);
}

static struct cam_path *load_keys(const char *name, const struct k *k, int n)
{
    struct cam_path *p = NULL;
    int rc = path_load(write_keys(name, k, n), &p);
    if (rc)
        fail_msg("path_load: rc %d: %s", rc, bw_errmsg());
    assert_non_null(p);
    return p;
}

static void cam_at(const struct cam_path *p, double t, struct camera *c)
{
    int rc = path_camera(p, t, c);
    if (rc)
        fail_msg("path_camera(%.17g): rc %d: %s", t, rc, bw_errmsg());
    assert_int_equal(c->orbit, 0);
}

/* An irregular 3D path: uneven times, moving focal point, rolling up. */
static const struct k twisty[] = {
    {0.0, {10, 0, 1}, {0, 0, 0}, {0, 0, 1}, 30},
    {0.15, {6, 7, 2}, {0.5, 0.2, 0}, {0, 0.3, 1}, 35},
    {0.5, {-5, 8, -1}, {1, 1, 0.5}, {1, 0, 1}, 50},
    {0.6, {-9, 1, 3}, {1, 0.5, 1}, {0.5, -1, 2}, 40},
    {1.0, {-4, -7, 4}, {0, 0, 2}, {-1, 0, 3}, 20},
};
#define NTWISTY ((int)(sizeof twisty / sizeof twisty[0]))

static void test_through_keys(void **state)
{
    struct cam_path *p = load_keys("twisty.json", twisty, NTWISTY);
    (void)state;
    assert_int_equal(path_keyframes(p), NTWISTY);
    for (int i = 0; i < NTWISTY; i++) {
        struct camera c, kc;
        double up[3], t;
        cam_at(p, twisty[i].t, &c);
        assert_near3(c.position, twisty[i].pos, 1e-12, "position", twisty[i].t);
        assert_near3(c.focal_point, twisty[i].foc, 1e-12, "focal point",
                     twisty[i].t);
        view_up_of(twisty[i].pos, twisty[i].foc, twisty[i].up, up);
        assert_near3(c.view_up, up, 1e-12, "view_up", twisty[i].t);
        assert_true(fabs(c.view_angle - twisty[i].angle) < 1e-12);
        /* The key as written comes back unchanged. */
        assert_int_equal(path_keyframe(p, i, &t, &kc), 0);
        assert_true(t == twisty[i].t);
        assert_near3(kc.view_up, twisty[i].up, 0, "given view_up", t);
    }
    assert_int_equal(path_keyframe(p, NTWISTY, &(double){0}, &(struct camera){0}),
                     -BW_EARG);
    path_free(p);

    /* Huge and tiny view_up vectors are directions like any other. */
    {
        static const struct k scaled[] = {
            {0, {0, -5, 0}, {0, 0, 0}, {0, 0, 1e300}, 0},
            {1, {5, 0, 0}, {0, 0, 0}, {0, 0, 1e-300}, 0},
        };
        const double z[3] = {0, 0, 1};
        struct camera c;
        p = load_keys("scaled.json", scaled, 2);
        for (int q = 0; q <= 8; q++) {
            cam_at(p, q / 8.0, &c);
            assert_near3(c.view_up, z, 1e-15, "scaled up", q / 8.0);
        }
        path_free(p);
    }
}

/* Both one-sided difference quotients at an interior key t_i, with step
 * d, differ from the shared tangent m_i by at most d/2 max|p''| (Taylor)
 * plus rounding 2 eps max|p| / d, so they agree within
 *   d max|p''| + 4 eps max|p| / d.
 * max|p''| is measured on the path by central second differences (step
 * 1e-4, accurate to ~1e-8 relative for a cubic) and taken with a factor 2.
 * A corner (C0 only) would show up as the jump between the neighbouring
 * chord velocities, checked to be over 100 times the tolerance. */
static void test_c1(void **state)
{
    struct cam_path *p = load_keys("twisty.json", twisty, NTWISTY);
    const double d = 1e-6, g = 1e-4;
    double m2[2] = {0, 0}, big = 0;
    (void)state;
    for (int q = 1; q < 9999; q++) {
        double t = q / 10000.0;
        struct camera a, b, c;
        cam_at(p, t - g, &a);
        cam_at(p, t, &b);
        cam_at(p, t + g, &c);
        for (int j = 0; j < 3; j++) {
            double s0 = fabs(a.position[j] - 2 * b.position[j] + c.position[j]);
            double s1 = fabs(a.focal_point[j] - 2 * b.focal_point[j] +
                             c.focal_point[j]);
            /* Straddling a key the second difference is not p'': skip. */
            int near_key = 0;
            for (int i = 0; i < NTWISTY; i++)
                near_key |= fabs(t - twisty[i].t) <= g;
            if (!near_key) {
                m2[0] = fmax(m2[0], s0 / (g * g));
                m2[1] = fmax(m2[1], s1 / (g * g));
            }
            big = fmax(big, fmax(fabs(b.position[j]), fabs(b.focal_point[j])));
        }
    }
    for (int i = 1; i + 1 < NTWISTY; i++) {
        double t = twisty[i].t;
        struct camera lo, mid, hi;
        cam_at(p, t - d, &lo);
        cam_at(p, t, &mid);
        cam_at(p, t + d, &hi);
        for (int w = 0; w < 2; w++) {
            const double *pl = w ? lo.focal_point : lo.position;
            const double *pm = w ? mid.focal_point : mid.position;
            const double *ph = w ? hi.focal_point : hi.position;
            const double *a = w ? twisty[i - 1].foc : twisty[i - 1].pos;
            const double *b = w ? twisty[i].foc : twisty[i].pos;
            const double *c = w ? twisty[i + 1].foc : twisty[i + 1].pos;
            double tol = 2 * d * m2[w] + 4 * DBL_EPSILON * big / d, jump = 0;
            for (int j = 0; j < 3; j++)
                jump = fmax(jump, fabs((c[j] - b[j]) / (twisty[i + 1].t - t) -
                                       (b[j] - a[j]) / (t - twisty[i - 1].t)));
            assert_true(100 * tol < jump);
            for (int j = 0; j < 3; j++) {
                double left = (pm[j] - pl[j]) / d, right = (ph[j] - pm[j]) / d;
                if (!(fabs(left - right) <= tol))
                    fail_msg("%s[%d] at key %d: left %.12g, right %.12g, "
                             "tolerance %.3g", w ? "focal" : "position", j, i,
                             left, right, tol);
            }
        }
    }
    path_free(p);
}

static void test_line(void **state)
{
    static const struct k line[] = {
        {0, {-3, 1, 2}, {0, 0, 0}, {0, 0, 1}, 0},
        {1, {5, -7, 4}, {2, 2, 1}, {0, 0, 1}, 0},
    };
    struct cam_path *p = load_keys("line.json", line, 2);
    (void)state;
    for (int q = 0; q <= 1000; q++) {
        double t = q / 1000.0, wp[3], wf[3];
        struct camera c;
        cam_at(p, t, &c);
        for (int j = 0; j < 3; j++) {
            wp[j] = line[0].pos[j] + t * (line[1].pos[j] - line[0].pos[j]);
            wf[j] = line[0].foc[j] + t * (line[1].foc[j] - line[0].foc[j]);
        }
        assert_near3(c.position, wp, 1e-12, "line position", t);
        assert_near3(c.focal_point, wf, 1e-12, "line focal point", t);
        assert_true(c.view_angle == 0);  /* none given: camera_view decides */
    }
    path_free(p);
}

/* 8 keyframes at 45 degree steps around a circle of radius 5 (and the first
 * again at time 1 to close it), the focal point at the centre: between keys
 * the eye stays within 1% of the radius.  Catmull-Rom's tangents are
 * chord-based, sin(45)/(pi/4) = 0.90 of the arc speed, so the path dips
 * inward by 0.85% mid-segment; a polyline would dip 7.6%. */
static void test_circle(void **state)
{
    struct k ring[9];
    const double centre[3] = {1, 2, 3}, R = 5;
    double worst = 0;
    struct cam_path *p;
    (void)state;
    for (int i = 0; i < 9; i++) {
        double a = 2 * PI * i / 8;
        ring[i] = (struct k){i / 8.0, {1 + R * cos(a), 2 + R * sin(a), 3},
                             {1, 2, 3}, {0, 0, 1}, 0};
    }
    p = load_keys("circle.json", ring, 9);
    for (int q = 0; q <= 8000; q++) {
        double t = q / 8000.0;
        struct camera c;
        cam_at(p, t, &c);
        assert_near3(c.focal_point, centre, 0, "fixed focal point", t);
        assert_true(fabs(c.position[2] - 3) <= 1e-12);
        worst = fmax(worst, fabs(dist(c.position, centre) - R) / R);
    }
    if (!(worst <= 0.01 && worst > 0.005))
        fail_msg("largest radial error %.4f%%, wanted 0.5%% .. 1%%",
                 100 * worst);
    path_free(p);
}

static void test_up_orthonormal(void **state)
{
    struct cam_path *p = load_keys("twisty.json", twisty, NTWISTY);
    static const double lo[3] = {0, 0, 0}, hi[3] = {1, 1, 1};
    (void)state;
    for (int q = 0; q <= 4096; q++) {
        double t = q / 4096.0, d[3];
        struct camera c;
        struct view v;
        cam_at(p, t, &c);
        for (int j = 0; j < 3; j++)
            d[j] = c.focal_point[j] - c.position[j];
        normalize(d);
        assert_true(fabs(dot(c.view_up, c.view_up) - 1) <= 1e-12);
        assert_true(fabs(dot(c.view_up, d)) <= 1e-12);
        /* camera_view resolves it to the same frame. */
        assert_int_equal(camera_view(&c, lo, hi, 0, 1, 0, 64, 48, &v), 0);
        assert_near3(v.up, c.view_up, 1e-12, "view up", t);
        assert_near3(v.dir, d, 1e-12, "view dir", t);
        assert_true(c.view_angle >= 20 && c.view_angle <= 50);
    }
    path_free(p);
}

/* The end tangents never send the path behind the first key or past the
 * last: 0 -> 1 -> 0 along x with the turn late (t = 0.8) makes the middle
 * tangent point back along the first chord (-3 chord velocities), which
 * reflected would start the camera backwards; and mirrored at the end. */
static void test_end_tangents(void **state)
{
    static const struct k late[] = {
        {0, {0, 0, 0}, {0, 10, 0}, {0, 0, 1}, 0},
        {0.8, {1, 0, 0}, {0, 10, 0}, {0, 0, 1}, 0},
        {1, {0, 0, 0}, {0, 10, 0}, {0, 0, 1}, 0},
    };
    static const struct k early[] = {
        {0, {0, 0, 0}, {0, 10, 0}, {0, 0, 1}, 0},
        {0.2, {1, 0, 0}, {0, 10, 0}, {0, 0, 1}, 0},
        {1, {0, 0, 0}, {0, 10, 0}, {0, 0, 1}, 0},
    };
    struct cam_path *a = load_keys("late.json", late, 3);
    struct cam_path *b = load_keys("early.json", early, 3);
    double moved = 0;
    (void)state;
    for (int q = 0; q <= 1000; q++) {
        double t = q / 1000.0;
        struct camera c;
        cam_at(a, t, &c);
        if (t <= 0.8 && !(c.position[0] >= 0))
            fail_msg("late turn: x = %.17g < 0 at t = %g", c.position[0], t);
        cam_at(b, t, &c);
        if (t >= 0.2 && !(c.position[0] >= 0))
            fail_msg("early turn: x = %.17g < 0 at t = %g", c.position[0], t);
        moved = fmax(moved, c.position[0]);
    }
    assert_true(moved >= 1);
    path_free(a);
    path_free(b);
}

static void test_view_angle(void **state)
{
    static const struct k ks[] = {
        {0, {0, -5, 0}, {0, 0, 0}, {0, 0, 1}, 30},
        {0.25, {0, -6, 0}, {0, 0, 0}, {0, 0, 1}, 60},
        {1, {0, -7, 0}, {0, 0, 0}, {0, 0, 1}, 45},
    };
    struct cam_path *p = load_keys("angle.json", ks, 3);
    struct camera c;
    (void)state;
    cam_at(p, 0.125, &c);
    assert_true(fabs(c.view_angle - 45) < 1e-12);
    cam_at(p, 0.625, &c);
    assert_true(fabs(c.view_angle - 52.5) < 1e-12);
    assert_int_equal(path_camera(p, 1.5, &c), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "time 1.5 is outside [0, 1]"));
    assert_int_equal(path_camera(p, NAN, &c), -BW_EARG);
    assert_int_equal(path_camera(p, -1e-300, &c), -BW_EARG);
    path_free(p);
}

static void test_frame_time(void **state)
{
    (void)state;
    assert_true(path_frame_time(0, 1) == 0);
    assert_true(path_frame_time(0, 0) == 0);
    assert_true(path_frame_time(0, 8) == 0);
    assert_true(path_frame_time(7, 8) == 1);
    assert_true(path_frame_time(3, 7) == 0.5);
    assert_true(path_frame_time(1, 3) == 0.5);
    for (int k = 2; k < 2000; k++)
        assert_true(path_frame_time(k - 1, k) == 1);
}

#define KEY(t, px, py, pz, fx, fy, fz, ux, uy, uz)                            \
    "{\"time\": " #t ", \"position\": [" #px ", " #py ", " #pz "], "         \
    "\"focal_point\": [" #fx ", " #fy ", " #fz "], \"view_up\": [" #ux ", "  \
    #uy ", " #uz "]}"
#define K0 KEY(0, 0, -5, 0, 0, 0, 0, 0, 0, 1)
#define K1 KEY(1, 5, 0, 0, 0, 0, 0, 0, 0, 1)

static void test_bad_files(void **state)
{
    static const struct { const char *text, *want, *want2; } cases[] = {
        {"[1, 2]", "expected a JSON object with \"keyframes\"", NULL},
        {"{}", "field 'keyframes': missing", NULL},
        {"{\"keyframes\": 3}", "field 'keyframes': expected an array", "got 3"},
        {"{\"keyframes\": []}", "field 'keyframes': 0 keyframes", NULL},
        {"{\"keyframes\": [" K0 "]}", "field 'keyframes': 1 keyframe,", NULL},
        {"{\"keyframes\": [" K0 ", " K1 "], \"fps\": 30}",
         "field 'fps': unknown field", NULL},
        {"{\"keyframes\": [" K0 ", 7, " K1 "]}",
         "field 'keyframes[1]': expected an object", "got 7"},
        {"{\"keyframes\": [" K0 ", " KEY(0.5, 1, 1, 1, 0, 0, 0, 0, 0, 1) ", "
         KEY(0.5, 1, 2, 1, 0, 0, 0, 0, 0, 1) ", " K1 "]}",
         "field 'keyframes[2].time': 0.5 is not after keyframes[1].time 0.5",
         NULL},
        {"{\"keyframes\": [" K0 ", " KEY(0.6, 1, 1, 1, 0, 0, 0, 0, 0, 1) ", "
         KEY(0.3, 1, 2, 1, 0, 0, 0, 0, 0, 1) ", " K1 "]}",
         "field 'keyframes[2].time': 0.3 is not after keyframes[1].time 0.6",
         NULL},
        {"{\"keyframes\": [" K0 ", " KEY(1.5, 5, 0, 0, 0, 0, 0, 0, 0, 1) "]}",
         "field 'keyframes[1].time': expected a number in [0, 1], got 1.5",
         NULL},
        {"{\"keyframes\": [" KEY(-0.1, 5, 0, 0, 0, 0, 0, 0, 0, 1) ", " K1 "]}",
         "field 'keyframes[0].time': expected a number in [0, 1], got -0.1",
         NULL},
        {"{\"keyframes\": [" KEY("0", 5, 0, 0, 0, 0, 0, 0, 0, 1) ", " K1 "]}",
         "field 'keyframes[0].time': expected a number in [0, 1], got \"0\"",
         NULL},
        {"{\"keyframes\": [" K0 ", {\"position\": [1, 1, 1], "
         "\"focal_point\": [0, 0, 0], \"view_up\": [0, 0, 1]}]}",
         "field 'keyframes[1].time': missing", NULL},
        {"{\"keyframes\": [" KEY(0.1, 5, 0, 0, 0, 0, 0, 0, 0, 1) ", " K1 "]}",
         "field 'keyframes[0].time': 0.1, but the first keyframe must be at "
         "time 0", NULL},
        {"{\"keyframes\": [" K0 ", " KEY(0.9, 5, 0, 0, 0, 0, 0, 0, 0, 1) "]}",
         "field 'keyframes[1].time': 0.9, but the last keyframe must be at "
         "time 1", NULL},
        {"{\"keyframes\": [" K0 ", {\"time\": 1, \"position\": [1, 2], "
         "\"focal_point\": [0, 0, 0], \"view_up\": [0, 0, 1]}]}",
         "field 'keyframes[1].position': expected [x, y, z] of finite "
         "numbers, got [1, 2]", NULL},
        {"{\"keyframes\": [" K0 ", {\"time\": 1, \"position\": [1, \"a\", 2], "
         "\"focal_point\": [0, 0, 0], \"view_up\": [0, 0, 1]}]}",
         "field 'keyframes[1].position': expected [x, y, z] of finite "
         "numbers, got [1, \"a\", 2]", NULL},
        {"{\"keyframes\": [" K0 ", {\"time\": 1, \"focal_point\": [0, 0, 0], "
         "\"view_up\": [0, 0, 1]}]}",
         "field 'keyframes[1].position': missing", NULL},
        {"{\"keyframes\": [" KEY(0, 0, -5, 0, 0, 1e400, 0, 0, 0, 1) ", " K1 "]}",
         "field 'keyframes[0].focal_point': expected [x, y, z] of finite "
         "numbers, got [0, inf, 0]", NULL},
        {"{\"keyframes\": [" K0 ", {\"time\": 1, \"position\": [1, 1, 1], "
         "\"focal_point\": [0, 0, 0], \"view_up\": [0, 0, 1], \"fov\": 3}]}",
         "field 'keyframes[1].fov': unknown field", NULL},
        {"{\"keyframes\": [" K0 ", " KEY(1, 1, 2, 3, 1, 2, 3, 0, 0, 1) "]}",
         "field 'keyframes[1].focal_point': [1, 2, 3] equals "
         "'keyframes[1].position'", NULL},
        {"{\"keyframes\": [" KEY(0, 1e308, 0, 0, -1e308, 0, 0, 0, 0, 1) ", "
         K1 "]}",
         "field 'keyframes[0].focal_point': [-1e+308, 0, 0] is too far from "
         "'keyframes[0].position'", NULL},
        {"{\"keyframes\": [" KEY(0, 0, -5, 0, 0, 0, 0, 0, 0, 0) ", " K1 "]}",
         "field 'keyframes[0].view_up': [0, 0, 0] has zero length", NULL},
        {"{\"keyframes\": [" KEY(0, 0, -5, 0, 0, 0, 0, 0, 2, 0) ", " K1 "]}",
         "field 'keyframes[0].view_up': [0, 2, 0] is parallel", NULL},
        {"{\"keyframes\": [" K0 ", {\"time\": 1, \"position\": [1, 1, 1], "
         "\"focal_point\": [0, 0, 0], \"view_up\": [0, 0, 1], "
         "\"view_angle\": 180}]}",
         "field 'keyframes[1].view_angle': expected degrees in (0, 180), got "
         "180", NULL},
        {"{\"keyframes\": [{\"time\": 0, \"position\": [1, 1, 1], "
         "\"focal_point\": [0, 0, 0], \"view_up\": [0, 0, 1], "
         "\"view_angle\": 40}, " K1 "]}",
         "field 'keyframes[1].view_angle': missing, but keyframes[0] gives "
         "one", NULL},
        {"{\"keyframes\": [" K0 ", " KEY(1, 0, -5, 0, 0, 0, 0, 0, 0, -1) "]}",
         "field 'keyframes[1].view_up': [0, 0, -1] gives the opposite up",
         NULL},
        /* The eye runs straight through the focal point at t = 0.5. */
        {"{\"keyframes\": [" KEY(0, -1, 0, 0, 0, 0, 0, 0, 0, 1) ", "
         KEY(1, 1, 0, 0, 0, 0, 0, 0, 0, 1) "]}",
         "degenerate at time 0.5 (between keyframes[0] and keyframes[1]): "
         "the eye", "reaches the focal point"},
        /* ... or 0.0005 beside it (a quarter of the eye's travel between two
         * scan samples): the view direction whips round. */
        {"{\"keyframes\": [" KEY(0, -1, 0.0005, 0, 0, 0, 0, 0, 0, 1) ", "
         KEY(1, 1, 0.0005, 0, 0, 0, 0, 0, 0, 1) "]}",
         "degenerate between times 0.499", "the view direction turns"},
        /* Both keys fine, but at t = 0.5 up (1, 0, 1) is the direction. */
        {"{\"keyframes\": [" KEY(0, 0, 0, 0, 1, 0, 0, 0, 0, 1) ", "
         KEY(1, 0, 0, 0, 0, 0, 1, 1, 0, 0) "]}",
         "degenerate at time 0.5", "view_up is parallel to the view direction"},
        {"{\"keyframes\": [" K0 ",]}", "not valid JSON (line 1)", NULL},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct cam_path *p = (struct cam_path *)&p;  /* must become NULL */
        const char *file = scratch_write("bad.json", cases[i].text);
        int rc = path_load(file, &p);
        const char *msg = bw_errmsg();
        if (rc != -BW_EFORMAT || p != NULL ||
            strncmp(msg, file, strlen(file)) != 0 ||
            !strstr(msg, cases[i].want) ||
            (cases[i].want2 && !strstr(msg, cases[i].want2)))
            fail_msg("case %zu: rc %d, message '%s', wanted '%s'", i, rc, msg,
                     cases[i].want);
    }
    {
        struct cam_path *p = NULL;
        char missing[128];
        snprintf(missing, sizeof missing, "%s/no-such.json", scratch);
        assert_int_equal(path_load(missing, &p), -BW_EARG);
        assert_null(p);
        assert_non_null(strstr(bw_errmsg(), "no-such.json: cannot open"));
    }
}

static void test_examples(void **state)
{
    static const char *files[] = {"tests/data/path_orbit.json",
                                  "tests/data/path_flythrough.json"};
    static const double lo[3] = {0, 0, 0}, hi[3] = {64, 64, 64};
    (void)state;
    for (size_t i = 0; i < 2; i++) {
        struct cam_path *p = NULL;
        int rc = path_load(files[i], &p);
        if (rc)
            fail_msg("%s: %s", files[i], bw_errmsg());
        for (int f = 0; f < 30; f++) {
            struct camera c;
            struct view v;
            cam_at(p, path_frame_time(f, 30), &c);
            assert_int_equal(camera_view(&c, lo, hi, 0, 1, 0, 64, 48, &v), 0);
        }
        path_free(p);
    }
}

static struct camera cam(double px, double py, double pz, double fx,
                         double fy, double fz, double ux, double uy,
                         double uz, double angle)
{
    struct camera c;
    memset(&c, 0, sizeof c);
    c.position[0] = px, c.position[1] = py, c.position[2] = pz;
    c.focal_point[0] = fx, c.focal_point[1] = fy, c.focal_point[2] = fz;
    c.view_up[0] = ux, c.view_up[1] = uy, c.view_up[2] = uz;
    c.view_angle = angle;
    return c;
}

static int exists(const char *file)
{
    struct stat st;
    return stat(file, &st) == 0;
}

static void test_record_round_trip(void **state)
{
    const struct camera cams[5] = {
        cam(0.1, -5, 0.3, 0, 0, 0, 0, 0, 1, 40),
        cam(1.0 / 3, -4.9, 0.7, 0.01, 0, 0, 0, 0.1, 1, 40),
        cam(2, -4, 1, 0.02, 0.001, 0, 0.05, 0.1, 1, 41.5),
        cam(3, -3, 1.5, 0.03, 0.002, 1e-17, 0.1, 0.1, 1, 43),
        cam(4, -2, 2, 0.04, 0.003, 0, 0.1, 0.2, 1, 45),
    };
    const double secs[5] = {100.0, 100.4, 100.45, 101.7, 103.0};
    char file[128], tmp[140];
    struct path_recorder *r;
    struct cam_path *p = NULL;
    (void)state;
    snprintf(file, sizeof file, "%s/rec.json", scratch);
    snprintf(tmp, sizeof tmp, "%s.tmp", file);
    r = path_record_open(file);
    assert_non_null(r);
    assert_false(exists(tmp));
    for (int i = 0; i < 5; i++)
        assert_int_equal(path_record_add(r, &cams[i], secs[i]), 0);
    assert_false(exists(file));  /* nothing written before close */
    assert_int_equal(path_record_close(r), 0);
    assert_false(exists(tmp));
    if (path_load(file, &p))
        fail_msg("%s", bw_errmsg());
    assert_int_equal(path_keyframes(p), 5);
    for (int i = 0; i < 5; i++) {
        double t;
        struct camera c;
        assert_int_equal(path_keyframe(p, i, &t, &c), 0);
        assert_true(t == (i == 4 ? 1.0 : (secs[i] - secs[0]) / 3.0));
        assert_near3(c.position, cams[i].position, 0, "position", t);
        assert_near3(c.focal_point, cams[i].focal_point, 0, "focal", t);
        assert_near3(c.view_up, cams[i].view_up, 0, "up", t);
        assert_true(c.view_angle == cams[i].view_angle);
        assert_int_equal(path_camera(p, t, &c), 0);
        assert_near3(c.position, cams[i].position, 0, "path position", t);
    }
    path_free(p);
}

static void test_record_dedup(void **state)
{
    const struct camera A = cam(0, -5, 0, 0, 0, 0, 0, 0, 1, 0);
    const struct camera B = cam(1, -5, 0, 0, 0, 0, 0, 0, 1, 0);
    const struct camera C = cam(2, -4, 1, 0, 0, 0, 0, 0, 1, 0);
    /* A held from 0 to 2 s, then B held 3 to 4 s, then C at 5 s. */
    const struct camera *seq[] = {&A, &A, &A, &B, &B, &C};
    const double secs[] = {0, 1, 2, 3, 4, 5};
    const double want_t[] = {0, 0.4, 0.6, 0.8, 1};
    const struct camera *want_c[] = {&A, &A, &B, &B, &C};
    char file[128];
    struct path_recorder *r;
    struct cam_path *p = NULL;
    struct camera c;
    (void)state;
    snprintf(file, sizeof file, "%s/dedup.json", scratch);
    assert_non_null(r = path_record_open(file));
    for (int i = 0; i < 6; i++)
        assert_int_equal(path_record_add(r, seq[i], secs[i]), 0);
    assert_int_equal(path_record_close(r), 0);
    assert_int_equal(path_load(file, &p), 0);
    assert_int_equal(path_keyframes(p), 5);
    for (int i = 0; i < 5; i++) {
        double t;
        assert_int_equal(path_keyframe(p, i, &t, &c), 0);
        assert_true(fabs(t - want_t[i]) < 1e-15);
        assert_near3(c.position, want_c[i]->position, 0, "dedup key", t);
    }
    /* Still intervals stay exactly still between their two keys. */
    for (int q = 0; q <= 100; q++) {
        cam_at(p, 0.4 * q / 100, &c);
        assert_near3(c.position, A.position, 0, "held A", 0.4 * q / 100);
        cam_at(p, 0.6 + 0.2 * q / 100, &c);
        assert_near3(c.position, B.position, 0, "held B", 0.6 + 0.2 * q / 100);
    }
    path_free(p);

    /* One camera: written at times 0 and 1.  Same instant: the newer wins. */
    assert_non_null(r = path_record_open(file));
    assert_int_equal(path_record_add(r, &A, 7), 0);
    assert_int_equal(path_record_add(r, &C, 7), 0);
    assert_int_equal(path_record_close(r), 0);
    assert_int_equal(path_load(file, &p), 0);
    assert_int_equal(path_keyframes(p), 2);
    cam_at(p, 0, &c);
    assert_near3(c.position, C.position, 0, "single at 0", 0);
    cam_at(p, 1, &c);
    assert_near3(c.position, C.position, 0, "single at 1", 1);
    path_free(p);
}

static void test_record_errors(void **state)
{
    const struct camera A = cam(0, -5, 0, 0, 0, 0, 0, 0, 1, 0);
    struct camera bad;
    char file[128], dir_missing[128];
    struct path_recorder *r;
    (void)state;
    snprintf(file, sizeof file, "%s/never.json", scratch);
    snprintf(dir_missing, sizeof dir_missing, "%s/no/dir/p.json", scratch);

    assert_null(path_record_open(dir_missing));
    assert_non_null(strstr(bw_errmsg(), "no/dir/p.json: cannot record"));

    assert_non_null(r = path_record_open(file));
    /* Nothing recorded: an error and no file. */
    assert_int_equal(path_record_close(r), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "no camera was recorded"));
    assert_false(exists(file));

    assert_non_null(r = path_record_open(file));
    assert_int_equal(path_record_add(r, &A, 5), 0);
    assert_int_equal(path_record_add(r, &A, 4), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "before the last camera's 5 s"));
    bad = A;
    bad.orbit = 1;
    assert_int_equal(path_record_add(r, &bad, 6), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "an orbit camera"));
    bad = A;
    memcpy(bad.focal_point, bad.position, sizeof bad.position);
    assert_int_equal(path_record_add(r, &bad, 6), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "focal_point equal to position"));
    bad = A;
    bad.view_up[2] = INFINITY;
    assert_int_equal(path_record_add(r, &bad, 6), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "non-finite"));
    bad = A;
    bad.view_angle = 30;   /* the first had none */
    assert_int_equal(path_record_add(r, &bad, 6), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "view_angle 30"));
    /* Still usable after the errors. */
    bad = A;
    bad.position[0] = 1;
    assert_int_equal(path_record_add(r, &bad, 6), 0);
    path_record_discard(r);
    assert_false(exists(file));
    path_record_discard(NULL);
    assert_int_equal(path_record_close(NULL), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_through_keys),
        cmocka_unit_test(test_c1),
        cmocka_unit_test(test_line),
        cmocka_unit_test(test_circle),
        cmocka_unit_test(test_up_orthonormal),
        cmocka_unit_test(test_end_tangents),
        cmocka_unit_test(test_view_angle),
        cmocka_unit_test(test_frame_time),
        cmocka_unit_test(test_bad_files),
        cmocka_unit_test(test_examples),
        cmocka_unit_test(test_record_round_trip),
        cmocka_unit_test(test_record_dedup),
        cmocka_unit_test(test_record_errors),
    };
    return cmocka_run_group_tests(tests, scratch_setup, scratch_teardown);
}
