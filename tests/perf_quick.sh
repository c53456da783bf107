#!/bin/sh
# tests/perf_quick.sh - every benchmark script still runs: each perf/*.sh
# once in its quick mode (QUICK=1: seconds, small sizes), which must exit 0,
# leave perf/results/ as it was, and produce at least one CSV with a header
# and at least one data row whose field counts match the header's.
#
# Where a quick run's CSVs are looked for: QUICK_DIR (set to a fresh
# directory per script; the convention of prep, render, scale, paraview,
# study, model and classify), CACHE_OUT and SOAK_OUT (perf/cache.sh's and
# perf/soak.sh's knobs, pointed into that directory), else the CSV the
# script printed on stdout (perf/lod.sh prints its CSV and removes its
# temporary directory).  perf/paraview.sh without pvbatch writes nothing by
# design: it passes when it says so.  Then, when /usr/bin/python3 imports
# matplotlib (python3-matplotlib, in TEST_PACKAGES), perf/plot.py --check
# builds every chart from the committed CSVs into a temporary directory.
# Prints PASS/FAIL lines and "perf_quick: N passed, N failed".
# deps: optional pvbatch -- probed, as perf/paraview.sh does
BUILD=${BUILD:-build}
PY=/usr/bin/python3
. tests/lib/report.sh
T=$(mktemp -d /tmp/bw_perf_quick_XXXXXX) || { echo "FAIL mktemp"; exit 1; }
trap 'rm -rf "$T"' EXIT
trap 'exit 1' INT TERM
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}

# snapshot: checksums of everything under perf/results/
snapshot() { find perf/results -type f -exec md5sum {} + 2>/dev/null | sort; }
# csv_ok FILE: "ok ROWS" when FILE has a header of names and >= 1 data row,
# every row with the header's field count; else why not
csv_ok() {
  awk -F, 'NR == 1 { n = NF; if ($0 !~ /^[A-Za-z_][A-Za-z0-9_]*(,[A-Za-z_][A-Za-z0-9_]*)+$/) { print "header is not a list of names: " $0; bad = 1; exit } next }
    NF != n { print "line " NR " has " NF " fields, the header " n; bad = 1; exit }
    { rows++ }
    END { if (bad) exit; if (NR == 0) print "empty"; else if (rows == 0) print "no data rows"; else print "ok " rows }' "$1"
}
# stdout_csv LOG OUT: the first header-and-rows block printed in LOG into OUT
stdout_csv() {
  awk -F, 'n == 0 && /^[A-Za-z_][A-Za-z0-9_]*(,[A-Za-z_][A-Za-z0-9_]*)+$/ { n = NF; print; next }
    n > 0 && NF == n { print; next }
    n > 0 { exit }' "$1" > "$2"
}

snapshot > "$T/before"
for s in perf/*.sh; do
  name=$(basename "$s" .sh)
  if ! grep -q 'QUICK' "$s"; then
    bad "$name: no QUICK=1 mode"
    continue
  fi
  d=$T/$name
  mkdir -p "$d"
  start=$(date +%s)
  QUICK=1 QUICK_DIR=$d CACHE_OUT=$d/cache.csv SOAK_OUT=$d/soak.csv BUILD=$BUILD \
    timeout 600 sh "$s" > "$T/$name.log" 2>&1
  rc=$?
  secs=$(( $(date +%s) - start ))
  snapshot > "$T/after"
  if ! cmp -s "$T/before" "$T/after"; then
    bad "$name: its quick run changed perf/results/ ($(diff "$T/before" "$T/after" | sed -n 's/^[<>] [0-9a-f]*  //p' | sort -u | tr '\n' ' '))"
    cp "$T/after" "$T/before"
  fi
  if [ $rc -ne 0 ]; then
    bad "$name: QUICK=1 exit $rc after ${secs} s"
    tail -n 15 "$T/$name.log" | sed 's/^/    | /'
    continue
  fi
  if [ "$name" = paraview ] && ! command -v pvbatch > /dev/null 2>&1; then
    if grep -q 'pvbatch not found' "$T/$name.log"; then ok "$name: no pvbatch, says so and writes nothing (${secs} s)"
    else bad "$name: no pvbatch and no line saying so"; fi
    continue
  fi
  set -- "$d"/*.csv
  if [ ! -f "$1" ]; then
    stdout_csv "$T/$name.log" "$d/stdout.csv"
    [ -s "$d/stdout.csv" ] && set -- "$d/stdout.csv"
  fi
  if [ ! -f "$1" ]; then
    bad "$name: no CSV in QUICK_DIR, CACHE_OUT, SOAK_OUT or on stdout (${secs} s)"
    tail -n 15 "$T/$name.log" | sed 's/^/    | /'
    continue
  fi
  good=1; what=""
  for f in "$@"; do
    r=$(csv_ok "$f")
    case $r in
      ok*) what="$what $(basename "$f") ${r#ok } rows;" ;;
      *) good=0; what="$what $(basename "$f"): $r;" ;;
    esac
  done
  if [ $good = 1 ]; then ok "$name (${secs} s):$what"; else bad "$name:$what"; fi
done

if "$PY" -c 'import matplotlib' 2> /dev/null; then
  if "$PY" perf/plot.py --check > "$T/plot.log" 2>&1; then
    ok "plot.py --check: $(tail -n 1 "$T/plot.log")"
  else
    bad "plot.py --check"
    sed 's/^/    | /' "$T/plot.log"
  fi
else
  echo "NOTE plot.py --check not run: $PY cannot import matplotlib (apt-get install python3-matplotlib)"
fi

report perf_quick
