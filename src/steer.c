/* steer.c - the steered state and its commands; see steer.h. */
#include "steer.h"
#include "vec3.h"

#include <math.h>
#include <string.h>

static const double deg = 3.14159265358979323846 / 180.0;

/* 0 when v had a non-zero, finite length and is now unit; -1 otherwise. */
static int normalise(double v[3])
{
    double n = vec3_normalize(v);
    return n > 0 && isfinite(n) ? 0 : -1;
}

/* Rotates v about unit axis k by angle t (Rodrigues). */
static void rotate(double v[3], const double k[3], double t)
{
    double c = cos(t), s = sin(t), kv[3], kd = vec3_dot(k, v), r[3];
    vec3_cross(k, v, kv);
    for (int a = 0; a < 3; a++)
        r[a] = v[a] * c + kv[a] * s + k[a] * kd * (1 - c);
    memcpy(v, r, sizeof r);
}

int steer_init(struct steer *st, const struct camera *c, const double box_lo[3],
               const double box_hi[3], double wall_view_angle, int64_t W, int64_t H,
               double sampling, double lod_error, const struct render_clip *clip)
{
    struct view v;
    int rc = camera_view(c, box_lo, box_hi, 0, 1, wall_view_angle, W, H, &v);
    if (rc < 0)
        return rc;
    memset(st, 0, sizeof *st);
    st->cam.orbit = 0;
    memcpy(st->cam.position, v.eye, sizeof v.eye);
    if (c->orbit) {
        for (int a = 0; a < 3; a++)
            st->cam.focal_point[a] = 0.5 * (box_lo[a] + box_hi[a]);
    } else {
        memcpy(st->cam.focal_point, c->focal_point, sizeof c->focal_point);
    }
    memcpy(st->cam.view_up, v.up, sizeof v.up);
    st->cam.view_angle = 2.0 * atan(v.tan_half) / deg;
    st->sampling = sampling;
    st->lod_error = lod_error;
    if (clip)
        st->clip = *clip;
    st->canvas_w = W;
    st->canvas_h = H;
    return 0;
}

int steer_view(const struct steer *st, const double box_lo[3], const double box_hi[3],
               struct view *v)
{
    return camera_view(&st->cam, box_lo, box_hi, 0, 1, 0, st->canvas_w, st->canvas_h, v);
}

/* Orbit: azimuth about view up, elevation about right, through the focal
 * point; view up re-orthogonalised. */
static int orbit(struct steer *st, double az, double el)
{
    struct camera c = st->cam;
    double off[3], up[3], dir[3], right[3];
    for (int a = 0; a < 3; a++)
        off[a] = c.position[a] - c.focal_point[a];
    memcpy(up, c.view_up, sizeof up);
    if (normalise(up) < 0)
        return bw_error(BW_EARG, "orbit: the camera has no view up");
    rotate(off, up, az * deg);
    for (int a = 0; a < 3; a++)
        dir[a] = -off[a];
    vec3_cross(dir, up, right);
    if (normalise(right) < 0)
        return bw_error(BW_EARG, "orbit: the view direction is parallel to the view up");
    rotate(off, right, el * deg);
    /* new direction and an up orthogonal to it, turned with the camera */
    for (int a = 0; a < 3; a++)
        dir[a] = -off[a];
    rotate(up, right, el * deg);
    double d2 = vec3_dot(dir, dir), k = vec3_dot(up, dir) / d2;
    for (int a = 0; a < 3; a++)
        up[a] -= k * dir[a];
    if (normalise(up) < 0 || normalise(dir) < 0)
        return bw_error(BW_EARG, "orbit: elevation %.15g would look along the view up", el);
    for (int a = 0; a < 3; a++) {
        c.position[a] = c.focal_point[a] + off[a];
        c.view_up[a] = up[a];
    }
    st->cam = c;
    return STEER_VIEW;
}

static int zoom(struct steer *st, double f)
{
    if (!(f > 0) || !isfinite(f))
        return bw_error(BW_EARG, "zoom: %.15g is not a positive factor", f);
    for (int a = 0; a < 3; a++)
        st->cam.position[a] =
            st->cam.focal_point[a] + (st->cam.position[a] - st->cam.focal_point[a]) / f;
    return STEER_VIEW;
}

static int pan(struct steer *st, const double d[2])
{
    double dir[3], right[3], up[3];
    for (int a = 0; a < 3; a++)
        dir[a] = st->cam.focal_point[a] - st->cam.position[a];
    double dist = sqrt(vec3_dot(dir, dir));
    memcpy(up, st->cam.view_up, sizeof up);
    if (normalise(dir) < 0)
        return bw_error(BW_EARG, "pan: the camera sits on its focal point");
    vec3_cross(dir, up, right);
    if (normalise(right) < 0)
        return bw_error(BW_EARG, "pan: the view direction is parallel to the view up");
    vec3_cross(right, dir, up);
    /* world size of a canvas pixel at the focal distance */
    double px = 2.0 * dist * tan(0.5 * st->cam.view_angle * deg) / (double)st->canvas_h;
    for (int a = 0; a < 3; a++) {
        double m = (d[0] * right[a] - d[1] * up[a]) * px;
        st->cam.focal_point[a] += m;
        st->cam.position[a] += m;
    }
    return STEER_VIEW;
}

static int camera(struct steer *st, const struct camera *c)
{
    double dir[3], up[3], r[3];
    for (int a = 0; a < 3; a++)
        dir[a] = c->focal_point[a] - c->position[a];
    memcpy(up, c->view_up, sizeof up);
    vec3_cross(dir, up, r);
    if (normalise(dir) < 0 || normalise(r) < 0)
        return bw_error(BW_EARG, "camera: position on the focal point, or view_up "
                        "parallel to the view direction");
    double va = st->cam.view_angle;
    st->cam = *c;
    st->cam.orbit = 0;
    if (!(c->view_angle > 0))
        st->cam.view_angle = va;
    return STEER_VIEW;
}

static int clip(struct steer *st, const struct control_clip *c)
{
    struct render_clip n = st->clip;
    if (c->set_box) {
        n.box = c->box_on;
        for (int a = 0; a < 3; a++) {
            n.lo[a] = c->box[a];
            n.hi[a] = c->box[a + 3];
        }
    }
    if (c->set_planes) {
        if (c->n_planes > BW_MAX_CLIP)
            return bw_error(BW_EARG, "clip: %d planes (at most %d)", c->n_planes, BW_MAX_CLIP);
        n.nplanes = c->n_planes;
        memcpy(n.planes, c->planes, sizeof c->planes[0] * (size_t)c->n_planes);
    }
    st->clip = n;
    return STEER_CLIP;
}

int steer_apply(struct steer *st, const struct control_cmd *cmd)
{
    switch (cmd->kind) {
    case CONTROL_CAMERA: return camera(st, &cmd->camera);
    case CONTROL_ORBIT: return orbit(st, cmd->orbit.azimuth, cmd->orbit.elevation);
    case CONTROL_ZOOM: return zoom(st, cmd->zoom);
    case CONTROL_PAN: return pan(st, cmd->pan);
    case CONTROL_TF: return STEER_TF;
    case CONTROL_SAMPLING:
        if (!(cmd->sampling > 0) || !isfinite(cmd->sampling))
            return bw_error(BW_EARG, "sampling: %.15g must be > 0", cmd->sampling);
        st->sampling = cmd->sampling;
        return STEER_SAMPLING;
    case CONTROL_LOD_ERROR:
        if (!(cmd->lod_error >= 0) || !isfinite(cmd->lod_error))
            return bw_error(BW_EARG, "lod_error: %.15g must be >= 0", cmd->lod_error);
        st->lod_error = cmd->lod_error;
        return STEER_LOD;
    case CONTROL_CLIP: return clip(st, &cmd->clip);
    case CONTROL_SNAPSHOT:
    case CONTROL_RECORD:
    case CONTROL_STATS:
    case CONTROL_QUIT:
        return 0;
    }
    return bw_error(BW_EARG, "steer: unknown command kind %d", (int)cmd->kind);
}
