"""httpclient.py - drives brickwall-render --http (the control room) for
tests/http.sh.  Standard library only (urllib).

  httpclient.py session NP STORE OUTDIR INFO -- COMMAND...
      starts COMMAND (a brickwall-render with --http 127.0.0.1:0 on NP
      ranks, optionally --control tcp:127.0.0.1:0 too; the ports are read
      from stderr), runs the checks below against it and prints PASS/FAIL
      lines; exit 1 on a FAIL.  STORE is the store it renders (its levels
      are exported with INFO, a brickwall-info, to check the histogram).
      The wall must be the 2x2 preset (1040 x 784 canvas).
  httpclient.py token -- COMMAND...
      COMMAND listens beyond loopback (--http 0.0.0.0:0): the token it
      prints is required on every path (401 without), accepted as a
      header or ?token=, and quit with it ends the session.

Every wait has a deadline: nothing here can hang a test run.
"""
import array
import atexit
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

from ctlclient import png_pixels

DEADLINE = 150.0
CANVAS = (1040, 784)          # the 2x2 preset: 2 x 512 + 16, 2 x 384 + 16
TILE = (512, 384)
MULLION = (16, 16)
PREVIEW_MAX_W = 1024
BEZEL = (64, 64, 64, 255)
PAGE_IDS = ['preview', 'tf-editor', 'tf-colors', 'tf-color', 'tf-import', 'tf-export',
            'sampling', 'lod-error', 'stats', 'pass']

fails = 0


def check(ok, what):
    global fails
    print(('PASS ' if ok else 'FAIL ') + what)
    sys.stdout.flush()
    if not ok:
        fails += 1


def raw_status(port, data, timeout=30):
    """Sends data (bytes, a whole request or garbage) and returns the status
    of the answer, or None when the server closed without one."""
    s = socket.create_connection(('127.0.0.1', port), timeout=timeout)
    try:
        s.sendall(data)
        try:
            s.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        buf = b''
        while b'\r\n' not in buf:
            d = s.recv(4096)
            if not d:
                break
            buf += d
    finally:
        s.close()
    m = re.match(rb'HTTP/1\.[01] (\d{3}) ', buf)
    return int(m.group(1)) if m else None


def post_raw(port, body):
    if isinstance(body, str):
        body = body.encode()
    return (b'POST /api/command HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nConnection: close\r\n'
            b'Content-Length: %d\r\n\r\n' % (port, len(body))) + body


def malformed(port, outdir):
    """Fifteen and more malformed requests, each answered 4xx; nothing from
    them reaches a file outside --out."""
    host = b'Host: 127.0.0.1:%d\r\nConnection: close\r\n' % port
    evil = '/tmp/bw_http_evil_%d.json' % os.getpid()
    cases = [
        ('path outside the API', b'GET /../../etc/passwd HTTP/1.1\r\n' + host + b'\r\n'),
        ('dot-dot under /api', b'GET /api/preview/../../../etc/passwd HTTP/1.1\r\n' + host +
         b'\r\n'),
        ('a file name as a path', b'GET /index.html/x HTTP/1.1\r\n' + host + b'\r\n'),
        ('DELETE', b'DELETE /api/command HTTP/1.1\r\n' + host + b'\r\n'),
        ('PUT', b'PUT /api/stats HTTP/1.1\r\n' + host + b'Content-Length: 0\r\n\r\n'),
        ('record outside --out', post_raw(port, json.dumps({'record': evil}))),
        ('record up a directory', post_raw(port, '{"record":"../up.json"}')),
        ('snapshot with a slash', post_raw(port, '{"snapshot":"a/b"}')),
        ('snapshot up a directory', post_raw(port, '{"snapshot":"../x"}')),
        ('a NUL byte', post_raw(port, b'{"zoom":\x002}')),
        ('bytes that are not UTF-8', post_raw(port, b'{"snapshot":"\xff\xfe"}')),
        ('an infinite number', post_raw(port, '{"zoom":1e999}')),
        ('NaN', post_raw(port, '{"orbit":{"azimuth":NaN,"elevation":0}}')),
        ('an empty body', post_raw(port, b'')),
        ('a JSON array', post_raw(port, '[{"zoom":2}]')),
        ('a request line of garbage', b'HELLO WORLD\r\n\r\n'),
        ('HTTP/1.1 without Host', b'GET /api/info HTTP/1.1\r\nConnection: close\r\n\r\n'),
        ('a 64 KiB header', b'GET /api/info HTTP/1.1\r\n' + host + b'X-Big: ' + b'a' * 65536 +
         b'\r\n\r\n'),
        ('a bad Content-Length', b'POST /api/command HTTP/1.1\r\n' + host +
         b'Content-Length: -5\r\n\r\n{}'),
    ]
    bad = []
    for what, data in cases:
        st = raw_status(port, data)
        if st is None or not 400 <= st < 500:
            bad.append('%s: %s' % (what, st))
    check(not bad and len(cases) >= 15,
          '%d malformed requests each answered 4xx%s' % (len(cases),
                                                       (': ' + '; '.join(bad)) if bad else ''))
    check(not os.path.exists(evil) and not os.path.exists(os.path.join(outdir, '..', 'up.json')),
          'no file written outside --out by a refused record')
    return len(cases)


class Renderer:
    def __init__(self, cmd):
        self.t_end = time.time() + DEADLINE
        self.p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, bufsize=0)
        # a failed check or the test's timeout must not leave it running
        atexit.register(self._reap)
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
        self.err = []
        self.http = self.control = None
        want_control = '--control' in cmd
        while time.time() < self.t_end:
            line = self.p.stderr.readline()
            if not line:
                raise RuntimeError('renderer ended before saying its port: %r' % self.err)
            self.err.append(line.decode(errors='replace'))
            m = re.search(rb'http on port (\d+)', line)
            if m:
                self.http = int(m.group(1))
            m = re.search(rb'control on port (\d+)', line)
            if m:
                self.control = int(m.group(1))
            if self.http and (self.control or not want_control):
                break
        # drain stderr so that the renderer never blocks on it
        self.drain = threading.Thread(target=self._drain, daemon=True)
        self.drain.start()
        self.base = 'http://127.0.0.1:%d' % self.http

    def _reap(self):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)   # a second one while reaping
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()

    def _drain(self):
        for line in iter(self.p.stderr.readline, b''):
            self.err.append(line.decode(errors='replace'))

    def request(self, path, body=None, headers=None, method=None):
        """(status, headers, body bytes) of one request."""
        data = None if body is None else (body if isinstance(body, bytes) else body.encode())
        req = urllib.request.Request(self.base + path, data=data, headers=headers or {},
                                     method=method)
        try:
            with urllib.request.urlopen(req, timeout=max(1, self.t_end - time.time())) as r:
                return r.status, r.headers, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.headers, e.read()

    def command(self, obj):
        """(status, answer) of POST /api/command."""
        st, _, body = self.request('/api/command',
                                   obj if isinstance(obj, (str, bytes)) else json.dumps(obj))
        return st, json.loads(body)

    def stats(self):
        st, _, body = self.request('/api/stats')
        assert st == 200, (st, body)
        return json.loads(body)

    def wait_picture(self, n):
        """Stats once picture n is complete."""
        while time.time() < self.t_end:
            a = self.stats()
            if a['pictures'] > n:
                return a
            time.sleep(0.05)
        raise RuntimeError('picture %d not done before the deadline' % n)

    def wait_idle(self):
        """Stats once no picture completes for 1.5 s (0.5 s was shorter than
        a pass of 3 ranks on the loaded 2-core machine)."""
        a = self.stats()
        while time.time() < self.t_end:
            time.sleep(1.5)
            b = self.stats()
            if b['pictures'] == a['pictures'] and b['pictures'] > 0:
                return b
            a = b
        raise RuntimeError('the session never went idle')

    def wait_exit(self):
        try:
            return self.p.wait(timeout=max(1, self.t_end - time.time()))
        except subprocess.TimeoutExpired:
            self.p.kill()
            return 'killed'


class Events(threading.Thread):
    """Reads /api/events into self.events: (time, {"frame":F,"pass":P})."""

    def __init__(self, base):
        super().__init__(daemon=True)
        self.r = urllib.request.urlopen(base + '/api/events', timeout=60)
        self.status = self.r.status
        self.ctype = self.r.headers.get('Content-Type', '')
        self.events = []
        self.ended = False
        self.start()

    def run(self):
        try:
            for line in iter(self.r.readline, b''):
                if line.startswith(b'data: '):
                    self.events.append((time.time(), json.loads(line[6:])))
        except (OSError, ValueError):
            pass
        self.ended = True


def expected_preview(tiles, pw, ph):
    """The preview preview.h defines, from the tiles' 8-bit RGBA (dict
    (col, row) -> bytes): {(px, py): rgba} for every pixel."""
    W, H = CANVAS
    def cells(N, n, i):
        return i * N // n
    out = {}
    for py in range(ph):
        cy2 = (2 * py + 1) * H        # 2 * ph * centre
        for px in range(pw):
            cx2 = (2 * px + 1) * W
            tile = None
            for c in range(2):
                for r in range(2):
                    x0, y0 = c * (TILE[0] + MULLION[0]), r * (TILE[1] + MULLION[1])
                    if (2 * pw * x0 <= cx2 < 2 * pw * (x0 + TILE[0]) and
                            2 * ph * y0 <= cy2 < 2 * ph * (y0 + TILE[1])):
                        tile = (c, r, x0, y0)
            if tile is None:
                out[(px, py)] = BEZEL
                continue
            c, r, x0, y0 = tile
            xa = min(max(cells(W, pw, px) - x0, 0), TILE[0])
            xb = min(max(cells(W, pw, px + 1) - x0, 0), TILE[0])
            ya = min(max(cells(H, ph, py) - y0, 0), TILE[1])
            yb = min(max(cells(H, ph, py + 1) - y0, 0), TILE[1])
            s = [0, 0, 0, 0]
            px8 = tiles[(c, r)]
            for y in range(ya, yb):
                for x in range(xa, xb):
                    o = 4 * (y * TILE[0] + x)
                    for k in range(4):
                        s[k] += px8[o + k]
            n = (xb - xa) * (yb - ya)
            out[(px, py)] = tuple((v + n // 2) // n for v in s)
    return out


def histogram_check(r, store, info_tool, tmp):
    st, hdr, body = r.request('/api/histogram')
    h = json.loads(body) if st == 200 else {}
    bins = h.get('bins', [])
    check(st == 200 and len(bins) == 256, 'GET /api/histogram: %d, %d bins' % (st, len(bins)))
    if len(bins) != 256:
        return
    vox = h['dims'][0] * h['dims'][1] * h['dims'][2]
    check(sum(bins) == h['voxels'] == vox, 'histogram: bins sum to %d, voxels %d, level %d is '
          '%s = %d voxels' % (sum(bins), h['voxels'], h['level'], h['dims'], vox))
    # the same bins from the level exported by brickwall-info, and the range
    # from the finest level
    out = subprocess.run([info_tool, store], capture_output=True, text=True).stdout
    levels = [ln.split() for ln in out.splitlines() if re.match(r'^\s+\d+\s+\d+x\d+x\d+', ln)]
    finest = len(levels) - 1
    check(h['level'] < finest and 'replicated' in levels[h['level']][-1],
          'histogram level %d is replicated (%s)' % (h['level'], ' '.join(levels[h['level']])))
    def export(level):
        path = os.path.join(tmp, 'level%d.raw' % level)
        subprocess.run([info_tool, store, '--export', str(level), path], check=True,
                       capture_output=True)
        a = array.array('H')
        with open(path, 'rb') as f:
            a.frombytes(f.read())
        if sys.byteorder != 'little':
            a.byteswap()
        os.unlink(path)
        return a
    fin = export(finest)
    lo, hi = min(fin), max(fin)
    want = [0] * 256
    for v in export(h['level']):
        b = 0 if v <= lo or hi == lo else (v - lo) * 256 // (hi - lo)
        want[min(b, 255)] += 1
    check(bins == want, 'histogram equals the bins of the exported level %d over [%d, %d] '
          '(first differing bin: %s)' % (h['level'], lo, hi,
                                         next((i for i in range(256) if bins[i] != want[i]),
                                              None)))
    check(h['lo'] == lo and h['hi'] == hi, 'histogram range [%s, %s] is the finest level\'s '
          '[%d, %d]' % (h['lo'], h['hi'], lo, hi))


def session(np_, store, out, info_tool, cmd):
    r = Renderer(cmd)
    # the page
    st, hdr, body = r.request('/')
    page = body.decode(errors='replace')
    missing = [i for i in PAGE_IDS if ('id="%s"' % i) not in page]
    check(st == 200 and hdr.get('Content-Type', '').startswith('text/html') and not missing,
          'GET /: %d %s, %d bytes, editor elements missing: %s'
          % (st, hdr.get('Content-Type'), len(body), missing))
    check('http://' not in page.replace('http://HOST', '') and 'https://' not in page,
          'the page fetches nothing from elsewhere')
    st, _, body = r.request('/api/info')
    info = json.loads(body)
    check(st == 200 and info['canvas'] == list(CANVAS) and info['ranks'] == np_ and
          'RGBPoints' in info['tf'], 'GET /api/info: %s' % json.dumps(info)[:160])
    a = r.wait_picture(0)
    check(a['pictures'] >= 1 and len(a['ranks']) == np_ and
          sorted(int(x['rank']) for x in a['ranks']) == list(range(np_)),
          'GET /api/stats: frame %d, pass %d, %d pictures, %d rank rows'
          % (a['frame'], a['pass'], a['pictures'], len(a['ranks'])))
    a = r.wait_idle()
    pics = a['pictures']
    # an orbit, seen on the event stream
    ev = Events(r.base)
    check(ev.status == 200 and ev.ctype.startswith('text/event-stream'),
          'GET /api/events: %d %s' % (ev.status, ev.ctype))
    st, ans = r.command({'orbit': {'azimuth': 15, 'elevation': 5}})
    check(st == 200 and ans == {'ok': True}, 'POST orbit: %d %s' % (st, ans))
    a = r.wait_picture(pics)
    t_end = time.time() + 10
    while time.time() < t_end and not any(e['frame'] >= pics for _, e in ev.events):
        time.sleep(0.05)
    got = [e for _, e in ev.events]
    check(any(e['frame'] == pics and e['pass'] == 0 for e in got) and
          all(e['frame'] >= pics for e in got),
          'events after the orbit: %s' % got[:8])
    # refused commands: 400 with the console's error naming the field
    for bad, field in [({'orbit': {'azimuth': 'x'}}, 'azimuth'), ({'nosuch': 1}, 'nosuch'),
                       ({'zoom': 0}, 'zoom'), ('not json', 'JSON'), ('{"zoom":2}\n{"zoom":3}', 'byte')]:
        st, ans = r.command(bad)
        check(st == 400 and set(ans) == {'error'} and field in ans['error'],
              'POST %r: %d %s' % (bad, st, json.dumps(ans)[:120]))
    st, ans = r.command(b'{"snapshot":"' + b'a' * (16 << 20) + b'"}')
    check(st == 400 and 'longer than' in ans.get('error', ''),
          'POST of a 16 MiB body: %d %s' % (st, json.dumps(ans)[:100]))
    st, _, body = r.request('/api/command', '{"zoom":1.1}',
                            headers={'Origin': 'http://elsewhere.example'})
    check(st == 403, 'POST from another Origin: %d %s' % (st, body[:80]))
    st, _, _ = r.request('/api/command')
    st2, _, _ = r.request('/nosuch')
    check(st == 405 and st2 == 404, 'GET /api/command: %d, GET /nosuch: %d' % (st, st2))
    malformed(r.http, out)
    # a record from the control room lands in --out, under the name given
    st, ans = r.command({'record': 'from_http.json'})
    st2, ans2 = r.command({'record': None})
    check(st == 200 and st2 == 200 and os.path.isfile(os.path.join(out, 'from_http.json')),
          'POST record "from_http.json": %d %s, then null: %d, written in --out' % (st, ans, st2))
    st, _, body = r.request('/api/info')
    st2, ans = r.command({'stats': True})
    check(st == 200 and st2 == 200 and 'ranks' in ans,
          'still serving after the malformed requests: GET /api/info %d, POST stats %d'
          % (st, st2))
    # the console, when there is one, keeps its own answers
    if r.control:
        s = socket.create_connection(('127.0.0.1', r.control), timeout=30)
        s.sendall(b'{"stats":true}\n')
        st, ans = r.command({'sampling': 1})
        buf = b''
        while b'\n' not in buf:
            d = s.recv(65536)
            if not d:
                break
            buf += d
        cons = json.loads(buf.split(b'\n')[0])
        check(st == 200 and ans == {'ok': True} and 'pictures' in cons,
              'console and control room side by side: HTTP %s, console %s'
              % (ans, json.dumps(cons)[:60]))
        # several stats lines in one batch: each its own stats answer, in
        # its place (and HTTP stats requests at the same time)
        rest = buf.split(b'\n', 1)[1]
        s.sendall(b'{"stats":true}\n{"stats":true}\n{"zoom":1.01}\n{"stats":true}\n')
        par = []
        ths = [threading.Thread(target=lambda: par.append(r.stats())) for _ in range(3)]
        for t in ths:
            t.start()
        got = []
        while len(got) < 4:
            while b'\n' not in rest:
                d = s.recv(65536)
                if not d:
                    break
                rest += d
            if b'\n' not in rest:
                break
            line, rest = rest.split(b'\n', 1)
            got.append(json.loads(line))
        for t in ths:
            t.join(30)
        kinds = ['stats' if 'pictures' in g else json.dumps(g) for g in got]
        check(kinds == ['stats', 'stats', '{"ok": true}', 'stats'] and len(par) == 3 and
              all('pictures' in p for p in par),
              'pipelined stats lines answered in place: %s; 3 HTTP stats at once: %d'
              % (kinds, sum('pictures' in p for p in par)))
        s.close()
    # the preview: the last picture, the whole wall scaled to 1024 wide
    a = r.wait_idle()
    frame = a['pictures'] - 1
    st, hdr, body = r.request('/api/preview')
    path = os.path.join(out, 'preview.png')
    with open(path, 'wb') as f:
        f.write(body)
    pw = PREVIEW_MAX_W
    ph = (2 * CANVAS[1] * pw + CANVAS[0]) // (2 * CANVAS[0])
    ok = st == 200 and hdr.get('Content-Type') == 'image/png' and body[:8] == b'\x89PNG\r\n\x1a\n'
    w = h = 0
    if ok:
        w, h, px = png_pixels(path)
    check(ok and (w, h) == (pw, ph), 'GET /api/preview: %d, %dx%d PNG (want %dx%d)'
          % (st, w, h, pw, ph))
    if not ok or (w, h) != (pw, ph):
        return
    lit = sum(1 for i in range(0, len(px), 4) if px[i:i + 3] != b'\0\0\0' and
              tuple(px[i:i + 4]) != BEZEL)
    check(lit > pw * ph // 20, 'preview: %d of %d pixels show the volume' % (lit, pw * ph))
    tiles = {}
    for c in range(2):
        for rr in range(2):
            tw, th, tp = png_pixels(os.path.join(out, 'tile_c%d_r%d_%05d.png' % (c, rr, frame)))
            tiles[(c, rr)] = tp
    want = expected_preview(tiles, pw, ph)
    bad = [(x, y) for (x, y), v in want.items() if tuple(px[4 * (y * pw + x):4 * (y * pw + x) + 4]) != v]
    check(not bad, 'preview equals the box-filtered tiles of picture %d and the bezels '
          '(%d pixels differ, first %s)' % (frame, len(bad), bad[:3]))
    histogram_check(r, store, info_tool, out)
    # quit: answered, then the renderer ends and so does the event stream
    ev2 = Events(r.base)
    st, ans = r.command({'quit': True})
    check(st == 200 and ans == {'ok': True}, 'POST quit: %d %s' % (st, ans))
    rc = r.wait_exit()
    t_end = time.time() + 10
    while time.time() < t_end and not ev2.ended:
        time.sleep(0.05)
    check(rc == 0, 'renderer exits 0 after quit (%s)' % ''.join(r.err).strip()[-300:])
    check(ev2.ended, 'the event stream ends with the session')


def token_session(cmd):
    """COMMAND listens beyond loopback (--http 0.0.0.0:0): it must print the
    token it made; every path refuses a request without it (401) and
    answers one with it (header or query); quit with it ends the session."""
    r = Renderer(cmd)
    t_end = time.time() + 30
    tok = None
    while time.time() < t_end and not tok:
        m = re.search(r'http token ([0-9a-f]{32}) \(open http://HOST:(\d+)/\?token=\1\)',
                      ''.join(r.err))
        tok = m and m.group(1)
        time.sleep(0.05)
    check(bool(tok), 'beyond loopback a token is made and printed: %r' % (tok,))
    if not tok:
        return
    no = [r.request(p)[0] for p in ['/', '/api/info', '/api/stats', '/api/histogram', '/nosuch']]
    no.append(r.request('/api/command', '{"quit":true}')[0])
    no.append(r.request('/api/info?token=' + tok[:-1] + 'x')[0])
    no.append(r.request('/api/info', headers={'Authorization': 'Bearer ' + tok[::-1]})[0])
    check(no == [401] * 8, 'without the token (or with a wrong one) every path answers 401: %s'
          % no)
    st, _, page = r.request('/?token=' + tok)
    st2, _, _ = r.request('/api/info', headers={'Authorization': 'Bearer ' + tok})
    st3, _, _ = r.request('/api/histogram', headers={'X-Brickwall-Token': tok})
    check(st == 200 and b'<html' in page.lower() and st2 == 200 and st3 == 200,
          'with the token: the page %d (?token=), /api/info %d (Bearer), /api/histogram %d '
          '(X-Brickwall-Token)' % (st, st2, st3))
    st, _, body = r.request('/api/command?token=' + tok, '{"quit":true}')
    check(st == 200 and json.loads(body) == {'ok': True}, 'POST quit with the token: %d %s'
          % (st, body[:60]))
    rc = r.wait_exit()
    check(rc == 0, 'renderer exits 0 after quit (%s)' % rc)


if __name__ == '__main__':
    args = sys.argv[1:]
    k = args.index('--')
    what, cmd = args[:k], args[k + 1:]
    if what[0] == 'session':
        try:
            session(int(what[1]), what[2], what[3], what[4], cmd)
        except Exception as e:   # a broken session is a failure, never a hang
            check(False, 'session: %s: %s' % (type(e).__name__, e))
        sys.exit(1 if fails else 0)
    if what[0] == 'token':
        try:
            token_session(cmd)
        except Exception as e:   # a broken session is a failure, never a hang
            check(False, 'token session: %s: %s' % (type(e).__name__, e))
        sys.exit(1 if fails else 0)
    sys.exit('usage: see the file header')
