#!/bin/sh
# tests/shape.sh - extreme shapes and anisotropic spacing (octree.h's
# OCT_HALVE_NARROW): what coarser levels do with a thin axis, checked on
# stores, against numbers worked out by hand from the rule, and pictures at
# every level against brickwall-ref.
#
#   rgb      a 4000x300x23 RGB TIFF stack (tests/lib/mktiff.py, the
#            independent writer), stored rgba8: 7 levels (as many as x
#            needs), bricks per level 1 2 4 8 32 96 320 (z is one brick deep
#            at every level: the thin axis multiplies neither), each level's
#            dims and bytes, index.bwi exactly 160 + 64 a level + 72 a brick
#            + its JSON (33944 bytes of tables), the finest voxels equal to
#            the input, --verify clean; levels 0, 3 and 6 drawn with
#            --opacity-from luminance against brickwall-ref.
#   grey     demo:4000,300,23 (spacing 1): the same levels; each level L
#            drawn with --level L against brickwall-ref --level L.
#   aniso    demo:4000,300,23 at spacing 1,1,16 (slices 16x thicker): z is
#            kept at 23 voxels while x and y catch up (dims 63x5x6,
#            125x10x12, then 23 deep from level 2 on), the same bricks;
#            every level against brickwall-ref (world box 4000x300x368);
#            and a negative control: the picture of the spacing-1 store
#            must differ from it (so the comparison sees spacing).
#   unit     --opacity-unit: level 0 of ramp:64,64,32 and ramp:16,16,8 at
#            spacing 4 (the same world box, the same voxels) draw byte for
#            byte alike with --opacity-unit 4 on the first, and differ
#            without it; a bad value gets one line naming the option.
# SHAPE_LEVELS="0 3" draws only those levels (default all seven).
# Prints PASS/FAIL lines and "shape: N passed, N failed".
BUILD=${BUILD:-build}
PY=${PYTHON:-/usr/bin/python3}
. tests/lib/report.sh
T=$(mktemp -d /tmp/bw_shape_XXXXXX) || { echo "FAIL mktemp"; exit 1; }
trap 'rm -rf "$T"' EXIT
trap 'exit 1' INT TERM
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}

# levels STORE: "L DIMS BRICKS COUNT BYTES" per level, from brickwall-info
levels() { "$BUILD/brickwall-info" "$1" | awk '/^  *[0-9]+  / { print $1, $2, $3, $4, $5 }'; }
# check_levels NAME STORE EXPECTED: the level table against EXPECTED
check_levels() {
  levels "$2" > "$T/$1.levels"
  printf '%s\n' "$3" > "$T/$1.want"
  if cmp -s "$T/$1.levels" "$T/$1.want"; then ok "$1: levels, dims, bricks and bytes per level"
  else bad "$1: level table"; diff "$T/$1.want" "$T/$1.levels" | sed 's/^/    | /'; fi
}

# ---- rgb: 4000x300x23 RGB, stored rgba8 ----
$PY tests/lib/mktiff.py stack "$T/rgb/" 4000 300 23 rgb8 7 deflate little 16 "$T/rgb.raw" > /dev/null 2>&1 ||
  bad "rgb: mktiff.py stack"
if "$BUILD/brickwall-prep" "$T/rgb" -o "$T/rgb.store" --quiet > /dev/null 2> "$T/rgb.err"; then
  # bytes: voxels per level (brick voxels, shared faces counted per brick) x 4
  check_levels rgb "$T/rgb.store" "0 63x5x1 1x1x1 1 1260
1 125x10x1 2x1x1 2 5040
2 250x19x2 4x1x1 4 38456
3 500x38x3 8x1x1 8 231192
4 1000x75x6 16x2x1 32 1851360
5 2000x150x12 32x3x1 96 14818176
6 4000x300x23 64x5x1 320 113633984"
  json=$("$BUILD/brickwall-info" "$T/rgb.store" | sed -n 's/^metadata   //p' | tr -d '\n' | wc -c)
  size=$(stat -c %s "$T/rgb.store/index.bwi")
  want=$((160 + 64 * 7 + 72 * 463 + json))
  if [ "$size" = "$want" ] && [ "$size" -lt 65536 ]; then ok "rgb: index.bwi $size bytes = 160 + 64 x 7 levels + 72 x 463 bricks + $json of JSON"
  else bad "rgb: index.bwi is $size bytes, expected $want (463 bricks)"; fi
  "$BUILD/brickwall-info" "$T/rgb.store" --export 6 "$T/rgb.exp" > /dev/null 2>&1
  if cmp -s "$T/rgb.raw" "$T/rgb.exp"; then ok "rgb: finest level equals the input voxel for voxel"
  else bad "rgb: finest level differs from the input: $(cmp "$T/rgb.raw" "$T/rgb.exp" 2>&1 | head -n 1)"; fi
  if "$BUILD/brickwall-info" "$T/rgb.store" --verify > "$T/rgb.verify" 2>&1; then ok "rgb: --verify"
  else bad "rgb: --verify: $(head -n 1 "$T/rgb.verify")"; fi
else
  bad "rgb: brickwall-prep: $(head -n 1 "$T/rgb.err")"
fi
rm -rf "$T/rgb" "$T/rgb.raw" "$T/rgb.exp"

# ---- grey and aniso: the same shape drawn at every level ----
# One 320x72 tile looking down at 60 degrees; distance 0.7 diagonals, so the
# 4000-wide slab fills most of the width.
printf '{"tiles": [1, 1], "tile_px": [320, 72], "view_angle": 30}\n' > "$T/wall.json"
CAM=orbit:azimuth=10,elevation=60,distance=0.7
# TF over absolute values (the demo's shells and blobs), the same for both
"$BUILD/brickwall-prep" --synthetic demo:4000,300,23 -o "$T/grey.store" --quiet > /dev/null 2> "$T/grey.err" ||
  bad "grey: brickwall-prep: $(head -n 1 "$T/grey.err")"
"$BUILD/brickwall-prep" --synthetic demo:4000,300,23 --spacing 1,1,16 -o "$T/aniso.store" --quiet > /dev/null 2> "$T/aniso.err" ||
  bad "aniso: brickwall-prep: $(head -n 1 "$T/aniso.err")"
check_levels grey "$T/grey.store" "0 63x5x1 1x1x1 1 630
1 125x10x1 2x1x1 2 2520
2 250x19x2 4x1x1 4 19228
3 500x38x3 8x1x1 8 115596
4 1000x75x6 16x2x1 32 925680
5 2000x150x12 32x3x1 96 7409088
6 4000x300x23 64x5x1 320 56816992"
check_levels aniso "$T/aniso.store" "0 63x5x6 1x1x1 1 3780
1 125x10x12 2x1x1 2 30240
2 250x19x23 4x1x1 4 221122
3 500x38x23 8x1x1 8 886236
4 1000x75x23 16x2x1 32 3548440
5 2000x150x23 32x3x1 96 14200752
6 4000x300x23 64x5x1 320 56816992"

# draw NAME STORE LEVEL MIN [OPTION...]: brickwall-render and brickwall-ref
# of that level (with the same options), compared; PSNR at least MIN dB
draw() {
  name=$1; store=$2; l=$3; min=$4; shift 4
  "$BUILD/brickwall-render" --store "$store" --wall "$T/wall.json" --camera $CAM --tf ct-bone \
    --level "$l" --sampling 2 --exr --out "$T/r_$name$l" --quiet "$@" > "$T/r.log" 2>&1 ||
    { bad "$name level $l: brickwall-render: $(tail -n 1 "$T/r.log")"; return; }
  rm -f "$T/r_$name$l"/*.png
  "$BUILD/brickwall-ref" --store "$store" --level "$l" --wall "$T/wall.json" --camera $CAM --tf ct-bone \
    --step-fraction 0.25 --out "$T/f_$name$l" "$@" > "$T/f.log" 2>&1 ||
    { bad "$name level $l: brickwall-ref: $(tail -n 1 "$T/f.log")"; return; }
  if out=$("$BUILD/brickwall-compare" "$T/r_$name$l" "$T/f_$name$l" --psnr-min "$min" 2>&1); then
    ok "$name level $l vs brickwall-ref: $(printf '%s\n' "$out" | tail -n 1 | awk '{ print $3, $4 }')"
  else
    bad "$name level $l vs brickwall-ref (PSNR >= $min): $(printf '%s\n' "$out" | tail -n 1)"
  fi
}
for l in ${SHAPE_LEVELS:-0 1 2 3 4 5 6}; do
  draw grey "$T/grey.store" $l 33
  draw aniso "$T/aniso.store" $l 33
done
# the RGB stack: colour from the data, opacity from the TF over luminance;
# floors 3 dB under the measured 28.9, 35.6, 44.4 dB (the noise's coarse
# levels lose most at the slab's silhouette: a few edge pixels off by up to 1)
for l in ${SHAPE_RGB_LEVELS:-0 3 6}; do
  case $l in 0|1|2) min=26 ;; 3|4|5) min=32 ;; *) min=41 ;; esac
  draw rgb "$T/rgb.store" $l $min --opacity-from luminance
done
rm -rf "$T/rgb.store"
# the negative control: spacing changes the picture far beyond the threshold
last=$(echo ${SHAPE_LEVELS:-6} | awk '{ print $NF }')
"$BUILD/brickwall-compare" "$T/r_grey$last" "$T/f_aniso$last" --psnr-min 35 > "$T/neg.out" 2>&1
neg=$?
if [ $neg -ne 0 ] && grep -q 'TOTAL.*psnr=' "$T/neg.out"; then
  ok "aniso: the spacing-1 picture of level $last fails against the spacing-16 reference ($(tail -n 1 "$T/neg.out" | awk '{ print $3 }'))"
else
  bad "aniso: the spacing-1 picture against the spacing-16 reference: exit $neg, $(tail -n 1 "$T/neg.out")"
fi

# ---- unit: one TF opacity unit for two resolutions ----
printf '[{"Name": "abs", "RGBPoints": [0, 0.1, 0.2, 0.9, 65535, 1, 0.3, 0.1], "Points": [0, 0, 0.5, 0, 65535, 0.05, 0.5, 0]}]\n' > "$T/tf.json"
"$BUILD/brickwall-prep" --synthetic ramp:64,64,32 --brick 16 -o "$T/rb.store" --quiet > /dev/null &&
"$BUILD/brickwall-prep" --synthetic ramp:16,16,8 --brick 16 --spacing 4,4,4 -o "$T/rs.store" --quiet > /dev/null ||
  bad "unit: brickwall-prep ramp"
for v in "rb --opacity-unit 4" "rs" "rb1"; do
  set -- $v
  st=${1%1}; shift
  "$BUILD/brickwall-render" --store "$T/$st.store" --wall "$T/wall.json" --camera orbit:azimuth=30,elevation=20 \
    --tf "$T/tf.json" --level 0 --out "$T/u_$v" --quiet "$@" > /dev/null 2>&1 || bad "unit: brickwall-render $v"
done
if cmp -s "$T/u_rb --opacity-unit 4/tile_c0_r0_00000.png" "$T/u_rs/tile_c0_r0_00000.png"; then
  ok "unit: level 0 of ramp:64,64,32 with --opacity-unit 4 is ramp:16,16,8 at spacing 4, byte for byte"
else bad "unit: the two ramps draw differently with --opacity-unit 4"; fi
if ! cmp -s "$T/u_rb1/tile_c0_r0_00000.png" "$T/u_rs/tile_c0_r0_00000.png"; then
  ok "unit: without --opacity-unit they differ (each store's own s0)"
else bad "unit: the pictures agree without --opacity-unit"; fi
err=$("$BUILD/brickwall-render" --store "$T/rs.store" --wall "$T/wall.json" --opacity-unit 0 --out "$T/u_bad" 2>&1)
if [ $? -ne 0 ] && [ "$(printf '%s\n' "$err" | wc -l)" = 1 ] && printf '%s' "$err" | grep -q -- "--opacity-unit: bad value '0'"; then
  ok "unit: --opacity-unit 0 refused in one line"
else bad "unit: --opacity-unit 0: '$err'"; fi

report shape
