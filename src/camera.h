/*
 * camera.h - cameras (VTK names or orbits), the resolved view, rays and
 * per-tile frustums.
 *
 * Orbit convention: focal point at the volume box centre; view_up +z; the
 * direction from focal point to eye is (cos e sin a, -cos e cos a, sin e)
 * (azimuth 0, elevation 0 looks along +y); distance in box diagonals
 * (default 1.5); view angle 30 degrees unless given.  With K frames, frame f
 * adds f*360/K degrees of azimuth.
 *
 * Rays: the ray of canvas point (x, y) (pixel centres at +0.5) has direction
 *   d = dir + X*right + Y*up,  X = (2x/W - 1)*A*T,  Y = (1 - 2y/H)*T,
 * A = W/H, T = tan(view_angle/2): d is NOT normalised, its component along
 * dir is exactly 1, so a point eye + t*d has eye-space depth t.
 */
#ifndef CAMERA_H
#define CAMERA_H

#include <stdint.h>

struct cJSON;

struct camera {
    int orbit;                 /* 1: orbit spec, 0: explicit */
    double position[3], focal_point[3], view_up[3];
    double azimuth, elevation, distance;   /* orbit, degrees / diagonals */
    double view_angle;         /* degrees; 0 when not given */
};

struct view {
    double eye[3];
    double dir[3], right[3], up[3];  /* orthonormal, right = dir x up */
    double tan_half;                 /* tan(view_angle/2) */
    double aspect;                   /* canvas W / H */
    int64_t canvas_w, canvas_h;
};

/* Parses "orbit:azimuth=A,elevation=E,distance=D" (any subset, any order)
 * or a JSON file with position, focal_point, view_up, optional view_angle.
 * 0, or a negative BW_E* code with a message naming file, field, value
 * (a zero-length view direction or a view_up parallel to it is an error). */
int camera_parse(const char *spec, struct camera *c);

/* The JSON half of camera_parse: obj is the parsed camera object (a file's
 * content, or one arriving inline); what names it in messages.  On success
 * *c is an explicit camera; on failure *c is untouched. */
int camera_parse_json(const char *what, const struct cJSON *obj,
                      struct camera *c);

/* Resolves c for frame of nframes (nframes <= 1: no animation) against the
 * volume box and a canvas of W x H pixels.  view_angle: the camera's if
 * given, else wall_view_angle if > 0, else 30.  0 or -BW_EARG. */
int camera_view(const struct camera *c, const double box_lo[3],
                const double box_hi[3], int frame, int nframes,
                double wall_view_angle, int64_t W, int64_t H, struct view *v);

/* Direction (unit depth, see above) of the ray through canvas point (x, y). */
void view_ray(const struct view *v, double x, double y, double d[3]);

/* Frustum of the canvas rectangle [x0, x0+w] x [y0, y0+h] (pixel edges)
 * between depths near and far: planes[i] = (a, b, c, e) with a point p inside
 * when a*p.x + b*p.y + c*p.z + e >= 0.  Order: left, right, top, bottom,
 * near, far. */
void view_frustum(const struct view *v, double x0, double y0, double w,
                  double h, double near, double far, double planes[6][4]);

/* Canvas coordinates and depth of world point p; returns 0 when depth <= 0
 * (behind the eye; *x, *y untouched), 1 otherwise. */
int view_project(const struct view *v, const double p[3], double *x, double *y,
                 double *depth);

/* 1 when the box is entirely outside one plane of the frustum (culled). */
int frustum_culls_box(const double planes[6][4], const double lo[3],
                      const double hi[3]);

#endif
