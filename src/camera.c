/*
 * camera.c - camera specs (orbit strings, VTK-named JSON), the resolved view,
 * rays, projection and per-tile frustum planes.
 *
 * The view is an orthonormal frame (dir, right, up) at the eye with
 * right = dir x up.  A canvas point (x, y) maps to eye-space offsets
 *   X = (2x/W - 1)*A*T,  Y = (1 - 2y/H)*T    (A = W/H, T = tan(fov/2))
 * and its ray direction is dir + X*right + Y*up, so depth along dir is the
 * ray parameter.  A frustum side is the plane through the eye that holds all
 * rays of one rectangle edge; its normal is written in the same (dir, right,
 * up) terms (e.g. left: right - X0*dir), so "inside" is exactly "the
 * projection lies on the rectangle's side of that edge" for points in front
 * of the eye.
 *
 * Orbit frame: with a = azimuth, e = elevation the eye offset from the focal
 * point is (cos e sin a, -cos e cos a, sin e), dir is its negative, and
 *   right = (cos a, sin a, 0),  up = (-sin e sin a, sin e cos a, cos e).
 * For |e| < 90 this is exactly what view_up = +z gives; at e = +90 (looking
 * straight down) up is the limit from below, (-sin a, cos a, 0), i.e. +y at
 * azimuth 0; at e = -90 it is (sin a, -cos a, 0), i.e. -y at azimuth 0.  So
 * the poles need no special case and an orbit through them does not flip.
 */
#define _POSIX_C_SOURCE 200809L
#include "camera.h"
#include "vec3.h"

#include "bw.h"
#include "json.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define DEFAULT_DISTANCE 1.5
#define DEFAULT_VIEW_ANGLE 30.0
/* |dir x view_up| below this (both unit) counts as parallel. */
#define PARALLEL_EPS 1e-9

static const double deg = 3.14159265358979323846 / 180.0;

/* Checks that position, focal point and view_up define a camera. */
static int check_explicit(const char *what, const struct camera *c)
{
    double d[3], u[3], x[3];
    for (int i = 0; i < 3; i++) {
        d[i] = c->focal_point[i] - c->position[i];
        u[i] = c->view_up[i];
    }
    if (!(vec3_normalize(d) > 0) || !isfinite(d[0] + d[1] + d[2]))
        return bw_error(BW_EARG,
                        "%s: field 'focal_point': [%.15g, %.15g, %.15g] equals "
                        "'position': the view direction has zero length", what,
                        c->focal_point[0], c->focal_point[1],
                        c->focal_point[2]);
    if (!(vec3_normalize(u) > 0) || !isfinite(u[0] + u[1] + u[2]))
        return bw_error(BW_EARG,
                        "%s: field 'view_up': [%.15g, %.15g, %.15g] has zero "
                        "length", what, c->view_up[0], c->view_up[1],
                        c->view_up[2]);
    vec3_cross(d, u, x);
    if (vec3_norm(x) < PARALLEL_EPS)
        return bw_error(BW_EARG,
                        "%s: field 'view_up': [%.15g, %.15g, %.15g] is "
                        "parallel to the view direction [%.15g, %.15g, %.15g]",
                        what, c->view_up[0], c->view_up[1], c->view_up[2],
                        d[0], d[1], d[2]);
    return 0;
}

static int get_vec3(const char *path, const cJSON *root, const char *key,
                    double out[3])
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, key);
    char got[256];
    if (!v)
        return bw_error(BW_EFORMAT,
                        "%s: field '%s': missing (expected [x, y, z])", path,
                        key);
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != 3)
        goto bad;
    for (int i = 0; i < 3; i++) {
        const cJSON *e = cJSON_GetArrayItem(v, i);
        if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble))
            goto bad;
        out[i] = e->valuedouble;
    }
    return 0;
bad:
    return bw_error(BW_EFORMAT,
                    "%s: field '%s': expected [x, y, z] of finite numbers, "
                    "got %s", path, key, bw_json_fmt(v, got, sizeof got));
}

static int parse_json(const char *path, const cJSON *root, struct camera *c)
{
    static const char *known[] = {"position", "focal_point", "view_up",
                                  "view_angle", "parallel_projection",
                                  "parallel_scale", "name", "comment"};
    const cJSON *item;
    char got[256];
    int rc;

    if (!cJSON_IsObject(root))
        return bw_error(BW_EFORMAT,
                        "%s: expected a JSON object with position, "
                        "focal_point, view_up, got %s", path,
                        bw_json_fmt(root, got, sizeof got));
    const char *unknown = bw_json_unknown_key(root, known, sizeof known / sizeof known[0]);
    if (unknown)
        return bw_error(BW_EFORMAT,
                        "%s: field '%s': unknown field (known: position, "
                        "focal_point, view_up, view_angle)", path, unknown);
    memset(c, 0, sizeof *c);
    if ((rc = get_vec3(path, root, "position", c->position)) ||
        (rc = get_vec3(path, root, "focal_point", c->focal_point)) ||
        (rc = get_vec3(path, root, "view_up", c->view_up)))
        return rc;
    if ((rc = bw_json_view_angle(path, root, &c->view_angle)) != 0)
        return rc;
    item = cJSON_GetObjectItemCaseSensitive(root, "parallel_projection");
    if (item && !(cJSON_IsFalse(item) ||
                  (cJSON_IsNumber(item) && item->valuedouble == 0)))
        return bw_error(BW_EFORMAT,
                        "%s: field 'parallel_projection': %s is not "
                        "supported (perspective cameras only)", path,
                        bw_json_fmt(item, got, sizeof got));
    item = cJSON_GetObjectItemCaseSensitive(root, "parallel_scale");
    if (item && !(cJSON_IsNumber(item) && isfinite(item->valuedouble)))
        return bw_error(BW_EFORMAT,
                        "%s: field 'parallel_scale': expected a number, got %s",
                        path, bw_json_fmt(item, got, sizeof got));
    return check_explicit(path, c);
}

int camera_parse_json(const char *what, const cJSON *obj, struct camera *c)
{
    struct camera tmp;
    int rc = parse_json(what, obj, &tmp);
    if (rc == 0)
        *c = tmp;
    return rc;
}

/* Parses the part after "orbit:" (a writable copy). */
static int parse_orbit(const char *spec, char *list, struct camera *c)
{
    static const char *keys[] = {"azimuth", "elevation", "distance",
                                 "view_angle"};
    int seen[4] = {0, 0, 0, 0};
    char *item = list, *next;

    memset(c, 0, sizeof *c);
    c->orbit = 1;
    c->distance = DEFAULT_DISTANCE;
    for (; item; item = next) {
        char *eq, *end;
        double v;
        size_t k;
        next = strchr(item, ',');
        if (next)
            *next++ = '\0';
        if (!*item && !next && item == list)
            break; /* "orbit:" alone: all defaults */
        eq = strchr(item, '=');
        if (!eq)
            return bw_error(BW_EARG,
                            "camera '%s': expected key=value, got '%s'", spec,
                            item);
        *eq = '\0';
        for (k = 0; k < 4 && strcmp(item, keys[k]) != 0; k++)
            ;
        if (k == 4)
            return bw_error(BW_EARG,
                            "camera '%s': unknown key '%s' (azimuth, "
                            "elevation, distance, view_angle)", spec, item);
        if (seen[k]++)
            return bw_error(BW_EARG, "camera '%s': key '%s' given twice", spec,
                            item);
        errno = 0;
        v = strtod(eq + 1, &end);
        if (end == eq + 1 || *end || errno == ERANGE || !isfinite(v))
            return bw_error(BW_EARG,
                            "camera '%s': key '%s': bad number '%s'", spec,
                            item, eq + 1);
        switch (k) {
        case 0:
            c->azimuth = v;
            break;
        case 1:
            if (v < -90 || v > 90)
                return bw_error(BW_EARG,
                                "camera '%s': key 'elevation': %s is outside "
                                "[-90, 90] degrees", spec, eq + 1);
            c->elevation = v;
            break;
        case 2:
            if (!(v > 0))
                return bw_error(BW_EARG,
                                "camera '%s': key 'distance': %s is not a "
                                "positive number of box diagonals", spec,
                                eq + 1);
            c->distance = v;
            break;
        default:
            if (!(v > 0 && v < 180))
                return bw_error(BW_EARG,
                                "camera '%s': key 'view_angle': %s is outside "
                                "(0, 180) degrees", spec, eq + 1);
            c->view_angle = v;
            break;
        }
    }
    return 0;
}

int camera_parse(const char *spec, struct camera *c)
{
    cJSON *root = NULL;
    int rc, open_errno;

    if (!spec || !*spec)
        return bw_error(BW_EARG, "camera '': empty camera spec "
                        "(orbit:azimuth=A,elevation=E,distance=D or a JSON "
                        "file)");
    if (strcmp(spec, "orbit") == 0 || strncmp(spec, "orbit:", 6) == 0) {
        size_t n = strlen(spec);
        char *list = malloc(n + 1);
        struct camera tmp;
        if (!list)
            return bw_error(BW_ENOMEM, "camera '%s': out of memory", spec);
        memcpy(list, spec, n + 1);
        rc = parse_orbit(spec, list + (n > 5 ? 6 : 5), &tmp);
        free(list);
        if (rc == 0)
            *c = tmp;
        return rc;
    }
    rc = bw_json_read(spec, &root, &open_errno);
    if (rc && open_errno)
        rc = bw_error(open_errno == ENOENT ? BW_EARG : BW_EIO,
                      "camera '%s': not an orbit spec "
                      "(orbit:azimuth=A,elevation=E,distance=D) and cannot "
                      "open file: %s", spec, strerror(open_errno));
    if (rc == 0)
        rc = camera_parse_json(spec, root, c);
    cJSON_Delete(root);
    return rc;
}

/* Rotates p about the axis through centre along unit axis k by angle t
 * (right-handed; Rodrigues' formula). */
static void rotate_about(double p[3], const double centre[3],
                         const double k[3], double t)
{
    double v[3], kxv[3], kv, ct = cos(t), st = sin(t);
    for (int i = 0; i < 3; i++)
        v[i] = p[i] - centre[i];
    vec3_cross(k, v, kxv);
    kv = vec3_dot(k, v);
    for (int i = 0; i < 3; i++)
        p[i] = centre[i] + v[i] * ct + kxv[i] * st + k[i] * kv * (1 - ct);
}

int camera_view(const struct camera *c, const double box_lo[3],
                const double box_hi[3], int frame, int nframes,
                double wall_view_angle, int64_t W, int64_t H, struct view *v)
{
    double va, spin = 0;
    struct view r;

    memset(&r, 0, sizeof r);
    if (W <= 0 || H <= 0)
        return bw_error(BW_EARG, "camera: canvas %lld x %lld px is empty",
                        (long long)W, (long long)H);
    va = c->view_angle > 0 ? c->view_angle
         : wall_view_angle > 0 ? wall_view_angle : DEFAULT_VIEW_ANGLE;
    if (!(va > 0 && va < 180))
        return bw_error(BW_EARG,
                        "camera: view_angle %.15g is outside (0, 180) degrees",
                        va);
    if (nframes > 1)
        spin = 360.0 * (double)frame / (double)nframes;

    if (c->orbit) {
        double centre[3], diag2 = 0, dist, a, ce, se, sa, ca, off[3];
        for (int i = 0; i < 3; i++) {
            double s = box_hi[i] - box_lo[i];
            if (!isfinite(box_lo[i]) || !isfinite(box_hi[i]) || s < 0)
                return bw_error(BW_EARG,
                                "camera: volume box [%.15g, %.15g] on axis %d "
                                "is not a finite interval", box_lo[i],
                                box_hi[i], i);
            centre[i] = 0.5 * (box_lo[i] + box_hi[i]);
            diag2 += s * s;
        }
        if (!(diag2 > 0))
            return bw_error(BW_EARG, "camera: the volume box is a point, an "
                            "orbit has no distance");
        if (!(c->distance > 0) || !isfinite(c->distance) ||
            !(c->elevation >= -90 && c->elevation <= 90) ||
            !isfinite(c->azimuth))
            return bw_error(BW_EARG,
                            "camera: orbit azimuth %.15g, elevation %.15g, "
                            "distance %.15g is not valid", c->azimuth,
                            c->elevation, c->distance);
        dist = c->distance * sqrt(diag2);
        a = (c->azimuth + spin) * deg;
        /* Exact poles: cos(90 deg) in double is 6e-17, not 0. */
        ce = fabs(c->elevation) == 90 ? 0.0 : cos(c->elevation * deg);
        se = c->elevation == 90 ? 1.0
             : c->elevation == -90 ? -1.0 : sin(c->elevation * deg);
        sa = sin(a);
        ca = cos(a);
        off[0] = ce * sa;
        off[1] = -ce * ca;
        off[2] = se;
        for (int i = 0; i < 3; i++) {
            r.eye[i] = centre[i] + dist * off[i];
            r.dir[i] = -off[i];
        }
        r.right[0] = ca;
        r.right[1] = sa;
        r.right[2] = 0;
        r.up[0] = -se * sa;
        r.up[1] = se * ca;
        r.up[2] = ce;
    } else {
        double pos[3], k[3];
        int rc = check_explicit("camera", c);
        if (rc)
            return rc;
        memcpy(pos, c->position, sizeof pos);
        memcpy(k, c->view_up, sizeof k);
        vec3_normalize(k);
        if (spin != 0)
            rotate_about(pos, c->focal_point, k, spin * deg);
        for (int i = 0; i < 3; i++) {
            r.eye[i] = pos[i];
            r.dir[i] = c->focal_point[i] - pos[i];
        }
        vec3_normalize(r.dir);
        vec3_cross(r.dir, k, r.right);
        vec3_normalize(r.right);
        vec3_cross(r.right, r.dir, r.up);
    }
    r.tan_half = tan(0.5 * va * deg);
    r.aspect = (double)W / (double)H;
    r.canvas_w = W;
    r.canvas_h = H;
    *v = r;
    return 0;
}

/* Eye-space offsets (X, Y) of canvas point (x, y) at unit depth. */
static void canvas_to_ndc(const struct view *v, double x, double y, double *X,
                          double *Y)
{
    *X = (2.0 * x / (double)v->canvas_w - 1.0) * v->aspect * v->tan_half;
    *Y = (1.0 - 2.0 * y / (double)v->canvas_h) * v->tan_half;
}

void view_ray(const struct view *v, double x, double y, double d[3])
{
    double X, Y;
    canvas_to_ndc(v, x, y, &X, &Y);
    for (int i = 0; i < 3; i++)
        d[i] = v->dir[i] + X * v->right[i] + Y * v->up[i];
}

/* Plane through the eye with normal n = s*right + t*up + u*dir, scaled to
 * unit length. */
static void side_plane(const struct view *v, double s, double t, double u,
                       double pl[4])
{
    double n[3];
    for (int i = 0; i < 3; i++)
        n[i] = s * v->right[i] + t * v->up[i] + u * v->dir[i];
    vec3_normalize(n);
    pl[0] = n[0];
    pl[1] = n[1];
    pl[2] = n[2];
    pl[3] = -vec3_dot(n, v->eye);
}

void view_frustum(const struct view *v, double x0, double y0, double w,
                  double h, double near, double far, double planes[6][4])
{
    double xl, xr, yt, yb;
    canvas_to_ndc(v, x0, y0, &xl, &yt);
    canvas_to_ndc(v, x0 + w, y0 + h, &xr, &yb);
    /* Inside: X >= xl, X <= xr, Y <= yt, Y >= yb, with X = q.right/q.dir. */
    side_plane(v, 1, 0, -xl, planes[0]);  /* left */
    side_plane(v, -1, 0, xr, planes[1]);  /* right */
    side_plane(v, 0, -1, yt, planes[2]);  /* top */
    side_plane(v, 0, 1, -yb, planes[3]);  /* bottom */
    for (int i = 0; i < 3; i++) {
        planes[4][i] = v->dir[i];
        planes[5][i] = -v->dir[i];
    }
    planes[4][3] = -vec3_dot(v->dir, v->eye) - near;
    planes[5][3] = vec3_dot(v->dir, v->eye) + far;
}

int view_project(const struct view *v, const double p[3], double *x, double *y,
                 double *depth)
{
    double q[3], t, X, Y;
    for (int i = 0; i < 3; i++)
        q[i] = p[i] - v->eye[i];
    t = vec3_dot(q, v->dir);
    *depth = t;
    if (!(t > 0))
        return 0;
    X = vec3_dot(q, v->right) / t;
    Y = vec3_dot(q, v->up) / t;
    *x = (X / (v->aspect * v->tan_half) + 1.0) * 0.5 * (double)v->canvas_w;
    *y = (1.0 - Y / v->tan_half) * 0.5 * (double)v->canvas_h;
    return 1;
}

int frustum_culls_box(const double planes[6][4], const double lo[3],
                      const double hi[3])
{
    for (int k = 0; k < 6; k++) {
        /* The corner farthest along the normal: if even it is outside, all
         * eight corners are. */
        double s = planes[k][3];
        for (int i = 0; i < 3; i++)
            s += planes[k][i] * (planes[k][i] > 0 ? hi[i] : lo[i]);
        if (s < 0)
            return 1;
    }
    return 0;
}
