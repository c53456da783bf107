#!/bin/sh
# tests/steady_alloc.sh - once the caches are full, a frame allocates no
# brick memory: the RAM and device caches reuse evicted bricks' blocks, the
# device's buffers live in them, and remote bricks are fetched into them.
# Run under $BUILD/tests/malloc_count.so (tests/lib/malloc_count.c), an
# orbit over a 128^3 store of 64 KiB bricks through caches far smaller than
# a frame's bricks (so both evict every frame), on 1 rank and on 2 (half the
# bricks come by MPI_Get: --node-read off), 4 and then 12 frames: the brickwall code's
# allocations of 64 KiB or more ("ours_big") must be the same in both runs,
# and its allocations of any size may grow by at most a few a frame (a PNG
# row per tile written, rank 0's stats gathering, the prefetch and
# readahead lists: small blocks freed within the frame).  Before the caches reused blocks, every brick loaded or
# uploaded was a 64 KiB malloc.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_steady_alloc_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
SO=$PWD/$BUILD/tests/malloc_count.so
[ -f "$SO" ] || { echo "FAIL $SO missing (make builds it)"; exit 1; }
"$BUILD/brickwall-prep" --synthetic gradient:128 --brick 32 --shards 2 -o "$T/s" --quiet > /dev/null ||
  { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device steady_alloc "$T/s"
printf '{"tiles": [2, 2], "tile_px": [96, 72], "mullion_px": [4, 4]}\n' > "$T/wall.json"
# field FILE NAME: the counter's value NAME in FILE
field() { awk -v k="$2" '$1 == k { print $2 }' "$1"; }
for np in 1 2; do
  for n in 4 12; do
    rm -rf "$T/c${np}_$n".*
    if [ "$np" = 1 ]; then L="" NRD=""; else L="sh tools/mpirun.sh 2" NRD="--node-read off"; fi
    MALLOC_COUNT_OUT=$T/c${np}_$n $L env LD_PRELOAD="$SO" MALLOC_COUNT_OUT="$T/c${np}_$n" \
      "$BUILD/brickwall-render" --store "$T/s" --wall "$T/wall.json" --camera orbit:elevation=20 \
      --tf rainbow --frames 100 --max-frames $n --lod-error 0 --ram-mem 1M --device-mem 1M $NRD \
      --out "$T/o" --stats "$T/st${np}_$n.csv" --quiet > "$T/log" 2>&1 || bad "$np rank(s), $n frames: $(tail -n 2 "$T/log")"
  done
  # the ranks' files, in pid order, paired across the two runs
  a=$(grep -l "brickwall-render" "$T/c${np}_4".* 2> /dev/null | sort)
  b=$(grep -l "brickwall-render" "$T/c${np}_12".* 2> /dev/null | sort)
  [ "$(echo "$a" | grep -c .)" -eq "$np" ] && [ "$(echo "$b" | grep -c .)" -eq "$np" ] || { bad "$np rank(s): counter files missing"; continue; }
  misses=$(sh tools/csvcol.sh "$T/st${np}_12.csv" frame ram_misses dev_misses | awk -F, '$1 >= 4 { m += $2; d += $3 } END { print m + 0, d + 0 }')
  set -- $a; a0=$1; set -- $b; b0=$1
  big4=$(for f in $a; do field "$f" ours_big; done | awk '{ s += $1 } END { print s + 0 }')
  big12=$(for f in $b; do field "$f" ours_big; done | awk '{ s += $1 } END { print s + 0 }')
  any4=$(for f in $a; do field "$f" ours; done | awk '{ s += $1 } END { print s + 0 }')
  any12=$(for f in $b; do field "$f" ours; done | awk '{ s += $1 } END { print s + 0 }')
  set -- $misses
  # per frame and rank: a row per own tile written (4 tiles over the ranks),
  # 2 for the stats, up to 4 for the prefetch and readahead lists
  # (readahead_step, store_advise, fetcher_readahead, fetcher_predict)
  lim=$(( 8 * (4 / np + 6) * np ))
  [ "$big4" -gt 0 ] && [ "$big4" -eq "$big12" ] && [ "$1" -gt 100 ] && [ "$2" -gt 100 ] &&
    [ $((any12 - any4)) -le $lim ] &&
    ok "$np rank(s): 8 more frames ($1 RAM and $2 device misses) allocated no block of 64 KiB or more in brickwall's code ($big4 in both runs, all while the caches filled) and $((any12 - any4)) blocks of any size (at most $lim)" ||
    bad "$np rank(s): blocks of 64 KiB or more $big4 in 4 frames, $big12 in 12; any size $any4 vs $any12 (at most $lim more); misses $1 RAM, $2 device"
done
report steady_alloc
