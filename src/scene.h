/*
 * scene.h - what brickwall-render and brickwall-ref share about a scene: the
 * wall, the camera, the transfer function fitted to the data, the per-frame
 * view, and the output file names.
 */
#ifndef SCENE_H
#define SCENE_H

#include "camera.h"
#include "tf.h"
#include "wall.h"

#include <stddef.h>

struct scene {
    struct wall wall;
    struct camera cam;
    struct tf tf;
    int frames;          /* >= 1 */
};

/* Parses the three specs (see wall.h, camera.h, tf.h).  0 or a negative
 * BW_E* code with the message of the spec that failed. */
int scene_load(struct scene *sc, const char *wall, const char *camera,
               const char *tf, int frames);
/* Fits the TF to data of value range [lo, hi] (input units) as tf_fit()
 * says: window (center, width; NULL for none) first, CT presets at their
 * HU on int16 input (input_type BW_I16), other presets (or any TF with
 * rescale) to [lo, hi]; a TF file otherwise keeps its own units. */
void scene_fit_tf(struct scene *sc, double lo, double hi, int rescale,
                  enum bw_type input_type, const double *window);
/* The view of frame f for a volume box. */
int scene_view(const struct scene *sc, const double box_lo[3],
               const double box_hi[3], int frame, struct view *v);
/* "DIR/tile_c{col}_r{row}_{frame:05d}.EXT" into buf. */
void scene_tile_path(char *buf, size_t n, const char *dir, int col, int row,
                     int frame, const char *ext);
/* Creates dir and its parents (like mkdir -p).  0 or -BW_EIO. */
int scene_mkdir_p(const char *dir);
void scene_free(struct scene *sc);

#endif
