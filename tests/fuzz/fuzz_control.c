/* fuzz_control - libFuzzer harness for the live-steering protocol
 * (src/control.c).  The input is one command line for control_parse; a
 * command that parses must survive the broadcast unchanged (control_cmd_
 * encode, then control_cmd_decode, gives the same command, and encoding
 * that gives the same bytes); a refusal's message must make an answer line
 * that is valid JSON with an "error" string.  Then the same bytes go
 * through a pipe into control_poll, whose lines (no '\n' inside) are parsed
 * in turn. */
#define _POSIX_C_SOURCE 200809L
#include "fuzz_common.h"
#include "bw.h"
#include "control.h"

#include <cjson/cJSON.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static int same_tf(const struct tf *a, const struct tf *b)
{
    return strcmp(a->name, b->name) == 0 && a->space == b->space &&
           a->n_rgb == b->n_rgb && a->n_alpha == b->n_alpha &&
           memcmp(a->rgb, b->rgb, (size_t)a->n_rgb * sizeof *a->rgb) == 0 &&
           memcmp(a->alpha, b->alpha, (size_t)a->n_alpha * sizeof *a->alpha) == 0;
}

/* The two commands are the same (every field the kind uses). */
static int same_cmd(const struct control_cmd *a, const struct control_cmd *b)
{
    if (a->kind != b->kind)
        return 0;
    switch (a->kind) {
    case CONTROL_CAMERA:
        return a->camera.orbit == b->camera.orbit &&
               memcmp(a->camera.position, b->camera.position, sizeof a->camera.position) == 0 &&
               memcmp(a->camera.focal_point, b->camera.focal_point,
                      sizeof a->camera.focal_point) == 0 &&
               memcmp(a->camera.view_up, b->camera.view_up, sizeof a->camera.view_up) == 0 &&
               memcmp(&a->camera.view_angle, &b->camera.view_angle,
                      sizeof a->camera.view_angle) == 0;
    case CONTROL_ORBIT:
        return memcmp(&a->orbit, &b->orbit, sizeof a->orbit) == 0;
    case CONTROL_ZOOM:
        return memcmp(&a->zoom, &b->zoom, sizeof a->zoom) == 0;
    case CONTROL_PAN:
        return memcmp(a->pan, b->pan, sizeof a->pan) == 0;
    case CONTROL_TF:
        return same_tf(&a->tf, &b->tf);
    case CONTROL_SAMPLING:
        return memcmp(&a->sampling, &b->sampling, sizeof a->sampling) == 0;
    case CONTROL_LOD_ERROR:
        return memcmp(&a->lod_error, &b->lod_error, sizeof a->lod_error) == 0;
    case CONTROL_SNAPSHOT:
        return strcmp(a->snapshot, b->snapshot) == 0;
    case CONTROL_RECORD:
        return (a->record == NULL) == (b->record == NULL) &&
               (a->record == NULL || strcmp(a->record, b->record) == 0);
    case CONTROL_STATS:
    case CONTROL_QUIT:
        return 1;
    case CONTROL_CLIP:
        return a->clip.set_box == b->clip.set_box && a->clip.box_on == b->clip.box_on &&
               memcmp(a->clip.box, b->clip.box, sizeof a->clip.box) == 0 &&
               a->clip.set_planes == b->clip.set_planes &&
               a->clip.n_planes == b->clip.n_planes &&
               memcmp(a->clip.planes, b->clip.planes,
                      (size_t)a->clip.n_planes * sizeof a->clip.planes[0]) == 0;
    }
    return 0;
}

static void check_answer(const char *msg)
{
    char ans[CONTROL_ANSWER_MAX];
    size_t n;
    cJSON *root, *e;

    FUZZ_CHECK(control_answer_error(msg, ans, sizeof ans) == 0,
               "control_answer_error refused a message");
    n = strlen(ans);
    FUZZ_CHECK(n > 0 && ans[n - 1] == '\n' && memchr(ans, '\n', n - 1) == NULL,
               "an answer is not one line");
    root = cJSON_ParseWithLength(ans, n - 1);
    FUZZ_CHECK(root != NULL, "an answer is not valid JSON");
    e = cJSON_GetObjectItemCaseSensitive(root, "error");
    FUZZ_CHECK(cJSON_IsString(e), "an answer has no \"error\" string");
    cJSON_Delete(root);
}

static void one_line(const char *line, size_t len)
{
    struct control_cmd cmd, back;
    char err[CONTROL_ANSWER_MAX], err2[CONTROL_ANSWER_MAX];
    char *enc = NULL, *enc2 = NULL;
    size_t elen, elen2;

    bw_errclear();
    if (control_parse(line, len, &cmd, err, sizeof err) != 0) {
        FUZZ_CHECK(err[0] != '\0', "control_parse refused without a message");
        check_answer(err);
        return;
    }
    FUZZ_CHECK(control_cmd_encode(&cmd, &enc, &elen) == 0, "control_cmd_encode failed");
    FUZZ_CHECK(strlen(enc) == elen && memchr(enc, '\n', elen) == NULL,
               "an encoded command is not one line");
    if (control_cmd_decode(enc, elen, &back, err2, sizeof err2) != 0)
        fuzz_fail(__FILE__, __LINE__, err2);
    FUZZ_CHECK(same_cmd(&cmd, &back), "decode(encode(command)) differs");
    FUZZ_CHECK(control_cmd_encode(&back, &enc2, &elen2) == 0, "control_cmd_encode failed");
    FUZZ_CHECK(elen2 == elen && memcmp(enc, enc2, elen) == 0,
               "encoding is not canonical (a second round trip changed it)");
    free(enc);
    free(enc2);
    control_cmd_free(&back);
    control_cmd_free(&cmd);
}

static void through_pipe(const uint8_t *data, size_t size)
{
    static int devnull = -1;
    int fds[2];
    struct control_chan *ch;

    if (size > 60000)
        return; /* more than a pipe holds without a reader */
    if (devnull < 0)
        devnull = open("/dev/null", O_WRONLY);
    FUZZ_CHECK(devnull >= 0 && pipe(fds) == 0, "cannot make a pipe");
    for (size_t done = 0; done < size;) {
        ssize_t w = write(fds[1], data + done, size - done);
        FUZZ_CHECK(w > 0, "cannot write the pipe");
        done += (size_t)w;
    }
    close(fds[1]);
    ch = control_open_fd(fds[0], devnull);
    FUZZ_CHECK(ch != NULL, "control_open_fd failed");
    for (size_t polls = 0; polls <= size + 2; polls++) {
        char *line = NULL;
        size_t len = 0;
        int rc = control_poll(ch, 0, &line, &len);
        if (rc == CONTROL_EOF)
            break;
        FUZZ_CHECK(rc >= 0, "control_poll failed on a pipe");
        if (rc == CONTROL_LINE) {
            FUZZ_CHECK(line != NULL && memchr(line, '\n', len) == NULL &&
                       line[len] == '\0', "control_poll: a bad line");
            one_line(line, len);
        }
        free(line);
        FUZZ_CHECK(polls < size + 2, "control_poll never reached the end");
    }
    control_close(ch);
    close(fds[0]);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    one_line((const char *)data, size);
    through_pipe(data, size);
    return 0;
}
