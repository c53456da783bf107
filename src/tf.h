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
    double hu_lo, hu_hi;            /* CT presets (ct-bone, ct-soft, ct-lung):
                                       the Hounsfield units their points span
                                       (-1024..3071); 0, 0 for the others */
};

/* Parses a preset name ("grey", "ct-bone", "ct-soft", "ct-lung", "rainbow",
 * "cool-warm") or a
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
/* Fits the TF for drawing data whose value range is [data_lo, data_hi]
 * (input units), in this order: with window = {center, width} (not NULL)
 * the TF is rescaled to [center - width/2, center + width/2], whatever it
 * is; a CT preset on input in Hounsfield units (input_hu: the store's input
 * was int16) is put at its own HU (hu_lo..hu_hi); any other preset, or any
 * TF when rescale is set, is fitted to the data range; a TF file is
 * otherwise left in its own units. */
void tf_fit(struct tf *tf, double data_lo, double data_hi, int rescale, int input_hu,
            const double *window);
/* Parses --window's "CENTER,WIDTH" (input units, WIDTH > 0, both finite)
 * into window[0], window[1].  0, or -BW_EARG with a message naming
 * --window and the value. */
int tf_window_parse(const char *spec, double window[2]);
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
/* The table for a store with no data (store.h): stored 0 is no data.  One
 * entry per stored value (lo 0, scale 1) from 0 up to the TF's top (at most
 * the stored maximum, so at most 65536 entries); entry 0 is transparent
 * (L = 0) with entry 1's colour, every other entry as tf_table_build's.  A
 * value interpolated between no data (0) and valid stored value 1 is thus
 * blended towards transparent, and one between 0 and a valid v classifies
 * as v's neighbourhood of the TF says -- as if the no-data voxel held the
 * value of stored 0 under a TF transparent there.  0, -BW_EARG or
 * -BW_ENOMEM. */
int tf_table_build_nodata(const struct tf *tf, enum bw_type stored, double map_lo,
                          double map_hi, struct tf_table *t);
void tf_table_free(struct tf_table *t);

/*
 * Pre-integration table (Engel, Kraus and Ertl 2001) for the kernel's
 * --classify pre.  Entry (i, j) describes a ray segment along which the
 * stored value runs linearly from the front value f = lo + i/scale to the
 * back value b = lo + j/scale, under the piecewise-linear TF of a 1D table t
 * (the function post-classification samples: r, g, b, L linear between t's
 * entries, held at its end entries beyond them).  rgbl[4(j n + i) + c]:
 *   c = 3  Lbar, the mean of L over [f, b] (L(f) when f = b), from exact
 *          prefix integrals of L: a segment of length ratio*s0 then has
 *          opacity -expm1(ratio * Lbar), exactly (for a value linear along
 *          it) at every length -- the table holds no sample length, and the
 *          kernel corrects each sample's true length as post-classification
 *          does;
 *   c < 3  the segment's colour: the extinction-weighted mean colour
 *          int c L / int L over [f, b] (the plain mean where the segment is
 *          transparent), which the kernel premultiplies by the segment's
 *          opacity.  This is the classic formula with its self-attenuation
 *          term: exact for a colour constant along the segment; otherwise a
 *          colour change inside a segment of optical depth D is weighted up
 *          to tanh(D/4) (relative) away from the exact front-to-back
 *          integral.
 * L is floored at -TF_PREINT_LCAP (an opaque entry's TF_LMIN would swamp
 * the prefix sums); any sample of at least 1/1000 of s0 saturates there.
 */
#define TF_PREINT_LCAP 1.0e5
#define TF_PREINT_N8 256      /* entries per axis for u8 data: one per value */
#define TF_PREINT_N16 512     /* per axis for u16 data (measured: 1024 and 2048 gain <= 0.2 dB) */

struct tf_preint {
    int n;                    /* entries per axis */
    float lo, scale;          /* value of index i: lo + i/scale (stored units) */
    float *rgbl;              /* n*n entries of (r, g, b, Lbar) */
};

/* Builds the n x n table of t over the stored-value interval [lo, hi] (lo
 * < hi, finite; n in 2..4096): entry i at lo + i (hi - lo)/(n - 1), from the
 * float lo and scale the kernel uses.  [lo, hi] should hold every value a
 * sample can take (the kernel clamps to it, which shortens a segment that
 * leaves it).  0, -BW_EARG (bad n, interval or table) or -BW_ENOMEM; on
 * failure *p is empty (nothing to free). */
int tf_preint_build(const struct tf_table *t, double lo, double hi, int n,
                    struct tf_preint *p);
void tf_preint_free(struct tf_preint *p);

/* Opacity correction in float64: 1 - (1-a)^ratio, exact for tiny a and any
 * ratio; a = 1 gives 1. */
double tf_correct_opacity(double a, double ratio);

#endif
