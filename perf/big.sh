#!/bin/sh
# perf/big.sh - a volume larger than this machine's memory, end to end.
#
# Preps the synthetic 16-bit ramp:4096,4096,1024 (32 GiB of voxels, a 41 GB
# store; synthetic, so no input file) with --mem 1G and 4 shards, renders it
# on LambdaVision (11x5 tiles of 1600x1200, 105.6 MP) on 4 ranks with 1 GiB
# RAM and 1 GiB device caches each at the default LOD error, and measures:
# prep throughput (voxel bytes / prep seconds) against a dd of the store's
# size (dd conv=fsync: what writing those bytes costs at all), frame time,
# the bytes each frame fetched (disk and remote) and each rank's peak RSS.
#
# Exactness: the ramp is linear with integer values at every power-of-two
# level (preprocess/synthetic.c), so level 3 of the big store must equal the
# finest level of ramp:512,512,128 made with spacing 8 (the same world box):
# the two levels are exported and compared voxel for voxel (cmp), then both
# are drawn at that level on the 2x2 wall on 4 ranks, the big store with
# --opacity-unit 8 (the small store's s0), and the PNG tiles must be byte
# for byte the same.  Either check failing fails the script.
#
# Memory: the script refuses to start (one line, exit 1) when MemAvailable
# is below what the 4 ranks may hold (2 x 1 GiB caches + 2 GiB each: tiles,
# PoCL, MPI; measured peak 3.6 GiB a rank) plus prep's 1 GiB; every step's exit status is checked, and a step killed by a
# signal (the OOM killer's SIGKILL included) fails the script naming it.
#
# Disk: the store lives for the whole run under `flock $BIGSTORE_LOCK`
# (default /work/bigstore.lock) so that no two such stores (perf/outofcore.sh
# makes the same kind) exist at once; the dd file is written only after the
# store is deleted.  Everything made is deleted on exit, also on failure.
#
# CSV: perf/results/big.csv (one row: the run) and perf/results/big_ranks.csv
# (one row per frame and rank, from the renderer's --stats, read by column
# name).  FRAMES (default 2: the orbit's frames are 360/FRAMES degrees apart, so the
# second views the far side).  ratio = dd seconds / prep seconds (1 = prep
# as fast as only writing its output); prep_cpu_s is prep's user + system
# seconds (on a loaded machine the elapsed time is mostly waiting for a
# CPU); load_before/load_after are the 1-minute load averages.
# QUICK=1: ramp:128,128,64 against ramp:16,16,8 (level 0 of both), bricks
# 16, the 2x2 wall, no lock, CSV into $QUICK_DIR: seconds, for
# tests/perf_quick.sh.
set -e
BUILD=${BUILD:-build}
LOCK=${BIGSTORE_LOCK:-/work/bigstore.lock}
if [ "${QUICK:-0}" = 1 ]; then
  SMALL=16,16,8; BIG=128,128,64; BRICK=16; WALL=2x2; FRAMES=${FRAMES:-2}
  MEM=1G; CACHE=64M; OVERHEAD=256M
  outdir=${QUICK_DIR:-$(mktemp -d /tmp/bw_big_quick_out_XXXXXX)}
else
  if [ -z "$BIG_LOCKED" ]; then
    # hold the lock for the whole life of the store: create, use, delete
    BIG_LOCKED=1 exec flock "$LOCK" sh "$0" "$@"
  fi
  SMALL=512,512,128; BIG=4096,4096,1024; BRICK=64; WALL=lambdavision; FRAMES=${FRAMES:-2}
  MEM=1G; CACHE=1G; OVERHEAD=2G
  outdir=perf/results
fi
NP=4
mkdir -p "$outdir"
WORK=$(mktemp -d "${PERF_WORK_DIR:-/tmp}/bw_big_XXXXXX")
PREP=$BUILD/brickwall-prep; INFO=$BUILD/brickwall-info; RENDER=$BUILD/brickwall-render
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}
cleanup() { rm -rf "$WORK"; }
trap cleanup EXIT
trap 'exit 1' INT TERM
fail() { echo "big.sh: $*" >&2; exit 1; }
# run NAME CMD...: runs CMD, failing the script with NAME, the exit status
# and the signal when it did not exit 0 (a SIGKILL from the OOM killer is 137)
run() {
  name=$1; shift
  set +e; "$@"; rc=$?; set -e
  if [ $rc -ne 0 ]; then
    [ $rc -gt 128 ] && fail "$name: killed by signal $((rc - 128)) (exit $rc; SIGKILL is the OOM killer's: see dmesg)"
    fail "$name: exit $rc"
  fi
}
now() { date +%s.%N; }
secs() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.3f", b - a }'; }

cap() { case $1 in *G) echo $(( ${1%G} << 30 ));; *M) echo $(( ${1%M} << 20 ));; esac; }
need=$(( NP * (2 * $(cap $CACHE) + $(cap $OVERHEAD)) + (1 << 30) ))
avail=$(awk '/^MemAvailable:/ { printf "%.0f\n", $2 * 1024 }' /proc/meminfo)
ram=$(awk '/^MemTotal:/ { printf "%.0f\n", $2 * 1024 }' /proc/meminfo)
[ "$avail" -ge "$need" ] || fail "/proc/meminfo: MemAvailable $((avail >> 20)) MiB is below the $((need >> 20)) MiB that $NP ranks with $CACHE caches (+ $OVERHEAD each) and prep --mem $MEM may hold; not started"

# A TF over absolute values (not fitted to the data's range, which differs
# between the two stores): every voxel a little opaque, so rays end early.
cat > "$WORK/tf.json" <<'EOF'
[{"Name": "big ramp", "ColorSpace": "RGB",
  "RGBPoints": [0, 0.1, 0.2, 0.9, 32768, 0.2, 0.9, 0.3, 65535, 1, 0.3, 0.1],
  "Points": [0, 0, 0.5, 0, 20000, 0.004, 0.5, 0, 40000, 0.02, 0.5, 0, 65535, 0.01, 0.5, 0]}]
EOF

# ---- prep ----
load_before=$(cut -d' ' -f1 /proc/loadavg)
nvox=$(echo "$BIG" | awk -F, '{ printf "%.0f", $1 * $2 * $3 }')
vbytes=$((nvox * 2))
t0=$(now)
run "brickwall-prep $BIG" /usr/bin/time -f '%M %e %U %S' -o "$WORK/prep_time.log" \
  "$PREP" --synthetic "ramp:$BIG" --brick $BRICK --mem $MEM --shards 4 -o "$WORK/big.store" --quiet > "$WORK/prep.log"
t1=$(now)
prep_s=$(secs "$t0" "$t1")
prep_rss=$(awk '{ printf "%.1f", $1 / 1024 }' "$WORK/prep_time.log")
prep_cpu=$(awk '{ printf "%.1f", $3 + $4 }' "$WORK/prep_time.log")     # user + system
store_bytes=$(du -sb "$WORK/big.store" | cut -f1)
levels=$("$INFO" "$WORK/big.store" | awk '/^levels/ { print $2 }')
run "brickwall-prep $SMALL" "$PREP" --synthetic "ramp:$SMALL" --brick $BRICK --spacing 8,8,8 -o "$WORK/small.store" --quiet > /dev/null
slevels=$("$INFO" "$WORK/small.store" | awk '/^levels/ { print $2 }')
L=$((slevels - 1))            # the small store's finest level ...
BL=$((levels - 4))            # ... is the big store's level 3 steps coarser
[ "$L" = "$BL" ] || fail "levels: the big store's level $BL and the small store's level $L should be the same level number"

# ---- the default render: LambdaVision, 4 ranks, 1 GiB caches ----
st=$WORK/stats.csv
t0=$(now)
run "brickwall-render (${WALL}, $NP ranks)" sh tools/mpirun.sh $NP "$RENDER" --store "$WORK/big.store" \
  --wall $WALL --camera orbit:azimuth=30,elevation=20 --tf "$WORK/tf.json" --frames "$FRAMES" \
  --ram-mem $CACHE --device-mem $CACHE --stats "$st" --out "$WORK/out_render" --quiet
t1=$(now)
render_s=$(secs "$t0" "$t1")
ntiles=$(ls "$WORK/out_render" | grep -c '^tile_.*\.png$' || true)
[ "$ntiles" -gt 0 ] || fail "brickwall-render: no tiles in $WORK/out_render"
rm -rf "$WORK/out_render"

# ---- level check: voxels, then pictures ----
run "brickwall-info --export $BL (big)" "$INFO" "$WORK/big.store" --export "$BL" "$WORK/big_level.raw" > /dev/null
run "brickwall-info --export $L (small)" "$INFO" "$WORK/small.store" --export "$L" "$WORK/small_level.raw" > /dev/null
if cmp -s "$WORK/big_level.raw" "$WORK/small_level.raw"; then voxels_equal=1; else voxels_equal=0; fi
level_bytes=$(stat -c %s "$WORK/big_level.raw")
rm -f "$WORK"/*.raw
run "brickwall-render --level $BL (big)" sh tools/mpirun.sh $NP "$RENDER" --store "$WORK/big.store" --wall 2x2 \
  --camera orbit:azimuth=30,elevation=20 --tf "$WORK/tf.json" --level "$BL" --opacity-unit 8 \
  --ram-mem $CACHE --device-mem $CACHE --out "$WORK/out_big" --quiet
run "brickwall-render --level $L (small)" sh tools/mpirun.sh $NP "$RENDER" --store "$WORK/small.store" --wall 2x2 \
  --camera orbit:azimuth=30,elevation=20 --tf "$WORK/tf.json" --level "$L" \
  --ram-mem $CACHE --device-mem $CACHE --out "$WORK/out_small" --quiet
images_equal=1; nimg=0
for f in "$WORK"/out_small/tile_*.png; do
  nimg=$((nimg + 1))
  cmp -s "$f" "$WORK/out_big/$(basename "$f")" || images_equal=0
done
[ "$nimg" = 4 ] || fail "brickwall-render --level $L: $nimg tiles, expected 4"
[ $images_equal = 1 ] || "$BUILD/brickwall-compare" "$WORK/out_small" "$WORK/out_big" >&2 || true

# ---- the store goes, then the dd baseline of its size ----
rm -rf "$WORK/big.store" "$WORK/small.store"
sync
t0=$(now)
run "dd" dd if=/dev/zero of="$WORK/dd.bin" bs=4M count=$(( (store_bytes + 4194303) / 4194304 )) conv=fsync 2>/dev/null
t1=$(now)
dd_s=$(secs "$t0" "$t1")
rm -f "$WORK/dd.bin"

# ---- CSV ----
load_after=$(cut -d' ' -f1 /proc/loadavg)
sh tools/csvcol.sh "$st" frame rank frame_s disk_bytes remote_bytes ram_hit_bytes device_hit_bytes bricks_fetched lod_coarsened peak_rss_mib > "$WORK/ranks.txt"
ranks_out=$outdir/big_ranks.csv
echo "frame,rank,frame_s,disk_bytes,remote_bytes,ram_hit_bytes,device_hit_bytes,bricks_fetched,lod_coarsened,peak_rss_mib" > "$ranks_out"
cat "$WORK/ranks.txt" >> "$ranks_out"
# per frame: the slowest rank's time, all ranks' disk + remote bytes
summary=$(awk -F, '{ f = $1; if ($3 > t[f]) t[f] = $3; b[f] += $4 + $5; if ($10 > r) r = $10; if (f > n) n = f }
  END { printf "%.3f,%.3f,%.0f,%.0f,%.1f", t[0], t[n], b[0], b[n], r }' "$WORK/ranks.txt")
out=$outdir/big.csv
echo "dims,volume_bytes,ram_bytes,store_bytes,levels,shards,prep_mem,prep_s,prep_mb_s,prep_cpu_s,prep_peak_rss_mib,dd_s,dd_mb_s,ratio,ranks,wall,cache,frames,render_s,first_frame_s,last_frame_s,first_fetched_bytes,last_fetched_bytes,max_peak_rss_mib,check_level,check_level_bytes,voxels_equal,images_equal,load_before,load_after" > "$out"
awk -v d="$(echo $BIG | tr , x)" -v vb=$vbytes -v ram=$ram -v sb=$store_bytes -v l=$levels -v mem=$MEM -v ps=$prep_s \
    -v pr=$prep_rss -v pc=$prep_cpu -v dds=$dd_s -v np=$NP -v w=$WALL -v c=$CACHE -v fr=$FRAMES -v rs=$render_s \
    -v sum="$summary" -v cl=$BL -v clb=$level_bytes -v ve=$voxels_equal -v ie=$images_equal -v lb=$load_before -v la=$load_after 'BEGIN {
  split(sum, s, ",")
  printf "%s,%.0f,%.0f,%.0f,%d,4,%s,%.3f,%.1f,%s,%s,%.3f,%.1f,%.2f,%d,%s,%s,%d,%.3f,%s,%s,%s,%s,%s,%d,%.0f,%d,%d,%s,%s\n",
    d, vb, ram, sb, l, mem, ps, vb / ps / 1e6, pc, pr, dds, sb / dds / 1e6, dds / ps, np, w, c, fr, rs,
    s[1], s[2], s[3], s[4], s[5], cl, clb, ve, ie, lb, la }' | tee -a "$out"
[ $voxels_equal = 1 ] || fail "level $BL of ramp:$BIG differs from level $L of ramp:$SMALL (brickwall-info --export, cmp)"
[ $images_equal = 1 ] || fail "level $BL of ramp:$BIG draws differently from level $L of ramp:$SMALL (PNG tiles, cmp)"
[ "${QUICK:-0}" = 1 ] && echo "big.sh: quick run, CSV in $outdir"
exit 0
