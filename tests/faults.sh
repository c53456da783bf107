#!/bin/sh
# tests/faults.sh - a job never hangs and never leaves a half-written result.
#
#  1. A rank killed with SIGKILL mid-run (mpirun, 3 ranks, rank 1; 2 ranks,
#     rank 0, the one writing the stats): every rank is gone within 10 s,
#     the launcher exits non-zero naming the rank, no tile is half-written
#     under its final name, and the stats hold whole rows for every frame
#     completed (tests/lib/faults.sh; tests/slurm.sh does the same under srun).
#  2. An output directory the renderer may not write (run as nobody when
#     root, since root writes anywhere): 2 ranks exit non-zero, each failing
#     rank says so in one line naming the tile file, nothing is left in the
#     directory; an unwritable --stats file fails before any tile is drawn.
#  3. A full disk: `ulimit -f` (SIGXFSZ ignored, so write() returns EFBIG) on
#     one rank: a 1.5 MB 16-bit PNG tile over a 1.2 MB limit (PoCL itself
#     writes a 1 MB preprocessed kernel at every build, so the limit cannot
#     be lower); and, where a small tmpfs can be mounted (root), a real full
#     disk (ENOSPC) sized so that exactly the first tile PNG, the first EXR,
#     the mosaic, or a --stats row is the write that fails.  Each: exit
#     non-zero, one line naming that file and the reason, no temporary left,
#     every file under its final name byte-identical to an unhindered run.
#  4. brickwall-prep of a 256^3 volume killed at 10 random moments: nothing
#     but a whole store (one that verifies) is ever under the store's name;
#     prep run again succeeds and --verify passes.
# Prints PASS/FAIL lines and "faults: N passed, N failed"; every launch runs
# under a timeout.  BRICKWALL_SEED=N repeats the prep kill times.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_faults_XXXXXX) || { echo "FAIL setup: mktemp"; exit 1; }
mounts=""
cleanup() {
  for m in $mounts; do umount "$m" 2> /dev/null; done
  rm -rf "$T"
}
trap cleanup EXIT
trap 'exit 130' INT TERM
. tests/lib/report.sh
PREP=$BUILD/brickwall-prep
INFO=$BUILD/brickwall-info
REND=$BUILD/brickwall-render
. tests/lib/faults.sh
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}

"$PREP" --synthetic gradient:128 --brick 16 --shards 3 -o "$T/g" --quiet > /dev/null ||
  { echo "FAIL setup: prep"; exit 1; }
"$PREP" --synthetic demo:128 --brick 32 --shards 2 -o "$T/demo" --quiet > /dev/null ||
  { echo "FAIL setup: prep demo"; exit 1; }
. tests/lib/device.sh
need_device faults "$T/g"

# one_line LOG FILE WHY: the log's brickwall-render lines are exactly one,
# naming FILE and saying WHY; prints that line, or what is wrong.
one_line() {
  ol=$(grep 'brickwall-render:' "$1")
  ol_n=$(printf '%s\n' "$ol" | grep -c .)
  if [ "$ol_n" -ne 1 ]; then
    echo "want one brickwall-render line, got $ol_n: $(printf '%s' "$ol" | tr '\n' '|' | cut -c1-300)"
  elif ! printf '%s' "$ol" | grep -qF "$2" || ! printf '%s' "$ol" | grep -qF "$3"; then
    echo "the line does not name $2 and '$3': $ol"
  else
    echo "line: $ol"
  fi
}

# left_over DIR: files named like temporaries under DIR.
left_over() { find "$1" -name '*.tmp.*' 2> /dev/null | tr '\n' ' '; }

# ---- 1. a rank killed ---------------------------------------------------------

K="$REND --store $T/g --wall 2x2 --camera orbit:elevation=20 --tf rainbow --frames 300 --quiet"
kill_rank "mpirun np=3 kill rank 1" 3 1 "$T/k31" sh tools/mpirun.sh 3 $K
kill_rank "mpirun np=2 kill rank 0" 2 0 "$T/k20" sh tools/mpirun.sh 2 $K

# ---- 2. an unwritable output directory ------------------------------------------

# the renderer and the launcher copied beside the data, so that nobody
# needs no access to the checkout
cp "$REND" "$T/brickwall-render"
cp tools/mpirun.sh "$T/mpirun.sh"
R="$T/brickwall-render --store $T/g --wall 2x2 --camera orbit:elevation=20 --tf rainbow --frames 2 --quiet"
mkdir -p "$T/ro" "$T/rw" "$T/home"
as_user=""
if [ "$(id -u)" = 0 ]; then
  # root ignores permissions: run as nobody, with a PoCL cache of its own
  chmod 755 "$T"
  mkdir -p "$T/pocl-nobody"
  chown nobody "$T/pocl-nobody" "$T/rw" "$T/home"
  as_user="env HOME=$T/home POCL_CACHE_DIR=$T/pocl-nobody setpriv --reuid=nobody --regid=nogroup --clear-groups"
else
  chmod 555 "$T/ro"
fi
( cd "$T" && $as_user timeout 120 sh "$T/mpirun.sh" 2 $R --out "$T/ro" ) > "$T/ro.log" 2>&1
rc=$?
lines=$(grep 'brickwall-render:' "$T/ro.log")
nl=$(printf '%s\n' "$lines" | grep -c .)
unnamed=$(printf '%s\n' "$lines" | grep -v "$T/ro/tile_c[01]_r[01]_00000.png: cannot create .*: Permission denied")
if [ $rc -eq 0 ] || [ $rc -ge 124 ]; then
  bad "unwritable --out" "exit $rc: $(tail -n 3 "$T/ro.log" | tr '\n' '|')"
elif [ "$nl" -lt 1 ] || [ "$nl" -gt 2 ] || [ -n "$unnamed" ]; then
  bad "unwritable --out" "want one line per failing rank naming its tile and EACCES: $(printf '%s' "$lines" | tr '\n' '|')"
elif [ -n "$(ls -A "$T/ro")" ]; then
  bad "unwritable --out" "left in the directory: $(ls -A "$T/ro" | tr '\n' ' ')"
else
  ok "unwritable --out (exit $rc, $(printf '%s\n' "$lines" | head -n 1 | cut -c1-150))"
fi
( cd "$T" && $as_user timeout 120 sh "$T/mpirun.sh" 2 $R --out "$T/rw/out" --stats "$T/ro/stats.csv" ) > "$T/ros.log" 2>&1
rc=$?
why=$(one_line "$T/ros.log" "$T/ro/stats.csv" "Permission denied")
if [ $rc -eq 0 ] || [ $rc -ge 124 ]; then
  bad "unwritable --stats" "exit $rc"
elif [ "${why#line: }" = "$why" ]; then
  bad "unwritable --stats" "$why"
elif [ -n "$(ls "$T/rw/out" 2> /dev/null)" ]; then
  bad "unwritable --stats" "tiles were written: $(ls "$T/rw/out" | head -n 3 | tr '\n' ' ')"
else
  ok "unwritable --stats (exit $rc, ${why#line: })"
fi

# ---- 3. a full disk --------------------------------------------------------------

# The file size limit: one rank (Open MPI's shared-memory segments are
# files too), PMIx's data store in memory for the same reason.
printf '{"tiles": [2, 1], "tile_px": [1024, 1024], "mullion_px": [0, 0]}\n' > "$T/big.json"
B="$REND --store $T/demo --wall $T/big.json --camera orbit:elevation=20 --tf rainbow --frames 1 --quiet --png16"
$B --out "$T/bigref" > /dev/null 2>&1
( trap '' XFSZ; ulimit -f 1; head -c 4096 /dev/zero > "$T/blk" 2> /dev/null )
blk=$(wc -c < "$T/blk")
png0=$(wc -c < "$T/bigref/tile_c0_r0_00000.png" 2> /dev/null || echo 0)
limit=1200000
if [ "$png0" -le "$limit" ]; then
  bad "ulimit -f: PNG" "the reference tile is $png0 bytes, not over the $limit-byte limit"
else
  ( trap '' XFSZ; ulimit -f $((limit / blk)); PMIX_MCA_gds=hash exec timeout 120 $B --out "$T/ful" ) > "$T/ful.log" 2>&1
  rc=$?
  why=$(one_line "$T/ful.log" "$T/ful/tile_c0_r0_00000.png" "File too large")
  if [ $rc -eq 0 ] || [ $rc -ge 124 ]; then
    bad "ulimit -f: PNG" "exit $rc: $(tail -n 2 "$T/ful.log" | tr '\n' '|')"
  elif [ "${why#line: }" = "$why" ]; then
    bad "ulimit -f: PNG" "$why"
  elif [ -n "$(ls -A "$T/ful")" ]; then
    bad "ulimit -f: PNG" "left behind: $(ls -A "$T/ful" | tr '\n' ' ')"
  else
    ok "ulimit -f: PNG ($png0-byte tile over a $limit-byte limit: exit $rc, ${why#line: })"
  fi
fi

# A full tmpfs, sized in 4 KiB pages from an unhindered run's file sizes.
pages() { echo $(( ($(wc -c < "$1") + 4095) / 4096 )); }
# full_disk NAME PAGES FAILING REF RENDER-ARGS...: renders into a tmpfs of
# PAGES pages with --out on it; FAILING is the file whose write must fail,
# REF the directory of the same render unhindered.
full_disk() {
  fd_name=$1 fd_pages=$2 fd_fail=$3 fd_ref=$4
  shift 4
  fd_m=$T/m_$fd_name
  mkdir -p "$fd_m"
  mount -t tmpfs -o size=$((fd_pages * 4))k tmpfs "$fd_m" || { bad "full disk: $fd_name" "mount failed"; return; }
  mounts="$mounts $fd_m"
  timeout 120 "$@" --out "$fd_m" > "$T/$fd_name.log" 2>&1
  fd_rc=$?
  fd_why=$(one_line "$T/$fd_name.log" "$fd_m/$fd_fail" "No space left on device")
  fd_diff=""
  for fd_f in "$fd_m"/*; do
    [ -f "$fd_f" ] || continue
    cmp -s "$fd_f" "$fd_ref/$(basename "$fd_f")" || fd_diff="$fd_diff $(basename "$fd_f")"
  done
  if [ $fd_rc -eq 0 ] || [ $fd_rc -ge 124 ]; then
    bad "full disk: $fd_name" "exit $fd_rc: $(tail -n 2 "$T/$fd_name.log" | tr '\n' '|')"
  elif [ "${fd_why#line: }" = "$fd_why" ]; then
    bad "full disk: $fd_name" "$fd_why"
  elif [ -n "$(left_over "$fd_m")" ]; then
    bad "full disk: $fd_name" "temporaries left: $(left_over "$fd_m")"
  elif [ -e "$fd_m/$fd_fail" ]; then
    bad "full disk: $fd_name" "$fd_fail exists although its write failed"
  elif [ -n "$fd_diff" ]; then
    bad "full disk: $fd_name" "differ from the unhindered run:$fd_diff"
  else
    ok "full disk: $fd_name ($fd_pages pages: exit $fd_rc, $(ls "$fd_m" | wc -l) whole files kept, ${fd_why#line: })"
  fi
  umount "$fd_m"
}
mkdir -p "$T/mtest"
if [ "$(id -u)" = 0 ] && mount -t tmpfs -o size=64k tmpfs "$T/mtest" 2> /dev/null; then
  umount "$T/mtest"
  F="$REND --store $T/g --wall 2x2 --camera orbit:elevation=20 --tf rainbow --frames 1 --quiet"
  # (--exr changes the default early termination, so two references)
  $F --out "$T/fref_exr" --exr > /dev/null 2>&1
  $F --out "$T/fref_mosaic" --mosaic > /dev/null 2>&1
  # tiles are written in tile order, PNG then EXR, the mosaic after them
  p0=$(pages "$T/fref_exr/tile_c0_r0_00000.png")
  e0=$(pages "$T/fref_exr/tile_c0_r0_00000.exr")
  tiles=0
  for f in "$T"/fref_mosaic/tile_*.png; do tiles=$((tiles + $(pages "$f"))); done
  w0=$(pages "$T/fref_mosaic/wall_00000.png")
  full_disk png $((p0 / 2)) tile_c0_r0_00000.png "$T/fref_exr" $F --exr
  full_disk exr $((p0 + e0 / 2)) tile_c0_r0_00000.exr "$T/fref_exr" $F --exr
  full_disk mosaic $((tiles + w0 / 2)) wall_00000.png "$T/fref_mosaic" $F --mosaic
  # --stats on a one-page disk, tiles elsewhere: a row that does not fit
  mkdir -p "$T/m_stats"
  if mount -t tmpfs -o size=4k tmpfs "$T/m_stats"; then
    mounts="$mounts $T/m_stats"
    printf '{"tiles": [1, 1], "tile_px": [8, 8], "mullion_px": [0, 0]}\n' > "$T/tiny.json"
    timeout 120 "$REND" --store "$T/g" --wall "$T/tiny.json" --tf rainbow --frames 200 --quiet \
      --out "$T/tiny" --stats "$T/m_stats/stats.csv" > "$T/stats.log" 2>&1
    rc=$?
    why=$(one_line "$T/stats.log" "$T/m_stats/stats.csv" "No space left on device")
    whole=$(stats_whole "$T/m_stats/stats.csv")
    if [ $rc -eq 0 ] || [ $rc -ge 124 ]; then
      bad "full disk: stats" "exit $rc"
    elif [ "${why#line: }" = "$why" ]; then
      bad "full disk: stats" "$why"
    elif [ -n "$whole" ]; then
      bad "full disk: stats" "$whole"
    else
      ok "full disk: stats (exit $rc after $(($(wc -l < "$T/m_stats/stats.csv") - 1)) whole rows, ${why#line: })"
    fi
    umount "$T/m_stats"
  fi
else
  echo "NOTE full disk on tmpfs not tested: mounting a tmpfs needs root (CAP_SYS_ADMIN)"
fi

# ---- 4. prep killed at random moments --------------------------------------------

SEED=${BRICKWALL_SEED:-$(date +%s)}
P=$T/p.store
t0=$(date +%s%N)
"$PREP" --synthetic gradient:256 --brick 32 -o "$T/p0.store" --quiet > /dev/null 2>&1
prep_ms=$(( ($(date +%s%N) - t0) / 1000000 ))
hits=0; problems=""
i=0
while [ $i -lt 10 ]; do
  # a moment in [0, 1.2 x the prep's time], from the seed
  us=$(awk -v s=$((SEED + i)) -v ms=$prep_ms 'BEGIN { srand(s); printf "%d", rand() * ms * 1200 }')
  "$PREP" --synthetic gradient:256 --brick 32 -o "$P" --force --quiet > /dev/null 2>&1 &
  pid=$!
  sleep "$(printf '%d.%06d' $((us / 1000000)) $((us % 1000000)))"
  state=$( { cut -d ' ' -f 3 "/proc/$pid/stat"; } 2> /dev/null)
  if [ -n "$state" ] && [ "$state" != Z ] && kill -KILL $pid 2> /dev/null; then
    wait $pid 2> /dev/null
    hits=$((hits + 1))
    # a store under the final name must be the whole store (the kill came
    # after the rename); anything less must not be there at all
    if [ -e "$P" ] && ! "$INFO" --verify "$P" > /dev/null 2>&1; then
      problems="$problems kill $i at ${us}us left $P, and it does not verify;"
    fi
  else
    wait $pid
  fi
  # run again: it must succeed whatever the kill left
  if ! "$PREP" --synthetic gradient:256 --brick 32 -o "$P" --force --quiet > "$T/again.log" 2>&1 ||
     ! "$INFO" --verify "$P" > /dev/null 2>&1; then
    problems="$problems rerun after kill $i at ${us}us: $(head -n 1 "$T/again.log");"
  fi
  rm -rf "$P"
  i=$((i + 1))
done
if [ -n "$problems" ]; then
  bad "prep killed 10 times" "seed $SEED:$problems"
elif [ $hits -lt 3 ]; then
  bad "prep killed 10 times" "seed $SEED: only $hits of 10 kills found prep running (prep takes $prep_ms ms)"
else
  ok "prep killed 10 times ($hits of 10 mid-run over a $prep_ms ms prep, seed $SEED): no partial store, every rerun verifies"
fi

report faults
