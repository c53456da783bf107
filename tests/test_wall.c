/* test_wall.c - wall presets, JSON walls (px and mm), malformed walls. */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bw.h"
#include "wall.h"

#include "scratch.h"

static void test_presets(void **state)
{
    static const struct {
        const char *name;
        int cols, rows, w, h, mx, my;
        int64_t cw, ch;
    } cases[] = {
        {"desktop", 1, 1, 1920, 1080, 0, 0, 1920, 1080},
        {"2x2", 2, 2, 512, 384, 16, 16, 2 * 512 + 16, 2 * 384 + 16},
        {"lambdatable", 3, 2, 2560, 1600, 0, 0, 7680, 3200},
        {"lambdavision", 11, 5, 1600, 1200, 0, 0, 17600, 6000},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct wall w;
        assert_int_equal(wall_parse(cases[i].name, &w), 0);
        assert_string_equal(w.name, cases[i].name);
        assert_int_equal(w.cols, cases[i].cols);
        assert_int_equal(w.rows, cases[i].rows);
        assert_int_equal(w.tile_w, cases[i].w);
        assert_int_equal(w.tile_h, cases[i].h);
        assert_int_equal(w.mullion_x, cases[i].mx);
        assert_int_equal(w.mullion_y, cases[i].my);
        assert_true(w.view_angle == 0);
        assert_int_equal(wall_canvas_w(&w), cases[i].cw);
        assert_int_equal(wall_canvas_h(&w), cases[i].ch);
    }
}

static void test_tile_origins(void **state)
{
    struct wall w;
    int64_t x, y;
    static const struct { int c, r; int64_t x, y; } two[] = {
        {0, 0, 0, 0}, {1, 0, 528, 0}, {0, 1, 0, 400}, {1, 1, 528, 400}};
    (void)state;
    assert_int_equal(wall_parse("2x2", &w), 0);
    for (size_t i = 0; i < 4; i++) {
        wall_tile_origin(&w, two[i].c, two[i].r, &x, &y);
        assert_int_equal(x, two[i].x);
        assert_int_equal(y, two[i].y);
    }
    /* The last tile ends exactly at the canvas edge. */
    wall_tile_origin(&w, 1, 1, &x, &y);
    assert_int_equal(x + w.tile_w, wall_canvas_w(&w));
    assert_int_equal(y + w.tile_h, wall_canvas_h(&w));

    assert_int_equal(wall_parse("lambdavision", &w), 0);
    wall_tile_origin(&w, 10, 4, &x, &y);
    assert_int_equal(x, 16000);
    assert_int_equal(y, 4800);
    assert_int_equal(x + w.tile_w, wall_canvas_w(&w));
}

static void test_json_px(void **state)
{
    struct wall w;
    const char *p = scratch_write(
        "px.json", "{\"tiles\": [4, 3], \"tile_px\": [1920, 1080],\n"
                   " \"mullion_px\": [60, 45], \"view_angle\": 40.5}\n");
    (void)state;
    assert_int_equal(wall_parse(p, &w), 0);
    assert_string_equal(w.name, p);
    assert_int_equal(w.cols, 4);
    assert_int_equal(w.rows, 3);
    assert_int_equal(w.tile_w, 1920);
    assert_int_equal(w.tile_h, 1080);
    assert_int_equal(w.mullion_x, 60);
    assert_int_equal(w.mullion_y, 45);
    assert_true(w.view_angle == 40.5);
    assert_int_equal(wall_canvas_w(&w), 4 * 1920 + 3 * 60);
    assert_int_equal(wall_canvas_h(&w), 3 * 1080 + 2 * 45);

    /* No mullions at all is a seamless wall. */
    p = scratch_write("nomull.json", "{\"tiles\": [2, 1], \"tile_px\": [10, 20]}");
    assert_int_equal(wall_parse(p, &w), 0);
    assert_int_equal(w.mullion_x, 0);
    assert_int_equal(w.mullion_y, 0);
    assert_true(w.view_angle == 0);
    assert_int_equal(wall_canvas_w(&w), 20);
}

static void test_json_mm_file(void **state)
{
    struct wall w;
    (void)state;
    /* 10.125 mm at 0.25 mm/px is exactly 40.5 px: halves round away from
     * zero; 7.4 mm at 0.25 mm/px is 29.6 px. */
    assert_int_equal(wall_parse("tests/data/wall_mm.json", &w), 0);
    assert_int_equal(w.cols, 3);
    assert_int_equal(w.rows, 2);
    assert_int_equal(w.mullion_x, 41);
    assert_int_equal(w.mullion_y, 30);
    assert_true(w.view_angle == 25);
    assert_int_equal(wall_canvas_w(&w), 3 * 1600 + 2 * 41);
    assert_int_equal(wall_canvas_h(&w), 2 * 1200 + 30);
}

static void test_json_mm_rounding(void **state)
{
    /* mm, tile px, tile mm -> expected px = round(mm * px / tile_mm). */
    static const struct { double mm; int px; double tile_mm; int want; } c[] = {
        {0.0, 1920, 500, 0},    {0.1, 1920, 500, 0},  /* 0.384 px */
        {0.2, 1920, 500, 1},    /* 0.768 px */        {1.3, 1000, 1000, 1},
        {2.5, 100, 100, 3},     /* exact half */      {2.49, 100, 100, 2},
        {15.0, 2560, 641.28, 60}, /* 59.88 px */     {3.0, 1, 1, 3},
    };
    (void)state;
    for (size_t i = 0; i < sizeof c / sizeof c[0]; i++) {
        char text[256];
        struct wall w;
        const char *p;
        snprintf(text, sizeof text,
                 "{\"tiles\": [2, 2], \"tile_px\": [%d, %d], "
                 "\"tile_mm\": [%.17g, %.17g], \"mullion_mm\": [%.17g, 0]}",
                 c[i].px, c[i].px, c[i].tile_mm, c[i].tile_mm, c[i].mm);
        p = scratch_write("mm.json", text);
        assert_int_equal(wall_parse(p, &w), 0);
        assert_int_equal(w.mullion_x, c[i].want);
        assert_int_equal(w.mullion_y, 0);
    }
}

static void test_malformed(void **state)
{
    static const struct {
        const char *text, *want;
        int code;
    } cases[] = {
        {"{\"tiles\": [2, 2], \"tile_px\": [1600, 0]}",
         "field 'tile_px': expected [w, h] of positive integers, got [1600, 0]",
         BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [1600.5, 1200]}",
         "field 'tile_px': expected [w, h] of positive integers, got "
         "[1600.5, 1200]", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [-1600, 1200]}",
         "got [-1600, 1200]", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": \"1600x1200\"}",
         "field 'tile_px': expected [w, h] of positive integers, got "
         "\"1600x1200\"", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [1600]}", "got [1600]", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [1600, 1200, 1]}",
         "got [1600, 1200, 1]", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [3000000000, 1200]}",
         "field 'tile_px': expected [w, h] of positive integers, got "
         "[3000000000, 1200]", BW_EFORMAT},
        {"{\"tiles\": [0, 2], \"tile_px\": [16, 16]}",
         "field 'tiles': expected [cols, rows] of positive integers, got [0, 2]",
         BW_EFORMAT},
        {"{\"tiles\": [2, null], \"tile_px\": [16, 16]}",
         "field 'tiles': expected [cols, rows] of positive integers, got "
         "[2, null]", BW_EFORMAT},
        {"{\"tile_px\": [16, 16]}", "field 'tiles': missing", BW_EFORMAT},
        {"{\"tiles\": [1, 1]}", "field 'tile_px': missing", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullion_px\": [-1, 0]}",
         "field 'mullion_px': expected [mx, my] of non-negative integers, got "
         "[-1, 0]", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullion_px\": [1.5, 0]}",
         "field 'mullion_px'", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullion_mm\": [1, 1]}",
         "field 'mullion_mm': needs 'tile_mm'", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullion_mm\": [1, 1],"
         " \"mullion_px\": [1, 1], \"tile_mm\": [4, 4]}",
         "not both", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullion_mm\": [1, 1],"
         " \"tile_mm\": [0, 4]}",
         "field 'tile_mm': expected [w_mm, h_mm] of positive millimetres, got "
         "[0, 4]", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullion_mm\": [-1, 1],"
         " \"tile_mm\": [4, 4]}",
         "field 'mullion_mm': expected [mx, my] of non-negative millimetres, "
         "got [-1, 1]", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullion_mm\": [1e300, 1],"
         " \"tile_mm\": [1e-300, 4]}", "field 'mullion_mm'", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"view_angle\": 0}",
         "field 'view_angle': expected degrees in (0, 180), got 0", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"view_angle\": 180}",
         "got 180", BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"view_angle\": \"30\"}",
         "field 'view_angle': expected degrees in (0, 180), got \"30\"",
         BW_EFORMAT},
        /* 2,000,000 tiles of 1600 px: 3.2e9 px wide. */
        {"{\"tiles\": [2000000, 1], \"tile_px\": [1600, 1200]}",
         "canvas of 3200000000 x 1200 px", BW_EFORMAT},
        /* Mullions alone can push the canvas over the limit. */
        {"{\"tiles\": [3, 1], \"tile_px\": [1, 1],"
         " \"mullion_px\": [2000000000, 0]}", "exceeds 2147483647 px per axis",
         BW_EFORMAT},
        {"{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"mullions\": [1, 1]}",
         "field 'mullions': unknown field", BW_EFORMAT},
        {"[2, 2]", "expected a JSON object", BW_EFORMAT},
        {"{\"tiles\": [2, 2],\n \"tile_px\": [16 16]}", "not valid JSON (line 2)",
         BW_EFORMAT},
        {"", "not valid JSON", BW_EFORMAT},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct wall w = {.cols = 77};
        const char *p = scratch_write("bad.json", cases[i].text);
        int rc;
        bw_errclear();
        rc = wall_parse(p, &w);
        if (rc != -cases[i].code || !strstr(bw_errmsg(), cases[i].want) ||
            strncmp(bw_errmsg(), p, strlen(p)) != 0 ||
            strchr(bw_errmsg(), '\n'))
            fail_msg("case %zu: rc %d, message '%s', wanted '%s'", i, rc,
                     bw_errmsg(), cases[i].want);
        /* A failed parse leaves the caller's wall alone. */
        assert_int_equal(w.cols, 77);
    }
}

static void test_displays(void **state)
{
    struct wall w;
    int x, y;
    const char *p = scratch_write(
        "disp.json", "{\"tiles\": [3, 2], \"tile_px\": [100, 50], \"mullion_px\": [4, 4],\n"
                     " \"displays\": [{\"tile\": [2, 1], \"host\": \"node3\", "
                     "\"display\": \":0.1\", \"window\": [-20, 7]},\n"
                     "  {\"tile\": [0, 0], \"display\": \"wallhost:12\"},\n"
                     "  {\"tile\": [1, 0], \"host\": \"n1.example.org\"}]}\n");
    (void)state;
    assert_int_equal(wall_parse(p, &w), 0);
    assert_int_equal(w.ndisplays, 3);
    const struct wall_display *d = wall_display_of(&w, 2, 1);
    assert_non_null(d);
    assert_string_equal(d->host, "node3");
    assert_string_equal(d->display, ":0.1");
    assert_true(d->has_window);
    d = wall_display_of(&w, 0, 0);
    assert_string_equal(d->host, "");
    assert_string_equal(d->display, "wallhost:12");
    assert_false(d->has_window);
    assert_string_equal(wall_display_of(&w, 1, 0)->display, "");
    assert_null(wall_display_of(&w, 0, 1));
    /* windows: the entry's position, else column and row times the tile
     * size (no mullions: they are the screens' bezels) */
    static const struct { int c, r, x, y; } pos[] = {
        {2, 1, -20, 7}, {0, 0, 0, 0}, {1, 0, 100, 0}, {0, 1, 0, 50}, {2, 0, 200, 0},
        {1, 1, 100, 50}};
    for (size_t i = 0; i < sizeof pos / sizeof pos[0]; i++) {
        wall_window_pos(&w, pos[i].c, pos[i].r, &x, &y);
        assert_int_equal(x, pos[i].x);
        assert_int_equal(y, pos[i].y);
    }
    wall_free(&w);
    assert_int_equal(w.ndisplays, 0);
    assert_null(w.displays);
    wall_free(&w);   /* twice, and NULL, are fine */
    wall_free(NULL);
    assert_int_equal(wall_parse("2x2", &w), 0);
    assert_int_equal(w.ndisplays, 0);
    wall_window_pos(&w, 1, 1, &x, &y);
    assert_int_equal(x, 512);
    assert_int_equal(y, 384);
}

static void test_displays_malformed(void **state)
{
#define W22 "{\"tiles\": [2, 2], \"tile_px\": [16, 16], \"displays\": "
    static const struct { const char *text, *want; } cases[] = {
        {W22 "{}}", "field 'displays': expected an array"},
        {W22 "[3]}", "field 'displays[0]': expected an object with \"tile\", got 3"},
        {W22 "[{\"host\": \"a\"}]}", "field 'displays[0].tile': missing"},
        {W22 "[{\"tile\": [2, 0]}]}",
         "field 'displays[0].tile': expected [col, row] of a tile of the 2x2 wall, got [2, 0]"},
        {W22 "[{\"tile\": [0, -1]}]}", "field 'displays[0].tile'"},
        {W22 "[{\"tile\": [0.5, 0]}]}", "got [0.5, 0]"},
        {W22 "[{\"tile\": [0, 0]}, {\"tile\": [0, 0]}]}",
         "field 'displays[1].tile': tile [0, 0] already listed as displays[0]"},
        {W22 "[{\"tile\": [0, 0], \"screen\": 1}]}",
         "field 'displays[0].screen': unknown field"},
        {W22 "[{\"tile\": [0, 0], \"host\": 3}]}",
         "field 'displays[0].host': expected a non-empty string"},
        {W22 "[{\"tile\": [0, 0], \"host\": \"\"}]}", "field 'displays[0].host'"},
        {W22 "[{\"tile\": [0, 0], \"host\": \"a b\"}]}", "got \"a b\""},
        {W22 "[{\"tile\": [0, 0], \"display\": \"0.0\"}]}",
         "field 'displays[0].display': expected an X display name [HOST]:N or [HOST]:N.S, "
         "got \"0.0\""},
        {W22 "[{\"tile\": [0, 0], \"display\": \":0.\"}]}", "got \":0.\""},
        {W22 "[{\"tile\": [0, 0], \"display\": \":x\"}]}", "got \":x\""},
        {W22 "[{\"tile\": [0, 0], \"window\": [0, 2000000]}]}",
         "field 'displays[0].window': expected [x, y] of integers within +-1000000"},
        {W22 "[{\"tile\": [0, 0], \"window\": \"0,0\"}]}", "field 'displays[0].window'"},
        {W22 "[{\"tile\": [0, 0]}, {\"tile\": [1, 0]}, {\"tile\": [0, 1]}, "
             "{\"tile\": [1, 1]}, {\"tile\": [1, 1]}]}",
         "field 'displays': 5 entries for 4 tiles"},
    };
#undef W22
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct wall w = {.cols = 77};
        const char *p = scratch_write("baddisp.json", cases[i].text);
        bw_errclear();
        int rc = wall_parse(p, &w);
        if (rc != -BW_EFORMAT || !strstr(bw_errmsg(), cases[i].want) ||
            strncmp(bw_errmsg(), p, strlen(p)) != 0 || strchr(bw_errmsg(), '\n'))
            fail_msg("case %zu: rc %d, message '%s', wanted '%s'", i, rc, bw_errmsg(),
                     cases[i].want);
        assert_int_equal(w.cols, 77);
    }
}

/* The tiles of --display dealt by host: a table of walls, rank hosts and
 * the owners expected. */
static void test_assign(void **state)
{
    static const struct {
        const char *displays;   /* the "displays" array of a 2x2 wall, or NULL */
        int nranks;
        const char *hosts[4];
        int owner[4];           /* tiles c0r0, c1r0, c0r1, c1r1 */
    } cases[] = {
        /* no entries, one host: t mod N */
        {NULL, 1, {"a"}, {0, 0, 0, 0}},
        {NULL, 2, {"a", "a"}, {0, 1, 0, 1}},
        {NULL, 3, {"a", "a", "a"}, {0, 1, 2, 0}},
        /* no entries: every tile on rank 0's host; b's rank gets none */
        {NULL, 3, {"a", "b", "a"}, {0, 2, 0, 2}},
        /* a row per host; the hosts' ranks interleaved */
        {"[{\"tile\": [0, 0], \"host\": \"b\"}, {\"tile\": [1, 0], \"host\": \"b\"},"
         " {\"tile\": [0, 1], \"host\": \"a\"}, {\"tile\": [1, 1], \"host\": \"a\"}]",
         4, {"a", "b", "a", "b"}, {1, 3, 0, 2}},
        /* short names match long ones both ways */
        {"[{\"tile\": [1, 1], \"host\": \"b\"}, {\"tile\": [0, 1], \"host\": "
         "\"a.example.org\"}]", 2, {"a", "b.example.org"}, {0, 0, 0, 1}},
        /* two X displays on one host with two ranks: one display each */
        {"[{\"tile\": [0, 0], \"display\": \":0.0\"}, {\"tile\": [1, 0], \"display\": "
         "\":0.1\"}, {\"tile\": [0, 1], \"display\": \":0.0\"}, {\"tile\": [1, 1], "
         "\"display\": \":0.1\"}]", 2, {"a", "a"}, {0, 1, 0, 1}},
        /* ... with three ranks the first display gets two */
        {"[{\"tile\": [0, 0], \"display\": \":0.0\"}, {\"tile\": [1, 0], \"display\": "
         "\":0.1\"}, {\"tile\": [0, 1], \"display\": \":0.0\"}, {\"tile\": [1, 1], "
         "\"display\": \":0.1\"}]", 3, {"a", "a", "a"}, {0, 1, 2, 1}},
        /* listed without a display (""): $DISPLAY, the unlisted tiles' group */
        {"[{\"tile\": [1, 1], \"display\": \":1\"}, {\"tile\": [0, 0], \"host\": \"a\"}]",
         2, {"a", "a"}, {0, 0, 0, 1}},
    };
    (void)state;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char text[1024];
        struct wall w;
        int owner[4] = {-1, -1, -1, -1};
        snprintf(text, sizeof text, "{\"tiles\": [2, 2], \"tile_px\": [8, 8]%s%s}",
                 cases[i].displays ? ", \"displays\": " : "",
                 cases[i].displays ? cases[i].displays : "");
        assert_int_equal(wall_parse(scratch_write("assign.json", text), &w), 0);
        if (wall_assign_tiles(&w, cases[i].nranks, cases[i].hosts, owner) != 0)
            fail_msg("case %zu: %s", i, bw_errmsg());
        for (int t = 0; t < 4; t++)
            if (owner[t] != cases[i].owner[t])
                fail_msg("case %zu: tile %d to rank %d, expected %d", i, t, owner[t],
                         cases[i].owner[t]);
        wall_free(&w);
    }

    /* refused: a host no rank runs on; more X displays than ranks */
    struct wall w;
    int owner[4];
    const char *two[] = {"a", "a"}, *one[] = {"a"};
    const char *p = scratch_write(
        "assign_bad.json", "{\"tiles\": [2, 2], \"tile_px\": [8, 8], \"displays\": "
                           "[{\"tile\": [0, 1], \"host\": \"node9\"}]}");
    assert_int_equal(wall_parse(p, &w), 0);
    assert_int_equal(wall_assign_tiles(&w, 2, two, owner), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "field 'displays[0].host': no rank runs on host "
                                        "'node9' (the ranks run on a, a)"));
    assert_int_equal(strncmp(bw_errmsg(), p, strlen(p)), 0);
    wall_free(&w);
    p = scratch_write("assign_bad.json",
                      "{\"tiles\": [2, 2], \"tile_px\": [8, 8], \"displays\": "
                      "[{\"tile\": [0, 1], \"display\": \":3\"}]}");
    assert_int_equal(wall_parse(p, &w), 0);
    assert_int_equal(wall_assign_tiles(&w, 1, one, owner), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "host 'a' drives 2 X displays but runs 1 rank(s)"));
    assert_int_equal(wall_assign_tiles(&w, 2, two, owner), 0);
    assert_int_equal(owner[2], 1);
    assert_int_equal(owner[0] + owner[1] + owner[3], 0);
    wall_free(&w);
}

static void test_not_preset_nor_file(void **state)
{
    struct wall w;
    (void)state;
    assert_int_equal(wall_parse("foo-no-such-wall", &w), -BW_EARG);
    assert_string_equal(bw_errmsg(),
                        "wall 'foo-no-such-wall': not a preset (desktop, 2x2, "
                        "lambdatable, lambdavision) and cannot open file: No "
                        "such file or directory");
    assert_int_equal(wall_parse("", &w), -BW_EARG);
    /* A directory opens but cannot be read as a file. */
    assert_true(wall_parse(scratch, &w) < 0);
    assert_non_null(strstr(bw_errmsg(), scratch));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_presets),
        cmocka_unit_test(test_tile_origins),
        cmocka_unit_test(test_json_px),
        cmocka_unit_test(test_json_mm_file),
        cmocka_unit_test(test_json_mm_rounding),
        cmocka_unit_test(test_malformed),
        cmocka_unit_test(test_not_preset_nor_file),
        cmocka_unit_test(test_displays),
        cmocka_unit_test(test_displays_malformed),
        cmocka_unit_test(test_assign),
    };
    return cmocka_run_group_tests(tests, scratch_setup, scratch_teardown);
}
