#!/usr/bin/python3
"""tests/lib/corrupt.py - the Python half of tests/corrupt.sh (standard
library only).

  corrupt.py damage BRICKS SUMMARY SEED N PARENT
      BRICKS is `brickwall-info STORE --bricks` output, SUMMARY
      `brickwall-info STORE`'s.  Flips 1-3 random
      bits in each of N random finest-level bricks drawn from the shards
      (as many shards as N allows, the brighter half of the bricks so the
      damage shows), and with PARENT=1 also in the parent of the first one
      when it lies in a shard.  Prints the damaged ids, one a line.
  corrupt.py flip BRICKS ID...
      Flips one random bit in each named brick.
  corrupt.py expect BRICKS SUMMARY DAMAGED LEVEL
      The lines a render of fixed level LEVEL drawing every brick of the
      level must report: each damaged brick of LEVEL and each damaged
      ancestor met on the way up to an intact one, as "id standin" (standin
      -1: none).
  corrupt.py pixels BRICKS SUMMARY WALL CAMERA FRAMES FRAME DAMAGED REF OUT
                    [LEVEL=DIR...]
      Compares tiles of frame FRAME: every pixel outside the screen
      rectangles of the damaged bricks drawn (DAMAGED: "id standin" lines;
      the rectangle: the brick's data box grown by one of its voxels,
      projected, plus 2 pixels) must equal REF exactly; inside, OUT must
      not be empty where REF is not, and must differ from REF by no more
      than the render at the stand-in's level (LEVEL=DIR) does there,
      +25% + 2/255 (a brick drawn empty: neither).  Prints the measured
      numbers, "N changed" among them.
  corrupt.py rgbsum DIR...
      The sum of the R, G and B bytes of each DIR's tile_*.png files.
Exit 0 when the checks hold, 1 with a message otherwise.
"""
import glob
import json
import math
import random
import struct
import sys
import zlib


def read_bricks(path):
    bricks = {}
    with open(path) as f:
        head = f.readline().split()
        for line in f:
            v = line.split()
            if not v:
                continue
            d = dict(zip(head, v))
            b = {k: int(d[k]) for k in ("id", "level", "gx", "gy", "gz", "shard", "offset",
                                        "size", "vmin", "vmax")}
            b["file"] = d["file"]
            bricks[b["id"]] = b
    return bricks


def read_summary(path):
    """(brick edge, spacing[3], level dims list)"""
    levels, brick, spacing = [], None, None
    with open(path) as f:
        for line in f:
            v = line.split()
            if not v:
                continue
            if v[0] == "brick":
                brick = int(v[1])
            elif v[0] == "spacing":
                spacing = [float(x) for x in v[1:4]]
            elif len(v) >= 3 and v[0].isdigit() and "x" in v[1]:
                levels.append([int(x) for x in v[1].split("x")])
    return brick, spacing, levels


def bricks_along(n, b):
    return 1 if n <= b else (n - 1 + (b - 2)) // (b - 1)


def parent(bricks, levels, bsize, bid):
    """octree.h oct_parent: g/2 along halved axes, clamped."""
    b = bricks[bid]
    l = b["level"]
    if l == 0:
        return -1
    g = [b["gx"], b["gy"], b["gz"]]
    for a in range(3):
        if levels[l - 1][a] < levels[l][a]:
            g[a] //= 2
        g[a] = min(g[a], bricks_along(levels[l - 1][a], bsize) - 1)
    for c in bricks.values():
        if c["level"] == l - 1 and [c["gx"], c["gy"], c["gz"]] == g:
            return c["id"]
    raise SystemExit("no parent for brick %d" % bid)


def flip_bits(b, n, rng):
    with open(b["file"], "r+b") as f:
        for _ in range(n):
            at = b["offset"] + rng.randrange(b["size"])
            f.seek(at)
            c = f.read(1)[0]
            f.seek(at)
            f.write(bytes([c ^ (1 << rng.randrange(8))]))


def png_read(path):
    """8-bit RGB or RGBA, not interlaced -> (w, h, channels, rows of bytes)"""
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise SystemExit("%s: not a PNG" % path)
    pos, idat, ihdr = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, ctype, _, _, interlace = ihdr
    if depth != 8 or ctype not in (2, 6) or interlace:
        raise SystemExit("%s: depth %d colour type %d interlace %d not read here"
                         % (path, depth, ctype, interlace))
    ch = 3 if ctype == 2 else 4
    raw = zlib.decompress(idat)
    stride = w * ch
    rows, prev = [], bytearray(stride)
    for y in range(h):
        ft = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - ch] if i >= ch else 0
            b = prev[i]
            c = prev[i - ch] if i >= ch else 0
            if ft == 1:
                line[i] = (line[i] + a) & 255
            elif ft == 2:
                line[i] = (line[i] + b) & 255
            elif ft == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif ft == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pr = a if pa <= pb and pa <= pc else b if pb <= pc else c
                line[i] = (line[i] + pr) & 255
        rows.append(bytes(line))
        prev = line
    return w, h, ch, rows


def orbit_view(box_hi, az, el, dist, va, W, H):
    centre = [0.5 * x for x in box_hi]
    diag = math.sqrt(sum(x * x for x in box_hi))
    a, e = math.radians(az), math.radians(el)
    ce, se = math.cos(e), math.sin(e)
    off = [ce * math.sin(a), -ce * math.cos(a), se]
    eye = [centre[i] + dist * diag * off[i] for i in range(3)]
    d = [-x for x in off]
    right = [math.cos(a), math.sin(a), 0.0]
    up = [-se * math.sin(a), se * math.cos(a), ce]
    return dict(eye=eye, dir=d, right=right, up=up, t=math.tan(math.radians(va) / 2),
                aspect=W / H, W=W, H=H)


def project_rect(v, lo, hi):
    """canvas rectangle [x0, x1) x [y0, y1) of a box, 2 pixels of margin"""
    xs, ys = [], []
    for k in range(8):
        p = [hi[i] if k >> i & 1 else lo[i] for i in range(3)]
        q = [p[i] - v["eye"][i] for i in range(3)]
        t = sum(q[i] * v["dir"][i] for i in range(3))
        if t <= 1e-9:
            return (0, 0, v["W"], v["H"])
        X = sum(q[i] * v["right"][i] for i in range(3)) / t
        Y = sum(q[i] * v["up"][i] for i in range(3)) / t
        xs.append((X / (v["aspect"] * v["t"]) + 1) * 0.5 * v["W"])
        ys.append((1 - Y / v["t"]) * 0.5 * v["H"])
    return (math.floor(min(xs)) - 2, math.floor(min(ys)) - 2,
            math.ceil(max(xs)) + 2, math.ceil(max(ys)) + 2)


def grown_data_box(b, bsize, spacing, levels):
    fine = levels[-1]
    l = b["level"]
    lo, hi = [], []
    for a, g in enumerate((b["gx"], b["gy"], b["gz"])):
        d, shift = fine[a], 0
        while d != levels[l][a]:
            d, shift = (d + 1) // 2, shift + 1
        w = spacing[a] * 2 ** shift
        v0 = g * (bsize - 1)
        n = min(bsize, levels[l][a] - v0)
        lo.append((v0 - 1) * w)
        hi.append((v0 + n + 1) * w)
    return lo, hi


def cmd_damage(args):
    bricks = read_bricks(args[0])
    bsize, _, levels = read_summary(args[1])
    rng = random.Random(int(args[2]))
    n = int(args[3])
    with_parent = args[4] == "1"
    top = max(b["level"] for b in bricks.values())
    fine = [b for b in bricks.values() if b["level"] == top and b["shard"] >= 0]
    fine.sort(key=lambda b: b["vmax"])
    bright = fine[len(fine) // 2:]
    shards = sorted({b["shard"] for b in bright})
    rng.shuffle(shards)
    chosen = []
    while len(chosen) < n:
        k = shards[len(chosen) % len(shards)]
        cands = [b for b in bright if b["shard"] == k and b not in chosen]
        chosen.append(rng.choice(cands))
    ids = [b["id"] for b in chosen]
    for b in chosen:
        flip_bits(b, 1 + rng.randrange(3), rng)
    if with_parent:
        p = parent(bricks, levels, bsize, ids[0])
        if bricks[p]["shard"] < 0:
            raise SystemExit("parent %d of %d is not in a shard" % (p, ids[0]))
        flip_bits(bricks[p], 1, rng)
        ids.append(p)
    for i in ids:
        print(i)


def cmd_flip(args):
    bricks = read_bricks(args[0])
    rng = random.Random(1)
    for i in args[1:]:
        flip_bits(bricks[int(i)], 1, rng)


def standins(bricks, levels, bsize, damaged, start):
    """[(id, standin)] for start and the damaged ancestors met climbing"""
    out, cur = [], start
    while cur in damaged:
        out.append(cur)
        cur = parent(bricks, levels, bsize, cur)
    return [(i, cur) for i in out]


def cmd_expect(args):
    bricks = read_bricks(args[0])
    bsize, _, levels = read_summary(args[1])
    damaged = {int(x) for x in open(args[2]).read().split()}
    level = int(args[3])
    seen = {}
    for i in sorted(damaged):
        if bricks[i]["level"] == level:
            for j, s in standins(bricks, levels, bsize, damaged, i):
                seen[j] = s
    for j in sorted(seen):
        print(j, seen[j])


def cmd_pixels(args):
    bricks = read_bricks(args[0])
    bsize, spacing, levels = read_summary(args[1])
    wall = json.load(open(args[2]))
    cam = dict(kv.split("=") for kv in args[3].split(":", 1)[1].split(","))
    nframes, frame = int(args[4]), int(args[5])
    drawn = [tuple(int(x) for x in l.split()) for l in open(args[6]) if l.strip()]
    ref_dir, out_dir = args[7], args[8]
    at_level = dict((int(a.split("=")[0]), a.split("=", 1)[1]) for a in args[9:])
    cols, rows = wall["tiles"]
    tw, th = wall["tile_px"]
    mx, my = wall.get("mullion_px", [0, 0])
    W, H = cols * tw + (cols - 1) * mx, rows * th + (rows - 1) * my
    az = float(cam.get("azimuth", 30)) + (360.0 * frame / nframes if nframes > 1 else 0)
    box_hi = [levels[-1][a] * spacing[a] for a in range(3)]
    v = orbit_view(box_hi, az, float(cam.get("elevation", 20)), float(cam.get("distance", 1.5)),
                   float(wall.get("view_angle", 30)), W, H)
    rects = []
    for i, s in drawn:
        lo, hi = grown_data_box(bricks[i], bsize, spacing, levels)
        rects.append((project_rect(v, lo, hi), i, s))
    outside_px = inside_px = 0
    worst, bound, holes, changed, inside = 0, {}, 0, 0, []
    for r in range(rows):
        for c in range(cols):
            name = "tile_c%d_r%d_%05d.png" % (c, r, frame)
            _, _, ch, ref = png_read(ref_dir + "/" + name)
            _, _, _, out = png_read(out_dir + "/" + name)
            lv = {l: png_read(d + "/" + name)[3] for l, d in at_level.items()}
            for y in range(th):
                cy = r * (th + my) + y
                for x in range(tw):
                    cx = c * (tw + mx) + x
                    px = slice(x * ch, x * ch + 3)
                    a, b = ref[y][px], out[y][px]
                    mine = [(i, s) for (x0, y0, x1, y1), i, s in rects
                            if x0 <= cx < x1 and y0 <= cy < y1]
                    if not mine:
                        outside_px += 1
                        if a != b:
                            print("FAIL pixel (%d,%d) of %s outside every damaged brick: "
                                  "%s, reference %s" % (x, y, name, list(b), list(a)))
                            return 1
                        continue
                    inside_px += 1
                    d = max(abs(p - q) for p, q in zip(a, b))
                    worst = max(worst, d)
                    changed += d > 0
                    if max(a) > 8 and max(b) == 0 and all(s >= 0 for _, s in mine):
                        holes += 1
                    inside.append((d, [i for i, _ in mine]))
                    for i, s in mine:
                        lvl = bricks[s]["level"] if s >= 0 else None
                        if lvl in lv:
                            e = lv[lvl][y][px]
                            dl = max(abs(p - q) for p, q in zip(a, e))
                            bound[i] = max(bound.get(i, 0), dl)
    # a pixel may differ as much as the render at the coarsest stand-in level
    # among its bricks does over that brick, +25% + 2/255
    allowed = dict((i, math.ceil(1.25 * x) + 2) for i, x in bound.items())
    over = [(d, ids) for d, ids in inside
            if all(i in allowed for i in ids) and d > max(allowed[i] for i in ids)]
    print("frame %d: %d pixels outside the damaged bricks identical, %d inside, %d changed: "
          "largest difference %d/255 (allowed per brick: %s), %d holes"
          % (frame, outside_px, inside_px, changed, worst,
             " ".join("%d:%d" % kv for kv in sorted(allowed.items())), holes))
    if inside_px == 0:
        print("FAIL no pixel inside a damaged brick's rectangle")
        return 1
    if holes:
        print("FAIL %d pixels inside damaged bricks are empty where the reference is not" % holes)
        return 1
    if over:
        print("FAIL %d pixels inside the damaged bricks differ by more than allowed, e.g. %d/255 "
              "in brick(s) %s" % (len(over), over[0][0], over[0][1]))
        return 1
    return 0


def cmd_rgbsum(args):
    for d in args:
        total = 0
        for f in sorted(glob.glob(d + "/tile_*.png")):
            _, _, ch, rows = png_read(f)
            total += sum(sum(r) - sum(r[3::4]) if ch == 4 else sum(r) for r in rows)
        print(total)


def main():
    cmds = {"damage": cmd_damage, "flip": cmd_flip, "expect": cmd_expect, "pixels": cmd_pixels,
            "rgbsum": cmd_rgbsum}
    if len(sys.argv) < 2 or sys.argv[1] not in cmds:
        print(__doc__, file=sys.stderr)
        return 2
    return cmds[sys.argv[1]](sys.argv[2:]) or 0


if __name__ == "__main__":
    sys.exit(main())
