#!/bin/sh
# tests/mpi.sh - the distributed renderer: decomposition never changes the
# picture (1-4 ranks, 1/3/8 shards, shared memory and TCP only, bricks of
# other ranks' shards read from the files on this node or by MPI_Get), Gets
# to a busy owner complete, budgets hold, serving leaves the owner's caches
# alone, and bad input stops every rank with one message.  Every mpirun runs under
# a timeout, so a hang is a failure, not a stuck suite.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_mpi_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
run() { timeout 120 sh tools/mpirun.sh "$@"; }
R="$BUILD/brickwall-render --wall tests/data/wall_small.json --camera orbit:azimuth=20,elevation=25 --tf rainbow --frames 3 --quiet"

for s in 1 3 8; do
  "$BUILD/brickwall-prep" --synthetic demo:48 --brick 16 --shards $s -o "$T/s$s" --quiet >/dev/null || bad "prep shards $s"
done
. tests/lib/device.sh
need_device mpi "$T/s1"   # no device: exit 1 (77 under BRICKWALL_NO_DEVICE=1)
$R --store "$T/s1" --out "$T/ref" > /dev/null 2>&1 || bad "reference render"
n_ref=$(ls "$T/ref"/*.png | wc -l)
[ "$n_ref" -eq 12 ] && ok "reference: 4 tiles x 3 frames" || bad "reference has $n_ref tiles"

same() {  # same DIR: every tile byte-identical to the reference
  for f in "$T/ref"/*.png; do cmp -s "$f" "$1/$(basename "$f")" || return 1; done
  return 0
}
cmp_dirs() {  # A B: every tile of A byte-identical in B
  for f in "$1"/*.png; do cmp -s "$f" "$2/$(basename "$f")" || return 1; done
  return 0
}
# All ranks share this machine, so by default (--node-read on) they read
# each other's shards from the files; --node-read off sends those reads
# through MPI_Get, as between nodes -- over TCP always.
for transport in shm tcp; do
  for np in 1 2 3 4; do
    for s in 1 3 8; do
      for nr in on off; do
        [ $transport = tcp ] && { [ $s != 3 ] || [ $nr = on ]; } && continue
        [ $np = 1 ] && [ $nr = off ] && continue
        out="$T/o_${transport}_${np}_${s}_$nr"
        if BRICKWALL_TRANSPORT=$transport run $np $R --store "$T/s$s" --node-read $nr --out "$out" > "$out.log" 2>&1 && same "$out"; then
          ok "$transport np=$np shards=$s node-read $nr identical"
        else
          bad "$transport np=$np shards=$s node-read $nr"; tail -5 "$out.log"
        fi
      done
    done
  done
done


# Shards on each node's local disk: rank r keeps its shards in its own
# directory (--shard-dir with %r); the index and coarse part stay shared.
mkdir -p "$T/local/0" "$T/local/1" "$T/local/2" "$T/idx"
cp "$T/s8/index.bwi" "$T/s8/coarse.bwd" "$T/idx/"
for k in 0 1 2 3 4 5 6 7; do cp "$T/s8/shard-000$k.bwd" "$T/local/$((k % 3))/"; done
# With node reads a rank finds another's shard under that rank's %r: no
# Get, no fallback line on stderr, and the bricks came from the shards
# (rows present, disk_reads > 0: a missing column or an empty file fails).
if run 3 $R --store "$T/idx" --shard-dir "$T/local/%r" --stats "$T/local.csv" --out "$T/local_out" > "$T/local.log" 2>&1 &&
   same "$T/local_out" && [ ! -s "$T/local.log" ] &&
   [ "$(sh tools/csvcol.sh "$T/local.csv" remote_gets disk_reads |
        awk -F, '{g += $1; d += $2} END {print ((NR > 0 && g == 0 && d > 0) ? "ok" : "no")}')" = ok ]; then
  ok "--shard-dir per rank (%r): identical, every shard read from its owner's directory"
else
  bad "--shard-dir per rank"; tail -5 "$T/local.log"
fi

# Gets to an owner busy computing: < 50 ms with the progress thread, over
# both transports; without it, over TCP, the Get waits for the owner.
"$BUILD/brickwall-prep" --synthetic gradient:96 --brick 16 --shards 2 --replicated 0 -o "$T/lat" --quiet >/dev/null
for transport in shm tcp; do
  if BRICKWALL_TRANSPORT=$transport run 2 "$BUILD/tests/mpi_latency" "$T/lat" 50 > "$T/lat.log" 2>&1; then
    ok "busy owner over $transport: $(grep -o 'worst [0-9.]* ms' "$T/lat.log")"
  else
    bad "busy owner over $transport"; cat "$T/lat.log"
  fi
done
if BRICKWALL_NO_PROGRESS_THREAD=1 BRICKWALL_TRANSPORT=tcp run 2 "$BUILD/tests/mpi_latency" "$T/lat" 50 > "$T/lat0.log" 2>&1; then
  bad "without the progress thread a TCP Get should wait for the busy owner"
else
  w0=$(sed -n 's/.*worst \([0-9.]*\) ms.*/\1/p' "$T/lat0.log")
  awk -v w="${w0:-0}" 'BEGIN {exit !(w >= 200)}' && ok "without the progress thread: $(grep -o 'worst [0-9.]* ms' "$T/lat0.log") (the failure mode the thread fixes)" || bad "latency probe did not run"
fi

# Steering primitives (tests/mpi_steer.c) beside the windows and the progress
# thread: broadcasts of 0 B to 40 MiB, notifications in order, any/max, the
# text gather, the cost of dist_notified, a busy owner serving Gets.  Then,
# with the thread off over TCP, the poll hook the renderer calls between
# brick launches (brick_source.poll) is what serves the busy owner's Gets.
steer() {  # name env... : mpi_steer on $np ranks
  name=$1; shift
  if env "$@" timeout 60 sh tools/mpirun.sh $np "$BUILD/tests/mpi_steer" "$T/lat" > "$T/steer.log" 2>&1; then
    ok "$name np=$np: $(grep -o 'nothing waiting: [0-9.]* us\|worst [0-9.]* ms' "$T/steer.log" | sed 's/nothing waiting: /dist_notified /; s/^worst/busy owner: worst Get/' | paste -sd, -)"
  else
    bad "$name np=$np"; cat "$T/steer.log"
  fi
}
for transport in shm tcp; do
  for np in 1 2 3 4; do steer "steering over $transport" BRICKWALL_TRANSPORT=$transport; done
done
for np in 2 3; do
  steer "steering over tcp, poll hook instead of the thread" BRICKWALL_TRANSPORT=tcp BRICKWALL_NO_PROGRESS_THREAD=1
done

# Budgets: a 512^3 16-bit store (256 MiB) on 4 ranks with 16 MiB RAM and
# 8 MiB device caches each renders the same picture as one rank with room to
# spare, and each rank's anonymous resident memory stays within its budgets
# plus a fixed overhead.  (Peak RSS also counts shared libraries -- PoCL's
# LLVM alone is ~70 MiB -- and the page-cache pages of the memory-mapped
# shards, which the kernel reclaims at will; it is reported, not bounded.)
OVERHEAD_MIB=64    # index, coarse part, tile buffers, PoCL/MPI heaps: ~20 measured
"$BUILD/brickwall-prep" --synthetic gradient:512 --brick 64 --shards 4 -o "$T/big" --quiet >/dev/null
# --lod-error 0: the finest level whatever the budgets (bricks stream through
# the caches), so the pictures cannot depend on them
B="$BUILD/brickwall-render --store $T/big --wall tests/data/wall_small.json --camera orbit:azimuth=30,elevation=20 --tf rainbow --frames 2 --quiet --lod-error 0"
$B --out "$T/big1" > /dev/null 2>&1 || bad "512^3 on one rank"
if run 4 $B --out "$T/big4" --ram-mem 16M --device-mem 8M --stats "$T/big4.csv" > "$T/big4.log" 2>&1; then
  same_big=1
  for f in "$T/big1"/*.png; do cmp -s "$f" "$T/big4/$(basename "$f")" || same_big=0; done
  [ $same_big = 1 ] && ok "512^3, 4 ranks, 16M RAM + 8M device each: identical to 1 rank" || bad "512^3 budgets: images differ"
  anon=$(sh tools/csvcol.sh "$T/big4.csv" anon_rss_peak_mib | awk '$1 > m {m = $1} END {print m + 0}')
  peak=$(sh tools/csvcol.sh "$T/big4.csv" peak_rss_mib | awk '$1 > m {m = $1} END {print m + 0}')
  gets=$(sh tools/csvcol.sh "$T/big4.csv" remote_gets | awk '{g += $1} END {print g + 0}')
  lim=$((16 + 8 + OVERHEAD_MIB))
  awk -v w="$anon" -v l="$lim" 'BEGIN {exit !(w > 0 && w <= l)}' && ok "anonymous RSS ${anon} MiB <= ${lim} MiB (budgets 24 + overhead $OVERHEAD_MIB; peak RSS $peak MiB); $gets remote Gets" \
    || bad "anonymous RSS ${anon} MiB > ${lim} MiB"
else
  bad "512^3 with small budgets"; tail -5 "$T/big4.log"
fi

# Serving does not touch the owner's caches (thesis 3.5.2), checked where it
# matters: 3 ranks on 4 tiles, every rank rendering its tiles and serving
# its shards in the same frames (small caches, so bricks move both ways).
# Each rank's RAM cache counts only what its own renderer asked for: one
# lookup per device miss, ram_hits + ram_misses = dev_misses, whatever it
# served; and the ranks did serve each other (remote Gets: --node-read off),
# pictures equal.
"$BUILD/brickwall-prep" --synthetic demo:64 --brick 16 --shards 3 --replicated 0 -o "$T/sv" --quiet >/dev/null
$R --store "$T/sv" --out "$T/serve1" --lod-error 0 > /dev/null 2>&1 || bad "serve store on one rank"
if run 3 $R --store "$T/sv" --node-read off --out "$T/serve" --stats "$T/serve.csv" --ram-mem 2M --device-mem 1M --lod-error 0 \
     > "$T/serve.log" 2>&1 && cmp_dirs "$T/serve1" "$T/serve"; then
  chk=$(sh tools/csvcol.sh "$T/serve.csv" rank tiles dev_misses ram_hits ram_misses remote_gets |
        awk -F, '{ if ($2 > 0) r[$1] = 1; if ($4 + $5 != $3) bad++; g += $6 }
                 END { n = 0; for (k in r) n++; print n, bad + 0, g + 0 }')
  set -- $chk
  [ "$1" = 3 ] && [ "$2" = 0 ] && [ "$3" -gt 0 ] &&
    ok "owners render and serve: 3 ranks drawing, $3 remote Gets, caches count only their own lookups" ||
    bad "render+serve: ranks drawing $1, rows with foreign cache traffic $2, Gets $3"
else
  bad "3 ranks render and serve"; tail -5 "$T/serve.log"
fi

# Where each fetched byte came from (the serve store, no replicated levels,
# the finest level): with node reads no Get at all, every brick read from a
# file (disk_bytes); without, Gets for the other ranks' shards.  Both fetch
# the same bricks in all, and say nothing on stderr.
for nr in on off; do
  run 3 $R --store "$T/sv" --lod-error 0 --node-read $nr --stats "$T/src_$nr.csv" --out "$T/src_$nr" > "$T/src_$nr.log" 2>&1 ||
    bad "3 ranks, node-read $nr"
  set -- $(sh tools/csvcol.sh "$T/src_$nr.csv" disk_bytes remote_bytes remote_gets |
           awk -F, '{d += $1; r += $2; g += $3} END {print d + 0, r + 0, g + 0}')
  eval "disk_$nr=$1 remote_$nr=$2 gets_$nr=$3"
done
if [ "$remote_on" = 0 ] && [ "$gets_on" = 0 ] && [ "$remote_off" -gt 0 ] &&
   [ $((disk_on)) -eq $((disk_off + remote_off)) ] && [ ! -s "$T/src_on.log" ] &&
   cmp_dirs "$T/src_on" "$T/src_off"; then
  ok "node reads: 0 Gets, $disk_on bytes from the files; off: $gets_off Gets of $remote_off bytes + $disk_off from the files; same tiles"
else
  bad "node reads: on disk $disk_on remote $remote_on gets $gets_on; off disk $disk_off remote $remote_off"
  head -3 "$T/src_on.log"
fi

# Bad input: every rank stops before rendering with one clear message, the
# job ends (no hang), nothing is rendered.
expect_fail() {  # name substring cmd...
  name=$1; sub=$2; shift 2
  out=$("$@" 2>&1); rc=$?
  n=$(printf '%s\n' "$out" | grep -c 'brickwall-render:')
  if [ $rc -ne 0 ] && [ $rc -ne 124 ] && printf '%s' "$out" | grep -q -- "$sub" && [ "$n" -ge 1 ]; then
    ok "$name: stops ($(printf '%s\n' "$out" | grep -m1 'brickwall-render:' | cut -c1-90))"
  else
    bad "$name (rc=$rc)"; printf '%s\n' "$out" | tail -5
  fi
}
cp -r "$T/s3" "$T/missing"; rm "$T/missing/shard-0002.bwd"
expect_fail "missing shard" "shard-0002.bwd" run 3 $R --store "$T/missing" --out "$T/x1"
cp -r "$T/s3" "$T/foreign"; cp "$T/s8/shard-0001.bwd" "$T/foreign/shard-0001.bwd"
expect_fail "foreign shard" "uuid\|shard" run 3 $R --store "$T/foreign" --out "$T/x2"
cp -r "$T/s3" "$T/short"; truncate -s -100 "$T/short/shard-0000.bwd"
expect_fail "store not matching its index" "file bytes" run 2 $R --store "$T/short" --out "$T/x3"
expect_fail "invalid wall" "nowall.json" run 2 "$BUILD/brickwall-render" --store "$T/s3" --wall "$T/nowall.json" --out "$T/x4"
echo '{"position": [1, 2], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}' > "$T/cam.json"
expect_fail "invalid camera" "position" run 2 "$BUILD/brickwall-render" --store "$T/s3" --camera "$T/cam.json" --out "$T/x5"
for d in x1 x2 x3 x4 x5; do
  [ -n "$(ls "$T/$d" 2>/dev/null)" ] && bad "$d: rendered something despite bad input"
done

report mpi
