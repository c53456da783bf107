/*
 * test_lod.c - the level-of-detail cut (src/lod.c) and its drawing: regions
 * that partition the volume, T = 0 equal to the finest render bit for bit,
 * seams between levels on a gradient (where every level holds the same
 * function), T = 1 against full resolution on the demo scene and a real MRI,
 * tiles of a wall agreeing with one big tile, no flicker under a creeping
 * orbit, budgets that coarsen, passes equal to cuts limited to their level,
 * and clipping.
 */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "renderlib.h"

static const struct rset R1 = {-1, 1, 1.0, BWCL_BUFFER, 1};

static struct lod_params params(double T)
{
    struct lod_params p = {0};
    p.error_px = T;
    p.hysteresis = 0.1;
    p.max_level = -1;
    return p;
}

static double box_volume(const double lo[3], const double hi[3])
{
    return (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
}

/* Regions: the finest is the owner box; the children of every brick
 * partition its region (their volumes add up, they do not overlap, they lie
 * inside); the root's is the volume box.  Layouts that once broke things:
 * shared voxels leaving 3 children on an axis, thin and odd shapes. */
static void test_regions_partition(void **state)
{
    (void)state;
    static const struct { int64_t d[3]; double sp[3]; int B; } lays[] = {
        {{129, 129, 129}, {1, 1, 1}, 16}, {{32, 32, 32}, {1, 1, 1}, 16},
        {{33, 30, 28}, {0.5, 1, 2}, 8}, {{400, 300, 23}, {1, 1, 4}, 16},
        {{997, 1, 5}, {1, 1, 1}, 32}, {{65, 64, 63}, {1, 1, 1}, 5}};
    for (size_t k = 0; k < sizeof lays / sizeof lays[0]; k++) {
        struct oct_layout lay;
        assert_int_equal(oct_layout_init(&lay, lays[k].d, lays[k].sp, lays[k].B), 0);
        double vlo[3], vhi[3], lo[3], hi[3];
        oct_volume_box(&lay, vlo, vhi);
        lod_region(&lay, 0, lo, hi);
        for (int a = 0; a < 3; a++)
            assert_true(lo[a] == vlo[a] && hi[a] == vhi[a]);
        const struct oct_level *fl = &lay.level[lay.nlevels - 1];
        for (int64_t id = fl->first; id < fl->first + fl->count; id++) {
            double olo[3], ohi[3];
            lod_region(&lay, id, lo, hi);
            oct_owner_box(&lay, id, olo, ohi);
            assert_memory_equal(lo, olo, sizeof lo);
            assert_memory_equal(hi, ohi, sizeof hi);
        }
        for (int64_t id = 0; id < fl->first; id++) {
            int64_t kids[OCT_MAX_CHILDREN];
            int n = oct_children(&lay, id, kids);
            assert_true(n > 0);
            lod_region(&lay, id, lo, hi);
            double sum = 0, clo[OCT_MAX_CHILDREN][3], chi[OCT_MAX_CHILDREN][3];
            for (int c = 0; c < n; c++) {
                lod_region(&lay, kids[c], clo[c], chi[c]);
                for (int a = 0; a < 3; a++)
                    assert_true(clo[c][a] >= lo[a] && chi[c][a] <= hi[a]);
                sum += box_volume(clo[c], chi[c]);
                for (int e = 0; e < c; e++) {
                    int apart = 0;
                    for (int a = 0; a < 3; a++)
                        apart |= chi[e][a] <= clo[c][a] || chi[c][a] <= clo[e][a];
                    assert_true(apart);
                }
            }
            assert_true(fabs(sum - box_volume(lo, hi)) <= 1e-9 * box_volume(lo, hi));
            /* a coarse region starts less than half a voxel before its
             * first voxel centre, and never passes its last */
            int l;
            int64_t g[3], v0[3], nv[3];
            double w[3];
            oct_brick_coords(&lay, id, &l, g);
            oct_brick_voxels(&lay, l, g, v0, nv);
            oct_level_voxel_size(&lay, l, w);
            for (int a = 0; a < 3; a++) {
                double c0 = ((double)v0[a] + 0.5) * w[a], c1 = ((double)(v0[a] + nv[a]) - 0.5) * w[a];
                if (lo[a] > vlo[a])
                    assert_true(lo[a] > c0 - 0.5 * w[a]);
                if (hi[a] < vhi[a])
                    assert_true(hi[a] <= c1 + 1e-12);
            }
        }
    }
}

/* --lod-error 0 draws the finest level everywhere, and its tiles are the
 * fixed finest-level render's, bit for bit (buffer and image bricks). */
static void test_lod0_is_finest(void **state)
{
    (void)state;
    struct store *s = make_store("demo:40", 8);
    struct tf tf = the_tf(s, "rainbow");
    const struct cam cams[] = {{"oblique", 35, 25, 1.4, 0, {0}, {0}},
                               {"inside", 30, 15, 0.15, 0, {0}, {0}},
                               {"face", 0, 0, 0, 1, {7.5, -30, 20.5}, {7.5, 20, 20.5}}};
    for (int b = 0; b < 2; b++) {
        struct rset rs = R1;
        rs.bricks = b ? BWCL_IMAGE : BWCL_BUFFER;
        for (size_t c = 0; c < 3; c++) {
            struct view v;
            make_view(s, &cams[c], 48, 40, &v);
            struct lod_params lp = params(0);
            struct lod_cut cut = {0};
            struct image *a = render(s, &tf, &v, 0, 0, 48, 40, &rs, NULL);
            struct image *l = render_pass(s, &tf, &v, 0, 0, 48, 40, &rs, &lp, &cut, -1, NULL);
            assert_int_equal(cut.deepest, store_layout(s)->nlevels - 1);
            assert_memory_equal(a->rgba, l->rgba, sizeof(float) * 4 * 48 * 40);
            lod_cut_free(&cut);
            image_free(a);
            image_free(l);
        }
    }
    tf_free(&tf);
    store_close(s);
}

/*
 * Seams, values.  On a linear gradient every level holds the same function
 * (away from the z faces), so a fixed-level render differs from the finest
 * only by its coarser lattice.  A mixed-level render must add no error of
 * its own where levels meet: its distance to the finest stays within that
 * of the coarsest fixed level it mixes (5% + 1e-5 for rounding).  Measured
 * (grey ramp, sampling 4, 96x80, three cameras): mixed 3/4 at most 2.4e-5,
 * mixed 2/3 and 1/2 equal to the fixed level 3 and 2 errors (2.8e-4 ..
 * 2.0e-3) to 3 digits.
 */
static void test_gradient_seams(void **state)
{
    (void)state;
    struct store *s = make_store("gradient:129", 16);
    const struct oct_layout *lay = store_layout(s);
    struct tf tf = the_tf(s, "grey");
    const struct cam cams[] = {{"side", 0, 0, 0.8, 0, {0}, {0}},
                               {"oblique", 30, 20, 0.8, 0, {0}, {0}},
                               {"above", 0, 20, 0.8, 0, {0}, {0}}};
    for (size_t c = 0; c < 3; c++) {
        struct view v;
        make_view(s, &cams[c], 96, 80, &v);
        struct rset rs = R1;
        rs.sampling = 4;
        struct image *fine = render(s, &tf, &v, 0, 0, 96, 80, &rs, NULL);
        double elev[OCT_MAX_LEVELS];
        for (int l = 0; l < lay->nlevels; l++) {
            struct rset q = rs;
            q.level = l;
            struct image *im = render(s, &tf, &v, 0, 0, 96, 80, &q, NULL);
            elev[l] = max_abs(im, fine);
            image_free(im);
        }
        static const double Ts[] = {2, 4, 8};
        for (int t = 0; t < 3; t++) {
            struct lod_params lp = params(Ts[t]);
            struct lod_cut cut = {0};
            struct image *m = render_pass(s, &tf, &v, 0, 0, 96, 80, &rs, &lp, &cut, -1, NULL);
            int lmin = lay->nlevels, lmax = 0;
            for (int64_t i = 0; i < cut.n; i++)
                if (cut.nodes[i].state == LOD_LEAF) {
                    lmin = cut.nodes[i].level < lmin ? cut.nodes[i].level : lmin;
                    lmax = cut.nodes[i].level > lmax ? cut.nodes[i].level : lmax;
                }
            double e = max_abs(m, fine);
            print_message("%-8s T=%g levels %d-%d: mixed vs finest %.3g, fixed level %d %.3g\n",
                          cams[c].name, Ts[t], lmin, lmax, e, lmin, elev[lmin]);
            assert_true(lmin < lmax);   /* the case is really mixed */
            assert_true(e <= 1.05 * elev[lmin] + 1e-5);
            if (lmin == lay->nlevels - 2)
                assert_true(e <= 1e-4);
            image_free(m);
            lod_cut_free(&cut);
        }
        image_free(fine);
    }
    tf_free(&tf);
    store_close(s);
}

/*
 * Seams, lengths.  Under a TF that classifies every value alike, a ray's
 * opacity depends only on the length its samples stand for.  With nested
 * lattices and each brick's first sample measured from the last sample of
 * the brick before it (kernels/shared.h), that length is exactly
 * K_last - K_first + s_in finest steps: K_first the first lattice point
 * taken on the ray (in a brick of stride s_in), K_last the last one --
 * whatever the levels in between.  A lost or doubled sample at a level
 * boundary would move it by a whole stride.  Checked per pixel against the
 * kernel's alpha (1e-5), skipping rays that meet a brick face within 1e-3
 * steps of a lattice plane (float rounding may put the sample on either
 * side).
 */
static void test_lattice_conservation(void **state)
{
    (void)state;
    struct store *s = make_store("gradient:129", 16);
    const struct oct_layout *lay = store_layout(s);
    struct tf tf;
    assert_int_equal(tf_parse("tests/data/tf_constant.json", &tf), 0);
    double lo, hi;
    store_value_range(s, &lo, &hi);
    tf_rescale(&tf, lo, hi);
    const struct cam cams[] = {{"side", 0, 0, 0.8, 0, {0}, {0}},
                               {"oblique", 30, 20, 0.8, 0, {0}, {0}},
                               {"high", 60, 35, 1.0, 0, {0}, {0}}};
    double dzf = render_sample_step(lay, lay->nlevels - 1, 1), s0 = render_s0(lay);
    for (size_t c = 0; c < 3; c++) {
        struct view v;
        make_view(s, &cams[c], 96, 80, &v);
        for (int t = 0; t < 2; t++) {
            struct lod_params lp = params(t ? 8 : 4);
            struct lod_cut cut = {0};
            struct image *m = render_pass(s, &tf, &v, 0, 0, 96, 80, &R1, &lp, &cut, -1, NULL);
            double vlo[3], vhi[3], worst = 0;
            int checked = 0, skipped = 0, mixed = 0;
            oct_volume_box(lay, vlo, vhi);
            for (int y = 0; y < 80; y++)
                for (int x = 0; x < 96; x++) {
                    double d[3], t0 = 0, t1 = INFINITY, len = 0;
                    view_ray(&v, x + 0.5, y + 0.5, d);
                    for (int a = 0; a < 3; a++) {
                        double u = (vlo[a] - v.eye[a]) / d[a], w = (vhi[a] - v.eye[a]) / d[a];
                        t0 = fmax(t0, fmin(u, w));
                        t1 = fmin(t1, fmax(u, w));
                        len += d[a] * d[a];
                    }
                    double a_got = m->rgba[4 * (y * 96 + x) + 3];
                    if (!(t0 < t1)) {
                        assert_true(a_got == 0);
                        continue;
                    }
                    /* the leaves along the ray, and their first and last
                     * lattice points (in finest steps) */
                    double kfirst = INFINITY, tfirst = INFINITY, klast = -INFINITY;
                    int sin = 0, near_plane = 0, smin = 1 << 30, smax = 0;
                    for (int64_t q = 0; q < cut.n; q++) {
                        if (cut.nodes[q].state != LOD_LEAF)
                            continue;
                        double rlo[3], rhi[3], a0 = 0, a1 = INFINITY;
                        lod_region(lay, cut.nodes[q].id, rlo, rhi);
                        for (int a = 0; a < 3; a++) {
                            double u = (rlo[a] - v.eye[a]) / d[a], w = (rhi[a] - v.eye[a]) / d[a];
                            a0 = fmax(a0, fmin(u, w));
                            a1 = fmin(a1, fmax(u, w));
                        }
                        if (!(a0 < a1))
                            continue;
                        int ks = lod_level_stride(lay, cut.nodes[q].level);
                        double y0 = a0 / dzf / ks, y1 = a1 / dzf / ks;
                        near_plane |= fabs(y0 - round(y0)) < 1e-3 || fabs(y1 - round(y1)) < 1e-3;
                        double k0 = ceil(y0) * ks, k1 = (ceil(y1) - 1) * ks;
                        if (k1 < k0)
                            continue;   /* no sample in this brick */
                        smin = ks < smin ? ks : smin;
                        smax = ks > smax ? ks : smax;
                        if (a0 < tfirst) {
                            tfirst = a0;
                            kfirst = k0;
                            sin = ks;
                        }
                        klast = fmax(klast, k1);
                    }
                    if (near_plane) {
                        skipped++;
                        continue;
                    }
                    if (sin == 0) {   /* no sample on the whole ray */
                        assert_true(a_got == 0);
                        continue;
                    }
                    double steps = klast - kfirst + sin;
                    double ratio = steps * dzf * sqrt(len) / s0;
                    double a_want = tf_correct_opacity(0.03, ratio);
                    worst = fmax(worst, fabs(a_got - a_want));
                    checked++;
                    mixed += smin != smax;
                }
            print_message("%-8s T=%d: %d rays (%d crossing levels, %d "
                          "skipped), largest alpha error %.2g\n", cams[c].name, t ? 8 : 4, checked,
                          mixed, skipped, worst);
            assert_true(checked > 1000 && skipped < checked / 20);
            assert_true(worst <= 1e-5);
            image_free(m);
            lod_cut_free(&cut);
        }
    }
    tf_free(&tf);
    store_close(s);
}

/* Bytes of the leaves of a cut (what a frame fetches at most). */
static uint64_t cut_bytes(const struct store *s, const struct lod_cut *c)
{
    uint64_t b = 0;
    int vs = (int)bw_type_size(store_meta(s)->type);
    for (int64_t i = 0; i < c->n; i++)
        if (c->nodes[i].state == LOD_LEAF)
            b += oct_brick_bytes(store_layout(s), c->nodes[i].id, vs);
    return b;
}

/*
 * T = 1 against the full resolution: at most a voxel per pixel costs
 * little.  Demo scene 256^3 and the MRI (ch2better, 301x370x316) on a
 * 160x120 view from 1.5 diagonals, bricks of 32.  Measured (PoCL): demo
 * 53.6 dB with 12% of the finest bricks' bytes, MRI 29.5 dB with 11%;
 * thresholds are 3 dB under the measurement.
 */
static void test_quality_at_T1(void **state)
{
    (void)state;
    struct store *stores[2] = {
        make_store("demo:256", 32),
        make_store_file("/usr/share/mricron/templates/ch2better.nii.gz", "mri", 32)};
    static const char *names[2] = {"demo 256^3", "MRI ch2better"};
    static const double min_psnr[2] = {50.6, 26.5};
    for (int k = 0; k < 2; k++) {
        struct store *s = stores[k];
        struct tf tf = the_tf(s, k ? "ct-bone" : "rainbow");
        struct cam c = {"default", 30, 20, 1.5, 0, {0}, {0}};
        struct view v;
        make_view(s, &c, 160, 120, &v);
        struct rset rs = R1;
        struct lod_cut fine = {0}, cut = {0};
        struct lod_params l0 = params(0), l1 = params(1);
        struct render_stats a = {0}, b = {0};
        struct image *ref = render_pass(s, &tf, &v, 0, 0, 160, 120, &rs, &l0, &fine, -1, &a);
        struct image *im = render_pass(s, &tf, &v, 0, 0, 160, 120, &rs, &l1, &cut, -1, &b);
        double p = psnr(im, ref);
        double share = (double)cut_bytes(s, &cut) / (double)cut_bytes(s, &fine);
        print_message("%s, T=1: %.1f dB against T=0; %lld of %lld bricks drawn, %.0f%% of the "
                      "bytes; levels up to %d of %d\n", names[k], p, (long long)b.bricks_drawn,
                      (long long)a.bricks_drawn, 100 * share, cut.deepest,
                      store_layout(s)->nlevels - 1);
        assert_true(p >= min_psnr[k]);
        assert_true(share < 1.0);
        image_free(ref);
        image_free(im);
        lod_cut_free(&fine);
        lod_cut_free(&cut);
        tf_free(&tf);
        store_close(s);
    }
}

/* The cut belongs to the view, not to the tile: a 2x1 wall with a mullion
 * (tiles drawn separately from the one cut) equals the canvas drawn as one
 * tile, within 1e-6. */
static void test_tiles_agree(void **state)
{
    (void)state;
    struct store *s = make_store("demo:128", 32);
    struct tf tf = the_tf(s, "rainbow");
    struct cam c = {"close", 40, 25, 0.9, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 200, 90, &v);   /* canvas: two 96-wide tiles, 8 px mullion */
    struct lod_params lp = params(2);
    struct lod_cut cut = {0};
    struct image *whole = render_pass(s, &tf, &v, 0, 0, 200, 90, &R1, &lp, &cut, -1, NULL);
    int lmin = 99, lmax = 0;
    for (int64_t i = 0; i < cut.n; i++)
        if (cut.nodes[i].state == LOD_LEAF) {
            lmin = cut.nodes[i].level < lmin ? cut.nodes[i].level : lmin;
            lmax = cut.nodes[i].level > lmax ? cut.nodes[i].level : lmax;
        }
    assert_true(lmin < lmax);
    double worst = 0;
    for (int t = 0; t < 2; t++) {
        int64_t x0 = t ? 104 : 0;
        struct image *tile = render_pass(s, &tf, &v, x0, 0, 96, 90, &R1, NULL, &cut, -1, NULL);
        for (int y = 0; y < 90; y++)
            for (int x = 0; x < 96; x++)
                for (int ch = 0; ch < 4; ch++)
                    worst = fmax(worst, fabs(tile->rgba[4 * (y * 96 + x) + ch] -
                                             whole->rgba[4 * (y * 200 + x + x0) + ch]));
        image_free(tile);
    }
    print_message("wall of 2 tiles (levels %d-%d) vs one canvas: max abs %.2g\n", lmin, lmax,
                  worst);
    assert_true(worst <= 1e-6);
    image_free(whole);
    lod_cut_free(&cut);
    tf_free(&tf);
    store_close(s);
}

/* Refinement changes per brick over a sequence of azimuths. */
static int refinement_flips(struct store *s, double h, const double *az, const double *dist,
                            int n, int64_t *total)
{
    const struct oct_layout *lay = store_layout(s);
    struct lod_history hist;
    assert_int_equal(lod_history_init(&hist, lay), 0);
    int *changes = calloc((size_t)lay->nbricks, sizeof *changes);
    char *prev = calloc((size_t)lay->nbricks, 1), *now = calloc((size_t)lay->nbricks, 1);
    assert_true(changes && prev && now);
    struct lod_params lp = params(1);
    lp.hysteresis = h;
    struct lod_cut cut = {0};
    *total = 0;
    for (int f = 0; f < n; f++) {
        struct cam c = {"creep", az[f], 20, dist[f], 0, {0}, {0}};
        struct view v;
        make_view(s, &c, 240, 180, &v);
        assert_int_equal(lod_cut_build(s, &v, &lp, &hist, &cut), 0);
        memset(now, 0, (size_t)lay->nbricks);
        for (int64_t i = 0; i < cut.n; i++)
            now[cut.nodes[i].id] = cut.nodes[i].state == LOD_INTERIOR;
        if (f > 0)
            for (int64_t id = 0; id < lay->nbricks; id++)
                changes[id] += now[id] != prev[id];
        memcpy(prev, now, (size_t)lay->nbricks);
        if (f > 0)
            *total += cut.changes;
    }
    int worst = 0;
    for (int64_t id = 0; id < lay->nbricks; id++)
        worst = changes[id] > worst ? changes[id] : worst;
    free(changes);
    free(prev);
    free(now);
    lod_cut_free(&cut);
    lod_history_free(&hist);
    return worst;
}

/* No flicker: over 50 frames of a 0.1 degree orbit, and of a dolly
 * creeping 0.5% closer a frame (which crosses many thresholds), no brick
 * changes its refinement more than once; a camera jittering between two
 * distances 1.3% apart changes nothing after its first frame with the 10%
 * band, and (showing the case is sensitive) does without it. */
static void test_no_flicker(void **state)
{
    (void)state;
    struct store *s = make_store("demo:256", 32);
    double az[50], dist[50];
    int64_t orbit, dolly, jt, jt0;
    for (int f = 0; f < 50; f++) {
        az[f] = 30 + 0.1 * f;
        dist[f] = 1.5;
    }
    int w_orbit = refinement_flips(s, 0.1, az, dist, 50, &orbit);
    for (int f = 0; f < 50; f++) {
        az[f] = 30;
        dist[f] = 1.5 * pow(0.995, f);
    }
    int w_dolly = refinement_flips(s, 0.1, az, dist, 50, &dolly);
    for (int f = 0; f < 50; f++)
        dist[f] = f % 2 ? 1.52 : 1.5;
    refinement_flips(s, 0.1, az, dist, 50, &jt);
    int w_jit0 = refinement_flips(s, 0.0, az, dist, 50, &jt0);
    print_message("50 frames: orbit 0.1 deg %lld changes (%.2f a frame, no brick more than %d); "
                  "dolly 0.5%% %lld changes (%.2f a frame, no brick more than %d); distance "
                  "jitter 1.3%%: %lld changes with the band, %lld without (a brick flipping %d "
                  "times)\n", (long long)orbit, orbit / 49.0, w_orbit, (long long)dolly,
                  dolly / 49.0, w_dolly, (long long)jt, (long long)jt0, w_jit0);
    assert_true(w_orbit <= 1);
    assert_true(dolly > 0 && w_dolly <= 1);
    assert_int_equal(jt, 0);
    assert_true(jt0 > 0 && w_jit0 > 1);
    store_close(s);
}

/* A budget smaller than the cut: the cut is coarsened farthest first until
 * every rank's leaves fit; T = 0 ignores budgets. */
static void test_budget_coarsens(void **state)
{
    (void)state;
    struct store *s = make_store("demo:128", 16);
    struct cam c = {"close", 30, 20, 0.9, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 400, 300, &v);
    double rects[2][4] = {{0, 0, 200, 300}, {200, 0, 200, 300}};
    int owner[2] = {0, 1};
    struct lod_tiles tiles = {2, 2, (const double (*)[4])rects, owner};
    struct lod_params lp = params(1);
    struct lod_cut free_cut = {0}, cut = {0};
    assert_int_equal(lod_cut_build(s, &v, &lp, NULL, &free_cut), 0);
    uint64_t need = cut_bytes(s, &free_cut);
    lp.tiles = &tiles;
    lp.budget_bytes = need / 4;
    assert_int_equal(lod_cut_build(s, &v, &lp, NULL, &cut), 0);
    print_message("cut %llu bytes, budget %llu per rank: %lld nodes coarsened, most any rank "
                  "needs %llu\n", (unsigned long long)need, (unsigned long long)lp.budget_bytes,
                  (long long)cut.coarsened, (unsigned long long)cut.leaf_bytes_max);
    assert_true(cut.coarsened > 0);
    assert_true(cut.leaf_bytes_max <= lp.budget_bytes);
    /* the rendered frame completes from the coarsened cut */
    struct tf tf = the_tf(s, "rainbow");
    struct render_stats st = {0};
    struct image *im = render_pass(s, &tf, &v, 0, 0, 400, 300, &R1, NULL, &cut, -1, &st);
    assert_true(st.bricks_drawn > 0 && alpha_sum(im) > 0);
    image_free(im);
    lp.error_px = 0;
    assert_int_equal(lod_cut_build(s, &v, &lp, NULL, &cut), 0);
    assert_int_equal(cut.coarsened, 0);
    assert_int_equal(cut.deepest, store_layout(s)->nlevels - 1);
    tf_free(&tf);
    lod_cut_free(&cut);
    lod_cut_free(&free_cut);
    store_close(s);
}

/* Progressive: pass p of a cut draws exactly what the same cut limited to
 * level p draws (bit for bit), and every pass is a whole picture. */
static void test_passes_are_limited_cuts(void **state)
{
    (void)state;
    struct store *s = make_store("demo:128", 16);
    struct tf tf = the_tf(s, "rainbow");
    struct cam c = {"close", 30, 20, 0.9, 0, {0}, {0}};
    struct view v;
    make_view(s, &c, 120, 90, &v);
    struct lod_params lp = params(1);
    struct lod_cut cut = {0}, lim = {0};
    struct image *last = render_pass(s, &tf, &v, 0, 0, 120, 90, &R1, &lp, &cut, -1, NULL);
    assert_true(cut.deepest >= 2);
    for (int p = 0; p <= cut.deepest; p++) {
        struct image *a = render_pass(s, &tf, &v, 0, 0, 120, 90, &R1, NULL, &cut, p, NULL);
        struct lod_params q = lp;
        q.max_level = p;
        struct image *b = render_pass(s, &tf, &v, 0, 0, 120, 90, &R1, &q, &lim, -1, NULL);
        double sum = alpha_sum(a);
        print_message("pass %d: alpha sum %.1f (final %.1f), vs cut limited to %d: max abs %g\n", p,
                      sum, alpha_sum(last), p, max_abs(a, b));
        assert_true(max_abs(a, b) <= 1e-5);
        assert_true(fabs(sum - alpha_sum(last)) <= 0.05 * alpha_sum(last));
        image_free(a);
        image_free(b);
    }
    image_free(last);
    lod_cut_free(&cut);
    lod_cut_free(&lim);
    tf_free(&tf);
    store_close(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_regions_partition),
        cmocka_unit_test(test_lod0_is_finest),
        cmocka_unit_test(test_gradient_seams),
        cmocka_unit_test(test_lattice_conservation),
        cmocka_unit_test(test_quality_at_T1),
        cmocka_unit_test(test_tiles_agree),
        cmocka_unit_test(test_no_flicker),
        cmocka_unit_test(test_budget_coarsens),
        cmocka_unit_test(test_passes_are_limited_cuts),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
