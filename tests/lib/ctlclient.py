"""ctlclient.py - drives brickwall-render --control for tests/control.sh and
perf/lod.sh.  Standard library only.

  ctlclient.py session stdin|tcp OUTDIR CSV -- COMMAND...
      starts COMMAND (a brickwall-render with --control stdin, or
      --control tcp:127.0.0.1:0 whose port it reads from stderr), runs the
      checks below against it and prints PASS/FAIL lines; exit 1 on a FAIL.
  ctlclient.py latency stdin|tcp N CSVOUT -- COMMAND...
      N orbit commands, each timed from the write to the stats answer that
      reports pass 0 of the new picture done; writes one CSV row per command.
  ctlclient.py abort stdin|tcp N CSVOUT -- COMMAND...
      N commands sent while a picture refines, each timed from the write to
      its answer (every rank has stopped the pass by then).

Every wait has a deadline: nothing here can hang a test run.
"""
import csv
import json
import os
import re
import socket
import struct
import subprocess
import sys
import time
import zlib

DEADLINE = 120.0


class Session:
    def __init__(self, mode, cmd):
        self.mode = mode
        self.t_end = time.time() + DEADLINE
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, bufsize=0)
        self.buf = b''
        if mode == 'tcp':
            port = None
            err = b''
            while port is None and time.time() < self.t_end:
                line = self.p.stderr.readline()
                if not line:
                    raise RuntimeError('renderer ended before saying its port: %r' % err)
                err += line
                m = re.search(rb'control on port (\d+)', line)
                if m:
                    port = int(m.group(1))
            self.sock = socket.create_connection(('127.0.0.1', port), timeout=DEADLINE)
        self.lines = 0

    def send_raw(self, data):
        if self.mode == 'tcp':
            self.sock.sendall(data)
        else:
            self.p.stdin.write(data)
            self.p.stdin.flush()

    def send(self, obj):
        self.send_raw((obj if isinstance(obj, str) else json.dumps(obj)).encode() + b'\n')

    def answer(self):
        while b'\n' not in self.buf:
            if time.time() > self.t_end:
                raise RuntimeError('no answer before the deadline')
            if self.mode == 'tcp':
                d = self.sock.recv(65536)
            else:
                d = os.read(self.p.stdout.fileno(), 65536)
            if not d:
                raise RuntimeError('the renderer closed the channel')
            self.buf += d
        line, self.buf = self.buf.split(b'\n', 1)
        return json.loads(line)

    def ask(self, obj):
        self.send(obj)
        return self.answer()

    def close(self):
        if self.mode == 'tcp':
            self.sock.close()
        else:
            self.p.stdin.close()
        try:
            rc = self.p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.p.kill()
            rc = 'killed'
        err = self.p.stderr.read().decode(errors='replace')
        return rc, err


def png_pixels(path):
    d = open(path, 'rb').read()
    i = 8
    idat = b''
    while i < len(d):
        n, = struct.unpack('>I', d[i:i + 4])
        t = d[i + 4:i + 8]
        if t == b'IHDR':
            w, h, bits, ct = struct.unpack('>IIBB', d[i + 8:i + 18])
        if t == b'IDAT':
            idat += d[i + 8:i + 8 + n]
        i += 12 + n
    raw = zlib.decompress(idat)
    bpp = 4 * bits // 8
    stride = w * bpp
    out = bytearray()
    prev = bytearray(stride)
    p = 0
    for y in range(h):
        f = raw[p]
        line = bytearray(raw[p + 1:p + 1 + stride])
        p += 1 + stride
        for x in range(stride):
            a = line[x - bpp] if x >= bpp else 0
            b = prev[x]
            c = prev[x - bpp] if x >= bpp else 0
            if f == 1:
                line[x] = (line[x] + a) & 255
            elif f == 2:
                line[x] = (line[x] + b) & 255
            elif f == 3:
                line[x] = (line[x] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out += line
        prev = line
    return w, h, bytes(out)


def stats_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def wait_frame(s, frame):
    """Asks for stats until picture `frame` is complete."""
    while True:
        a = s.ask({'stats': True})
        if 'pictures' in a and a['pictures'] > frame:
            return a
        time.sleep(0.01)


fails = 0


def check(ok, what):
    global fails
    print(('PASS ' if ok else 'FAIL ') + what)
    sys.stdout.flush()
    if not ok:
        fails += 1


def session(mode, out, csvpath, cmd):
    s = Session(mode, cmd)
    a = wait_frame(s, 0)
    check(a['frame'] == 0 and len(a['ranks']) >= 1, 'first picture done, stats answer %s'
          % json.dumps(a)[:120])
    nranks = len(a['ranks'])
    # orbit: a new picture
    check(s.ask({'orbit': {'azimuth': 10, 'elevation': 0}}) == {'ok': True}, 'orbit answered ok')
    a = wait_frame(s, 1)
    check(a['frame'] == 1, 'orbit gives picture 1')
    f1 = os.path.join(out, 'tile_c0_r0_00001.png')
    f0 = os.path.join(out, 'tile_c0_r0_00000.png')
    check(os.path.exists(f1) and png_pixels(f1)[2] != png_pixels(f0)[2],
          'picture 1 written and differs from picture 0')
    # --motion-scale 2 (the default): pass 0 after a camera command is drawn
    # in 2x2 blocks; pass 0 of the first picture (no move) is not
    def blocky(path):
        w, h, px = png_pixels(path)
        for y in range(0, h - 1, 2):
            for x in range(0, w - 1, 2):
                q = px[(y * w + x) * 4:(y * w + x) * 4 + 4]
                for dy, dx in ((0, 1), (1, 0), (1, 1)):
                    o = ((y + dy) * w + x + dx) * 4
                    if px[o:o + 4] != q:
                        return False
        return True
    p1 = os.path.join(out, 'tile_c0_r0_00001_p0.png')
    p0 = os.path.join(out, 'tile_c0_r0_00000_p0.png')
    if os.path.exists(p1) and os.path.exists(p0):
        check(blocky(p1) and not blocky(p0),
              'motion scale: pass 0 after the orbit in 2x2 blocks, the first picture\'s not')
        # snapshot of the current complete picture
    check(s.ask({'snapshot': 'snap'}) == {'ok': True}, 'snapshot answered ok')
    a = s.ask({'stats': True})
    snap = os.path.join(out, 'snap_c0_r0.png')
    check(os.path.exists(snap) and png_pixels(snap)[2] == png_pixels(f1)[2],
          'snapshot equals the last picture')
    # a TF change and a sampling change fetch nothing
    tf = {'RGBPoints': [0, 0, 0, 1, 40000, 1, 1, 0, 65535, 1, 0, 0],
          'Points': [0, 0, 0.5, 0, 65535, 0.6, 0.5, 0]}
    check(s.ask({'tf': tf}) == {'ok': True}, 'tf answered ok')
    a = wait_frame(s, 2)
    fetched = sum(int(r['ram_misses']) + int(r['dev_misses']) for r in a['ranks'])
    check(fetched == 0, 'tf change: %d bricks fetched or uploaded (want 0)' % fetched)
    check(s.ask({'sampling': 2}) == {'ok': True}, 'sampling answered ok')
    a = wait_frame(s, 3)
    fetched = sum(int(r['ram_misses']) + int(r['dev_misses']) for r in a['ranks'])
    check(fetched == 0, 'sampling change: %d bricks fetched or uploaded (want 0)' % fetched)
    # recording the steered camera, and a clip box
    rec = os.path.join(out, 'rec.json')
    check(s.ask({'record': rec}) == {'ok': True}, 'record answered ok')
    pics = s.ask({'stats': True})['pictures']
    check(s.ask({'clip': {'box': [0, 0, 0, 64, 128, 128]}}) == {'ok': True}, 'clip answered ok')
    wait_frame(s, pics)
    check(s.ask({'orbit': {'azimuth': -10}}) == {'ok': True}, 'orbit while recording')
    wait_frame(s, pics + 1)
    check(s.ask({'record': None}) == {'ok': True}, 'record stopped')
    ok = False
    try:
        keys = json.load(open(rec))['keyframes']
        ok = len(keys) >= 2 and keys[0]['time'] == 0 and keys[-1]['time'] == 1
    except (OSError, ValueError, KeyError):
        pass
    check(ok, 'the recording is a --path file with keyframes from 0 to 1')
    fc = os.path.join(out, 'tile_c0_r0_%05d.png' % pics)
    check(os.path.exists(fc) and png_pixels(fc)[2] != png_pixels(f1)[2], 'the clipped picture differs')
    check(s.ask({'clip': {'box': None}}) == {'ok': True}, 'clip removed')
    wait_frame(s, pics + 2)
    # malformed lines: each an error, the session goes on
    bad = ['', 'not json', '{', '[]', '42', '{"orbit":5}', '{"zoom":"x"}', '{"zoom":NaN}',
           '{"zoom":1e400}', '{"zoom":0}', '{"sampling":-1}', '{"lod_error":1e9}',
           '{"nosuch":1}', '{"orbit":{"azimuth":1,"x":2}}', '{"zoom":2,"pan":[1,2]}',
           '{"snapshot":"../etc"}', '{"pan":[1]}', '{"quit":false}',
           '{"camera":{"position":[0,0,0],"focal_point":[0,0,0],"view_up":[0,0,1]}}',
           '{"clip":{"box":[1,2,3]}}']
    nerr = 0
    for b in bad:
        a = s.ask(b)
        nerr += 'error' in a and isinstance(a['error'], str) and len(a['error']) > 0
    s.send_raw(b'\xff\xfe{"zoom":2}\x00\n')
    a = s.answer()
    nerr += 'error' in a
    s.send_raw(b'{"snapshot":"' + b'a' * (1 << 20) + b'"}\n')
    a = s.answer()
    nerr += 'error' in a
    check(nerr == len(bad) + 2, '%d malformed lines, %d error answers' % (len(bad) + 2, nerr))
    a = s.ask({'stats': True})
    check('frame' in a, 'still serving after the malformed lines')
    # a command during refinement ends the pass on every rank; the next
    # picture starts again at pass 0
    before = len(stats_rows(csvpath))
    pics = s.ask({'stats': True})['pictures']
    s.send({'orbit': {'azimuth': 5}})
    time.sleep(0.05)
    s.send({'orbit': {'azimuth': 5}})
    check(s.answer() == {'ok': True} and s.answer() == {'ok': True}, 'two quick orbits ok')
    a = wait_frame(s, pics)
    while True:   # until idle: the count stays put
        time.sleep(0.3)
        b = s.ask({'stats': True})
        if b['pictures'] == a['pictures']:
            break
        a = b
    rows = stats_rows(csvpath)[before:]
    passes = [int(r['pass']) for r in rows if int(r['rank']) == 0]
    deepest = max(passes) if passes else 0
    restarted = any(passes[i] == 0 and 0 <= passes[i - 1] < deepest for i in range(1, len(passes)))
    check(deepest > 0, 'pictures have several passes (deepest %d): %s' % (deepest, passes))
    check(restarted, 'a pass interrupted before the deepest is followed by pass 0: %s' % passes)
    frames = {}
    for r in rows:
        frames.setdefault((r['frame'], r['pass']), set()).add(r['rank'])
    check(all(len(v) == nranks for v in frames.values()),
          'every rank wrote a row for every pass (%d ranks)' % nranks)
    check(s.ask({'quit': True}) == {'ok': True}, 'quit answered ok')
    rc, err = s.close()
    check(rc == 0, 'renderer exits 0 after quit (%s)' % err.strip()[-200:])
    return fails


def latency(mode, n, csvout, cmd):
    s = Session(mode, cmd)
    a = wait_frame(s, 0)
    frame = a['frame']
    rows = []
    for i in range(n):
        t0 = time.time()
        s.send({'orbit': {'azimuth': 2, 'elevation': 0}})
        assert s.answer() == {'ok': True}
        frame += 1
        while True:
            a = s.ask({'stats': True})
            if a['frame'] >= frame:   # pass 0 (at least) of the new picture published
                break
        rows.append((i, time.time() - t0))
        wait_frame(s, frame)
    s.ask({'quit': True})
    s.close()
    with open(csvout, 'w') as f:
        f.write('command,seconds\n')
        for i, t in rows:
            f.write('%d,%.6f\n' % (i, t))
    ts = sorted(t for _, t in rows)
    print('median %.4f s over %d commands' % (ts[len(ts) // 2], len(ts)))
    return 0


def abort(mode, n, csvout, cmd):
    """A command sent while a picture refines: time from writing it to its
    answer, which comes once every rank has stopped the pass (the abort
    landing, the launches already queued, and the sync)."""
    s = Session(mode, cmd)
    a = wait_frame(s, 0)
    rows = []
    for i in range(n):
        s.send({'orbit': {'azimuth': 3, 'elevation': 0}})
        assert s.answer() == {'ok': True}
        time.sleep(0.3)          # the new picture is refining now
        busy = s.ask({'stats': True})
        t0 = time.time()
        s.send({'zoom': 1.001})
        assert s.answer() == {'ok': True}
        refining = busy['frame'] == busy['pictures']   # its passes are under way
        rows.append((i, time.time() - t0, refining))
        wait_frame(s, s.ask({'stats': True})['pictures'])
    s.ask({'quit': True})
    s.close()
    with open(csvout, 'w') as f:
        f.write('command,seconds,refining\n')
        for i, t, r in rows:
            f.write('%d,%.6f,%d\n' % (i, t, r))
    ts = sorted(t for _, t, r in rows if r)
    if ts:
        print('median %.4f s over %d commands sent while refining' % (ts[len(ts) // 2], len(ts)))
    return 0


if __name__ == '__main__':
    args = sys.argv[1:]
    k = args.index('--')
    what, cmd = args[:k], args[k + 1:]
    if what[0] == 'session':
        sys.exit(1 if session(what[1], what[2], what[3], cmd) else 0)
    if what[0] == 'latency':
        sys.exit(latency(what[1], int(what[2]), what[3], cmd))
    if what[0] == 'abort':
        sys.exit(abort(what[1], int(what[2]), what[3], cmd))
    sys.exit('usage: see the file header')
