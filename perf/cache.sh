#!/bin/sh
# perf/cache.sh - the brick caches when a frame's bricks exceed their
# budgets (the out-of-core case): an orbit of 2-degree steps at a fixed
# level whose bricks are 1.5x the budget, hit rate per frame of the device
# and the RAM cache.  Plain LRU walked in the same order every frame evicts
# each brick just before it is needed again (0% hits); the frame-aware
# order (src/cachepol.h) should hit about budget / working set - 10 points
# or better from the second frame on.
#
# Four configurations, one rank, a 2x2 wall (tiles share seam bricks):
#   device: --device-mem = W/1.5, --ram-mem holds everything
#   ram:    --ram-mem = W/1.5, --device-mem holds 4 bricks (so every brick
#           comes from the RAM cache)
#   both:   both budgets W/1.5
#   near:   both budgets W/1.5 with the eye at 0.6 diagonals, so part of
#           the volume is out of view and bricks enter and leave as the
#           orbit turns
# W, the frame's working set, is measured by a first run with room for
# everything: the bytes its first frame read from disk.  In `both` and
# `near` the RAM cache sees the device cache's misses, which shrink after
# the first frame (the device then keeps 2/3 of the bricks): its second
# frame is a transient.  The frame-aware order needs brickwall-render to
# mark frames (fetcher_frame_begin, and devcache_frame_begin through the
# renderer) once per frame.
#
#   BUILD=build/x sh perf/cache.sh                 the binaries measured
#   OLD_BUILD=/tmp/old/build sh perf/cache.sh      also the binaries of the
#                                                  old policy, same runs
#   QUICK=1 sh perf/cache.sh                       a 512^3 store, 8 frames:
#                                                  seconds
# CSV: perf/results/cache.csv (QUICK: $WORK/cache_quick.csv), one row
# per policy, configuration and frame; hit rates are of bricks asked for
# (bricks of a level differ only at the volume's far faces).  A summary
# (mean and worst frame after the first) goes to stdout.  Stats columns are
# read by name (tools/csvcol.sh).
set -e
BUILD=${BUILD:-build}
OLD_BUILD=${OLD_BUILD:-}
QUICK=${QUICK:-0}
WORK=${CACHE_WORK:-/tmp/brickwall-perf-cache}
if [ "$QUICK" = 1 ]; then
  N=${CACHE_N:-512}; BRICK=${CACHE_BRICK:-32}; FRAMES=${CACHE_FRAMES:-8}; TILE=${CACHE_TILE:-192}
  out=${CACHE_OUT:-$WORK/cache_quick.csv}   # a quick run leaves the repository alone
else
  N=${CACHE_N:-1024}; BRICK=${CACHE_BRICK:-64}; FRAMES=${CACHE_FRAMES:-24}; TILE=${CACHE_TILE:-256}
  out=${CACHE_OUT:-perf/results/cache.csv}
fi
mkdir -p "$WORK" "$(dirname "$out")"
store=$WORK/g${N}b$BRICK
[ -f "$store/index.bwi" ] || "$BUILD/brickwall-prep" --synthetic gradient:$N --brick $BRICK \
  -o "$store" --force --quiet
# one level below the finest (the finest of 1024^3 would be 4913 bricks):
# a level whose whole volume is in view
L=$("$BUILD/brickwall-info" "$store" | awk '/^levels/ {print $2}')
LEVEL=${CACHE_LEVEL:-$((L - 2))}
cat > "$WORK/wall.json" <<J
{"tiles": [2, 2], "tile_px": [$TILE, $TILE], "mullion_px": [8, 8]}
J

# run BUILD DISTANCE RAM DEV FRAMES STATS
run() {
  rm -rf "$WORK/out"
  "$1/brickwall-render" --store "$store" --wall "$WORK/wall.json" \
    --camera orbit:azimuth=30,elevation=20,distance=$2 --frames 180 --max-frames "$5" \
    --tf rainbow --level "$LEVEL" --ram-mem "$3" --device-mem "$4" --out "$WORK/out" \
    --stats "$6" --quiet >/dev/null
}
# working set of the first frame at eye distance $1 (diagonals)
working_set() {
  run "$BUILD" "$1" 64G 64G 1 "$WORK/calibrate.csv"
  sh tools/csvcol.sh "$WORK/calibrate.csv" disk_bytes | head -1
}

W_FAR=$(working_set 1.5)
W_NEAR=$(working_set 0.6)
BRICK_BYTES=$((BRICK * BRICK * BRICK * 2))
SMALL=$((4 * BRICK_BYTES))
echo "cache: store gradient:$N brick $BRICK level $LEVEL, working set $W_FAR bytes" \
  "($W_NEAR near), budgets 2/3 of it; $FRAMES frames of a 2-degree orbit"

echo "policy,config,n,brick,level,working_set_bytes,ram_budget,device_budget,frame,dev_hits,dev_misses,dev_hit_rate,ram_hits,ram_misses,ram_hit_rate,goal,frame_s" > "$out"
for policy in old new; do
  if [ $policy = old ]; then bin=$OLD_BUILD; else bin=$BUILD; fi
  [ -n "$bin" ] || continue
  for config in device ram both near; do
    W=$W_FAR; d=1.5
    [ $config = near ] && W=$W_NEAR && d=0.6
    B=$((W * 2 / 3))
    case $config in
      device) ram=$((W * 2)); dev=$B;;
      ram) ram=$B; dev=$SMALL;;
      both|near) ram=$B; dev=$B;;
    esac
    st=$WORK/${policy}_$config.csv
    run "$bin" $d $ram $dev "$FRAMES" "$st"
    sh tools/csvcol.sh "$st" frame dev_hits dev_misses ram_hits ram_misses frame_s |
      awk -F, -v p=$policy -v c=$config -v n=$N -v b=$BRICK -v l=$LEVEL -v w=$W -v rb=$ram \
        -v db=$dev -v budget=$B '
        { dr = $2 + $3 ? $2 / ($2 + $3) : 0; rr = $4 + $5 ? $4 / ($4 + $5) : 0
          printf "%s,%s,%d,%d,%d,%.0f,%.0f,%.0f,%d,%d,%d,%.4f,%d,%d,%.4f,%.4f,%.3f\n",
            p, c, n, b, l, w, rb, db, $1, $2, $3, dr, $4, $5, rr, budget / w - 0.1, $6 }' >> "$out"
  done
done
rm -rf "$WORK/out"

# summary: frames after the first (columns of $out by name; csvcol.sh is
# for the renderer's stats)
awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
    { print $c["policy"] "," $c["config"] "," $c["frame"] "," $c["dev_hit_rate"] "," \
        $c["ram_hit_rate"] "," $c["goal"] }' "$out" |
  awk -F, '$3 > 0 { k = $1 " " $2; n[k]++; d[k] += $4; r[k] += $5; g[k] = $6
      if (!(k in dw) || $4 < dw[k]) dw[k] = $4; if (!(k in rw) || $5 < rw[k]) rw[k] = $5 }
    END { for (k in n) printf "%-12s device hits mean %.3f worst %.3f, RAM hits mean %.3f worst %.3f (goal %.3f)\n",
            k, d[k] / n[k], dw[k], r[k] / n[k], rw[k], g[k] }' | sort
echo "cache: rows in $out"
