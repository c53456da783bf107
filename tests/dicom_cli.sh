#!/bin/sh
# tests/dicom_cli.sh - a folder of DICOM slices as input (converted with
# dcm2niix), from the command line.  A CT series made by tests/lib/mkct.py
# (pydicom; int16 pixels with RescaleSlope/Intercept) preps:
#   - to the same voxels as its NIfTI conversion (dcm2niix run here) and as
#     the helper's HU volume with its rows reversed (dcm2niix writes rows
#     bottom-up), so spacing and HU are kept: the mapping is in HU, the
#     input type int16, the spacing 0.7 0.8 1.5;
#   - a second series of the same HU stored with slope 0.5 gives the same
#     store voxels (the rescale is applied);
#   - without dcm2niix on PATH, a non-DICOM file with a DICOM preamble, or
#     two series in one folder: one line, exit 1, no store and no
#     temporary directory left behind.
BUILD=${BUILD:-build}
PY=/usr/bin/python3
T=$(mktemp -d /tmp/bw_dicom_cli_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
P="$BUILD/brickwall-prep"
I="$BUILD/brickwall-info"
MK="$PY tests/lib/mkct.py"
mkdir -p "$T/tmp" && export TMPDIR="$T/tmp"
X=32; Y=24; Z=16

$MK phantom "$T/ct.raw" $X $Y $Z && $MK flipy "$T/ct.raw" "$T/flip.raw" $X $Y $Z || bad "mkct phantom"
mkdir -p "$T/s1" "$T/s2" "$T/nii"
$MK dicom "$T/s1" "$T/ct.raw" $X $Y $Z 0.7 0.8 1.5 1 -1024 &&
  $MK dicom "$T/s2" "$T/ct.raw" $X $Y $Z 0.7 0.8 1.5 0.5 -1024 || bad "mkct dicom"
[ "$(ls "$T/s1" | wc -l)" -eq $Z ] && ok "the helper wrote $Z slices" || bad "the helper's series"

finest() {  # store: its finest level into store.x
  "$I" "$1" --export $(( $("$I" "$1" | sed -n 's/^levels *//p') - 1 )) "$1.x" > /dev/null
}
out=$("$P" "$T/s1" --brick 8 -o "$T/d1" --quiet 2>&1) && finest "$T/d1" ||
  bad "prep the DICOM folder: $out"
dcm2niix -z n -b n -f conv -o "$T/nii" "$T/s1" > "$T/dcm2niix.log" 2>&1 &&
  "$P" "$T/nii/conv.nii" --brick 8 -o "$T/n1" --quiet > /dev/null && finest "$T/n1" ||
  bad "dcm2niix + prep of its NIfTI ($(tail -1 "$T/dcm2niix.log"))"
cmp -s "$T/d1.x" "$T/n1.x" && ok "the DICOM folder = its NIfTI conversion, voxel for voxel" ||
  bad "the DICOM store differs from its NIfTI conversion's"
"$P" "$T/flip.raw" --dims $X,$Y,$Z --type i16 --brick 8 -o "$T/r1" --quiet > /dev/null && finest "$T/r1" ||
  bad "prep the HU raw"
cmp -s "$T/d1.x" "$T/r1.x" && ok "= the helper's HU voxels (rows reversed), voxel for voxel" ||
  bad "the DICOM store differs from the HU volume it was made from"
info=$("$I" "$T/d1")
m1=$(printf '%s\n' "$info" | grep '^mapping'); m2=$("$I" "$T/r1" | grep '^mapping')
printf '%s\n' "$info" | grep -q '^spacing    0.7 0.8 1.5$' &&
  printf '%s\n' "$info" | grep -q '^type       u16 (input i16)$' &&
  printf '%s\n' "$info" | grep -q '"input_format":"dicom"' && [ "$m1" = "$m2" ] &&
  printf '%s' "$m1" | grep -q 'stored 0 = -1000, ' &&
  ok "spacing 0.7 0.8 1.5, int16 input, mapping in HU ($m1)" ||
  bad "the DICOM store's info: $(printf '%s\n' "$info" | sed -n 3,5p)"
"$P" "$T/s2" --brick 8 -o "$T/d2" --quiet > /dev/null && finest "$T/d2" && cmp -s "$T/d2.x" "$T/d1.x" &&
  [ "$("$I" "$T/d2" | grep '^mapping')" = "$m1" ] &&
  ok "RescaleSlope 0.5 gives the same HU store" || bad "the slope-0.5 series differs"
[ -z "$(ls "$T/tmp")" ] && ok "no temporary directory left after the conversions" ||
  bad "left in TMPDIR: $(ls "$T/tmp")"

# ---- bad input ------------------------------------------------------------------
expect_error "without dcm2niix: what to install" \
  "s1: a folder of DICOM slices needs dcm2niix to convert it, which is not installed (apt-get install dcm2niix)" \
  env PATH=/nonexistent "$P" "$T/s1" -o "$T/nostore"
mkdir -p "$T/junk"
{ head -c 128 /dev/zero; printf 'DICM'; head -c 300 /dev/zero | tr '\0' 'x'; } > "$T/junk/a.dcm"
expect_error "a non-DICOM file with the preamble" "junk: dcm2niix failed (exit [0-9]*): " \
  "$P" "$T/junk" -o "$T/nostore"
mkdir -p "$T/two" && cp "$T/s1"/* "$T/two/"
$MK phantom "$T/small.raw" 16 16 4 && mkdir -p "$T/s3" && $MK dicom "$T/s3" "$T/small.raw" 16 16 4 1 1 1 1 0 &&
  for f in "$T/s3"/*; do cp "$f" "$T/two/b_$(basename "$f")"; done
expect_error "two series in one folder" "two: dcm2niix made 2 volumes (several series" \
  "$P" "$T/two" -o "$T/nostore"
[ -e "$T/nostore" ] && bad "a store was left by a refused prep"
[ -z "$(ls "$T/tmp")" ] && ok "no temporary directory left after the failures" ||
  bad "left in TMPDIR after failures: $(ls "$T/tmp")"

report dicom_cli
