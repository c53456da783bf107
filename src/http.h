/*
 * http.h - the browser control room: an HTTP server (GNU libmicrohttpd) on
 * rank 0 of a live session that serves one page and a small JSON API over
 * the control protocol (control.h).  Plain C, no MPI.
 *
 * Routes (anything else: 404, a known path with another method: 405, any
 * path without the session's token when it has one: 401 (http_token);
 * every error body is a control-protocol error answer {"error":"..."}):
 *   GET  /               the page (HTML, CSS and JavaScript, embedded)
 *   POST /api/command    body: one control line (a trailing newline is
 *                        dropped); the answer line the console would get:
 *                        200 for {"ok":true} or a stats answer, 400 for
 *                        {"error":...}
 *   GET  /api/stats      the answer to {"stats":true} (200)
 *   GET  /api/preview    the last published pass as image/png; 503 before
 *                        the first (on loopback unfiltered and stored,
 *                        about 4 bytes a pixel: encoding is the cost
 *                        there; beyond it compressed, bytes cost more)
 *   GET  /api/events     text/event-stream: "data: {"frame":F,"pass":P}"
 *                        for every pass published after the stream opened
 *                        (a comment line every 15 s keeps it open)
 *   GET  /api/histogram  the histogram JSON given to http_open
 *   GET  /api/info       the info JSON given to http_open
 * A POST whose Origin header is not http://HOST for its own Host header is
 * refused with 403: a page from elsewhere cannot steer the session.
 *
 * Threads.  libmicrohttpd serves each connection on a thread of its own.
 * A request that carries a command (POST /api/command, GET /api/stats)
 * puts its line on a queue and waits on a condition variable until the
 * render loop has taken it (http_take) and answered it (http_answer); so a
 * browser's command is validated, broadcast and applied exactly as a
 * console line is, in the order the lines reached the queue.  The render
 * loop publishes each completed pass with http_publish.  All the functions
 * below belong to one thread, the render loop's; the server's threads
 * touch only the state behind the server's lock.
 */
#ifndef HTTP_H
#define HTTP_H

#include <stddef.h>
#include <stdint.h>

struct http_server;
struct http_req;     /* a request waiting for the answer to its line */

/* Starts serving on spec "[ADDR:]PORT" (ADDR 127.0.0.1 unless given, an
 * IPv6 address in brackets, "[::1]:8080"; PORT 0 picks a free one, see
 * http_port).  info_json and histogram_json are copied.  Bound beyond
 * loopback (an address outside 127.0.0.0/8 and ::1, 0.0.0.0 included) the
 * server makes a token at once (32 hex digits from /dev/urandom, see
 * http_token) and every request must carry it.  NULL on failure with the
 * message recorded (naming the spec and the reason). */
struct http_server *http_open(const char *spec, const char *info_json,
                              const char *histogram_json);

/* The token every request must carry, or NULL when none is required
 * (loopback without http_set_token).  A request carries it as the header
 * "Authorization: Bearer TOKEN" or "X-Brickwall-Token: TOKEN", or as the
 * query argument ?token=TOKEN; without it any path answers 401 with a
 * {"error":...} body. */
#define HTTP_TOKEN_MIN 16
#define HTTP_TOKEN_MAX 128
const char *http_token(const struct http_server *h);
/* Requires token (HTTP_TOKEN_MIN..MAX letters, digits, '-', '_', '.', '~')
 * from now on, on any address (--http-token).  0, or -BW_EARG naming the
 * length or the character (the token in force stays). */
int http_set_token(struct http_server *h, const char *token);

/* The bound TCP port. */
int http_port(const struct http_server *h);

/* Waits up to timeout_ms (< 0: without limit, 0: only what is queued) for
 * the next line a request sent.  Returns CONTROL_LINE with *line (malloc'd,
 * NUL-terminated; the caller frees it) of *len bytes, CONTROL_OVERLONG for
 * a body over CONTROL_MAX_LINE (*line = NULL, *len the bytes received), or
 * 0 on timeout (*line = NULL, *req = NULL).  *req stands for the request:
 * answer it exactly once with http_answer (or let http_close answer it). */
int http_take(struct http_server *h, int timeout_ms, char **line, size_t *len,
              struct http_req **req);

/* Hands answer (an answer line, control_answer_* or a stats answer) to the
 * request that sent the line; its status is 400 when the answer is an
 * error, else 200.  The request no longer exists after this call.  Without
 * memory for the copy the request gets 500. */
void http_answer(struct http_server *h, struct http_req *req, const char *answer);

/* Publishes completed pass `pass` of picture `frame`: rgba (w*hgt*4 bytes,
 * 8-bit RGBA) becomes the preview (copied; encoded as PNG when first asked
 * for) and every event stream gets the event.  0, or -BW_ENOMEM (the old
 * preview stays, the event is still sent). */
int http_publish(struct http_server *h, int frame, int pass, const uint8_t *rgba, int w,
                 int hgt);

/* Stops serving: requests still waiting (queued, or taken and not
 * answered) get 503 {"error":"the session ended"}, event streams end,
 * answers already given are sent (waiting up to 2 s for them), then the
 * server stops and h is freed.  NULL is fine. */
void http_close(struct http_server *h);

#endif
