/*
 * refrender.c - the float64 reference integrator and its volume sources; see
 * refrender.h for the sampling and integration rules.
 *
 * A grid source holds one level as float in stored units (x fastest; a
 * colour level, rgba8, as 4 floats a voxel, r g b a), plus
 * the affine map to input units written the way store_to_input writes it
 * (lo + v / div * range), so a store level and store_to_input agree to the
 * last bit.  A function source calls f(ctx, p); a synthetic one is a function
 * source whose ctx is its own copy of the struct synth.
 *
 * Correctness comes before speed: every sample is a trilinear fetch (or a
 * synth_eval), an exact tf_eval and one tf_correct_opacity.  The only
 * per-ray hoisting is of |d| and of the opacity ratio of the full pieces.
 * Tiles are parallel over rows; each pixel is computed by the same code
 * whatever the thread, so the image does not depend on the thread count.
 */
#define _POSIX_C_SOURCE 200809L
#include "refrender.h"

#include "bw.h"

#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define MAX_SAMPLES_PER_RAY ((double)((int64_t)1 << 40))
#define MAX_THREADS 256

enum src_kind { SRC_GRID = 1, SRC_FN };

struct refsrc {
    enum src_kind kind;
    double box_hi[3];
    double s0;
    /* grid */
    int64_t dims[3];
    double voxel[3];
    float *v;
    int nch;                  /* floats a voxel: 1, or 4 for colour */
    double w[4];              /* colour: the TF's scalar = w . (r, g, b, a) */
    double map_lo, map_div, map_range;
    int nodata;               /* stored 0 is no data (store.h) */
    /* function */
    refsrc_fn fn;
    void *ctx;
    struct synth synth;       /* the ctx of a synthetic source */
};

static struct refsrc *src_alloc(enum src_kind kind)
{
    struct refsrc *s = calloc(1, sizeof *s);
    if (!s) {
        bw_error(BW_ENOMEM, "refrender: out of memory for a volume source");
        return NULL;
    }
    s->kind = kind;
    s->nch = 1;
    s->map_lo = 0.0;
    s->map_div = 1.0;
    s->map_range = 1.0;
    return s;
}

/* Allocates s->v for s->dims voxels. */
static int grid_alloc(struct refsrc *s)
{
    size_t n = 1, bytes;
    for (int a = 0; a < 3; a++)
        if (s->dims[a] < 1 || bw_mul_size(n, (size_t)s->dims[a], &n) < 0)
            return bw_error(BW_ERANGE, "refrender: grid %lld x %lld x %lld "
                            "is empty or too large", (long long)s->dims[0],
                            (long long)s->dims[1], (long long)s->dims[2]);
    if (bw_mul_size(n, sizeof *s->v * (size_t)s->nch, &bytes) < 0 || !(s->v = malloc(bytes)))
        return bw_error(BW_ENOMEM, "refrender: cannot allocate %lld x %lld x "
                        "%lld voxels as float", (long long)s->dims[0],
                        (long long)s->dims[1], (long long)s->dims[2]);
    return 0;
}

static int check_box(const double box_hi[3])
{
    for (int a = 0; a < 3; a++)
        if (!(box_hi[a] > 0) || !isfinite(box_hi[a]))
            return bw_error(BW_EARG, "refrender: box size %.17g on axis %d "
                            "must be finite and > 0", box_hi[a], a);
    return 0;
}

/* Copies brick id's payload (buf, stored type) into the level grid. */
static void place_brick(struct refsrc *s, const struct oct_layout *lay,
                        int64_t id, const unsigned char *buf, int vsize)
{
    int level;
    int64_t g[3], v0[3], n[3];
    size_t k = 0;
    oct_brick_coords(lay, id, &level, g);
    oct_brick_voxels(lay, level, g, v0, n);
    for (int64_t z = 0; z < n[2]; z++)
        for (int64_t y = 0; y < n[1]; y++) {
            float *row = s->v + ((v0[2] + z) * s->dims[1] + v0[1] + y) * s->dims[0] + v0[0];
            if (vsize == 4) {   /* rgba8: four channels a voxel */
                row = s->v + 4 * (((v0[2] + z) * s->dims[1] + v0[1] + y) * s->dims[0] + v0[0]);
                for (int64_t x = 0; x < 4 * n[0]; x++)
                    row[x] = (float)buf[4 * k + (size_t)x];
                k += (size_t)n[0];
                continue;
            }
            for (int64_t x = 0; x < n[0]; x++, k++) {
                unsigned val = vsize == 1 ? buf[k]
                               : (unsigned)buf[2 * k] | (unsigned)buf[2 * k + 1] << 8;
                row[x] = (float)val;
            }
        }
}

struct refsrc *refsrc_from_store(struct store *st, int level)
{
    const struct oct_layout *lay = store_layout(st);
    const struct store_meta *m = store_meta(st);
    const struct oct_level *lv;
    struct refsrc *s = NULL;
    unsigned char *buf = NULL;
    size_t cap = 0;
    double lo[3];
    int vsize = (int)bw_type_size(m->type), rc = 0;

    if (level < 0 || level >= lay->nlevels) {
        bw_error(BW_EARG, "%s: --level %d does not exist (levels 0..%d)",
                 store_dir(st), level, lay->nlevels - 1);
        return NULL;
    }
    if (m->type != BW_U8 && m->type != BW_U16 && m->type != BW_RGBA8) {
        bw_error(BW_EFORMAT, "%s: stored type %s is not u8, u16 or rgba8",
                 store_dir(st), bw_type_name(m->type));
        return NULL;
    }
    lv = &lay->level[level];
    if (!(s = src_alloc(SRC_GRID)))
        return NULL;
    if (m->type == BW_RGBA8) {
        float w[4];
        s->nch = 4;
        store_scalar_weights(store_get_scalar(st), w);
        for (int c = 0; c < 4; c++)
            s->w[c] = (double)w[c];
    }
    for (int a = 0; a < 3; a++)
        s->dims[a] = lv->dims[a];
    oct_level_voxel_size(lay, level, s->voxel);
    oct_volume_box(lay, lo, s->box_hi);
    s->s0 = fmin(lay->spacing[0], fmin(lay->spacing[1], lay->spacing[2]));
    s->map_lo = m->map_lo;
    s->map_div = m->type == BW_U16 ? 65535.0 : 255.0;
    s->map_range = m->map_hi - m->map_lo;
    s->nodata = m->nodata;
    if ((rc = grid_alloc(s)) < 0)
        goto out;
    for (int64_t i = 0; i < lv->count; i++) {
        size_t need = (size_t)store_brick(st, lv->first + i)->size;
        cap = need > cap ? need : cap;
    }
    if (!(buf = malloc(cap ? cap : 1))) {
        rc = bw_error(BW_ENOMEM, "refrender: cannot allocate a %zu-byte brick buffer", cap);
        goto out;
    }
    for (int64_t i = 0; i < lv->count; i++) {
        int64_t id = lv->first + i;
        uint64_t want = oct_brick_bytes(lay, id, vsize);
        if (store_brick(st, id)->size != want) {
            rc = bw_error(BW_EFORMAT, "%s: brick %lld holds %llu bytes, its voxels "
                          "need %llu", store_dir(st), (long long)id,
                          (unsigned long long)store_brick(st, id)->size,
                          (unsigned long long)want);
            goto out;
        }
        if ((rc = store_read_brick(st, id, buf, cap)) < 0)
            goto out;
        place_brick(s, lay, id, buf, vsize);
    }
out:
    free(buf);
    if (rc < 0) {
        refsrc_free(s);
        return NULL;
    }
    return s;
}

struct refsrc *refsrc_from_grid(const int64_t dims[3], const double voxel[3],
                                const double box_hi[3], const float *values)
{
    struct refsrc *s = src_alloc(SRC_GRID);
    size_t n;
    if (!s)
        return NULL;
    s->s0 = INFINITY;
    for (int a = 0; a < 3; a++) {
        s->dims[a] = dims[a];
        s->voxel[a] = voxel[a];
        if (!(voxel[a] > 0) || !isfinite(voxel[a])) {
            bw_error(BW_EARG, "refrender: voxel width %.17g on axis %d must be "
                     "finite and > 0", voxel[a], a);
            goto fail;
        }
        s->s0 = fmin(s->s0, voxel[a]);
        s->box_hi[a] = box_hi ? box_hi[a] : (double)dims[a] * voxel[a];
    }
    if (check_box(s->box_hi) < 0 || grid_alloc(s) < 0)
        goto fail;
    n = (size_t)dims[0] * (size_t)dims[1] * (size_t)dims[2];
    memcpy(s->v, values, n * sizeof *s->v);
    return s;
fail:
    refsrc_free(s);
    return NULL;
}

struct refsrc *refsrc_from_fn(refsrc_fn f, void *ctx, const double box_hi[3],
                              double s0)
{
    struct refsrc *s;
    if (check_box(box_hi) < 0)
        return NULL;
    if (!(s0 > 0) || !isfinite(s0)) {
        bw_error(BW_EARG, "refrender: s0 %.17g must be finite and > 0", s0);
        return NULL;
    }
    if (!(s = src_alloc(SRC_FN)))
        return NULL;
    s->fn = f;
    s->ctx = ctx;
    s->s0 = s0;
    memcpy(s->box_hi, box_hi, sizeof s->box_hi);
    return s;
}

/* ctx is the source itself (for its box and its copy of the synth). */
static double synth_fn(void *ctx, const double p[3])
{
    const struct refsrc *s = ctx;
    double q[3];
    for (int a = 0; a < 3; a++)
        q[a] = p[a] / s->box_hi[a];
    return synth_eval(&s->synth, q);
}

struct refsrc *refsrc_from_synth(const struct synth *sy)
{
    double hi[3];
    struct refsrc *s;
    for (int a = 0; a < 3; a++)
        hi[a] = (double)sy->dims[a];
    if (!(s = refsrc_from_fn(synth_fn, NULL, hi, 1.0)))
        return NULL;
    s->synth = *sy;
    s->ctx = s;
    return s;
}

void refsrc_free(struct refsrc *src)
{
    if (!src)
        return;
    free(src->v);
    free(src);
}

void refsrc_box(const struct refsrc *src, double lo[3], double hi[3])
{
    for (int a = 0; a < 3; a++) {
        lo[a] = 0.0;
        hi[a] = src->box_hi[a];
    }
}

double refsrc_s0(const struct refsrc *src) { return src->s0; }

/* Trilinear between voxel centres, clamped to the edge voxels, of each of
 * the s->nch channels into out[] (stored units). */
static void grid_channels(const struct refsrc *s, const double p[3], double *out)
{
    int64_t i0[3], step[3];
    double f[3], c[2][2][2];
    for (int a = 0; a < 3; a++) {
        double n = (double)s->dims[a];
        double u = p[a] / s->voxel[a] - 0.5;
        u = u < 0 ? 0 : u > n - 1 ? n - 1 : u;
        if (s->dims[a] == 1) {
            i0[a] = 0;
            f[a] = 0;
            step[a] = 0;
            continue;
        }
        i0[a] = (int64_t)floor(u);
        if (i0[a] > s->dims[a] - 2)
            i0[a] = s->dims[a] - 2;
        f[a] = u - (double)i0[a];
        step[a] = 1;
    }
    const int nc = s->nch;
    const int64_t sx = step[0] * nc, sy = step[1] * s->dims[0] * nc,
                  sz = step[2] * s->dims[0] * s->dims[1] * nc;
    for (int ch = 0; ch < nc; ch++) {
        const float *b = s->v + ((i0[2] * s->dims[1] + i0[1]) * s->dims[0] + i0[0]) * nc + ch;
        for (int z = 0; z < 2; z++)
            for (int y = 0; y < 2; y++)
                for (int x = 0; x < 2; x++)
                    c[z][y][x] = b[z * sz + y * sy + x * sx];
        /* (1-f)*a + f*b is exact at f = 0 and f = 1. */
        double g0 = 1 - f[0], g1 = 1 - f[1], g2 = 1 - f[2];
        double y00 = g0 * c[0][0][0] + f[0] * c[0][0][1];
        double y01 = g0 * c[0][1][0] + f[0] * c[0][1][1];
        double y10 = g0 * c[1][0][0] + f[0] * c[1][0][1];
        double y11 = g0 * c[1][1][0] + f[0] * c[1][1][1];
        double z0 = g1 * y00 + f[1] * y01;
        double z1 = g1 * y10 + f[1] * y11;
        out[ch] = g2 * z0 + f[2] * z1;
    }
}

/* Channel 0 in stored units (grey: the value). */
static double grid_stored(const struct refsrc *s, const double p[3])
{
    double c[4];
    grid_channels(s, p, c);
    return c[0];
}

/* The value in input units (colour: the scalar w . rgba, 0..255); a colour
 * grid also gives its (r, g, b) in [0, 1] in rgb (NULL: not wanted). */
static double grid_sample(const struct refsrc *s, const double p[3], double *rgb)
{
    double c[4];
    grid_channels(s, p, c);
    if (s->nch == 1)
        return s->map_lo + c[0] / s->map_div * s->map_range;
    if (rgb)
        for (int k = 0; k < 3; k++)
            rgb[k] = c[k] / 255.0;
    double v = s->w[0] * c[0] + s->w[1] * c[1] + s->w[2] * c[2] + s->w[3] * c[3];
    return s->map_lo + v / s->map_div * s->map_range;
}

double refsrc_sample(const struct refsrc *src, const double p[3])
{
    if (src->kind == SRC_GRID)
        return grid_sample(src, p, NULL);
    return src->fn(src->ctx, p);
}

/* Clips eye + t*d, t >= 0, to the box: 1 and [t0, t1] with t1 > t0, or 0. */
static int clip_ray(const double hi[3], const double e[3], const double d[3],
                    double *t0, double *t1)
{
    double a = 0.0, b = INFINITY;
    for (int k = 0; k < 3; k++) {
        if (d[k] == 0) {
            if (e[k] < 0 || e[k] > hi[k])
                return 0;
            continue;
        }
        double ta = (0.0 - e[k]) / d[k], tb = (hi[k] - e[k]) / d[k];
        if (ta > tb) {
            double t = ta;
            ta = tb;
            tb = t;
        }
        a = ta > a ? ta : a;
        b = tb < b ? tb : b;
    }
    if (!(b > a) || !isfinite(b))   /* b = inf only when d = 0 */
        return 0;
    *t0 = a;
    *t1 = b;
    return 1;
}

static int check_steps(double s0, double step)
{
    if (!(step > 0) || !isfinite(step))
        return bw_error(BW_EARG, "refrender: step %.17g must be finite and > 0", step);
    if (!(s0 > 0) || !isfinite(s0))
        return bw_error(BW_EARG, "refrender: s0 %.17g must be finite and > 0", s0);
    return 0;
}

/* Composites one sample at parameter t representing opacity ratio r. */
static void composite(const struct refsrc *src, const struct tf *tf,
                      const double e[3], const double d[3], double t, double r,
                      double acc[4])
{
    double p[3], c[4], rgb[3];
    for (int k = 0; k < 3; k++)
        p[k] = e[k] + t * d[k];
    if (src->nodata) {
        /* Below stored 1 a sample mixes in no data: the TF at stored 1,
         * its L = log1p(-a) scaled by the stored value (0: transparent),
         * as the renderer's table interpolates it. */
        double v = grid_stored(src, p);
        if (v < 1) {
            tf_eval(tf, src->map_lo + 1 / src->map_div * src->map_range, c);
            c[3] = c[3] >= 1 ? (v > 0 ? 1 : 0) : -expm1(v * log1p(-c[3]));
        } else {
            tf_eval(tf, src->map_lo + v / src->map_div * src->map_range, c);
        }
    } else if (src->kind == SRC_GRID && src->nch == 4) {
        /* colour from the data, opacity from the TF over the scalar */
        tf_eval(tf, grid_sample(src, p, rgb), c);
        c[0] = rgb[0];
        c[1] = rgb[1];
        c[2] = rgb[2];
    } else {
        tf_eval(tf, refsrc_sample(src, p), c);
    }
    double a = tf_correct_opacity(c[3], r);
    double w = a * (1.0 - acc[3]);
    acc[0] += c[0] * w;
    acc[1] += c[1] * w;
    acc[2] += c[2] * w;
    acc[3] += w;
}

int refrender_ray(const struct refsrc *src, const struct tf *tf,
                  const double eye[3], const double d[3], double s0,
                  double step, double rgba[4])
{
    double t0, t1, len, nfull, rem, dlen, rfull;
    int64_t n;
    int rc;

    rgba[0] = rgba[1] = rgba[2] = rgba[3] = 0.0;
    if ((rc = check_steps(s0, step)) < 0)
        return rc;
    if (!clip_ray(src->box_hi, eye, d, &t0, &t1))
        return 0;
    len = t1 - t0;
    nfull = floor(len / step);
    if (!(nfull < MAX_SAMPLES_PER_RAY))
        return bw_error(BW_ERANGE, "refrender: a ray of depth %.17g at step "
                        "%.17g needs %.17g samples (at most 2^40)", len, step, nfull);
    n = (int64_t)nfull;
    rem = len - (double)n * step;
    dlen = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    rfull = step * dlen / s0;
    for (int64_t i = 0; i < n; i++)
        composite(src, tf, eye, d, t0 + ((double)i + 0.5) * step, rfull, rgba);
    if (rem > 0)
        composite(src, tf, eye, d, t0 + (double)n * step + 0.5 * rem,
                  rem * dlen / s0, rgba);
    return 0;
}

struct tile_job {
    const struct refsrc *src;
    const struct tf *tf;
    const struct view *v;
    int64_t x0, y0;
    int w, h, first, stride;
    double s0, step;
    float *rgba;
    int rc;
    char err[256];
};

static void *tile_rows(void *arg)
{
    struct tile_job *j = arg;
    for (int y = j->first; y < j->h; y += j->stride)
        for (int x = 0; x < j->w; x++) {
            double d[3], c[4];
            float *o = j->rgba + 4 * ((size_t)y * (size_t)j->w + (size_t)x);
            view_ray(j->v, (double)(j->x0 + x) + 0.5, (double)(j->y0 + y) + 0.5, d);
            int rc = refrender_ray(j->src, j->tf, j->v->eye, d, j->s0, j->step, c);
            if (rc < 0 && j->rc == 0) {
                /* The message buffer is per thread: carry it home. */
                j->rc = rc;
                strncpy(j->err, bw_errmsg(), sizeof j->err - 1);
            }
            for (int k = 0; k < 4; k++)
                o[k] = (float)c[k];
        }
    return NULL;
}

static int thread_count(int nthreads, int work)
{
    if (nthreads <= 0) {
        long n = sysconf(_SC_NPROCESSORS_ONLN);
        nthreads = n > 0 ? (int)(n < MAX_THREADS ? n : MAX_THREADS) : 1;
    }
    if (nthreads > MAX_THREADS)
        nthreads = MAX_THREADS;
    if (nthreads > work)
        nthreads = work;
    return nthreads < 1 ? 1 : nthreads;
}

/* Runs fn over jobs[0..n-1]: jobs 1.. on new threads, job 0 here.  0 or
 * -BW_ENOMEM when a thread cannot start (the jobs that started are joined;
 * the caller must run none of the results). */
static int run_jobs(void *(*fn)(void *), void *jobs, size_t job_size, int n)
{
    pthread_t tid[MAX_THREADS];
    int started = 0, rc = 0;
    for (int i = 1; i < n; i++) {
        if (pthread_create(&tid[i], NULL, fn, (char *)jobs + (size_t)i * job_size) != 0) {
            rc = bw_error(BW_ENOMEM, "refrender: cannot start thread %d of %d", i, n);
            break;
        }
        started = i;
    }
    if (rc == 0)
        fn(jobs);
    for (int i = 1; i <= started; i++)
        pthread_join(tid[i], NULL);
    return rc;
}

int refrender_tile(const struct refsrc *src, const struct tf *tf,
                   const struct view *v, int64_t x0, int64_t y0, int w, int h,
                   double s0, double step, int nthreads, float *rgba)
{
    struct tile_job jobs[MAX_THREADS];
    int n, rc;

    if (w < 1 || h < 1)
        return bw_error(BW_EARG, "refrender: tile %d x %d px is empty", w, h);
    if ((rc = check_steps(s0, step)) < 0)
        return rc;
    n = thread_count(nthreads, h);
    for (int i = 0; i < n; i++) {
        jobs[i] = (struct tile_job){src, tf, v, x0, y0, w, h, i, n, s0, step, rgba, 0, ""};
    }
    if ((rc = run_jobs(tile_rows, jobs, sizeof jobs[0], n)) < 0)
        return rc;
    for (int i = 0; i < n; i++)
        if (jobs[i].rc < 0)
            return bw_error(-jobs[i].rc, "%s", jobs[i].err);
    return 0;
}

struct range_job {
    const struct synth *sy;
    int64_t first, stride;
    unsigned lo, hi;
};

static void *range_slices(void *arg)
{
    struct range_job *j = arg;
    const int64_t *d = j->sy->dims;
    for (int64_t k = j->first; k < d[2]; k += j->stride)
        for (int64_t y = 0; y < d[1]; y++)
            for (int64_t x = 0; x < d[0]; x++) {
                unsigned v = synth_voxel(j->sy, x, y, k);
                j->lo = v < j->lo ? v : j->lo;
                j->hi = v > j->hi ? v : j->hi;
            }
    return NULL;
}

int refrender_synth_range(const struct synth *sy, int nthreads, double *lo,
                          double *hi)
{
    struct range_job jobs[MAX_THREADS];
    unsigned mn = 65535, mx = 0;
    int n, rc;
    int work = sy->dims[2] < MAX_THREADS ? (int)sy->dims[2] : MAX_THREADS;

    n = thread_count(nthreads, work);
    for (int i = 0; i < n; i++)
        jobs[i] = (struct range_job){sy, i, n, 65535, 0};
    if ((rc = run_jobs(range_slices, jobs, sizeof jobs[0], n)) < 0)
        return rc;
    for (int i = 0; i < n; i++) {
        mn = jobs[i].lo < mn ? jobs[i].lo : mn;
        mx = jobs[i].hi > mx ? jobs[i].hi : mx;
    }
    *lo = sy->map_lo + (double)mn / 65535.0 * (sy->map_hi - sy->map_lo);
    *hi = sy->map_lo + (double)mx / 65535.0 * (sy->map_hi - sy->map_lo);
    return 0;
}
