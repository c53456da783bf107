#!/bin/sh
# tests/outofcore.sh - out of core in small (issue 12): demo:256 with bricks
# of 32 on one 256x256 tile, --lod-error 0 (729 finest bricks, 36.8 MB a
# frame), early termination and empty skipping off, --ram-mem 16M
# --device-mem 8M, a 1-degree orbit.
#   - frames 1-3 fetch (disk + remote bytes) at most 75% of the bytes frame 0 draws,
#     and their tiles are byte-identical to a render with large budgets;
#   - the bytes by source add up: every frame draws all 729 bricks, so
#     device_hit_bytes + ram_hit_bytes + the bytes fetched for this frame
#     (disk_bytes + remote_bytes - prefetch_bytes) is their total D (what
#     the large-budget render's frame 0 reads), on 1 and 3 ranks; frame 0
#     fetches D and at most 1% more (a brick that prefetch read into spare
#     room can be evicted by the reads ahead of a tile as the RAM cache
#     fills, and is then read again: 1 of 729 here);
#   - on 3 ranks the owners hint (readahead_bytes) no more than the ranks
#     fetch, and at least half of it: requesters list only what they do
#     not hold;
#   - prefetch by coherence (--prefetch on|off): close to the volume on a
#     2x2 wall with 5-degree steps, so bricks enter the view every frame,
#     each frame k+1 >= 1 has at most half the RAM misses with prefetch on
#     (the bricks of frame k+1 were read while frame k drew), the pictures
#     are byte-identical on and off, on 1 and 3 ranks, with --lod-error 0
#     and with a fixed --level; prefetched bytes are counted and used;
#   - the page cache as a third cache (--page-mem), below.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_outofcore_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
same_dir() {  # A B: every PNG of A is in B, byte for byte, and A has some
  n=0
  for f in "$1"/*.png; do cmp -s "$f" "$2/$(basename "$f")" || return 1; n=$((n + 1)); done
  [ "$n" -gt 0 ]
}
"$BUILD/brickwall-prep" --synthetic demo:256 --brick 32 --shards 3 -o "$T/s" --quiet >/dev/null || bad "prep"
. tests/lib/device.sh
need_device outofcore "$T/s"
printf '{"tiles": [1, 1], "tile_px": [256, 256], "mullion_px": [0, 0]}\n' > "$T/wall.json"
R="$BUILD/brickwall-render --store $T/s --wall $T/wall.json --tf rainbow --lod-error 0 --ert 1
   --no-empty-skip --frames 360 --max-frames 4 --quiet"
SMALL="--ram-mem 16M --device-mem 8M"
# per frame of a stats file, summed over ranks: frame, fetched bytes (disk +
# remote), bytes by source for this frame, bricks drawn
sums() {
  sh tools/csvcol.sh "$1" frame disk_bytes remote_bytes prefetch_bytes device_hit_bytes \
    ram_hit_bytes bricks_drawn |
    awk -F, '{f[$1] += $2 + $3; s[$1] += $5 + $6 + $2 + $3 - $4; b[$1] += $7}
             END {for (k in f) printf "%d %.0f %.0f %d\n", k, f[k], s[k], b[k]}' | sort -n
}

$R --ram-mem 1G --device-mem 1G --out "$T/big" --stats "$T/big.csv" || bad "large-budget render"
$R $SMALL --out "$T/small" --stats "$T/small.csv" || bad "small-budget render"
sums "$T/small.csv" > "$T/small.txt"
D=$(sums "$T/big.csv" | awk '$1 == 0 {print $2}')
f0=$(awk '$1 == 0 {print $2}' "$T/small.txt")
b0=$(awk '$1 == 0 {print $4}' "$T/small.txt")
[ "$b0" = 729 ] && [ "${f0:-0}" -gt 36000000 ] && ok "frame 0 draws 729 bricks and fetches $f0 bytes" ||
  bad "frame 0: $b0 bricks, $f0 bytes (wanted 729 and about 36.8 MB)"
awk -v d="${D:-0}" -v f="$f0" 'BEGIN {exit !(d > 36000000 && f >= d && f <= 1.01 * d)}' &&
  ok "frame 0 fetches $f0 bytes for the $D it draws (<= 1% more)" ||
  bad "frame 0 fetches $f0 bytes for the $D it draws (want D to 1.01 D)"
worst=$(awk -v f0="$D" '$1 >= 1 && $1 <= 3 {r = $2 / f0; if (r > w) w = r} END {printf "%.3f", w}' "$T/small.txt")
n13=$(awk '$1 >= 1 && $1 <= 3' "$T/small.txt" | wc -l)
[ "$n13" = 3 ] && awk -v w="$worst" 'BEGIN {exit !(w <= 0.75)}' &&
  ok "frames 1-3 fetch at most $worst of the bytes frame 0 draws (<= 0.75)" ||
  bad "frames 1-3 fetch up to $worst of frame 0's bytes ($n13 frames; goal <= 0.75)"
same_dir "$T/big" "$T/small" && ok "16M/8M tiles byte-identical to 1G/1G" || bad "small budgets change the picture"
awk -v t="$D" '$3 != t {bad = 1} END {exit bad}' "$T/small.txt" &&
  ok "device + RAM hits + fetched bytes = $D in every frame" ||
  { bad "bytes by source do not add up to $D:"; cat "$T/small.txt"; }
# large budgets: frames 1-3 are all device hits
sh tools/csvcol.sh "$T/big.csv" frame device_hit_bytes ram_hit_bytes disk_bytes |
  awk -F, -v t="$D" '$1 >= 1 && ($2 != t || $3 != 0 || $4 != 0) {bad = 1} END {exit bad}' &&
  ok "large budgets: frames 1-3 draw all $D bytes from the device" || bad "large budgets: device_hit_bytes"

sh tools/mpirun.sh 3 $R $SMALL --out "$T/small3" --stats "$T/small3.csv" > "$T/small3.log" 2>&1 ||
  { bad "3 ranks"; tail -3 "$T/small3.log"; }
sums "$T/small3.csv" > "$T/small3.txt"
same_dir "$T/big" "$T/small3" && ok "3 ranks, 16M/8M: tiles byte-identical" || bad "3 ranks change the picture"
awk -v t="$D" '$3 != t {bad = 1} END {exit bad || NR != 4}' "$T/small3.txt" &&
  ok "3 ranks: device + RAM hits + fetched bytes = $D in every frame" ||
  { bad "3 ranks: bytes by source:"; cat "$T/small3.txt"; }
# With direct reads (the default) every rank reads its node's bricks on
# its own reader threads, so no owner is hinted anything.
h=$(sh tools/csvcol.sh "$T/small3.csv" readahead_bytes direct_bytes | awk -F, '{h += $1; d += $2} END {print h, d}')
set -- $h
[ "$1" = 0 ] && ok "3 ranks, direct reads: owners hinted nothing ($2 bytes read past the page cache)" ||
  bad "3 ranks, direct reads: owners hinted $1 bytes (want 0)"
# Without them (--direct-io off) owner readahead hints only what requesters
# will fetch from the disk: over the 4 frames the owners hint no more than
# the ranks fetch (disk + remote bytes, prefetch included) less the pages
# the page-cache ledger kept (page_hit_bytes: this store fits its budget,
# so every read after the first is one), and at least half of it; hinting
# every brick drawn hinted 1.2x that.  (Totals: an owner without tiles
# writes its row before its hint thread is done, so a frame's hints can
# land in the next row.)
sh tools/mpirun.sh 3 $R $SMALL --direct-io off --out "$T/small3b" --stats "$T/small3b.csv" \
  > "$T/small3b.log" 2>&1 || { bad "3 ranks, --direct-io off"; tail -3 "$T/small3b.log"; }
same_dir "$T/big" "$T/small3b" && ok "3 ranks, --direct-io off: tiles byte-identical" ||
  bad "3 ranks, --direct-io off changes the picture"
h=$(sh tools/csvcol.sh "$T/small3b.csv" readahead_bytes disk_bytes remote_bytes page_hit_bytes |
  awk -F, '{h += $1; g += $2 + $3 - $4; p += $4} END {print h, g, p}')
set -- $h
[ "$1" -le "$2" ] && [ "$((2 * $1))" -ge "$2" ] && [ "$3" -gt 0 ] &&
  ok "3 ranks: owners hinted $1 bytes for $2 fetched from the disk (between half and all of them; $3 from kept pages)" ||
  bad "3 ranks: owners hinted $1 bytes for $2 fetched from the disk (want between half and all; $3 from kept pages)"

# The page cache as a third cache (--page-mem).  A steady frame here reads
# about 19 MB of shard bricks (what the 16M RAM cache does not keep); with a
# 12 MiB page-cache budget the ranks drop the pages of the others behind
# their reads.  After 6 frames (two caches take about 4 to settle), frames
# 4 and 5 read at least budget / shard bytes - 10 points of their bytes
# from bricks the ledger kept (page_hit_bytes), the shards' resident pages
# (fincore) are at most 1.5x the budget where without it they are over
# twice it, and the tiles are byte-identical, on 1 rank and on 3 (node
# reads, owners' readahead hints), all with --direct-io off (every read
# through the page cache).  --page-mem off counts no page hits.  With
# direct reads on, the default (12Md: the bricks the ledger would not keep
# are read past the page cache, on reader threads), the same pictures,
# page hits and resident bound hold, and frames 4-5 read the rest past the
# page cache: direct_bytes + page_hit_bytes within 10% of disk_bytes,
# direct_bytes > 0.
drop_pages() { for f in "$T"/s/shard-*.bwd; do dd if="$f" iflag=nocache count=0 2>/dev/null; done; }
resident() { fincore --bytes --noheadings --output RES "$T"/s/shard-*.bwd | awk '{s += $1} END {print s + 0}'; }
PB=12582912
R6=$(echo "$R" | sed 's/--max-frames 4/--max-frames 6/')
for np in 1 3; do
  for pm in off 12M 12Md; do
    o="--page-mem ${pm%d} --direct-io off"
    [ "$pm" = 12Md ] && o="--page-mem 12M"
    drop_pages
    if [ "$np" = 1 ]; then
      $R6 $SMALL $o --out "$T/pm$np$pm" --stats "$T/pm$np$pm.csv" > "$T/pm$np$pm.log" 2>&1
    else
      sh tools/mpirun.sh 3 $R6 $SMALL $o --out "$T/pm$np$pm" --stats "$T/pm$np$pm.csv" \
        > "$T/pm$np$pm.log" 2>&1
    fi || { bad "$np rank(s) $o"; tail -3 "$T/pm$np$pm.log"; }
    resident > "$T/pm$np$pm.res"
    same_dir "$T/big" "$T/pm$np$pm" && ok "$np rank(s), $o: tiles byte-identical" ||
      bad "$np rank(s), $o changes the picture"
  done
  roff=$(cat "$T/pm${np}off.res")
  hoff=$(sh tools/csvcol.sh "$T/pm${np}off.csv" page_hit_bytes | awk -F, '{s += $1} END {print s + 0}')
  [ "$hoff" = 0 ] && [ "$roff" -gt $((2 * PB)) ] &&
    ok "$np rank(s), --page-mem off: no page hits, $roff bytes of the shards resident" ||
    bad "$np rank(s), --page-mem off: $hoff page-hit bytes, $roff bytes resident (want 0 and > $((2 * PB)))"
  for pm in 12M 12Md; do
    r=$(cat "$T/pm$np$pm.res")
    [ "$r" -le $((3 * PB / 2)) ] && ok "$np rank(s), $pm: $r bytes of the shards resident (<= 1.5x the budget)" ||
      bad "$np rank(s), $pm: $r bytes of the shards resident (want <= $((3 * PB / 2)))"
    sh tools/csvcol.sh "$T/pm$np$pm.csv" frame disk_bytes page_hit_bytes direct_bytes |
      awk -F, '{d[$1] += $2; h[$1] += $3; x[$1] += $4} END {for (k in d) print k, d[k], h[k], x[k]}' |
      sort -n > "$T/pm$np.txt"
    awk -v pb=$PB '$1 >= 4 {n++; if ($2 <= pb || $3 < $2 * (pb / $2 - 0.10)) bad = 1} END {exit bad || n != 2}' "$T/pm$np.txt" &&
      ok "$np rank(s), $pm: frames 4-5 read $(awk '$1 >= 4 {printf "%s%d of %d", s, $3, $2; s = ", "}' "$T/pm$np.txt") bytes from kept pages (>= budget / bytes - 10 points)" ||
      { bad "$np rank(s), $pm: frame, disk_bytes, page_hit_bytes, direct_bytes:"; cat "$T/pm$np.txt"; }
    if [ "$pm" = 12M ]; then
      awk '{x += $4} END {exit x != 0 || NR != 6}' "$T/pm$np.txt" && ok "$np rank(s), 12M: no direct reads" ||
        bad "$np rank(s), 12M: direct reads with --direct-io off"
    else
      awk '$1 >= 4 {n++; if ($4 <= 0 || $3 + $4 < 0.9 * $2 || $3 + $4 > $2) bad = 1} END {exit bad || n != 2}' "$T/pm$np.txt" &&
        ok "$np rank(s), 12Md: frames 4-5 read $(awk '$1 >= 4 {printf "%s%d", s, $4; s = ", "}' "$T/pm$np.txt") bytes past the page cache (with the kept pages' bytes, >= 90% of the reads)" ||
        { bad "$np rank(s), 12Md: frame, disk_bytes, page_hit_bytes, direct_bytes:"; cat "$T/pm$np.txt"; }
    fi
  done
done

printf '{"tiles": [2, 2], "tile_px": [128, 128], "mullion_px": [4, 4]}\n' > "$T/wall2.json"
P="$BUILD/brickwall-render --store $T/s --wall $T/wall2.json --tf rainbow --quiet
   --camera orbit:azimuth=30,elevation=20,distance=0.5 --frames 72 --max-frames 6"
L=$("$BUILD/brickwall-info" "$T/s" | awk '/^levels/ {print $2 - 1}')
# per frame, summed over ranks: frame, RAM misses, prefetch bytes, prefetch used bytes
misses() {
  sh tools/csvcol.sh "$1" frame ram_misses prefetch_bytes prefetch_used_bytes |
    awk -F, '{m[$1] += $2; p[$1] += $3; u[$1] += $4}
             END {for (k in m) printf "%d %d %d %d\n", k, m[k], p[k], u[k]}' | sort -n
}
for np in 1 3; do
  for how in "--lod-error 0" "--level $L"; do
    tag=$(echo "$np$how" | tr -cd 'a-z0-9')
    for pf in off on; do
      if [ "$np" = 1 ]; then
        $P $how --prefetch $pf --out "$T/$tag$pf" --stats "$T/$tag$pf.csv" > "$T/$tag$pf.log" 2>&1
      else
        sh tools/mpirun.sh 3 $P $how --prefetch $pf --out "$T/$tag$pf" --stats "$T/$tag$pf.csv" \
          > "$T/$tag$pf.log" 2>&1
      fi || { bad "$np rank(s) $how --prefetch $pf"; tail -3 "$T/$tag$pf.log"; }
      misses "$T/$tag$pf.csv" > "$T/$tag$pf.txt"
    done
    same_dir "$T/${tag}off" "$T/${tag}on" && ok "$np rank(s), $how: prefetch on and off byte-identical" ||
      bad "$np rank(s), $how: prefetch changes the picture"
    # frames 1-5: misses on <= half of off, and off has misses to halve
    res=$(join "$T/${tag}off.txt" "$T/${tag}on.txt" |
      awk '$1 >= 1 {off += $2; on += $5; if (2 * $5 > $2) worse++; n++; pb += $6; pu += $7}
           END {printf "%d %d %d %d %d %d", n, off, on, worse, pb, pu}')
    set -- $res
    [ "$1" = 5 ] && [ "$2" -gt 0 ] && [ "$4" = 0 ] && [ "$6" -gt 0 ] &&
      ok "$np rank(s), $how: frames 1-5 miss $3 bricks with prefetch, $2 without (each frame <= half); $6 prefetched bytes used" ||
      { bad "$np rank(s), $how: misses on/off per frame (frames $1, off $2, on $3, frames over half $4, used $6):"; join "$T/${tag}off.txt" "$T/${tag}on.txt"; }
  done
done

report outofcore
