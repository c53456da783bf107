/*
 * raymarch.c - the ceiling probe: a hand-written, vectorised C ray marcher
 * doing exactly the renderer's work on the same volume and rays, to measure
 * what samples/s a CPU can reach.  perf/render.sh compares the OpenCL
 * kernel against it.
 *
 * Same work: the whole level as one array (no bricks), the same sample
 * lattice (t = k*dz over the volume box, which the bricks' owner boxes tile
 * exactly, so the sample count equals the renderer's with early termination
 * off), trilinear between voxel centres clamped to the edge, the renderer's
 * own TF table (tf_table_build) with linear interpolation, opacity
 * correction 1 - exp(ratio*L) (a polynomial exp), front-to-back compositing.
 * Sixteen rays (a row of 16 pixels) march in lockstep in AVX-512 registers,
 * with gathers for the voxels (one 32-bit gather per pair of x-neighbours,
 * the trick the packet kernel uses too) and the table.  Rows are dealt to --threads
 * threads.  Without AVX-512F (built -march=native: the CPU has none) the
 * same arithmetic runs one ray at a time in plain C (libm's expf for the
 * polynomial), a lower ceiling: the probe says which on stderr.
 *
 *   raymarch --store S [--level L] --wall W --camera C --tf T [--sampling F]
 *            [--threads N] [--repeat R] [--frame F --frames K] [--out FILE.exr]
 * prints: samples, best seconds of R, samples/s.
 */
#define _POSIX_C_SOURCE 200809L
#include "camera.h"
#include "image.h"
#include "render.h"
#include "scene.h"
#include "store.h"
#include "tf.h"

#ifdef __AVX512F__
#include <immintrin.h>
#endif
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LANES 16

struct probe {
    const uint16_t *vox;       /* the level, x fastest */
    int dims[3];
    float inv_w[3];
    float box_hi[3];
    const float *tab;          /* r, g, b, L */
    int tab_n;
    float tab_lo, tab_scale;
    float eye[3], dir[3], right[3], up[3];
    float sx, ax, sy, ay;
    float dz, ratio_scale;
    int W, H;
    float *rgba;
    int next_row;
    pthread_mutex_t lock;
    uint64_t samples;
};

static void slab(const struct probe *pr, const float d[3], float *tin, float *tout)
{
    float t0 = 0.0f, t1 = INFINITY;
    for (int a = 0; a < 3; a++) {
        if (d[a] == 0.0f) {
            if (pr->eye[a] < 0.0f || pr->eye[a] >= pr->box_hi[a])
                t1 = -1.0f;
            continue;
        }
        float u = (0.0f - pr->eye[a]) / d[a], v = (pr->box_hi[a] - pr->eye[a]) / d[a];
        t0 = fmaxf(t0, fminf(u, v));
        t1 = fminf(t1, fmaxf(u, v));
    }
    *tin = t0;
    *tout = t1;
}

#ifdef __AVX512F__
#define MARCH_PATH "AVX-512, 16 rays in lockstep"
static inline __m512 vexp16(__m512 x)
{
    x = _mm512_max_ps(x, _mm512_set1_ps(-87.0f));
    __m512 y = _mm512_mul_ps(x, _mm512_set1_ps(1.44269504f));
    __m512 n = _mm512_roundscale_ps(y, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m512 f = _mm512_mul_ps(_mm512_sub_ps(y, n), _mm512_set1_ps(0.693147181f));
    __m512 p = _mm512_set1_ps(0.00138888892f);
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(0.00833333377f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(0.0416666679f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(0.166666672f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(0.5f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(1.0f));
    p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(1.0f));
    __m512i e = _mm512_slli_epi32(_mm512_add_epi32(_mm512_cvtps_epi32(n), _mm512_set1_epi32(127)), 23);
    return _mm512_mul_ps(p, _mm512_castsi512_ps(e));
}

static inline __m512 lerp(__m512 a, __m512 b, __m512 f)
{
    return _mm512_fmadd_ps(f, _mm512_sub_ps(b, a), a);
}

/* Voxels idx and idx+1 from one 32-bit gather (little-endian u16 pair),
 * interpolated by f.  At dims[0] == 1 the +x voxel is the next row's, but
 * f is then 0. */
static inline __m512 pair_lerp(const uint16_t *vox, __m512i idx, __m512 f)
{
    __m512i w = _mm512_i32gather_epi32(idx, (const void *)vox, 2);
    __m512 a = _mm512_cvtepi32_ps(_mm512_and_si512(w, _mm512_set1_epi32(0xffff)));
    __m512 b = _mm512_cvtepi32_ps(_mm512_srli_epi32(w, 16));
    return lerp(a, b, f);
}

static uint64_t march_row(struct probe *pr, int y)
{
    uint64_t samples = 0;
    const int nx = pr->dims[0], nxy = pr->dims[0] * pr->dims[1];
    const __m512 zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.0f);
    __m512 dmax[3], inv[3], eye[3];
    __m512i dm2[3];
    for (int a = 0; a < 3; a++) {
        dmax[a] = _mm512_set1_ps((float)(pr->dims[a] - 1));
        dm2[a] = _mm512_set1_epi32(pr->dims[a] >= 2 ? pr->dims[a] - 2 : 0);
        inv[a] = _mm512_set1_ps(pr->inv_w[a]);
        eye[a] = _mm512_set1_ps(pr->eye[a]);
    }
    const __m512 half = _mm512_set1_ps(0.5f), tlo = _mm512_set1_ps(pr->tab_lo),
                 tsc = _mm512_set1_ps(pr->tab_scale), tmax = _mm512_set1_ps((float)(pr->tab_n - 1));
    const __m512i tm2 = _mm512_set1_epi32(pr->tab_n - 2);
    const __m512i vnx = _mm512_set1_epi32(nx), vnxy = _mm512_set1_epi32(nxy);
    for (int x0 = 0; x0 < pr->W; x0 += LANES) {
        float dl[3][LANES], ratio[LANES];
        int k0[LANES], k1[LANES];
        int kmin = 1 << 30, kmax = -(1 << 30);
        for (int l = 0; l < LANES; l++) {
            int px = x0 + l < pr->W ? x0 + l : pr->W - 1;
            float X = ((float)px + 0.5f) * pr->sx - pr->ax;
            float Y = pr->ay - ((float)y + 0.5f) * pr->sy;
            float d[3];
            for (int a = 0; a < 3; a++)
                dl[a][l] = d[a] = pr->dir[a] + X * pr->right[a] + Y * pr->up[a];
            ratio[l] = pr->ratio_scale * sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            float tin, tout;
            slab(pr, d, &tin, &tout);
            k0[l] = (int)ceilf(tin / pr->dz);
            k1[l] = tin < tout && x0 + l < pr->W ? (int)ceilf(tout / pr->dz) : k0[l];
            if (k1[l] > k0[l]) {
                kmin = k0[l] < kmin ? k0[l] : kmin;
                kmax = k1[l] > kmax ? k1[l] : kmax;
            }
        }
        __m512 d[3], vr = _mm512_loadu_ps(ratio);
        for (int a = 0; a < 3; a++)
            d[a] = _mm512_loadu_ps(dl[a]);
        __m512i vk0 = _mm512_loadu_si512(k0), vk1 = _mm512_loadu_si512(k1);
        __m512 C0 = zero, C1 = zero, C2 = zero, A = zero;
        for (int kk = kmin; kk < kmax; kk++) {
            __m512i vk = _mm512_set1_epi32(kk);
            __mmask16 on = _mm512_cmpge_epi32_mask(vk, vk0) & _mm512_cmplt_epi32_mask(vk, vk1);
            if (!on)
                continue;
            __m512 t = _mm512_set1_ps((float)kk * pr->dz);
            __m512 u[3], f[3];
            __m512i i[3];
            for (int a = 0; a < 3; a++) {
                u[a] = _mm512_fmsub_ps(_mm512_fmadd_ps(t, d[a], eye[a]), inv[a], half);
                u[a] = _mm512_min_ps(_mm512_max_ps(u[a], zero), dmax[a]);
                i[a] = _mm512_min_epi32(_mm512_cvttps_epi32(u[a]), dm2[a]);
                f[a] = _mm512_sub_ps(u[a], _mm512_cvtepi32_ps(i[a]));
            }
            __m512i base = _mm512_add_epi32(_mm512_add_epi32(_mm512_mullo_epi32(i[2], vnxy),
                                                             _mm512_mullo_epi32(i[1], vnx)), i[0]);
            __m512i one_i = _mm512_set1_epi32(1);
            __m512i b01 = _mm512_add_epi32(base, vnx), b10 = _mm512_add_epi32(base, vnxy);
            __m512i b11 = _mm512_add_epi32(b10, vnx);
            /* one 32-bit gather brings a voxel and its +x neighbour */
            __m512 c00 = pair_lerp(pr->vox, base, f[0]);
            __m512 c10 = pair_lerp(pr->vox, b01, f[0]);
            __m512 c01 = pair_lerp(pr->vox, b10, f[0]);
            __m512 c11 = pair_lerp(pr->vox, b11, f[0]);
            __m512 val = lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2]);
            __m512 x = _mm512_mul_ps(_mm512_sub_ps(val, tlo), tsc);
            x = _mm512_min_ps(_mm512_max_ps(x, zero), tmax);
            __m512i ti = _mm512_min_epi32(_mm512_cvttps_epi32(x), tm2);
            __m512 tf = _mm512_sub_ps(x, _mm512_cvtepi32_ps(ti));
            __m512i e0 = _mm512_slli_epi32(ti, 2), e1 = _mm512_add_epi32(e0, _mm512_set1_epi32(4));
            __m512 L = lerp(_mm512_i32gather_ps(_mm512_add_epi32(e0, _mm512_set1_epi32(3)), pr->tab, 4),
                            _mm512_i32gather_ps(_mm512_add_epi32(e1, _mm512_set1_epi32(3)), pr->tab, 4), tf);
            __m512 a = _mm512_sub_ps(one, vexp16(_mm512_mul_ps(vr, L)));
            __m512 wgt = _mm512_maskz_mul_ps(on, _mm512_sub_ps(one, A), a);
            __m512 r = lerp(_mm512_i32gather_ps(e0, pr->tab, 4), _mm512_i32gather_ps(e1, pr->tab, 4), tf);
            __m512 g = lerp(_mm512_i32gather_ps(_mm512_add_epi32(e0, one_i), pr->tab, 4),
                            _mm512_i32gather_ps(_mm512_add_epi32(e1, one_i), pr->tab, 4), tf);
            __m512i two = _mm512_set1_epi32(2);
            __m512 bl = lerp(_mm512_i32gather_ps(_mm512_add_epi32(e0, two), pr->tab, 4),
                             _mm512_i32gather_ps(_mm512_add_epi32(e1, two), pr->tab, 4), tf);
            C0 = _mm512_fmadd_ps(wgt, r, C0);
            C1 = _mm512_fmadd_ps(wgt, g, C1);
            C2 = _mm512_fmadd_ps(wgt, bl, C2);
            A = _mm512_add_ps(A, wgt);
            samples += (uint64_t)__builtin_popcount(on);
        }
        float c[4][LANES];
        _mm512_storeu_ps(c[0], C0);
        _mm512_storeu_ps(c[1], C1);
        _mm512_storeu_ps(c[2], C2);
        _mm512_storeu_ps(c[3], A);
        for (int l = 0; l < LANES && x0 + l < pr->W; l++) {
            float *o = pr->rgba + 4 * ((size_t)y * pr->W + x0 + l);
            o[0] = c[0][l]; o[1] = c[1][l]; o[2] = c[2][l]; o[3] = c[3][l];
        }
    }
    return samples;
}

#else
#define MARCH_PATH "plain C, one ray at a time (no AVX-512F)"
static float lerpf(float a, float b, float f) { return a + f * (b - a); }

/* The AVX-512 march_row's arithmetic, one ray at a time. */
static uint64_t march_row(struct probe *pr, int y)
{
    uint64_t samples = 0;
    const int nx = pr->dims[0], nxy = pr->dims[0] * pr->dims[1];
    const uint16_t *v = pr->vox;
    const float *tab = pr->tab;
    for (int px = 0; px < pr->W; px++) {
        float X = ((float)px + 0.5f) * pr->sx - pr->ax;
        float Y = pr->ay - ((float)y + 0.5f) * pr->sy;
        float d[3];
        for (int a = 0; a < 3; a++)
            d[a] = pr->dir[a] + X * pr->right[a] + Y * pr->up[a];
        float ratio = pr->ratio_scale * sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        float tin, tout;
        slab(pr, d, &tin, &tout);
        int k0 = (int)ceilf(tin / pr->dz), k1 = tin < tout ? (int)ceilf(tout / pr->dz) : k0;
        float C0 = 0, C1 = 0, C2 = 0, A = 0;
        for (int k = k0; k < k1; k++) {
            float t = (float)k * pr->dz, f[3];
            int i[3];
            for (int a = 0; a < 3; a++) {
                float u = (t * d[a] + pr->eye[a]) * pr->inv_w[a] - 0.5f;
                u = fminf(fmaxf(u, 0.0f), (float)(pr->dims[a] - 1));
                int m = pr->dims[a] >= 2 ? pr->dims[a] - 2 : 0;
                i[a] = (int)u < m ? (int)u : m;
                f[a] = u - (float)i[a];
            }
            int b = i[2] * nxy + i[1] * nx + i[0];
            float c00 = lerpf(v[b], v[b + 1], f[0]), c10 = lerpf(v[b + nx], v[b + nx + 1], f[0]);
            float c01 = lerpf(v[b + nxy], v[b + nxy + 1], f[0]);
            float c11 = lerpf(v[b + nxy + nx], v[b + nxy + nx + 1], f[0]);
            float val = lerpf(lerpf(c00, c10, f[1]), lerpf(c01, c11, f[1]), f[2]);
            float x = fminf(fmaxf((val - pr->tab_lo) * pr->tab_scale, 0.0f), (float)(pr->tab_n - 1));
            int ti = (int)x < pr->tab_n - 2 ? (int)x : pr->tab_n - 2;
            float tf = x - (float)ti;
            const float *e0 = tab + 4 * ti, *e1 = e0 + 4;
            float a = 1.0f - expf(ratio * lerpf(e0[3], e1[3], tf));
            float wgt = (1.0f - A) * a;
            C0 += wgt * lerpf(e0[0], e1[0], tf);
            C1 += wgt * lerpf(e0[1], e1[1], tf);
            C2 += wgt * lerpf(e0[2], e1[2], tf);
            A += wgt;
            samples++;
        }
        float *o = pr->rgba + 4 * ((size_t)y * pr->W + px);
        o[0] = C0; o[1] = C1; o[2] = C2; o[3] = A;
    }
    return samples;
}
#endif

static void *worker(void *arg)
{
    struct probe *pr = arg;
    uint64_t n = 0;
    for (;;) {
        pthread_mutex_lock(&pr->lock);
        int y = pr->next_row++;
        pthread_mutex_unlock(&pr->lock);
        if (y >= pr->H)
            break;
        n += march_row(pr, y);
    }
    pthread_mutex_lock(&pr->lock);
    pr->samples += n;
    pthread_mutex_unlock(&pr->lock);
    return NULL;
}

static uint16_t *load_level(struct store *s, int level)
{
    const struct oct_layout *lay = store_layout(s);
    const struct oct_level *lv = &lay->level[level];
    size_t n = (size_t)lv->dims[0] * lv->dims[1] * lv->dims[2];
    uint16_t *vol = malloc(n * 2 + 4),  /* +4: gathers read 32 bits */ *buf = malloc((size_t)lay->brick * lay->brick * lay->brick * 2);
    int vs = (int)bw_type_size(store_meta(s)->type);
    for (int64_t i = 0; vol && buf && i < lv->count; i++) {
        int64_t id = lv->first + i, g[3], v0[3], c[3];
        int l;
        if (store_read_brick(s, id, buf, (size_t)lay->brick * lay->brick * lay->brick * 2) < 0) {
            free(vol);
            vol = NULL;
            break;
        }
        oct_brick_coords(lay, id, &l, g);
        oct_brick_voxels(lay, l, g, v0, c);
        for (int64_t z = 0; z < c[2]; z++)
            for (int64_t y = 0; y < c[1]; y++)
                for (int64_t x = 0; x < c[0]; x++) {
                    size_t src = (size_t)((z * c[1] + y) * c[0] + x);
                    vol[((v0[2] + z) * lv->dims[1] + v0[1] + y) * lv->dims[0] + v0[0] + x] =
                        vs == 1 ? ((uint8_t *)buf)[src] : buf[src];
                }
    }
    free(buf);
    return vol;
}

int main(int argc, char **argv)
{
    const char *store = NULL, *wall = "desktop", *cam = "orbit:azimuth=30,elevation=20",
               *tfs = "rainbow", *out = NULL;
    int level = -1, threads = 2, repeat = 3, frame = 0, frames = 1;
    double sampling = 1;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--store")) store = argv[i + 1];
        else if (!strcmp(argv[i], "--wall")) wall = argv[i + 1];
        else if (!strcmp(argv[i], "--camera")) cam = argv[i + 1];
        else if (!strcmp(argv[i], "--tf")) tfs = argv[i + 1];
        else if (!strcmp(argv[i], "--out")) out = argv[i + 1];
        else if (!strcmp(argv[i], "--level")) level = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--threads")) threads = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--repeat")) repeat = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--sampling")) sampling = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--frame")) frame = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--frames")) frames = atoi(argv[i + 1]);
        else { fprintf(stderr, "raymarch: unknown option %s\n", argv[i]); return 2; }
    }
    struct store *s = store ? store_open(store) : NULL;
    struct scene sc;
    if (!s || scene_load(&sc, wall, cam, tfs, frames) < 0) {
        fprintf(stderr, "raymarch: %s\n", store ? bw_errmsg() : "--store is required");
        return 2;
    }
    const struct oct_layout *lay = store_layout(s);
    const struct store_meta *m = store_meta(s);
    if (level < 0)
        level = lay->nlevels - 1;
    double lo, hi, blo[3], bhi[3], w[3];
    store_value_range(s, &lo, &hi);
    scene_fit_tf(&sc, lo, hi, 0, m->input_type, NULL);
    struct tf_table tab;
    struct view v;
    oct_volume_box(lay, blo, bhi);
    if (tf_table_build(&sc.tf, m->type, m->map_lo, m->map_hi, &tab) < 0 ||
        scene_view(&sc, blo, bhi, frame, &v) < 0) {
        fprintf(stderr, "raymarch: %s\n", bw_errmsg());
        return 2;
    }
    /* the table with one extra entry so e1 = e0 + 4 is always valid */
    float *t5 = malloc(sizeof(float) * 4 * (size_t)(tab.n + 1));
    memcpy(t5, tab.rgbl, sizeof(float) * 4 * (size_t)tab.n);
    memcpy(t5 + 4 * tab.n, tab.rgbl + 4 * (tab.n - 1), sizeof(float) * 4);
    struct probe pr = {0};
    pr.vox = load_level(s, level);
    if (!pr.vox) {
        fprintf(stderr, "raymarch: %s\n", bw_errmsg());
        return 2;
    }
    oct_level_voxel_size(lay, level, w);
    for (int a = 0; a < 3; a++) {
        pr.dims[a] = (int)lay->level[level].dims[a];
        pr.inv_w[a] = (float)(1.0 / w[a]);
        pr.box_hi[a] = (float)bhi[a];
        pr.eye[a] = (float)v.eye[a];
        pr.dir[a] = (float)v.dir[a];
        pr.right[a] = (float)v.right[a];
        pr.up[a] = (float)v.up[a];
    }
    pr.tab = t5;
    pr.tab_n = tab.n;
    pr.tab_lo = tab.lo;
    pr.tab_scale = tab.scale;
    pr.sx = (float)(2.0 * v.aspect * v.tan_half / (double)v.canvas_w);
    pr.ax = (float)(v.aspect * v.tan_half);
    pr.sy = (float)(2.0 * v.tan_half / (double)v.canvas_h);
    pr.ay = (float)v.tan_half;
    double dz = render_sample_step(lay, level, sampling);
    pr.dz = (float)dz;
    pr.ratio_scale = (float)(dz / render_s0(lay));
    pr.W = (int)v.canvas_w;
    pr.H = (int)v.canvas_h;
    struct image *im = image_new(pr.W, pr.H);
    pr.rgba = im->rgba;
    pthread_mutex_init(&pr.lock, NULL);
    double best = INFINITY;
    for (int r = 0; r < repeat; r++) {
        pr.next_row = 0;
        pr.samples = 0;
        pthread_t th[64];
        int nt = threads < 1 ? 1 : threads > 64 ? 64 : threads;
        double t0 = bw_now();
        for (int i = 0; i < nt; i++)
            pthread_create(&th[i], NULL, worker, &pr);
        for (int i = 0; i < nt; i++)
            pthread_join(th[i], NULL);
        double dt = bw_now() - t0;
        best = dt < best ? dt : best;
    }
    fprintf(stderr, "raymarch: %s\n", MARCH_PATH);
    printf("samples %llu seconds %.4f samples_per_s %.1f\n", (unsigned long long)pr.samples, best,
           (double)pr.samples / best);
    if (out && image_write_exr(im, out) < 0)
        fprintf(stderr, "raymarch: %s\n", bw_errmsg());
    image_free(im);
    free(t5);
    free((void *)pr.vox);
    tf_table_free(&tab);
    scene_free(&sc);
    store_close(s);
    return 0;
}
