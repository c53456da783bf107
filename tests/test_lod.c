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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_regions_partition),
        cmocka_unit_test(test_lod0_is_finest),
        cmocka_unit_test(test_gradient_seams),
        cmocka_unit_test(test_lattice_conservation),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
