#!/bin/sh
# tests/compare.sh - brickwall-compare on images made here.
#
# Run from the repository root after the tools are built:
#   BUILD=build sh tests/compare.sh
# COMPARE=/path/to/brickwall-compare overrides the binary.  The images are
# written by a small Python (standard library only) generator: 8-bit RGBA
# PNGs (zlib + struct) and uncompressed half-float RGBA EXRs; expected
# metric values are computed independently in Python.  Prints PASS/FAIL
# lines and exits non-zero when anything failed.

BUILD=${BUILD:-build}
COMPARE=${COMPARE:-$BUILD/brickwall-compare}
fails=0

if [ ! -x "$COMPARE" ]; then
    echo "FAIL compare: $COMPARE is not built"
    exit 1
fi
PY=${PYTHON:-/usr/bin/python3}   # Debian's (make test installs it)

T=$(mktemp -d /tmp/compare_sh.XXXXXX) || exit 1
trap 'rm -rf "$T"' EXIT
trap 'exit 1' INT TERM

cat >"$T/gen.py" <<'EOF'
# gen.py png FILE W H SEED [X Y C DELTA]  - 8-bit RGBA PNG, alpha 255
# gen.py exr FILE W H SEED                - half RGBA EXR, same values / 255
# gen.py expect W H SEED X Y C DELTA      - the line brickwall-compare prints
# gen.py pool "W H SEED X Y C DELTA" ...  - the pooled TOTAL metrics
import math, struct, sys, zlib

def value(x, y, c, seed):
    return 255 if c == 3 else (x * 7 + y * 13 + c * 29 + seed * 31) % 241

def pixels(w, h, seed, mod=None):
    v = [[[value(x, y, c, seed) for c in range(4)] for x in range(w)]
         for y in range(h)]
    if mod:
        x, y, c, d = mod
        v[y][x][c] += d
    return v

def chunk(kind, data):
    body = kind + data
    return struct.pack(">I", len(data)) + body + \
        struct.pack(">I", zlib.crc32(body) & 0xffffffff)

def write_png(path, w, h, px):
    raw = b"".join(b"\0" + bytes(v for p in row for v in p) for row in px)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)))
        f.write(chunk(b"IDAT", zlib.compress(raw)))
        f.write(chunk(b"IEND", b""))

def attr(name, kind, data):
    return name.encode() + b"\0" + kind.encode() + b"\0" + \
        struct.pack("<i", len(data)) + data

def write_exr(path, w, h, px):
    names = ["A", "B", "G", "R"]          # sorted, as EXR requires
    index = {"R": 0, "G": 1, "B": 2, "A": 3}
    chl = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", 1, 0, 1, 1)
                   for n in names) + b"\0"
    box = struct.pack("<iiii", 0, 0, w - 1, h - 1)
    head = b"\x76\x2f\x31\x01" + struct.pack("<I", 2)
    head += attr("channels", "chlist", chl)
    head += attr("compression", "compression", b"\0")
    head += attr("dataWindow", "box2i", box)
    head += attr("displayWindow", "box2i", box)
    head += attr("lineOrder", "lineOrder", b"\0")
    head += attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
    head += attr("screenWindowCenter", "v2f", struct.pack("<ff", 0, 0))
    head += attr("screenWindowWidth", "float", struct.pack("<f", 1.0))
    head += b"\0"
    lines = []
    for y in range(h):
        data = b"".join(struct.pack("<e", px[y][x][index[n]] / 255.0)
                        for n in names for x in range(w))
        lines.append(struct.pack("<ii", y, len(data)) + data)
    offset = len(head) + 8 * h
    table = b""
    for ln in lines:
        table += struct.pack("<Q", offset)
        offset += len(ln)
    with open(path, "wb") as f:
        f.write(head + table + b"".join(lines))

def fmt_psnr(mse):
    return "inf" if mse == 0 else "%.2f" % (10 * math.log10(1 / mse))

cmd = sys.argv[1]
if cmd in ("png", "exr"):
    path, w, h, seed = sys.argv[2], *map(int, sys.argv[3:6])
    mod = tuple(map(int, sys.argv[6:10])) if len(sys.argv) > 6 else None
    (write_png if cmd == "png" else write_exr)(path, w, h, pixels(w, h, seed, mod))
elif cmd == "expect":
    w, h, seed, x, y, c, d = map(int, sys.argv[2:9])
    e = d / 255.0
    mse = e * e / (w * h * 4)
    print("rmse=%.6f psnr=%s max_abs=%.6f at (%d,%d,%d)"
          % (math.sqrt(mse), fmt_psnr(mse), abs(e), x, y, c))
elif cmd == "pool":
    sq, n, best = 0.0, 0, (0.0, "")
    for spec in sys.argv[2:]:
        w, h, seed, x, y, c, d = map(int, spec.split())
        sq += (d / 255.0) ** 2
        n += w * h * 4
        if abs(d) / 255.0 > best[0]:
            best = (abs(d) / 255.0, "at (%d,%d,%d)" % (x, y, c))
    mse = sq / n
    print("rmse=%.6f psnr=%s max_abs=%.6f %s"
          % (math.sqrt(mse), fmt_psnr(mse), best[0], best[1]))
EOF

gen() { "$PY" "$T/gen.py" "$@"; }

# Runs brickwall-compare; stdout in $T/out, stderr in $T/err, status in $rc.
run() {
    "$COMPARE" "$@" >"$T/out" 2>"$T/err"
    rc=$?
}

# check NAME CONDITION...: PASS/FAIL line; on failure shows what was seen.
check() {
    name=$1
    shift
    if "$@"; then
        echo "PASS $name"
    else
        echo "FAIL $name (status $rc)"
        sed 's/^/    out: /' "$T/out"
        sed 's/^/    err: /' "$T/err"
        fails=$((fails + 1))
    fi
}

out_has() { grep -F -q -- "$1" "$T/out"; }
err_has() { grep -F -q -- "$1" "$T/err"; }
status_is() { [ "$rc" -eq "$1" ]; }
lines_are() { [ "$(wc -l <"$T/out")" -eq "$1" ]; }

# --- two files -----------------------------------------------------------
gen png "$T/a.png" 8 6 1 || exit 1
gen png "$T/same.png" 8 6 1
gen png "$T/diff.png" 8 6 1 3 2 1 10     # pixel (3,2), channel G, +10/255

run "$T/a.png" "$T/same.png"
check identical-status status_is 0
check identical-psnr-inf out_has "psnr=inf max_abs=0.000000 at (0,0,0)"
check identical-rmse-zero out_has "rmse=0.000000"
check identical-one-line lines_are 1

expect=$(gen expect 8 6 1 3 2 1 10)
run "$T/a.png" "$T/diff.png"
check one-pixel-status status_is 0
check one-pixel-metrics out_has "$expect"
check one-pixel-max-location out_has "max_abs=0.039216 at (3,2,1)"
check one-pixel-name out_has "$T/a.png  rmse="

gen png "$T/diff2.png" 8 6 1 7 5 0 -3    # last pixel, channel R, -3/255
run "$T/a.png" "$T/diff2.png"
check negative-delta-location out_has "max_abs=0.011765 at (7,5,0)"

run --psnr-min 60 "$T/a.png" "$T/diff.png"
check psnr-min-fails status_is 1
check psnr-min-says-why err_has "below --psnr-min"
run --psnr-min=40 "$T/a.png" "$T/diff.png"
check psnr-min-passes status_is 0
run --psnr-min 200 "$T/a.png" "$T/same.png"
check psnr-min-inf-passes status_is 0
run --max-abs 0.03 "$T/a.png" "$T/diff.png"
check max-abs-fails status_is 1
run "$T/a.png" "$T/diff.png" --max-abs 0.05
check max-abs-passes status_is 0

# --- PNG against EXR -----------------------------------------------------
gen exr "$T/a.exr" 8 6 1
run "$T/a.exr" "$T/a.exr"
check exr-identical out_has "psnr=inf"
run --max-abs 0.0003 "$T/a.png" "$T/a.exr"   # half rounding only
check png-vs-exr-within-half status_is 0
check png-vs-exr-line out_has "$T/a.png  rmse=0.0"

# --- errors ----------------------------------------------------------------
run "$T/a.png" "$T/nonexistent.png"
check missing-file-status status_is 2
check missing-file-named err_has "$T/nonexistent.png"
check missing-file-no-line lines_are 0

gen png "$T/small.png" 7 6 1
run "$T/a.png" "$T/small.png"
check size-mismatch-status status_is 2
check size-mismatch-named err_has "$T/small.png"

echo "not an image" >"$T/text.png"
run "$T/text.png" "$T/a.png"
check not-an-image-status status_is 2
check not-an-image-named err_has "$T/text.png"

run "$T/a.png"
check one-argument-status status_is 2
run --bogus "$T/a.png" "$T/a.png"
check unknown-option-status status_is 2
run --psnr-min abc "$T/a.png" "$T/a.png"
check bad-number-status status_is 2
run --help
check help-status status_is 0
check help-lists-options sh -c "grep -q -- --psnr-min '$T/out' && grep -q -- --max-abs '$T/out'"

# --- directories -----------------------------------------------------------
mkdir "$T/A" "$T/B"
gen png "$T/A/a.png" 8 6 1
gen png "$T/B/a.png" 8 6 1
gen png "$T/A/b.png" 5 9 2
gen png "$T/B/b.png" 5 9 2 4 8 2 20      # (4,8), channel B, +20
gen png "$T/A/c.png" 16 3 3
gen png "$T/B/c.png" 16 3 3 15 0 0 5     # (15,0), channel R, +5
gen exr "$T/A/d.exr" 3 3 4
gen exr "$T/B/d.exr" 3 3 4
echo "ignored" >"$T/A/notes.txt"
expect_b=$(gen expect 5 9 2 4 8 2 20)
expect_c=$(gen expect 16 3 3 15 0 0 5)
expect_total=$(gen pool "8 6 1 0 0 0 0" "5 9 2 4 8 2 20" "16 3 3 15 0 0 5" \
                        "3 3 4 0 0 0 0")

run "$T/A" "$T/B"
check dir-status status_is 0
check dir-lines lines_are 5
check dir-a-identical out_has "a.png  rmse=0.000000 psnr=inf"
check dir-b-metrics out_has "b.png  $expect_b"
check dir-c-metrics out_has "c.png  $expect_c"
check dir-d-exr out_has "d.exr  rmse=0.000000 psnr=inf"
check dir-total-pooled out_has "TOTAL  $expect_total in b.png"
check dir-order sh -c "cut -c1-5 '$T/out' | tr -d ' \n' | grep -q '^a.pngb.pngc.pngd.exrTOTAL\$'"

run --psnr-min 50 "$T/A" "$T/B"
check dir-psnr-min-fails status_is 1
check dir-psnr-min-names-file err_has "b.png"

rm "$T/B/c.png"
run "$T/A" "$T/B"
check dir-missing-status status_is 2
check dir-missing-named err_has "$T/B/c.png"
check dir-missing-others-compared out_has "b.png  $expect_b"

gen png "$T/B/c.png" 16 3 3
gen png "$T/B/extra.png" 2 2 9
run "$T/A" "$T/B"
check dir-extra-status status_is 2
check dir-extra-named err_has "$T/B/extra.png"

run "$T/A" "$T/a.png"
check dir-vs-file-status status_is 2

if [ "$fails" -ne 0 ]; then
    echo "compare.sh: $fails check(s) failed"
    exit 1
fi
echo "compare.sh: all checks passed"
exit 0
