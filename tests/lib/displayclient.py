"""displayclient.py - drives brickwall-render --display under Xvfb for
tests/display.sh.  Standard library only; the X tools are Debian's.

  displayclient.py session NP BUILD STORE OUTDIR WALL -- COMMAND...
      starts Xvfb on a free display (-displayfd), then COMMAND (a
      brickwall-render with --display --control stdin --progressive on that
      display) and checks, printing PASS/FAIL lines (exit 1 on a FAIL):
      - each window, cut from a screenshot of the screen (import) at the
        position the wall gives it, equals the tile PNG of the picture just
        completed, pixel for pixel (brickwall-compare), and differs from
        the tile of pass 0 (so the check can fail);
      - keys on rank 0's first window (xdotool, XTEST): Right orbits (a new
        picture, different from the last), and a console orbit of -5
        degrees brings back the first picture; + zooms, a console zoom of
        1/1.25 undoes it; Down and - are undone by an elevation of +5 and a
        zoom of 1.25; after Right and at the end the windows equal the
        new tiles;
      - the swap log (each rank's "display: frame F pass P: N windows, ready
        R, swap S to E" lines): every rank swapped the same passes in the
        same order, the windows of each swap add up to the wall's tiles,
        and no rank began a swap before every rank had that pass ready;
      - q on the first window ends the session with exit 0.

Every wait has a deadline: nothing here can hang a test run.
"""
import json
import os
import re
import subprocess
import sys
import time

DEADLINE = 150.0


def fail(msg):
    print('FAIL ' + msg)
    return 1


def start_xvfb(w, h):
    r, wfd = os.pipe()
    p = subprocess.Popen(['Xvfb', '-displayfd', str(wfd), '-screen', '0', '%dx%dx24' % (w, h),
                          '-nolisten', 'tcp'], pass_fds=(wfd,), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    os.close(wfd)
    num = b''
    t_end = time.time() + 30
    while not num.endswith(b'\n') and time.time() < t_end:
        d = os.read(r, 64)
        if not d:
            break
        num += d
    os.close(r)
    if not num.strip():
        p.kill()
        raise RuntimeError('Xvfb did not start')
    return p, ':' + num.decode().strip()


class Renderer:
    def __init__(self, cmd, env, errpath):
        self.t_end = time.time() + DEADLINE
        self.err = open(errpath, 'wb')
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=self.err, env=env, bufsize=0)
        self.buf = b''

    def send(self, obj):
        self.p.stdin.write(json.dumps(obj).encode() + b'\n')
        self.p.stdin.flush()

    def answer(self):
        while b'\n' not in self.buf:
            if time.time() > self.t_end:
                raise RuntimeError('no answer before the deadline')
            d = os.read(self.p.stdout.fileno(), 65536)
            if not d:
                raise RuntimeError('the renderer closed its output')
            self.buf += d
        line, self.buf = self.buf.split(b'\n', 1)
        return json.loads(line)

    def wait_pictures(self, n):
        """Asks for stats until n pictures are complete (then the windows
        show the last one: a pass is swapped before its sync)."""
        while time.time() < self.t_end:
            self.send({'stats': True})
            a = self.answer()
            if a.get('pictures', -1) >= n:
                return a
            time.sleep(0.1)
        raise RuntimeError('picture %d did not complete before the deadline' % n)


def wall_geometry(path):
    with open(path) as f:
        wall = json.load(f)
    cols, rows = wall['tiles']
    tw, th = wall['tile_px']
    pos = {}
    for c in range(cols):
        for r in range(rows):
            pos[(c, r)] = (c * tw, r * th)
    for d in wall.get('displays', []):
        if 'window' in d:
            pos[tuple(d['tile'])] = tuple(d['window'])
    return cols, rows, tw, th, pos


def max_abs(build, a, b):
    out = subprocess.run([os.path.join(build, 'brickwall-compare'), a, b],
                         capture_output=True, text=True, timeout=60)
    m = re.search(r'max_abs=([0-9.eE+-]+)', out.stdout)
    if out.returncode != 0 or not m:
        raise RuntimeError('brickwall-compare %s %s: %s %s' % (a, b, out.stdout, out.stderr))
    return float(m.group(1))


def screenshots(env, geom, shotdir, tag):
    cols, rows, tw, th, pos = geom
    whole = os.path.join(shotdir, 'screen_%s.png' % tag)
    subprocess.run(['import', '-window', 'root', whole], env=env, check=True, timeout=60)
    shots = {}
    for (c, r), (x, y) in pos.items():
        p = os.path.join(shotdir, 'win_c%d_r%d_%s.png' % (c, r, tag))
        subprocess.run(['import', '-window', 'root', '-crop', '%dx%d+%d+%d' % (tw, th, x, y),
                        '+repage', p], env=env, check=True, timeout=60)
        shots[(c, r)] = p
    return shots


def check_windows(build, env, geom, outdir, frame, tag, fails):
    shots = screenshots(env, geom, outdir, tag)
    bad = []
    for (c, r), p in sorted(shots.items()):
        tile = os.path.join(outdir, 'tile_c%d_r%d_%05d.png' % (c, r, frame))
        e = max_abs(build, p, tile)
        if e != 0:
            bad.append('c%d_r%d max_abs %g' % (c, r, e))
    if bad:
        fails.append(1)
        print('FAIL %s: windows differ from the tiles of frame %d: %s' % (tag, frame,
                                                                          ', '.join(bad)))
    else:
        print('PASS %s: every window (%d) equals its tile of frame %d pixel for pixel' %
              (tag, len(shots), frame))
    return shots


def focus_key(env, key):
    ids = subprocess.run(['xdotool', 'search', '--name', '^brickwall tile c0 r0$'], env=env,
                         capture_output=True, text=True, timeout=30).stdout.split()
    if len(ids) != 1:
        raise RuntimeError('expected one window "brickwall tile c0 r0", found %r' % ids)
    subprocess.run(['xdotool', 'windowfocus', '--sync', ids[0]], env=env, check=True,
                   timeout=30)
    subprocess.run(['xdotool', 'key', key], env=env, check=True, timeout=30)


SWAP = re.compile(r'^(?:\[rank (\d+)\] )?display: frame (\d+) pass (\d+): (\d+) windows, '
                  r'ready ([0-9.]+), swap ([0-9.]+) to ([0-9.]+)$')


def check_swaps(errpath, np, ntiles, fails):
    per = {}
    with open(errpath, errors='replace') as f:
        for line in f:
            m = SWAP.match(line.strip())
            if m:
                r = int(m.group(1) or 0)
                per.setdefault(r, []).append((int(m.group(2)), int(m.group(3)), int(m.group(4)),
                                              float(m.group(5)), float(m.group(6))))
    if sorted(per) != list(range(np)):
        fails.append(1)
        print('FAIL swap log: ranks %s logged swaps, expected 0..%d' % (sorted(per), np - 1))
        return
    seqs = {r: [(f, p) for f, p, _, _, _ in v] for r, v in per.items()}
    if any(s != seqs[0] for s in seqs.values()):
        fails.append(1)
        print('FAIL swap log: the ranks swapped different passes: %r' % seqs)
        return
    early = []
    for k in range(len(seqs[0])):
        wins = sum(per[r][k][2] for r in per)
        ready = max(per[r][k][3] for r in per)
        start = min(per[r][k][4] for r in per)
        if wins != ntiles:
            early.append('swap %d: %d windows, not %d' % (k, wins, ntiles))
        if start < ready:
            early.append('swap %d (frame %d pass %d): a rank began at %.6f before another was '
                         'ready at %.6f' % ((k,) + seqs[0][k] + (start, ready)))
    if early:
        fails.append(1)
        print('FAIL swap log: ' + '; '.join(early))
    else:
        print('PASS swap log: %d swaps, the same passes in the same order on %d rank(s), every '
              'swap begun after every rank had its pass ready' % (len(seqs[0]), np))


def session(np, build, store, outdir, wallpath, cmd):
    fails = []
    geom = wall_geometry(wallpath)
    cols, rows, tw, th, pos = geom
    sw = max(x + tw for x, _ in pos.values()) + 64
    sh = max(y + th for _, y in pos.values()) + 64
    xvfb, disp = start_xvfb(sw, sh)
    env = dict(os.environ, DISPLAY=disp)
    errpath = os.path.join(outdir, 'stderr.log')
    os.makedirs(outdir, exist_ok=True)
    rend = None
    try:
        rend = Renderer(cmd, env, errpath)
        rend.wait_pictures(1)
        shots = check_windows(build, env, geom, outdir, 0, 'first picture', fails)
        p0 = os.path.join(outdir, 'tile_c0_r0_00000_p0.png')
        if max_abs(build, shots[(0, 0)], p0) == 0:
            fails.append(1)
            print('FAIL first picture: the window equals pass 0 too (the check cannot fail)')
        # Right: an orbit from the key path; the console's -5 undoes it
        focus_key(env, 'Right')
        rend.wait_pictures(2)
        check_windows(build, env, geom, outdir, 1, 'after Right', fails)
        e = max_abs(build, os.path.join(outdir, 'tile_c0_r0_00001.png'),
                    os.path.join(outdir, 'tile_c0_r0_00000.png'))
        if e == 0:
            fails.append(1)
            print('FAIL after Right: the picture did not change')
        else:
            print('PASS after Right: the picture changed (max_abs %g)' % e)
        rend.send({'orbit': {'azimuth': -5, 'elevation': 0}})
        if rend.answer() != {'ok': True}:
            fails.append(1)
            print('FAIL the console orbit was refused')
        rend.wait_pictures(3)
        back = [max_abs(build, os.path.join(outdir, 'tile_c%d_r%d_00002.png' % t),
                        os.path.join(outdir, 'tile_c%d_r%d_00000.png' % t)) for t in pos]
        if max(back) > 2.0 / 255:
            fails.append(1)
            print('FAIL Right then a console orbit of -5 degrees: not the first picture '
                  '(max_abs %g)' % max(back))
        else:
            print('PASS Right is the console\'s orbit of 5 degrees: undone by -5 (max_abs %g)'
                  % max(back))
        # +: a zoom of 1.25, undone by the console's 1/1.25
        focus_key(env, 'plus')
        rend.wait_pictures(4)
        rend.send({'zoom': 0.8})
        rend.answer()
        rend.wait_pictures(5)
        back = [max_abs(build, os.path.join(outdir, 'tile_c%d_r%d_00004.png' % t),
                        os.path.join(outdir, 'tile_c%d_r%d_00002.png' % t)) for t in pos]
        big = max_abs(build, os.path.join(outdir, 'tile_c0_r0_00003.png'),
                      os.path.join(outdir, 'tile_c0_r0_00002.png'))
        if max(back) > 2.0 / 255 or big == 0:
            fails.append(1)
            print('FAIL + then a console zoom of 0.8: max_abs %g back, %g zoomed' %
                  (max(back), big))
        else:
            print('PASS + is the console\'s zoom of 1.25 (undone by 0.8: max_abs %g)' %
                  max(back))
        # Down and -, each undone by the console's elevation +5 and zoom 1.25
        for key, undo, k in (('Down', {'orbit': {'azimuth': 0, 'elevation': 5}}, 5),
                             ('minus', {'zoom': 1.25}, 7)):
            focus_key(env, key)
            rend.wait_pictures(k + 1)
            rend.send(undo)
            rend.answer()
            rend.wait_pictures(k + 2)
            back = [max_abs(build, os.path.join(outdir, 'tile_c%d_r%d_%05d.png' % (t + (k + 1,))),
                            os.path.join(outdir, 'tile_c%d_r%d_00004.png' % t)) for t in pos]
            moved = max_abs(build, os.path.join(outdir, 'tile_c0_r0_%05d.png' % k),
                            os.path.join(outdir, 'tile_c0_r0_00004.png'))
            if max(back) > 2.0 / 255 or moved == 0:
                fails.append(1)
                print('FAIL %s then the console\'s %s: max_abs %g back, %g moved' %
                      (key, json.dumps(undo), max(back), moved))
            else:
                print('PASS %s is undone by the console\'s %s (max_abs %g)' %
                      (key, json.dumps(undo), max(back)))
        check_windows(build, env, geom, outdir, 8, 'after Down, - and their undoing', fails)
        focus_key(env, 'q')
        try:
            rc = rend.p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            rc = None
        if rc == 0:
            print('PASS q on the first window: the renderer exited 0')
        else:
            fails.append(1)
            print('FAIL q on the first window: exit %r' % rc)
        rend.err.flush()
        check_swaps(errpath, np, cols * rows, fails)
    except (RuntimeError, subprocess.SubprocessError, OSError, ValueError) as e:
        fails.append(1)
        print('FAIL %s' % e)
    finally:
        if rend and rend.p.poll() is None:
            rend.p.kill()
            rend.p.wait()
        xvfb.terminate()
        try:
            xvfb.wait(timeout=10)
        except subprocess.TimeoutExpired:
            xvfb.kill()
    if fails:
        with open(errpath, errors='replace') as f:
            tail = f.readlines()[-15:]
        for line in tail:
            print('  stderr: ' + line.rstrip())
    return 1 if fails else 0


def main(argv):
    if len(argv) < 8 or argv[0] != 'session' or argv[6] != '--':
        sys.stderr.write(__doc__)
        return 2
    return session(int(argv[1]), argv[2], argv[3], argv[4], argv[5], argv[7:])


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
