/* test_control.c - the live-steering protocol: every command's values, a
 * table of malformed lines, canonical encode/decode, answers, and the fd
 * and TCP line sources (every wait bounded; alarm() backs them up). */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <arpa/inet.h>
#include <cjson/cJSON.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "bw.h"
#include "control.h"

static int parse(const char *line, struct control_cmd *c, char *err,
                 size_t n)
{
    return control_parse(line, strlen(line), c, err, n);
}

/* Parses a line that must be valid. */
static void parse_ok(const char *line, struct control_cmd *c)
{
    char err[1024];
    int rc = parse(line, c, err, sizeof err);
    if (rc != 0)
        fail_msg("'%.200s' rejected: %s", line, err);
}

static void sleep_ms(int ms)
{
    struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
    nanosleep(&ts, NULL);
}

/* ---- values ---- */

static void test_camera_orbit_view(void **state)
{
    struct control_cmd c;
    (void)state;
    parse_ok("{\"camera\":{\"position\":[1,2,3.5],\"focal_point\":[0,0,-1],"
             "\"view_up\":[0,0,1],\"view_angle\":40}}", &c);
    assert_int_equal(c.kind, CONTROL_CAMERA);
    assert_int_equal(c.camera.orbit, 0);
    assert_true(c.camera.position[0] == 1 && c.camera.position[1] == 2 &&
                c.camera.position[2] == 3.5);
    assert_true(c.camera.focal_point[0] == 0 &&
                c.camera.focal_point[2] == -1);
    assert_true(c.camera.view_up[2] == 1 && c.camera.view_angle == 40);
    control_cmd_free(&c);

    parse_ok(" {\t\"camera\" : {\"view_up\":[0,1,0],\"position\":[0,0,5],"
             "\"focal_point\":[0,0,0]} } ", &c);
    assert_int_equal(c.kind, CONTROL_CAMERA);
    assert_true(c.camera.view_angle == 0 && c.camera.view_up[1] == 1 &&
                c.camera.position[2] == 5);

    parse_ok("{\"orbit\":{\"azimuth\":5,\"elevation\":-2.5}}", &c);
    assert_int_equal(c.kind, CONTROL_ORBIT);
    assert_true(c.orbit.azimuth == 5 && c.orbit.elevation == -2.5);
    parse_ok("{\"orbit\":{\"elevation\":3600}}", &c);
    assert_true(c.orbit.azimuth == 0 && c.orbit.elevation == 3600);
    parse_ok("{\"orbit\":{\"azimuth\":-3600}}", &c);
    assert_true(c.orbit.azimuth == -3600 && c.orbit.elevation == 0);

    parse_ok("{\"zoom\":1.2}", &c);
    assert_int_equal(c.kind, CONTROL_ZOOM);
    assert_true(c.zoom == 1.2);
    parse_ok("{\"zoom\":1e-3}", &c);
    assert_true(c.zoom == 1e-3);
    parse_ok("{\"zoom\":1000}", &c);
    assert_true(c.zoom == 1000);

    parse_ok("{\"pan\":[3.5,-4]}", &c);
    assert_int_equal(c.kind, CONTROL_PAN);
    assert_true(c.pan[0] == 3.5 && c.pan[1] == -4);
    parse_ok("{\"pan\":[1e7,-1e7]}", &c);
    assert_true(c.pan[0] == 1e7 && c.pan[1] == -1e7);

    parse_ok("{\"sampling\":2}", &c);
    assert_int_equal(c.kind, CONTROL_SAMPLING);
    assert_true(c.sampling == 2);
    parse_ok("{\"lod_error\":0}", &c);
    assert_int_equal(c.kind, CONTROL_LOD_ERROR);
    assert_true(c.lod_error == 0);
    parse_ok("{\"lod_error\":1000}", &c);
    assert_true(c.lod_error == 1000);
    parse_ok("{\"stats\":true}", &c);
    assert_int_equal(c.kind, CONTROL_STATS);
    parse_ok("{\"quit\":true}", &c);
    assert_int_equal(c.kind, CONTROL_QUIT);
}

static void test_tf(void **state)
{
    struct control_cmd c;
    (void)state;
    /* The array ParaView exports, with the keys it writes that the TF
     * parser ignores. */
    parse_ok("{\"tf\":[{\"ColorSpace\":\"Lab\",\"Creator\":\"Me\","
             "\"Name\":\"bone\",\"NanColor\":[1,1,0],"
             "\"RGBPoints\":[0,0,0,0, 0.5,1,0.5,0.25, 1,1,1,1],"
             "\"Points\":[0,0,0.5,0, 1,0.8,0.4,0.1]}]}", &c);
    assert_int_equal(c.kind, CONTROL_TF);
    assert_string_equal(c.tf.name, "bone");
    assert_int_equal(c.tf.space, TF_LAB);
    assert_int_equal(c.tf.n_rgb, 3);
    assert_int_equal(c.tf.n_alpha, 2);
    assert_true(c.tf.rgb[1].x == 0.5 && c.tf.rgb[1].r == 1 &&
                c.tf.rgb[1].g == 0.5 && c.tf.rgb[1].b == 0.25);
    assert_true(c.tf.alpha[1].x == 1 && c.tf.alpha[1].a == 0.8 &&
                c.tf.alpha[1].mid == 0.4 && c.tf.alpha[1].sharp == 0.1);
    control_cmd_free(&c);
    assert_null(c.tf.rgb);

    /* The object alone; no Points: a ramp over the RGB range; no Name. */
    parse_ok("{\"tf\":{\"RGBPoints\":[10,0,0,0, 20,1,1,1]}}", &c);
    assert_int_equal(c.tf.space, TF_RGB);
    assert_string_equal(c.tf.name, "tf");
    assert_int_equal(c.tf.n_alpha, 2);
    assert_true(c.tf.alpha[0].x == 10 && c.tf.alpha[0].a == 0 &&
                c.tf.alpha[1].x == 20 && c.tf.alpha[1].a == 1);
    control_cmd_free(&c);
}

static void test_names_and_paths(void **state)
{
    struct control_cmd c;
    char line[8192], name[CONTROL_MAX_SNAPSHOT + 1];
    (void)state;
    parse_ok("{\"snapshot\":\"frame_001.v2-A\"}", &c);
    assert_int_equal(c.kind, CONTROL_SNAPSHOT);
    assert_string_equal(c.snapshot, "frame_001.v2-A");
    memset(name, 'z', CONTROL_MAX_SNAPSHOT);
    name[CONTROL_MAX_SNAPSHOT] = '\0';
    snprintf(line, sizeof line, "{\"snapshot\":\"%s\"}", name);
    parse_ok(line, &c);
    assert_string_equal(c.snapshot, name);

    parse_ok("{\"record\":\"/tmp/out dir/r\\u00fc\\\"n.mp4\"}", &c);
    assert_int_equal(c.kind, CONTROL_RECORD);
    assert_string_equal(c.record, "/tmp/out dir/r\xc3\xbc\"n.mp4");
    control_cmd_free(&c);
    assert_int_equal(c.kind, 0);
    parse_ok("{\"record\":\"/tmp/\xe2\x82\xac\xf0\x9f\x98\x80\"}", &c);
    assert_string_equal(c.record, "/tmp/\xe2\x82\xac\xf0\x9f\x98\x80");
    control_cmd_free(&c);
    parse_ok("{\"record\":null}", &c);
    assert_int_equal(c.kind, CONTROL_RECORD);
    assert_null(c.record);
    control_cmd_free(&c);

    /* A path of exactly the limit. */
    memcpy(line, "{\"record\":\"", 11);
    memset(line + 11, 'p', CONTROL_MAX_PATH);
    memcpy(line + 11 + CONTROL_MAX_PATH, "\"}", 3);
    parse_ok(line, &c);
    assert_int_equal(strlen(c.record), CONTROL_MAX_PATH);
    control_cmd_free(&c);
}

static void test_clip(void **state)
{
    struct control_cmd c;
    (void)state;
    parse_ok("{\"clip\":{\"box\":[0,1,2,3,4,5]}}", &c);
    assert_int_equal(c.kind, CONTROL_CLIP);
    assert_true(c.clip.set_box && c.clip.box_on && !c.clip.set_planes);
    for (int i = 0; i < 6; i++)
        assert_true(c.clip.box[i] == i);
    parse_ok("{\"clip\":{\"box\":null}}", &c);
    assert_true(c.clip.set_box && !c.clip.box_on && !c.clip.set_planes);
    parse_ok("{\"clip\":{\"planes\":[[1,0,0,-2],[0,0,-1,7.5]]}}", &c);
    assert_true(!c.clip.set_box && c.clip.set_planes);
    assert_int_equal(c.clip.n_planes, 2);
    assert_true(c.clip.planes[0][0] == 1 && c.clip.planes[0][3] == -2 &&
                c.clip.planes[1][2] == -1 && c.clip.planes[1][3] == 7.5);
    parse_ok("{\"clip\":{\"planes\":[],\"box\":[1,1,1,1,1,1]}}", &c);
    assert_true(c.clip.set_box && c.clip.box_on && c.clip.set_planes &&
                c.clip.n_planes == 0);
    parse_ok("{\"clip\":{\"planes\":null}}", &c);
    assert_true(c.clip.set_planes && c.clip.n_planes == 0);
    parse_ok("{\"clip\":{\"planes\":[[1,0,0,0],[1,0,0,0],[1,0,0,0],"
             "[1,0,0,0],[1,0,0,0],[0,1e-300,0,1]]}}", &c);
    assert_int_equal(c.clip.n_planes, 6);
    assert_true(c.clip.planes[5][1] == 1e-300);
}

/* ---- malformed lines ---- */

struct bad_line {
    const char *line;
    const char *want1, *want2; /* substrings the message must hold */
};

static const struct bad_line bad_lines[] = {
    {"{\"zoom\":", "not valid JSON", "zoom"},
    {"zoom 2", "not valid JSON", "zoom 2"},
    {"{\"zoom\":2} x", "text after the object", "x"},
    {"{\"zoom\":2}{\"zoom\":3}", "text after the object", "zoom"},
    {"{\"zoom\":0x10}", "not valid JSON", "zoom"},
    {"[1,2]", "object", "[1, 2]"},
    {"\"zoom\"", "object", "zoom"},
    {"{}", "command", "{}"},
    {"{\"bogus\":1}", "'bogus'", "unknown command"},
    {"{\"Zoom\":1}", "'Zoom'", "unknown"},
    {"{\"zoom\":2,\"pan\":[1,2]}", "'zoom'", "'pan'"},
    {"{\"zoom\":2,\"bogus\":1}", "'bogus'", "unknown"},
    {"{\"zoom\":1,\"zoom\":2}", "'zoom'", "twice"},
    {"{\"zoom\":\"2\"}", "'zoom'", "\"2\""},
    {"{\"zoom\":true}", "'zoom'", "true"},
    {"{\"zoom\":null}", "'zoom'", "null"},
    {"{\"zoom\":nan}", "not valid JSON", "zoom"},
    {"{\"zoom\":NaN}", "not valid JSON", "zoom"},
    {"{\"zoom\":Infinity}", "not valid JSON", "zoom"},
    {"{\"zoom\":-inf}", "not valid JSON", "zoom"},
    {"{\"zoom\":1e400}", "'zoom'", "inf"},
    {"{\"zoom\":0}", "'zoom'", "got 0"},
    {"{\"zoom\":1001}", "'zoom'", "1001"},
    {"{\"zoom\":-1.5}", "'zoom'", "-1.5"},
    {"{\"sampling\":0}", "'sampling'", "got 0"},
    {"{\"sampling\":1e300}", "'sampling'", "1e+300"},
    {"{\"lod_error\":-1}", "'lod_error'", "-1"},
    {"{\"lod_error\":[1]}", "'lod_error'", "[1]"},
    {"{\"orbit\":{}}", "'orbit'", "{}"},
    {"{\"orbit\":5}", "'orbit'", "5"},
    {"{\"orbit\":{\"azimuth\":3601}}", "'azimuth'", "3601"},
    {"{\"orbit\":{\"elevation\":-1e400}}", "'elevation'", "-inf"},
    {"{\"orbit\":{\"azimuth\":1,\"roll\":2}}", "'roll'", "unknown"},
    {"{\"orbit\":{\"azimuth\":1,\"azimuth\":2}}", "'azimuth'", "twice"},
    {"{\"orbit\":{\"azimuth\":\"5\"}}", "'azimuth'", "\"5\""},
    {"{\"pan\":[1]}", "'pan'", "[1]"},
    {"{\"pan\":[1,2,3]}", "'pan'", "[1, 2, 3]"},
    {"{\"pan\":[1,\"2\"]}", "'pan'", "\"2\""},
    {"{\"pan\":[1e8,0]}", "'pan'", "100000000"},
    {"{\"pan\":[1e400,0]}", "'pan'", "inf"},
    {"{\"pan\":{\"x\":1}}", "'pan'", "{...}"},
    {"{\"camera\":{\"position\":[0,0,0],\"focal_point\":[0,0,0],"
     "\"view_up\":[0,0,1]}}", "'focal_point'", "zero length"},
    {"{\"camera\":{\"position\":[0,0,5],\"focal_point\":[0,0,0],"
     "\"view_up\":[0,0,2]}}", "'view_up'", "parallel"},
    {"{\"camera\":{\"position\":[0,0,5],\"focal_point\":[0,0,0]}}",
     "'view_up'", "missing"},
    {"{\"camera\":{\"position\":[0,0,5],\"focal_point\":[0,0,0],"
     "\"view_up\":[0,1,0],\"roll\":3}}", "'roll'", "unknown"},
    {"{\"camera\":{\"position\":[0,5],\"focal_point\":[0,0,0],"
     "\"view_up\":[0,1,0]}}", "'position'", "[0, 5]"},
    {"{\"camera\":{\"position\":[0,0,5],\"focal_point\":[0,0,0],"
     "\"view_up\":[0,1,0],\"view_angle\":180}}", "'view_angle'", "180"},
    {"{\"camera\":{\"position\":[0,0,1e16],\"focal_point\":[0,0,0],"
     "\"view_up\":[0,1,0]}}", "'position'", "1e+16"},
    {"{\"camera\":{\"position\":[0,0,1e400],\"focal_point\":[0,0,0],"
     "\"view_up\":[0,1,0]}}", "'position'", "inf"},
    {"{\"camera\":{\"position\":[0,0,5],\"position\":[0,0,6],"
     "\"focal_point\":[0,0,0],\"view_up\":[0,1,0]}}", "'position'", "twice"},
    {"{\"camera\":[1,2,3]}", "camera", "[1, 2, 3]"},
    {"{\"tf\":{\"RGBPoints\":[0,1,1]}}", "'RGBPoints'", "length 3"},
    {"{\"tf\":{\"RGBPoints\":[0,2,0,0]}}", "'RGBPoints'", "2"},
    {"{\"tf\":{\"RGBPoints\":[0,0,0,0],\"Points\":[0,0.5,0.5,1e400]}}",
     "'Points'", "inf"},
    {"{\"tf\":{\"Points\":[0,0,0.5,0]}}", "'RGBPoints'", "missing"},
    {"{\"tf\":[]}", "'tf'", "0 elements"},
    {"{\"tf\":[{\"RGBPoints\":[0,0,0,0]},{\"RGBPoints\":[0,0,0,0]}]}",
     "'tf'", "2 elements"},
    {"{\"tf\":\"grey\"}", "tf", "\"grey\""},
    {"{\"tf\":{\"RGBPoints\":[1,0,0,0, 0,1,1,1]}}", "'RGBPoints'",
     "decrease"},
    {"{\"snapshot\":\"\"}", "'snapshot'", "0 bytes"},
    {"{\"snapshot\":\".hidden\"}", "'snapshot'", "'.'"},
    {"{\"snapshot\":\"a/b\"}", "'snapshot'", "0x2f"},
    {"{\"snapshot\":\"a b\"}", "'snapshot'", "0x20"},
    {"{\"snapshot\":\"r\\u00e9\"}", "'snapshot'", "0xc3"},
    {"{\"snapshot\":5}", "'snapshot'", "5"},
    {"{\"snapshot\":null}", "'snapshot'", "null"},
    {"{\"record\":\"\"}", "'record'", "0 bytes"},
    {"{\"record\":\"a\\u0001b\"}", "'record'", "0x01"},
    {"{\"record\":\"a\\nb\"}", "'record'", "0x0a"},
    {"{\"record\":\"a\\u007fb\"}", "'record'", "0x7f"},
    {"{\"record\":true}", "'record'", "true"},
    {"{\"stats\":false}", "'stats'", "false"},
    {"{\"stats\":1}", "'stats'", "1"},
    {"{\"quit\":\"yes\"}", "'quit'", "\"yes\""},
    {"{\"quit\":null}", "'quit'", "null"},
    {"{\"clip\":{}}", "'clip'", "{}"},
    {"{\"clip\":{\"box\":[0,0,0,1,1]}}", "'box'", "[0, 0, 0, 1, 1]"},
    {"{\"clip\":{\"box\":[0,2,0,1,1,1]}}", "'box'", "y0 2"},
    {"{\"clip\":{\"box\":[0,0,0,1,1,1e400]}}", "'box'", "inf"},
    {"{\"clip\":{\"box\":\"all\"}}", "'box'", "\"all\""},
    {"{\"clip\":{\"planes\":[[1,0,0,0],[1,0,0,0],[1,0,0,0],[1,0,0,0],"
     "[1,0,0,0],[1,0,0,0],[1,0,0,0]]}}", "'planes'", "at most 6"},
    {"{\"clip\":{\"planes\":[[1,0,0,0],[0,0,0,1]]}}", "'planes' element 1",
     "zero"},
    {"{\"clip\":{\"planes\":[[1,0,0]]}}", "'planes' element 0", "[1, 0, 0]"},
    {"{\"clip\":{\"planes\":[1,0,0,0]}}", "'planes' element 0", "got 1"},
    {"{\"clip\":{\"sphere\":[0,0,0,1]}}", "'sphere'", "unknown"},
    {"{\"snapshot\":\"a\\u0000b\"}", "byte 14", "after '{\"snapshot\":\"a'"},
    {"{\"snapshot\":\"\xff\"}", "byte 13: 0xff is not valid UTF-8", "snapshot"},
    /* An overlong '/', a surrogate, past U+10FFFF, a cut sequence. */
    {"{\"snapshot\":\"\xc0\xaf\"}", "byte 13: 0xc0", "snapshot"},
    {"{\"snapshot\":\"\xed\xa0\x80\"}", "byte 13: 0xed", "snapshot"},
    {"{\"snapshot\":\"\xf4\x90\x80\x80\"}", "byte 13: 0xf4", "snapshot"},
    {"{\"snapshot\":\"\xe2\x82\"}", "byte 13: 0xe2", "snapshot"},
    {"\x01\x02\x03", "byte 0", "0x01"},
    {"{\"zoom\":2}\r", "byte 10: control character 0x0d", NULL},
    {"{\"zoom\":\n2}", "byte 8: control character 0x0a", "zoom"},
};

static void check_bad(const char *line, size_t len, const char *want1,
                      const char *want2)
{
    struct control_cmd c;
    char err[1024];
    int rc;
    memset(&c, 0x5a, sizeof c);
    rc = control_parse(line, len, &c, err, sizeof err);
    if (rc >= 0)
        fail_msg("'%.200s' accepted", line);
    if (!err[0] || (want1 && !strstr(err, want1)) ||
        (want2 && !strstr(err, want2)))
        fail_msg("'%.200s': message '%s' lacks '%s' / '%s'", line, err,
                 want1 ? want1 : "", want2 ? want2 : "");
    /* The message is also the recorded one, and *out was zeroed. */
    assert_string_equal(err, bw_errmsg());
    assert_int_equal(c.kind, 0);
}

static void test_malformed_table(void **state)
{
    (void)state;
    for (size_t i = 0; i < sizeof bad_lines / sizeof bad_lines[0]; i++)
        check_bad(bad_lines[i].line, strlen(bad_lines[i].line),
                  bad_lines[i].want1, bad_lines[i].want2);
}

static void test_malformed_big(void **state)
{
    size_t big = 1 << 20, n;
    char *s = malloc((size_t)CONTROL_MAX_LINE + 2), name[260];
    uint64_t r = 0x9E3779B97F4A7C15ull;
    struct control_cmd c;
    char err[256];
    (void)state;
    assert_non_null(s);

    /* Embedded NUL, which a strlen-based reader would never see. */
    check_bad("{\"zoom\":2}\0{\"zoom\":3}", 21, "byte 10: embedded NUL",
              "after '{\"zoom\":2}'");
    check_bad("{\"record\":\"a\0b\"}", 16, "byte 12: embedded NUL", "record");
    check_bad("", 0, "empty", NULL);
    check_bad(NULL, 0, "empty", NULL);

    /* 1 MB of garbage bytes, of letters, of '['. */
    for (size_t i = 0; i < big; i++) {
        r ^= r << 13;
        r ^= r >> 7;
        r ^= r << 17;
        s[i] = (char)(r >> 56);
    }
    check_bad(s, big, "byte", NULL);
    memset(s, 'a', big);
    check_bad(s, big, "not valid JSON at byte 0", "aaaa");
    memset(s, '[', big);
    check_bad(s, big, "byte", "values");
    /* Deep but short nesting inside a command: cJSON's depth limit. */
    n = (size_t)sprintf(s, "{\"zoom\":");
    for (int i = 0; i < 2000; i++)
        s[n++] = '[';
    s[n] = '\0';
    check_bad(s, n, "not valid JSON", "[[[");
    /* More values than the parser may hold. */
    n = (size_t)sprintf(s, "{\"pan\":[");
    for (int i = 0; i < CONTROL_MAX_VALUES + 10; i++) {
        s[n++] = '0';
        s[n++] = ',';
    }
    memcpy(s + n, "0]}", 4);
    n += 3;
    check_bad(s, n, "values", NULL);
    /* Over the line limit, and a snapshot name one byte too long. */
    memset(s, ' ', (size_t)CONTROL_MAX_LINE + 1);
    check_bad(s, (size_t)CONTROL_MAX_LINE + 1, "longer", "16777216");
    memset(name, 'n', 201);
    name[201] = '\0';
    snprintf(s, 512, "{\"snapshot\":\"%s\"}", name);
    check_bad(s, strlen(s), "'snapshot'", "201 bytes");
    /* A path one byte too long. */
    memcpy(s, "{\"record\":\"", 11);
    memset(s + 11, 'p', CONTROL_MAX_PATH + 1);
    memcpy(s + 12 + CONTROL_MAX_PATH, "\"}", 3);
    check_bad(s, strlen(s), "'record'", "4097 bytes");

    /* At the limit exactly: a command padded with spaces is accepted. */
    memset(s, ' ', CONTROL_MAX_LINE);
    memcpy(s, "{\"zoom\":2}", 10);
    assert_int_equal(control_parse(s, CONTROL_MAX_LINE, &c, err, sizeof err),
                     0);
    assert_true(c.kind == CONTROL_ZOOM && c.zoom == 2);
    /* A tiny error buffer: cut, NUL-terminated, no overrun. */
    memset(err, 'X', sizeof err);
    assert_true(control_parse("{\"zoom\":0}", 10, &c, err, 8) < 0);
    assert_int_equal(strlen(err), 7);
    assert_int_equal(err[8], 'X');
    free(s);
}

/* ---- encode / decode ---- */

static int cmd_equal(const struct control_cmd *a, const struct control_cmd *b)
{
    if (a->kind != b->kind)
        return 0;
    switch (a->kind) {
    case CONTROL_CAMERA:
        for (int i = 0; i < 3; i++)
            if (a->camera.position[i] != b->camera.position[i] ||
                a->camera.focal_point[i] != b->camera.focal_point[i] ||
                a->camera.view_up[i] != b->camera.view_up[i])
                return 0;
        return a->camera.orbit == b->camera.orbit &&
               a->camera.view_angle == b->camera.view_angle;
    case CONTROL_ORBIT:
        return a->orbit.azimuth == b->orbit.azimuth &&
               a->orbit.elevation == b->orbit.elevation;
    case CONTROL_ZOOM: return a->zoom == b->zoom;
    case CONTROL_PAN: return a->pan[0] == b->pan[0] && a->pan[1] == b->pan[1];
    case CONTROL_SAMPLING: return a->sampling == b->sampling;
    case CONTROL_LOD_ERROR: return a->lod_error == b->lod_error;
    case CONTROL_SNAPSHOT: return strcmp(a->snapshot, b->snapshot) == 0;
    case CONTROL_RECORD:
        return (!a->record && !b->record) ||
               (a->record && b->record && strcmp(a->record, b->record) == 0);
    case CONTROL_STATS:
    case CONTROL_QUIT:
        return 1;
    case CONTROL_TF:
        if (strcmp(a->tf.name, b->tf.name) != 0 || a->tf.space != b->tf.space ||
            a->tf.n_rgb != b->tf.n_rgb || a->tf.n_alpha != b->tf.n_alpha ||
            a->tf.is_preset != b->tf.is_preset)
            return 0;
        for (int i = 0; i < a->tf.n_rgb; i++)
            if (a->tf.rgb[i].x != b->tf.rgb[i].x ||
                a->tf.rgb[i].r != b->tf.rgb[i].r ||
                a->tf.rgb[i].g != b->tf.rgb[i].g ||
                a->tf.rgb[i].b != b->tf.rgb[i].b)
                return 0;
        for (int i = 0; i < a->tf.n_alpha; i++)
            if (a->tf.alpha[i].x != b->tf.alpha[i].x ||
                a->tf.alpha[i].a != b->tf.alpha[i].a ||
                a->tf.alpha[i].mid != b->tf.alpha[i].mid ||
                a->tf.alpha[i].sharp != b->tf.alpha[i].sharp)
                return 0;
        return 1;
    case CONTROL_CLIP:
        if (a->clip.set_box != b->clip.set_box ||
            a->clip.box_on != b->clip.box_on ||
            a->clip.set_planes != b->clip.set_planes ||
            a->clip.n_planes != b->clip.n_planes)
            return 0;
        for (int i = 0; a->clip.box_on && i < 6; i++)
            if (a->clip.box[i] != b->clip.box[i])
                return 0;
        for (int p = 0; p < a->clip.n_planes; p++)
            for (int i = 0; i < 4; i++)
                if (a->clip.planes[p][i] != b->clip.planes[p][i])
                    return 0;
        return 1;
    }
    return 0;
}

/* parse -> encode -> decode gives an equal command, and the canonical
 * text is a fixed point. */
static void round_trip(const char *line)
{
    struct control_cmd a, b, c2;
    char *enc = NULL, *enc2 = NULL, err[1024];
    size_t len, len2;
    parse_ok(line, &a);
    assert_int_equal(control_cmd_encode(&a, &enc, &len), 0);
    assert_int_equal(strlen(enc), len);
    assert_null(memchr(enc, '\n', len));
    if (control_cmd_decode(enc, len, &b, err, sizeof err) != 0)
        fail_msg("'%.200s' encoded as '%.200s', which decodes to: %s", line,
                 enc, err);
    if (!cmd_equal(&a, &b))
        fail_msg("'%.200s' encoded as '%.200s' decodes to another command",
                 line, enc);
    assert_int_equal(control_cmd_encode(&b, &enc2, &len2), 0);
    assert_int_equal(len, len2);
    assert_memory_equal(enc, enc2, len);
    /* And the text is JSON any parser reads. */
    assert_int_equal(control_parse(enc, len, &c2, err, sizeof err), 0);
    control_cmd_free(&c2);
    control_cmd_free(&a);
    control_cmd_free(&b);
    free(enc);
    free(enc2);
}

static void test_round_trip(void **state)
{
    static const char *const lines[] = {
        "{\"camera\":{\"position\":[0.1,-2e-7,3.3333333333333335],"
        "\"focal_point\":[1e15,0,-1e-300],\"view_up\":[0,0,1],"
        "\"view_angle\":29.999999999999996}}",
        "{\"camera\":{\"position\":[1,2,3],\"focal_point\":[0,0,0],"
        "\"view_up\":[0,1,0],\"name\":\"ignored\"}}",
        "{\"orbit\":{\"azimuth\":0.30000000000000004}}",
        "{\"orbit\":{\"elevation\":-90,\"azimuth\":-3600}}",
        "{\"zoom\":1.2}", "{\"zoom\":0.001}",
        "{\"pan\":[-0.1,9999999.999999998]}",
        "{\"sampling\":0.7071067811865476}", "{\"lod_error\":0}",
        "{\"snapshot\":\"a.b_c-D9\"}",
        "{\"record\":\"/tmp/\\\"q\\\"\\\\back/slash\\u00fc\xe2\x82\xac\"}",
        "{\"record\":null}", "{\"stats\":true}", "{\"quit\":true}",
        "{\"clip\":{\"box\":[0.1,0.2,0.3,1.1,1.2,1.3]}}",
        "{\"clip\":{\"box\":null,\"planes\":[[0.6,0.8,0,-1e-9]]}}",
        "{\"clip\":{\"planes\":[]}}",
        "{\"tf\":[{\"Name\":\"q\\\"uote\",\"ColorSpace\":\"Diverging\","
        "\"RGBPoints\":[-1024,0.1,0.2,0.3, 3071.5,0.9,0.8,0.7],"
        "\"Points\":[-1024,0,0.5,0, 0.1,0.3333333333333333,0.5,0.25,"
        " 3071.5,1,0.5,0]}]}",
        "{\"tf\":{\"ColorSpace\":\"HSV\",\"RGBPoints\":[0,0,0,0,1,1,1,1]}}",
    };
    char *s;
    size_t n;
    (void)state;
    for (size_t i = 0; i < sizeof lines / sizeof lines[0]; i++)
        round_trip(lines[i]);

    /* A big TF of awkward numbers, and a Name that tf.name cuts inside a
     * multi-byte character (the canonical text stays UTF-8). */
    s = malloc(1 << 20);
    assert_non_null(s);
    n = (size_t)sprintf(s, "{\"tf\":{\"Name\":\"");
    for (int i = 0; i < 126; i++)
        s[n++] = 'n';
    n += (size_t)sprintf(s + n, "\xe2\x82\xac\xe2\x82\xac\",\"RGBPoints\":[");
    for (int i = 0; i < 5000; i++)
        n += (size_t)sprintf(s + n, "%s%.17g,%.17g,0.1,%.17g", i ? "," : "",
                             i / 7.0, fmod(i * 0.61803398874989485, 1.0),
                             1.0 / (i + 3));
    n += (size_t)sprintf(s + n, "]}}");
    round_trip(s);
    {
        struct control_cmd c;
        parse_ok(s, &c);
        assert_int_equal(strlen(c.tf.name), 126);
        assert_int_equal(c.tf.n_rgb, 5000);
        assert_true(c.tf.rgb[4999].x == 4999 / 7.0);
        control_cmd_free(&c);
    }
    free(s);
}

static void test_encode_bad_kind(void **state)
{
    struct control_cmd c;
    char *buf = (char *)&c;
    size_t len = 7;
    (void)state;
    memset(&c, 0, sizeof c);
    c.kind = (enum control_kind)99;
    assert_int_equal(control_cmd_encode(&c, &buf, &len), -BW_EARG);
    assert_null(buf);
    assert_int_equal(len, 0);
    control_cmd_free(NULL);
}

/* ---- answers ---- */

static void test_answers(void **state)
{
    char buf[CONTROL_ANSWER_MAX], small[40], msg[4000];
    cJSON *j;
    (void)state;
    assert_int_equal(control_answer_ok(buf, sizeof buf), 0);
    assert_string_equal(buf, "{\"ok\":true}\n");
    assert_int_equal(control_answer_ok(buf, 12), -BW_ERANGE);
    assert_int_equal(control_answer_ok(buf, 13), 0);

    assert_int_equal(control_answer_error("field 'x': \"q\" \\ \n\t\x01 "
                                          "\xc3\xbc \xff!", buf, sizeof buf),
                     0);
    assert_string_equal(buf, "{\"error\":\"field 'x': \\\"q\\\" \\\\ \\n\\t"
                             "\\u0001 \xc3\xbc \\ufffd!\"}\n");
    j = cJSON_Parse(buf);
    assert_non_null(j);
    assert_string_equal(cJSON_GetObjectItem(j, "error")->valuestring,
                        "field 'x': \"q\" \\ \n\t\x01 \xc3\xbc \xef\xbf\xbd!");
    cJSON_Delete(j);

    /* Too long: cut with "...", still one valid line, within the buffer. */
    memset(msg, '"', sizeof msg - 1);
    msg[sizeof msg - 1] = '\0';
    for (size_t n = 14; n <= sizeof small; n++) {
        memset(small, 'X', sizeof small);
        assert_int_equal(control_answer_error(msg, small, n), 0);
        assert_true(strlen(small) < n);
        assert_int_equal(small[strlen(small) - 1], '\n');
        j = cJSON_Parse(small);
        if (!j)
            fail_msg("n = %zu: '%s' is not JSON", n, small);
        cJSON_Delete(j);
    }
    assert_non_null(strstr(small, "...\"}\n"));
    assert_int_equal(control_answer_error("abc", small, 13), -BW_ERANGE);
    assert_int_equal(control_answer_error("", small, 14), 0);
    assert_string_equal(small, "{\"error\":\"\"}\n");
    /* Any parse message fits CONTROL_ANSWER_MAX whole. */
    assert_int_equal(control_answer_error(bw_errmsg(), buf, sizeof buf), 0);
}

/* ---- fd channel ---- */

static void write_str(int fd, const char *s)
{
    size_t n = strlen(s);
    assert_int_equal(write(fd, s, n), (ssize_t)n);
}

/* Polls for a line (waiting at most 5 s); checks it. */
static void expect_line(struct control_chan *ch, const char *want,
                        size_t want_len)
{
    char *line = NULL;
    size_t len = 0;
    int rc = control_poll(ch, 5000, &line, &len);
    if (rc != CONTROL_LINE)
        fail_msg("expected the line '%s', got %d (%s)", want, rc,
                 bw_errmsg());
    assert_int_equal(len, want_len);
    assert_memory_equal(line, want, want_len);
    assert_int_equal(line[len], '\0');
    free(line);
}

static void expect_timeout(struct control_chan *ch, int ms)
{
    char *line = (char *)ch;
    size_t len = 1;
    double t0 = bw_now(), dt;
    assert_int_equal(control_poll(ch, ms, &line, &len), 0);
    dt = bw_now() - t0;
    assert_null(line);
    assert_true(dt >= ms / 1000.0 - 0.002 && dt < ms / 1000.0 + 2.0);
}

static void test_fd_channel(void **state)
{
    int in[2], out[2];
    struct control_chan *ch;
    char *line;
    size_t len;
    char got[256];
    ssize_t n;
    (void)state;
    assert_int_equal(pipe(in), 0);
    assert_int_equal(pipe(out), 0);
    ch = control_open_fd(in[0], out[1]);
    assert_non_null(ch);
    assert_int_equal(control_port(ch), -1);

    expect_timeout(ch, 0);
    expect_timeout(ch, 50);
    write_str(in[1], "{\"zoom\":2}\n{\"stats\":true}\r\n\n{\"pa");
    expect_line(ch, "{\"zoom\":2}", 10);
    expect_line(ch, "{\"stats\":true}", 14);
    expect_line(ch, "", 0);
    expect_timeout(ch, 30);  /* half a line is not a line */
    write_str(in[1], "n\":[1,2]}\r");
    expect_timeout(ch, 30);
    write_str(in[1], "\n");
    expect_line(ch, "{\"pan\":[1,2]}", 13);
    /* Bytes pass through untouched; control_parse judges them. */
    assert_int_equal(write(in[1], "a\0b\xff\n", 5), 5);
    expect_line(ch, "a\0b\xff", 4);

    assert_int_equal(control_reply(ch, "{\"ok\":true}\n"), 0);
    n = read(out[0], got, sizeof got);
    assert_int_equal(n, 12);
    assert_memory_equal(got, "{\"ok\":true}\n", 12);

    /* An unterminated last line, then the end. */
    write_str(in[1], "{\"quit\":true}");
    close(in[1]);
    expect_line(ch, "{\"quit\":true}", 13);
    line = (char *)ch;
    assert_int_equal(control_poll(ch, 1000, &line, &len), CONTROL_EOF);
    assert_null(line);
    assert_int_equal(control_poll(ch, 1000, &line, &len), CONTROL_EOF);

    /* The reader of the answers gone: an error, no SIGPIPE, none left
     * pending. */
    close(out[0]);
    assert_int_equal(control_reply(ch, "{\"ok\":true}\n"), -BW_EIO);
    assert_non_null(strstr(bw_errmsg(), "Broken pipe"));
    {
        sigset_t pend;
        sigpending(&pend);
        assert_false(sigismember(&pend, SIGPIPE));
    }
    control_close(ch);
    close(in[0]);
    close(out[1]);
    control_close(NULL);
}

/* The writer side of the over-long test: a thread feeding the pipe. */
struct feeder {
    int fd, go_fd;
};

static void write_all(int fd, const char *s, size_t n)
{
    while (n > 0) {
        ssize_t k = write(fd, s, n);
        if (k <= 0)
            return;
        s += k;
        n -= (size_t)k;
    }
}

static void write_run(int fd, char c, size_t n)
{
    static char block[1 << 16];
    memset(block, c, sizeof block);
    while (n > 0) {
        size_t k = n < sizeof block ? n : sizeof block;
        write_all(fd, block, k);
        n -= k;
    }
}

static void *feed(void *arg)
{
    const struct feeder *f = arg;
    struct pollfd p = {f->go_fd, POLLIN, 0};
    char go;
    /* Exactly the limit, then with CRLF, then one byte over. */
    write_run(f->fd, ' ', CONTROL_MAX_LINE);
    write_all(f->fd, "\n", 1);
    write_run(f->fd, 'y', CONTROL_MAX_LINE);
    write_all(f->fd, "\r\n", 2);
    write_run(f->fd, 'z', (size_t)CONTROL_MAX_LINE + 1);
    write_all(f->fd, "\n{\"stats\":true}\n", 16);
    /* Far over, and no newline until the reader has reported it. */
    write_run(f->fd, 'x', (size_t)CONTROL_MAX_LINE + 3 * (1 << 20));
    if (poll(&p, 1, 30000) == 1 && read(f->go_fd, &go, 1) == 1)
        write_all(f->fd, "xxx\n{\"quit\":true}\n", 18);
    close(f->fd);
    return NULL;
}

static void test_fd_overlong(void **state)
{
    int in[2], go[2], out;
    struct control_chan *ch;
    struct feeder f;
    pthread_t t;
    char *line;
    size_t len;
    int rc;
    (void)state;
    assert_int_equal(pipe(in), 0);
    assert_int_equal(pipe(go), 0);
    out = open("/dev/null", O_WRONLY);
    assert_true(out >= 0);
    ch = control_open_fd(in[0], out);
    assert_non_null(ch);
    f.fd = in[1];
    f.go_fd = go[0];
    assert_int_equal(pthread_create(&t, NULL, feed, &f), 0);

    assert_int_equal(control_poll(ch, 20000, &line, &len), CONTROL_LINE);
    assert_int_equal(len, CONTROL_MAX_LINE);
    assert_true(line[0] == ' ' && line[len - 1] == ' ');
    free(line);
    assert_int_equal(control_poll(ch, 20000, &line, &len), CONTROL_LINE);
    assert_int_equal(len, CONTROL_MAX_LINE);
    assert_true(line[0] == 'y' && line[len - 1] == 'y');
    free(line);
    assert_int_equal(control_poll(ch, 20000, &line, &len), CONTROL_OVERLONG);
    assert_null(line);
    assert_int_equal(len, (size_t)CONTROL_MAX_LINE + 1);
    expect_line(ch, "{\"stats\":true}", 14);
    /* Reported while the line is still arriving (the feeder waits for
     * "go" before it ends the line). */
    rc = control_poll(ch, 20000, &line, &len);
    assert_int_equal(rc, CONTROL_OVERLONG);
    assert_true(len > (size_t)CONTROL_MAX_LINE + 1);
    assert_true(len <= (size_t)CONTROL_MAX_LINE + 1 + (64 << 10));
    /* The rest of it is dropped as it comes, not buffered. */
    expect_timeout(ch, 200);
    assert_int_equal(write(go[1], "g", 1), 1);
    expect_line(ch, "{\"quit\":true}", 13);
    assert_int_equal(control_poll(ch, 5000, &line, &len), CONTROL_EOF);
    pthread_join(t, NULL);
    control_close(ch);
    close(in[0]);
    close(go[0]);
    close(go[1]);
    close(out);
}

/* ---- TCP channel ---- */

static int client_connect(int port)
{
    struct sockaddr_in a;
    struct timeval tv = {5, 0};
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    assert_true(fd >= 0);
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    assert_int_equal(setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv),
                     0);
    /* Completes through the listen backlog, before any accept. */
    assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof a), 0);
    return fd;
}

/* Reads one answer line (at most 5 s). */
static void client_expect(int fd, const char *want_prefix)
{
    char buf[2048];
    size_t n = 0;
    while (n < sizeof buf - 1) {
        ssize_t k = recv(fd, buf + n, 1, 0);
        if (k <= 0)
            fail_msg("no answer (expected '%s')", want_prefix);
        if (buf[n++] == '\n')
            break;
    }
    buf[n] = '\0';
    if (strncmp(buf, want_prefix, strlen(want_prefix)) != 0)
        fail_msg("answer '%s', expected '%s...'", buf, want_prefix);
}

/* Polls for a line, parses it and answers as rank 0 would. */
static enum control_kind serve_one(struct control_chan *ch)
{
    char *line = NULL, err[1024], ans[CONTROL_ANSWER_MAX];
    size_t len = 0;
    struct control_cmd c;
    enum control_kind kind = 0;
    int rc = control_poll(ch, 5000, &line, &len);
    if (rc != CONTROL_LINE)
        fail_msg("expected a line, got %d (%s)", rc, bw_errmsg());
    if (control_parse(line, len, &c, err, sizeof err) == 0) {
        kind = c.kind;
        control_answer_ok(ans, sizeof ans);
        control_cmd_free(&c);
    } else {
        control_answer_error(err, ans, sizeof ans);
    }
    free(line);
    assert_int_equal(control_reply(ch, ans), 0);
    return kind;
}

static void client_send(int fd, const char *s)
{
    size_t n = strlen(s);
    assert_int_equal(send(fd, s, n, MSG_NOSIGNAL), (ssize_t)n);
}

static void test_tcp_channel(void **state)
{
    struct control_chan *ch = control_open("tcp:0");
    int port, c1, c2, c3, c4, rc = 0;
    struct linger lg = {1, 0};
    char *line;
    size_t len;
    (void)state;
    assert_non_null(ch);
    port = control_port(ch);
    assert_true(port > 0 && port < 65536);
    expect_timeout(ch, 30);

    c1 = client_connect(port);
    client_send(c1, "{\"zoom\":2}\n");
    assert_int_equal(serve_one(ch), CONTROL_ZOOM);
    client_expect(c1, "{\"ok\":true}\n");
    /* A line in two writes, with CRLF. */
    client_send(c1, "{\"pan\":");
    expect_timeout(ch, 50);
    client_send(c1, "[1,2]}\r\n");
    assert_int_equal(serve_one(ch), CONTROL_PAN);
    client_expect(c1, "{\"ok\":true}\n");
    client_send(c1, "{\"zoom\":0}\n{\"bogus\":1}\n");
    assert_int_equal(serve_one(ch), 0);
    client_expect(c1, "{\"error\":\"field 'zoom': expected a number in");
    assert_int_equal(serve_one(ch), 0);
    client_expect(c1, "{\"error\":\"field 'bogus': unknown command");

    /* One client at a time: the second waits until the first leaves. */
    c2 = client_connect(port);
    client_send(c2, "{\"stats\":true}\n");
    expect_timeout(ch, 100);
    close(c1);
    assert_int_equal(serve_one(ch), CONTROL_STATS);
    client_expect(c2, "{\"ok\":true}\n");
    /* An unterminated last line and a half-close: still answered. */
    client_send(c2, "{\"quit\":true}");
    assert_int_equal(shutdown(c2, SHUT_WR), 0);
    assert_int_equal(serve_one(ch), CONTROL_QUIT);
    client_expect(c2, "{\"ok\":true}\n");
    close(c2);

    /* A client that resets mid-line loses the line; the next one works. */
    c3 = client_connect(port);
    client_send(c3, "{\"zoom\":");
    expect_timeout(ch, 50);
    assert_int_equal(setsockopt(c3, SOL_SOCKET, SO_LINGER, &lg, sizeof lg),
                     0);
    close(c3);
    expect_timeout(ch, 50);
    c4 = client_connect(port);
    client_send(c4, "{\"sampling\":4}\n");
    line = NULL;
    assert_int_equal(control_poll(ch, 5000, &line, &len), CONTROL_LINE);
    assert_int_equal(len, 14);
    free(line);
    /* The client vanished before its answer: errors, never SIGPIPE. */
    close(c4);
    for (int i = 0; i < 100 && rc == 0; i++) {
        rc = control_reply(ch, "{\"ok\":true}\n");
        if (rc == 0)
            sleep_ms(10);
    }
    assert_int_equal(rc, -BW_EIO);
    assert_int_equal(control_reply(ch, "{\"ok\":true}\n"), -BW_EIO);
    assert_non_null(strstr(bw_errmsg(), "no client"));
    expect_timeout(ch, 30);
    control_close(ch);

    /* SO_REUSEADDR: the port (with connections in TIME_WAIT) binds again
     * at once, on an explicit address. */
    {
        char spec[64];
        snprintf(spec, sizeof spec, "tcp:127.0.0.1:%d", port);
        ch = control_open(spec);
        if (!ch)
            fail_msg("%s: %s", spec, bw_errmsg());
        assert_int_equal(control_port(ch), port);
        c1 = client_connect(port);
        client_send(c1, "{\"stats\":true}\n");
        assert_int_equal(serve_one(ch), CONTROL_STATS);
        client_expect(c1, "{\"ok\":true}\n");
        close(c1);
        control_close(ch);
    }
}

static void test_open_specs(void **state)
{
    static const char *const bad[] = {
        "", "tcp:", "tcp:-1", "tcp:+5", "tcp: 5", "tcp:65536", "tcp:12x",
        "tcp:999999999999999999999", "udp:5000", "stdin:", "TCP:5000",
        "tcp::5000", "tcp:[]:5000",
    };
    struct control_chan *ch;
    (void)state;
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        bw_errclear();
        ch = control_open(bad[i]);
        if (ch)
            fail_msg("spec '%s' accepted", bad[i]);
        assert_non_null(strstr(bw_errmsg(), "control"));
    }
    assert_null(control_open(NULL));
    assert_null(control_open_fd(-1, 1));
    ch = control_open("stdin");
    assert_non_null(ch);
    assert_int_equal(control_port(ch), -1);
    control_close(ch);
    ch = control_open("tcp:localhost:0");
    assert_non_null(ch);
    assert_true(control_port(ch) > 0);
    control_close(ch);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_camera_orbit_view),
        cmocka_unit_test(test_tf),
        cmocka_unit_test(test_names_and_paths),
        cmocka_unit_test(test_clip),
        cmocka_unit_test(test_malformed_table),
        cmocka_unit_test(test_malformed_big),
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_encode_bad_kind),
        cmocka_unit_test(test_answers),
        cmocka_unit_test(test_fd_channel),
        cmocka_unit_test(test_fd_overlong),
        cmocka_unit_test(test_tcp_channel),
        cmocka_unit_test(test_open_specs),
    };
    /* Every wait in these tests is bounded; this backs them up so a bug
     * fails the run instead of hanging it. */
    alarm(300);
    return cmocka_run_group_tests(tests, NULL, NULL);
}
