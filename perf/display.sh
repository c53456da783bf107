#!/bin/sh
# perf/display.sh - the control room's drag latency: from a drag in the
# browser to the updated preview shown (perf/drag_latency.py: headless
# Chromium driven by Selenium, timed in the page), DRAG_COUNT drags (default
# 50, one every DRAG_GAP_S = 1 s, whether the renderer refines or idles), on
# the 2x2 wall with the DRAG_N^3 16-bit gradient store (default 1024, bricks
# of 64, 4 shards; made here unless DRAG_STORE names one), DRAG_NP ranks
# (default 1).  Goal: median at most 150 ms.  CSV: perf/results/drag.csv,
# one row per drag (drag, latency_ms, answer_ms, event_ms, pass_shown,
# load1); the median line is printed.
# QUICK=1: a 64^3 store, 3 drags, the CSV in $QUICK_DIR (or a temporary
# directory), never perf/results/ (tests/perf_quick.sh runs it).
set -e
BUILD=${BUILD:-build}
PY=/usr/bin/python3
QUICK=${QUICK:-0}
NP=${DRAG_NP:-1}
if [ "$QUICK" = 1 ]; then
  N=64; NDRAG=3; WORK=$(mktemp -d /tmp/bw_drag_quick_XXXXXX)
  trap 'rm -rf "$WORK"' EXIT
  out=${QUICK_DIR:-$WORK}/drag.csv
else
  N=${DRAG_N:-1024}; NDRAG=${DRAG_COUNT:-50}; WORK=${DRAG_WORK:-/tmp/brickwall-perf-drag}
  mkdir -p perf/results "$WORK"
  out=perf/results/drag.csv
fi
store=${DRAG_STORE:-$WORK/g$N}
[ -f "$store/index.bwi" ] || "$BUILD/brickwall-prep" --synthetic gradient:$N --brick 64 --shards 4 -o "$store" --force --quiet > /dev/null
L="$BUILD/brickwall-render --store $store --wall 2x2 --camera orbit:azimuth=30,elevation=20,distance=1.5 --tf rainbow --out $WORK/out --quiet --http 127.0.0.1:0"
[ "$NP" -gt 1 ] && L="sh tools/mpirun.sh $NP $L"
HOME=$WORK timeout 1800 "$PY" perf/drag_latency.py "$NDRAG" "$out" -- $L > "$WORK/drag.log" 2>&1 ||
  { tail -n 20 "$WORK/drag.log"; exit 1; }
tail -n 1 "$WORK/drag.log"
echo "ranks $NP, store $store, $(nproc) CPUs, load $(cut -d' ' -f1-3 /proc/loadavg)"
