/*
 * path.c - keyframed camera paths: the JSON reader with its checks, the
 * interpolation (see path.h for the maths and why), the dense degeneracy
 * scan, and the recorder that writes the same format.
 *
 * A loaded path is n keys in time order; key i holds its time, the
 * position, focal point and view_up as given, the unit up orthogonalised
 * against its own view direction (what slerp runs between), the view angle,
 * and the Hermite tangents (velocities, per unit of path time) of position
 * and focal point at the key.  Segment i is [t_i, t_{i+1}), the last one
 * closed at 1.
 *
 * The recorder keeps the cameras in memory (seconds as given) and writes the
 * file once, at close.
 */
#define _POSIX_C_SOURCE 200809L
#include "path.h"

#include "bw.h"
#include "json.h"
#include "vec3.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* |a x b| of unit vectors below this counts as parallel (as camera.c). */
#define PARALLEL_EPS 1e-9
/* An eye closer to the focal point than this times the largest key
 * distance counts as on it. */
#define COINCIDE_EPS 1e-9
/* The degeneracy scan: at least this many samples over [0, 1] ... */
#define SCAN_SAMPLES 1024
/* ... and at least this many per segment. */
#define SCAN_PER_SEGMENT 4
/* The most the view direction or up may turn between two neighbouring
 * samples.  An orbit turns 0.35 degrees a sample; an eye passing the focal
 * point at a distance d turns about 2 atan(v / (2 d)) a sample (v: the eye's
 * travel per sample), so this catches every pass closer than about 1.2
 * samples' travel, where a movie of up to 1024 frames would whip round by
 * 45 degrees or more from one frame to the next. */
#define TURN_MAX_DEG 45.0

static const double deg_per_rad = 180.0 / 3.14159265358979323846;

enum { EYE = 0, FOCAL = 1 };

struct key {
    double time;
    double p[2][3];            /* [EYE] position, [FOCAL] focal point */
    double m[2][3];            /* their tangents (per unit of path time) */
    double up_given[3];
    double up[3];              /* unit, perpendicular to this key's view */
    double angle;              /* degrees; 0 when not given */
};

struct cam_path {
    char *file;
    int n;
    struct key *k;
};

static int finite3(const double a[3])
{
    return isfinite(a[0]) && isfinite(a[1]) && isfinite(a[2]);
}

/* The unit up of the view from pos to foc with view_up k, as camera_view
 * builds it (right = dir x k, up = right x dir); the length of dir x k for
 * unit dir and k (0: degenerate) in *sin_out. */
static void view_frame(const double pos[3], const double foc[3],
                       const double k_in[3], double dir[3], double up[3],
                       double *sin_out)
{
    double k[3], right[3];
    for (int i = 0; i < 3; i++) {
        dir[i] = foc[i] - pos[i];
        k[i] = k_in[i];
    }
    vec3_normalize(dir);
    vec3_normalize(k);
    vec3_cross(dir, k, right);
    *sin_out = vec3_normalize(right);
    vec3_cross(right, dir, up);
    vec3_normalize(up);
}

/* ---- reading ----------------------------------------------------------- */

static int get_vec3(const char *file, const cJSON *obj, int i,
                    const char *key, double out[3])
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
    char got[256];
    if (!v)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].%s': missing (expected "
                        "[x, y, z])", file, i, key);
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != 3)
        goto bad;
    for (int j = 0; j < 3; j++) {
        const cJSON *e = cJSON_GetArrayItem(v, j);
        if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble))
            goto bad;
        out[j] = e->valuedouble;
    }
    return 0;
bad:
    return bw_error(BW_EFORMAT,
                    "%s: field 'keyframes[%d].%s': expected [x, y, z] of "
                    "finite numbers, got %s", file, i, key,
                    bw_json_fmt(v, got, sizeof got));
}

/* What is wrong with a camera, if anything. */
enum fault { CAM_OK, CAM_NONFINITE, CAM_NO_DIR, CAM_NO_UP, CAM_PARALLEL };

static enum fault camera_fault(const double pos[3], const double foc[3],
                               const double up[3], double dir[3])
{
    double u[3], s;
    if (!finite3(pos) || !finite3(foc) || !finite3(up))
        return CAM_NONFINITE;
    for (int i = 0; i < 3; i++) {
        dir[i] = foc[i] - pos[i];
        u[i] = up[i];
    }
    if (!finite3(dir))
        return CAM_NONFINITE;   /* finite, but 1e308 - -1e308 overflows */
    if (!(vec3_normalize(dir) > 0))
        return CAM_NO_DIR;
    if (!(vec3_normalize(u) > 0))
        return CAM_NO_UP;
    view_frame(pos, foc, up, dir, u, &s);
    return s < PARALLEL_EPS ? CAM_PARALLEL : CAM_OK;
}

static int parse_key(const char *file, const cJSON *obj, int i,
                     const struct key *prev, int first_has_angle,
                     struct key *k)
{
    static const char *known[] = {"time", "position", "focal_point",
                                  "view_up", "view_angle"};
    const cJSON *item;
    const char *unknown;
    char got[256];
    double s, d[3];
    int rc;

    memset(k, 0, sizeof *k);
    if (!cJSON_IsObject(obj))
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d]': expected an object with "
                        "time, position, focal_point, view_up, got %s", file,
                        i, bw_json_fmt(obj, got, sizeof got));
    unknown = bw_json_unknown_key(obj, known, sizeof known / sizeof known[0]);
    if (unknown)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].%s': unknown field (known: "
                        "time, position, focal_point, view_up, view_angle)",
                        file, i, unknown);

    item = cJSON_GetObjectItemCaseSensitive(obj, "time");
    if (!item)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].time': missing (expected a "
                        "number in [0, 1])", file, i);
    if (!cJSON_IsNumber(item) || !(item->valuedouble >= 0) ||
        !(item->valuedouble <= 1))
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].time': expected a number in "
                        "[0, 1], got %s", file, i,
                        bw_json_fmt(item, got, sizeof got));
    k->time = item->valuedouble;
    if (!prev && k->time != 0)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[0].time': %s, but the first "
                        "keyframe must be at time 0", file,
                        bw_json_fmt(item, got, sizeof got));
    if (prev && !(k->time > prev->time))
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].time': %s is not after "
                        "keyframes[%d].time %.15g (times must increase "
                        "strictly)", file, i,
                        bw_json_fmt(item, got, sizeof got), i - 1,
                        prev->time);

    if ((rc = get_vec3(file, obj, i, "position", k->p[EYE])) ||
        (rc = get_vec3(file, obj, i, "focal_point", k->p[FOCAL])) ||
        (rc = get_vec3(file, obj, i, "view_up", k->up_given)))
        return rc;

    item = cJSON_GetObjectItemCaseSensitive(obj, "view_angle");
    if (item) {
        if (!cJSON_IsNumber(item) || !(item->valuedouble > 0) ||
            !(item->valuedouble < 180))
            return bw_error(BW_EFORMAT,
                            "%s: field 'keyframes[%d].view_angle': expected "
                            "degrees in (0, 180), got %s", file, i,
                            bw_json_fmt(item, got, sizeof got));
        k->angle = item->valuedouble;
    }
    if (prev && (k->angle > 0) != first_has_angle)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].view_angle': %s, but "
                        "keyframes[0] %s one (give view_angle on every "
                        "keyframe or on none)", file, i,
                        item ? bw_json_fmt(item, got, sizeof got) : "missing",
                        first_has_angle ? "gives" : "does not give");

    switch (camera_fault(k->p[EYE], k->p[FOCAL], k->up_given, d)) {
    case CAM_OK:
        break;
    case CAM_NO_DIR:
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].focal_point': [%.15g, "
                        "%.15g, %.15g] equals 'keyframes[%d].position': the "
                        "view direction has zero length", file, i,
                        k->p[FOCAL][0], k->p[FOCAL][1], k->p[FOCAL][2], i);
    case CAM_NO_UP:
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].view_up': [%.15g, %.15g, "
                        "%.15g] has zero length", file, i, k->up_given[0],
                        k->up_given[1], k->up_given[2]);
    case CAM_NONFINITE:
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].focal_point': [%.15g, "
                        "%.15g, %.15g] is too far from 'keyframes[%d]."
                        "position' for double precision", file, i,
                        k->p[FOCAL][0], k->p[FOCAL][1], k->p[FOCAL][2], i);
    case CAM_PARALLEL:
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].view_up': [%.15g, %.15g, "
                        "%.15g] is parallel to the view direction [%.15g, "
                        "%.15g, %.15g]", file, i, k->up_given[0],
                        k->up_given[1], k->up_given[2], d[0], d[1], d[2]);
    }
    view_frame(k->p[EYE], k->p[FOCAL], k->up_given, d, k->up, &s);
    if (prev) {
        double x[3];
        vec3_cross(prev->up, k->up, x);
        if (vec3_norm(x) < PARALLEL_EPS && vec3_dot(prev->up, k->up) < 0)
            return bw_error(BW_EFORMAT,
                            "%s: field 'keyframes[%d].view_up': [%.15g, "
                            "%.15g, %.15g] gives the opposite up to "
                            "keyframes[%d]'s, so the roll between them is "
                            "undefined (add a keyframe between them)", file,
                            i, k->up_given[0], k->up_given[1],
                            k->up_given[2], i - 1);
    }
    return 0;
}

/* ---- interpolation ----------------------------------------------------- */

static int same3(const double a[3], const double b[3])
{
    return a[0] == b[0] && a[1] == b[1] && a[2] == b[2];
}

/* Tangents k[i].m[w] of the points k[i].p[w] of the n keys; see path.h. */
static void spline_tangents(struct key *k, int n, int w)
{
    for (int i = 1; i + 1 < n; i++) {
        double h0 = k[i].time - k[i - 1].time, h1 = k[i + 1].time - k[i].time;
        if (same3(k[i].p[w], k[i - 1].p[w]) ||
            same3(k[i].p[w], k[i + 1].p[w])) {
            /* The end of a still interval: at rest, so it stays still. */
            k[i].m[w][0] = k[i].m[w][1] = k[i].m[w][2] = 0;
            continue;
        }
        for (int j = 0; j < 3; j++) {
            double c0 = (k[i].p[w][j] - k[i - 1].p[w][j]) / h0;
            double c1 = (k[i + 1].p[w][j] - k[i].p[w][j]) / h1;
            k[i].m[w][j] = (h1 * c0 + h0 * c1) / (h0 + h1);
        }
    }
    if (n == 2) {
        double h = k[1].time - k[0].time;
        for (int j = 0; j < 3; j++)
            k[0].m[w][j] = k[1].m[w][j] = (k[1].p[w][j] - k[0].p[w][j]) / h;
        return;
    }
    /* End e, its neighbour b: reflect m_b in the chord, clamp along it. */
    for (int side = 0; side < 2; side++) {
        struct key *e = side ? &k[n - 1] : &k[0];
        const struct key *b = side ? &k[n - 2] : &k[1];
        const struct key *from = side ? b : e, *to = side ? e : b;
        double h = to->time - from->time, c[3], cn2, a, cl;
        for (int j = 0; j < 3; j++)
            c[j] = (to->p[w][j] - from->p[w][j]) / h;
        cn2 = vec3_dot(c, c);
        if (!(cn2 > 0)) {
            /* End and neighbour coincide: the path rests at the end. */
            for (int j = 0; j < 3; j++)
                e->m[w][j] = 0;
            continue;
        }
        /* m_b = a c + q with q perpendicular to c; reflected: a c - q. */
        a = vec3_dot(b->m[w], c) / cn2;
        cl = a < 0 ? 0 : a > 3 ? 3 : a;
        for (int j = 0; j < 3; j++)
            e->m[w][j] = cl * c[j] - (b->m[w][j] - a * c[j]);
    }
}

/* Hermite segment from p0 to p1 with tangents m0, m1 over time h, at the
 * fraction s; p0 + ... so a constant stays exactly constant. */
static void hermite(const double p0[3], const double p1[3],
                    const double m0[3], const double m1[3], double h,
                    double s, double out[3])
{
    double r = 1 - s;
    double h01 = s * s * (3 - 2 * s), h10 = s * r * r, h11 = s * s * r;
    for (int j = 0; j < 3; j++)
        out[j] = p0[j] + h01 * (p1[j] - p0[j]) + h * (h10 * m0[j] - h11 * m1[j]);
}

/* Spherical linear interpolation between unit a and b (not opposite). */
static void slerp(const double a[3], const double b[3], double s,
                  double out[3])
{
    double x[3], w, sw, wa, wb;
    vec3_cross(a, b, x);
    w = atan2(vec3_norm(x), vec3_dot(a, b));
    if (w < 1e-6) {
        /* sin(w s)/sin(w) = s to within w^2/6: plain lerp. */
        wa = 1 - s;
        wb = s;
    } else {
        sw = sin(w);
        wa = sin((1 - s) * w) / sw;
        wb = sin(s * w) / sw;
    }
    for (int j = 0; j < 3; j++)
        out[j] = wa * a[j] + wb * b[j];
    vec3_normalize(out);
}

/* The camera on segment i at fraction s in [0, 1]: position, focal point,
 * unit view direction, view_up (unit, perpendicular to dir) and angle.
 * Returns the eye-focal distance in *dist and the length of the slerped up
 * with its component along dir removed in *upsin (0 when degenerate). */
static void eval_segment(const struct cam_path *p, int i, double s,
                         double pos[3], double foc[3], double dir[3],
                         double up[3], double *angle, double *dist,
                         double *upsin)
{
    const struct key *a = &p->k[i], *b = &p->k[i + 1];
    double h = b->time - a->time, u[3], ud;

    if (s == 0 || s == 1) {
        const struct key *e = s == 0 ? a : b;
        memcpy(pos, e->p[EYE], sizeof e->p[EYE]);
        memcpy(foc, e->p[FOCAL], sizeof e->p[FOCAL]);
        memcpy(up, e->up, sizeof e->up);
        *angle = e->angle;
        for (int j = 0; j < 3; j++)
            dir[j] = foc[j] - pos[j];
        *dist = vec3_normalize(dir);
        *upsin = 1;
        return;
    }
    hermite(a->p[EYE], b->p[EYE], a->m[EYE], b->m[EYE], h, s, pos);
    hermite(a->p[FOCAL], b->p[FOCAL], a->m[FOCAL], b->m[FOCAL], h, s, foc);
    *angle = a->angle + s * (b->angle - a->angle);
    for (int j = 0; j < 3; j++)
        dir[j] = foc[j] - pos[j];
    *dist = vec3_normalize(dir);
    slerp(a->up, b->up, s, u);
    ud = vec3_dot(u, dir);
    for (int j = 0; j < 3; j++)
        up[j] = u[j] - ud * dir[j];
    *upsin = vec3_normalize(up);
}

/* Segment holding t (in [0, 1]) and the fraction along it. */
static int find_segment(const struct cam_path *p, double t, double *s)
{
    int lo = 0, hi = p->n - 1;   /* k[lo].time <= t < k[hi].time, or t = 1 */
    if (t >= p->k[hi].time) {
        *s = 1;
        return hi - 1;
    }
    while (hi - lo > 1) {
        int mid = lo + (hi - lo) / 2;
        if (p->k[mid].time <= t)
            lo = mid;
        else
            hi = mid;
    }
    *s = (t - p->k[lo].time) / (p->k[lo + 1].time - p->k[lo].time);
    if (*s >= 1)   /* rounding just below a key */
        *s = 1;
    return lo;
}

/* Samples the whole path; 0, or -BW_EFORMAT naming the time. */
static int scan_path(const struct cam_path *p)
{
    double scale = 0, prev_dir[3] = {0, 0, 0}, prev_up[3] = {0, 0, 0};
    double prev_t = 0, cos_max = cos(TURN_MAX_DEG / deg_per_rad);
    int have_prev = 0;

    for (int i = 0; i < p->n; i++) {
        double d[3];
        for (int j = 0; j < 3; j++)
            d[j] = p->k[i].p[FOCAL][j] - p->k[i].p[EYE][j];
        if (vec3_norm(d) > scale)
            scale = vec3_norm(d);
    }
    for (int i = 0; i + 1 < p->n; i++) {
        double h = p->k[i + 1].time - p->k[i].time;
        double want = ceil(SCAN_SAMPLES * h);
        int ns = want > SCAN_PER_SEGMENT ? (int)want : SCAN_PER_SEGMENT;
        int last = i + 2 == p->n;
        for (int q = 0; q < ns + last; q++) {
            double s = (double)q / ns, t = p->k[i].time + s * h;
            double pos[3], foc[3], dir[3], up[3], angle, dist, upsin;
            eval_segment(p, i, s, pos, foc, dir, up, &angle, &dist, &upsin);
            if (s == 1)
                t = 1;
            if (!finite3(pos) || !finite3(foc) || !(dist > COINCIDE_EPS * scale))
                return bw_error(BW_EFORMAT,
                                "%s: the path is degenerate at time %.9g "
                                "(between keyframes[%d] and keyframes[%d]): "
                                "the eye [%.15g, %.15g, %.15g] reaches the "
                                "focal point [%.15g, %.15g, %.15g]", p->file,
                                t, i, i + 1, pos[0], pos[1], pos[2], foc[0],
                                foc[1], foc[2]);
            if (!(upsin >= PARALLEL_EPS))
                return bw_error(BW_EFORMAT,
                                "%s: the path is degenerate at time %.9g "
                                "(between keyframes[%d] and keyframes[%d]): "
                                "view_up is parallel to the view direction "
                                "[%.15g, %.15g, %.15g]", p->file, t, i, i + 1,
                                dir[0], dir[1], dir[2]);
            if (have_prev && vec3_dot(dir, prev_dir) < cos_max)
                return bw_error(BW_EFORMAT,
                                "%s: the path is degenerate between times "
                                "%.9g and %.9g (between keyframes[%d] and "
                                "keyframes[%d]): the view direction turns "
                                "%.1f degrees, the eye passes through or "
                                "close by the focal point", p->file, prev_t,
                                t, i, i + 1,
                                deg_per_rad * acos(fmax(-1, vec3_dot(dir, prev_dir))));
            if (have_prev && vec3_dot(up, prev_up) < cos_max)
                return bw_error(BW_EFORMAT,
                                "%s: the path is degenerate between times "
                                "%.9g and %.9g (between keyframes[%d] and "
                                "keyframes[%d]): view_up turns %.1f degrees, "
                                "it passes close by the view direction",
                                p->file, prev_t, t, i, i + 1,
                                deg_per_rad * acos(fmax(-1, vec3_dot(up, prev_up))));
            memcpy(prev_dir, dir, sizeof dir);
            memcpy(prev_up, up, sizeof up);
            prev_t = t;
            have_prev = 1;
        }
    }
    return 0;
}

static int parse_path(const char *file, const cJSON *root, struct cam_path *p)
{
    static const char *known[] = {"keyframes"};
    const cJSON *arr, *item;
    const char *unknown;
    char got[256];
    int n, i = 0, rc;

    if (!cJSON_IsObject(root))
        return bw_error(BW_EFORMAT,
                        "%s: expected a JSON object with \"keyframes\", got %s",
                        file, bw_json_fmt(root, got, sizeof got));
    unknown = bw_json_unknown_key(root, known, 1);
    if (unknown)
        return bw_error(BW_EFORMAT,
                        "%s: field '%s': unknown field (known: keyframes)",
                        file, unknown);
    arr = cJSON_GetObjectItemCaseSensitive(root, "keyframes");
    if (!arr)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes': missing (expected an array of "
                        "at least 2 keyframes)", file);
    if (!cJSON_IsArray(arr))
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes': expected an array of at least "
                        "2 keyframes, got %s", file,
                        bw_json_fmt(arr, got, sizeof got));
    n = cJSON_GetArraySize(arr);
    if (n < 2)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes': %d keyframe%s, a path needs at "
                        "least 2 (at times 0 and 1)", file, n,
                        n == 1 ? "" : "s");
    p->k = calloc((size_t)n, sizeof *p->k);
    if (!p->k)
        return bw_error(BW_ENOMEM, "%s: out of memory for %d keyframes", file,
                        n);
    /* ForEach, not GetArrayItem: a recorded path may hold many keys. */
    cJSON_ArrayForEach(item, arr) {
        const struct key *prev = i ? &p->k[i - 1] : NULL;
        rc = parse_key(file, item, i, prev, i ? p->k[0].angle > 0 : 0,
                       &p->k[i]);
        if (rc)
            return rc;
        i++;
    }
    p->n = n;
    if (p->k[n - 1].time != 1)
        return bw_error(BW_EFORMAT,
                        "%s: field 'keyframes[%d].time': %.15g, but the last "
                        "keyframe must be at time 1", file, n - 1,
                        p->k[n - 1].time);
    spline_tangents(p->k, n, EYE);
    spline_tangents(p->k, n, FOCAL);
    return scan_path(p);
}

int path_load(const char *file, struct cam_path **out)
{
    cJSON *root = NULL;
    struct cam_path *p = NULL;
    int rc, open_errno;
    size_t len;

    *out = NULL;
    rc = bw_json_read(file, &root, &open_errno);
    if (rc && open_errno)
        return bw_error(open_errno == ENOENT ? BW_EARG : BW_EIO,
                        "%s: cannot open camera path: %s", file,
                        strerror(open_errno));
    if (rc)
        return rc;
    len = strlen(file);
    p = calloc(1, sizeof *p);
    if (!p || !(p->file = malloc(len + 1))) {
        rc = bw_error(BW_ENOMEM, "%s: out of memory", file);
        goto out;
    }
    memcpy(p->file, file, len + 1);
    rc = parse_path(file, root, p);
out:
    cJSON_Delete(root);
    if (rc)
        path_free(p);
    else
        *out = p;
    return rc;
}

void path_free(struct cam_path *p)
{
    if (!p)
        return;
    free(p->k);
    free(p->file);
    free(p);
}

int path_camera(const struct cam_path *p, double t, struct camera *c)
{
    double s, pos[3], foc[3], dir[3], up[3], angle, dist, upsin;
    int i;

    if (!(t >= 0 && t <= 1))
        return bw_error(BW_EARG, "%s: time %.17g is outside [0, 1]", p->file,
                        t);
    i = find_segment(p, t, &s);
    eval_segment(p, i, s, pos, foc, dir, up, &angle, &dist, &upsin);
    if (!(dist > 0) || !(upsin > 0))
        /* The scan at load makes this all but impossible. */
        return bw_error(BW_EARG,
                        "%s: the camera at time %.17g is degenerate", p->file,
                        t);
    memset(c, 0, sizeof *c);
    c->orbit = 0;
    memcpy(c->position, pos, sizeof pos);
    memcpy(c->focal_point, foc, sizeof foc);
    memcpy(c->view_up, up, sizeof up);
    c->view_angle = angle;
    return 0;
}

double path_frame_time(int frame, int nframes)
{
    if (nframes <= 1)
        return 0;
    return (double)frame / (double)(nframes - 1);
}

int path_keyframes(const struct cam_path *p) { return p->n; }

int path_keyframe(const struct cam_path *p, int i, double *time,
                  struct camera *c)
{
    if (i < 0 || i >= p->n)
        return bw_error(BW_EARG, "%s: keyframe %d does not exist (%d "
                        "keyframes)", p->file, i, p->n);
    memset(c, 0, sizeof *c);
    *time = p->k[i].time;
    memcpy(c->position, p->k[i].p[EYE], sizeof c->position);
    memcpy(c->focal_point, p->k[i].p[FOCAL], sizeof c->focal_point);
    memcpy(c->view_up, p->k[i].up_given, sizeof c->view_up);
    c->view_angle = p->k[i].angle;
    return 0;
}

/* ---- recording --------------------------------------------------------- */

struct rec_key {
    double seconds;
    double pos[3], foc[3], up[3], angle;
};

struct path_recorder {
    char *file, *tmp;
    struct rec_key *k;
    size_t n, cap;
};

struct path_recorder *path_record_open(const char *file)
{
    struct path_recorder *r = calloc(1, sizeof *r);
    size_t len = strlen(file);
    int fd;

    if (!r || !(r->file = malloc(len + 1)) || !(r->tmp = malloc(len + 5))) {
        bw_error(BW_ENOMEM, "%s: out of memory", file);
        goto fail;
    }
    memcpy(r->file, file, len + 1);
    memcpy(r->tmp, file, len);
    memcpy(r->tmp + len, ".tmp", 5);
    fd = open(r->tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0) {
        bw_error(BW_EIO, "%s: cannot record a camera path: cannot create "
                 "'%s': %s", file, r->tmp, strerror(errno));
        goto fail;
    }
    close(fd);
    unlink(r->tmp);
    return r;
fail:
    path_record_discard(r);
    return NULL;
}

static int same_camera(const struct rec_key *a, const struct rec_key *b)
{
    return memcmp(a->pos, b->pos, sizeof a->pos) == 0 &&
           memcmp(a->foc, b->foc, sizeof a->foc) == 0 &&
           memcmp(a->up, b->up, sizeof a->up) == 0 && a->angle == b->angle;
}

int path_record_add(struct path_recorder *rec, const struct camera *c,
                    double seconds)
{
    struct rec_key nk, *last = rec->n ? &rec->k[rec->n - 1] : NULL;
    static const char *why[] = {
        "", "has a non-finite number (or overflows)",
        "has focal_point equal to position",
        "has a zero view_up", "has view_up parallel to the view direction"};
    double d[3];
    enum fault fault;

    if (c->orbit)
        return bw_error(BW_EARG, "%s: recording at %.17g s: an orbit camera "
                        "(record the explicit camera it resolves to)",
                        rec->file, seconds);
    if (!isfinite(seconds) || (last && seconds < last->seconds))
        return bw_error(BW_EARG, "%s: recording at %.17g s: not finite or "
                        "before the last camera's %.17g s", rec->file,
                        seconds, last ? last->seconds : 0.0);
    fault = camera_fault(c->position, c->focal_point, c->view_up, d);
    if (fault != CAM_OK)
        return bw_error(BW_EARG, "%s: recording at %.17g s: the camera "
                        "(position [%.15g, %.15g, %.15g], focal_point [%.15g, "
                        "%.15g, %.15g], view_up [%.15g, %.15g, %.15g]) %s",
                        rec->file, seconds, c->position[0], c->position[1],
                        c->position[2], c->focal_point[0], c->focal_point[1],
                        c->focal_point[2], c->view_up[0], c->view_up[1],
                        c->view_up[2], why[fault]);
    if (!(c->view_angle == 0 || (c->view_angle > 0 && c->view_angle < 180)) ||
        (last && (c->view_angle > 0) != (rec->k[0].angle > 0)))
        return bw_error(BW_EARG, "%s: recording at %.17g s: view_angle %.17g "
                        "(degrees in (0, 180) on every camera, or 0 on every "
                        "camera)", rec->file, seconds, c->view_angle);

    nk.seconds = seconds;
    memcpy(nk.pos, c->position, sizeof nk.pos);
    memcpy(nk.foc, c->focal_point, sizeof nk.foc);
    memcpy(nk.up, c->view_up, sizeof nk.up);
    nk.angle = c->view_angle;

    if (last && seconds == last->seconds) {
        *last = nk;     /* the same instant: the newer camera wins */
        return 0;
    }
    if (last && rec->n >= 2 && same_camera(&nk, last) &&
        same_camera(&nk, &rec->k[rec->n - 2])) {
        last->seconds = seconds;  /* the still interval goes on */
        return 0;
    }
    if (rec->n == rec->cap) {
        size_t cap = rec->cap ? 2 * rec->cap : 64;
        struct rec_key *k = realloc(rec->k, cap * sizeof *k);
        if (!k)
            return bw_error(BW_ENOMEM, "%s: out of memory for %zu recorded "
                            "cameras", rec->file, cap);
        rec->k = k;
        rec->cap = cap;
    }
    rec->k[rec->n++] = nk;
    return 0;
}

/* The shortest %.Ng (N = 15..17) that reads back as x. */
static void put_num(FILE *f, double x)
{
    char buf[32];
    for (int prec = 15; prec <= 17; prec++) {
        snprintf(buf, sizeof buf, "%.*g", prec, x);
        if (strtod(buf, NULL) == x)
            break;
    }
    fputs(buf, f);
}

static void put_vec(FILE *f, const char *name, const double v[3])
{
    fprintf(f, ", \"%s\": [", name);
    for (int j = 0; j < 3; j++) {
        if (j)
            fputs(", ", f);
        put_num(f, v[j]);
    }
    fputc(']', f);
}

static void write_key(FILE *f, const struct rec_key *k, double t, int more)
{
    fputs("  {\"time\": ", f);
    put_num(f, t);
    put_vec(f, "position", k->pos);
    put_vec(f, "focal_point", k->foc);
    put_vec(f, "view_up", k->up);
    if (k->angle > 0) {
        fputs(", \"view_angle\": ", f);
        put_num(f, k->angle);
    }
    fputs(more ? "},\n" : "}\n", f);
}

int path_record_close(struct path_recorder *rec)
{
    FILE *f = NULL;
    int rc = 0;
    double t0, span;

    if (!rec)
        return 0;
    if (rec->n == 0) {
        rc = bw_error(BW_EARG, "%s: no camera was recorded, no path written",
                      rec->file);
        goto out;
    }
    f = fopen(rec->tmp, "w");
    if (!f) {
        rc = bw_error(BW_EIO, "%s: cannot create '%s': %s", rec->file,
                      rec->tmp, strerror(errno));
        goto out;
    }
    t0 = rec->k[0].seconds;
    span = rec->k[rec->n - 1].seconds - t0;
    fputs("{\"keyframes\": [\n", f);
    if (rec->n == 1) {
        write_key(f, &rec->k[0], 0, 1);
        write_key(f, &rec->k[0], 1, 0);
    } else {
        /* Seconds increase strictly (span > 0), so times cannot fall, but
         * seconds a few ulps apart can scale to the same time: such a key
         * is dropped (the first and last never are). */
        double prev = -1;
        for (size_t i = 0; i < rec->n; i++) {
            int end = i + 1 == rec->n;
            double t = end ? 1 : (rec->k[i].seconds - t0) / span;
            if (!end && !(t > prev && t < 1))
                continue;
            write_key(f, &rec->k[i], t, !end);
            prev = t;
        }
    }
    fputs("]}\n", f);
    if (fflush(f) != 0 || ferror(f) || fsync(fileno(f)) != 0) {
        rc = bw_error(BW_EIO, "%s: writing '%s': %s", rec->file, rec->tmp,
                      strerror(errno));
        goto out;
    }
    if (fclose(f) != 0) {
        f = NULL;
        rc = bw_error(BW_EIO, "%s: writing '%s': %s", rec->file, rec->tmp,
                      strerror(errno));
        goto out;
    }
    f = NULL;
    if (rename(rec->tmp, rec->file) != 0)
        rc = bw_error(BW_EIO, "%s: cannot rename '%s' to it: %s", rec->file,
                      rec->tmp, strerror(errno));
out:
    if (f)
        fclose(f);
    if (rc && rec->n)
        unlink(rec->tmp);
    path_record_discard(rec);
    return rc;
}

void path_record_discard(struct path_recorder *rec)
{
    if (!rec)
        return;
    free(rec->k);
    free(rec->file);
    free(rec->tmp);
    free(rec);
}
