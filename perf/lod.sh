#!/bin/sh
# perf/lod.sh - level of detail and live steering, measured.
#   1. The N^3 16-bit gradient store (LOD_N, default 512 so that make perf
#      stays under 30 minutes; 1024 is the thesis's test data, as in
#      perf/scale.sh) on a 1 MP desktop view, the 2x2 wall (1 rank) and
#      LambdaVision (55 tiles of 1600x1200, 4 ranks), for --lod-error T in
#      {0, 0.5, 1, 2, 4, 8}: the warm frame's time, the cold frame's bricks
#      and bytes fetched, the deepest level drawn, and the PSNR of the
#      frame against T = 0 (the finest everywhere) and, on the 1 MP view
#      and the 2x2 wall, against brickwall-ref (float64) at the finest
#      level (LambdaVision's reference would take hours: time and bytes
#      only).  CSV: perf/results/lod.csv.
#   (and) stopping: a command sent while a picture refines, timed from the
#      write to its answer (every rank has stopped the pass by then).
#   2. Steering latency: from an orbit command written on the control
#      channel to pass 0 of the new picture complete on every rank (the
#      stats answer that reports it), LOD_COMMANDS (default 20) commands, the 2x2 wall, 1 and 4
#      ranks.  CSV: perf/results/lod_latency.csv (one row per command and
#      run) and a median line per run in lod.csv.
# QUICK=1: a 128^3 store, T in {0, 2}, no reference, 5 commands (seconds;
# tests/perf_quick.sh runs it so the script does not rot).
set -e
BUILD=${BUILD:-build}
PY=${PYTHON:-/usr/bin/python3}
QUICK=${QUICK:-0}
if [ "$QUICK" = 1 ]; then
  N=128; TS="0 2"; NCMD=5; REF=0; LV=0; WORK=$(mktemp -d /tmp/bw_lod_quick_XXXXXX)
  out=$WORK/lod.csv; lat=$WORK/lod_latency.csv
  trap 'rm -rf "$WORK"' EXIT
else
  N=${LOD_N:-512}; TS=${LOD_TS:-0 0.5 1 2 4 8}; NCMD=${LOD_COMMANDS:-20}; REF=${LOD_REF:-1}
  LV=${LOD_LAMBDAVISION:-1}; WORK=${LOD_WORK:-/tmp/brickwall-perf-lod}
  mkdir -p perf/results
  out=perf/results/lod.csv; lat=perf/results/lod_latency.csv
fi
REF_STEP=${LOD_REF_STEP:-1/2}
mkdir -p "$WORK"
store=$WORK/g$N
[ -f "$store/index.bwi" ] || "$BUILD/brickwall-prep" --synthetic gradient:$N --brick 64 --shards 4 -o "$store" --force --quiet > /dev/null
cat > "$WORK/1mp.json" <<J
{"tiles": [1, 1], "tile_px": [1024, 1024], "mullion_px": [0, 0]}
J
CAM=orbit:azimuth=30,elevation=20,distance=1.5
TF=rainbow
# --frames 360 --max-frames 2: frame 1 is 1 degree on, warm caches
# budgets above the finest cut's bytes (LOD_RAM, LOD_DEV), so that T alone
# decides the cut (a smaller budget coarsens the cut: tests/test_lod.c)
RAM=${LOD_RAM:-3G}; DEV=${LOD_DEV:-3G}
R="--store $store --camera $CAM --tf $TF --frames 360 --max-frames 2 --quiet --exr --ram-mem $RAM --device-mem $DEV"

echo "experiment,wall,ranks,lod_error,frame_s,bricks_drawn,bytes_fetched,deepest_level,lod_coarsened,psnr_vs_finest,psnr_vs_ref,median_latency_s" > "$out"
psnr() { "$BUILD/brickwall-compare" "$1" "$2" | awk '/^TOTAL/ {for (i = 1; i <= NF; i++) if ($i ~ /^psnr=/) {sub("psnr=", "", $i); print $i}}'; }
run_wall() {  # name spec ranks
  name=$1; spec=$2; np=$3
  if [ "$REF" = 1 ] && [ "$name" != lambdavision ]; then
    if [ ! -d "$WORK/ref_$name" ]; then
      rm -rf "$WORK/ref_$name.tmp"
      "$BUILD/brickwall-ref" --synthetic gradient:$N --wall "$spec" --camera "$CAM" \
        --tf $TF --out "$WORK/ref_$name.tmp" --step-fraction "$REF_STEP" > /dev/null
      mv "$WORK/ref_$name.tmp" "$WORK/ref_$name"
    fi
  fi
  for T in $TS; do
    o=$WORK/${name}_T$T
    rm -rf "$o"
    if [ "$np" -gt 1 ]; then
      sh tools/mpirun.sh "$np" "$BUILD/brickwall-render" $R --wall "$spec" --lod-error "$T" --out "$o" --stats "$o.csv"
    else
      "$BUILD/brickwall-render" $R --wall "$spec" --lod-error "$T" --out "$o" --stats "$o.csv"
    fi
    # frame 0 (cold): bytes; frame 1 (warm): time (slowest rank), bricks
    vals=$(sh tools/csvcol.sh "$o.csv" frame frame_s bricks_drawn remote_bytes disk_bytes levels lod_coarsened |
      awk -F, '$1 == 0 { b += $4 + $5 } $1 == 1 { if ($2 > t) t = $2; n += $3; if ($6 > l) l = $6; c = $7 }
               END { printf "%.3f,%d,%.0f,%d,%d", t, n, b, l, c }')
    mkdir -p "$o/f1"
    for f in "$o"/tile_*_00001.exr; do cp "$f" "$o/f1/$(basename "$f" | sed 's/_00001/_00000/')"; done
    pf=inf; pr=
    [ "$T" != 0 ] && pf=$(psnr "$WORK/${name}_T0/f1" "$o/f1")
    if [ "$REF" = 1 ] && [ "$name" != lambdavision ]; then
      mkdir -p "$o/f0"; cp "$o"/tile_*_00000.exr "$o/f0/"
      pr=$(psnr "$WORK/ref_$name" "$o/f0")
    fi
    echo "lod,$name,$np,$T,$vals,$pf,$pr," >> "$out"
    rm -f "$o"/*.png
  done
}
run_wall 1mp "$WORK/1mp.json" 1
run_wall 2x2 2x2 1
[ "$LV" = 1 ] && run_wall lambdavision lambdavision 4

echo "run,command,seconds" > "$lat"
for np in 1 4; do
  [ "$QUICK" = 1 ] && [ $np = 4 ] && continue
  L="$BUILD/brickwall-render --store $store --wall 2x2 --camera $CAM --tf $TF --out $WORK/steer_$np --quiet"
  if [ $np -gt 1 ]; then L="sh tools/mpirun.sh $np $L"; fi
  timeout 900 "$PY" tests/lib/ctlclient.py latency tcp "$NCMD" "$WORK/lat_$np.csv" -- $L --control tcp:127.0.0.1:0 > "$WORK/lat_$np.log" 2>&1
  tail -n +2 "$WORK/lat_$np.csv" | sed "s/^/ranks_$np,/" >> "$lat"
  med=$(tail -n +2 "$WORK/lat_$np.csv" | cut -d, -f2 | sort -g | awk '{v[NR] = $1} END {print v[int((NR + 1) / 2)]}')
  echo "latency,2x2,$np,1,,,,,,,,$med" >> "$out"
done
# a command while a picture refines: time to its answer, which comes when
# every rank has stopped the pass (sampling 4 so that passes last)
L="$BUILD/brickwall-render --store $store --wall 2x2 --camera $CAM --tf $TF --out $WORK/abort --quiet --sampling 4"
timeout 900 "$PY" tests/lib/ctlclient.py abort tcp "$NCMD" "$WORK/abort.csv" -- $L --control tcp:127.0.0.1:0 > "$WORK/abort.log" 2>&1
tail -n +2 "$WORK/abort.csv" | awk -F, '$3 == 1' | cut -d, -f1,2 | sed "s/^/abort_1,/" >> "$lat"
med=$(tail -n +2 "$WORK/abort.csv" | awk -F, '$3 == 1 {print $2}' | sort -g | awk '{v[NR] = $1} END {print v[int((NR + 1) / 2)]}')
echo "abort,2x2,1,1,,,,,,,,$med" >> "$out"
cat "$out"
