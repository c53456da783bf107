/*
 * test_http.c - the control room's server (src/http.h) without a renderer:
 * the test's main thread plays the render loop (http_take, http_answer,
 * http_publish, http_close) while client threads speak HTTP/1.1 over raw
 * sockets.  Checks: specs, a command's line arriving byte for byte and its
 * answer coming back with 200 or 400, GET /api/stats as {"stats":true},
 * FIFO order, a trailing newline dropped, an overlong body, the preview
 * (503 before a pass, then a PNG of the published pixels), events in
 * order, the page and the JSON documents, 403/404/405, and http_close
 * answering queued and taken requests with 503 and ending event streams.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "bw.h"
#include "control.h"
#include "http.h"
#include "image.h"
#include "scratch.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

/* ---- a tiny HTTP client ---- */

struct call {
    int port;
    const char *method, *path, *headers;   /* headers: extra lines, each ending \r\n */
    const char *body;
    size_t blen;
    int status;                            /* -1: no response */
    char *resp;                            /* the body, NUL-terminated */
    size_t rlen;
    pthread_t th;
};

static int connect_to(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a;
    struct timeval tv = {10, 0};
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (fd < 0 || connect(fd, (struct sockaddr *)&a, sizeof a) < 0)
        return -1;
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    return fd;
}

static int send_all(int fd, const char *p, size_t n)
{
    while (n > 0) {
        ssize_t k = send(fd, p, n, MSG_NOSIGNAL);
        if (k <= 0)
            return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

static void *run_call(void *arg)
{
    struct call *c = arg;
    char head[1024];
    c->status = -1;
    int fd = connect_to(c->port);
    if (fd < 0)
        return NULL;
    int n = snprintf(head, sizeof head, "%s %s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n"
                     "Connection: close\r\n%sContent-Length: %zu\r\n\r\n", c->method, c->path,
                     c->port, c->headers ? c->headers : "", c->blen);
    if (send_all(fd, head, (size_t)n) < 0 || (c->blen && send_all(fd, c->body, c->blen) < 0)) {
        close(fd);
        return NULL;
    }
    size_t cap = 4096, len = 0;
    char *buf = malloc(cap);
    for (;;) {
        if (len + 1024 > cap)
            buf = realloc(buf, cap *= 2);
        ssize_t k = recv(fd, buf + len, cap - len - 1, 0);
        if (k <= 0)
            break;
        len += (size_t)k;
    }
    close(fd);
    buf[len] = '\0';
    char *end = strstr(buf, "\r\n\r\n");
    if (len > 12 && !strncmp(buf, "HTTP/1.1 ", 9) && end) {
        c->status = atoi(buf + 9);
        c->rlen = len - (size_t)(end + 4 - buf);
        c->resp = malloc(c->rlen + 1);
        memcpy(c->resp, end + 4, c->rlen + 1);
    }
    free(buf);
    return NULL;
}

static void start(struct call *c)
{
    assert_int_equal(pthread_create(&c->th, NULL, run_call, c), 0);
}

static void finish(struct call *c)
{
    pthread_join(c->th, NULL);
}

/* A whole request from this thread (no render loop needed). */
static struct call get(int port, const char *method, const char *path, const char *headers,
                       const char *body)
{
    struct call c = {port, method, path, headers, body, body ? strlen(body) : 0, -1, NULL, 0,
                     0};
    run_call(&c);
    return c;
}

static struct http_server *open_server(void)
{
    struct http_server *h = http_open("127.0.0.1:0", "{\"canvas\":[4,2]}",
                                      "{\"bins\":[1,2,3]}");
    assert_non_null(h);
    assert_true(http_port(h) > 0);
    return h;
}

/* Takes the next line, waiting up to 10 s. */
static int take(struct http_server *h, char **line, size_t *len, struct http_req **req)
{
    int rc = http_take(h, 10000, line, len, req);
    assert_non_null(*req);
    return rc;
}

/* ---- tests ---- */

static void test_specs(void **state)
{
    (void)state;
    static const char *const bad[] = {"", "x", "127.0.0.1:70000", "127.0.0.1:-1", ":80",
                                      "not-an-address:0", "127.0.0.1:8o"};
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        assert_null(http_open(bad[i], NULL, NULL));
        assert_non_null(strstr(bw_errmsg(), "--http"));
    }
    struct http_server *h = http_open("0", NULL, NULL);   /* port only: 127.0.0.1 */
    assert_non_null(h);
    struct call c = get(http_port(h), "GET", "/api/info", NULL, NULL);
    assert_int_equal(c.status, 200);
    assert_string_equal(c.resp, "{}");
    free(c.resp);
    /* the same port again is taken */
    char spec[32];
    snprintf(spec, sizeof spec, "127.0.0.1:%d", http_port(h));
    assert_null(http_open(spec, NULL, NULL));
    assert_non_null(strstr(bw_errmsg(), "cannot listen"));
    http_close(h);
    http_close(NULL);
}

static void test_command_round_trip(void **state)
{
    (void)state;
    struct http_server *h = open_server();
    int port = http_port(h);
    char *line;
    size_t len;
    struct http_req *req;
    /* nothing queued: a timeout */
    assert_int_equal(http_take(h, 0, &line, &len, &req), 0);
    assert_null(line);
    assert_null(req);
    assert_int_equal(http_take(h, 30, &line, &len, &req), 0);
    /* a line, byte for byte; the answer back with 200 */
    static const char body[] = "{\"orbit\":{\"azimuth\":10}}";
    struct call c = {port, "POST", "/api/command", NULL, body, sizeof body - 1, -1, NULL, 0, 0};
    start(&c);
    assert_int_equal(take(h, &line, &len, &req), CONTROL_LINE);
    assert_int_equal(len, sizeof body - 1);
    assert_memory_equal(line, body, len);
    assert_int_equal(line[len], '\0');
    free(line);
    char ans[CONTROL_ANSWER_MAX];
    control_answer_ok(ans, sizeof ans);
    http_answer(h, req, ans);
    finish(&c);
    assert_int_equal(c.status, 200);
    assert_string_equal(c.resp, "{\"ok\":true}\n");
    free(c.resp);
    /* an error answer: 400 with the same bytes; a trailing CRLF dropped */
    struct call d = {port, "POST", "/api/command", NULL, "{\"zoom\":0}\r\n", 12, -1, NULL, 0, 0};
    start(&d);
    assert_int_equal(take(h, &line, &len, &req), CONTROL_LINE);
    assert_string_equal(line, "{\"zoom\":0}");
    free(line);
    control_answer_error("field 'zoom': out of range", ans, sizeof ans);
    http_answer(h, req, ans);
    finish(&d);
    assert_int_equal(d.status, 400);
    assert_string_equal(d.resp, ans);
    free(d.resp);
    /* GET /api/stats is the line {"stats":true}; its answer comes back as is */
    struct call s = {port, "GET", "/api/stats", NULL, NULL, 0, -1, NULL, 0, 0};
    start(&s);
    assert_int_equal(take(h, &line, &len, &req), CONTROL_LINE);
    assert_string_equal(line, "{\"stats\":true}");
    free(line);
    http_answer(h, req, "{\"frame\":3,\"pass\":1,\"pictures\":4,\"ranks\":[]}\n");
    finish(&s);
    assert_int_equal(s.status, 200);
    assert_string_equal(s.resp, "{\"frame\":3,\"pass\":1,\"pictures\":4,\"ranks\":[]}\n");
    free(s.resp);
    http_close(h);
}

static void test_order_and_overlong(void **state)
{
    (void)state;
    struct http_server *h = open_server();
    int port = http_port(h);
    char *line;
    size_t len;
    struct http_req *req[3];
    char bodies[3][32];
    struct call c[3];
    /* three requests, each queued before the next is sent: taken in order,
     * answered in reverse, each gets its own answer */
    for (int i = 0; i < 3; i++) {
        snprintf(bodies[i], sizeof bodies[i], "{\"zoom\":%d}", i + 2);
        c[i] = (struct call){port, "POST", "/api/command", NULL, bodies[i], strlen(bodies[i]),
                             -1, NULL, 0, 0};
        start(&c[i]);
        assert_int_equal(take(h, &line, &len, &req[i]), CONTROL_LINE);
        assert_string_equal(line, bodies[i]);
        free(line);
    }
    for (int i = 2; i >= 0; i--) {
        char ans[64];
        snprintf(ans, sizeof ans, "{\"error\":\"%d\"}\n", i);
        http_answer(h, req[i], ans);
        finish(&c[i]);
        assert_int_equal(c[i].status, 400);
        assert_string_equal(c[i].resp, ans);
        free(c[i].resp);
    }
    /* a body over CONTROL_MAX_LINE: overlong, with the bytes received */
    size_t big = (size_t)CONTROL_MAX_LINE + 100;
    char *body = malloc(big);
    assert_non_null(body);
    memset(body, 'a', big);
    struct call o = {port, "POST", "/api/command", NULL, body, big, -1, NULL, 0, 0};
    start(&o);
    assert_int_equal(take(h, &line, &len, &req[0]), CONTROL_OVERLONG);
    assert_null(line);
    assert_int_equal(len, big);
    http_answer(h, req[0], "{\"error\":\"line longer than 16777216 bytes\"}\n");
    finish(&o);
    assert_int_equal(o.status, 400);
    free(o.resp);
    free(body);
    http_close(h);
}

static void test_preview_and_documents(void **state)
{
    (void)state;
    struct http_server *h = open_server();
    int port = http_port(h);
    struct call c = get(port, "GET", "/api/preview", NULL, NULL);
    assert_int_equal(c.status, 503);
    assert_non_null(strstr(c.resp, "\"error\""));
    free(c.resp);
    uint8_t px[4 * 2 * 4];
    for (int i = 0; i < (int)sizeof px; i++)
        px[i] = (uint8_t)(i % 4 == 3 ? 255 : i * 9);
    assert_int_equal(http_publish(h, 5, 2, px, 4, 2), 0);
    for (int round = 0; round < 2; round++) {   /* encoded once, then from the cache */
        c = get(port, "GET", "/api/preview", NULL, NULL);
        assert_int_equal(c.status, 200);
        assert_memory_equal(c.resp, "\x89PNG\r\n\x1a\n", 8);
        char path[256];
        snprintf(path, sizeof path, "%s/preview%d.png", scratch, round);
        FILE *f = fopen(path, "wb");
        assert_non_null(f);
        fwrite(c.resp, 1, c.rlen, f);
        fclose(f);
        free(c.resp);
        struct image *im = image_read(path);
        assert_non_null(im);
        assert_int_equal(im->w, 4);
        assert_int_equal(im->h, 2);
        for (int i = 0; i < (int)sizeof px; i++)
            assert_true(im->rgba[i] == (float)px[i] / 255.0f ||
                        (int)(im->rgba[i] * 255.0f + 0.5f) == px[i]);
        image_free(im);
    }
    /* a new pass of another size replaces it */
    uint8_t one[4] = {1, 2, 3, 255};
    assert_int_equal(http_publish(h, 6, 0, one, 1, 1), 0);
    c = get(port, "GET", "/api/preview", NULL, NULL);
    assert_int_equal(c.status, 200);
    assert_true(c.rlen > 8 && c.rlen < 200);
    free(c.resp);
    /* the documents */
    c = get(port, "GET", "/", NULL, NULL);
    assert_int_equal(c.status, 200);
    assert_non_null(strstr(c.resp, "id=\"tf-editor\""));
    assert_non_null(strstr(c.resp, "</html>"));
    free(c.resp);
    c = get(port, "GET", "/api/info", NULL, NULL);
    assert_string_equal(c.resp, "{\"canvas\":[4,2]}");
    free(c.resp);
    c = get(port, "GET", "/api/histogram", NULL, NULL);
    assert_string_equal(c.resp, "{\"bins\":[1,2,3]}");
    free(c.resp);
    /* refusals, answered without the render loop */
    struct { const char *method, *path, *headers; int status; } no[] = {
        {"GET", "/nosuch", NULL, 404},
        {"GET", "/api/command", NULL, 405},
        {"POST", "/api/preview", NULL, 405},
        {"POST", "/api/command", "Origin: http://evil.example\r\n", 403},
        {"POST", "/api/command", "Origin: https://127.0.0.1\r\n", 403},
    };
    for (size_t i = 0; i < sizeof no / sizeof *no; i++) {
        c = get(port, no[i].method, no[i].path, no[i].headers, "{\"zoom\":2}");
        assert_int_equal(c.status, no[i].status);
        assert_non_null(strstr(c.resp, "{\"error\":\""));
        free(c.resp);
    }
    http_close(h);
}

/* Reads an event stream until it holds `want` or ends. */
struct reader {
    int port;
    const char *want;
    char buf[8192];
    size_t len;
    int ended, fd;
    pthread_t th;
};

static void *read_events(void *arg)
{
    struct reader *r = arg;
    while (r->len + 1 < sizeof r->buf) {
        ssize_t k = recv(r->fd, r->buf + r->len, sizeof r->buf - r->len - 1, 0);
        if (k <= 0) {
            r->ended = k == 0;
            break;
        }
        r->len += (size_t)k;
        r->buf[r->len] = '\0';
        if (r->want && strstr(r->buf, r->want))
            break;
    }
    return NULL;
}

static void open_events(struct reader *r, int port)
{
    char req[256];
    memset(r, 0, sizeof *r);
    r->fd = connect_to(port);
    assert_true(r->fd >= 0);
    int n = snprintf(req, sizeof req, "GET /api/events HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n\r\n",
                     port);
    assert_int_equal(send_all(r->fd, req, (size_t)n), 0);
    /* the headers come at once: the stream is registered before they do */
    while (!strstr(r->buf, "\r\n\r\n")) {
        ssize_t k = recv(r->fd, r->buf + r->len, sizeof r->buf - r->len - 1, 0);
        assert_true(k > 0);
        r->len += (size_t)k;
        r->buf[r->len] = '\0';
    }
    assert_non_null(strstr(r->buf, "text/event-stream"));
}

static void test_events_and_close(void **state)
{
    (void)state;
    struct http_server *h = open_server();
    int port = http_port(h);
    uint8_t px[4] = {0, 0, 0, 255};
    assert_int_equal(http_publish(h, 0, 0, px, 1, 1), 0);   /* before the stream: not sent */
    struct reader r;
    open_events(&r, port);
    r.want = "\"pass\":2}";
    assert_int_equal(pthread_create(&r.th, NULL, read_events, &r), 0);
    for (int p = 0; p < 3; p++)
        assert_int_equal(http_publish(h, 7, p, px, 1, 1), 0);
    pthread_join(r.th, NULL);
    char *a = strstr(r.buf, "data: {\"frame\":7,\"pass\":0}\n\n");
    char *b = strstr(r.buf, "data: {\"frame\":7,\"pass\":1}\n\n");
    char *c2 = strstr(r.buf, "data: {\"frame\":7,\"pass\":2}\n\n");
    assert_true(a && b && c2 && a < b && b < c2);
    assert_null(strstr(r.buf, "\"frame\":0"));
    /* close: a queued request and a taken one get 503, the stream ends */
    r.want = NULL;
    assert_int_equal(pthread_create(&r.th, NULL, read_events, &r), 0);
    struct call taken = {port, "POST", "/api/command", NULL, "{\"zoom\":2}", 10, -1, NULL, 0, 0};
    struct call queued = {port, "POST", "/api/command", NULL, "{\"zoom\":3}", 10, -1, NULL, 0, 0};
    char *line;
    size_t len;
    struct http_req *req;
    start(&taken);
    assert_int_equal(take(h, &line, &len, &req), CONTROL_LINE);
    free(line);
    start(&queued);
    usleep(200 * 1000);   /* let it reach the queue */
    double t0 = bw_now();
    http_close(h);
    assert_true(bw_now() - t0 < 3.0);
    finish(&taken);
    finish(&queued);
    pthread_join(r.th, NULL);
    close(r.fd);
    assert_int_equal(taken.status, 503);
    assert_int_equal(queued.status, 503);
    assert_non_null(strstr(taken.resp, "the session ended"));
    assert_non_null(strstr(queued.resp, "the session ended"));
    assert_true(r.ended);
    free(taken.resp);
    free(queued.resp);
    /* the port is free again */
    struct call gone = get(port, "GET", "/", NULL, NULL);
    assert_int_equal(gone.status, -1);
}

/* Beyond loopback a token is made and required on every path; loopback
 * needs none unless one is set. */
static void test_token(void **state)
{
    (void)state;
    struct http_server *h = http_open("0.0.0.0:0", "{\"canvas\":[4,2]}", NULL);
    assert_non_null(h);
    const char *tok = http_token(h);
    assert_non_null(tok);
    assert_int_equal(strlen(tok), 32);
    assert_int_equal(strspn(tok, "0123456789abcdef"), 32);
    char tk[64], hdr[128], hdr2[128], path[128], wrong[128];
    snprintf(tk, sizeof tk, "%s", tok);
    snprintf(hdr, sizeof hdr, "Authorization: Bearer %s\r\n", tk);
    snprintf(hdr2, sizeof hdr2, "X-Brickwall-Token: %s\r\n", tk);
    snprintf(path, sizeof path, "/api/info?token=%s", tk);
    snprintf(wrong, sizeof wrong, "/api/info?token=%.31sx", tk[31] == 'x' ? "0" : tk);
    int port = http_port(h);
    static const char *const paths[] = {"/", "/api/info", "/api/stats", "/api/preview",
                                        "/api/events", "/api/histogram", "/nosuch"};
    for (size_t i = 0; i < sizeof paths / sizeof *paths; i++) {
        struct call c = get(port, "GET", paths[i], NULL, NULL);
        assert_int_equal(c.status, 401);
        assert_non_null(strstr(c.resp, "{\"error\":\"token: missing or wrong"));
        free(c.resp);
    }
    struct call c = get(port, "POST", "/api/command", NULL, "{\"zoom\":2}");
    assert_int_equal(c.status, 401);
    free(c.resp);
    c = get(port, "GET", "/api/info", "Authorization: Bearer 0123456789abcdef0123\r\n", NULL);
    assert_int_equal(c.status, 401);
    free(c.resp);
    c = get(port, "GET", wrong, NULL, NULL);
    assert_int_equal(c.status, 401);
    free(c.resp);
    const char *ok_headers[] = {hdr, hdr2, NULL};
    for (int i = 0; i < 3; i++) {
        c = get(port, "GET", ok_headers[i] ? "/api/info" : path, ok_headers[i], NULL);
        assert_int_equal(c.status, 200);
        assert_string_equal(c.resp, "{\"canvas\":[4,2]}");
        free(c.resp);
    }
    c = get(port, "GET", "/nosuch", hdr, NULL);   /* with the token: the usual 404 */
    assert_int_equal(c.status, 404);
    free(c.resp);
    http_close(h);

    /* loopback: no token, until one is set; bad tokens are refused */
    h = open_server();
    port = http_port(h);
    assert_null(http_token(h));
    c = get(port, "GET", "/api/info", NULL, NULL);
    assert_int_equal(c.status, 200);
    free(c.resp);
    assert_int_equal(http_set_token(h, "short"), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "--http-token: 5 characters"));
    assert_int_equal(http_set_token(h, "0123456789abcdef/x"), -BW_EARG);
    assert_non_null(strstr(bw_errmsg(), "character 16 is 0x2f"));
    assert_null(http_token(h));
    assert_int_equal(http_set_token(h, "my-wall.token_0123"), 0);
    assert_string_equal(http_token(h), "my-wall.token_0123");
    c = get(port, "GET", "/api/info", NULL, NULL);
    assert_int_equal(c.status, 401);
    free(c.resp);
    c = get(port, "GET", "/api/info?token=my-wall.token_0123", NULL, NULL);
    assert_int_equal(c.status, 200);
    free(c.resp);
    http_close(h);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_specs),
        cmocka_unit_test(test_command_round_trip),
        cmocka_unit_test(test_order_and_overlong),
        cmocka_unit_test(test_preview_and_documents),
        cmocka_unit_test(test_events_and_close),
        cmocka_unit_test(test_token),
    };
    return cmocka_run_group_tests(tests, scratch_setup, scratch_teardown);
}
