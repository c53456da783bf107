#!/bin/sh
# perf/prep.sh - preprocessing throughput against the I/O baseline.
#
# For each size N (PERF_SIZES, default "256 512"; 1024 adds ~5 min) a 16-bit gradient
# volume is written as a raw file (the thesis's test data), then prepped with
# bricks 32/64/128/256 (PERF_BRICKS).  The baseline is what prep cannot beat:
# reading the same input (cat > /dev/null) plus writing the same number of
# bytes as the store (dd ... conv=fsync, as prep fsyncs).  Each measurement
# is repeated PERF_REPEAT times (default 3) after one warm-up; medians are
# reported; ratio = prep MB/s / baseline MB/s (goal >= 0.5).  CSV on stdout
# and in perf/results/prep.csv (PERF_APPEND=1 adds rows to an existing one).
# QUICK=1: a 64^3 volume, bricks 32, one repeat: seconds, CSV into
# $QUICK_DIR (default a new temporary directory, printed) -- so that
# tests/perf_quick.sh can run it and the script does not rot.
set -e
BUILD=${BUILD:-build}
if [ "${QUICK:-0}" = 1 ]; then
  SIZES=64; BRICKS=32; REPEAT=1; PERF_APPEND=
  WORK=$(mktemp -d /tmp/bw_prep_quick_XXXXXX); trap 'rm -rf "$WORK"' EXIT
  outdir=${QUICK_DIR:-$(mktemp -d /tmp/bw_prep_quick_out_XXXXXX)}
else
  SIZES=${PERF_SIZES:-256 512}
  BRICKS=${PERF_BRICKS:-32 64 128 256}
  REPEAT=${PERF_REPEAT:-3}
  WORK=${PERF_WORK:-/tmp/brickwall-perf-prep}
  outdir=perf/results
fi
mkdir -p "$WORK" "$outdir"
out=$outdir/prep.csv
median() { sort -g | awk '{a[NR]=$1} END {print (NR%2) ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2}'; }
now() { date +%s.%N; }
[ -f "$out" ] && [ -n "$PERF_APPEND" ] || echo "input,dims,input_bytes,store_bytes,brick,levels,seconds,mb_s,peak_rss_mib,baseline_seconds,baseline_mb_s,ratio" | tee "$out"
for n in $SIZES; do
  raw=$WORK/gradient_$n.raw
  if [ ! -f "$raw" ]; then
    "$BUILD/brickwall-prep" --synthetic gradient:$n --brick 256 -o "$WORK/gen" --force --quiet >/dev/null
    lv=$("$BUILD/brickwall-info" "$WORK/gen" | awk '/^levels/ {print $2 - 1}')
    "$BUILD/brickwall-info" "$WORK/gen" --export "$lv" "$raw" >/dev/null
    rm -rf "$WORK/gen"
  fi
  in_bytes=$(stat -c %s "$raw")
  for b in $BRICKS; do
    [ "$b" -gt "$n" ] && continue
    cmd="$BUILD/brickwall-prep $raw --dims $n,$n,$n --type u16 --brick $b -o $WORK/store --quiet"
    rm -rf "$WORK/store"; $cmd > "$WORK/summary.txt"   # warm-up (and the page cache holds the input)
    times=""; rss=""
    for r in $(seq "$REPEAT"); do
      rm -rf "$WORK/store"; sync
      t0=$(now); $cmd > "$WORK/summary.txt"; t1=$(now)
      times="$times $(awk -v a=$t0 -v b=$t1 'BEGIN{print b-a}')"
      rss="$rss $(sed -n 's/.*peak RSS \([0-9.]*\) MiB.*/\1/p' "$WORK/summary.txt")"
    done
    t=$(echo $times | tr ' ' '\n' | median)
    m=$(echo $rss | tr ' ' '\n' | median)
    levels=$(sed -n 's/.* \([0-9]*\) levels.*/\1/p' "$WORK/summary.txt")
    store_bytes=$(du -sb "$WORK/store" | cut -f1)
    btimes=""
    for r in $(seq "$REPEAT"); do
      sync
      t0=$(now)
      cat "$raw" > /dev/null
      dd if=/dev/zero of="$WORK/baseline.bin" bs=4M count=$(( (store_bytes + 4194303) / 4194304 )) conv=fsync 2>/dev/null
      t1=$(now)
      btimes="$btimes $(awk -v a=$t0 -v b=$t1 'BEGIN{print b-a}')"
      rm -f "$WORK/baseline.bin"
    done
    bt=$(echo $btimes | tr ' ' '\n' | median)
    awk -v n=$n -v ib=$in_bytes -v sb=$store_bytes -v b=$b -v l=$levels -v t=$t -v m=$m -v bt=$bt 'BEGIN {
      printf "gradient,%dx%dx%d,%.0f,%.0f,%d,%d,%.3f,%.1f,%.1f,%.3f,%.1f,%.2f\n", n, n, n, ib, sb, b, l, t, ib/t/1e6, m, bt, ib/bt/1e6, (ib/t)/(ib/bt) }' | tee -a "$out"
  done
  rm -rf "$WORK/store"
done
[ "${QUICK:-0}" = 1 ] && echo "prep.sh: quick run, CSV in $out"
exit 0
