#!/bin/sh
# tests/render_cli.sh - brickwall-render, brickwall-ref and the mosaic from
# the command line: options, outputs, errors, and render against ref.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_render_cli_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
R=$BUILD/brickwall-render

"$BUILD/brickwall-prep" --synthetic marschner-lobb:40 --brick 16 --shards 2 -o "$T/ml" --quiet >/dev/null || bad "prep"
. tests/lib/device.sh
need_device render_cli "$T/ml"   # no device: exit 1 (77 under BRICKWALL_NO_DEVICE=1)

# --help lists every option with its default
help=$($R --help); rc=$?
missing=""
for o in --store --wall --camera --tf --tf-rescale --out --frames --max-frames --level --sampling \
         --ert --no-empty-skip --device --device-bricks --device-mem --ram-mem --shard-dir --png16 \
         --exr --mosaic --mosaic-bezels --background --stats --log-dir --page-mem --direct-io; do
  printf '%s' "$help" | grep -q -- "$o" || missing="$missing $o"
done
[ $rc -eq 0 ] && [ -z "$missing" ] && ok "--help lists every option" || bad "--help (rc=$rc) missing:$missing"

# bad options and files: exit 1, one line naming the problem, nothing written
expect_fail() {  # name substring args...: the renderer refuses args
  ef_name=$1 ef_sub=$2
  shift 2
  expect_error "$ef_name" "$ef_sub" $R "$@"
}
expect_fail "no such store" "nosuch" --store "$T/nosuch" --out "$T/x"
expect_fail "missing --out" "--out" --store "$T/ml"
expect_fail "bad --sampling" "--sampling" --store "$T/ml" --out "$T/x" --sampling zero
expect_fail "bad --device-bricks" "--device-bricks" --store "$T/ml" --out "$T/x" --device-bricks gpu
expect_fail "bad --background" "--background" --store "$T/ml" --out "$T/x" --background 1,2
expect_fail "unknown option" "--frobnicate" --store "$T/ml" --out "$T/x" --frobnicate
expect_fail "bad --level" "--level" --store "$T/ml" --out "$T/x" --level 9
expect_fail "bad tf" "nosuch.json" --store "$T/ml" --out "$T/x" --tf "$T/nosuch.json"
expect_fail "bad orbit" "azimuth" --store "$T/ml" --out "$T/x" --camera orbit:azimuth=abc
expect_fail "bad --page-mem" "--page-mem: bad value 'lots'" --store "$T/ml" --out "$T/x" --page-mem lots
expect_fail "--page-mem 0" "--page-mem: bad value '0'" --store "$T/ml" --out "$T/x" --page-mem 0
expect_fail "bad --direct-io" "--direct-io: bad value 'fast'" --store "$T/ml" --out "$T/x" --direct-io fast
expect_fail "--direct-io 17" "--direct-io: bad value '17'" --store "$T/ml" --out "$T/x" --direct-io 17
[ -e "$T/x" ] && [ -n "$(ls "$T/x" 2>/dev/null)" ] && bad "something was rendered despite errors"
BRICKWALL_DEVICE=nope $R --store "$T/ml" --out "$T/x6" > /dev/null 2> "$T/dev.err"
[ $? -eq 1 ] && grep -q BRICKWALL_DEVICE "$T/dev.err" && ok "BRICKWALL_DEVICE=nope refused" || bad "BRICKWALL_DEVICE=nope: $(cat "$T/dev.err")"

# outputs: names, 16-bit PNG, EXR, mosaic with and without bezels equal the tiles
# (one --ert for both: by default it follows the output's quantum)
$R --store "$T/ml" --wall 2x2 --frames 2 --png16 --exr --mosaic-bezels --ert 0.999 --out "$T/a" --quiet > /dev/null 2>&1
$R --store "$T/ml" --wall 2x2 --frames 2 --mosaic --ert 0.999 --out "$T/b" --quiet > /dev/null 2>&1
n=$(ls "$T/a"/tile_c*_r*_0000[01].png "$T/a"/tile_c*_r*_0000[01].exr 2>/dev/null | wc -l)
[ "$n" -eq 16 ] && ok "8 PNG + 8 EXR tiles named tile_c{col}_r{row}_{frame:05d}" || bad "tile files: $n"
"${PYTHON:-/usr/bin/python3}" - "$T" <<'PY' && ok "16-bit PNGs; mosaics equal the 8-bit tiles, bezels grey" || bad "mosaic/png16 check"
import sys, zlib, struct
T = sys.argv[1]
def read(p):
    d = open(p, 'rb').read(); i = 8; idat = b''
    while i < len(d):
        n, = struct.unpack('>I', d[i:i+4]); t = d[i+4:i+8]
        if t == b'IHDR': w, h, bits, ct = struct.unpack('>IIBB', d[i+8:i+18])
        if t == b'IDAT': idat += d[i+8:i+8+n]
        i += 12 + n
    raw = zlib.decompress(idat); bpp = 4 * bits // 8; stride = w * bpp
    out = bytearray(); prev = bytearray(stride); p = 0
    for y in range(h):
        f = raw[p]; line = bytearray(raw[p+1:p+1+stride]); p += 1 + stride
        for x in range(stride):
            a = line[x-bpp] if x >= bpp else 0; b = prev[x]; c = prev[x-bpp] if x >= bpp else 0
            if f == 1: line[x] = (line[x] + a) & 255
            elif f == 2: line[x] = (line[x] + b) & 255
            elif f == 3: line[x] = (line[x] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out += line; prev = line
    return w, h, bits, bytes(out)
w, h, bits, _ = read(f'{T}/a/tile_c0_r0_00000.png'); assert bits == 16 and (w, h) == (512, 384)
for frame in (0, 1):
    mw, mh, mb, m = read(f'{T}/b/wall_{frame:05d}.png'); assert (mw, mh, mb) == (1024, 768, 8)
    bw, bh, _, mz = read(f'{T}/a/wall_{frame:05d}.png'); assert (bw, bh) == (1040, 784)
    for r in range(2):
        for c in range(2):
            tw, th, _, t = read(f'{T}/b/tile_c{c}_r{r}_{frame:05d}.png')
            for y in range(th):
                row = t[y*tw*4:(y+1)*tw*4]
                assert m[((r*th + y)*mw + c*tw)*4:((r*th + y)*mw + c*tw)*4 + tw*4] == row
                ox, oy = c*(tw + 16), r*(th + 16)
                assert mz[((oy + y)*bw + ox)*4:((oy + y)*bw + ox)*4 + tw*4] == row
    assert mz[(100*bw + 515)*4:(100*bw + 515)*4 + 4] == bytes([64, 64, 64, 255])
PY

# render against the float64 reference through the tools (EXR tiles)
W="$T/wall.json"; echo '{"tiles": [2, 1], "tile_px": [48, 40], "mullion_px": [4, 0]}' > "$W"
$R --store "$T/ml" --wall "$W" --camera orbit:azimuth=35,elevation=25 --tf rainbow --sampling 4 --exr --out "$T/r" --quiet > /dev/null 2>&1
"$BUILD/brickwall-ref" --store "$T/ml" --wall "$W" --camera orbit:azimuth=35,elevation=25 --tf rainbow --out "$T/ref" > /dev/null 2>&1
rm -f "$T/r"/*.png
if out=$("$BUILD/brickwall-compare" "$T/r" "$T/ref" --psnr-min 38); then
  ok "render (sampling 4) vs brickwall-ref: $(printf '%s\n' "$out" | tail -1 | cut -c1-60)"
else
  bad "render vs ref: $out"
fi
"$BUILD/brickwall-ref" --synthetic marschner-lobb:40 --wall "$W" --camera orbit:azimuth=35,elevation=25 --tf rainbow --out "$T/refsyn" > /dev/null 2>&1
if out=$("$BUILD/brickwall-compare" "$T/r" "$T/refsyn" --psnr-min 25); then
  ok "render vs the analytic Marschner-Lobb signal: $(printf '%s\n' "$out" | tail -1 | cut -c1-60)"
else
  bad "render vs analytic ML: $out"
fi

report render_cli
