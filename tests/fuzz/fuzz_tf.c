/* fuzz_tf - libFuzzer harness for transfer-function JSON (src/tf.c): the
 * input is written as tf.json and read by tf_parse, and parsed in memory by
 * cJSON and tf_parse_json, which must agree.  A TF that parses is
 * evaluated on and between its points and beyond its ends (colour and
 * opacity must lie in [0, 1]), tabled for u8 and u16 stores (entries finite,
 * colours in [0, 1], TF_LMIN <= L <= 0), and rescaled to [0, 1]. */
#include "fuzz_common.h"
#include "bw.h"
#include "tf.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void eval_at(const struct tf *tf, double x)
{
    double rgba[4];
    tf_eval(tf, x, rgba);
    for (int c = 0; c < 4; c++)
        FUZZ_CHECK(rgba[c] >= 0 && rgba[c] <= 1, "tf_eval: a component outside [0, 1]");
}

static void eval_all(const struct tf *tf)
{
    double lo, hi;
    tf_range(tf, &lo, &hi);
    FUZZ_CHECK(lo <= hi, "tf_range: lo > hi");
    eval_at(tf, lo);
    eval_at(tf, hi);
    eval_at(tf, lo - 1);
    eval_at(tf, hi + 1);
    eval_at(tf, 0.5 * lo + 0.5 * hi);
    for (int i = 0; i < tf->n_rgb; i++) {
        eval_at(tf, tf->rgb[i].x);
        if (i + 1 < tf->n_rgb)
            eval_at(tf, 0.5 * tf->rgb[i].x + 0.5 * tf->rgb[i + 1].x);
    }
    for (int i = 0; i < tf->n_alpha; i++) {
        eval_at(tf, tf->alpha[i].x);
        if (i + 1 < tf->n_alpha) {
            eval_at(tf, 0.75 * tf->alpha[i].x + 0.25 * tf->alpha[i + 1].x);
            eval_at(tf, 0.25 * tf->alpha[i].x + 0.75 * tf->alpha[i + 1].x);
        }
    }
}

static void table(const struct tf *tf, enum bw_type type, double lo, double hi)
{
    struct tf_table t;
    if (tf_table_build(tf, type, lo, hi, &t) != 0)
        return;
    FUZZ_CHECK(t.n > 0 && isfinite(t.lo) && isfinite(t.scale) && t.scale > 0,
               "tf_table_build: bad table geometry");
    for (int i = 0; i < 4 * t.n; i++) {
        float v = t.rgbl[i];
        if (i % 4 == 3)
            FUZZ_CHECK(v >= (float)TF_LMIN && v <= 0, "tf table: L outside [TF_LMIN, 0]");
        else
            FUZZ_CHECK(v >= 0 && v <= 1, "tf table: a colour outside [0, 1]");
    }
    tf_table_free(&t);
}

static int same_points(const struct tf *a, const struct tf *b)
{
    return a->space == b->space && a->n_rgb == b->n_rgb &&
           a->n_alpha == b->n_alpha &&
           memcmp(a->rgb, b->rgb, (size_t)a->n_rgb * sizeof *a->rgb) == 0 &&
           memcmp(a->alpha, b->alpha, (size_t)a->n_alpha * sizeof *a->alpha) == 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct tf tf, mem;
    cJSON *root;
    int rc, rc_mem = -1;

    bw_errclear();
    rc = tf_parse(fuzz_write("tf.json", data, size), &tf);
    FUZZ_CHECK(rc == 0 || bw_errmsg()[0] != '\0', "tf_parse failed without a message");
    root = cJSON_ParseWithLength((const char *)data, size);
    if (root) {
        rc_mem = tf_parse_json("fuzz", root, &mem);
        cJSON_Delete(root);
    }
    FUZZ_CHECK((rc == 0) == (rc_mem == 0), "tf_parse and tf_parse_json disagree");
    if (rc != 0)
        return 0;
    FUZZ_CHECK(same_points(&tf, &mem), "tf_parse and tf_parse_json read other points");
    tf_free(&mem);
    FUZZ_CHECK(tf.n_rgb >= 1 && tf.n_alpha >= 1, "a TF without points");
    eval_all(&tf);
    table(&tf, BW_U8, 0, 255);
    table(&tf, BW_U16, 0, 65535);
    table(&tf, BW_U16, -1024, 3071);
    tf_rescale(&tf, 0, 1);
    eval_all(&tf);
    table(&tf, BW_U16, 0, 1);
    tf_free(&tf);
    return 0;
}
