#!/bin/sh
# perf/outofcore.sh - out of core at scale (issue 12): a volume larger than
# this machine's memory, rendered on the 2x2 wall by 4 ranks through
# --ram-mem 1G --device-mem 512M at levels 4, 5 and 6 (6 = the finest), 10
# orbit frames of 10 degrees each, with prefetch and owner readahead on
# (--prefetch on --readahead on) and, for comparison, off (both off; fewer
# frames, OOC_OFF_FRAMES).
#
# The store: brickwall-prep --synthetic gradient:4096,4096,1024 --shards 4
# --mem 1G (32 GiB in, 41 GB on disk), made here and deleted at the end
# (also on failure).  Only one such store may exist on this machine at a
# time: the script holds flock OOC_LOCK (default /work/bigstore.lock, where
# it exists) for the store's whole life.
#
# Cold page cache: before each run the shard files are dropped from the
# page cache with `dd if=FILE iflag=nocache count=0` (posix_fadvise
# DONTNEED on that file only; the machine's other page cache is left
# alone).  The disk's speed: the 4 shards read at once (one dd each, as the
# 4 owners do), OOC_DD_MB MiB from each, cold, bs=16M: B_dd, MB/s of the
# four together.  The disk is noisy (928 to 1893 MB/s within 12 minutes),
# so each level samples it three times, before its runs, between them and
# after them, and its rows use the median (B_sc likewise).
#
# CSV (perf/results/outofcore.csv; QUICK: $QUICK_DIR/outofcore.csv), one
# row per level, mode and frame, the stats summed over ranks (frame_s and
# kernel_s: the slowest rank):
#   level,mode,frame,frame_s,kernel_s,bricks_drawn,device_hit_bytes,
#   ram_hit_bytes,fetched_bytes (disk_bytes + remote_bytes less
#   prefetch_bytes: fetched on demand for this frame),remote_bytes,
#   disk_bytes,prefetch_bytes,prefetch_used_bytes,readahead_bytes,
#   dev_hit_rate,ram_hit_rate (of the frame's bytes: device hits / all;
#   RAM hits / what missed the device),disk_mb_s (fetched bytes, prefetch
#   included, per second of frame),dd_mb_s (B_dd, the median of the
#   level's three samples),model_disk_s (the
#   disk-bound model: the frame's bytes from the disk, disk + remote -
#   page_hit_bytes, / B_dd),model_s (the cost model of perf/model.sh,
#   extended form, fed with this frame's bytes: those from the disk / B_src
#   + page_hit_bytes / the warm Get rate (a copy from memory) +
#   the slowest rank's upload_s + the slowest rank's kernel_s; B_src = B_dd
#   when the level's bytes exceed the page cache (the memory not used at
#   the start), else the warm MPI Get rate of perf/results/model_rates.csv;
#   uploads as measured: on a host-memory device a brick's buffer is its
#   RAM cache block (CL_MEM_USE_HOST_PTR, no copy), and the probe's copy
#   rate, summed over the ranks as before, charged a level-6 frame 21 s
#   that its ranks spent 1.0-1.5 s each on),measured_over_model,
#   measured_over_disk_model,scatter_mb_s (B_sc: the disk's rate for
#   brick-sized pieces at random places, hinted ahead the way readahead
#   hints them: perf/scatter_read.py, OOC_DD_MB MiB from each shard, the 4
#   at once, cold),measured_over_scatter_model (frame_s over the frame's
#   bytes from the disk / B_sc),frames_note,machine,dd_min_mb_s,
#   dd_max_mb_s (the lowest and highest of B_dd's three samples),
#   dd_same_mb_s (B_same: the issue's "dd of the same size", the median of
#   three: the 4 shards at once, each as many MiB as a steady frame of the
#   level has the disk serve (from_disk_bytes) over 4, from a dropped page
#   cache; same_rates below),dd_same_second_mb_s (the median of a second
#   pass right after, through the page cache the first filled),
#   dd_same_min_mb_s,
#   dd_same_max_mb_s,model_same_s (bytes from the disk / B_same),
#   measured_over_same_dd,page_hit_bytes (of disk_bytes: read from pages
#   the page-cache budget kept, --page-mem; the disk-bound models and the
#   cost model leave these bytes out of the disk's share),from_disk_bytes
#   (disk + remote - page_hit_bytes: what the models charge the disk),
#   model_all_disk_s (disk + remote bytes / B_dd: every byte from the disk,
#   as model_disk_s was before --page-mem),run_device_read_bytes (the
#   store's block device's bytes read during the whole run, from
#   /sys/class/block/DEV/stat, to check from_disk_bytes against; every row
#   of the run repeats it),run_from_disk_bytes (from_disk_bytes summed
#   over the run's frames),direct_bytes (of disk_bytes: read past the page
#   cache, --direct-io),direct_reads (the requests that read them: a run
#   of bricks adjacent in a shard file is one),model_pipelined_s (the
#   same terms as model_s, but with the reads on the reader threads
#   (--direct-io on, mode on) the frame is the longer of the two sides:
#   max(bytes from the disk / B_src, page_hit_bytes / the warm Get rate +
#   upload_s + kernel_s), the disk beside the rendering thread),
#   measured_over_pipelined (frame_s / model_pipelined_s; mode off reads
#   on the rendering thread, so there model_s, the sum, is its model)
#
# Mode on runs the defaults (prefetch, readahead, --page-mem auto,
# --direct-io on); mode off turns the four off.
# A summary per level and mode goes to stdout: steady frames (frame 1 on)
# median, against the issue's 2.44 s at level 5 and against the disk-bound
# model at level 6, with B_dd's range, and against B_same.
#
#   BUILD=build sh perf/outofcore.sh        the full run (about 25-35 min)
#   OOC_STORE=DIR sh perf/outofcore.sh      renders an existing store of that
#                                           volume (made as above), and
#                                           leaves it; no lock is taken
#   OOC_FRAMES6=4 sh perf/outofcore.sh      fewer level-6 frames (said in
#                                           the CSV's frames_note)
#   OOC_DIRECT_IO=off, OOC_PAGE_MEM=SIZE    mode on with direct reads off,
#                                           or another page-cache budget
#   QUICK=1 sh perf/outofcore.sh            gradient 256x256x128, 2 ranks,
#                                           budgets 4M/2M, 3 frames: seconds
set -e
BUILD=${BUILD:-build}
QUICK=${QUICK:-0}
M=$(sh tools/machine.sh 2>/dev/null || echo unknown)
if [ "$QUICK" = 1 ]; then
  WORK=${QUICK_DIR:-$(mktemp -d /tmp/bw_ooc_quick_XXXXXX)}
  SPEC=gradient:256,256,128; BRICK=32; NP=2; RAM=4M; DEV=2M; LEVELS="2 3"
  FRAMES=3; FRAMES6=3; OFF_FRAMES=2; DD_MB=4; LOCK=""
  out=$WORK/outofcore.csv
else
  WORK=${OOC_WORK:-/tmp/brickwall-ooc}
  SPEC=gradient:4096,4096,1024; BRICK=64; NP=4; RAM=1G; DEV=512M; LEVELS="4 5 6"
  FRAMES=${OOC_FRAMES:-10}; FRAMES6=${OOC_FRAMES6:-10}; OFF_FRAMES=${OOC_OFF_FRAMES:-3}
  DD_MB=${OOC_DD_MB:-2048}
  LOCK=${OOC_LOCK:-/work/bigstore.lock}
  out=${OOC_OUT:-perf/results/outofcore.csv}
fi
mkdir -p "$WORK" "$(dirname "$out")"
store=$WORK/store
[ -n "${OOC_STORE:-}" ] && [ "$QUICK" != 1 ] && { store=$OOC_STORE; LOCK=""; }
cleanup() { [ "$store" = "$WORK/store" ] && rm -rf "$store"; rm -rf "$WORK/o_"*; }
trap cleanup EXIT
trap 'exit 1' INT TERM
# one big store on the machine at a time: the lock for the store's life
if [ -n "$LOCK" ] && [ -e "$LOCK" ]; then
  exec 9> "$LOCK"
  echo "outofcore: waiting for $LOCK" >&2
  flock 9
fi

if [ "$store" = "$WORK/store" ]; then
  t0=$(date +%s)
  "$BUILD/brickwall-prep" --synthetic "$SPEC" --brick $BRICK --shards 4 --mem 1G -o "$store" \
    --force --quiet
  echo "outofcore: store $SPEC made in $(( $(date +%s) - t0 )) s: $(du -sh "$store" | cut -f1)" >&2
fi

drop() { for f in "$store"/shard-*.bwd; do dd if="$f" iflag=nocache count=0 status=none; done; }

# bytes read so far from the block device that holds the store (sectors of
# 512 bytes, the third field of /sys/class/block/DEV/stat); 0 when unknown
BLOCKDEV=$(df --output=source "$store" 2>/dev/null | tail -1)
dev_read() {
  f=/sys/class/block/$(basename "${BLOCKDEV:-none}")/stat
  [ -r "$f" ] && awk '{printf "%.0f\n", $3 * 512}' "$f" || echo 0
}

# read_shards MIB: the 4 shards at once (one dd each, as the 4 owners
# read), MIB MiB from each in 16 MiB blocks, from wherever the page cache
# is; RB = the bytes read, RR = MB/s
read_shards() {
  c=$(( ($1 + 15) / 16 ))
  t1=$(date +%s.%N)
  for f in "$store"/shard-*.bwd; do
    dd if="$f" of=/dev/null bs=16M count=$c status=none &
  done
  wait
  t2=$(date +%s.%N)
  RB=0
  for f in "$store"/shard-*.bwd; do
    sz=$(stat -c %s "$f"); want=$((c * 16 * 1048576))
    [ "$sz" -lt "$want" ] && want=$sz
    RB=$((RB + want))
  done
  RR=$(awk -v b="$RB" -v a="$t1" -v z="$t2" 'BEGIN {printf "%.1f", b / (z - a) / 1e6}')
}

# The disk's rates, sampled three times a level: this VM's disk gave
# 1147 to 2647 MB/s to the same dd minutes apart (perf/RESULTS.md).
# B_dd: the four shards read cold at once; B_sc: scattered, hinted.
disk_rates() {
  drop
  read_shards "$DD_MB"
  DD=$RR
  echo "outofcore: B_dd $DD MB/s ($RB bytes from 4 shards at once, cold)" >&2
  drop
  SC=$(/usr/bin/python3 perf/scatter_read.py "$DD_MB" "$store"/shard-*.bwd)
  echo "outofcore: B_sc $SC MB/s (512 KiB pieces at random places, hinted, 4 shards at once, cold)" >&2
}

# one sample of both rates, added to the level's DDS and SCS
sample_disk() {
  disk_rates
  DDS="$DDS $DD"
  SCS="$SCS $SC"
}

# B_same: the issue's "dd of the same size".  The 4 shards read at once,
# bs=16M, each as many MiB as a steady frame of the level has the disk
# serve (the median of frames 1 on, over 4: $1; frame_mib), from a
# dropped page cache (B_same), then again (B_same2).  Until run 11 the
# second pass was B_same, for a page cache full as in a steady frame; but
# with the page-cache ledger and direct reads a steady frame's disk bytes
# (20 GB at level 6) fit in memory, the second pass reads them from there
# (3.2-15.3 GB/s in run 11), and direct reads evict nothing.
same_rates() {  # MIB_PER_SHARD
  drop
  read_shards "$1"; S0=$RR
  read_shards "$1"; S1=$RR
  drop
  echo "outofcore: B_same $S0 MB/s, second pass $S1 MB/s ($RB bytes from 4 shards at once, twice)" >&2
  SAMES="$SAMES $S0"; SAME2S="$SAME2S $S1"
}

# MiB per shard of a steady frame (frames 1 on; frame 0 alone if none) of
# stats file $1: the bytes the disk served, disk + remote - page_hit_bytes
# summed over ranks, median (stat3), over 4
frame_mib() {
  set -- $(stat3 $(sh tools/csvcol.sh "$1" frame disk_bytes remote_bytes page_hit_bytes |
    awk -F, '{b[$1] += $2 + $3 - $4; if ($1 > m) m = $1}
      END { for (f = (m > 0); f <= m; f++) printf "%.0f\n", b[f] }'))
  awk -v b="$1" 'BEGIN {printf "%d\n", b / 4 / 1048576 + 1}'
}

# the median, lowest and highest of its arguments (numbers)
stat3() { printf '%s\n' "$@" | sort -g | awk '{v[NR] = $1} END {print v[int((NR + 1) / 2)], v[1], v[NR]}'; }

# rates of the cost model (perf/model.sh's probes), MB/s
rate() {  # QUANTITY BRICK DEFAULT
  r=""
  [ -f perf/results/model_rates.csv ] &&
    r=$(sh tools/csvcol.sh perf/results/model_rates.csv quantity brick mb_s 2>/dev/null |
        awk -F, -v q="$1" -v b="$2" '$1 == q && $2 == b {print $3; exit}')
  echo "${r:-$3}"
}
GET=$(rate get_warm_shm $BRICK 2048)
# the page cache the run can have: the memory available now
AVAIL=$(awk '/^MemAvailable:/ {printf "%.0f", $2 * 1024}' /proc/meminfo)

printf '{"tiles": [2, 2], "tile_px": [512, 384], "mullion_px": [8, 8]}\n' > "$WORK/wall.json"
WALL=2x2
[ "$QUICK" = 1 ] && WALL=$WORK/wall.json
echo "level,mode,frame,frame_s,kernel_s,bricks_drawn,device_hit_bytes,ram_hit_bytes,fetched_bytes,remote_bytes,disk_bytes,prefetch_bytes,prefetch_used_bytes,readahead_bytes,dev_hit_rate,ram_hit_rate,disk_mb_s,dd_mb_s,model_disk_s,model_s,measured_over_model,measured_over_disk_model,scatter_mb_s,measured_over_scatter_model,frames_note,machine,dd_min_mb_s,dd_max_mb_s,dd_same_mb_s,dd_same_second_mb_s,dd_same_min_mb_s,dd_same_max_mb_s,model_same_s,measured_over_same_dd,page_hit_bytes,from_disk_bytes,model_all_disk_s,run_device_read_bytes,run_from_disk_bytes,direct_bytes,direct_reads,model_pipelined_s,measured_over_pipelined" > "$out"

for L in $LEVELS; do
  DDS=""; SCS=""; SAMES=""; SAME2S=""
  sample_disk
  for mode in on off; do
    n=$FRAMES
    [ "$L" = 6 ] && n=$FRAMES6
    [ "$mode" = off ] && [ "$OFF_FRAMES" -lt "$n" ] && n=$OFF_FRAMES
    note="$n of 10 frames"
    opts="--prefetch on --readahead on --page-mem ${OOC_PAGE_MEM:-auto} --direct-io ${OOC_DIRECT_IO:-on}"
    [ "$mode" = off ] && opts="--prefetch off --readahead off --page-mem off --direct-io off"
    st=$WORK/o_$L$mode.csv
    drop
    t1=$(date +%s)
    r0=$(dev_read)
    sh tools/mpirun.sh $NP "$BUILD/brickwall-render" --store "$store" --wall "$WALL" --tf rainbow \
      --level "$L" --frames 36 --max-frames "$n" --ram-mem $RAM --device-mem $DEV $opts \
      --out "$WORK/o_img" --stats "$st" --quiet > "$WORK/o_log" 2>&1 ||
      { tail -5 "$WORK/o_log" >&2; exit 1; }
    echo "outofcore: level $L, $mode: $n frames in $(( $(date +%s) - t1 )) s" >&2
    r1=$(dev_read)
    echo $(( r1 - r0 )) > "$WORK/o_$L$mode.devread"
    rm -rf "$WORK/o_img"
    sample_disk
    [ "$mode" = on ] && FMIB=$(frame_mib "$st")
    same_rates "$FMIB"
  done
  same_rates "$FMIB"
  set -- $(stat3 $DDS); DD=$1; DDLO=$2; DDHI=$3
  set -- $(stat3 $SCS); SC=$1
  set -- $(stat3 $SAMES); SAME=$1; SAMELO=$2; SAMEHI=$3
  set -- $(stat3 $SAME2S); SAME2=$1
  echo "outofcore: level $L: B_dd median $DD MB/s (samples$DDS), B_sc median $SC MB/s, B_same median $SAME MB/s (samples$SAMES; second passes$SAME2S) for $FMIB MiB a shard" >&2
  for mode in on off; do
    n=$FRAMES
    [ "$L" = 6 ] && n=$FRAMES6
    [ "$mode" = off ] && [ "$OFF_FRAMES" -lt "$n" ] && n=$OFF_FRAMES
    note="$n of 10 frames"
    st=$WORK/o_$L$mode.csv
    devread=$(cat "$WORK/o_$L$mode.devread")
    sh tools/csvcol.sh "$st" frame frame_s kernel_s bricks_drawn device_hit_bytes ram_hit_bytes \
      disk_bytes remote_bytes prefetch_bytes prefetch_used_bytes readahead_bytes upload_s \
      page_hit_bytes direct_bytes direct_reads |
    awk -F, -v L="$L" -v mode="$mode" -v dd="$DD" -v sc="$SC" -v get="$GET" -v avail="$AVAIL" \
        -v devread="$devread" \
        -v note="$note" -v mach="$M" -v np="$NP" -v ddlo="$DDLO" -v ddhi="$DDHI" \
        -v same="$SAME" -v same2="$SAME2" -v samelo="$SAMELO" -v samehi="$SAMEHI" '
      { f = $1; if ($2 > fs[f]) fs[f] = $2; if ($3 > ks[f]) ks[f] = $3; bd[f] += $4; dh[f] += $5
        rh[f] += $6; db[f] += $7; rb[f] += $8; pb[f] += $9; pu[f] += $10; ra[f] += $11
        if ($12 > us[f]) us[f] = $12; ph[f] += $13; xb[f] += $14; xr[f] += $15
        if (f > maxf) maxf = f }
      END {
        for (f = 0; f <= maxf; f++)
          runio += db[f] + rb[f] - ph[f]
        for (f = 0; f <= maxf; f++) {
          fetched = db[f] + rb[f] - pb[f]; all = dh[f] + rh[f] + fetched
          devr = all > 0 ? dh[f] / all : 0; ramr = (rh[f] + fetched) > 0 ? rh[f] / (rh[f] + fetched) : 0
          # io: the bytes the disk serves (pages the budget kept are memory)
          all_io = db[f] + rb[f]; io = all_io - ph[f]
          # the bricks of a frame (frame 0 reads them all, cold) beyond the page cache: the disk
          src = (db[0] + rb[0] > avail) ? dd : get
          mdisk = io / (dd * 1e6)
          mall = all_io / (dd * 1e6)
          model = io / (src * 1e6) + ph[f] / (get * 1e6) + us[f] + ks[f]
          rate = fs[f] > 0 ? all_io / fs[f] / 1e6 : 0
          om = model > 0 ? fs[f] / model : 0
          rd = io / (src * 1e6); rest = model - rd
          pipe = rd > rest ? rd : rest
          op = pipe > 0 ? fs[f] / pipe : 0
          od = mdisk > 0 ? fs[f] / mdisk : 0
          osc = io > 0 && sc > 0 ? fs[f] / (io / (sc * 1e6)) : 0
          msame = io / (same * 1e6)
          osame = msame > 0 ? fs[f] / msame : 0
          printf "%s,%s,%d,%.3f,%.3f,%d,%.0f,%.0f,%.0f,%.0f,%.0f,%.0f,%.0f,%.0f,%.3f,%.3f,%.1f,%s,%.3f,%.3f,%.3f,%.3f,%s,%.3f,%s,%s,%s,%s,%s,%s,%s,%s,%.3f,%.3f,%.0f,%.0f,%.3f,%s,%.0f,%.0f,%.0f,%.3f,%.3f\n",
            L, mode, f, fs[f], ks[f], bd[f], dh[f], rh[f], fetched, rb[f], db[f], pb[f], pu[f], ra[f],
            devr, ramr, rate, dd, mdisk, model, om, od, sc, osc, note, mach, ddlo, ddhi,
            same, same2, samelo, samehi, msame, osame, ph[f], io, mall, devread, runio, xb[f], xr[f], pipe, op
        }
      }' >> "$out"
  done
done

# summary: steady frames (1 on), medians
echo "outofcore: $out (warm Get $GET MB/s; B_dd and B_sc per level in the CSV)"
for L in $LEVELS; do
  for mode in on off; do
    # (our own CSV, not a stats file: its path unquoted, which
    # tests/stats_cols.sh does not take for a stats read)
    sh tools/csvcol.sh ${out} level mode frame frame_s dev_hit_rate ram_hit_rate measured_over_model measured_over_disk_model fetched_bytes measured_over_scatter_model dd_mb_s scatter_mb_s dd_min_mb_s dd_max_mb_s measured_over_same_dd dd_same_mb_s dd_same_min_mb_s dd_same_max_mb_s measured_over_pipelined |
      awk -F, -v L="$L" -v m="$mode" '$1 == L && $2 == m && $3 >= 1 {n++; t[n] = $4; d += $5; r += $6; x[n] = $7; y[n] = $8; b += $9; z[n] = $10; dd = $11; sc = $12; lo = $13; hi = $14; q[n] = $15; sm = $16; slo = $17; shi = $18; pp[n] = $19}
        function med(a, n,   i, j, v) { for (i = 2; i <= n; i++) { v = a[i]; for (j = i - 1; j >= 1 && a[j] > v; j--) a[j + 1] = a[j]; a[j + 1] = v } return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2 }
        END { if (!n) exit; mt = med(t, n); printf "level %s prefetch/readahead %s: steady frame median %.3f s (%d frames), device hits %.2f, RAM hits %.2f, fetched %.2f GB/frame, measured/model %.2f (pipelined %.2f), measured/disk-bound %.2f (B_dd %s MB/s, samples %s-%s), measured/scatter-bound %.2f (B_sc %s MB/s), measured/same-size dd %.2f (B_same %s MB/s, samples %s-%s)%s\n",
          L, m, mt, n, d / n, r / n, b / n / 1e9, med(x, n), med(pp, n), med(y, n), dd, lo, hi, med(z, n), sc, med(q, n), sm, slo, shi,
          L == 5 ? sprintf("; 2.44 s / this = %.2fx (goal >= 3)", 2.44 / mt) : "" }'
  done
done
