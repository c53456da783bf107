/*
 * synthetic.c - analytic test volumes: a z gradient, the Marschner-Lobb
 * signal and a demo scene.
 *
 * Every value a slice holds is computed by the same static helpers that
 * synth_eval and synth_voxel use, in the same order, so a generated slice is
 * bit-identical to synth_voxel voxel by voxel.
 *
 * gradient: u16, rises along z only; voxel k holds round(65535*k/(nz-1)).
 *   The continuous signal is the line through the voxel values (voxel k sits
 *   at p[2] = (k+.5)/nz), clamped to [0, 65535].  A slice is a constant fill.
 *
 * ramp: u16, linear in all three axes: 16384 px + 16384 py + 32768 pz at
 *   the voxel centre, rounded, clamped to [0, 65535].  Every voxel value is
 *   an exact integer when nx and ny divide 8192 and nz divides 16384 (powers
 *   of two), and a 2x2x2 mean of a linear function is its value at the mean
 *   centre, so then every coarser level of a store (each a mean of the
 *   level below, rounded: exact here) holds exactly the ramp of its own
 *   size: level L of ramp:4096,4096,1024 equals the finest level of
 *   ramp:512,512,128 voxel for voxel (perf/big.sh checks it).  The
 *   continuous signal is the ramp at p clamped per axis to the centres of
 *   the first and last voxel, which is what trilinear interpolation of the
 *   voxels, clamped at the edge, gives.  Slices add a per-slice constant to
 *   a table of the x and y terms.
 *
 * marschner-lobb (Marschner & Lobb 1994, "An evaluation of reconstruction
 *   filters for volume rendering"): on [-1,1]^3,
 *     rho(x,y,z) = (1 - sin(pi z/2) + alpha (1 + rho_r(sqrt(x^2+y^2))))
 *                  / (2 (1 + alpha)),
 *     rho_r(r)   = cos(2 pi fM cos(pi r / 2)),   fM = 6, alpha = 0.25.
 *   Values lie in [0,1] and are stored as round(65535 * value).  The signal is
 *   the sum of a z term and an (x,y) term, so slices add a per-slice constant
 *   to a table of the (x,y) term built once.
 *
 * demo: a scene made to look good under a ramp transfer function, in u16
 *   units, every part smooth (gaussian profiles, a smoothstep cut):
 *   - background: a soft ramp along z from 0 to 1500;
 *   - three nested spherical shells around the box centre, radii 0.40, 0.28
 *     and 0.16 (in units of the box), gaussian cross-sections of sigma
 *     0.020, 0.020, 0.025 and peaks 24000, 36000, 48000;  the two outer shells
 *     are opened in the octant x > .5, y < .5, z > .5 (a smoothstep over 0.03
 *     at each of its three faces), so that the inner shell and core show;
 *   - a core: a gaussian of sigma 0.035 and peak 62000 at the centre;
 *   - four gaussian blobs of sigma 0.05, peak 56000, near four corners of the
 *     box, more than 5 sigma away from the outer shell.
 *   Gaussians are cut to 0 beyond 6 sigma (a step below 0.001 units), which
 *   keeps a voxel to a sqrt and, for most voxels, no exp at all.  The peaks
 *   are far enough apart that the sum stays inside [0, 65535].
 */
#define _POSIX_C_SOURCE 200809L
#include "synthetic.h"
#include "readers.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* Tables for Marschner-Lobb slices stay below this many entries (32 MiB). */
#define ML_TABLE_MAX ((int64_t)1 << 22)

static const struct {
    const char *name;
    enum synth_kind kind;
} kinds[] = {
    {"gradient", SYNTH_GRADIENT},
    {"marschner-lobb", SYNTH_MARSCHNER_LOBB},
    {"ml", SYNTH_MARSCHNER_LOBB},
    {"ramp", SYNTH_RAMP},
    {"demo", SYNTH_DEMO},
};

/* One positive decimal integer filling [s, end); -1 when it is not one. */
static int64_t parse_size(const char *s, const char *end)
{
    int64_t v = 0;
    if (s == end)
        return -1;
    for (const char *c = s; c < end; c++) {
        if (!isdigit((unsigned char)*c))
            return -1;
        if (v > (INT64_MAX - 9) / 10)
            return -2;
        v = v * 10 + (*c - '0');
    }
    return v;
}

int synth_parse(const char *spec, struct synth *s)
{
    const char *colon, *p;
    size_t namelen;
    int64_t d[3], n = 1;
    int nd = 0;

    if (spec == NULL)
        return bw_error(BW_EARG, "synthetic: no spec given (NAME:N or NAME:X,Y,Z)");
    colon = strchr(spec, ':');
    namelen = colon ? (size_t)(colon - spec) : strlen(spec);
    memset(s, 0, sizeof *s);
    for (size_t i = 0; i < sizeof kinds / sizeof kinds[0]; i++)
        if (strlen(kinds[i].name) == namelen &&
            strncasecmp(spec, kinds[i].name, namelen) == 0)
            s->kind = kinds[i].kind;
    if (s->kind == 0)
        return bw_error(BW_EARG, "synthetic '%s': unknown name '%.*s' "
                        "(gradient, marschner-lobb, demo, ramp)", spec, (int)namelen, spec);
    if (colon == NULL)
        return bw_error(BW_EARG, "synthetic '%s': missing size "
                        "(NAME:N or NAME:X,Y,Z)", spec);
    p = colon + 1;
    for (;;) {
        const char *end = strchr(p, ',');
        if (end == NULL)
            end = p + strlen(p);
        if (nd == 3)
            return bw_error(BW_EARG, "synthetic '%s': more than 3 sizes", spec);
        d[nd] = parse_size(p, end);
        if (d[nd] == -2)
            return bw_error(BW_EARG, "synthetic '%s': size '%.*s' is too large",
                            spec, (int)(end - p), p);
        if (d[nd] < 1)
            return bw_error(BW_EARG, "synthetic '%s': size '%.*s' is not an "
                            "integer >= 1", spec, (int)(end - p), p);
        nd++;
        if (*end == '\0')
            break;
        p = end + 1;
    }
    if (nd == 2)
        return bw_error(BW_EARG, "synthetic '%s': give 1 size (cube) or 3, not 2",
                        spec);
    if (nd == 1)
        d[1] = d[2] = d[0];
    for (int a = 0; a < 3; a++) {
        if (vol__mul_i64(n, d[a], &n) < 0)
            return bw_error(BW_EARG, "synthetic '%s': %lld x %lld x %lld voxels "
                            "overflow a 64-bit count", spec, (long long)d[0],
                            (long long)d[1], (long long)d[2]);
        s->dims[a] = d[a];
    }
    s->fm = 6.0;
    s->alpha = 0.25;
    if (s->kind == SYNTH_MARSCHNER_LOBB) {
        s->input_type = BW_F32;
        s->map_lo = 0.0;
        s->map_hi = 1.0;
    } else {
        s->input_type = BW_U16;
        s->map_lo = 0.0;
        s->map_hi = 65535.0;
    }
    return 0;
}

static double clampd(double v, double lo, double hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

/* The normalized coordinate of the centre of voxel i of n. */
static double centre(int64_t i, int64_t n)
{
    return ((double)i + 0.5) / (double)n;
}

/* ---- gradient ---- */

static double gradient_eval(const struct synth *s, double pz)
{
    double nz = (double)s->dims[2];
    if (s->dims[2] == 1)
        return 0.0;
    return clampd(65535.0 * (pz * nz - 0.5) / (nz - 1.0), 0.0, 65535.0);
}

/* Exact: the quotient is correctly rounded and a true half is representable,
 * while any other quotient is at least 1/(2(nz-1)) away from a half. */
static uint16_t gradient_voxel(const struct synth *s, int64_t k)
{
    if (s->dims[2] == 1)
        return 0;
    return (uint16_t)round(65535.0 * (double)k / (double)(s->dims[2] - 1));
}

/* ---- ramp ---- */

static double ramp_xy(double p) { return 16384.0 * p; }
static double ramp_z(double pz) { return 32768.0 * pz; }

static uint16_t ramp_store(double v)
{
    return (uint16_t)round(clampd(v, 0.0, 65535.0));
}

/* p clamped to the centres of the first and last voxel along each axis. */
static double ramp_eval(const struct synth *s, const double p[3])
{
    double q[3];
    for (int a = 0; a < 3; a++)
        q[a] = clampd(p[a], centre(0, s->dims[a]), centre(s->dims[a] - 1, s->dims[a]));
    return clampd((ramp_xy(q[0]) + ramp_xy(q[1])) + ramp_z(q[2]), 0.0, 65535.0);
}

/* ---- Marschner-Lobb: value = (z term + xy term) / (2 (1 + alpha)) ---- */

static double ml_xy(const struct synth *s, double x, double y)
{
    double r = sqrt(x * x + y * y);
    double rho_r = cos(2.0 * M_PI * s->fm * cos(M_PI * r / 2.0));
    return s->alpha * (1.0 + rho_r);
}

static double ml_z(double z)
{
    return 1.0 - sin(M_PI * z / 2.0);
}

static double ml_combine(const struct synth *s, double zterm, double xyterm)
{
    return (zterm + xyterm) / (2.0 * (1.0 + s->alpha));
}

static uint16_t ml_store(double v)
{
    return (uint16_t)round(clampd(v, 0.0, 1.0) * 65535.0);
}

/* ---- demo ---- */

#define DEMO_SHELLS 3
#define DEMO_BLOBS 4
#define DEMO_CUTOFF 6.0     /* gaussians are 0 beyond this many sigmas */
#define DEMO_CUT_WIDTH 0.03 /* smoothstep width of the opened octant */

static const struct { double radius, sigma, peak; int opened; }
demo_shells[DEMO_SHELLS] = {
    {0.40, 0.020, 24000.0, 1},
    {0.28, 0.020, 36000.0, 1},
    {0.16, 0.025, 48000.0, 0},
};
static const double demo_core_sigma = 0.035, demo_core_peak = 62000.0;
static const double demo_background = 1500.0;
static const double demo_blob_sigma = 0.05, demo_blob_peak = 56000.0;
static const double demo_blobs[DEMO_BLOBS][3] = {
    {0.13, 0.13, 0.17},
    {0.87, 0.13, 0.83},
    {0.15, 0.87, 0.80},
    {0.85, 0.85, 0.20},
};

/* exp(-t^2/2), cut to 0 for |t| >= DEMO_CUTOFF. */
static double demo_bump(double t)
{
    if (fabs(t) >= DEMO_CUTOFF)
        return 0.0;
    return exp(-0.5 * t * t);
}

static double demo_step(double t)
{
    double u = clampd(t / DEMO_CUT_WIDTH, 0.0, 1.0);
    return u * u * (3.0 - 2.0 * u);
}

static double demo_eval(const double p[3])
{
    double cx = p[0] - 0.5, cy = p[1] - 0.5, cz = p[2] - 0.5;
    double r = sqrt(cx * cx + cy * cy + cz * cz);
    double v = demo_background * clampd(p[2], 0.0, 1.0);
    double open = 1.0 - demo_step(cx) * demo_step(-cy) * demo_step(cz);
    double blob_d2max = DEMO_CUTOFF * DEMO_CUTOFF * demo_blob_sigma * demo_blob_sigma;

    for (int i = 0; i < DEMO_SHELLS; i++) {
        double b = demo_bump((r - demo_shells[i].radius) / demo_shells[i].sigma);
        if (b != 0.0)
            v += demo_shells[i].peak * b * (demo_shells[i].opened ? open : 1.0);
    }
    v += demo_core_peak * demo_bump(r / demo_core_sigma);
    for (int i = 0; i < DEMO_BLOBS; i++) {
        double dx = p[0] - demo_blobs[i][0], dy = p[1] - demo_blobs[i][1];
        double dz = p[2] - demo_blobs[i][2];
        double d2 = dx * dx + dy * dy + dz * dz;
        if (d2 < blob_d2max)
            v += demo_blob_peak * exp(-0.5 * d2 / (demo_blob_sigma * demo_blob_sigma));
    }
    return v;
}

static uint16_t demo_store(double v)
{
    return (uint16_t)round(clampd(v, 0.0, 65535.0));
}

/* ---- public ---- */

double synth_eval(const struct synth *s, const double p[3])
{
    switch (s->kind) {
    case SYNTH_GRADIENT:
        return gradient_eval(s, p[2]);
    case SYNTH_MARSCHNER_LOBB:
        return ml_combine(s, ml_z(2.0 * p[2] - 1.0),
                          ml_xy(s, 2.0 * p[0] - 1.0, 2.0 * p[1] - 1.0));
    case SYNTH_DEMO:
        return demo_eval(p);
    case SYNTH_RAMP:
        return ramp_eval(s, p);
    }
    return 0.0;
}

uint16_t synth_voxel(const struct synth *s, int64_t i, int64_t j, int64_t k)
{
    double p[3] = {centre(i, s->dims[0]), centre(j, s->dims[1]),
                   centre(k, s->dims[2])};
    switch (s->kind) {
    case SYNTH_GRADIENT:
        return gradient_voxel(s, k);
    case SYNTH_MARSCHNER_LOBB:
        return ml_store(synth_eval(s, p));
    case SYNTH_DEMO:
        return demo_store(demo_eval(p));
    case SYNTH_RAMP:
        return ramp_store((ramp_xy(p[0]) + ramp_xy(p[1])) + ramp_z(p[2]));
    }
    return 0;
}

int synth__slice_table(const struct synth *s, double **table)
{
    int64_t nx = s->dims[0], ny = s->dims[1];
    double *t;

    *table = NULL;
    if (s->kind == SYNTH_RAMP) {             /* x terms, then y terms */
        if (!(t = malloc((size_t)(nx + ny) * sizeof *t)))
            return bw_error(BW_ENOMEM, "synthetic: cannot allocate a %lld + %lld "
                            "ramp table", (long long)nx, (long long)ny);
        for (int64_t i = 0; i < nx; i++)
            t[i] = ramp_xy(centre(i, nx));
        for (int64_t j = 0; j < ny; j++)
            t[nx + j] = ramp_xy(centre(j, ny));
        *table = t;
        return 0;
    }
    if (s->kind != SYNTH_MARSCHNER_LOBB || nx > ML_TABLE_MAX / ny)
        return 0;
    t = malloc((size_t)(nx * ny) * sizeof *t);
    if (t == NULL)
        return bw_error(BW_ENOMEM, "synthetic: cannot allocate a %lld x %lld "
                        "slice table", (long long)nx, (long long)ny);
    for (int64_t j = 0; j < ny; j++) {
        double y = 2.0 * centre(j, ny) - 1.0;
        for (int64_t i = 0; i < nx; i++)
            t[j * nx + i] = ml_xy(s, 2.0 * centre(i, nx) - 1.0, y);
    }
    *table = t;
    return 0;
}

void synth__fill_slice(const struct synth *s, const double *table, int64_t k,
                       uint16_t *out)
{
    int64_t nx = s->dims[0], ny = s->dims[1];
    size_t n = (size_t)(nx * ny);

    if (s->kind == SYNTH_GRADIENT) {
        uint16_t v = gradient_voxel(s, k);
        for (size_t i = 0; i < n; i++)
            out[i] = v;
    } else if (s->kind == SYNTH_RAMP && table != NULL) {
        double zterm = ramp_z(centre(k, s->dims[2]));
        for (int64_t j = 0; j < ny; j++) {
            double y = table[nx + j];
            for (int64_t i = 0; i < nx; i++)
                out[j * nx + i] = ramp_store((table[i] + y) + zterm);
        }
    } else if (s->kind == SYNTH_MARSCHNER_LOBB && table != NULL) {
        double zterm = ml_z(2.0 * centre(k, s->dims[2]) - 1.0);
        for (size_t i = 0; i < n; i++)
            out[i] = ml_store(ml_combine(s, zterm, table[i]));
    } else {
        for (int64_t j = 0; j < ny; j++)
            for (int64_t i = 0; i < nx; i++)
                out[j * nx + i] = synth_voxel(s, i, j, k);
    }
}
