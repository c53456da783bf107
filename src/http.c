/*
 * http.c - the control room's HTTP server (http.h) on GNU libmicrohttpd,
 * one thread per connection.
 *
 * State behind h->lock, shared by the connection threads and the render
 * loop:
 *
 *   queue ──> req ──> req ──> NULL    lines not yet taken, oldest first;
 *                                     a req lives on the stack of the
 *                                     connection thread that waits for it
 *   taken:    removed from the queue; the render loop holds the pointer
 *             until http_answer, which sets answered and wakes the waiter
 *   ev[]      the last EV_RING events, ev_seq counts all published; a
 *             stream remembers the seq of the next event it owes
 *   preview   the last published pass (RGBA), pv_seq; png: its encoding
 *             for png_seq, made by the first request that wanted it
 *   stopping  set by http_close: waiters give up (503), streams end
 *   active    requests begun and not yet completed (http_close waits for
 *             them to drain before stopping the daemon)
 *
 * Invariant: a req is in the queue iff it is neither taken nor answered;
 * its waiter returns only once it is answered or stopping is set, and
 * stopping is set only by http_close, on the render loop's thread, after
 * which that thread never touches a req again.  So a req outlives every
 * use of its pointer.
 */
#define _POSIX_C_SOURCE 200809L
#include "http.h"

#include "bw.h"
#include "control.h"
#include "image.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netdb.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>

#include <microhttpd.h>

/* The page, embedded by tools/embed.sh from web/index.html. */
extern const char bw_http_page[];

#define EV_RING 64
#define KEEPALIVE_S 15
#define DRAIN_S 2.0

struct http_req {
    char *line;            /* owned until taken */
    size_t len;
    int overlong;
    int taken, answered;
    char *answer;          /* malloc'd by http_answer; NULL: no memory */
    struct http_req *next;
};

struct http_server {
    struct MHD_Daemon *d;
    int port;
    int loopback;              /* bound to 127.0.0.0/8 or ::1 only */
    char token[HTTP_TOKEN_MAX + 1];   /* required on every request; "" none */
    char *info, *histogram;
    pthread_mutex_t lock;
    pthread_cond_t queued;     /* a line was queued */
    pthread_cond_t changed;    /* an answer, an event, or stopping */
    struct http_req *head, *tail;
    int stopping, active;
    struct { int frame, pass; } ev[EV_RING];
    uint64_t ev_seq;
    uint8_t *pv;
    int pv_w, pv_h;
    uint64_t pv_seq;
    unsigned char *png;
    size_t png_len;
    uint64_t png_seq;
};

/* Per request: the body of a POST as it arrives. */
struct conn {
    char *body;
    size_t len, cap;
    int overlong;
};

/* Per event stream. */
struct stream {
    struct http_server *h;
    uint64_t next;          /* seq of the next event to send */
};

/* ---- responses ---- */

static enum MHD_Result respond(struct MHD_Connection *c, unsigned status, const char *type,
                               void *body, size_t len, enum MHD_ResponseMemoryMode mode)
{
    struct MHD_Response *r = MHD_create_response_from_buffer(len, body, mode);
    if (!r) {
        if (mode == MHD_RESPMEM_MUST_FREE)
            free(body);
        return MHD_NO;
    }
    MHD_add_response_header(r, MHD_HTTP_HEADER_CONTENT_TYPE, type);
    MHD_add_response_header(r, MHD_HTTP_HEADER_CACHE_CONTROL, "no-store");
    enum MHD_Result ok = MHD_queue_response(c, status, r);
    MHD_destroy_response(r);
    return ok;
}

static enum MHD_Result respond_json(struct MHD_Connection *c, unsigned status, const char *json)
{
    return respond(c, status, "application/json", (void *)json, strlen(json),
                   MHD_RESPMEM_MUST_COPY);
}

static enum MHD_Result respond_error(struct MHD_Connection *c, unsigned status,
                                     const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static enum MHD_Result respond_error(struct MHD_Connection *c, unsigned status,
                                     const char *fmt, ...)
{
    char msg[512], ans[CONTROL_ANSWER_MAX];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    control_answer_error(msg, ans, sizeof ans);
    return respond_json(c, status, ans);
}

/* ---- the command queue (connection side) ---- */

/* Queues line (owned; NULL when overlong) and waits for its answer: the
 * malloc'd answer, or NULL with *status 503 (stopping) or 500 (no memory
 * for the answer). */
static char *submit(struct http_server *h, char *line, size_t len, int overlong,
                    unsigned *status)
{
    struct http_req r = {line, len, overlong, 0, 0, NULL, NULL};
    pthread_mutex_lock(&h->lock);
    if (h->stopping) {
        pthread_mutex_unlock(&h->lock);
        free(line);
        *status = MHD_HTTP_SERVICE_UNAVAILABLE;
        return NULL;
    }
    if (h->tail)
        h->tail->next = &r;
    else
        h->head = &r;
    h->tail = &r;
    pthread_cond_signal(&h->queued);
    while (!r.answered && !h->stopping)
        pthread_cond_wait(&h->changed, &h->lock);
    if (!r.taken) {
        /* still queued: unlink it */
        struct http_req **p = &h->head, *prev = NULL;
        while (*p != &r) {
            prev = *p;
            p = &(*p)->next;
        }
        *p = r.next;
        if (h->tail == &r)
            h->tail = prev;
    }
    pthread_mutex_unlock(&h->lock);
    free(r.line);
    *status = r.answered ? (r.answer ? MHD_HTTP_OK : MHD_HTTP_INTERNAL_SERVER_ERROR)
                         : MHD_HTTP_SERVICE_UNAVAILABLE;
    return r.answer;
}

static enum MHD_Result answer_line(struct MHD_Connection *c, struct http_server *h, char *line,
                                   size_t len, int overlong)
{
    unsigned status;
    char *ans = submit(h, line, len, overlong, &status);
    if (!ans)
        return respond_error(c, status, status == MHD_HTTP_SERVICE_UNAVAILABLE
                             ? "the session ended" : "no memory for the answer");
    if (!strncmp(ans, "{\"error\"", 8))
        status = MHD_HTTP_BAD_REQUEST;
    return respond(c, status, "application/json", ans, strlen(ans), MHD_RESPMEM_MUST_FREE);
}

/* ---- event streams ---- */

static ssize_t stream_read(void *cls, uint64_t pos, char *buf, size_t max)
{
    struct stream *s = cls;
    struct http_server *h = s->h;
    ssize_t n = 0;
    (void)pos;
    pthread_mutex_lock(&h->lock);
    struct timespec until;
    clock_gettime(CLOCK_REALTIME, &until);
    until.tv_sec += KEEPALIVE_S;
    int rc = 0;
    while (!h->stopping && h->ev_seq == s->next && rc != ETIMEDOUT)
        rc = pthread_cond_timedwait(&h->changed, &h->lock, &until);
    if (h->stopping) {
        n = MHD_CONTENT_READER_END_OF_STREAM;
    } else if (h->ev_seq == s->next) {
        n = snprintf(buf, max, ": keep-alive\n\n");
    } else {
        /* a stream that fell a whole ring behind skips to the oldest kept */
        if (h->ev_seq - s->next > EV_RING)
            s->next = h->ev_seq - EV_RING;
        while (s->next < h->ev_seq) {
            char one[64];
            int k = snprintf(one, sizeof one, "data: {\"frame\":%d,\"pass\":%d}\n\n",
                             h->ev[s->next % EV_RING].frame, h->ev[s->next % EV_RING].pass);
            if ((size_t)(n + k) > max)
                break;
            memcpy(buf + n, one, (size_t)k);
            n += k;
            s->next++;
        }
    }
    pthread_mutex_unlock(&h->lock);
    return n;
}

static void stream_free(void *cls)
{
    free(cls);
}

static enum MHD_Result open_stream(struct MHD_Connection *c, struct http_server *h)
{
    struct stream *s = malloc(sizeof *s);
    if (!s)
        return respond_error(c, MHD_HTTP_INTERNAL_SERVER_ERROR, "no memory");
    s->h = h;
    pthread_mutex_lock(&h->lock);
    s->next = h->ev_seq;
    pthread_mutex_unlock(&h->lock);
    struct MHD_Response *r = MHD_create_response_from_callback(MHD_SIZE_UNKNOWN, 4096,
                                                               stream_read, s, stream_free);
    if (!r) {
        free(s);
        return MHD_NO;
    }
    MHD_add_response_header(r, MHD_HTTP_HEADER_CONTENT_TYPE, "text/event-stream");
    MHD_add_response_header(r, MHD_HTTP_HEADER_CACHE_CONTROL, "no-store");
    enum MHD_Result ok = MHD_queue_response(c, MHD_HTTP_OK, r);
    MHD_destroy_response(r);
    return ok;
}

/* ---- the preview ---- */

static enum MHD_Result send_preview(struct MHD_Connection *c, struct http_server *h)
{
    pthread_mutex_lock(&h->lock);
    if (!h->pv) {
        pthread_mutex_unlock(&h->lock);
        return respond_error(c, MHD_HTTP_SERVICE_UNAVAILABLE, "preview: no pass drawn yet");
    }
    if (h->png && h->png_seq == h->pv_seq) {
        enum MHD_Result ok = respond(c, MHD_HTTP_OK, "image/png", h->png, h->png_len,
                                     MHD_RESPMEM_MUST_COPY);
        pthread_mutex_unlock(&h->lock);
        return ok;
    }
    /* encode outside the lock: the render loop may publish meanwhile */
    int w = h->pv_w, hh = h->pv_h;
    uint64_t seq = h->pv_seq;
    size_t n = (size_t)w * (size_t)hh * 4;
    uint8_t *px = malloc(n);
    if (px)
        memcpy(px, h->pv, n);
    pthread_mutex_unlock(&h->lock);
    unsigned char *png = NULL, *keep = NULL;
    size_t len = 0;
    if (!px || image_png_rgba8_encode(px, w, hh, h->loopback, &png, &len) < 0) {
        free(px);
        return respond_error(c, MHD_HTTP_INTERNAL_SERVER_ERROR, "preview: %s",
                             px ? bw_errmsg() : "no memory");
    }
    free(px);
    if ((keep = malloc(len)) != NULL) {
        memcpy(keep, png, len);
        pthread_mutex_lock(&h->lock);
        if (h->pv_seq == seq && h->png_seq != seq) {
            free(h->png);
            h->png = keep;
            h->png_len = len;
            h->png_seq = seq;
            keep = NULL;
        }
        pthread_mutex_unlock(&h->lock);
        free(keep);
    }
    return respond(c, MHD_HTTP_OK, "image/png", png, len, MHD_RESPMEM_MUST_FREE);
}

/* ---- requests ---- */

/* Equal strings, in time independent of where they differ. */
static int same_secret(const char *a, const char *b)
{
    size_t na = strlen(a), nb = strlen(b);
    unsigned char d = (unsigned char)(na != nb);
    for (size_t i = 0; i < na && i < nb; i++)
        d |= (unsigned char)(a[i] ^ b[i]);
    return d == 0;
}

/* 1 when the request carries the token (or none is required): header
 * "Authorization: Bearer TOKEN", header "X-Brickwall-Token: TOKEN", or the
 * query argument token=TOKEN (for what a browser fetches by URL: the page,
 * the preview image, the event stream). */
static int has_token(struct MHD_Connection *c, struct http_server *h)
{
    char want[HTTP_TOKEN_MAX + 1];
    pthread_mutex_lock(&h->lock);
    memcpy(want, h->token, sizeof want);
    pthread_mutex_unlock(&h->lock);
    if (!want[0])
        return 1;
    const char *v = MHD_lookup_connection_value(c, MHD_HEADER_KIND, "Authorization");
    if (v && !strncmp(v, "Bearer ", 7) && same_secret(v + 7, want))
        return 1;
    v = MHD_lookup_connection_value(c, MHD_HEADER_KIND, "X-Brickwall-Token");
    if (v && same_secret(v, want))
        return 1;
    v = MHD_lookup_connection_value(c, MHD_GET_ARGUMENT_KIND, "token");
    return v && same_secret(v, want);
}

/* 1 when a POST may steer: no Origin header, or Origin http://HOST. */
static int same_origin(struct MHD_Connection *c)
{
    const char *o = MHD_lookup_connection_value(c, MHD_HEADER_KIND, "Origin");
    const char *host = MHD_lookup_connection_value(c, MHD_HEADER_KIND, MHD_HTTP_HEADER_HOST);
    if (!o)
        return 1;
    return host && !strncmp(o, "http://", 7) && !strcmp(o + 7, host);
}

/* Appends a piece of a POST body, keeping at most CONTROL_MAX_LINE bytes
 * and a line ending; past that the body is overlong and is dropped. */
static int append_body(struct conn *k, const char *data, size_t n)
{
    if (k->overlong) {
        k->len += n;
        return 0;
    }
    if (k->len + n > (size_t)CONTROL_MAX_LINE + 2) {
        free(k->body);
        k->body = NULL;
        k->cap = 0;
        k->overlong = 1;
        k->len += n;
        return 0;
    }
    if (k->len + n + 1 > k->cap) {
        size_t cap = k->cap ? k->cap : 256;
        while (cap < k->len + n + 1)
            cap *= 2;
        char *b = realloc(k->body, cap);
        if (!b)
            return -1;
        k->body = b;
        k->cap = cap;
    }
    memcpy(k->body + k->len, data, n);
    k->len += n;
    k->body[k->len] = '\0';
    return 0;
}

static enum MHD_Result post_command(struct MHD_Connection *c, struct http_server *h,
                                    struct conn *k)
{
    if (!same_origin(c))
        return respond_error(c, MHD_HTTP_FORBIDDEN, "Origin: a page from another site "
                             "may not steer this session");
    size_t len = k->len;
    if (!k->overlong) {
        /* one line, as the console reads it: the newline is not part of it */
        if (len > 0 && k->body[len - 1] == '\n')
            len--;
        if (len > 0 && k->body[len - 1] == '\r')
            len--;
        if (len > (size_t)CONTROL_MAX_LINE) {
            k->overlong = 1;
        } else {
            char *line = malloc(len + 1);
            if (!line)
                return respond_error(c, MHD_HTTP_INTERNAL_SERVER_ERROR, "no memory");
            if (len)
                memcpy(line, k->body, len);
            line[len] = '\0';
            return answer_line(c, h, line, len, 0);
        }
    }
    return answer_line(c, h, NULL, k->len, 1);
}

static enum MHD_Result on_request(void *cls, struct MHD_Connection *c, const char *url,
                                  const char *method, const char *version,
                                  const char *upload, size_t *upload_size, void **con_cls)
{
    struct http_server *h = cls;
    struct conn *k = *con_cls;
    if (!k) {
        if (!(k = calloc(1, sizeof *k)))
            return MHD_NO;
        pthread_mutex_lock(&h->lock);
        h->active++;
        pthread_mutex_unlock(&h->lock);
        *con_cls = k;
        return MHD_YES;
    }
    if (*upload_size) {
        if (append_body(k, upload, *upload_size) < 0)
            return MHD_NO;
        *upload_size = 0;
        return MHD_YES;
    }
    if (!strcmp(version, MHD_HTTP_VERSION_1_1) &&
        !MHD_lookup_connection_value(c, MHD_HEADER_KIND, MHD_HTTP_HEADER_HOST))
        return respond_error(c, MHD_HTTP_BAD_REQUEST, "Host: missing (HTTP/1.1 requires it)");
    if (!has_token(c, h))
        return respond_error(c, MHD_HTTP_UNAUTHORIZED, "token: missing or wrong (this "
                             "session needs its token: header 'Authorization: Bearer "
                             "TOKEN' or '?token=TOKEN')");
    int get = !strcmp(method, MHD_HTTP_METHOD_GET), post = !strcmp(method, MHD_HTTP_METHOD_POST);
    static const char *const gets[] = {"/", "/index.html", "/api/stats", "/api/preview",
                                       "/api/events", "/api/histogram", "/api/info"};
    if (!strcmp(url, "/api/command")) {
        if (post)
            return post_command(c, h, k);
    } else {
        size_t i = 0;
        while (i < sizeof gets / sizeof *gets && strcmp(url, gets[i]))
            i++;
        if (i == sizeof gets / sizeof *gets)
            return respond_error(c, MHD_HTTP_NOT_FOUND, "no such page '%.200s'", url);
        if (get) {
            if (i <= 1)
                return respond(c, MHD_HTTP_OK, "text/html; charset=utf-8",
                               (void *)bw_http_page, strlen(bw_http_page),
                               MHD_RESPMEM_PERSISTENT);
            if (i == 2) {
                char *line = strdup("{\"stats\":true}");
                if (!line)
                    return respond_error(c, MHD_HTTP_INTERNAL_SERVER_ERROR, "no memory");
                return answer_line(c, h, line, strlen(line), 0);
            }
            if (i == 3)
                return send_preview(c, h);
            if (i == 4)
                return open_stream(c, h);
            return respond_json(c, MHD_HTTP_OK, i == 5 ? h->histogram : h->info);
        }
    }
    return respond_error(c, MHD_HTTP_METHOD_NOT_ALLOWED, "%.200s: method %.20s not allowed "
                         "(%s)", url, method, strcmp(url, "/api/command") ? "GET" : "POST");
}

static void on_completed(void *cls, struct MHD_Connection *c, void **con_cls,
                         enum MHD_RequestTerminationCode toe)
{
    struct http_server *h = cls;
    struct conn *k = *con_cls;
    (void)c;
    (void)toe;
    if (!k)
        return;
    free(k->body);
    free(k);
    *con_cls = NULL;
    pthread_mutex_lock(&h->lock);
    h->active--;
    pthread_cond_broadcast(&h->changed);
    pthread_mutex_unlock(&h->lock);
}

/* ---- the render loop's side ---- */

/* A listening socket for spec "[ADDR:]PORT": the fd, or -1 with message. */
static int listen_on(const char *spec, int *port, int *ipv6, int *loopback)
{
    const char *colon = strrchr(spec, ':'), *ps = spec;
    char addr[256] = "127.0.0.1", *end;
    if (colon) {
        size_t n = (size_t)(colon - spec);
        if (n == 0 || n >= sizeof addr)
            return bw_error(BW_EARG, "--http '%s': address '%.*s' is not a host address",
                            spec, (int)(n < 300 ? n : 300), spec);
        if (spec[0] == '[' && n >= 2 && spec[n - 1] == ']') {
            memcpy(addr, spec + 1, n - 2);
            addr[n - 2] = '\0';
        } else {
            memcpy(addr, spec, n);
            addr[n] = '\0';
        }
        ps = colon + 1;
    }
    errno = 0;
    long p = strtol(ps, &end, 10);
    if (!(ps[0] >= '0' && ps[0] <= '9') || *end || errno || p > 65535)
        return bw_error(BW_EARG, "--http '%s': port '%s' is not a number in [0, 65535]", spec,
                        ps);
    struct addrinfo hints, *res = NULL, *ai;
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_NUMERICSERV | AI_NUMERICHOST | AI_PASSIVE;
    int gai = getaddrinfo(addr, ps, &hints, &res), fd = -1, err = 0, one = 1;
    if (gai)
        return bw_error(BW_EARG, "--http '%s': address '%s': %s", spec, addr,
                        gai_strerror(gai));
    for (ai = res; ai; ai = ai->ai_next) {
        fd = socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC, ai->ai_protocol);
        if (fd < 0) {
            err = errno;
            continue;
        }
        if (setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) == 0 &&
            bind(fd, ai->ai_addr, ai->ai_addrlen) == 0 && listen(fd, 16) == 0) {
            *ipv6 = ai->ai_family == AF_INET6;
            break;
        }
        err = errno;
        close(fd);
        fd = -1;
    }
    freeaddrinfo(res);
    if (fd < 0)
        return bw_error(BW_EIO, "--http '%s': cannot listen on %s port %ld: %s", spec, addr, p,
                        strerror(err));
    struct sockaddr_storage ss;
    socklen_t sl = sizeof ss;
    if (getsockname(fd, (struct sockaddr *)&ss, &sl) < 0) {
        err = errno;
        close(fd);
        return bw_error(BW_EIO, "--http '%s': getsockname: %s", spec, strerror(err));
    }
    *port = ss.ss_family == AF_INET6 ? ntohs(((struct sockaddr_in6 *)&ss)->sin6_port)
                                     : ntohs(((struct sockaddr_in *)&ss)->sin_port);
    if (ss.ss_family == AF_INET6) {
        const struct in6_addr *a6 = &((struct sockaddr_in6 *)&ss)->sin6_addr;
        *loopback = IN6_IS_ADDR_LOOPBACK(a6) ||
                    (IN6_IS_ADDR_V4MAPPED(a6) && a6->s6_addr[12] == 127);
    } else {
        *loopback = (ntohl(((struct sockaddr_in *)&ss)->sin_addr.s_addr) >> 24) == 127;
    }
    return fd;
}

/* A fresh token: 32 hex digits of /dev/urandom. */
static int make_token(char *out)
{
    unsigned char b[16];
    FILE *f = fopen("/dev/urandom", "rb");
    size_t n = f ? fread(b, 1, sizeof b, f) : 0;
    if (f)
        fclose(f);
    if (n != sizeof b)
        return bw_error(BW_EIO, "--http: cannot read /dev/urandom for a token");
    for (size_t i = 0; i < sizeof b; i++)
        snprintf(out + 2 * i, 3, "%02x", b[i]);
    return 0;
}

int http_set_token(struct http_server *h, const char *token)
{
    size_t n = strlen(token);
    if (n < HTTP_TOKEN_MIN || n > HTTP_TOKEN_MAX)
        return bw_error(BW_EARG, "--http-token: %zu characters (expected %d to %d)", n,
                        HTTP_TOKEN_MIN, HTTP_TOKEN_MAX);
    for (size_t i = 0; i < n; i++) {
        char c = token[i];
        if (!((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
              c == '-' || c == '_' || c == '.' || c == '~'))
            return bw_error(BW_EARG, "--http-token: character %zu is 0x%02x (expected "
                            "letters, digits, '-', '_', '.', '~')", i, (unsigned char)c);
    }
    pthread_mutex_lock(&h->lock);
    memcpy(h->token, token, n + 1);
    pthread_mutex_unlock(&h->lock);
    return 0;
}

const char *http_token(const struct http_server *h)
{
    return h->token[0] ? h->token : NULL;
}

struct http_server *http_open(const char *spec, const char *info_json,
                              const char *histogram_json)
{
    struct http_server *h = calloc(1, sizeof *h);
    int ipv6 = 0, fd;
    if (!h) {
        bw_error(BW_ENOMEM, "--http: no memory");
        return NULL;
    }
    pthread_mutex_init(&h->lock, NULL);
    pthread_cond_init(&h->queued, NULL);
    pthread_cond_init(&h->changed, NULL);
    h->info = strdup(info_json ? info_json : "{}");
    h->histogram = strdup(histogram_json ? histogram_json : "{}");
    if (!h->info || !h->histogram) {
        bw_error(BW_ENOMEM, "--http: no memory");
        http_close(h);
        return NULL;
    }
    if ((fd = listen_on(spec ? spec : "", &h->port, &ipv6, &h->loopback)) < 0) {
        http_close(h);
        return NULL;
    }
    /* beyond loopback a token is required from the first request on */
    if (!h->loopback && make_token(h->token) < 0) {
        close(fd);
        http_close(h);
        return NULL;
    }
    unsigned flags = MHD_USE_THREAD_PER_CONNECTION | MHD_USE_INTERNAL_POLLING_THREAD;
    if (ipv6)
        flags |= MHD_USE_IPv6;
    h->d = MHD_start_daemon(flags, 0, NULL, NULL, on_request, h,
                            MHD_OPTION_LISTEN_SOCKET, (MHD_socket)fd,
                            MHD_OPTION_NOTIFY_COMPLETED, on_completed, h,
                            MHD_OPTION_CONNECTION_LIMIT, (unsigned)64,
                            MHD_OPTION_CONNECTION_TIMEOUT, (unsigned)120,
                            MHD_OPTION_END);
    if (!h->d) {
        close(fd);
        bw_error(BW_EIO, "--http '%s': libmicrohttpd did not start", spec);
        http_close(h);
        return NULL;
    }
    return h;
}

int http_port(const struct http_server *h)
{
    return h->port;
}

int http_take(struct http_server *h, int timeout_ms, char **line, size_t *len,
              struct http_req **req)
{
    *line = NULL;
    *len = 0;
    *req = NULL;
    pthread_mutex_lock(&h->lock);
    if (!h->head && timeout_ms != 0) {
        struct timespec until;
        clock_gettime(CLOCK_REALTIME, &until);
        if (timeout_ms > 0) {
            until.tv_sec += timeout_ms / 1000;
            until.tv_nsec += (long)(timeout_ms % 1000) * 1000000L;
            if (until.tv_nsec >= 1000000000L) {
                until.tv_sec++;
                until.tv_nsec -= 1000000000L;
            }
        }
        int rc = 0;
        while (!h->head && rc != ETIMEDOUT)
            rc = timeout_ms < 0 ? pthread_cond_wait(&h->queued, &h->lock)
                                : pthread_cond_timedwait(&h->queued, &h->lock, &until);
    }
    struct http_req *r = h->head;
    if (r) {
        h->head = r->next;
        if (!h->head)
            h->tail = NULL;
        r->next = NULL;
        r->taken = 1;
        *line = r->line;
        *len = r->len;
        r->line = NULL;
        *req = r;
    }
    pthread_mutex_unlock(&h->lock);
    if (!r)
        return 0;
    return r->overlong ? CONTROL_OVERLONG : CONTROL_LINE;
}

void http_answer(struct http_server *h, struct http_req *req, const char *answer)
{
    char *a = strdup(answer);
    pthread_mutex_lock(&h->lock);
    req->answer = a;
    req->answered = 1;
    pthread_cond_broadcast(&h->changed);
    pthread_mutex_unlock(&h->lock);
}

int http_publish(struct http_server *h, int frame, int pass, const uint8_t *rgba, int w,
                 int hgt)
{
    int rc = 0;
    size_t n = (size_t)w * (size_t)hgt * 4;
    uint8_t *px = NULL;
    pthread_mutex_lock(&h->lock);
    if (h->pv && h->pv_w == w && h->pv_h == hgt) {
        px = h->pv;
    } else if ((px = malloc(n)) != NULL) {
        free(h->pv);
        h->pv = px;
        h->pv_w = w;
        h->pv_h = hgt;
    } else {
        rc = bw_error(BW_ENOMEM, "--http: no memory for a %dx%d preview", w, hgt);
    }
    if (px) {
        memcpy(px, rgba, n);
        h->pv_seq++;
    }
    h->ev[h->ev_seq % EV_RING].frame = frame;
    h->ev[h->ev_seq % EV_RING].pass = pass;
    h->ev_seq++;
    pthread_cond_broadcast(&h->changed);
    pthread_mutex_unlock(&h->lock);
    return rc;
}

void http_close(struct http_server *h)
{
    if (!h)
        return;
    pthread_mutex_lock(&h->lock);
    h->stopping = 1;
    pthread_cond_broadcast(&h->changed);
    /* let the answers given (and the 503s) reach their clients */
    double end = bw_now() + DRAIN_S;
    while (h->d && h->active > 0 && bw_now() < end) {
        struct timespec until;
        clock_gettime(CLOCK_REALTIME, &until);
        until.tv_nsec += 50 * 1000000L;
        if (until.tv_nsec >= 1000000000L) {
            until.tv_sec++;
            until.tv_nsec -= 1000000000L;
        }
        pthread_cond_timedwait(&h->changed, &h->lock, &until);
    }
    pthread_mutex_unlock(&h->lock);
    if (h->d)
        MHD_stop_daemon(h->d);
    pthread_cond_destroy(&h->queued);
    pthread_cond_destroy(&h->changed);
    pthread_mutex_destroy(&h->lock);
    free(h->info);
    free(h->histogram);
    free(h->pv);
    free(h->png);
    free(h);
}
