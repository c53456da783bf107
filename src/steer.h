/*
 * steer.h - the steered state of a live session: the camera, sampling,
 * level-of-detail error and clipping, and how a control command
 * (control.h) changes them.  Plain C: every rank holds one and applies the
 * same commands in the same order, so every rank has the same state.
 *
 * The camera is kept explicit (position, focal point, view up, view angle),
 * as VTK keeps it.  Orbit commands are VTK's Azimuth and Elevation: the
 * position turns about the focal point, azimuth about the view up, then
 * elevation about the right vector, and the view up is made orthogonal to
 * the new direction again (an elevation that would look along the view up
 * is refused).  Zoom divides the distance to the focal point; pan moves
 * focal point and position together by (dx, dy) canvas pixels at the focal
 * distance: dx to the right, dy down (as a mouse drags).
 */
#ifndef STEER_H
#define STEER_H

#include "camera.h"
#include "control.h"
#include "render.h"

/* What a command changed. */
enum {
    STEER_VIEW = 1,
    STEER_TF = 2,
    STEER_SAMPLING = 4,
    STEER_LOD = 8,
    STEER_CLIP = 16,
};

struct steer {
    struct camera cam;          /* explicit (orbit = 0), view_angle > 0 */
    double sampling, lod_error;
    struct render_clip clip;
    int64_t canvas_w, canvas_h;
};

/* Starts from camera c resolved against the volume box and canvas (an orbit
 * becomes the explicit camera of its frame 0; view_angle from the camera,
 * else wall_view_angle, else 30).  0 or a negative BW_E* with message. */
int steer_init(struct steer *st, const struct camera *c, const double box_lo[3],
               const double box_hi[3], double wall_view_angle, int64_t W, int64_t H,
               double sampling, double lod_error, const struct render_clip *clip);

/* Applies cmd: returns the STEER_* bits it changed (0 for snapshot, record,
 * stats and quit, which the caller carries out), or a negative BW_E* with a
 * message naming the command and value, the state unchanged. */
int steer_apply(struct steer *st, const struct control_cmd *cmd);

/* The current view. */
int steer_view(const struct steer *st, const double box_lo[3], const double box_hi[3],
               struct view *v);

#endif
