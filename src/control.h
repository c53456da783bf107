/*
 * control.h - the live-steering protocol: JSON lines in, one JSON answer
 * line out per line, on stdin or a TCP socket (rank 0 only; no MPI here).
 *
 * A line is one JSON object with exactly one command key:
 *   {"camera":{"position":[x,y,z],"focal_point":[..],"view_up":[..],
 *              "view_angle":deg}}        absolute camera (a camera file)
 *   {"orbit":{"azimuth":da,"elevation":de}}  degrees added to the orbit
 *   {"zoom":f}          distance divided by f, f in [1e-3, 1e3]
 *   {"pan":[dx,dy]}     canvas pixels, |v| <= 1e7
 *   {"tf":{...}}        a ParaView colour map (or the exported [ {...} ])
 *   {"sampling":F}      in [1e-3, 1e3]
 *   {"lod_error":px}    in [0, 1e3]
 *   {"snapshot":"NAME"} a file-name stem: [A-Za-z0-9._-]{1,200}, no
 *                       leading '.'
 *   {"record":"FILE"}   start recording to FILE; {"record":null} stops
 *   {"stats":true}, {"quit":true}
 *   {"clip":{"box":[x0,y0,z0,x1,y1,z1] | null,
 *            "planes":[[nx,ny,nz,d], ...] | [] | null}}
 * The answer is {"ok":true} or {"error":"..."}, the text naming the field
 * and the value.  A bad line (not JSON, unknown key, wrong type, non-finite
 * or out-of-range number, invalid UTF-8, control bytes, over-long) gets an
 * error answer and the session goes on.
 *
 * Rank 0 validates a line with control_parse, re-prints the command with
 * control_cmd_encode (canonical JSON, one line) and hands those bytes to
 * the other ranks, which decode them with control_cmd_decode into exactly
 * the same command.
 */
#ifndef CONTROL_H
#define CONTROL_H

#include "camera.h"
#include "tf.h"

#include <stddef.h>

/* Longest line accepted, not counting "\n" or "\r\n". */
#define CONTROL_MAX_LINE (16 << 20)
/* Most JSON values (numbers, strings, arrays, ...) in one line: bounds the
 * parser's memory at some 64 bytes a value. */
#define CONTROL_MAX_VALUES (1 << 20)
#define CONTROL_MAX_SNAPSHOT 200
#define CONTROL_MAX_PATH 4096
#define CONTROL_MAX_PLANES 6
/* Camera and clip coordinates are finite and at most this in magnitude. */
#define CONTROL_MAX_COORD 1e15
/* A buffer this large always holds an answer (longer messages are cut). */
#define CONTROL_ANSWER_MAX 1200

enum control_kind {
    CONTROL_CAMERA = 1,
    CONTROL_ORBIT,
    CONTROL_ZOOM,
    CONTROL_PAN,
    CONTROL_TF,
    CONTROL_SAMPLING,
    CONTROL_LOD_ERROR,
    CONTROL_SNAPSHOT,
    CONTROL_RECORD,
    CONTROL_STATS,
    CONTROL_QUIT,
    CONTROL_CLIP,
};

/* What a clip command changes.  A key the command did not give leaves that
 * part of the current clipping as it is. */
struct control_clip {
    int set_box;          /* "box" given */
    int box_on;           /* 1: box[] is the new box; 0: box removed (null) */
    double box[6];        /* x0, y0, z0, x1, y1, z1 with x0 <= x1, ... */
    int set_planes;       /* "planes" given: they replace the current ones */
    int n_planes;         /* 0..CONTROL_MAX_PLANES (0: none, [] or null) */
    /* Point p is kept when nx*p.x + ny*p.y + nz*p.z + d >= 0 (the
     * view_frustum convention); the normal is non-zero, not normalised. */
    double planes[CONTROL_MAX_PLANES][4];
};

struct control_cmd {
    enum control_kind kind;
    union {
        struct camera camera;           /* explicit (orbit = 0) */
        struct {
            double azimuth, elevation;  /* degrees; an absent key is 0 */
        } orbit;
        double zoom;
        double pan[2];
        struct tf tf;                   /* owned; control_cmd_free */
        double sampling;
        double lod_error;
        char snapshot[CONTROL_MAX_SNAPSHOT + 1];
        char *record;                   /* owned; NULL: stop recording */
        struct control_clip clip;
    };
};

/* Parses one line (len bytes, no newline; need not be NUL-terminated) into
 * *out.  0; or a negative BW_E* code with the message (without the JSON
 * answer around it) in err (errlen bytes, cut to fit) and recorded with
 * bw_error, and *out zeroed (nothing to free). */
int control_parse(const char *line, size_t len, struct control_cmd *out,
                  char *err, size_t errlen);

/* Releases what *c owns (a TF, a record path) and zeroes it.  NULL is
 * fine. */
void control_cmd_free(struct control_cmd *c);

/* Writes *c as canonical JSON, one line without a newline, into a malloc'd
 * *buf (the caller frees it) of *len bytes (NUL-terminated beyond *len).
 * Numbers print so that they read back to the same double.  0, or
 * -BW_ENOMEM / -BW_EARG (not a valid command) with *buf = NULL. */
int control_cmd_encode(const struct control_cmd *c, char **buf, size_t *len);

/* The inverse of control_cmd_encode: control_parse, except that the
 * canonical text may be longer than CONTROL_MAX_LINE (numbers re-printed in
 * full). */
int control_cmd_decode(const char *buf, size_t len, struct control_cmd *out,
                       char *err, size_t errlen);

/* Answer lines, newline-terminated and NUL-terminated, into buf of n bytes:
 * {"ok":true} and {"error":"msg"} (msg JSON-escaped; bytes that are not
 * UTF-8 become U+FFFD; cut with "..." to fit).  0, or -BW_ERANGE when n is
 * too small for even an empty answer (CONTROL_ANSWER_MAX always fits). */
int control_answer_ok(char *buf, size_t n);
int control_answer_error(const char *msg, char *buf, size_t n);

/* ---- the line source ---- */

/* control_poll results besides 1 (a line) and 0 (timeout). */
enum {
    CONTROL_LINE = 1,
    CONTROL_OVERLONG = 2, /* a line over CONTROL_MAX_LINE: answer an error */
    CONTROL_EOF = 3,      /* end of input (stdin / fd channels only) */
};

struct control_chan;

/* Opens a channel: "stdin" (commands on fd 0, answers on fd 1) or
 * "tcp:[ADDR:]PORT" (listens on ADDR, 127.0.0.1 unless given, "[::1]" form
 * for IPv6; PORT 0 picks a free one, see control_port).  One TCP client at
 * a time: when it disconnects the next one is accepted.  NULL on failure
 * with the message recorded (bw_errmsg). */
struct control_chan *control_open(const char *spec);

/* A channel reading fd_in and answering on fd_out (control_open("stdin")
 * is control_open_fd(0, 1)); the fds stay the caller's (control_close does
 * not close them).  NULL with the message recorded on failure. */
struct control_chan *control_open_fd(int fd_in, int fd_out);

/* The bound TCP port; -1 for an fd channel. */
int control_port(const struct control_chan *ch);

/* Waits up to timeout_ms (< 0: without limit, 0: only what is ready) for
 * one complete line.  Returns
 *   CONTROL_LINE      *line (malloc'd, NUL-terminated, the caller frees it)
 *                     of *len bytes, "\n" and a "\r" before it stripped; it
 *                     may hold any bytes (control_parse judges them);
 *   CONTROL_OVERLONG  a line grew past CONTROL_MAX_LINE: *line = NULL, *len
 *                     the bytes seen so far; the rest of it, up to its
 *                     newline, is read and dropped, never buffered;
 *   0                 timeout (*line = NULL);
 *   CONTROL_EOF       the fd channel's input ended (an unterminated last
 *                     line is delivered first, as a line);
 *   -BW_EIO           a read or accept failed (message recorded).
 * A TCP client that disconnects is dropped (a last unterminated line is
 * delivered first, and can still be answered if the client only shut down
 * its sending side; one that reset loses its partial line) and polling
 * goes on with the next client. */
int control_poll(struct control_chan *ch, int timeout_ms, char **line,
                 size_t *len);

/* Writes answer (a whole line, see control_answer_*) to the client of the
 * last line, or to the fd channel's output.  Never raises SIGPIPE.  0; or
 * -BW_EIO when the client is gone or has not read for 10 s (it is dropped;
 * the session goes on with the next client). */
int control_reply(struct control_chan *ch, const char *answer);

/* Closes the sockets the channel opened and frees it.  NULL is fine. */
void control_close(struct control_chan *ch);

#endif
