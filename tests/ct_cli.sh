#!/bin/sh
# tests/ct_cli.sh - CT in Hounsfield units and declared value ranges, from
# the command line (helper: tests/lib/mkct.py).
#   - an int16 phantom in HU rendered with --window 40,400 is the same
#     picture (byte for byte when the stored values agree) as its u16 copy
#     (v + 32768) rendered with the equivalent window 32808,400; mapped
#     over its own min/max (stored values then differ) within one 8-bit step;
#   - ct-bone, ct-soft and ct-lung on int16 input sit at their HU: the same
#     picture as the u16 copy under the window of -1024..3071 HU, and not the
#     picture they give fitted to the u16 copy's data range;
#   - brickwall-ref takes --window too and agrees with the renderer;
#   - 12-bit data in 16 bits with --range 0,4095 (or NRRD min/max) stores
#     exactly the voxels of its 16-bit scaled copy and renders the same;
#     values outside a declared range are clamped with one warning line;
#   - bad --window / --range / NRRD min, max: one line, exit 1, no store.
BUILD=${BUILD:-build}
PY=/usr/bin/python3
T=$(mktemp -d /tmp/bw_ct_cli_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
P="$BUILD/brickwall-prep"
R="$BUILD/brickwall-render"
C="$BUILD/brickwall-compare"
MK="$PY tests/lib/mkct.py"

$MK phantom "$T/ct.raw" 48 40 32 && $MK offset "$T/ct.raw" "$T/ctu.raw" || bad "mkct phantom"
prep() { "$P" "$@" --brick 16 --quiet > /dev/null; }
prep "$T/ct.raw" --dims 48,40,32 --type i16 --range -32768,32767 -o "$T/hu_full" &&
  prep "$T/ct.raw" --dims 48,40,32 --type i16 -o "$T/hu" &&
  prep "$T/ctu.raw" --dims 48,40,32 --type u16 -o "$T/u16" || bad "prep the phantom"
. tests/lib/device.sh
need_device ct_cli "$T/hu"   # no device: exit 1 (77 under BRICKWALL_NO_DEVICE=1)

W="$T/wall.json"; echo '{"tiles": [2, 1], "tile_px": [48, 40], "mullion_px": [4, 0]}' > "$W"
CAM=orbit:azimuth=35,elevation=25
render() {  # store dir args...
  s=$1; d=$2; shift 2
  "$R" --store "$T/$s" --wall "$W" --camera $CAM --lod-error 0 --out "$T/$d" --quiet "$@" > /dev/null 2>&1
}
same_bytes() {  # dir dir: every tile identical, and there are 2
  [ "$(ls "$T/$1" | wc -l)" -eq 2 ] || return 1
  for f in "$T/$1"/*; do cmp -s "$f" "$T/$2/$(basename "$f")" || return 1; done
}
psnr() { "$C" "$T/$1" "$T/$2" | tail -1 | sed 's/.*psnr=\([^ ]*\).*/\1/'; }
maxabs() { "$C" "$T/$1" "$T/$2" | tail -1 | sed 's/.*max_abs=\([^ ]*\).*/\1/'; }

# ---- windows in HU against the equivalent u16 window ------------------------
render hu_full w_hu --tf ct-soft --window 40,400 &&
  render u16 w_u16 --tf ct-soft --window 32808,400 &&
  render hu w_hu2 --tf ct-soft --window 40,400 &&
  render hu w_wide --tf ct-soft --window 40,1500 || bad "a window render failed"
same_bytes w_hu w_u16 && ok "--window 40,400 on int16 = --window 32808,400 on its u16 copy, byte for byte" ||
  bad "--window 40,400 on int16 differs from the u16 copy's 32808,400 ($(psnr w_hu w_u16) dB)"
m=$(maxabs w_hu2 w_u16)
awk -v m="$m" 'BEGIN { exit !(m <= 1.5 / 255) }' &&
  ok "int16 mapped over its own min/max: within one 8-bit step of the u16 window (max $m)" ||
  bad "int16 over its min/max vs the u16 window: max_abs $m"
p=$(psnr w_hu w_wide)
awk -v p="$p" 'BEGIN { exit !(p < 35) }' && ok "a wider window is another picture ($p dB)" ||
  bad "--window 40,1500 looks like 40,400 ($p dB): the window does nothing?"

# ---- CT presets in HU ---------------------------------------------------------
for tf in ct-bone ct-soft ct-lung; do
  render hu "p_$tf" --tf $tf && render u16 "q_$tf" --tf $tf --window 33791.5,4095 &&
    render u16 "f_$tf" --tf $tf || bad "$tf renders failed"
  m=$(maxabs "p_$tf" "q_$tf"); p=$(psnr "p_$tf" "f_$tf")
  awk -v m="$m" -v p="$p" 'BEGIN { exit !(m <= 1.5 / 255 && p < 35) }' &&
    ok "$tf on int16 is at its HU: = u16 copy under -1024..3071 HU (max $m), not the range fit ($p dB)" ||
    bad "$tf on int16: vs the HU window max_abs $m, vs the range fit $p dB"
done

# ---- the reference takes --window -------------------------------------------
"$BUILD/brickwall-ref" --store "$T/hu" --wall "$W" --camera $CAM --tf ct-soft --window 40,400 \
  --png --out "$T/ref" > /dev/null 2>&1 && rm -f "$T/ref"/*.exr || bad "brickwall-ref --window"
p=$(psnr ref w_hu2)
awk -v p="$p" 'BEGIN { exit !(p > 30) }' && ok "brickwall-ref --window 40,400 agrees with the renderer ($p dB)" ||
  bad "brickwall-ref --window vs the renderer: $p dB"

# ---- 12-bit data in 16 bits ---------------------------------------------------
$MK twelve "$T/t12.raw" "$T/t16.raw" 40 40 24 &&
  $MK nrrd "$T/t12.raw" "$T/t12.nrrd" u16 40 40 24 0 4095 || bad "mkct twelve"
prep "$T/t12.raw" --dims 40,40,24 --type u16 --range 0,4095 -o "$T/s12" &&
  prep "$T/t12.nrrd" -o "$T/s12n" &&
  prep "$T/t16.raw" --dims 40,40,24 --type u16 -o "$T/s16" || bad "prep 12-bit"
for s in s12 s12n s16; do
  "$BUILD/brickwall-info" "$T/$s" --export 2 "$T/$s.x" > /dev/null || bad "export $s"
done
cmp -s "$T/s12.x" "$T/s16.x" && cmp -s "$T/s12n.x" "$T/s16.x" &&
  ok "12-bit with --range 0,4095 (and NRRD min/max) stores the scaled copy's voxels" ||
  bad "12-bit stores differ from the scaled copy"
"$BUILD/brickwall-info" "$T/s12" | grep -q 'stored 0 = 0, stored 65535 = 4095' &&
  ok "the 12-bit store keeps its units (stored 65535 = 4095)" || bad "12-bit mapping not 0..4095"
w16=$(awk 'BEGIN { k = 65535 / 4095; printf "%.10g,%.10g", 2000 * k, 3000 * k }')
render s12 r12 --tf grey --window 2000,3000 && render s16 r16 --tf grey --window "$w16" &&
  render s12 r12p --tf rainbow && render s16 r16p --tf rainbow || bad "12-bit renders"
m=$(maxabs r12 r16); m2=$(maxabs r12p r16p)
awk -v m="$m" -v n="$m2" 'BEGIN { exit !(m <= 1.5 / 255 && n == 0) }' &&
  ok "12-bit renders as its scaled copy (window: max $m; preset: identical)" ||
  bad "12-bit vs scaled copy: window max_abs $m, preset max_abs $m2"
err=$("$P" "$T/t16.raw" --dims 40,40,24 --type u16 --range 0,30000 -o "$T/clamp" --quiet 2>&1 >/dev/null)
n=$(printf '%s\n' "$err" | grep -c .)
[ "$n" -eq 1 ] && printf '%s' "$err" | grep -q 'warning: .*t16.raw: [1-9][0-9]* voxels outside the declared range \[0, 30000\] were clamped' &&
  [ -d "$T/clamp" ] && ok "values outside --range: clamped, one warning ($err)" ||
  bad "clamping warning ($n lines): $err"

# ---- bad input ----------------------------------------------------------------
for v in 40 40,0 40,-5 x,400 40,400x 40,inf; do
  expect_error "--window $v refused" "--window: bad .* '$v'" \
    "$R" --store "$T/hu" --wall "$W" --window "$v" --out "$T/bad"
done
expect_error "brickwall-ref --window 40 refused" "--window: bad value '40'" \
  "$BUILD/brickwall-ref" --store "$T/hu" --wall "$W" --camera $CAM --tf grey --window 40 --out "$T/bad"
[ -e "$T/bad" ] && bad "something was rendered despite a bad --window"
expect_error "--range 5,5 refused" "--range: bad value '5,5'" \
  "$P" "$T/t12.raw" --dims 40,40,24 --type u16 --range 5,5 -o "$T/nostore"
printf 'NRRD0004\ntype: ushort\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: little\nmin: 0\n\n' > "$T/m.nrrd"
head -c 16 /dev/zero >> "$T/m.nrrd"
expect_error "NRRD min without max refused" "m.nrrd: field 'min' given without 'max'" \
  "$P" "$T/m.nrrd" -o "$T/nostore"
sed 's/^min: 0$/min: 9\nmax: 3/' "$T/m.nrrd" > "$T/m2.nrrd"
expect_error "NRRD min > max refused" "m2.nrrd: fields 'min' 9 and 'max' 3: need min < max" \
  "$P" "$T/m2.nrrd" -o "$T/nostore"
[ -e "$T/nostore" ] && bad "a store was left by a refused prep"

report ct_cli
