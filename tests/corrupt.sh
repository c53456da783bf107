#!/bin/sh
# tests/corrupt.sh - corruption is rendered around, not fatal.  Random bits
# flipped in random bricks of random shards (and in one brick's parent, so
# the search climbs past a damaged ancestor), then on 1 and 3 ranks, at a
# fixed level and in level-of-detail mode: the run completes with exit 0;
# each damaged brick met is reported once per rank in one line (rank, id,
# level, file, offset, expected and actual CRC, what was drawn instead);
# the stats' corrupt_bricks counts those lines; every pixel outside the
# damaged bricks' screen rectangles equals the intact store's picture;
# inside, the picture is not empty and differs from the intact one by no
# more than a render at the stand-in's level does; 3 ranks draw what 1
# draws.  brickwall-info --verify lists exactly the damaged bricks and
# exits 1.  A damaged root in coarse.bwd has no ancestor: drawn empty, said
# so.  Every render runs under a timeout.  BRICKWALL_SEED=N repeats a run.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_corrupt_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
PY=/usr/bin/python3
C="$PY tests/lib/corrupt.py"
INFO=$BUILD/brickwall-info
WALL=tests/data/wall_small.json
CAM=orbit:azimuth=30,elevation=20
FRAMES=2
R="$BUILD/brickwall-render --wall $WALL --camera $CAM --tf rainbow --frames $FRAMES --quiet"
render1() { timeout 120 $R "$@"; }
# 3 ranks on one machine: each rank reads the others' shards by MPI_Get
# (render3) or from their files (render3n, --node-read's default)
render3() { timeout 180 sh tools/mpirun.sh 3 $R --node-read off "$@"; }
render3n() { timeout 180 sh tools/mpirun.sh 3 $R --node-read on "$@"; }
SEED=${BRICKWALL_SEED:-$(date +%s)}
echo "seed $SEED (BRICKWALL_SEED=$SEED repeats this run)"

# levels 0-1 in coarse.bwd, 2-3 (8 and 343 bricks) in 3 shards
"$BUILD/brickwall-prep" --synthetic demo:96 --brick 16 --shards 3 --replicated 64K \
  -o "$T/s" --quiet > /dev/null || { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device corrupt "$T/s"
"$INFO" "$T/s" > "$T/summary"
for l in 1 2 3; do
  render1 --store "$T/s" --level $l --no-empty-skip --out "$T/ref$l" > /dev/null 2>&1 || bad "reference level $l"
done
render1 --store "$T/s" --out "$T/reflod" > /dev/null 2>&1 || bad "reference LOD"

# corrupt_bricks summed over the rows of a stats file (empty until the
# column exists)
corrupt_sum() {
  if head -n 1 "$1" | tr ',' '\n' | grep -qx corrupt_bricks; then
    sh tools/csvcol.sh "$1" corrupt_bricks | awk '{s += $1} END {print s + 0}'
  fi
}
# reported LOG: "rank id standin" of every report line, sorted
reported() {
  sed -n 's/^\[rank \([0-9]*\)\] corrupt brick \([0-9]*\) level .*; drawn from ancestor \([0-9]*\) level [0-9]*$/\1 \2 \3/p
          s/^\[rank \([0-9]*\)\] corrupt brick \([0-9]*\) level .*; no intact ancestor: drawn empty$/\1 \2 -1/p' "$1" | sort -n -k2 -k1
}
# check_log NAME LOG STATS NP: the log holds report lines and nothing else,
# each naming its brick's file, offset and index CRC, once per rank and
# brick (with 3 ranks a Get only for a shard the rank does not own; NP 3n,
# node reads: never a Get), and corrupt_bricks counts them.  Writes LOG.ids
# ("id standin", unique).
check_log() {
  name=$1 log=$2 stats=$3 np=${4%n} nr=0
  [ "$4" = "${np}n" ] && nr=1
  reported "$log" > "$log.rep"
  n=$(wc -l < "$log.rep")
  other=$(grep -vc 'corrupt brick' "$log")
  dup=$(awk '{print $1, $2}' "$log.rep" | uniq -d | wc -l)
  awk '{print $2, $3}' "$log.rep" | sort -n -u > "$log.ids"
  badline=$(awk -v np="$np" -v nr="$nr" 'NR == FNR { if (FNR > 1) { sh[$1] = $6; off[$1] = $7; crc[$1] = $9; f[$1] = $12 }; next }
    /corrupt brick/ {
      rank = $2; sub(/\]/, "", rank)
      id = $5; want = f[id] " offset " off[id] ": expected CRC " crc[id] ", got 0x"
      via = index($0, "(MPI Get)") ? "get" : index($0, "(local read)") ? "read" : "?"
      if (index($0, want) == 0 || via == "?" ||
          (np == 1 && via == "get") ||
          (np > 1 && sh[id] >= 0 && (via == "get") != (!nr && sh[id] % np != rank))) { print; exit }
    }' "$T/c.bricks" "$log")
  sum=$(corrupt_sum "$stats")
  if [ "$n" -eq 0 ]; then
    bad "$name: no report line"; head -n 3 "$log"
  elif [ "$other" -ne 0 ]; then
    bad "$name: $other other lines on stderr: $(grep -v 'corrupt brick' "$log" | head -n 2)"
  elif [ "$dup" -ne 0 ]; then
    bad "$name: a brick reported twice by one rank"; cat "$log"
  elif [ -n "$badline" ]; then
    bad "$name: line does not name the brick's file, offset, CRC and path: $badline"
  elif [ -n "$sum" ] && [ "$sum" -ne "$n" ]; then
    bad "$name: corrupt_bricks sums to $sum, $n lines"
  else
    ok "$name: $n report lines, once per rank and brick${sum:+, corrupt_bricks $sum}"
  fi
}
same_tiles() {  # same_tiles A B: every tile byte-identical
  for f in "$1"/tile_*.png; do cmp -s "$f" "$2/$(basename "$f")" || return 1; done
  return 0
}
# pixels NAME OUT REF DRAWN: both frames against the reference
pixels() {
  okp=1
  for f in $(seq 0 $((FRAMES - 1))); do
    if ! $C pixels "$T/c.bricks" "$T/summary" $WALL $CAM $FRAMES "$f" "$4" "$3" "$2" \
         1="$T/ref1" 2="$T/ref2" 3="$T/ref3" > "$2.px$f" 2>&1; then
      okp=0
    fi
  done
  if [ $okp = 1 ]; then ok "$1: $(cat "$2.px0" "$2.px1" | tr '\n' ' ')"; else bad "$1: $(cat "$2".px* | tr '\n' ' ')"; fi
}

# ---- damage: 4 finest bricks over the shards, and the first one's parent
cp -r "$T/s" "$T/c"
"$INFO" "$T/c" --bricks > "$T/c.bricks"
$C damage "$T/c.bricks" "$T/summary" "$SEED" 4 1 | sort -n > "$T/damaged" || { echo "FAIL damage"; exit 1; }
echo "damaged bricks: $(tr '\n' ' ' < "$T/damaged")"

"$INFO" "$T/c" --verify > "$T/verify" 2>&1
vrc=$?
sed -n 's/^BAD brick \([0-9]*\): .*CRC 0x[0-9a-f]*, index says 0x[0-9a-f]*$/\1/p' "$T/verify" | sort -n > "$T/verify.ids"
if [ $vrc -eq 1 ] && cmp -s "$T/verify.ids" "$T/damaged" &&
   [ "$(grep -c '^BAD brick' "$T/verify")" -eq "$(wc -l < "$T/damaged")" ]; then
  ok "--verify lists exactly the $(wc -l < "$T/damaged") damaged bricks, exit 1"
else
  bad "--verify: exit $vrc, listed $(tr '\n' ' ' < "$T/verify.ids"), damaged $(tr '\n' ' ' < "$T/damaged")"
  cat "$T/verify"
fi

# ---- fixed finest level, every brick drawn: the exact set of lines
$C expect "$T/c.bricks" "$T/summary" "$T/damaged" 3 > "$T/expect3"
awk 'NR == FNR { lv[$1] = $2; next } lv[$1] == 3' "$T/c.bricks" "$T/expect3" > "$T/drawn3"
for np in 1 3 3n; do
  out=$T/f$np
  if render$np --store "$T/c" --level 3 --no-empty-skip --out "$out" --stats "$out.csv" \
       > /dev/null 2> "$out.log"; then
    ok "level 3, $np rank(s): exit 0"
  else
    bad "level 3, $np rank(s): exit $?"; tail -n 3 "$out.log"
  fi
  check_log "level 3, $np rank(s)" "$out.log" "$out.csv" $np
  if cmp -s "$out.log.ids" "$T/expect3"; then
    ok "level 3, $np rank(s): reported $(awk '{printf "%s->%s ", $1, $2}' "$T/expect3")"
  else
    bad "level 3, $np rank(s): reported $(tr '\n' ' ' < "$out.log.ids"), expected $(tr '\n' ' ' < "$T/expect3")"
  fi
done
pixels "level 3 pixels" "$T/f1" "$T/ref3" "$T/drawn3"
same_tiles "$T/f1" "$T/f3" && same_tiles "$T/f1" "$T/f3n" && ok "level 3: 3 ranks draw what 1 draws, by Gets and by node reads" ||
  bad "level 3: 3 ranks differ from 1"

# ---- level of detail (the default): whatever the cut meets
for np in 1 3; do
  out=$T/l$np
  if render$np --store "$T/c" --out "$out" --stats "$out.csv" > /dev/null 2> "$out.log"; then
    ok "LOD, $np rank(s): exit 0"
  else
    bad "LOD, $np rank(s): exit $?"; tail -n 3 "$out.log"
  fi
  check_log "LOD, $np rank(s)" "$out.log" "$out.csv" $np
done
if cmp -s "$T/l1.log.ids" "$T/l3.log.ids" &&
   [ -z "$(awk '{print $1}' "$T/l1.log.ids" | sort -n | comm -23 - "$T/damaged")" ]; then
  ok "LOD: 1 and 3 ranks report the same damaged bricks"
else
  bad "LOD: reported $(tr '\n' ' ' < "$T/l1.log.ids") on 1 rank, $(tr '\n' ' ' < "$T/l3.log.ids") on 3"
fi
pixels "LOD pixels" "$T/l1" "$T/reflod" "$T/l1.log.ids"
same_tiles "$T/l1" "$T/l3" && ok "LOD: 3 ranks draw what 1 draws" || bad "LOD: 3 ranks differ from 1"

# ---- coarse.bwd: the root and a level-1 brick damaged, no intact ancestor
cp -r "$T/s" "$T/z"
"$INFO" "$T/z" --bricks > "$T/z.bricks"
b1=$(awk '$2 == 1 {print $11, $1}' "$T/z.bricks" | sort -n | tail -n 1 | cut -d' ' -f2)
$C flip "$T/z.bricks" 0 "$b1"
"$INFO" "$T/z" --verify > "$T/zverify" 2>&1
vrc=$?
zids=$(sed -n 's/^BAD brick \([0-9]*\): .*coarse\.bwd: offset .*/\1/p' "$T/zverify" | tr '\n' ' ')
if [ $vrc -eq 1 ] && [ "$zids" = "0 $b1 " ]; then
  ok "--verify lists coarse bricks 0 and $b1, exit 1"
else
  bad "--verify on coarse damage: exit $vrc, listed '$zids'"; cat "$T/zverify"
fi
if render1 --store "$T/z" --level 0 --out "$T/z0" > /dev/null 2> "$T/z0.log" &&
   [ "$(reported "$T/z0.log")" = "0 0 -1" ] && [ "$(grep -c . "$T/z0.log")" -eq 1 ] &&
   grep -q 'coarse\.bwd offset [0-9]*: expected CRC' "$T/z0.log"; then
  # the whole picture is that brick: empty, where the intact root is not
  render1 --store "$T/s" --level 0 --out "$T/zr0" > /dev/null 2>&1
  set -- $($C rgbsum "$T/z0" "$T/zr0")
  if [ "$1" -eq 0 ] && [ "$2" -gt 0 ]; then
    ok "damaged root: drawn empty (its line says so), exit 0"
  else
    bad "damaged root: pixel sums $1 (damaged) and $2 (intact)"
  fi
else
  bad "damaged root at level 0: $(head -n 2 "$T/z0.log")"
fi
render1 --store "$T/z" --level 1 --no-empty-skip --out "$T/z1" > /dev/null 2> "$T/z1.log"
zrc=$?
if [ $zrc -eq 0 ] && [ "$(reported "$T/z1.log" | tr '\n' ' ')" = "0 0 -1 0 $b1 -1 " ] &&
   [ "$(grep -c . "$T/z1.log")" -eq 2 ]; then
  ok "level 1: brick $b1 and the root it looked to reported, both drawn empty"
else
  bad "level 1 with coarse damage: exit $zrc: $(cat "$T/z1.log")"
fi
echo "$b1 -1" > "$T/zdrawn"
for f in $(seq 0 $((FRAMES - 1))); do
  if $C pixels "$T/z.bricks" "$T/summary" $WALL $CAM $FRAMES "$f" "$T/zdrawn" "$T/ref1" "$T/z1" \
       > "$T/z1.px" 2>&1 && ! grep -q ' 0 changed' "$T/z1.px"; then
    ok "level 1 frame $f: $(cat "$T/z1.px")"
  else
    bad "level 1 frame $f, brick $b1 drawn empty: $(cat "$T/z1.px")"
  fi
done

report corrupt
