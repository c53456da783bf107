#!/bin/sh
# tests/lod_cli.sh - the level-of-detail options of brickwall-render from the
# command line: --lod-error 0 equals --level finest byte for byte,
# --progressive writes every pass and the last equals the frame's tile,
# passes and cuts agree over 1 and 3 ranks, --frame-budget stops early,
# --clip-box/--clip-plane (a box around the volume changes nothing, a half
# box draws fewer bricks and agrees over ranks), --path keyframes (frame 0
# equals the same camera given with --camera), --motion-scale and the
# stats columns per pass.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_lod_cli_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
same_dir() {  # A B: every PNG of A is in B, byte for byte
  for f in "$1"/*.png; do cmp -s "$f" "$2/$(basename "$f")" || return 1; done
}
"$BUILD/brickwall-prep" --synthetic demo:160 --brick 16 --shards 3 -o "$T/s" --quiet >/dev/null || bad "prep"
. tests/lib/device.sh
need_device lod_cli "$T/s"
R="$BUILD/brickwall-render --store $T/s --wall 2x2 --camera orbit:azimuth=30,elevation=20,distance=1.2 --tf rainbow --quiet"
L=$("$BUILD/brickwall-info" "$T/s" | awk '/^levels/ {print $2 - 1}')

$R --lod-error 0 --out "$T/l0" && $R --level "$L" --out "$T/lv" &&
  same_dir "$T/l0" "$T/lv" && ok "--lod-error 0 equals --level $L (the finest) byte for byte" || bad "--lod-error 0 vs --level $L"

$R --lod-error 2 --progressive --out "$T/p" --stats "$T/p.csv" || bad "progressive render"
np=$(ls "$T/p"/tile_c0_r0_00000_p*.png 2>/dev/null | wc -l)
deep=$(sh tools/csvcol.sh "$T/p.csv" levels | sort -n | tail -1)
last=$(ls "$T/p"/tile_c0_r0_00000_p*.png | sort -t p -k3 | tail -1)
[ "$np" -ge 2 ] && [ "$np" -eq $((deep + 1)) ] && cmp -s "$T/p/tile_c0_r0_00000_p$deep.png" "$T/p/tile_c0_r0_00000.png" &&
  ok "--progressive: $np passes (deepest level $deep), the last equals the frame's tile" || bad "--progressive: $np files, deepest $deep"
rows=$(tail -n +2 "$T/p.csv" | wc -l)
[ "$rows" -eq "$np" ] && ok "one stats row per pass ($rows)" || bad "stats rows $rows for $np passes"
sh tools/mpirun.sh 3 $R --lod-error 2 --progressive --out "$T/p3" > "$T/p3.log" 2>&1 && same_dir "$T/p" "$T/p3" &&
  ok "3 ranks: every pass byte-identical to 1 rank" || { bad "3 ranks progressive"; tail -3 "$T/p3.log"; }

$R --lod-error 2 --frame-budget 1 --out "$T/fb" --stats "$T/fb.csv" || bad "frame budget render"
fbl=$(sh tools/csvcol.sh "$T/fb.csv" levels | tail -1)
[ "$fbl" -lt "$deep" ] && cmp -s "$T/fb/tile_c0_r0_00000.png" "$T/p/tile_c0_r0_00000_p$fbl.png" &&
  ok "--frame-budget 1: stops at pass $fbl of $deep, the picture is that pass" || bad "--frame-budget: last pass $fbl"

$R --lod-error 2 --clip-box -1,-1,-1,161,161,161 --out "$T/cb" && same_dir "$T/cb" "$T/p" &&
  ok "a clip box around the volume changes nothing" || bad "clip box around the volume"
$R --lod-error 2 --clip-box 0,0,0,80,160,160 --out "$T/ch" --stats "$T/ch.csv" || bad "half clip"
b_half=$(sh tools/csvcol.sh "$T/ch.csv" bricks_drawn); b_all=$(sh tools/csvcol.sh "$T/p.csv" bricks_drawn | tail -1)
[ "$b_half" -lt "$b_all" ] && ! same_dir "$T/ch" "$T/p" && ok "half clip box: $b_half of $b_all bricks drawn" || bad "half clip: $b_half of $b_all"
sh tools/mpirun.sh 3 $R --lod-error 2 --clip-box 0,0,0,80,160,160 --out "$T/ch3" > /dev/null 2>&1 && same_dir "$T/ch" "$T/ch3" &&
  ok "half clip box: 3 ranks byte-identical" || bad "half clip on 3 ranks"
$R --lod-error 2 --clip-plane -1,0,0,80 --out "$T/cp" && same_dir "$T/ch" "$T/cp" &&
  ok "--clip-plane -1,0,0,80 equals the clip box x <= 80" || bad "clip plane vs box"

cat > "$T/cam.json" <<J
{"position": [80, -300, 200], "focal_point": [80, 80, 80], "view_up": [0, 0, 1]}
J
cat > "$T/path.json" <<J
{"keyframes": [
  {"time": 0, "position": [80, -300, 200], "focal_point": [80, 80, 80], "view_up": [0, 0, 1]},
  {"time": 0.5, "position": [460, 80, 200], "focal_point": [80, 80, 80], "view_up": [0, 0, 1]},
  {"time": 1, "position": [80, 460, 200], "focal_point": [80, 80, 80], "view_up": [0, 0, 1]}]}
J
$R --camera "$T/cam.json" --out "$T/cam" && $R --path "$T/path.json" --frames 3 --out "$T/path" &&
  cmp -s "$T/cam/tile_c0_r0_00000.png" "$T/path/tile_c0_r0_00000.png" &&
  ! cmp -s "$T/path/tile_c0_r0_00001.png" "$T/path/tile_c0_r0_00000.png" &&
  ok "--path: frame 0 equals its first keyframe as --camera; frame 1 moves" || bad "--path"
err=$($R --path "$T/nosuch.json" --out "$T/x" 2>&1 >/dev/null); rc=$?
[ $rc -eq 1 ] && printf '%s' "$err" | grep -q nosuch.json && ok "--path missing file: one line naming it" || bad "--path missing: $err"
for bad_opt in "--motion-scale 3" "--lod-error -1" "--frame-budget 0" "--clip-box 1,2,3" "--clip-plane 0,0,0,1" "--control udp:1"; do
  err=$($R $bad_opt --out "$T/x" 2>&1 >/dev/null); rc=$?
  opt=${bad_opt%% *}
  [ $rc -eq 1 ] && [ "$(printf '%s\n' "$err" | grep -c .)" -eq 1 ] && printf '%s' "$err" | grep -q -- "$opt" &&
    ok "$bad_opt refused: $err" || bad "$bad_opt: rc=$rc $err"
done
# tile memory: a batch frame renders every tile into one float image, so a
# rank's anonymous memory does not grow with its tiles: 55 tiles of 400x300
# (105 MB of float tiles if each were kept) against a 2x2 wall, same budgets
printf '{"tiles": [11, 5], "tile_px": [400, 300], "mullion_px": [20, 20]}\n' > "$T/w55.json"
M="$BUILD/brickwall-render --store $T/s --tf rainbow --quiet --ram-mem 16M --device-mem 8M"
$M --wall "$T/w55.json" --out "$T/m55" --stats "$T/m55.csv" && $M --wall 2x2 --out "$T/m4" --stats "$T/m4.csv" || bad "memory renders"
a55=$(sh tools/csvcol.sh "$T/m55.csv" anon_rss_peak_mib); a4=$(sh tools/csvcol.sh "$T/m4.csv" anon_rss_peak_mib)
awk -v a="$a55" -v b="$a4" 'BEGIN {exit !(a > 0 && a <= b + 8)}' &&
  ok "anonymous RSS peak: 55 tiles $a55 MiB, 4 tiles $a4 MiB (independent of the tiles)" || bad "tile memory: 55 tiles $a55 MiB vs 4 tiles $a4 MiB"
# the mosaic is streamed a row of tiles at a time: equal over 1 and 3 ranks,
# and the 55-tile wall's mosaic costs a band, not the wall (35 MB here)
# (--lod-error 0: with budgets this small the cut would be coarsened, and
# how far depends on how many tiles each rank holds)
$M --wall "$T/w55.json" --lod-error 0 --mosaic-bezels --out "$T/mz1" --stats "$T/mz1.csv" || bad "mosaic render"
sh tools/mpirun.sh 3 $M --wall "$T/w55.json" --lod-error 0 --mosaic-bezels --out "$T/mz3" > /dev/null 2>&1 || bad "mosaic on 3 ranks"
amz=$(sh tools/csvcol.sh "$T/mz1.csv" anon_rss_peak_mib)
cmp -s "$T/mz1/wall_00000.png" "$T/mz3/wall_00000.png" && ok "mosaic of 55 tiles: 3 ranks byte-identical to 1" || bad "mosaic 1 vs 3 ranks"
# an 8-bit copy of each own tile (25.2 MiB here) waits for the mosaic, plus
# one band; the whole mosaic would add 33.6 MiB more
awk -v a="$amz" -v b="$a55" 'BEGIN {exit !(a > 0 && a <= b + 25.2 + 12)}' &&
  ok "mosaic of 55 tiles: anonymous RSS peak $amz MiB (without mosaic $a55)" ||
  bad "mosaic memory: $amz MiB vs $a55 without"
# budgets smaller than the cut: the cut is coarsened (stats lod_coarsened),
# the frame completes, and memory stays within the budgets plus overhead
$M --wall 2x2 --camera orbit:azimuth=30,elevation=20,distance=0.9 --lod-error 1 --ram-mem 1M --device-mem 1M \
  --out "$T/mb" --stats "$T/mb.csv" || bad "small-budget render"
co=$(sh tools/csvcol.sh "$T/mb.csv" lod_coarsened); an=$(sh tools/csvcol.sh "$T/mb.csv" anon_rss_peak_mib)
[ "$co" -gt 0 ] && [ -s "$T/mb/tile_c0_r0_00000.png" ] && awk -v a="$an" -v b="$a4" 'BEGIN {exit !(a > 0 && a <= b + 8)}' &&
  ok "1M budgets: $co bricks coarsened, frame complete, anonymous RSS peak $an MiB" || bad "1M budgets: coarsened $co, RSS $an"
report lod_cli
