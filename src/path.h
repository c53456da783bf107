/*
 * path.h - camera paths for movies (--path FILE.json): keyframed cameras
 * read from a JSON file and interpolated smoothly, and the recorder that
 * writes a steered camera out in the same format.
 *
 * Format:
 *
 *   {"keyframes": [
 *     {"time": 0, "position": [x, y, z], "focal_point": [x, y, z],
 *      "view_up": [x, y, z], "view_angle": 30},
 *     ...,
 *     {"time": 1, ...}]}
 *
 * - "keyframes": at least 2 objects; "time" in [0, 1], strictly increasing,
 *   the first exactly 0 and the last exactly 1 (the movie's first and last
 *   frame).  Each keyframe is an explicit camera as in a camera JSON file
 *   (VTK names): position and focal_point must differ, view_up must not be
 *   parallel to the view direction; view_up need not be unit or
 *   perpendicular (it is orthogonalised as camera_view does).
 * - "view_angle": degrees in (0, 180), on every keyframe or on none; on
 *   none, the path's cameras carry view_angle 0 and camera_view uses the
 *   wall's view angle or 30, as for a JSON camera.
 * - No other members are accepted, at the top or in a keyframe.  A bad
 *   field gets a message naming the file, the field (e.g.
 *   'keyframes[2].position') and the value.
 *
 * Interpolation, with the key times t_i as the spline's knots (a
 * time-parametrised, non-uniform Catmull-Rom, Barry-Goldman form, not the
 * centripetal one: the camera must be at key i at exactly time t_i, and a
 * distance-based parametrisation would move it off the clock):
 * - position and focal point: cubic Hermite segments; the tangent at an
 *   interior key is (h_i c_{i-1} + h_{i-1} c_i) / (h_{i-1} + h_i), where
 *   h_j = t_{j+1} - t_j and c_j = (p_{j+1} - p_j) / h_j is the velocity
 *   along chord j (the derivative of the parabola through the key and its
 *   two neighbours).  The path is C1 in time and passes exactly through
 *   every key.  A key equal to a neighbouring key gets tangent 0, so a
 *   still interval (two equal consecutive keys, as the recorder writes a
 *   camera that did not move) stays exactly still.  Position and focal
 *   point are splined independently (an orbit's fixed focal point stays
 *   fixed exactly).
 * - end tangents: the neighbouring interior tangent reflected in the end
 *   chord, so an end segment is the mirror image of how its neighbour key is
 *   passed (on an arc of a circle it is the same arc), and then its
 *   component along the chord is clamped to [0, 3] chord velocities, so the
 *   path never starts by moving back behind the first key (or arrives at
 *   the last from beyond it), and the end segment alone never overshoots
 *   along its chord (Fritsch-Carlson).  With 2 keys both tangents are the
 *   chord: the path is a straight line, linear in time.
 * - view_up: each key's view_up is first orthogonalised against the key's
 *   own view direction (the up its view has); between keys i and i+1 it is
 *   the spherical linear interpolation (slerp) of those two, at the
 *   segment's fraction s = (t - t_i) / h_i, then orthogonalised against the
 *   interpolated view direction and normalised.  Two consecutive keys whose
 *   ups are opposite are an error (the roll between them is undefined).
 * - view_angle: linear in time between keys.
 *
 * At load the path is sampled densely (at least 1024 samples, and 4 per
 * segment) and rejected, naming the time, if the eye reaches the focal
 * point, if view_up becomes parallel to the view direction, or if the view
 * direction or up turns more than 45 degrees between two neighbouring
 * samples (the eye passed through or close by the focal point, or up
 * passed close by the direction; an orbit turns 0.35 degrees a sample).
 *
 * Frames: with K frames, frame f is at time f / (K - 1) (K = 1: time 0), so
 * the first and last frames show the first and last keys exactly.
 */
#ifndef PATH_H
#define PATH_H

#include "camera.h"

struct cam_path;
struct path_recorder;

/* Reads and checks the path file.  On success *out is a new path (free it
 * with path_free) and 0 is returned; on failure *out is NULL and a negative
 * BW_E* code is returned (-BW_EARG for a missing file, -BW_EIO, -BW_ENOMEM,
 * -BW_EFORMAT for a bad field or a degenerate path) with a one-line message
 * naming the file, the field and the value, or the time. */
int path_load(const char *file, struct cam_path **out);

/* Frees p; NULL is fine. */
void path_free(struct cam_path *p);

/* The explicit camera (orbit 0) at time t in [0, 1]: position, focal point,
 * a unit view_up perpendicular to the view direction, view_angle (0 when
 * the keys give none).  Resolve it with camera_view(c, ..., 0, 1, ...):
 * frame 0 of 1, since camera_view spins an explicit camera about its up
 * when given nframes > 1.  0, or -BW_EARG (t outside [0, 1] or NaN; *c
 * untouched) with a message. */
int path_camera(const struct cam_path *p, double t, struct camera *c);

/* The time of frame of nframes: frame / (nframes - 1); 0 when nframes <= 1.
 * The last frame gets exactly 1. */
double path_frame_time(int frame, int nframes);

/* The number of keyframes (>= 2). */
int path_keyframes(const struct cam_path *p);

/* Keyframe i (0 <= i < path_keyframes) as the file gave it: *time and an
 * explicit camera with view_up unchanged.  0, or -BW_EARG for a bad i. */
int path_keyframe(const struct cam_path *p, int i, double *time,
                  struct camera *c);

/* Starts recording to file.  Checks that file's directory is writable
 * (creating and removing file.tmp); nothing is written until
 * path_record_close.  Returns the recorder, or NULL with a message. */
struct path_recorder *path_record_open(const char *file);

/* Adds the explicit camera c (orbit 0; view_angle 0 = not given) seen at
 * seconds since any fixed origin (bw_now() will do).  Seconds must not go
 * backwards; a camera at the same seconds as the last replaces it.  A
 * camera equal (bit for bit) to the last two added extends their still
 * interval instead of adding a key, so a still camera costs two keys, its
 * first and last moment.  0, or -BW_EARG with a message (orbit camera,
 * non-finite or degenerate camera, time going backwards, view_angle given
 * on some cameras and not on others) or -BW_ENOMEM; the recorder stays
 * usable and holds the cameras added before. */
int path_record_add(struct path_recorder *rec, const struct camera *c,
                    double seconds);

/* Writes the path (times scaled to [0, 1] by the recorded duration; a single
 * camera is written at times 0 and 1) to file.tmp, syncs it and renames it
 * to file, so a killed run leaves no half-written path.  Frees rec (NULL
 * is fine: returns 0).  0, or a negative BW_E* code with a message (no
 * camera recorded: -BW_EARG and no file; write failure: -BW_EIO, file.tmp
 * removed, file untouched). */
int path_record_close(struct path_recorder *rec);

/* Frees rec without writing anything; NULL is fine. */
void path_record_discard(struct path_recorder *rec);

#endif
