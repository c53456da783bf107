#!/bin/sh
# tests/tiff_cli.sh - brickwall-prep on TIFF input, end to end.
#
# The TIFFs are written by tests/lib/mktiff.py (standard-library Python, no
# libtiff, so the reader is checked against an independent writer): folders
# of z1..zN.tif and multi-page files, 8- and 16-bit grey, 8-bit RGB and RGBA
# (stored as rgba8), both byte orders, plain and Deflate strips.  Every store's finest level, exported with
# `brickwall-info --export`, must equal the voxels written byte for byte;
# spacing from ImageJ's description and --spacing must reach the store; bad
# stacks must fail with one line on stderr and leave no store behind.
# Prints PASS/FAIL lines and "tiff_cli: N passed, N failed"; exits non-zero
# when anything failed.  Run from the repository root (BUILD=build).
BUILD=${BUILD:-build}
PREP=$BUILD/brickwall-prep
INFO=$BUILD/brickwall-info
MKTIFF="${PYTHON:-/usr/bin/python3} tests/lib/mktiff.py"

. tests/lib/report.sh
T=$(mktemp -d /tmp/tiff_cli.XXXXXX) || { echo "FAIL setup: mktemp"; exit 1; }
trap 'rm -rf "$T"' EXIT
trap 'exit 130' INT TERM

if [ ! -x "$PREP" ] || [ ! -x "$INFO" ]; then
  bad setup "$PREP or $INFO not built (run make all)"
  report tiff_cli
  exit 1
fi

# info_field STORE NAME: the value of the summary line NAME.
info_field() { "$INFO" "$1" 2>/dev/null | sed -n "s/^$2  *//p"; }

# roundtrip NAME WANT.raw "X x Y x Z" SPACING PREP-ARGS...: preps, checks the
# dims and spacing lines of the summary, exports the finest level and
# compares it with WANT.raw.
roundtrip() {
  rt_name=$1 rt_want=$2 rt_dims=$3 rt_sp=$4
  shift 4
  rt_st=$T/rt.store
  rm -rf "$rt_st"
  if ! "$PREP" "$@" -o "$rt_st" --quiet > /dev/null 2> "$T/rt.err"; then
    bad "$rt_name" "prep failed: $(head -n 1 "$T/rt.err")"
    return
  fi
  rt_got=$(info_field "$rt_st" dims)
  [ "$rt_got" = "$rt_dims" ] || { bad "$rt_name" "dims '$rt_got', expected '$rt_dims'"; return; }
  rt_got=$(info_field "$rt_st" spacing)
  [ "$rt_got" = "$rt_sp" ] || { bad "$rt_name" "spacing '$rt_got', expected '$rt_sp'"; return; }
  rt_n=$(info_field "$rt_st" levels)
  if ! "$INFO" "$rt_st" --export $((rt_n - 1)) "$T/rt.exp" > /dev/null 2> "$T/rt.err"; then
    bad "$rt_name" "export failed: $(head -n 1 "$T/rt.err")"
    return
  fi
  if cmp -s "$rt_want" "$T/rt.exp"; then
    ok "$rt_name"
  else
    bad "$rt_name" "finest level differs from the voxels written: $(cmp "$rt_want" "$T/rt.exp" 2>&1 | head -n 1)"
  fi
}

# refuses NAME "SUB1;SUB2" PREP-ARGS...: prep must fail with exactly one stderr
# line holding every substring and leave neither the store nor a .tmp.* one.
refuses() {
  b_name=$1 b_want=$2
  shift 2
  b_st=$T/bad.store
  "$PREP" "$@" -o "$b_st" --quiet > /dev/null 2> "$T/bad.err"
  b_rc=$?
  b_lines=$(wc -l < "$T/bad.err" | tr -d ' ')
  if [ "$b_rc" -eq 0 ]; then
    bad "bad_$b_name" "exit 0 (expected a failure)"
    rm -rf "$b_st"
    return
  fi
  if [ "$b_lines" != 1 ]; then
    bad "bad_$b_name" "$b_lines lines on stderr, expected 1: $(tr '\n' '|' < "$T/bad.err")"
    return
  fi
  b_old_ifs=$IFS
  IFS=';'
  for b_sub in $b_want; do
    if ! grep -qF -- "$b_sub" "$T/bad.err"; then
      IFS=$b_old_ifs
      bad "bad_$b_name" "message lacks '$b_sub': $(cat "$T/bad.err")"
      return
    fi
  done
  IFS=$b_old_ifs
  for b_f in "$b_st" "$b_st".tmp.*; do
    if [ -e "$b_f" ]; then
      bad "bad_$b_name" "left $b_f behind"
      rm -rf "$b_st" "$b_st".tmp.*
      return
    fi
  done
  ok "bad_$b_name"
}

# ---- round trips ------------------------------------------------------------

# A folder z1..z12 (natural order: z2 before z10), 8-bit, 7-row strips.
$MKTIFF stack "$T/f8/" 33 20 12 u8 1 none little 7 "$T/f8.raw"
roundtrip folder_u8 "$T/f8.raw" "33 x 20 x 12" "1 1 1" "$T/f8" --brick 8
roundtrip folder_u8_spacing "$T/f8.raw" "33 x 20 x 12" "0.5 2 3" "$T/f8" --spacing 0.5,2,3

# One multi-page file, 16-bit big-endian, Deflate, ImageJ calibration:
# 2 pixels per micron, z spacing 2.5 micron.
$MKTIFF stack "$T/m16.tif" 31 17 9 u16 2 deflate big 4 "$T/m16.raw" \
  'ImageJ=1.54f\nimages=9\nslices=9\nunit=micron\nspacing=2.5\nloop=false\n' 2
roundtrip multipage_u16_deflate_big "$T/m16.raw" "31 x 17 x 9" "0.5 0.5 2.5" "$T/m16.tif" --brick 8 --shards 2

# A folder of 16-bit little-endian Deflate slices, one row per strip, bigger
# than one brick along every axis.
$MKTIFF stack "$T/f16/" 70 66 67 u16 3 deflate little 1 "$T/f16.raw"
roundtrip folder_u16_deflate "$T/f16.raw" "70 x 66 x 67" "1 1 1" "$T/f16" --brick 32

# RGB: a folder of Deflate slices (stored rgba8, alpha 255) and a multi-page
# RGBA file, bigger than one brick along x and z.
$MKTIFF stack "$T/rgb/" 37 21 19 rgb8 8 deflate little 5 "$T/rgb.raw"
roundtrip folder_rgb8_deflate "$T/rgb.raw" "37 x 21 x 19" "1 1 1" "$T/rgb" --brick 16
rt_got=$(info_field "$T/rt.store" type)
[ "$rt_got" = "rgba8 (input rgb8)" ] && ok rgb8_type || bad rgb8_type "type '$rt_got'"
# Coarser levels average each channel: levels 1 and 0 (of 0..2) against the
# 2x2x2 means computed here from the voxels written.
$MKTIFF coarsen "$T/rgb.raw" 37 21 19 "$T/rgb_l1.raw"
$MKTIFF coarsen "$T/rgb_l1.raw" 19 11 10 "$T/rgb_l0.raw"
for l in 1 0; do
  if "$INFO" "$T/rt.store" --export $l "$T/rt_l$l.exp" > /dev/null 2>&1 &&
     cmp -s "$T/rgb_l$l.raw" "$T/rt_l$l.exp"; then
    ok rgb8_level_${l}_channel_means
  else
    bad rgb8_level_${l}_channel_means "level $l differs from the per-channel 2x2x2 means: $(cmp "$T/rgb_l$l.raw" "$T/rt_l$l.exp" 2>&1 | head -n 1)"
  fi
done
if "$INFO" "$T/rt.store" --verify > "$T/verify.out" 2>&1; then
  ok rgb8_verify
else
  bad rgb8_verify "$(head -n 1 "$T/verify.out")"
fi
$MKTIFF stack "$T/rgba.tif" 20 17 23 rgba8 9 none big 4 "$T/rgba.raw"
roundtrip multipage_rgba8 "$T/rgba.raw" "20 x 17 x 23" "1 1 1" "$T/rgba.tif" --brick 8 --shards 3

# ---- bad stacks ------------------------------------------------------------

$MKTIFF stack "$T/mixed/" 20 10 4 u8 4 none little 10 "$T/x.raw"
$MKTIFF stack "$T/other/" 19 10 4 u8 5 none little 10 "$T/x.raw"
cp "$T/other/z3.tif" "$T/mixed/z3.tif"
refuses mixed_sizes "mixed/z3.tif: field 'ImageWidth': 19;mixed/z1.tif) is 20 wide" "$T/mixed"

$MKTIFF stack "$T/cut.tif" 33 20 5 u8 6 none little 20 "$T/x.raw"
$MKTIFF cut "$T/cut.tif" 300
refuses truncated_page "cut.tif: page 4: strip 0 of 1: truncated" "$T/cut.tif"

$MKTIFF stack "$T/cutf/" 33 20 5 u16 7 deflate little 20 "$T/x.raw"
$MKTIFF cut "$T/cutf/z5.tif" 100
refuses truncated_deflate_slice "cutf/z5.tif: strip 0 of 1: truncated or corrupt" "$T/cutf"

$MKTIFF page "$T/rgb16.tif" 8 4 16 3
refuses rgb16 "rgb16.tif: page 0: fields 'BitsPerSample' 16 and 'SampleFormat' 1: unsupported for RGB (8-bit unsigned only)" "$T/rgb16.tif"
$MKTIFF stack "$T/rgbmix/" 20 10 4 rgb8 4 none little 10 "$T/x.raw"
$MKTIFF page "$T/rgbmix/z3.tif" 20 10 8 4
refuses rgb_then_rgba "rgbmix/z3.tif: fields 'BitsPerSample'/'SampleFormat': 8-bit RGBA, but the first slice (;rgbmix/z1.tif) is 8-bit RGB" "$T/rgbmix"
$MKTIFF page "$T/rgbmix/z3.tif" 20 10 8 1
refuses rgb_then_grey "rgbmix/z3.tif: fields 'BitsPerSample'/'SampleFormat': 8-bit unsigned, but the first slice (;rgbmix/z1.tif) is 8-bit RGB" "$T/rgbmix"
$MKTIFF page "$T/rgbmix/z3.tif" 21 10 8 3
refuses rgb_sizes "rgbmix/z3.tif: field 'ImageWidth': 21, but the first slice (;rgbmix/z1.tif) is 20 wide" "$T/rgbmix"

echo "this is no TIFF" > "$T/junk.tif"
refuses unreadable "junk.tif: not a readable TIFF file: Not a TIFF" "$T/junk.tif"

mkdir "$T/empty"
refuses empty_folder "empty: empty folder" "$T/empty"
mkdir "$T/notiff" && echo x > "$T/notiff/a.png"
refuses folder_without_tiff "notiff: folder has no .tif/.tiff files (1 other entry, e.g. 'a.png')" "$T/notiff"

report tiff_cli
