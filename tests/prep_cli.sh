#!/bin/sh
# tests/prep_cli.sh - end-to-end tests of brickwall-prep and brickwall-info.
#
# Inputs are written by tests/lib/mkvol.py (fixed-seed pseudo-random voxels);
# every store is read back with `brickwall-info --export` and compared byte
# for byte, coarse levels are recomputed independently in Python, and broken
# inputs must fail with one line on stderr and leave no store behind.
# Prints PASS/FAIL lines and "prep_cli: N passed, N failed"; exits non-zero
# when anything failed.  Run from the repository root (BUILD=build).
BUILD=${BUILD:-build}
PREP=$BUILD/brickwall-prep
INFO=$BUILD/brickwall-info
MKVOL="${PYTHON:-/usr/bin/python3} tests/lib/mkvol.py"

. tests/lib/report.sh
T=$(mktemp -d /tmp/prep_cli.XXXXXX) || { echo "FAIL setup: mktemp"; exit 1; }
trap 'rm -rf "$T"' EXIT
trap 'exit 130' INT TERM

if [ ! -x "$PREP" ] || [ ! -x "$INFO" ]; then
  bad setup "$PREP or $INFO not built (run make all)"
  report prep_cli
  exit 1
fi

# ---- helpers ----------------------------------------------------------------

# nlevels STORE: the "levels N" line of the summary.
nlevels() { "$INFO" "$1" 2>/dev/null | sed -n 's/^levels  *\([0-9][0-9]*\)$/\1/p'; }

# level_dims STORE L: "XxYxZ" of level L from the summary's level table.
level_dims() {
  "$INFO" "$1" 2>/dev/null | awk -v l="$2" '$1 == l && $2 ~ /^[0-9]+x[0-9]+x[0-9]+$/ { print $2 }'
}

# level_table STORE: every level's dims, space separated, root first.
level_table() {
  "$INFO" "$1" 2>/dev/null | awk '$1 ~ /^[0-9]+$/ && $2 ~ /^[0-9]+x[0-9]+x[0-9]+$/ { printf "%s%s", s, $2; s = " " }'
}

# summary_dims STORE: "X x Y x Z" from the summary.
summary_dims() { "$INFO" "$1" 2>/dev/null | sed -n 's/^dims  *//p'; }

# roundtrip NAME WANT.raw "X x Y x Z" PREP-ARGS...: preps into a store, checks
# the summary's dims, exports the finest level and compares it with WANT.raw.
roundtrip() {
  rt_name=$1 rt_want=$2 rt_dims=$3
  shift 3
  rt_st=$T/rt_$rt_name.store
  if ! "$PREP" "$@" -o "$rt_st" --quiet > "$T/rt.out" 2> "$T/rt.err"; then
    bad "$rt_name" "prep failed: $(head -n 1 "$T/rt.err")"
    return
  fi
  rt_n=$(nlevels "$rt_st")
  if [ -z "$rt_n" ]; then
    bad "$rt_name" "brickwall-info prints no 'levels N' line"
    return
  fi
  rt_got=$(summary_dims "$rt_st")
  if [ "$rt_got" != "$rt_dims" ]; then
    bad "$rt_name" "summary dims '$rt_got', expected '$rt_dims'"
    return
  fi
  if ! "$INFO" "$rt_st" --export $((rt_n - 1)) "$T/rt.exp" > /dev/null 2> "$T/rt.err"; then
    bad "$rt_name" "export of level $((rt_n - 1)) failed: $(head -n 1 "$T/rt.err")"
    return
  fi
  if cmp -s "$rt_want" "$T/rt.exp"; then
    ok "$rt_name"
  else
    bad "$rt_name" "finest level $((rt_n - 1)) differs from the input: $(cmp "$rt_want" "$T/rt.exp" 2>&1 | head -n 1)"
  fi
  rm -rf "$rt_st" "$T/rt.exp"
}

# no_store STORE: true when neither STORE nor STORE.tmp.* exists.
no_store() {
  [ ! -e "$1" ] || return 1
  for ns_f in "$1".tmp.*; do
    [ -e "$ns_f" ] && return 1
  done
  return 0
}

# refuses NAME "SUB1;SUB2" STORE PREP-ARGS...: prep must fail with exactly one
# stderr line holding every substring, print nothing on stdout and leave
# neither STORE nor STORE.tmp.* behind.
refuses() {
  b_name=$1 b_want=$2 b_st=$3
  shift 3
  "$PREP" "$@" -o "$b_st" > "$T/bad.out" 2> "$T/bad.err"
  b_rc=$?
  b_lines=$(wc -l < "$T/bad.err" | tr -d ' ')
  b_msg=$(head -n 1 "$T/bad.err")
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
      bad "bad_$b_name" "message lacks '$b_sub': $b_msg"
      return
    fi
  done
  IFS=$b_old_ifs
  if [ -s "$T/bad.out" ]; then
    bad "bad_$b_name" "printed on stdout: $(head -n 1 "$T/bad.out")"
    return
  fi
  if ! no_store "$b_st"; then
    bad "bad_$b_name" "left $(ls -d "$b_st" "$b_st".tmp.* 2>/dev/null | tr '\n' ' ')behind"
    rm -rf "$b_st" "$b_st".tmp.*
    return
  fi
  ok "bad_$b_name"
}

# ---- 1. round trips ---------------------------------------------------------

$MKVOL raw "$T/a.raw" 1 11
roundtrip raw_u8_1x1x1 "$T/a.raw" "1 x 1 x 1" "$T/a.raw" --dims 1,1,1 --type u8
$MKVOL raw "$T/a.raw" 2 12
roundtrip raw_u16_1x1x1 "$T/a.raw" "1 x 1 x 1" "$T/a.raw" --dims 1,1,1 --type u16
$MKVOL raw "$T/a.raw" 10500 13
roundtrip raw_u8_7x300x5 "$T/a.raw" "7 x 300 x 5" "$T/a.raw" --dims 7,300,5 --type u8 --brick 16
$MKVOL raw "$T/a.raw" 21000 14
roundtrip raw_u16_7x300x5 "$T/a.raw" "7 x 300 x 5" "$T/a.raw" --dims 7,300,5 --type u16 --brick 8 --shards 3
$MKVOL swap16 "$T/a.raw" "$T/a.swapped"
roundtrip raw_u16_big_endian "$T/a.swapped" "7 x 300 x 5" "$T/a.raw" --dims 7,300,5 --type u16 --endian big --brick 8
$MKVOL raw "$T/a.raw" $((257 * 257 * 257 * 2)) 15
roundtrip raw_u16_257cubed "$T/a.raw" "257 x 257 x 257" "$T/a.raw" --dims 257,257,257 --type u16 --brick 64 --shards 2
rm -f "$T/a.raw" "$T/a.swapped"

$MKVOL nrrd "$T/g.nrrd" u16 33 20 17 21 gzip "$T/g.want"
roundtrip nrrd_gzip_u16 "$T/g.want" "33 x 20 x 17" "$T/g.nrrd" --brick 8
$MKVOL nrrd "$T/r.nrrd" u8 33 20 17 22 raw "$T/r.want"
roundtrip nrrd_raw_u8 "$T/r.want" "33 x 20 x 17" "$T/r.nrrd" --brick 8
$MKVOL nhdr "$T/d.nhdr" "$T/d_data.raw" u16 19 23 29 23 "$T/d.want"
roundtrip nhdr_detached_u16 "$T/d.want" "19 x 23 x 29" "$T/d.nhdr" --brick 16
$MKVOL nhdr "$T/e.nhdr" "$T/e_data.raw" u8 19 23 29 24 "$T/e.want"
roundtrip nhdr_detached_u8 "$T/e.want" "19 x 23 x 29" "$T/e.nhdr" --brick 16

# The NRRD's "spacings: 0.5 1 2" must reach the store.
"$PREP" "$T/g.nrrd" -o "$T/sp.store" --quiet > /dev/null 2>&1
sp=$("$INFO" "$T/sp.store" 2>/dev/null | sed -n 's/^spacing  *//p')
if [ "$sp" = "0.5 1 2" ]; then ok nrrd_spacings; else bad nrrd_spacings "spacing '$sp', expected '0.5 1 2'"; fi
rm -rf "$T/sp.store"

$MKVOL nifti "$T/n8.nii.gz" u8 31 17 13 31 "$T/n8.want"
roundtrip nifti_gz_u8 "$T/n8.want" "31 x 17 x 13" "$T/n8.nii.gz" --brick 8
$MKVOL nifti "$T/n16.nii.gz" u16 31 17 13 32 "$T/n16.want"
roundtrip nifti_gz_u16 "$T/n16.want" "31 x 17 x 13" "$T/n16.nii.gz" --brick 8
$MKVOL nifti "$T/n16.nii" u16 31 17 13 33 "$T/n16b.want"
roundtrip nifti_plain_u16 "$T/n16b.want" "31 x 17 x 13" "$T/n16.nii" --brick 8

MRI=/usr/share/mricron/templates/ch2better.nii.gz
if [ -r "$MRI" ]; then
  $MKVOL niftidata "$MRI" "$T/mri.want"
  roundtrip nifti_mri_ch2better "$T/mri.want" "301 x 370 x 316" "$MRI" --brick 64 --shards 4
  rm -f "$T/mri.want"
else
  bad nifti_mri_ch2better "$MRI missing"
fi

# i16 with --range: every voxel against round((v-lo)/(hi-lo)*65535), clamped.
$MKVOL i16 "$T/s.raw" 20 10 6 41 -2000 4000
if "$PREP" "$T/s.raw" --dims 20,10,6 --type i16 --range -1000,3000 -o "$T/s.store" \
     --quiet > /dev/null 2> "$T/s.err" &&
   n=$(nlevels "$T/s.store") &&
   "$INFO" "$T/s.store" --export $((n - 1)) "$T/s.exp" > /dev/null 2>> "$T/s.err"; then
  if msg=$($MKVOL rangecheck "$T/s.raw" 20 10 6 -1000 3000 "$T/s.exp"); then
    ok raw_i16_range
  else
    bad raw_i16_range "$msg"
  fi
  map=$("$INFO" "$T/s.store" 2>/dev/null | sed -n 's/^mapping  *//p')
  if [ "$map" = "stored 0 = -1000, stored 65535 = 3000 (input units)" ]; then
    ok raw_i16_range_mapping
  else
    bad raw_i16_range_mapping "mapping '$map', expected stored 0 = -1000, stored 65535 = 3000"
  fi
else
  bad raw_i16_range "$(head -n 1 "$T/s.err")"
fi
rm -rf "$T/s.store" "$T/s.exp"
# ... and without --range: the data's own min and max map to 0 and 65535.
if "$PREP" "$T/s.raw" --dims 20,10,6 --type i16 -o "$T/s.store" \
     --quiet > /dev/null 2> "$T/s.err" &&
   n=$(nlevels "$T/s.store") &&
   "$INFO" "$T/s.store" --export $((n - 1)) "$T/s.exp" > /dev/null 2>> "$T/s.err"; then
  if msg=$($MKVOL rangecheck "$T/s.raw" 20 10 6 auto auto "$T/s.exp"); then
    ok raw_i16_minmax
  else
    bad raw_i16_minmax "$msg"
  fi
else
  bad raw_i16_minmax "$(head -n 1 "$T/s.err")"
fi
rm -rf "$T/s.store" "$T/s.exp" "$T/s.raw"

# Synthetic gradient: slice k holds round(65535*k/(nz-1)).
$MKVOL gradient 5 4 9 "$T/grad.want"
roundtrip synthetic_gradient "$T/grad.want" "5 x 4 x 9" --synthetic gradient:5,4,9 --brick 4

# ---- 2. verify --------------------------------------------------------------

for cfg in "4 1" "8 3" "16 8" "64 1" "5 8"; do
  # shellcheck disable=SC2086
  set -- $cfg
  st=$T/v_$1_$2.store
  name=verify_brick$1_shards$2
  if ! out=$("$PREP" --synthetic demo:48,40,33 --brick "$1" --shards "$2" --replicated 1 -o "$st" --quiet 2>&1); then
    bad "$name" "prep failed: $out"
    continue
  fi
  nb=$(echo "$out" | sed -n 's/.* \([0-9][0-9]*\) bricks,.*/\1/p')
  vout=$("$INFO" "$st" --verify 2>&1)
  vrc=$?
  if [ "$vrc" -ne 0 ]; then
    bad "$name" "exit $vrc: $(echo "$vout" | head -n 1)"
  elif ! echo "$vout" | grep -q ": $nb bricks verified"; then
    bad "$name" "expected '$nb bricks verified', got: $vout"
  else
    nsh=0
    for f in "$st"/shard-[0-9][0-9][0-9][0-9].bwd; do
      [ -f "$f" ] && nsh=$((nsh + 1))
    done
    if [ "$nsh" -ne "$2" ]; then
      bad "$name" "$nsh shard files, expected $2"
    else
      ok "$name"
    fi
  fi
  [ "$cfg" = "16 8" ] || rm -rf "$st"
done

# --replicated 0 keeps only the root (level 0 is always replicated).
st=$T/r0.store
"$PREP" --synthetic demo:48 --brick 16 --replicated 0 -o "$st" --quiet > /dev/null 2>&1
r=$("$INFO" "$st" 2>/dev/null | sed -n 's/^shards .*(+ replicated levels \(.*\))$/\1/p')
if [ "$r" = "0..0" ]; then ok replicated_0_root_only; else bad replicated_0_root_only "replicated levels '$r', expected '0..0'"; fi
rm -rf "$st"

# One flipped payload bit: exactly one bad brick, exit 1.
st=$T/flip.store
if "$PREP" --synthetic demo:48 --brick 16 --replicated 1 -o "$st" --quiet > /dev/null 2>&1 &&
   [ "$(wc -c < "$st/shard-0000.bwd")" -gt 8192 ]; then
  $MKVOL flip "$st/shard-0000.bwd" 5000
  vout=$("$INFO" "$st" --verify 2>&1)
  vrc=$?
  nbad=$(echo "$vout" | grep -c '^BAD brick')
  if [ "$vrc" -eq 1 ] && [ "$nbad" -eq 1 ]; then
    ok verify_flipped_payload
  else
    bad verify_flipped_payload "exit $vrc, $nbad 'BAD brick' lines (expected 1 and 1): $(echo "$vout" | head -n 2 | tr '\n' '|')"
  fi
  # ... and exporting the level holding it fails (leaving no file), while
  # the other levels still export.
  n=$(nlevels "$st")
  l=0
  nfailed=0
  partial=""
  while [ "$l" -lt "$n" ]; do
    if ! "$INFO" "$st" --export "$l" "$T/flip.exp$l" > /dev/null 2> "$T/flip.err"; then
      nfailed=$((nfailed + 1))
      [ -e "$T/flip.exp$l" ] && partial="$partial $l"
      ls "$T"/flip.exp$l.tmp.* > /dev/null 2>&1 && partial="$partial $l(tmp)"
    fi
    l=$((l + 1))
  done
  if [ "$nfailed" -ne 1 ]; then
    bad export_flipped_payload "$nfailed of $n level exports failed, expected 1"
  elif [ -n "$partial" ]; then
    bad export_flipped_payload "failed export of level(s)$partial left a file"
  else
    ok export_flipped_payload
  fi
else
  bad verify_flipped_payload "prep failed or shard-0000.bwd holds no payload"
fi
rm -rf "$st" "$T"/flip.exp*

# A flipped payload bit in coarse.bwd: the store still opens (a renderer
# draws around the brick, tests/corrupt.sh), --verify names the brick in
# coarse.bwd and exits 1.
st=$T/coarse_flip.store
"$PREP" --synthetic demo:48 --brick 16 -o "$st" --quiet > /dev/null 2>&1
$MKVOL flip "$st/coarse.bwd" 4200
"$INFO" "$st" --verify > "$T/cf.err" 2>&1
rc=$?
if [ "$rc" -eq 1 ] && [ "$(grep -c '^BAD brick .*coarse\.bwd: offset' "$T/cf.err")" -eq 1 ]; then
  ok coarse_flip_verify_fails
else
  bad coarse_flip_verify_fails "exit $rc, output: $(head -n 1 "$T/cf.err")"
fi
rm -rf "$st"

# Flipped bits in index.bwi (header, level table, JSON tail): opening fails.
st=$T/v_16_8.store
cp "$st/index.bwi" "$T/index.orig"
isize=$(wc -c < "$T/index.orig" | tr -d ' ')
for off in 30 200 $((isize - 2)); do
  cp "$T/index.orig" "$st/index.bwi"
  $MKVOL flip "$st/index.bwi" "$off"
  ok=1
  for mode in "" --verify; do
    "$INFO" "$st" $mode > /dev/null 2> "$T/idx.err"
    rc=$?
    if [ "$rc" -eq 0 ] || ! grep -q 'index\.bwi' "$T/idx.err"; then
      bad "index_flip_$off${mode:+_verify}" "exit $rc, stderr: $(head -n 1 "$T/idx.err")"
      ok=0
    fi
  done
  [ "$ok" = 1 ] && ok "index_flip_$off"
done
rm -rf "$st" "$T/index.orig"

# ---- 3. coarse levels are rounded 2x2x2 means --------------------------------

# coarse_check NAME STORE VSIZE: every level against the next finer one.
coarse_check() {
  cc_n=$(nlevels "$2")
  if [ -z "$cc_n" ] || [ "$cc_n" -lt 2 ]; then
    bad "$1" "store has '$cc_n' levels, expected >= 2"
    return
  fi
  cc_l=$((cc_n - 1))
  while [ "$cc_l" -ge 1 ]; do
    cc_c=$((cc_l - 1))
    if ! "$INFO" "$2" --export "$cc_l" "$T/cc_f.raw" > /dev/null 2> "$T/cc.err" ||
       ! "$INFO" "$2" --export "$cc_c" "$T/cc_c.raw" > /dev/null 2> "$T/cc.err"; then
      bad "$1" "export of level $cc_l or $cc_c failed: $(head -n 1 "$T/cc.err")"
      return
    fi
    cc_fd=$(level_dims "$2" "$cc_l" | tr x ' ')
    cc_cd=$(level_dims "$2" "$cc_c" | tr x ' ')
    # shellcheck disable=SC2086
    if ! cc_msg=$($MKVOL coarse "$T/cc_f.raw" $cc_fd "$3" "$T/cc_c.raw" $cc_cd); then
      bad "$1" "level $cc_c vs $cc_l: $cc_msg"
      return
    fi
    cc_l=$cc_c
  done
  ok "$1"
  rm -f "$T/cc_f.raw" "$T/cc_c.raw"
}

$MKVOL raw "$T/c.raw" $((9 * 7 * 5 * 2)) 51
"$PREP" "$T/c.raw" --dims 9,7,5 --type u16 --brick 4 -o "$T/c.store" --quiet > /dev/null 2>&1
t=$(level_table "$T/c.store")
if [ "$t" = "3x2x2 5x4x3 9x7x5" ]; then ok coarse_levels_9x7x5; else bad coarse_levels_9x7x5 "levels '$t', expected '3x2x2 5x4x3 9x7x5'"; fi
coarse_check coarse_mean_u16_9x7x5 "$T/c.store" 2
$MKVOL raw "$T/c.raw" $((13 * 1 * 6)) 52
"$PREP" "$T/c.raw" --dims 13,1,6 --type u8 --brick 2 -o "$T/c1.store" --quiet > /dev/null 2>&1
coarse_check coarse_mean_u8_13x1x6 "$T/c1.store" 1
"$PREP" --synthetic demo:37,21,11 --brick 8 -o "$T/c2.store" --quiet > /dev/null 2>&1
coarse_check coarse_mean_demo_37x21x11 "$T/c2.store" 2
rm -rf "$T/c.raw" "$T/c.store" "$T/c1.store" "$T/c2.store"

# ---- 4. bad inputs -------------------------------------------------------------

B=$T/badin
mkdir -p "$B"
$MKVOL raw "$B/r.raw" 64 61
$MKVOL raw "$B/short.raw" 100 62
$MKVOL raw "$B/long.raw" 200 63
for k in nrrd-magic nrrd-huge nrrd-notype nrrd-bzip2 nrrd-short nrrd-badgzip nrrd-gzshort; do
  $MKVOL bad "$k" "$B/${k#nrrd-}.nrrd"
done
$MKVOL bad nhdr-nodata "$B/nodata.nhdr"
$MKVOL bad nifti-bitpix "$B/bitpix.nii"
$MKVOL bad nifti-rgb "$B/rgb.nii"
O=$T/out.store

refuses nonexistent_input "$B/nope.raw" "$O" "$B/nope.raw" --dims 2,2,2 --type u8
refuses raw_no_dims "r.raw;--dims" "$O" "$B/r.raw" --type u8
refuses raw_no_type "r.raw;--type" "$O" "$B/r.raw" --dims 4,4,4
refuses raw_too_short "short.raw;100" "$O" "$B/short.raw" --dims 5,5,5 --type u8
refuses raw_too_long "long.raw;200" "$O" "$B/long.raw" --dims 5,5,5 --type u8
refuses raw_u16_size "r.raw;64" "$O" "$B/r.raw" --dims 4,4,4 --type u16
refuses dims_zero "--dims;0,4,4" "$O" "$B/r.raw" --dims 0,4,4 --type u8
refuses type_q32 "--type;q32" "$O" "$B/r.raw" --dims 4,4,4 --type q32
refuses brick_1 "--brick;'1'" "$O" "$B/r.raw" --dims 4,4,4 --type u8 --brick 1
refuses shards_0 "--shards;'0'" "$O" "$B/r.raw" --dims 4,4,4 --type u8 --shards 0
refuses nrrd_magic "magic.nrrd;magic" "$O" "$B/magic.nrrd"
refuses nrrd_huge_sizes "huge.nrrd;sizes" "$O" "$B/huge.nrrd"
refuses nrrd_no_type "notype.nrrd;type" "$O" "$B/notype.nrrd"
refuses nrrd_bzip2 "bzip2.nrrd;encoding;bzip2" "$O" "$B/bzip2.nrrd"
refuses nrrd_truncated "short.nrrd;truncated" "$O" "$B/short.nrrd"
refuses nrrd_corrupt_gzip "badgzip.nrrd;gzip" "$O" "$B/badgzip.nrrd"
refuses nrrd_truncated_gzip "gzshort.nrrd;gzip" "$O" "$B/gzshort.nrrd" --brick 16
refuses nhdr_missing_data "nodata.nhdr;missing_data.raw" "$O" "$B/nodata.nhdr"
refuses nifti_bitpix "bitpix.nii;bitpix" "$O" "$B/bitpix.nii"
refuses nifti_rgb "rgb.nii;datatype;128" "$O" "$B/rgb.nii"
refuses unwritable_output "/proc/brickwall_nope/store" /proc/brickwall_nope/store --synthetic gradient:8
refuses input_and_synthetic "INPUT;--synthetic" "$O" "$B/r.raw" --synthetic gradient:8
refuses unknown_option "--bogus" "$O" --synthetic gradient:8 --bogus
refuses synthetic_nosuch "nosuch" "$O" --synthetic nosuch:8
refuses mem_1M "--mem" "$O" --synthetic gradient:512,512,4 --mem 1M --quiet

# An existing store is neither replaced without --force, nor touched by a
# failing --force run; a good --force run replaces it.
E=$T/exists.store
"$PREP" --synthetic gradient:8 -o "$E" --quiet > /dev/null 2>&1
sum0=$(cksum < "$E/index.bwi")
"$PREP" --synthetic gradient:9 -o "$E" --quiet > "$T/bad.out" 2> "$T/bad.err"
rc=$?
lines=$(wc -l < "$T/bad.err" | tr -d ' ')
if [ "$rc" -ne 0 ] && [ "$lines" = 1 ] && grep -qF "$E" "$T/bad.err" &&
   [ "$(cksum < "$E/index.bwi")" = "$sum0" ] && [ "$(ls -d "$E"* | wc -l)" -eq 1 ]; then
  ok bad_existing_store
else
  bad bad_existing_store "exit $rc, $lines stderr lines: $(head -n 1 "$T/bad.err"); index changed or tmp left?"
fi
"$PREP" "$B/badgzip.nrrd" --force -o "$E" --quiet > /dev/null 2>&1
rc=$?
if [ "$rc" -ne 0 ] && [ "$(cksum < "$E/index.bwi")" = "$sum0" ] &&
   [ "$(ls -d "$E"* | wc -l)" -eq 1 ] && [ "$(summary_dims "$E")" = "8 x 8 x 8" ]; then
  ok force_failing_keeps_old
else
  bad force_failing_keeps_old "exit $rc; the old store was changed or debris left: $(ls -d "$E"* | tr '\n' ' ')"
fi
if "$PREP" --synthetic gradient:9 --force -o "$E" --quiet > /dev/null 2>&1 &&
   [ "$(summary_dims "$E")" = "9 x 9 x 9" ] && [ "$(ls -d "$E"* | wc -l)" -eq 1 ]; then
  ok force_replaces
else
  bad force_replaces "after --force: dims '$(summary_dims "$E")', entries: $(ls -d "$E"* | tr '\n' ' ')"
fi
rm -rf "$B" "$E"

# ---- 5. atomicity under signals ---------------------------------------------

# signal_prep SIG STORE: starts prep in the background, sends SIG after
# 0.3 s while it still runs (retrying bigger volumes if it had already
# finished), waits; sets rc to its exit status and done_k to 1 when the
# signal reached a running prep.
signal_prep() {
  done_k=0
  for sp_size in 1024 1536; do
    "$PREP" --synthetic "gradient:$sp_size" -o "$2" --brick 32 --quiet > /dev/null 2> "$T/sig.err" &
    bg=$!
    sleep 0.3
    # Linux: field 3 of /proc/PID/stat is the state; Z = exited, not reaped.
    sp_state=$(cut -d ' ' -f 3 "/proc/$bg/stat" 2> /dev/null)
    if [ -n "$sp_state" ] && [ "$sp_state" != Z ] && kill "-$1" "$bg" 2> /dev/null; then
      { wait "$bg"; } 2> /dev/null
      rc=$?
      done_k=1
      return
    fi
    wait "$bg"
    rm -rf "$2" "$2".tmp.*
  done
}

K=$T/killed
signal_prep KILL "$K"
if [ "$done_k" = 0 ]; then
  bad sigkill_no_store "prep finished in 0.3 s even at gradient:1536"
elif [ -e "$K" ]; then
  bad sigkill_no_store "$K exists after kill -9 (exit $rc)"
elif "$INFO" "$K" > /dev/null 2>&1; then
  bad sigkill_no_store "brickwall-info opens $K after kill -9"
else
  ok sigkill_no_store
fi
rm -rf "$K" "$K".tmp.*

signal_prep TERM "$K"
if [ "$done_k" = 0 ]; then
  bad sigterm_clean "prep finished in 0.3 s even at gradient:1536"
elif [ "$rc" -eq 0 ]; then
  bad sigterm_clean "exit 0 after SIGTERM (store complete anyway: $([ -e "$K" ] && echo yes || echo no))"
elif ! no_store "$K"; then
  bad sigterm_clean "exit $rc, but left $(ls -d "$K" "$K".tmp.* 2>/dev/null | tr '\n' ' ')"
elif [ "$(wc -l < "$T/sig.err" | tr -d ' ')" != 1 ] || ! grep -q 'signal 15' "$T/sig.err"; then
  bad sigterm_clean "exit $rc, stderr not one line naming signal 15: $(tr '\n' '|' < "$T/sig.err")"
else
  ok sigterm_clean
fi
rm -rf "$K" "$K".tmp.*

# ---- 6. memory ------------------------------------------------------------------

M=$T/mem.store
/usr/bin/time -f '%M' -o "$T/time.out" "$PREP" --synthetic gradient:512 --mem 64M -o "$M" --quiet > "$T/mem.out" 2> "$T/mem.err"
rc=$?
rss=$(sed -n 's/.*peak RSS \([0-9][0-9]*\)\(\.[0-9]*\)\{0,1\} MiB.*/\1/p' "$T/mem.out")
if [ "$rc" -ne 0 ]; then
  bad mem_64M "exit $rc: $(head -n 1 "$T/mem.err")"
elif [ -z "$rss" ]; then
  bad mem_64M "no 'peak RSS X MiB' in: $(cat "$T/mem.out")"
elif [ "$rss" -ge 128 ]; then
  bad mem_64M "peak RSS $rss MiB >= 128 MiB for --mem 64M"
else
  ok mem_64M
fi
kb=$(tail -n 1 "$T/time.out")
if [ -n "$kb" ] && [ "$kb" -lt $((128 * 1024)) ]; then
  ok mem_64M_time
else
  bad mem_64M_time "/usr/bin/time max RSS '$kb' KiB >= 128 MiB"
fi
# The store made under the tight budget is still complete and correct.
if "$INFO" "$M" --verify > /dev/null 2>&1 && [ "$(level_table "$M")" = "64x64x64 128x128x128 256x256x256 512x512x512" ]; then
  ok mem_64M_store_verifies
else
  bad mem_64M_store_verifies "verify failed or levels '$(level_table "$M")'"
fi
rm -rf "$M"

# ---- 7. shards are balanced -------------------------------------------------

S=$T/shards.store
if "$PREP" --synthetic gradient:128 --brick 16 --shards 3 -o "$S" --quiet > /dev/null 2> "$T/sh.err"; then
  sizes=""
  for k in 0 1 2; do
    f=$S/shard-000$k.bwd
    [ -f "$f" ] && sizes="$sizes $(wc -c < "$f" | tr -d ' ')"
  done
  # shellcheck disable=SC2086
  set -- $sizes
  if [ $# -ne 3 ]; then
    bad shards_3_balanced "only $# of shard-0000..0002.bwd exist"
  elif [ -e "$S/shard-0003.bwd" ]; then
    bad shards_3_balanced "a fourth shard-0003.bwd exists"
  else
    min=$1 max=$1
    for s in "$@"; do
      [ "$s" -lt "$min" ] && min=$s
      [ "$s" -gt "$max" ] && max=$s
    done
    if [ $(((max - min) * 10)) -le "$max" ]; then
      ok shards_3_balanced
    else
      bad shards_3_balanced "sizes$sizes differ by more than 10%"
    fi
  fi
else
  bad shards_3_balanced "prep failed: $(head -n 1 "$T/sh.err")"
fi
rm -rf "$S"

# ---- 8. flat volume -----------------------------------------------------------

$MKVOL raw "$T/flat.raw" $((400 * 300 * 3)) 81
F=$T/flat.store
if "$PREP" "$T/flat.raw" --dims 400,300,3 --type u8 --brick 64 -o "$F" --quiet > /dev/null 2> "$T/fl.err"; then
  n=$(nlevels "$F")
  t=$(level_table "$F")
  if [ "$n" = 4 ] && [ "$t" = "50x38x1 100x75x1 200x150x2 400x300x3" ]; then
    ok flat_levels
  else
    bad flat_levels "levels '$n' ($t), expected 4 (50x38x1 100x75x1 200x150x2 400x300x3)"
  fi
  coarse_check flat_coarse_means "$F" 1
else
  bad flat_levels "prep failed: $(head -n 1 "$T/fl.err")"
fi
rm -rf "$F"
roundtrip flat_roundtrip "$T/flat.raw" "400 x 300 x 3" "$T/flat.raw" --dims 400,300,3 --type u8 --brick 64

report prep_cli
