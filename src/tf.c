/*
 * tf.c - 1D transfer functions: presets, ParaView colour-map JSON, exact
 * evaluation, the kernel's lookup table, opacity correction.
 *
 * Colour between two RGB points is interpolated in the TF's colour space:
 *   RGB        linear in the stored (sRGB-encoded) components;
 *   HSV        linear in h, s, v, hue going the short way round;
 *   Lab        linear in CIELAB (sRGB -> linear -> XYZ -> Lab, D65 white);
 *   Diverging  Moreland's Msh interpolation ("Diverging Color Maps for
 *              Scientific Visualization", 2009): two distinct saturated
 *              ends get an unsaturated midpoint of magnitude
 *              max(M1, M2, 88); an unsaturated end borrows the saturated
 *              end's hue, spun so the perceptual change stays even.
 * Results are clamped to [0, 1].  Opacity follows vtkPiecewiseFunction:
 * between points i and i+1 the position s in [0, 1] is remapped so that
 * point i's midpoint lands at 0.5; sharpness < 0.01 is linear, > 0.99 a step
 * at the midpoint, anything between a Hermite curve over s compressed
 * towards the midpoint with exponent 1 + 10*sharpness and end slopes
 * (1 - sharpness)*(y2 - y1), clamped to [min(y1,y2), max(y1,y2)].
 * Outside the points both colour and opacity hold the end values; at a
 * repeated x the later point wins (right-continuous).
 *
 * Lookup table layout (tf_table.rgbl): n entries of 4 floats r, g, b, L with
 * L = log1p(-opacity) >= TF_LMIN; entry i sits at stored value
 * lo + i/scale, computed from the float lo and scale the kernel will use.
 */
#define _POSIX_C_SOURCE 200809L
#include "tf.h"
#include "json.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

/* Smallest width, in stored units, a table spans (degenerate TFs). */
#define TABLE_MIN_WIDTH 1e-3

static const double pi = 3.14159265358979323846;

/* ---- presets (on [0, 1]) ---- */

struct preset {
    const char *name;
    enum tf_colorspace space;
    int n_rgb, n_alpha;
    const struct tf_rgb_point *rgb;
    const struct tf_alpha_point *alpha;
    double hu_lo, hu_hi;    /* CT presets: the HU of x = 0 and x = 1 */
};

/* CT presets are written as fractions of HU_LO..HU_HI, so that on data that
 * is not in HU they fit the data range exactly as before; HU(h) is the
 * fraction of h Hounsfield units. */
#define HU_LO (-1024.0)
#define HU_HI 3071.0
#define HU(h) (((h) - HU_LO) / (HU_HI - HU_LO))

static const struct tf_rgb_point grey_rgb[] = {
    {0, 0, 0, 0}, {1, 1, 1, 1}};
static const struct tf_alpha_point grey_alpha[] = {
    {0, 0, 0.5, 0}, {1, 0.5, 0.5, 0}};

/* Fractions of a CT range of about -1024..3071 HU: air near 0, fat ~0.22,
 * soft tissue ~0.25..0.28, bone from ~0.32 up. */
static const struct tf_rgb_point ct_rgb[] = {
    {0.00, 0.00, 0.00, 0.00},
    {0.22, 0.55, 0.20, 0.12},
    {0.28, 0.85, 0.45, 0.35},
    {0.36, 0.95, 0.85, 0.75},
    {0.50, 1.00, 1.00, 1.00},
    {1.00, 1.00, 1.00, 1.00}};
static const struct tf_alpha_point ct_alpha[] = {
    {0.00, 0.00, 0.5, 0}, {0.22, 0.00, 0.5, 0}, {0.25, 0.04, 0.5, 0},
    {0.30, 0.05, 0.5, 0}, {0.42, 0.85, 0.5, 0}, {1.00, 0.95, 0.5, 0}};

/* Soft tissue: fat (-100 HU) faint yellow, muscle and organs (20..80 HU)
 * red, contrast and bone (> 200 HU) pale and opaque; air transparent. */
static const struct tf_rgb_point ctsoft_rgb[] = {
    {0.0, 0.00, 0.00, 0.00},
    {HU(-200), 0.60, 0.50, 0.20},
    {HU(-100), 0.90, 0.80, 0.40},
    {HU(20), 0.80, 0.30, 0.25},
    {HU(80), 0.95, 0.45, 0.40},
    {HU(300), 1.00, 0.95, 0.90},
    {1.0, 1.00, 1.00, 1.00}};
static const struct tf_alpha_point ctsoft_alpha[] = {
    {0.0, 0.00, 0.5, 0}, {HU(-200), 0.00, 0.5, 0}, {HU(-100), 0.02, 0.5, 0},
    {HU(0), 0.04, 0.5, 0}, {HU(80), 0.20, 0.5, 0}, {HU(300), 0.60, 0.5, 0},
    {1.0, 0.80, 0.5, 0}};

/* Lung: air (< -950 HU) transparent, parenchyma (-900..-500 HU) a faint
 * blue haze, vessels and airway walls (-300..100 HU) red, the chest wall
 * beyond it faint so that it does not hide the lungs. */
static const struct tf_rgb_point ctlung_rgb[] = {
    {0.0, 0.00, 0.00, 0.00},
    {HU(-900), 0.30, 0.50, 0.90},
    {HU(-500), 0.60, 0.75, 1.00},
    {HU(-300), 0.90, 0.40, 0.35},
    {HU(100), 1.00, 0.60, 0.55},
    {1.0, 1.00, 1.00, 1.00}};
static const struct tf_alpha_point ctlung_alpha[] = {
    {0.0, 0.00, 0.5, 0}, {HU(-950), 0.00, 0.5, 0}, {HU(-850), 0.01, 0.5, 0},
    {HU(-500), 0.03, 0.5, 0}, {HU(-300), 0.35, 0.5, 0}, {HU(100), 0.10, 0.5, 0},
    {1.0, 0.05, 0.5, 0}};

static const struct tf_rgb_point rainbow_rgb[] = {
    {0.00, 0, 0, 1}, {0.25, 0, 1, 1}, {0.50, 0, 1, 0}, {0.75, 1, 1, 0},
    {1.00, 1, 0, 0}};
static const struct tf_alpha_point ramp_alpha[] = {
    {0, 0, 0.5, 0}, {1, 1, 0.5, 0}};

/* ParaView's default "Cool to Warm". */
static const struct tf_rgb_point coolwarm_rgb[] = {
    {0.0, 0.23137254902, 0.298039215686, 0.752941176471},
    {0.5, 0.865, 0.865, 0.865},
    {1.0, 0.705882352941, 0.0156862745098, 0.149019607843}};

#define N(a) ((int)(sizeof(a) / sizeof((a)[0])))
static const struct preset presets[] = {
    {"grey", TF_RGB, N(grey_rgb), N(grey_alpha), grey_rgb, grey_alpha, 0, 0},
    {"ct-bone", TF_RGB, N(ct_rgb), N(ct_alpha), ct_rgb, ct_alpha, HU_LO, HU_HI},
    {"ct-soft", TF_RGB, N(ctsoft_rgb), N(ctsoft_alpha), ctsoft_rgb, ctsoft_alpha,
     HU_LO, HU_HI},
    {"ct-lung", TF_RGB, N(ctlung_rgb), N(ctlung_alpha), ctlung_rgb, ctlung_alpha,
     HU_LO, HU_HI},
    {"rainbow", TF_RGB, N(rainbow_rgb), N(ramp_alpha), rainbow_rgb,
     ramp_alpha, 0, 0},
    {"cool-warm", TF_DIVERGING, N(coolwarm_rgb), N(ramp_alpha), coolwarm_rgb,
     ramp_alpha, 0, 0},
};

/* ---- small helpers ---- */


/* ---- parsing ---- */

/* Reads a flat array of 4-tuples into a malloc'd array of doubles.  *count
 * is the number of tuples; a missing field gives *vals = NULL, *count = 0. */
static int get_tuples(const char *path, const cJSON *obj, const char *key,
                      const char *const names[4], double **vals, int *count)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
    const cJSON *e;
    char got[256];
    int n, i = 0;
    double *d;

    *vals = NULL;
    *count = 0;
    if (!v)
        return 0;
    if (!cJSON_IsArray(v))
        return bw_error(BW_EFORMAT,
                        "%s: field '%s': expected a flat array [%s, %s, %s, "
                        "%s, ...], got %s", path, key, names[0], names[1],
                        names[2], names[3], bw_json_fmt(v, got, sizeof got));
    n = cJSON_GetArraySize(v);
    if (n == 0 || n % 4 != 0)
        return bw_error(BW_EFORMAT,
                        "%s: field '%s': length %d is not a positive multiple "
                        "of 4 ([%s, %s, %s, %s, ...])", path, key, n, names[0],
                        names[1], names[2], names[3]);
    d = malloc((size_t)n * sizeof *d);
    if (!d)
        return bw_error(BW_ENOMEM, "%s: field '%s': out of memory for %d "
                        "numbers", path, key, n);
    cJSON_ArrayForEach(e, v) {
        if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble)) {
            free(d);
            return bw_error(BW_EFORMAT,
                            "%s: field '%s' element %d (point %d, %s): "
                            "expected a finite number, got %s", path, key, i,
                            i / 4, names[i % 4], bw_json_fmt(e, got, sizeof got));
        }
        d[i++] = e->valuedouble;
    }
    *vals = d;
    *count = n / 4;
    return 0;
}

/* Checks x non-decreasing and components 1..3 in [0, 1]. */
static int check_tuples(const char *path, const char *key,
                        const char *const names[4], const double *d, int count)
{
    for (int p = 0; p < count; p++) {
        if (p > 0 && d[4 * p] < d[4 * (p - 1)])
            return bw_error(BW_EFORMAT,
                            "%s: field '%s' element %d (point %d, x): %.15g is "
                            "less than the previous x %.15g (x must not "
                            "decrease)", path, key, 4 * p, p, d[4 * p],
                            d[4 * (p - 1)]);
        for (int c = 1; c < 4; c++) {
            double v = d[4 * p + c];
            if (!(v >= 0 && v <= 1))
                return bw_error(BW_EFORMAT,
                                "%s: field '%s' element %d (point %d, %s): "
                                "%.15g is outside [0, 1]", path, key,
                                4 * p + c, p, names[c], v);
        }
    }
    return 0;
}

static int parse_space(const char *path, const cJSON *obj,
                       enum tf_colorspace *space)
{
    static const struct { const char *name; enum tf_colorspace s; } names[] = {
        {"RGB", TF_RGB}, {"HSV", TF_HSV}, {"Lab", TF_LAB}, {"CIELAB", TF_LAB},
        {"Diverging", TF_DIVERGING}};
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, "ColorSpace");
    char got[256];
    *space = TF_RGB;
    if (!v)
        return 0;
    if (cJSON_IsString(v))
        for (int i = 0; i < N(names); i++)
            if (strcasecmp(v->valuestring, names[i].name) == 0) {
                *space = names[i].s;
                return 0;
            }
    return bw_error(BW_EFORMAT,
                    "%s: field 'ColorSpace': expected \"RGB\", \"HSV\", "
                    "\"Lab\" or \"Diverging\", got %s", path,
                    bw_json_fmt(v, got, sizeof got));
}

static int parse_paraview(const char *path, const cJSON *root, struct tf *tf)
{
    static const char *const rgb_names[4] = {"x", "red", "green", "blue"};
    static const char *const a_names[4] = {"x", "opacity", "midpoint",
                                           "sharpness"};
    const cJSON *obj = root, *v;
    double *rgb = NULL, *alpha = NULL;
    int n_rgb = 0, n_alpha = 0, rc;
    char got[256];

    if (cJSON_IsArray(root)) {
        obj = cJSON_GetArrayItem(root, 0);
        if (!cJSON_IsObject(obj))
            return bw_error(BW_EFORMAT,
                            "%s: expected an array whose first element is a "
                            "colour-map object, got %s", path,
                            bw_json_fmt(obj, got, sizeof got));
    } else if (!cJSON_IsObject(root)) {
        return bw_error(BW_EFORMAT,
                        "%s: expected a ParaView colour map (an array with "
                        "one object holding RGBPoints), got %s", path,
                        bw_json_fmt(root, got, sizeof got));
    }
    if (!cJSON_GetObjectItemCaseSensitive(obj, "RGBPoints"))
        return bw_error(BW_EFORMAT,
                        "%s: field 'RGBPoints': missing (expected [x, r, g, b, "
                        "...])", path);
    v = cJSON_GetObjectItemCaseSensitive(obj, "UseLogScale");
    if (v && (cJSON_IsTrue(v) || (cJSON_IsNumber(v) && v->valuedouble != 0)))
        return bw_error(BW_EFORMAT,
                        "%s: field 'UseLogScale': %s is not supported (linear "
                        "scale only)", path, bw_json_fmt(v, got, sizeof got));
    if ((rc = parse_space(path, obj, &tf->space)))
        return rc;
    v = cJSON_GetObjectItemCaseSensitive(obj, "Name");
    if (v && !cJSON_IsString(v))
        return bw_error(BW_EFORMAT, "%s: field 'Name': expected a string, "
                        "got %s", path, bw_json_fmt(v, got, sizeof got));
    snprintf(tf->name, sizeof tf->name, "%s", v ? v->valuestring : path);

    if ((rc = get_tuples(path, obj, "RGBPoints", rgb_names, &rgb, &n_rgb)) ||
        (rc = check_tuples(path, "RGBPoints", rgb_names, rgb, n_rgb)) ||
        (rc = get_tuples(path, obj, "Points", a_names, &alpha, &n_alpha)) ||
        (rc = check_tuples(path, "Points", a_names, alpha, n_alpha)))
        goto out;
    /* Positions between points, and rescaling, take differences of x:
     * the whole span must be a finite double. */
    {
        double lo = rgb[0], hi = rgb[4 * (n_rgb - 1)];
        if (n_alpha) {
            lo = fmin(lo, alpha[0]);
            hi = fmax(hi, alpha[4 * (n_alpha - 1)]);
        }
        if (!isfinite(hi - lo)) {
            rc = bw_error(BW_EFORMAT, "%s: fields 'RGBPoints'/'Points': x from "
                          "%.15g to %.15g spans more than a double holds", path,
                          lo, hi);
            goto out;
        }
    }

    tf->n_rgb = n_rgb;
    tf->rgb = malloc((size_t)n_rgb * sizeof *tf->rgb);
    tf->n_alpha = n_alpha ? n_alpha : 2;
    tf->alpha = malloc((size_t)tf->n_alpha * sizeof *tf->alpha);
    if (!tf->rgb || !tf->alpha) {
        rc = bw_error(BW_ENOMEM, "%s: out of memory for %d points", path,
                      n_rgb + n_alpha);
        goto out;
    }
    for (int i = 0; i < n_rgb; i++) {
        tf->rgb[i].x = rgb[4 * i];
        tf->rgb[i].r = rgb[4 * i + 1];
        tf->rgb[i].g = rgb[4 * i + 2];
        tf->rgb[i].b = rgb[4 * i + 3];
    }
    if (n_alpha) {
        for (int i = 0; i < n_alpha; i++) {
            tf->alpha[i].x = alpha[4 * i];
            tf->alpha[i].a = alpha[4 * i + 1];
            tf->alpha[i].mid = alpha[4 * i + 2];
            tf->alpha[i].sharp = alpha[4 * i + 3];
        }
    } else {
        /* No opacity function: a linear ramp over the RGB range. */
        tf->alpha[0] = (struct tf_alpha_point){tf->rgb[0].x, 0, 0.5, 0};
        tf->alpha[1] = (struct tf_alpha_point){tf->rgb[n_rgb - 1].x, 1, 0.5, 0};
    }
out:
    free(rgb);
    free(alpha);
    return rc;
}

int tf_parse_json(const char *what, const cJSON *root, struct tf *tf)
{
    int rc;
    memset(tf, 0, sizeof *tf);
    rc = parse_paraview(what, root, tf);
    if (rc)
        tf_free(tf);
    return rc;
}

int tf_parse(const char *spec, struct tf *tf)
{
    cJSON *root = NULL;
    int rc, open_errno;

    memset(tf, 0, sizeof *tf);
    if (!spec || !*spec)
        return bw_error(BW_EARG, "tf '': empty transfer function spec (a "
                        "preset: grey, ct-bone, ct-soft, ct-lung, rainbow, cool-warm, or a "
                        "ParaView JSON file)");
    for (int i = 0; i < N(presets); i++) {
        const struct preset *p = &presets[i];
        if (strcmp(spec, p->name) != 0)
            continue;
        snprintf(tf->name, sizeof tf->name, "%s", p->name);
        tf->space = p->space;
        tf->n_rgb = p->n_rgb;
        tf->n_alpha = p->n_alpha;
        tf->is_preset = 1;
        tf->hu_lo = p->hu_lo;
        tf->hu_hi = p->hu_hi;
        tf->rgb = malloc((size_t)p->n_rgb * sizeof *tf->rgb);
        tf->alpha = malloc((size_t)p->n_alpha * sizeof *tf->alpha);
        if (!tf->rgb || !tf->alpha) {
            tf_free(tf);
            return bw_error(BW_ENOMEM, "tf '%s': out of memory", spec);
        }
        memcpy(tf->rgb, p->rgb, (size_t)p->n_rgb * sizeof *tf->rgb);
        memcpy(tf->alpha, p->alpha, (size_t)p->n_alpha * sizeof *tf->alpha);
        return 0;
    }
    rc = bw_json_read(spec, &root, &open_errno);
    if (rc && open_errno)
        rc = bw_error(open_errno == ENOENT ? BW_EARG : BW_EIO,
                      "tf '%s': not a preset (grey, ct-bone, ct-soft, "
                      "ct-lung, rainbow, cool-warm) and cannot open file: %s", spec,
                      strerror(open_errno));
    if (rc == 0)
        rc = tf_parse_json(spec, root, tf);
    if (rc)
        tf_free(tf);
    cJSON_Delete(root);
    return rc;
}

void tf_free(struct tf *tf)
{
    if (!tf)
        return;
    free(tf->rgb);
    free(tf->alpha);
    memset(tf, 0, sizeof *tf);
}

void tf_range(const struct tf *tf, double *lo, double *hi)
{
    double l = INFINITY, h = -INFINITY;
    if (tf->n_rgb > 0) {
        l = tf->rgb[0].x;
        h = tf->rgb[tf->n_rgb - 1].x;
    }
    if (tf->n_alpha > 0) {
        l = fmin(l, tf->alpha[0].x);
        h = fmax(h, tf->alpha[tf->n_alpha - 1].x);
    }
    if (!(l <= h))
        l = h = 0;
    *lo = l;
    *hi = h;
}

/* x mapped from [olo, ohi] to [lo, hi]; the ends land exactly. */
static double remap(double x, double olo, double ohi, double lo, double hi)
{
    if (!(ohi > olo) || x <= olo)
        return lo;
    if (x >= ohi)
        return hi;
    return lo + (x - olo) / (ohi - olo) * (hi - lo);
}

void tf_rescale(struct tf *tf, double lo, double hi)
{
    double olo, ohi;
    if (hi < lo) {
        double t = lo;
        lo = hi;
        hi = t;
    }
    tf_range(tf, &olo, &ohi);
    for (int i = 0; i < tf->n_rgb; i++)
        tf->rgb[i].x = remap(tf->rgb[i].x, olo, ohi, lo, hi);
    for (int i = 0; i < tf->n_alpha; i++)
        tf->alpha[i].x = remap(tf->alpha[i].x, olo, ohi, lo, hi);
}

int tf_window_parse(const char *spec, double window[2])
{
    char *end;
    const char *comma;
    double c, w;

    if (spec == NULL || (comma = strchr(spec, ',')) == NULL)
        return bw_error(BW_EARG, "--window: bad value '%s' (want CENTER,WIDTH in "
                        "input units, e.g. 40,400)", spec ? spec : "");
    errno = 0;
    c = strtod(spec, &end);
    if (end != comma || end == spec || errno != 0 || !isfinite(c))
        return bw_error(BW_EARG, "--window: bad center in '%s' (want CENTER,WIDTH "
                        "in input units, e.g. 40,400)", spec);
    w = strtod(comma + 1, &end);
    if (*end != '\0' || end == comma + 1 || errno != 0 || !isfinite(w) || !(w > 0) ||
        !isfinite(c - w / 2) || !isfinite(c + w / 2) || !(c + w / 2 > c - w / 2))
        return bw_error(BW_EARG, "--window: bad width in '%s' (want a finite "
                        "WIDTH > 0: CENTER,WIDTH in input units, e.g. 40,400)", spec);
    window[0] = c;
    window[1] = w;
    return 0;
}

void tf_fit(struct tf *tf, double data_lo, double data_hi, int rescale, int input_hu,
            const double *window)
{
    if (window != NULL)
        tf_rescale(tf, window[0] - window[1] / 2, window[0] + window[1] / 2);
    else if (tf->is_preset && input_hu && tf->hu_hi > tf->hu_lo)
        tf_rescale(tf, tf->hu_lo, tf->hu_hi);
    else if (tf->is_preset || rescale)
        tf_rescale(tf, data_lo, data_hi);
}

/* ---- colour spaces ---- */

/* sRGB primaries, D65; the white point is the matrix's row sums so that
 * greys have a = b = 0. */
static const double rgb2xyz[3][3] = {
    {0.4124564, 0.3575761, 0.1804375},
    {0.2126729, 0.7151522, 0.0721750},
    {0.0193339, 0.1191920, 0.9503041}};
static const double xyz2rgb[3][3] = {
    {3.2404548360214083, -1.5371388501025751, -0.49853154686848089},
    {-0.96926638987565372, 1.8760109288424913, 0.041556082346673524},
    {0.055643419604213658, -0.20402585426769815, 1.0572251624579287}};
static const double white[3] = {0.95047, 1.0000001, 1.08883};

static double srgb_to_linear(double c)
{
    return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

static double linear_to_srgb(double c)
{
    return c <= 0.0031308 ? 12.92 * c : 1.055 * pow(c, 1 / 2.4) - 0.055;
}

static double lab_f(double t)
{
    const double d = 6.0 / 29.0;
    return t > d * d * d ? cbrt(t) : t / (3 * d * d) + 4.0 / 29.0;
}

static double lab_finv(double f)
{
    const double d = 6.0 / 29.0;
    return f > d ? f * f * f : 3 * d * d * (f - 4.0 / 29.0);
}

static void rgb_to_lab(const double rgb[3], double lab[3])
{
    double lin[3], xyz[3], f[3];
    for (int i = 0; i < 3; i++)
        lin[i] = srgb_to_linear(rgb[i]);
    for (int i = 0; i < 3; i++) {
        xyz[i] = rgb2xyz[i][0] * lin[0] + rgb2xyz[i][1] * lin[1] +
                 rgb2xyz[i][2] * lin[2];
        f[i] = lab_f(xyz[i] / white[i]);
    }
    lab[0] = 116 * f[1] - 16;
    lab[1] = 500 * (f[0] - f[1]);
    lab[2] = 200 * (f[1] - f[2]);
}

static void lab_to_rgb(const double lab[3], double rgb[3])
{
    double fy = (lab[0] + 16) / 116, f[3], xyz[3];
    f[0] = fy + lab[1] / 500;
    f[1] = fy;
    f[2] = fy - lab[2] / 200;
    for (int i = 0; i < 3; i++)
        xyz[i] = white[i] * lab_finv(f[i]);
    for (int i = 0; i < 3; i++)
        rgb[i] = linear_to_srgb(xyz2rgb[i][0] * xyz[0] +
                                xyz2rgb[i][1] * xyz[1] +
                                xyz2rgb[i][2] * xyz[2]);
}

static void lab_to_msh(const double lab[3], double msh[3])
{
    double m = sqrt(lab[0] * lab[0] + lab[1] * lab[1] + lab[2] * lab[2]);
    msh[0] = m;
    msh[1] = m > 0 ? acos(fmax(-1.0, fmin(1.0, lab[0] / m))) : 0;
    msh[2] = atan2(lab[2], lab[1]);
}

static void msh_to_lab(const double msh[3], double lab[3])
{
    lab[0] = msh[0] * cos(msh[1]);
    lab[1] = msh[0] * sin(msh[1]) * cos(msh[2]);
    lab[2] = msh[0] * sin(msh[1]) * sin(msh[2]);
}

/* Smallest angle between two hues, in [0, pi]. */
static double hue_diff(double a, double b)
{
    double d = fmod(fabs(a - b), 2 * pi);
    return d > pi ? 2 * pi - d : d;
}

/* Hue for an unsaturated colour of magnitude m_unsat next to the saturated
 * colour sat (Moreland's AdjustHue). */
static double adjust_hue(const double sat[3], double m_unsat)
{
    double spin;
    if (sat[0] >= m_unsat || !(sat[0] > 0) || !(sin(sat[1]) > 0))
        return sat[2];
    spin = sat[1] * sqrt(m_unsat * m_unsat - sat[0] * sat[0]) /
           (sat[0] * sin(sat[1]));
    return sat[2] > -pi / 3 ? sat[2] + spin : sat[2] - spin;
}

static void lerp_diverging(const double c1[3], const double c2[3], double s,
                           double out[3])
{
    double lab[3], m1[3], m2[3], m[3];
    rgb_to_lab(c1, lab);
    lab_to_msh(lab, m1);
    rgb_to_lab(c2, lab);
    lab_to_msh(lab, m2);
    if (m1[1] > 0.05 && m2[1] > 0.05 && hue_diff(m1[2], m2[2]) > pi / 3) {
        double mid = fmax(fmax(m1[0], m2[0]), 88.0);
        if (s < 0.5) {
            m2[0] = mid;
            m2[1] = 0;
            m2[2] = 0;
            s = 2 * s;
        } else {
            m1[0] = mid;
            m1[1] = 0;
            m1[2] = 0;
            s = 2 * s - 1;
        }
    }
    if (m1[1] < 0.05 && m2[1] > 0.05)
        m1[2] = adjust_hue(m2, m1[0]);
    else if (m2[1] < 0.05 && m1[1] > 0.05)
        m2[2] = adjust_hue(m1, m2[0]);
    for (int i = 0; i < 3; i++)
        m[i] = (1 - s) * m1[i] + s * m2[i];
    msh_to_lab(m, lab);
    lab_to_rgb(lab, out);
}

static void rgb_to_hsv(const double c[3], double hsv[3])
{
    double mx = fmax(c[0], fmax(c[1], c[2]));
    double mn = fmin(c[0], fmin(c[1], c[2]));
    double d = mx - mn, h = 0;
    if (d > 0) {
        if (mx == c[0])
            h = (c[1] - c[2]) / d;
        else if (mx == c[1])
            h = 2 + (c[2] - c[0]) / d;
        else
            h = 4 + (c[0] - c[1]) / d;
        h /= 6;
        if (h < 0)
            h += 1;
    }
    hsv[0] = h;
    hsv[1] = mx > 0 ? d / mx : 0;
    hsv[2] = mx;
}

static void hsv_to_rgb(const double hsv[3], double c[3])
{
    double h = hsv[0] * 6, s = hsv[1], v = hsv[2];
    int k;
    double f, p, q, t;
    if (h >= 6)
        h -= 6;
    k = (int)floor(h);
    f = h - k;
    p = v * (1 - s);
    q = v * (1 - s * f);
    t = v * (1 - s * (1 - f));
    switch (k) {
    case 0: c[0] = v; c[1] = t; c[2] = p; break;
    case 1: c[0] = q; c[1] = v; c[2] = p; break;
    case 2: c[0] = p; c[1] = v; c[2] = t; break;
    case 3: c[0] = p; c[1] = q; c[2] = v; break;
    case 4: c[0] = t; c[1] = p; c[2] = v; break;
    default: c[0] = v; c[1] = p; c[2] = q; break;
    }
}

static void lerp_color(enum tf_colorspace space, const double c1[3],
                       const double c2[3], double s, double out[3])
{
    double a[3], b[3], m[3];
    switch (space) {
    case TF_HSV:
        rgb_to_hsv(c1, a);
        rgb_to_hsv(c2, b);
        if (a[0] - b[0] > 0.5)
            a[0] -= 1;
        else if (b[0] - a[0] > 0.5)
            b[0] -= 1;
        for (int i = 0; i < 3; i++)
            m[i] = (1 - s) * a[i] + s * b[i];
        if (m[0] < 0)
            m[0] += 1;
        hsv_to_rgb(m, out);
        break;
    case TF_LAB:
        rgb_to_lab(c1, a);
        rgb_to_lab(c2, b);
        for (int i = 0; i < 3; i++)
            m[i] = (1 - s) * a[i] + s * b[i];
        lab_to_rgb(m, out);
        break;
    case TF_DIVERGING:
        lerp_diverging(c1, c2, s, out);
        break;
    default:
        for (int i = 0; i < 3; i++)
            out[i] = (1 - s) * c1[i] + s * c2[i];
        break;
    }
    for (int i = 0; i < 3; i++)
        out[i] = fmin(1.0, fmax(0.0, out[i]));
}

/* ---- evaluation ---- */

/* The segment [x_i, x_{i+1}) holding x, given x_0 <= x < x_{n-1}: the last
 * i with x_i <= x, so at a repeated x the later point wins. */
static int alpha_segment(const struct tf_alpha_point *p, int n, double x)
{
    int lo = 0, hi = n - 1; /* p[lo].x <= x < p[hi].x */
    while (hi - lo > 1) {
        int m = lo + (hi - lo) / 2;
        if (p[m].x <= x)
            lo = m;
        else
            hi = m;
    }
    return lo;
}

static int rgb_segment(const struct tf_rgb_point *p, int n, double x)
{
    int lo = 0, hi = n - 1;
    while (hi - lo > 1) {
        int m = lo + (hi - lo) / 2;
        if (p[m].x <= x)
            lo = m;
        else
            hi = m;
    }
    return lo;
}

static double eval_alpha_segment(const struct tf_alpha_point *p1,
                                 const struct tf_alpha_point *p2, double x)
{
    double y1 = p1->a, y2 = p2->a, mid = p1->mid, sharp = p1->sharp;
    double s = (x - p1->x) / (p2->x - p1->x);
    double ss, sss, h1, h2, h3, h4, t, v;

    mid = fmin(fmax(mid, 1e-5), 1 - 1e-5);
    s = s < mid ? 0.5 * s / mid : 0.5 + 0.5 * (s - mid) / (1 - mid);
    if (sharp > 0.99)
        return s < 0.5 ? y1 : y2;
    if (sharp < 0.01)
        return (1 - s) * y1 + s * y2;
    if (s < 0.5)
        s = 0.5 * pow(2 * s, 1 + 10 * sharp);
    else if (s > 0.5)
        s = 1 - 0.5 * pow(2 * (1 - s), 1 + 10 * sharp);
    ss = s * s;
    sss = ss * s;
    h1 = 2 * sss - 3 * ss + 1;
    h2 = -2 * sss + 3 * ss;
    h3 = sss - 2 * ss + s;
    h4 = sss - ss;
    t = (1 - sharp) * (y2 - y1);
    v = h1 * y1 + h2 * y2 + (h3 + h4) * t;
    return fmin(fmax(v, fmin(y1, y2)), fmax(y1, y2));
}

static double eval_alpha(const struct tf *tf, double x)
{
    const struct tf_alpha_point *a = tf->alpha;
    int n = tf->n_alpha, i;
    if (n == 0) {
        /* Ramp 0..1 over the RGB range. */
        double lo = tf->rgb[0].x, hi = tf->rgb[tf->n_rgb - 1].x;
        if (!(x >= lo))
            return 0;
        if (x >= hi)
            return 1;
        return (x - lo) / (hi - lo);
    }
    if (!(x >= a[0].x))
        return a[0].a;
    if (x >= a[n - 1].x)
        return a[n - 1].a;
    i = alpha_segment(a, n, x);
    return eval_alpha_segment(&a[i], &a[i + 1], x);
}

static void eval_rgb(const struct tf *tf, double x, double out[3])
{
    const struct tf_rgb_point *p = tf->rgb;
    int n = tf->n_rgb, i;
    double c1[3], c2[3];
    if (n == 0) {
        out[0] = out[1] = out[2] = 0;
        return;
    }
    if (!(x >= p[0].x))
        i = 0;
    else if (x >= p[n - 1].x)
        i = n - 1;
    else
        i = -1;
    if (i >= 0) {
        out[0] = p[i].r;
        out[1] = p[i].g;
        out[2] = p[i].b;
        return;
    }
    i = rgb_segment(p, n, x);
    if (x == p[i].x) {
        /* On a point: its colour exactly, not a colour-space round trip. */
        out[0] = p[i].r;
        out[1] = p[i].g;
        out[2] = p[i].b;
        return;
    }
    c1[0] = p[i].r;
    c1[1] = p[i].g;
    c1[2] = p[i].b;
    c2[0] = p[i + 1].r;
    c2[1] = p[i + 1].g;
    c2[2] = p[i + 1].b;
    lerp_color(tf->space, c1, c2, (x - p[i].x) / (p[i + 1].x - p[i].x), out);
}

void tf_eval(const struct tf *tf, double x, double rgba[4])
{
    eval_rgb(tf, x, rgba);
    rgba[3] = tf->n_rgb > 0 || tf->n_alpha > 0 ? eval_alpha(tf, x) : 0;
}

/* ---- lookup table ---- */

/* Allocates t's n entries and fills them from the float lo and scale the
 * kernel uses (t->lo, t->scale set). */
static int fill_table(const struct tf *tf, double map_lo, double map_hi, double full,
                      int n, struct tf_table *t)
{
    double lo, span, scale;
    t->rgbl = malloc((size_t)n * 4 * sizeof *t->rgbl);
    if (!t->rgbl)
        return bw_error(BW_ENOMEM, "tf '%s': out of memory for a %d-entry "
                        "table", tf->name, n);
    t->n = n;
    /* Entry positions from the float lo and scale the kernel uses. */
    lo = t->lo;
    scale = t->scale;
    span = map_hi - map_lo;
    for (int i = 0; i < n; i++) {
        double s = lo + i / scale, rgba[4], L;
        /* s * span / full: exactly s when the mapping is 0..full. */
        tf_eval(tf, map_lo + s * span / full, rgba);
        L = rgba[3] >= 1 ? TF_LMIN : log1p(-rgba[3]);
        if (!(L >= TF_LMIN))
            L = TF_LMIN;
        t->rgbl[4 * i] = (float)rgba[0];
        t->rgbl[4 * i + 1] = (float)rgba[1];
        t->rgbl[4 * i + 2] = (float)rgba[2];
        t->rgbl[4 * i + 3] = (float)L;
    }
    return 0;
}

int tf_table_build(const struct tf *tf, enum bw_type stored, double map_lo,
                   double map_hi, struct tf_table *t)
{
    double full;
    int n;

    memset(t, 0, sizeof *t);
    if (!isfinite(map_lo) || !isfinite(map_hi) || map_hi == map_lo)
        return bw_error(BW_EARG,
                        "tf '%s': value mapping [%.15g, %.15g] is empty",
                        tf->name, map_lo, map_hi);
    if (stored == BW_U8) {
        n = 256;
        full = 255;
        t->lo = 0;
        t->scale = 1;
    } else if (stored == BW_U16) {
        double tlo, thi, s0, s1, w;
        n = TF_TABLE_N16;
        full = 65535;
        tf_range(tf, &tlo, &thi);
        s0 = (tlo - map_lo) / (map_hi - map_lo) * full;
        s1 = (thi - map_lo) / (map_hi - map_lo) * full;
        if (s1 < s0) {
            double tmp = s0;
            s0 = s1;
            s1 = tmp;
        }
        w = s1 - s0;
        if (!(w >= TABLE_MIN_WIDTH))
            w = TABLE_MIN_WIDTH;
        /* The kernel's float lo and scale (> 0) need both ends in range. */
        if (!isfinite(s0) || !isfinite(w) || fabs(s0) > FLT_MAX || fabs(s1) > FLT_MAX)
            return bw_error(BW_EARG,
                            "tf '%s': range [%.15g, %.15g] is not finite (as a "
                            "float) in stored units of mapping [%.15g, %.15g]", tf->name,
                            tlo, thi, map_lo, map_hi);
        t->lo = (float)s0;
        t->scale = (float)((n - 1) / w);
    } else {
        return bw_error(BW_EARG, "tf '%s': stored type %s has no table "
                        "(u8 and u16 only)", tf->name, bw_type_name(stored));
    }
    return fill_table(tf, map_lo, map_hi, full, n, t);
}

int tf_table_build_nodata(const struct tf *tf, enum bw_type stored, double map_lo,
                          double map_hi, struct tf_table *t)
{
    double tlo, thi, s1, full = stored == BW_U8 ? 255 : 65535;
    int n, rc;

    memset(t, 0, sizeof *t);
    if (stored != BW_U8 && stored != BW_U16)
        return bw_error(BW_EARG, "tf '%s': stored type %s has no table "
                        "(u8 and u16 only)", tf->name, bw_type_name(stored));
    if (!isfinite(map_lo) || !isfinite(map_hi) || map_hi == map_lo)
        return bw_error(BW_EARG,
                        "tf '%s': value mapping [%.15g, %.15g] is empty",
                        tf->name, map_lo, map_hi);
    /* One entry per stored value from 0 up to the TF's top (held beyond). */
    tf_range(tf, &tlo, &thi);
    s1 = fmax((tlo - map_lo) / (map_hi - map_lo) * full,
              (thi - map_lo) / (map_hi - map_lo) * full);
    n = !(s1 < full) ? (int)full + 1 : s1 < 1 ? 2 : (int)ceil(s1) + 1;
    t->lo = 0;
    t->scale = 1;
    if ((rc = fill_table(tf, map_lo, map_hi, full, n, t)) < 0)
        return rc;
    t->rgbl[0] = t->rgbl[4];
    t->rgbl[1] = t->rgbl[5];
    t->rgbl[2] = t->rgbl[6];
    t->rgbl[3] = 0;              /* L = log1p(-0): no data is transparent */
    return 0;
}

void tf_table_free(struct tf_table *t)
{
    if (!t)
        return;
    free(t->rgbl);
    memset(t, 0, sizeof *t);
}

/* ---- pre-integration table ---- */

/*
 * Prefix integrals over the 1D table's index coordinate x (entry e at x =
 * e): on [e, e+1] the kernel's L and colour are linear, L = L_e + dL u and
 * c = c_e + dc u (u = x - e), so
 *   int L   = L_e u + dL u^2/2,
 *   int c L = c_e L_e u + (c_e dL + dc L_e) u^2/2 + dc dL u^3/3,
 *   int c   = c_e u + dc u^2/2,
 * summed over whole entries into pl, pk, pc; outside [0, n-1] the end
 * entries hold, so the integrals go on linearly.  Everything in double.
 */
struct prefix {
    int n;
    const float *rgbl;
    double *pl, *pk, *pc;     /* pk, pc: 3 per entry */
};

static double floored_l(const struct prefix *q, int e)
{
    double L = q->rgbl[4 * e + 3];
    return L < -TF_PREINT_LCAP ? -TF_PREINT_LCAP : L;
}

/* int_0^x of L, c L and c (c: 3 components) into il, ik[3], ic[3]. */
static void prefix_at(const struct prefix *q, double x, double *il, double ik[3],
                      double ic[3])
{
    int last = q->n - 1;
    int inside = x > 0 && x < last;
    /* the entry whose piece holds x, and x's offset u from it; beyond the
     * ends the end entry is held (dL = dc = 0) */
    int e = inside ? (int)x : x <= 0 ? 0 : last;
    if (inside && e > last - 1)
        e = last - 1;
    double u = x - e;
    double L = floored_l(q, e);
    double dL = inside ? floored_l(q, e + 1) - L : 0;
    *il = q->pl[e] + L * u + dL * u * u / 2;
    for (int c = 0; c < 3; c++) {
        double c0 = q->rgbl[4 * e + c];
        double dc = inside ? q->rgbl[4 * (e + 1) + c] - c0 : 0;
        ik[c] = q->pk[3 * e + c] + c0 * L * u + (c0 * dL + dc * L) * u * u / 2 +
                dc * dL * u * u * u / 3;
        ic[c] = q->pc[3 * e + c] + c0 * u + dc * u * u / 2;
    }
}

/* The kernel's point value at x: clamped to [0, n-1], linear between
 * entries (L floored). */
static void point_at(const struct prefix *q, double x, double *L, double rgb[3])
{
    int last = q->n - 1;
    if (!(x > 0))
        x = 0;
    if (x > last)
        x = last;
    int e = (int)x;
    if (e > last - 1)
        e = last > 0 ? last - 1 : 0;
    double f = x - e;
    int e1 = e < last ? e + 1 : e;
    *L = floored_l(q, e) + (floored_l(q, e1) - floored_l(q, e)) * f;
    for (int c = 0; c < 3; c++)
        rgb[c] = q->rgbl[4 * e + c] + (q->rgbl[4 * e1 + c] - q->rgbl[4 * e + c]) * f;
}

int tf_preint_build(const struct tf_table *t, double lo, double hi, int n,
                    struct tf_preint *p)
{
    struct prefix q = {0};
    double *g = NULL;
    int rc = 0;

    memset(p, 0, sizeof *p);
    if (!t || !t->rgbl || t->n < 1 || !(t->scale > 0) || !isfinite(t->lo))
        return bw_error(BW_EARG, "tf_preint_build: 1D table of %d entries with scale "
                        "%g: not a table", t ? t->n : 0, t ? (double)t->scale : 0.0);
    if (n < 2 || n > 4096)
        return bw_error(BW_EARG, "tf_preint_build: %d entries per axis: must be in "
                        "2..4096", n);
    if (!isfinite(lo) || !isfinite(hi) || !(lo < hi) || fabs(lo) > FLT_MAX ||
        fabs(hi) > FLT_MAX)
        return bw_error(BW_EARG, "tf_preint_build: value interval [%.15g, %.15g] must "
                        "be finite and non-empty", lo, hi);
    q.n = t->n;
    q.rgbl = t->rgbl;
    q.pl = malloc((size_t)t->n * sizeof *q.pl);
    q.pk = malloc((size_t)t->n * 3 * sizeof *q.pk);
    q.pc = malloc((size_t)t->n * 3 * sizeof *q.pc);
    /* per grid point: x, int L, int c L (3), int c (3), L, c (3) */
    g = malloc((size_t)n * 12 * sizeof *g);
    p->rgbl = malloc((size_t)n * (size_t)n * 4 * sizeof *p->rgbl);
    if (!q.pl || !q.pk || !q.pc || !g || !p->rgbl) {
        rc = bw_error(BW_ENOMEM, "tf_preint_build: out of memory for a %dx%d table", n, n);
        goto out;
    }
    q.pl[0] = 0;
    for (int c = 0; c < 3; c++)
        q.pk[c] = q.pc[c] = 0;
    for (int e = 0; e + 1 < t->n; e++) {
        double L = floored_l(&q, e), dL = floored_l(&q, e + 1) - L;
        q.pl[e + 1] = q.pl[e] + L + dL / 2;
        for (int c = 0; c < 3; c++) {
            double c0 = t->rgbl[4 * e + c], dc = t->rgbl[4 * (e + 1) + c] - c0;
            q.pk[3 * (e + 1) + c] = q.pk[3 * e + c] + c0 * L + (c0 * dL + dc * L) / 2 +
                                    dc * dL / 3;
            q.pc[3 * (e + 1) + c] = q.pc[3 * e + c] + c0 + dc / 2;
        }
    }
    p->n = n;
    p->lo = (float)lo;
    p->scale = (float)((n - 1) / (hi - lo));
    /* grid positions from the float lo and scale the kernel uses */
    for (int i = 0; i < n; i++) {
        double *gi = g + 12 * i;
        double s = (double)p->lo + i / (double)p->scale;
        gi[0] = (s - (double)t->lo) * (double)t->scale;
        prefix_at(&q, gi[0], &gi[1], gi + 2, gi + 5);
        point_at(&q, gi[0], &gi[8], gi + 9);
    }
    for (int j = 0; j < n; j++) {
        const double *gb = g + 12 * j;
        for (int i = 0; i < n; i++) {
            const double *gf = g + 12 * i;
            float *e = p->rgbl + 4 * ((size_t)j * (size_t)n + (size_t)i);
            double L, rgb[3];
            double dx = gb[0] - gf[0];
            if (i == j || dx == 0) {
                L = gf[8];
                for (int c = 0; c < 3; c++)
                    rgb[c] = gf[9 + c];
            } else {
                double dl = gb[1] - gf[1];
                L = dl / dx;
                for (int c = 0; c < 3; c++)
                    rgb[c] = L < -1e-12 ? (gb[2 + c] - gf[2 + c]) / dl
                                        : (gb[5 + c] - gf[5 + c]) / dx;
            }
            e[3] = (float)fmin(0.0, fmax(-TF_PREINT_LCAP, L));
            for (int c = 0; c < 3; c++)
                e[c] = (float)fmin(1.0, fmax(0.0, rgb[c]));
        }
    }
out:
    free(q.pl);
    free(q.pk);
    free(q.pc);
    free(g);
    if (rc)
        tf_preint_free(p);
    return rc;
}

void tf_preint_free(struct tf_preint *p)
{
    if (!p)
        return;
    free(p->rgbl);
    memset(p, 0, sizeof *p);
}

double tf_correct_opacity(double a, double ratio)
{
    if (a >= 1)
        return 1;
    if (a <= 0)
        return 0;
    return -expm1(ratio * log1p(-a));
}
