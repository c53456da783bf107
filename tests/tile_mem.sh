#!/bin/sh
# tests/tile_mem.sh - a rank's tile memory holds for --progressive and live
# sessions on LambdaVision (55 tiles of 1600x1200, 105.6 MP, one rank):
# every tile is rendered through one float image and waits for its pass's
# publication as 8-bit RGBA, so the highest anonymous RSS sampled during
# frames (anon_rss_peak_mib) stays within
#
#   base + budgets + (48 P + 4 T) bytes          --progressive
#   base + budgets + (48 P + 8 T) bytes          live (+ 4 T: the shown copy)
#
# P = one tile's pixels (16 P the float work image, 32 P the device's tile
# and ray-state buffers, in host memory under PoCL), T = the rank's tile
# pixels, base = the same run's peak on a 1x1 wall of 16x16 pixels (PoCL,
# the libraries, the tables).  Keeping a float image per tile, as before,
# would add 12 T: 1.2 GiB here.  Also: the peak does not grow with frames
# (20 progressive frames on a 2x2 wall: the last frame's peak within 1 MiB
# of the second's).  One pass per frame (a one-level store, far camera) keeps
# the run short; the held-tile code is the same for every pass.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_tile_mem_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
"$BUILD/brickwall-prep" --synthetic demo:32 --brick 32 -o "$T/s" --quiet > /dev/null || { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device tile_mem "$T/s"
R="$BUILD/brickwall-render --store $T/s --tf rainbow --quiet --ram-mem 2M --device-mem 2M --progressive"
CAM=orbit:azimuth=30,elevation=20,distance=8
budgets=4
printf '{"tiles": [1, 1], "tile_px": [16, 16], "mullion_px": [0, 0]}\n' > "$T/w1.json"
# peak CSV: the highest anon_rss_peak_mib of a stats file
peak() { sh tools/csvcol.sh "$1" anon_rss_peak_mib | awk '$1 > m { m = $1 } END { print m + 0 }'; }

# live RUN WALL: a live session that draws one whole picture, then quits
live() {
  mkfifo "$T/$1.fifo"
  $R --wall "$2" --camera $CAM --control stdin --out "$T/$1" --stats "$T/$1.csv" \
    < "$T/$1.fifo" > "$T/$1.log" 2>&1 &
  lpid=$!
  exec 3> "$T/$1.fifo"
  n=0
  while [ ! -f "$T/$1/tile_c0_r0_00000.png" ] && [ $n -lt 1200 ] && kill -0 $lpid 2> /dev/null; do
    sleep 0.1; n=$((n + 1))
  done
  # the last tile's file comes last; then the pass is published
  n=0
  while [ "$(ls "$T/$1" 2> /dev/null | grep -c '^tile_c[0-9]*_r[0-9]*_00000\.png$')" -lt "$3" ] &&
        [ $n -lt 1200 ] && kill -0 $lpid 2> /dev/null; do
    sleep 0.1; n=$((n + 1))
  done
  echo '{"quit":true}' >&3
  exec 3>&-
  timeout 120 sh -c "while kill -0 $lpid 2> /dev/null; do sleep 0.1; done"
  wait $lpid
}

$R --wall "$T/w1.json" --camera $CAM --out "$T/b" --stats "$T/b.csv" || bad "base run"
live bl "$T/w1.json" 1 || bad "live base run: $(tail -n 2 "$T/bl.log")"
$R --wall lambdavision --camera $CAM --out "$T/lv" --stats "$T/lv.csv" || bad "LambdaVision --progressive"
live lvl lambdavision 55 || bad "LambdaVision live session: $(tail -n 2 "$T/lvl.log")"
P=1920000; TP=105600000
for run in "lv b 4 --progressive" "lvl bl 8 live"; do
  set -- $run
  got=$(peak "$T/$1.csv"); base=$(peak "$T/$2.csv")
  lim=$(awk -v b="$base" -v k="$3" -v p=$P -v t=$TP -v g=$budgets 'BEGIN { printf "%.1f", b + g + (48 * p + k * t) / 1048576 }')
  old=$(awk -v l="$lim" -v t=$TP 'BEGIN { printf "%.0f", l + 12 * t / 1048576 }')
  files=$(ls "$T/$1" 2> /dev/null | grep -c '^tile_c[0-9]*_r[0-9]*_00000\.png$')
  awk -v a="$got" -v l="$lim" -v b="$base" 'BEGIN { exit !(a > b && a <= l) }' && [ "$files" -eq 55 ] &&
    ok "LambdaVision $4 on 1 rank: anon RSS peak $got MiB <= $lim MiB (base $base + budgets $budgets + $3 B/tile pixel + 48 B/pixel of one tile; float tiles would need $old), 55 tiles written" ||
    bad "LambdaVision $4: anon RSS peak $got MiB, limit $lim MiB (base $base), $files tiles written"
done
# frames do not add memory: 20 progressive frames of a 2x2 wall
$R --wall 2x2 --camera orbit:elevation=20 --frames 20 --out "$T/f" --stats "$T/f.csv" || bad "20 frames"
f1=$(sh tools/csvcol.sh "$T/f.csv" frame anon_rss_peak_mib | awk -F, '$1 == 1 && $2 > m { m = $2 } END { print m + 0 }')
f19=$(sh tools/csvcol.sh "$T/f.csv" frame anon_rss_peak_mib | awk -F, '$1 == 19 && $2 > m { m = $2 } END { print m + 0 }')
awk -v a="$f1" -v b="$f19" 'BEGIN { exit !(a > 0 && b <= a + 1) }' &&
  ok "20 progressive frames: anon RSS peak $f1 MiB at frame 1, $f19 MiB at frame 19" ||
  bad "frames add memory: $f1 MiB at frame 1, $f19 MiB at frame 19"
report tile_mem
