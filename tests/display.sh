#!/bin/sh
# tests/display.sh - windows on the wall (--display) under Xvfb, driven by
# tests/lib/displayclient.py: the 2x2 wall (tests/data/wall_displays.json,
# windows placed apart) on 1 and 2 ranks, each session: every window equals
# its tile PNG of the same picture pixel for pixel (screenshots by
# ImageMagick's import), keys on rank 0's first window (xdotool) orbit and
# zoom exactly as the console's commands do, the swap log shows every rank
# swapping the same passes with none beginning before all had the pass
# ready, q quits.  On 2 ranks with the wall's rows on two X screens,
# prefetch predicts the tiles each rank draws (as on 4 ranks, a tile a
# rank).  Then refusals: no X server, a host no rank runs on, more
# X displays than ranks -- one line naming the field and the value, a
# non-zero exit; and without --display no X is needed.  Every run has a
# timeout.
BUILD=${BUILD:-build}
PY=${PYTHON:-/usr/bin/python3}
T=$(mktemp -d /tmp/bw_display_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
for p in Xvfb import xdotool; do
  command -v "$p" >/dev/null || { echo "FAIL $p missing (make test installs xvfb, imagemagick, xdotool)"; exit 1; }
done
"$BUILD/brickwall-prep" --synthetic demo:64 --brick 16 --shards 2 -o "$T/s" --quiet >/dev/null || { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device display "$T/s"
W=tests/data/wall_displays.json
R="$BUILD/brickwall-render --store $T/s --wall $W --tf rainbow --progressive --display --control stdin"
for np in 1 2; do
  out=$T/o_$np
  mkdir -p "$out"
  if [ "$np" = 1 ]; then launch="$R"; else launch="sh tools/mpirun.sh $np $R"; fi
  timeout 200 "$PY" tests/lib/displayclient.py session "$np" "$BUILD" "$T/s" "$out" "$W" -- \
    $launch --out "$out" > "$T/log" 2>&1
  rc=$?
  sed "s/^/[$np rank(s)] /" "$T/log"
  n_fail=$(grep -c '^FAIL' "$T/log")
  if [ $rc -eq 0 ] && [ "$n_fail" -eq 0 ]; then ok "session on $np rank(s)"; else bad "session on $np rank(s) (exit $rc)"; fi
done

# Prefetch predicts a rank's own tiles, as --display deals them.  An Xvfb
# with two screens; the wall's bottom row on screen 1, so on 2 ranks rank 0
# draws tiles 0 and 1 and rank 1 tiles 2 and 3 (t mod 2 would give 0 and 2).
# Two orbits, each followed by a prediction of the next view (the prefetch
# trace's "R" lines); each rank's must be the union of those that ranks 0+1
# and 2+3 make on 4 ranks without --display (a tile a rank).
xnum=$T/xnum
Xvfb -displayfd 3 -screen 0 320x240x24 -screen 1 320x240x24 -nolisten tcp 3> "$xnum" > /dev/null 2>&1 &
xpid=$!
i=0
while ! grep -q . "$xnum" 2> /dev/null && [ $i -lt 300 ]; do sleep 0.1; i=$((i + 1)); done
xd=:$(head -n 1 "$xnum")
printf '{"tiles": [2, 2], "tile_px": [96, 64], "mullion_px": [4, 4], "displays": [{"tile": [0, 1], "display": "%s.1"}, {"tile": [1, 1], "display": "%s.1"}]}\n' "$xd" "$xd" > "$T/w_screens.json"
orbits() { sleep 2; echo '{"orbit": {"azimuth": 10}}'; sleep 2; echo '{"orbit": {"azimuth": 10}}'; sleep 2; echo '{"quit": true}'; }
P="$BUILD/brickwall-render --store $T/s --wall $T/w_screens.json --tf rainbow --no-empty-skip --progressive --lod-error 0 --control stdin"
orbits | DISPLAY=$xd BRICKWALL_PREFETCH_LOG=$T/pd timeout 120 sh tools/mpirun.sh 2 $P --display \
  --out "$T/pd_out" > "$T/pd_ans" 2> "$T/pd_err" || bad "prediction run with --display: $(tail -2 "$T/pd_err")"
orbits | BRICKWALL_PREFETCH_LOG=$T/pr timeout 120 sh tools/mpirun.sh 4 $P \
  --out "$T/pr_out" > "$T/pr_ans" 2> "$T/pr_err" || bad "prediction run on 4 ranks: $(tail -2 "$T/pr_err")"
kill $xpid 2> /dev/null
# pred TRACE... K: the bricks of the K-th prediction in those traces, sorted
pred() {
  k=$1; shift
  awk -v k="$k" 'FNR == 1 {n = 0} $1 == "R" {n++; if (n == k) for (i = 4; i <= NF; i++) print $i}' "$@" |
    sort -u
}
for k in 1 2; do
  pred $k "$T/pd.0" > "$T/d0"; pred $k "$T/pd.1" > "$T/d1"
  pred $k "$T/pr.0" "$T/pr.1" > "$T/r01"; pred $k "$T/pr.2" "$T/pr.3" > "$T/r23"
  pred $k "$T/pr.0" "$T/pr.2" > "$T/r02"
  if [ -s "$T/r01" ] && [ -s "$T/r23" ] && cmp -s "$T/d0" "$T/r01" && cmp -s "$T/d1" "$T/r23" &&
     ! cmp -s "$T/r01" "$T/r02"; then
    ok "prediction $k with --display: rank 0 predicts the $(wc -l < "$T/d0") bricks of tiles 0+1, rank 1 the $(wc -l < "$T/d1") of tiles 2+3"
  else
    bad "prediction $k with --display: rank 0 $(wc -l < "$T/d0") bricks (tiles 0+1: $(wc -l < "$T/r01"), 0+2: $(wc -l < "$T/r02")), rank 1 $(wc -l < "$T/d1") (tiles 2+3: $(wc -l < "$T/r23"))"
  fi
done

# refused: one line naming what is wrong, a non-zero exit
refused() {  # NAME EXPECTED-REGEX COMMAND...
  name=$1; want=$2; shift 2
  timeout 60 "$@" > "$T/r.out" 2> "$T/r.err" < /dev/null
  rc=$?
  if [ $rc -ne 0 ] && [ $rc -ne 124 ] && grep -q -E -- "$want" "$T/r.err"; then
    ok "$name: exit $rc, '$(grep -m 1 -E -- "$want" "$T/r.err")'"
  else
    bad "$name: exit $rc, stderr: $(head -c 400 "$T/r.err")"
  fi
}
refused "no X server" "--display: X display ':9999': cannot start video" \
  env DISPLAY=:9999 $BUILD/brickwall-render --store "$T/s" --wall $W --out "$T/x" --display --quiet
printf '{"tiles": [2, 2], "tile_px": [32, 24], "displays": [{"tile": [1, 1], "host": "no-such-host-bw"}]}\n' > "$T/w_host.json"
refused "a host no rank runs on" "$T/w_host.json: field 'displays\[0\]\.host': no rank runs on host 'no-such-host-bw'" \
  env DISPLAY=:9999 $BUILD/brickwall-render --store "$T/s" --wall "$T/w_host.json" --out "$T/x" --display --quiet
printf '{"tiles": [2, 2], "tile_px": [32, 24], "displays": [{"tile": [1, 1], "display": ":0.1"}]}\n' > "$T/w_two.json"
refused "two X displays, one rank" "$T/w_two.json: field 'displays': host '.*' drives 2 X displays but runs 1 rank" \
  env DISPLAY=:9999 $BUILD/brickwall-render --store "$T/s" --wall "$T/w_two.json" --out "$T/x" --display --quiet
printf '{"tiles": [2, 2], "tile_px": [32, 24], "displays": [{"tile": [2, 1]}]}\n' > "$T/w_off.json"
refused "a tile off the wall" "$T/w_off.json: field 'displays\[0\]\.tile': expected \[col, row\] of a tile of the 2x2 wall, got \[2, 1\]" \
  env DISPLAY=:9999 $BUILD/brickwall-render --store "$T/s" --wall "$T/w_off.json" --out "$T/x" --display --quiet
# without --display nothing opens X: no DISPLAY at all, the same wall file
if timeout 60 env -u DISPLAY "$BUILD/brickwall-render" --store "$T/s" --wall $W --out "$T/nox" --quiet > "$T/r.err" 2>&1 &&
   [ -f "$T/nox/tile_c1_r1_00000.png" ]; then
  ok "without --display: renders with no X server and DISPLAY unset"
else
  bad "without --display: $(head -c 400 "$T/r.err")"
fi
report display
