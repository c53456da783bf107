#!/bin/sh
# tests/nodata_cli.sh - float maps with holes (NaN = no data) and NIfTI-2,
# from the command line (helper: tests/lib/mkct.py).
#   - a float32 map with NaN outside a sphere preps: prep and brickwall-info
#     report the NaN count (computed here independently), the finest level
#     holds exactly the voxels of the same map with the outside set to the
#     store's value of stored 0, coarser levels are the means of the valid
#     voxels only (checked voxel by voxel, and the plain mean fails that);
#   - rendered at --lod-error 0 it is the picture of the filled map (within
#     one 8-bit step, under grey and rainbow), and under a TF opaque at its
#     low end the outside stays transparent: the brickwall-ref picture, far
#     from the filled map's fogged one;
#   - +-Inf: one warning line, stored at the ends of the range;
#   - NIfTI-2 (little- and big-endian, gzip) round-trips voxel for voxel
#     (u16 against the raw input bytes, i16 and f32 against the raw preps),
#     spacing kept;
#   - bad NIfTI-2 headers and an all-NaN map: one line, exit 1, no store.
BUILD=${BUILD:-build}
PY=/usr/bin/python3
T=$(mktemp -d /tmp/bw_nodata_cli_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
P="$BUILD/brickwall-prep"
I="$BUILD/brickwall-info"
C="$BUILD/brickwall-compare"
MK="$PY tests/lib/mkct.py"
N=40

# ---- the NaN map --------------------------------------------------------------
$MK nanmap "$T/nan.raw" "$T/zero.raw" $N $N $N 0 || bad "mkct nanmap"
nan_want=$($PY -c "
import struct, sys, math
d = open(sys.argv[1], 'rb').read()
print(sum(1 for v in struct.unpack('<%df' % (len(d) // 4), d) if math.isnan(v)))" "$T/nan.raw")
out=$("$P" "$T/nan.raw" --dims $N,$N,$N --type f32 --brick 16 -o "$T/sn" 2>&1) || bad "prep the NaN map: $out"
printf '%s' "$out" | grep -q "sn: $nan_want NaN voxels stored as no data" &&
  ok "prep reports $nan_want NaN voxels" || bad "prep's NaN count (want $nan_want): $out"
"$I" "$T/sn" | grep -q "^no data    $nan_want voxels (NaN in the input)" &&
  ok "brickwall-info reports $nan_want NaN voxels" || bad "brickwall-info's NaN count: $("$I" "$T/sn" | grep 'no data')"
"$I" "$T/sn" --verify > /dev/null && ok "the NaN store verifies" || bad "--verify on the NaN store"
fill=$("$I" "$T/sn" | sed -n 's/.*"input_at_stored_0":\([^,}]*\).*/\1/p')
$MK nanmap "$T/nan2.raw" "$T/fill.raw" $N $N $N "$fill" &&
  "$P" "$T/fill.raw" --dims $N,$N,$N --type f32 --brick 16 -o "$T/sf" --quiet > /dev/null ||
  bad "prep the filled map (outside = $fill)"
for l in 2 1; do
  "$I" "$T/sn" --export $l "$T/n$l.x" > /dev/null && "$I" "$T/sf" --export $l "$T/f$l.x" > /dev/null ||
    bad "export level $l"
done
cmp -s "$T/n2.x" "$T/f2.x" && ok "finest level = the filled map's (outside $fill), voxel for voxel" ||
  bad "the finest levels differ ($(cmp "$T/n2.x" "$T/f2.x" | head -1))"
m=$($MK validmean "$T/n2.x" $N $N $N "$T/n1.x" 20 20 20) &&
  ok "level 1 averages only valid voxels ($m)" || bad "level 1 of the NaN store: $m"
$MK validmean "$T/n2.x" $N $N $N "$T/f1.x" 20 20 20 > /dev/null 2>&1 &&
  bad "the filled map's plain means pass the valid-mean check (the check cannot fail)" ||
  ok "the plain means of the filled map fail the valid-mean check"

. tests/lib/device.sh
need_device nodata_cli "$T/sn"   # no device: exit 1 (77 under BRICKWALL_NO_DEVICE=1)
W="$T/wall.json"; echo '{"tiles": [2, 1], "tile_px": [48, 40], "mullion_px": [4, 0]}' > "$W"
CAM=orbit:azimuth=35,elevation=25
render() {  # store dir args...
  s=$1; d=$2; shift 2
  "$BUILD/brickwall-render" --store "$T/$s" --wall "$W" --camera $CAM --lod-error 0 \
    --out "$T/$d" --quiet "$@" > /dev/null 2>&1
}
stat_of() { "$C" "$T/$1" "$T/$2" | tail -1 | sed "s/.*$3=\([^ ]*\).*/\1/"; }
for tf in grey rainbow; do
  render sn "rn_$tf" --tf $tf && render sf "rf_$tf" --tf $tf || bad "$tf renders"
  m=$(stat_of "rn_$tf" "rf_$tf" max_abs); p=$(stat_of "rn_$tf" "rf_$tf" psnr)
  awk -v m="$m" 'BEGIN { exit !(m <= 1.5 / 255) }' &&
    ok "$tf: the NaN map renders as the filled map (max $m, $p dB)" ||
    bad "$tf: NaN map vs filled map: max_abs $m ($p dB)"
done
# A TF opaque (0.3) at its low end: the filled map's outside fogs, no data
# must not.
cat > "$T/fog.json" <<'EOF'
[{"Name": "fog", "ColorSpace": "RGB", "RGBPoints": [0, 0.2, 0.4, 1, 1, 1, 0.9, 0.3],
  "Points": [0, 0.3, 0.5, 0, 1, 0.9, 0.5, 0]}]
EOF
render sn fog_n --tf "$T/fog.json" --tf-rescale && render sf fog_f --tf "$T/fog.json" --tf-rescale &&
  "$BUILD/brickwall-ref" --store "$T/sn" --wall "$W" --camera $CAM --tf "$T/fog.json" --tf-rescale \
    --png --out "$T/fog_ref" > /dev/null 2>&1 && rm -f "$T/fog_ref"/*.exr || bad "fog renders"
pr=$(stat_of fog_n fog_ref psnr); pf=$(stat_of fog_n fog_f psnr)
awk -v a="$pr" -v b="$pf" 'BEGIN { exit !(a > 40 && b < 25) }' &&
  ok "no data is transparent under a TF opaque at its low end: ref $pr dB, filled map $pf dB" ||
  bad "fog TF: NaN map vs ref $pr dB (want > 40), vs the filled map $pf dB (want < 25)"

# ---- +-Inf ------------------------------------------------------------------------
$MK addinf "$T/nan.raw" "$T/inf.raw" || bad "mkct addinf"
err=$("$P" "$T/inf.raw" --dims $N,$N,$N --type f32 --brick 16 -o "$T/si" --quiet 2>&1 >/dev/null)
n=$(printf '%s\n' "$err" | grep -c .)
[ "$n" -eq 1 ] && printf '%s' "$err" | grep -q 'warning: .*inf.raw: 2 voxels are +-Inf, stored at the ends of the value range' &&
  ok "+-Inf: one warning line ($err)" || bad "+-Inf warning ($n lines): $err"
"$I" "$T/si" --export 2 "$T/i2.x" > /dev/null
v=$($MK u16at "$T/i2.x" 0 1)
[ "$v" = "65535 1" ] && ok "+Inf stored 65535, -Inf stored 1 (the valid ends)" || bad "+-Inf stored as $v"

# ---- NIfTI-2 ----------------------------------------------------------------------
$MK twelve "$T/a12.raw" "$T/u16.raw" 30 20 10 && $MK phantom "$T/ct.raw" 30 20 10 || bad "mkct volumes"
finest() {  # store: writes its finest level to store.x
  "$I" "$1" --export $(( $("$I" "$1" | sed -n 's/^levels *//p') - 1 )) "$1.x" > /dev/null
}
rt() {  # name raw type: NIfTI-2 le, be and gzip of raw; exports vs the raw prep's
  name=$1; raw=$2; ty=$3
  "$P" "$T/$raw" --dims 30,20,10 --type $ty --brick 8 -o "$T/raw_$name" --quiet > /dev/null &&
    finest "$T/raw_$name" || { bad "$name: raw prep"; return; }
  $MK nifti2 "$T/$raw" "$T/$name.nii" $ty 30 20 10 0.5 0.75 2 &&
    $MK nifti2 "$T/$raw" "$T/${name}_be.nii" $ty 30 20 10 0.5 0.75 2 big &&
    gzip -c "$T/$name.nii" > "$T/$name.nii.gz" || { bad "$name: mkct nifti2"; return; }
  good=0
  for f in "$name.nii" "${name}_be.nii" "$name.nii.gz"; do
    "$P" "$T/$f" --brick 8 -o "$T/s_$f" --quiet > /dev/null &&
      finest "$T/s_$f" &&
      cmp -s "$T/s_$f.x" "$T/raw_$name.x" &&
      "$I" "$T/s_$f" | grep -q '^spacing    0.5 0.75 2$' && good=$((good + 1))
  done
  [ $good -eq 3 ] && ok "NIfTI-2 $ty (little, big, gzip) round-trips voxel for voxel, spacing 0.5 0.75 2" ||
    bad "NIfTI-2 $ty: $good of 3 round trips"
}
rt u16 u16.raw u16
rt i16 ct.raw i16
cmp -s "$T/raw_u16.x" "$T/u16.raw" && ok "u16 export = the input bytes" || bad "u16 export differs from the input"
# f32 with NaN through NIfTI-2: the same no-data store as the raw prep.
$MK nifti2 "$T/nan.raw" "$T/nan.nii" f32 $N $N $N 1 1 1 &&
  "$P" "$T/nan.nii" --brick 16 -o "$T/snii" --quiet > /dev/null &&
  "$I" "$T/snii" --export 2 "$T/snii.x" > /dev/null && cmp -s "$T/snii.x" "$T/n2.x" &&
  "$I" "$T/snii" | grep -q "^no data    $nan_want voxels" &&
  ok "a NIfTI-2 float map with NaN = the raw prep, no data counted" || bad "NIfTI-2 f32 with NaN"

# ---- bad input ------------------------------------------------------------------
patch() {  # in out offset hexbytes: a copy of in with bytes replaced
  $PY -c "
import sys
b = bytearray(open(sys.argv[1], 'rb').read())
o = int(sys.argv[3]); v = bytes.fromhex(sys.argv[4])
b[o:o + len(v)] = v
open(sys.argv[2], 'wb').write(b)" "$@"
}
patch "$T/u16.nii" "$T/b1.nii" 4 6e2b3200000a1a0a     # \r\n swapped out of the magic
expect_error "NIfTI-2 bad magic" "b1.nii: bad magic (expected 'n+2'" "$P" "$T/b1.nii" -o "$T/nostore"
patch "$T/u16.nii" "$T/b2.nii" 4 6e6932000d0a1a0a
expect_error "NIfTI-2 pair magic" "b2.nii: magic 'ni2': .hdr/.img pairs are not supported" \
  "$P" "$T/b2.nii" -o "$T/nostore"
patch "$T/u16.nii" "$T/b3.nii" 24 0000000001000000      # dim[1] = 2^32
expect_error "NIfTI-2 dim[1] 2^32" "b3.nii: field 'dim\[1\]': bad value 4294967296 (must be in 1..2^31)" \
  "$P" "$T/b3.nii" -o "$T/nostore"
patch "$T/u16.nii" "$T/b4.nii" 168 1002000000000000     # vox_offset 528 < 544
expect_error "NIfTI-2 vox_offset 528" "b4.nii: field 'vox_offset': bad value 528 (must be a whole number >= 544)" \
  "$P" "$T/b4.nii" -o "$T/nostore"
head -c 400 "$T/u16.nii" > "$T/b5.nii"
expect_error "NIfTI-2 truncated header" "b5.nii: truncated header: 400 of 540 bytes (NIfTI-2)" \
  "$P" "$T/b5.nii" -o "$T/nostore"
head -c 3000 "$T/u16.nii" > "$T/b6.nii"
expect_error "NIfTI-2 truncated data" "b6.nii: truncated: data needs 12000 bytes after offset 544, file has 3000" \
  "$P" "$T/b6.nii" -o "$T/nostore"
$PY -c "import struct; open('$T/allnan.raw', 'wb').write(struct.pack('<8f', *[float('nan')] * 8))"
expect_error "an all-NaN map" "allnan.raw: no finite voxel: all 8 voxels are NaN or infinite" \
  "$P" "$T/allnan.raw" --dims 2,2,2 --type f32 -o "$T/nostore"
[ -e "$T/nostore" ] && bad "a store was left by a refused prep"

report nodata_cli
