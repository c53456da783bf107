#!/bin/sh
# tests/classify_cli.sh - brickwall-render's --classify and --jitter from the
# command line: --help, bad values refused, --classify post is the default
# (the same bytes), pre and jitter change the picture, pre's table size
# barely does, and against brickwall-ref pre is the closer on
# Marschner-Lobb (whose rays enter and leave through material).
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_classify_cli_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
R=$BUILD/brickwall-render

"$BUILD/brickwall-prep" --synthetic marschner-lobb:33 --brick 16 --shards 2 -o "$T/ml" --quiet >/dev/null || bad "prep"
. tests/lib/device.sh
need_device classify_cli "$T/ml"   # no device: exit 1 (77 under BRICKWALL_NO_DEVICE=1)

help=$($R --help)
printf '%s' "$help" | grep -q -- "--classify M" && printf '%s' "$help" | grep -q -- "pre:N" &&
  printf '%s' "$help" | grep -q -- "--jitter" && ok "--help lists --classify (pre:N) and --jitter" ||
  bad "--help lacks --classify or --jitter"

expect_fail() {  # name substring args...: the renderer refuses args
  ef_name=$1 ef_sub=$2
  shift 2
  expect_error "$ef_name" "$ef_sub" $R --store "$T/ml" --out "$T/x" "$@"
}
expect_fail "--classify iso refused" "bad value 'iso' (post, pre or pre:N)" --classify iso
expect_fail "--classify pre:1 refused" "bad table size in 'pre:1'" --classify pre:1
expect_fail "--classify pre:4097 refused" "pre:N, N in 2..4096" --classify pre:4097
expect_fail "--classify pre:x refused" "bad table size in 'pre:x'" --classify pre:x
expect_fail "--classify without a value" "--classify" --classify
[ -e "$T/x" ] && [ -n "$(ls "$T/x" 2>/dev/null)" ] && bad "something was rendered despite errors"

W="$T/wall.json"; echo '{"tiles": [2, 1], "tile_px": [48, 40], "mullion_px": [4, 0]}' > "$W"
CAM=orbit:azimuth=35,elevation=25
render() {  # dir args...
  d=$1; shift
  $R --store "$T/ml" --wall "$W" --camera $CAM --tf rainbow --exr --out "$T/$d" --quiet "$@" > /dev/null 2>&1
}
render def && render post --classify post && render pre --classify pre &&
  render pre256 --classify pre:256 && render jit --jitter && render both --classify pre --jitter ||
  bad "a render failed"
same=1
for f in "$T/def"/*; do cmp -s "$f" "$T/post/$(basename "$f")" || same=0; done
[ $same -eq 1 ] && [ "$(ls "$T/def" | wc -l)" -eq 4 ] && ok "--classify post is the default, byte for byte" ||
  bad "--classify post differs from the default"
psnr() { "$BUILD/brickwall-compare" "$1" "$2" | tail -1 | sed 's/.*psnr=\([^ ]*\).*/\1/'; }
rm -f "$T"/*/*.png
# bands 3 dB either side of what they measure (33.2, 29.1, 49.1 dB; 70.5
# for the smaller table; against the reference pre 45.9, post 33.2 dB)
p=$(psnr "$T/pre" "$T/post"); awk -v p="$p" 'BEGIN { exit !(p > 30.2 && p < 36.2) }' &&
  ok "pre differs from post ($p dB)" || bad "pre vs post: $p dB"
p=$(psnr "$T/jit" "$T/post"); awk -v p="$p" 'BEGIN { exit !(p > 26.1 && p < 32.1) }' &&
  ok "jitter differs from post ($p dB)" || bad "jitter vs post: $p dB"
p=$(psnr "$T/both" "$T/pre"); awk -v p="$p" 'BEGIN { exit !(p > 46.1 && p < 52.1) }' &&
  ok "pre + jitter differs from pre ($p dB)" || bad "pre + jitter vs pre: $p dB"
p=$(psnr "$T/pre256" "$T/pre"); awk -v p="$p" 'BEGIN { exit !(p > 67.5) }' &&
  ok "pre:256 within 67.5 dB of pre's 512 table ($p dB)" || bad "pre:256 vs pre: $p dB"

"$BUILD/brickwall-ref" --store "$T/ml" --wall "$W" --camera $CAM --tf rainbow --out "$T/ref" > /dev/null 2>&1 ||
  bad "brickwall-ref"
pp=$(psnr "$T/post" "$T/ref"); pr=$(psnr "$T/pre" "$T/ref")
awk -v a="$pp" -v b="$pr" 'BEGIN { exit !(b > 42.9 && a > 30.2 && b > a + 9.6) }' &&
  ok "against brickwall-ref at sampling 1: pre $pr dB, post $pp dB" ||
  bad "against brickwall-ref: pre $pr dB, post $pp dB (want pre 5 dB closer)"

report classify_cli
