#!/bin/sh
# tests/colour_cli.sh - colour (rgba8) stores through the tools: an RGB TIFF
# folder (written by tests/lib/mktiff.py) prepped, rendered by
# brickwall-render with the TF's opacity from luminance and from each
# channel (--opacity-from) and compared with brickwall-ref's float64 picture
# of the same scalar (EXR tiles, a PSNR floor 3 dB under what was measured);
# the channels must give different pictures; 1 and 3 ranks give the same
# bytes; bad options and
# pre-integration on colour are refused with one line on stderr.
# Prints PASS/FAIL lines and "colour_cli: N passed, N failed"; exits
# non-zero when anything failed.  Run from the repository root (BUILD=build).
BUILD=${BUILD:-build}
PREP=$BUILD/brickwall-prep
R=$BUILD/brickwall-render
REF=$BUILD/brickwall-ref
CMP=$BUILD/brickwall-compare
MKTIFF="${PYTHON:-/usr/bin/python3} tests/lib/mktiff.py"

. tests/lib/report.sh
T=$(mktemp -d /tmp/colour_cli.XXXXXX) || { echo "FAIL setup: mktemp"; exit 1; }
trap 'rm -rf "$T"' EXIT
trap 'exit 130' INT TERM

for p in "$PREP" "$R" "$REF" "$CMP"; do
  if [ ! -x "$p" ]; then
    bad setup "$p not built (run make all)"
    report colour_cli
    exit 1
  fi
done

# one_line NAME "SUBSTRING" CMD...: CMD must fail with exactly one stderr
# line holding SUBSTRING.
one_line() {
  ol_name=$1 ol_want=$2
  shift 2
  "$@" > /dev/null 2> "$T/err"
  ol_rc=$?
  ol_n=$(wc -l < "$T/err" | tr -d ' ')
  if [ "$ol_rc" -eq 0 ]; then
    bad "$ol_name" "exit 0 (expected a failure)"
  elif [ "$ol_n" != 1 ]; then
    bad "$ol_name" "$ol_n lines on stderr: $(tr '\n' '|' < "$T/err")"
  elif ! grep -qF -- "$ol_want" "$T/err"; then
    bad "$ol_name" "message lacks '$ol_want': $(cat "$T/err")"
  else
    ok "$ol_name"
  fi
}

# 8-bit RGB, 30 x 26 x 22, pseudo-random voxels: every sample differs, so
# the comparison sees the interpolation and classification of each channel.
$MKTIFF stack "$T/rgb/" 30 26 22 rgb8 11 deflate little 6 "$T/rgb.raw"
if ! "$PREP" "$T/rgb" --brick 12 --shards 2 -o "$T/rgb.store" --quiet > /dev/null 2> "$T/err"; then
  bad prep "$(cat "$T/err")"
  report colour_cli
  exit 1
fi
W="$T/wall.json"; echo '{"tiles": [2, 1], "tile_px": [48, 40], "mullion_px": [4, 0]}' > "$W"
CAM=orbit:azimuth=35,elevation=25

# PSNR floors (dB), 3 under what was measured (PoCL 3.1, 2-vCPU VM,
# sampling 4: luminance 48.7, r 48.4, g 48.4, b 49.0, a 45.1).
for pair in luminance:45.7 r:45.4 g:45.4 b:46.0 a:42.1; do
  ch=${pair%%:*} floor=${pair#*:}
  rm -rf "$T/r_$ch" "$T/ref_$ch"
  if ! $R --store "$T/rgb.store" --wall "$W" --camera $CAM --tf grey --sampling 4 --exr \
        --opacity-from "$ch" --out "$T/r_$ch" --quiet > /dev/null 2> "$T/err"; then
    bad "render_$ch" "$(head -n 1 "$T/err")"
    continue
  fi
  rm -f "$T/r_$ch"/*.png
  if ! $REF --store "$T/rgb.store" --wall "$W" --camera $CAM --tf grey --opacity-from "$ch" \
        --out "$T/ref_$ch" > /dev/null 2> "$T/err"; then
    bad "ref_$ch" "$(head -n 1 "$T/err")"
    continue
  fi
  if out=$("$CMP" "$T/r_$ch" "$T/ref_$ch" --psnr-min "$floor" 2>&1); then
    ok "opacity_from_${ch}_vs_ref: $(printf '%s\n' "$out" | tail -1 | cut -c1-70)"
  else
    bad "opacity_from_${ch}_vs_ref" "$(printf '%s\n' "$out" | tail -1)"
  fi
done
# each channel its own picture (alpha is 255 everywhere in RGB input, so
# opacity from a is uniform: unlike all the others)
for pair in luminance:r luminance:g luminance:b luminance:a r:g r:b r:a g:b g:a b:a; do
  a=${pair%%:*} b=${pair#*:}
  if out=$("$CMP" "$T/r_$a" "$T/r_$b" --psnr-min 60 2>&1); then
    bad "differ_${a}_$b" "opacity from $a and from $b agree: $(printf '%s\n' "$out" | tail -1)"
  elif printf '%s\n' "$out" | grep -q 'psnr='; then
    ok "differ_${a}_$b"
  else
    bad "differ_${a}_$b" "no comparison: $(printf '%s\n' "$out" | tail -1)"
  fi
done

# decomposition: 1 and 3 ranks, a 3x2 wall with LOD, opacity from g, 2
# frames -- byte-identical tiles (every rank sets the same scalar)
echo '{"tiles": [3, 2], "tile_px": [40, 30], "mullion_px": [4, 2]}' > "$T/w6.json"
for n in 1 3; do
  sh tools/mpirun.sh $n $R --store "$T/rgb.store" --wall "$T/w6.json" --opacity-from g \
    --lod-error 1 --frames 2 --out "$T/np$n" --quiet > "$T/np$n.log" 2>&1
done
if [ "$(ls "$T/np1" 2>/dev/null | wc -l)" -eq 12 ] && diff -r "$T/np1" "$T/np3" > /dev/null; then
  ok "ranks_1_and_3_identical"
else
  bad "ranks_1_and_3_identical" "$(tail -n 1 "$T/np3.log") $(diff -rq "$T/np1" "$T/np3" 2>&1 | head -n 1)"
fi

one_line bad_opacity_from "--opacity-from: bad value 'alpha' (luminance, r, g, b or a)" \
  $R --store "$T/rgb.store" --wall "$W" --opacity-from alpha --out "$T/x" --quiet
one_line ref_bad_opacity_from "--opacity-from: bad value 'red'" \
  $REF --store "$T/rgb.store" --wall "$W" --camera $CAM --tf grey --opacity-from red --out "$T/x"
one_line pre_on_colour "--classify pre: $T/rgb.store is a colour store (rgba8)" \
  $R --store "$T/rgb.store" --wall "$W" --classify pre --out "$T/x" --quiet
"$PREP" --synthetic demo:20 --brick 8 -o "$T/grey.store" --quiet > /dev/null 2>&1
one_line grey_opacity_from_r "--opacity-from r: $T/grey.store is a grey store (u16)" \
  $R --store "$T/grey.store" --wall "$W" --opacity-from r --out "$T/x" --quiet
one_line ref_grey_opacity_from_g "--opacity-from g: $T/grey.store is a grey store (u16)" \
  $REF --store "$T/grey.store" --wall "$W" --camera $CAM --tf grey --opacity-from g --out "$T/x"

report colour_cli
