#!/usr/bin/env python3
"""mktiff.py - writes grey and RGB(A) TIFF stacks for tests/tiff_cli.sh, byte by byte.

Standard library only, and no libtiff: the reader is checked against an
independent writer.  Classic TIFF, one or more strips per page; the
directories come first and the pixels last, so that cutting the end of a
file truncates the last page's pixels.

  mktiff.py stack OUT X Y Z TYPE SEED COMP ENDIAN ROWS RAWOUT [DESC [RES]]
      TYPE u8|u16|rgb8|rgba8 (8-bit RGB, RGBA: interleaved samples; the
      store holds rgba8, so RAWOUT of rgb8 has alpha 255), COMP none|deflate, ENDIAN little|big, ROWS rows per strip.
      OUT ending in "/" is a folder of z1.tif .. zZ.tif (plus a notes.txt that
      is not a slice); otherwise one multi-page file.  RAWOUT gets the voxels
      as brickwall-info --export writes them (little-endian, x fastest).
      DESC is the first page's ImageDescription ("-" for none; "\\n" stands
      for a newline), RES the X/YResolution in pixels per unit (unit none).
  mktiff.py page OUT X Y BITS SAMPLES   one uncompressed page of X x Y with
      SAMPLES samples of BITS bits (3 or 4 samples: RGB(A))
  mktiff.py cut FILE NBYTES             cuts the last NBYTES off FILE
  mktiff.py coarsen IN X Y Z OUT        IN, an rgba8 volume X x Y x Z (x
      fastest), averaged 2x2x2 per channel as the store's next coarser level
      is (each axis longer than 1 halved, rounding up; a far-edge voxel with
      no partner averaged with what there is; mean rounded half up), to OUT

Exit status 0 on success.
"""
import hashlib
import os
import struct
import sys
import zlib


def voxels(n, seed):
    """n pseudo-random bytes from SHA-256 of (seed, counter)."""
    out = bytearray()
    k = 0
    while len(out) < n:
        out += hashlib.sha256(b"%d:%d" % (seed, k)).digest()
        k += 1
    return bytes(out[:n])


def page_tags(w, h, bits, samples, strips, comp, desc, res, offsets):
    """The directory entries of one page as (tag, type, values); type 2
    ASCII, 3 SHORT, 4 LONG, 5 RATIONAL ((num, den) pairs)."""
    tags = [(256, 4, [w]), (257, 4, [h]), (258, 3, [bits] * samples),
            (259, 3, [8 if comp == "deflate" else 1]),
            (262, 3, [2 if samples >= 3 else 1])]
    if desc is not None:
        tags.append((270, 2, desc.encode() + b"\0"))
    rows = h if len(strips) == 1 else (h + len(strips) - 1) // len(strips)
    tags += [(273, 4, offsets), (277, 3, [samples]), (278, 4, [rows]),
             (279, 4, [len(s) for s in strips])]
    if res:
        r = (int(round(res * 1000)), 1000)
        tags += [(282, 5, [r]), (283, 5, [r]), (296, 3, [1])]
    if samples == 4:
        tags.append((338, 3, [2]))
    return tags


def directory(e, tags, at, next_at):
    """The bytes of a directory placed at offset `at`: the entries, the
    next-directory offset, then the values that do not fit in an entry."""
    extra = at + 2 + 12 * len(tags) + 4
    body, tail = b"", b""
    for tag, typ, vals in tags:
        if typ == 2:
            data = bytes(vals)
        elif typ == 5:
            data = b"".join(struct.pack(e + "II", n, d) for n, d in vals)
        else:
            data = struct.pack(e + ("H" if typ == 3 else "I") * len(vals), *vals)
        if len(data) <= 4:
            val = data + b"\0" * (4 - len(data))
        else:
            val = struct.pack(e + "I", extra + len(tail))
            tail += data + (b"\0" if len(data) % 2 else b"")
        body += struct.pack(e + "HHI", tag, typ, len(vals)) + val
    return struct.pack(e + "H", len(tags)) + body + struct.pack(e + "I", next_at) + tail


def write_file(path, e, pages):
    """pages: keyword dicts for page_tags (without offsets).  Layout: header,
    every directory, then every page's strips -- so cutting the file's end
    cuts pixels of the last page, never a directory."""
    sizes = [len(directory(e, page_tags(offsets=[0] * len(p["strips"]), **p), 0, 0))
             for p in pages]
    at = [8 + sum(sizes[:i]) for i in range(len(pages))]
    pix = 8 + sum(sizes)
    out = [(b"II*\0" if e == "<" else b"MM\0*") + struct.pack(e + "I", 8)]
    strips = []
    for i, p in enumerate(pages):
        offsets = []
        for s in p["strips"]:
            offsets.append(pix)
            pix += len(s)
            strips.append(s)
        nxt = at[i + 1] if i + 1 < len(pages) else 0
        out.append(directory(e, page_tags(offsets=offsets, **p), at[i], nxt))
    with open(path, "wb") as f:
        f.write(b"".join(out + strips))


def stack(out, x, y, z, typ, seed, comp, endian, rows, rawout, desc=None, res=0):
    samples = {"u8": 1, "u16": 1, "rgb8": 3, "rgba8": 4}[typ]
    bits = 16 if typ == "u16" else 8
    tsize = samples * bits // 8
    e = "<" if endian == "little" else ">"
    data = voxels(x * y * z * tsize, seed)
    with open(rawout, "wb") as f:
        if samples == 3:  # as stored: rgba8, alpha 255
            f.write(b"".join(data[i:i + 3] + b"\xff" for i in range(0, len(data), 3)))
        else:
            f.write(data)  # as stored: little-endian
    rowb = x * tsize

    def page(k, first):
        sl = data[k * x * y * tsize:(k + 1) * x * y * tsize]
        if bits == 16 and e == ">":
            sl = b"".join(sl[i + 1:i + 2] + sl[i:i + 1] for i in range(0, len(sl), 2))
        strips = [sl[r * rowb:(r + rows) * rowb] for r in range(0, y, rows)]
        if comp == "deflate":
            strips = [zlib.compress(s) for s in strips]
        return dict(w=x, h=y, bits=bits, samples=samples, strips=strips, comp=comp,
                    desc=desc if first else None, res=res)

    if out.endswith("/"):
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, "notes.txt"), "w") as f:
            f.write("not a slice\n")
        for k in range(z):
            write_file(os.path.join(out, "z%d.tif" % (k + 1)), e, [page(k, k == 0)])
    else:
        write_file(out, e, [page(k, k == 0) for k in range(z)])


def coarsen(src, x, y, z, out):
    with open(src, "rb") as f:
        v = f.read()
    assert len(v) == 4 * x * y * z, "coarsen: %s is not %dx%dx%d rgba8" % (src, x, y, z)
    dims = (x, y, z)
    half = [d > 1 for d in dims]
    cd = [(d + 1) // 2 if h else d for d, h in zip(dims, half)]
    res = bytearray()
    for k in range(cd[2]):
        for j in range(cd[1]):
            for i in range(cd[0]):
                vox = []
                for dz in ((0, 1) if half[2] else (0,)):
                    for dy in ((0, 1) if half[1] else (0,)):
                        for dx in ((0, 1) if half[0] else (0,)):
                            p = (i * 2 + dx if half[0] else i, j * 2 + dy if half[1] else j,
                                 k * 2 + dz if half[2] else k)
                            if p[0] < x and p[1] < y and p[2] < z:
                                vox.append(4 * ((p[2] * y + p[1]) * x + p[0]))
                for c in range(4):
                    t = sum(v[o + c] for o in vox)
                    res.append((t + len(vox) // 2) // len(vox))
    with open(out, "wb") as f:
        f.write(res)


def main(a):
    if a[0] == "stack":
        desc = a[11].replace("\\n", "\n") if len(a) > 11 and a[11] != "-" else None
        res = float(a[12]) if len(a) > 12 else 0
        stack(a[1], int(a[2]), int(a[3]), int(a[4]), a[5], int(a[6]), a[7], a[8],
              int(a[9]), a[10], desc, res)
    elif a[0] == "page":
        x, y, bits, samples = int(a[2]), int(a[3]), int(a[4]), int(a[5])
        strip = voxels(x * y * samples * bits // 8, 1)
        write_file(a[1], "<", [dict(w=x, h=y, bits=bits, samples=samples,
                                    strips=[strip], comp="none", desc=None, res=0)])
    elif a[0] == "coarsen":
        coarsen(a[1], int(a[2]), int(a[3]), int(a[4]), a[5])
    elif a[0] == "cut":
        os.truncate(a[1], os.path.getsize(a[1]) - int(a[2]))
    else:
        sys.exit("mktiff.py: unknown command %s" % a[0])


if __name__ == "__main__":
    main(sys.argv[1:])
