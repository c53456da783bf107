#!/bin/sh
# perf/classify.sh - what --classify pre and --jitter cost against post on
# one rank, measured in the same run (the ratios hold on a noisy machine).
#
# Volumes: the 16-bit demo scene (CLASSIFY_SIZE, default 256^3) and, when
# mricron-data is installed, the 8-bit MRI (ch2better); bricks of 64, a
# CLASSIFY_IMAGE^2 image (default 1024: 1 MP), early termination and
# empty-space skipping off so that every mode takes the same lattice
# samples, counted by the ceiling probe (perf/raymarch) over the same view.
# Modes: post; pre with tables of 256, 512 (the default), 1024 and 2048
# entries per axis for 16-bit data (8-bit data always uses 256); jitter; pre
# + jitter.  Each run renders frames 1 and 2 of a 1-degree orbit after the
# warm-up frame 0 (PoCL compiles there); the modes are run in rotation
# CLASSIFY_REPEAT times (default 3) and kernel_s (wall clock, from --stats)
# and cpu_s (user + system CPU seconds, GNU time) are medians over the
# rotations of one frame's.  samples_per_cpu_s counts both cores' seconds.
# table_mib is the device table ((n+1)^2 float4; the host keeps n^2 more
# while it uploads).
# CSV: perf/results/classify.csv.  QUICK=1: the demo at 64^3 on a 128x128
# image, one rotation, no MRI: seconds, CSV into $QUICK_DIR (default a new
# temporary directory, printed) -- tests/perf_quick.sh runs it.
set -e
BUILD=${BUILD:-build}
MRI=/usr/share/mricron/templates/ch2better.nii.gz
if [ "${QUICK:-0}" = 1 ]; then
  N=64; PX=128; REPEAT=1; MRI=/nonexistent
  WORK=$(mktemp -d /tmp/bw_classify_quick_XXXXXX); trap 'rm -rf "$WORK"' EXIT
  outdir=${QUICK_DIR:-$(mktemp -d /tmp/bw_classify_quick_out_XXXXXX)}
else
  N=${CLASSIFY_SIZE:-256}
  PX=${CLASSIFY_IMAGE:-1024}
  REPEAT=${CLASSIFY_REPEAT:-3}
  WORK=${CLASSIFY_WORK:-/tmp/brickwall-perf-classify}
  outdir=perf/results
fi
mkdir -p "$WORK" "$outdir"
out=$outdir/classify.csv
make -s "$BUILD/perf/raymarch" BUILD="$BUILD" >/dev/null
CAM=orbit:azimuth=30,elevation=20
echo "{\"tiles\": [1, 1], \"tile_px\": [$PX, $PX], \"mullion_px\": [0, 0]}" > "$WORK/wall.json"
[ -f "$WORK/demo$N/index.bwi" ] ||
  "$BUILD/brickwall-prep" --synthetic demo:$N --brick 64 -o "$WORK/demo$N" --force --quiet >/dev/null
stores="demo$N:u16"
if [ -f "$MRI" ]; then
  [ -f "$WORK/mri/index.bwi" ] ||
    "$BUILD/brickwall-prep" "$MRI" --brick 64 -o "$WORK/mri" --force --quiet >/dev/null
  stores="$stores mri:u8"
fi

# One mode's cost, appended to k_TAG (wall-clock kernel_s of frames 1 and 2,
# their mean) and c_TAG (CPU seconds of frames 1 and 2, each: a 3-frame run
# less a 1-frame run, so set-up and PoCL's compile drop out; on a machine
# shared with other work the CPU time is the steadier of the two):
# run TAG ARGS...
run() {
  tag=$1; shift
  for nf in 1 3; do
    /usr/bin/time -f '%U %S' -o "$WORK/time$nf" "$BUILD/brickwall-render" --store "$store" \
      --wall "$WORK/wall.json" --camera $CAM --tf rainbow --frames 360 --max-frames $nf --ert 1 \
      --no-empty-skip --device-bricks buffer --out "$WORK/out" --stats "$WORK/stats$nf.csv" \
      --quiet "$@" >/dev/null
    rm -rf "$WORK/out"
  done
  sh tools/csvcol.sh "$WORK/stats3.csv" frame kernel_s |
    awk -F, '$1 > 0 { k += $2; c++ } END { printf "%.6f\n", k / c }' >> "$WORK/k_$tag"
  awk 'NR == FNR { a = $1 + $2; next } { printf "%.6f\n", ($1 + $2 - a) / 2 }' \
    "$WORK/time1" "$WORK/time3" >> "$WORK/c_$tag"
}

median() { sort -g "$1" | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }

echo "volume,type,mode,table_n,table_mib,kernel_s,samples,kernel_samples_per_s,vs_post,cpu_s,samples_per_cpu_s,cpu_vs_post" > "$out"
for sv in $stores; do
  name=${sv%:*}; type=${sv#*:}; store=$WORK/$name
  # the lattice samples of frames 1 and 2 (the probe's count for the same rays)
  samples=$(for f in 1 2; do "$BUILD/perf/raymarch" --store "$store" --wall "$WORK/wall.json" \
    --camera $CAM --tf rainbow --frame $f --frames 360 --repeat 1 | awk '{print $2}'; done |
    awk '{ s += $1; c++ } END { printf "%d", s / c }')
  if [ "$type" = u16 ]; then
    modes="post pre:256 pre:512 pre:1024 pre:2048 jitter pre+jitter"
  else
    modes="post pre:256 jitter pre+jitter"
  fi
  rm -f "$WORK"/k_* "$WORK"/c_*
  r=0
  while [ $r -lt "$REPEAT" ]; do
    for m in $modes; do
      case $m in
        post) run post ;;
        pre:*) run "$m" --classify "$m" ;;
        jitter) run jitter --jitter ;;
        pre+jitter) run pre+jitter --classify pre --jitter ;;
      esac
    done
    r=$((r + 1))
  done
  kpost=$(median "$WORK/k_post"); cpost=$(median "$WORK/c_post")
  for m in $modes; do
    k=$(median "$WORK/k_$m"); cpu=$(median "$WORK/c_$m")
    case $m in
      pre:*) n=${m#pre:} ;;
      pre+jitter) n=$([ "$type" = u16 ] && echo 512 || echo 256) ;;
      *) n=0 ;;
    esac
    [ "$type" = u8 ] && [ "$n" != 0 ] && n=256
    awk -v v="$name" -v t="$type" -v m="$m" -v n="$n" -v k="$k" -v s="$samples" -v kp="$kpost" \
        -v c="$cpu" -v cp="$cpost" 'BEGIN {
      mib = n > 0 ? (n + 1) * (n + 1) * 16 / 1048576 : 0
      # (in a quick run a time can be 0 at the 10 ms resolution of GNU time)
      sk = k > 0 ? s / k : 0; rk = k > 0 ? kp / k : 0
      sc = c > 0 ? s / c : 0; rc = c > 0 ? cp / c : 0
      printf "%s,%s,%s,%d,%.2f,%.4f,%d,%.0f,%.3f,%.4f,%.0f,%.3f\n", v, t, m, n, mib, k, s, sk, rk,
             c, sc, rc }' | tee -a "$out"
  done
done
[ "${QUICK:-0}" = 1 ] && echo "classify.sh: quick run, CSV in $out"
exit 0
