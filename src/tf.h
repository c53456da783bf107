/*
 * tf.h - 1D transfer functions: ParaView colour-map JSON and presets; the
 * exact float64 evaluation (for the reference) and the lookup table the
 * kernel reads; opacity correction.
 *
 * Opacity convention: a TF opacity a is the opacity of a slab s0 thick (s0 =
 * the smallest voxel spacing of the finest level).  A sample representing a
 * length d gets a' = 1 - (1-a)^(d/s0), computed as -expm1((d/s0)*log1p(-a)).
 * The table therefore stores L = log1p(-a) (clamped to >= TF_LMIN so that
 * interpolation never meets -inf), not a.  Colours are not premultiplied.
 */
#ifndef TF_H
#define TF_H

#include "bw.h"

struct cJSON;

#define TF_LMIN (-1.0e30)
#define TF_TABLE_N16 4096     /* entries of a u16 table */

struct tf_rgb_point { double x, r, g, b; };
struct tf_alpha_point { double x, a, mid, sharp; };

enum tf_colorspace { TF_RGB = 0, TF_HSV, TF_LAB, TF_DIVERGING };

struct tf {
    char name[128];
    enum tf_colorspace space;
    int n_rgb, n_alpha;
    struct tf_rgb_point *rgb;       /* sorted by x */
    struct tf_alpha_point *alpha;   /* sorted by x */
    int is_preset;                  /* presets always fit the data range */
};

/* Parses a preset name ("grey", "ct-bone", "rainbow", "cool-warm") or a
 * ParaView JSON export (array with one object: RGBPoints, Points, ColorSpace,
 * Name).  A file without Points gets a linear ramp 0..1 over its RGB range.
 * 0, or a negative BW_E* with a message naming the file, field, value. */
int tf_parse(const char *spec, struct tf *tf);
/* The JSON half of tf_parse: root is a parsed ParaView colour map (the
 * exported one-element array or the object itself); what names it in
 * messages and is the name when the map has no Name.  On failure *tf is
 * left empty (nothing to free). */
int tf_parse_json(const char *what, const struct cJSON *root, struct tf *tf);
void tf_free(struct tf *tf);
/* Linearly rescales every point so the TF spans [lo, hi]. */
void tf_rescale(struct tf *tf, double lo, double hi);
/* The x range [lo, hi] spanned by the TF's points. */
void tf_range(const struct tf *tf, double *lo, double *hi);
/* Exact colour and opacity at x (input units), clamped at the ends, with
 * ParaView's midpoint/sharpness semantics and colour-space interpolation. */
void tf_eval(const struct tf *tf, double x, double rgba[4]);

/* Kernel lookup table over stored values: entry i is at stored value
 * lo + i/scale; rgbl[4i..4i+3] = r, g, b, L.  Values are looked up with
 * linear interpolation between entries, clamped at both ends. */
struct tf_table {
    int n;
    float lo, scale;
    float *rgbl;
};

/* Builds the table for stored type (BW_U8: 256 entries, one per value over
 * 0..255; BW_U16: 4096 entries over the TF's own range in stored units, so a
 * narrow window is not quantised).  map_lo/map_hi: the store's value mapping.
 * 0 or -BW_ENOMEM. */
int tf_table_build(const struct tf *tf, enum bw_type stored, double map_lo,
                   double map_hi, struct tf_table *t);
void tf_table_free(struct tf_table *t);

/* Opacity correction in float64: 1 - (1-a)^ratio, exact for tiny a and any
 * ratio; a = 1 gives 1. */
double tf_correct_opacity(double a, double ratio);

#endif
