/*
 * synthetic.h - analytic test volumes, evaluated voxel by voxel (for prep)
 * or at any point (for the float64 reference renderer).
 *
 * Names: "gradient" (u16; value rises linearly along z over 0..65535: voxel
 * k has round(65535*k/(nz-1)), 0 when nz == 1), "marschner-lobb" (the
 * Marschner-Lobb signal, fM = 6, alpha = 0.25, over [-1,1]^3, values in
 * [0,1], stored as u16 with mapping [0,1]), "demo" (u16 nested shells and
 * blobs, values 0..65535), "ramp" (u16, 16384 px + 16384 py + 32768 pz at
 * the voxel centre: exact under the bricker's 2x2x2 means for power-of-two
 * sizes, so each coarser level is the ramp of its size; see synthetic.c).  Spec: "NAME:N" (cube) or "NAME:X,Y,Z".
 *
 * Coordinates: p in [0,1]^3 is the normalized position in the volume box;
 * voxel (i,j,k) is evaluated at its centre ((i+.5)/nx, (j+.5)/ny, (k+.5)/nz).
 */
#ifndef SYNTHETIC_H
#define SYNTHETIC_H

#include "bw.h"
#include <stdint.h>

enum synth_kind { SYNTH_GRADIENT = 1, SYNTH_MARSCHNER_LOBB, SYNTH_DEMO, SYNTH_RAMP };

struct synth {
    enum synth_kind kind;
    int64_t dims[3];
    double fm, alpha;             /* Marschner-Lobb parameters */
    enum bw_type input_type;      /* BW_U16 (gradient, demo, ramp), BW_F32 (ML) */
    double map_lo, map_hi;        /* input units of stored 0 and 65535 */
};

/* Parses spec into *s.  0, or -BW_EARG with a message naming the spec. */
int synth_parse(const char *spec, struct synth *s);
/* The continuous signal at normalized point p, in input units. */
double synth_eval(const struct synth *s, const double p[3]);
/* The stored (u16) value of voxel (i,j,k): rounded mapping of the voxel
 * value; for gradient exactly round(65535*k/(nz-1)). */
uint16_t synth_voxel(const struct synth *s, int64_t i, int64_t j, int64_t k);

#endif
