#!/bin/sh
# perf/soak.sh - a long run stays flat: memory per rank after warm-up, the
# caches within their budgets, and no leak at exit.
#
#   1. a 1000-frame orbit on 4 ranks (a full turn, 0.36 degrees a frame) of
#      a 512^3 16-bit gradient (bricks 32, 4 shards) on a 2x2 wall of small
#      tiles (160x120), the finest level everywhere (--lod-error 0: about
#      1300 bricks, 94 MB, a rank and frame) through small caches
#      (--ram-mem 64M --device-mem 32M), so both caches evict every frame.
#      The stats give each rank's anonymous RSS at the end of every frame
#      (anon_rss_mib) and the highest sampled during it (anon_rss_peak_mib).
#      Growth: the median of the last 20 frames (980-999) against the median
#      of frames 100-119, at most 1%.  Budget: a rank's base (its highest anon RSS
#      over 3 frames of the root brick alone, --level 0: PoCL, MPI, images,
#      tables) plus the RAM and device budgets (PoCL's device memory is
#      host memory) and the caches' uncharged overhead (below) bounds every
#      sample after frame 0.
#   2. 50 frames of the same on 2 ranks under LeakSanitizer (the renderer
#      built with SANITIZE=address into SAN_BUILD_DIR/san, made here when
#      missing), full stacks (fast_unwind_on_malloc=0, Open MPI's modules
#      kept loaded so their frames are named): no leak report.  Leaks wholly
#      inside Open MPI's init/finalize, libevent's thread and library
#      constructors are suppressed (perf/lsan.supp says which and why);
#      nothing in brickwall's own code is.
#
#   BUILD=build/x sh perf/soak.sh         the binaries measured
#   SAN_BUILD_DIR=build/x-san             where the ASan build goes (its
#                                         binaries in build/x-san/san)
#   QUICK=1 sh perf/soak.sh               20 frames on 2 ranks, seconds: the
#                                         per-frame CSV only, no judgement,
#                                         no LeakSanitizer run
# CSV: perf/results/soak.csv (QUICK: $WORK/soak_quick.csv), one row per frame and
# rank: frame, rank, anon_rss_mib, anon_rss_peak_mib, peak_rss_mib, frame_s,
# dev_misses, ram_misses; perf/results/soak_summary.csv, one row per rank
# (mean frame time, base, the two medians, growth %, peak, budget, base +
# budget); perf/results/soak_lsan.csv, the LeakSanitizer run.  Exits 1 when
# growth, budget or leak check fails.
#
# History: the RSS used to rise 4-10% over the 1000 frames (flat only after
# ~frame 500; the CSVs of commit 21bb138).  Two causes, both fixed: every
# brick loaded or uploaded was a brick-sized malloc/free (the caches now
# keep and reuse their blocks: tests/steady_alloc.sh), and a block that
# served a small edge brick first had pages that only a later full brick
# touched, so resident memory kept creeping towards what was allocated (the
# caches now touch a block whole when they make it).  Mmapping brick-sized
# allocations (tried in 6162f4b, reverted) only hid the first and doubled
# frame time.
#
# Overhead beyond the budgets: what the caches hold per brick and do not
# charge (the RAM entry's header, the device entry, the driver's memory
# object, alignment), at most PER_BRICK_KIB (2 KiB; measured about 1) per
# brick that fits a budget, and the LOD cut's per-brick state: the judged
# limit is base + budgets + (RAM + device budget) / brick bytes x 2 KiB.
# Stats columns are read by name (tools/csvcol.sh).
BUILD=${BUILD:-build}
SAN_BUILD_DIR=${SAN_BUILD_DIR:-build}
QUICK=${QUICK:-0}
WORK=${SOAK_WORK:-/tmp/brickwall-perf-soak}
N=${SOAK_N:-512}
RAM=${SOAK_RAM:-64M}
DEV=${SOAK_DEV:-32M}
if [ "$QUICK" = 1 ]; then
  FRAMES=${SOAK_FRAMES:-20}; NP=${SOAK_NP:-2}
  out=${SOAK_OUT:-$WORK/soak_quick.csv}   # a quick run leaves the repository alone
else
  FRAMES=${SOAK_FRAMES:-1000}; NP=${SOAK_NP:-4}
  out=perf/results/soak.csv
fi
summary=perf/results/soak_summary.csv
lsan_csv=perf/results/soak_lsan.csv
mkdir -p "$WORK" perf/results
store=$WORK/g$N
if [ ! -f "$store/index.bwi" ]; then
  "$BUILD/brickwall-prep" --synthetic gradient:$N --brick 32 --shards 4 -o "$store" --force --quiet > /dev/null ||
    { echo "soak: prep failed"; exit 1; }
fi
cat > "$WORK/wall.json" << J
{"tiles": [2, 2], "tile_px": [160, 120], "mullion_px": [8, 8]}
J
# mib SIZE: a --ram-mem style size (K, M, G suffix) in MiB
mib() {
  case $1 in
    *G) echo $(( ${1%G} * 1024 )) ;;
    *M) echo "${1%M}" ;;
    *K) echo $(( ${1%K} / 1024 )) ;;
    *) echo $(( $1 / 1048576 )) ;;
  esac
}
budget=$(( $(mib "$RAM") + $(mib "$DEV") ))
# bricks of 32^3 16-bit voxels: 64 KiB; 2 KiB of uncharged overhead each
over=$(awk -v b="$budget" 'BEGIN { printf "%.1f", b * 1024 / 64 * 2 / 1024 }')

# render NP FRAMES STATS BIN ARGS...: the orbit on NP ranks
render() {
  rn_np=$1 rn_frames=$2 rn_stats=$3 rn_bin=$4
  shift 4
  rm -rf "$WORK/out"
  timeout 3000 sh tools/mpirun.sh "$rn_np" "$rn_bin" --store "$store" --wall "$WORK/wall.json" \
    --camera orbit:elevation=20 --tf rainbow --frames "$FRAMES" --max-frames "$rn_frames" \
    --ram-mem "$RAM" --device-mem "$DEV" --out "$WORK/out" --stats "$rn_stats" --quiet "$@"
}

# ---- the base: the root brick alone -----------------------------------------------
render "$NP" 3 "$WORK/base.csv" "$BUILD/brickwall-render" --level 0 > "$WORK/base.log" 2>&1 ||
  { echo "soak: base run failed: $(tail -n 3 "$WORK/base.log")"; exit 1; }

# soak LABEL CSV [VAR=VALUE...]: the FRAMES-frame orbit under the given
# environment; its per-frame rows into CSV.
soak() {
  sk_label=$1 sk_csv=$2
  shift 2
  sk_start=$(date +%s)
  ( for kv in "$@"; do export "$kv"; done
    render "$NP" "$FRAMES" "$WORK/soak_$sk_label.csv" "$BUILD/brickwall-render" --lod-error 0 ) \
    > "$WORK/soak_$sk_label.log" 2>&1 ||
    { echo "soak: the $FRAMES-frame run ($sk_label) failed: $(tail -n 3 "$WORK/soak_$sk_label.log")"; exit 1; }
  sk_secs=$(( $(date +%s) - sk_start ))
  echo "frame,rank,anon_rss_mib,anon_rss_peak_mib,peak_rss_mib,frame_s,dev_misses,ram_misses" > "$sk_csv"
  sh tools/csvcol.sh "$WORK/soak_$sk_label.csv" frame rank anon_rss_mib anon_rss_peak_mib peak_rss_mib \
    frame_s dev_misses ram_misses | sort -t, -k1,1n -k2,2n >> "$sk_csv"
  echo "soak ($sk_label): $FRAMES frames on $NP ranks in $sk_secs s ($(awk -F, 'NR > 1 { s += $6; n++ } END { printf "%.3f", s / n }' "$sk_csv") s a frame and rank), per-frame RSS in $sk_csv"
}

# judge LABEL CSV: one summary row per rank; status 1 when one fails.
judge() {
  for r in $(awk -F, 'NR > 1 { print $2 }' "$2" | sort -un); do
    base=$(sh tools/csvcol.sh "$WORK/base.csv" rank anon_rss_peak_mib |
      awk -F, -v r="$r" '$1 == r && $2 > m { m = $2 } END { print m + 0 }')
    line=$(awk -F, -v r="$r" -v f="$FRAMES" -v base="$base" -v budget="$budget" -v over="$over" -v label="$1" '
      function median(a, n,   i, j, t) {
        for (i = 2; i <= n; i++) for (j = i; j > 1 && a[j - 1] > a[j]; j--) { t = a[j]; a[j] = a[j - 1]; a[j - 1] = t }
        return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2
      }
      NR > 1 && $2 == r {
        if ($1 >= 100 && $1 < 120) early[++ne] = $3
        if ($1 >= f - 20) late[++nl] = $3
        if ($1 >= 100 && $3 > mx) mx = $3
        if ($1 >= 1 && $4 > pk) pk = $4
        fs += $6; nf++
      }
      END {
        a = median(early, ne); b = median(late, nl)
        g = 100 * (b - a) / a
        lim = base + budget + over
        ok = (g <= 1 && pk <= lim) ? "yes" : "no"
        printf "%s,%d,%.3f,%.1f,%.1f,%.1f,%.2f,%.1f,%.1f,%d,%.1f,%s\n", label, r, fs / nf, base, a, b, g, mx, pk, budget, lim, ok
      }' "$2")
    echo "$line" >> "$summary"
    case "$line" in *,no) status=1 ;; esac
  done
}

soak default "$out"
[ "$QUICK" = 1 ] && exit 0
status=0
echo "run,rank,frame_s,base_mib,rss_f100_mib,rss_f1000_mib,growth_pct,max_after_f100_mib,peak_mib,budget_mib,limit_mib,ok" > "$summary"
judge default "$out"

# ---- LeakSanitizer ----------------------------------------------------------------
SAN=$SAN_BUILD_DIR/san/brickwall-render
if [ ! -x "$SAN" ]; then
  make BUILD_DIR="$SAN_BUILD_DIR" SANITIZE=address "$SAN" -j2 > "$WORK/san_build.log" 2>&1 ||
    { echo "soak: building $SAN failed: $(tail -n 3 "$WORK/san_build.log")"; exit 1; }
fi
rm -rf "$WORK/lsan"
mkdir -p "$WORK/lsan"
OMPI_MCA_mca_base_component_disable_dlclose=1 \
ASAN_OPTIONS=detect_leaks=1:fast_unwind_on_malloc=0:log_path=$WORK/lsan/log \
LSAN_OPTIONS=suppressions=$PWD/perf/lsan.supp:print_suppressions=1 \
  render 2 50 "$WORK/lsan.csv" "$SAN" --lod-error 0 > "$WORK/lsan.log" 2>&1
lsan_rc=$?
reports=$(cat "$WORK"/lsan/log.* 2> /dev/null | grep -c 'ERROR: LeakSanitizer')
asan_errors=$(cat "$WORK"/lsan/log.* 2> /dev/null | grep -c 'ERROR: AddressSanitizer')
suppressed=$(cat "$WORK"/lsan/log.* 2> /dev/null | awk '/^Suppressions used:/ { on = 1; next } on && $1 ~ /^[0-9]+$/ { b += $2 } END { print b + 0 }')
frames_done=$(2> /dev/null sh tools/csvcol.sh "$WORK/lsan.csv" frame | sort -un | wc -l)
lsan_ok=no
[ "$lsan_rc" -eq 0 ] && [ "$reports" -eq 0 ] && [ "$asan_errors" -eq 0 ] && [ "$frames_done" -eq 50 ] && lsan_ok=yes
echo "ranks,frames,exit,leak_reports,asan_errors,suppressed_bytes,ok" > "$lsan_csv"
echo "2,$frames_done,$lsan_rc,$reports,$asan_errors,$suppressed,$lsan_ok" >> "$lsan_csv"
[ $lsan_ok = yes ] || status=1
if [ $lsan_ok != yes ]; then
  for f in "$WORK"/lsan/log.*; do
    [ -f "$f" ] && grep -A12 -m 3 'leak of\|ERROR' "$f" | head -n 40
  done
fi
cat "$summary" "$lsan_csv"
exit $status
