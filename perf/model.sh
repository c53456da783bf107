#!/bin/sh
# perf/model.sh - the thesis's cost model (equation 4.1), and an extended
# one, against measured frames.
#
# 1. Probes this machine, MODEL_PROBE_ROUNDS times (default 3: before the
#    calibration, before the frames, after them; each rate the median over
#    the rounds) into perf/results/model_rates.csv:
#      B_disk   disk to RAM, cold: every brick of the finest level read with
#               store_read_brick after posix_fadvise(DONTNEED) on the
#               shards (perf/model_probe disk), per brick size, in a fixed
#               pseudo-random order (disk_random, which the model uses: the
#               renderer's front-to-back walk is not the file's order) and
#               in file order (disk_seq); for the record disk_raw, the
#               shards read whole with O_DIRECT (dd), no CRC
#      B_get    RAM to RAM by MPI_Get of whole bricks from another rank's
#               shard windows (perf/mpi_bw, 2 ranks, pseudo-random order):
#               "cold" (the owner's pages dropped first: its disk, then the
#               copy) and "warm"; shared memory per brick size, TCP only
#               (osc pt2pt) at 64
#      B_up     RAM to device: every brick uploaded once through the device
#               cache (perf/model_probe upload), buffers per brick size,
#               images at 64 (for the record)
#      render   one rank, warm frames 1-4 (medians) of a calibration view
#               (one 768x768 tile, not a wall validated): kernel_s =
#               c_sample x samples + c_launch x launches, least squares over
#               the three brick sizes, at P PoCL threads and at 1 (samples
#               and launches counted by model_probe samples, not timed);
#               readback_s and write_s per pixel; the first frame's fixed
#               cost (program set-up, first launch): what frame 0 takes
#               beyond a warm frame and its own fetches and uploads.
# 2. Runs, for walls 2x2 (4 tiles of 512x384) and 1mp (one 1024x1024 tile),
#    bricks 32, 64 and 128, and 1, 2 and 4 ranks, on a 512^3 16-bit gradient
#    (the thesis's test data; 4 shards, shard k served by rank k mod N),
#    MODEL_REPEATS times (default 3, interleaved, fresh processes):
#      worst     frame 0 at --lod-error 0 (the finest level everywhere) with
#                every shard dropped from the page cache first: every brick
#                comes from a disk, owned by another rank for (N-1)/N of them
#      ordinary  frame 2 of a 1-degree orbit at --lod-error 1 (the default
#                cut), caches warm from frames 0 and 1
#    both with --ert 1 (the thesis's renderer had no early termination, and
#    the sample count is then exact) and budgets above the working set
#    (--ram-mem 1G --device-mem 1G; a coarsened cut is reported).  Also, per
#    wall and rank count, the fixed cost of a frame: one that draws nothing
#    (a clip box outside the volume) less its modelled read-back and writing.
# 3. Evaluates, for the slowest rank:
#      eq41      t = (D/N) (1/B_disk + 1/B_net + 1/B_up) + t_render, D the
#                bytes of the bricks the frame draws (all ranks), B_net the
#                warm Get (the term is left out on 1 rank: there is no other
#                node), t_render = c_sample x samples/N + c_launch x
#                launches/N, in blocks of one brick (the thesis's S_VRAM)
#      extended  per rank: its own disk bytes / B_disk + its remote bytes /
#                B_get (cold in the worst case, warm otherwise) + its device
#                misses x mean brick bytes / B_up + c_sample x its samples +
#                c_launch x its launches + its pixels x (read-back + write)
#                + the fixed cost of a frame + on frame 0 the first frame's:
#                what the caches hit costs nothing, transparent bricks are
#                not drawn, and the LOD cut sets the bricks and their
#                lattices.  Counts of bytes and misses come from the run's
#                --stats (what the caches did), samples and launches from
#                model_probe; times from the probes only.
#    Both share this machine's P cores: a rank's kernel runs at the rate
#    calibrated for its PoCL threads (POCL_MAX_PTHREAD_COUNT = P/N, at least
#    1, as tools/mpirun.sh sets it; what PoCL's second thread adds varies
#    with the machine's load), slowed by active x threads / P when the ranks
#    with tiles ask for more threads than there are cores; its single-thread
#    work (uploads, read-back, PNG) by active / P when more ranks than cores
#    are active.
# CSV perf/results/model.csv, one row per (experiment, wall, brick, ranks),
# each column the median over the repeats:
#   experiment,wall,brick,ranks,frame,measured_s,eq41_s,extended_s,
#   measured_over_eq41,measured_over_extended,ext_fetch_s,ext_upload_s,
#   ext_render_s,ext_other_s (the slowest rank's terms; other: read-back,
#   writing and the fixed costs),samples,launches (its counts),disk_bytes,
#   remote_bytes,dev_misses (all ranks),repeats,machine
# About 4-5 minutes on the 2-vCPU VM when it is quiet.  QUICK=1: a 128^3
# store, brick 32, a 2x1 wall of 128^2 tiles, 1 and 2 ranks, one probe
# round, one repeat, no TCP probe: seconds, CSVs into $QUICK_DIR (default a
# new temporary directory, printed).
set -e
BUILD=${BUILD:-build}
QUICK=${QUICK:-0}
P=$(nproc)
CAM=orbit:azimuth=30,elevation=20,distance=1.5
TF=rainbow
if [ "$QUICK" = 1 ]; then
  N=128; BRICKS=32; RANKS="1 2"; WALLS=q; TCP=0; CAL_PX=192
  WORK=$(mktemp -d /tmp/bw_model_quick_XXXXXX)
  if [ -n "${QUICK_DIR:-}" ]; then trap 'rm -rf "$WORK"' EXIT; mkdir -p "$QUICK_DIR"; fi
  OUT=${QUICK_DIR:-$WORK}
else
  N=${MODEL_N:-512}; BRICKS=${MODEL_BRICKS:-32 64 128}; RANKS=${MODEL_RANKS:-1 2 4}
  WALLS=${MODEL_WALLS:-2x2 1mp}; TCP=${MODEL_TCP:-1}; CAL_PX=${MODEL_CAL_PX:-768}
  WORK=${MODEL_WORK:-/tmp/brickwall-perf-model}
  OUT=perf/results
fi
mkdir -p "$WORK" "$OUT"
make -s "$BUILD/perf/model_probe" "$BUILD/perf/mpi_bw" BUILD="$BUILD" > /dev/null
PROBE=$BUILD/perf/model_probe
MACHINE=$(sh tools/machine.sh)
RATES=$OUT/model_rates.csv
out=$OUT/model.csv
MEM="--ram-mem 1G --device-mem 1G"
echo '{"tiles": [1, 1], "tile_px": [1024, 1024], "mullion_px": [0, 0]}' > "$WORK/1mp.json"
echo '{"tiles": [2, 1], "tile_px": [128, 128], "mullion_px": [8, 0]}' > "$WORK/q.json"
echo "{\"tiles\": [1, 1], \"tile_px\": [$CAL_PX, $CAL_PX], \"mullion_px\": [0, 0]}" > "$WORK/cal.json"
wall_spec() { case $1 in 1mp|q|cal) echo "$WORK/$1.json";; *) echo "$1";; esac; }
wall_px() { case $1 in 1mp) echo 1048576;; q) echo 16384;; 2x2) echo 196608;; esac; }   # a tile's pixels
# render NP ARGS...: brickwall-render on NP ranks (directly on one)
render() {
  np=$1; shift
  if [ "$np" = 1 ]; then POCL_MAX_PTHREAD_COUNT=$P "$BUILD/brickwall-render" "$@"
  else sh tools/mpirun.sh "$np" "$BUILD/brickwall-render" "$@"; fi
}
shards() { ls "$1"/shard-*.bwd; }
# kv KEY: the value after KEY in the words on stdin
kv() { awk -v k="$1" '{for (i = 1; i < NF; i++) if ($i == k) {print $(i + 1); exit}}'; }
rate() { echo "$1,$2,$3,$4,$5,1,$MACHINE" >> "$RATES"; }

for b in $BRICKS; do
  [ -f "$WORK/g$b/index.bwi" ] || "$BUILD/brickwall-prep" --synthetic gradient:$N --brick $b --shards 4 -o "$WORK/g$b" --force --quiet > /dev/null
done

# ---- 1. the probes -------------------------------------------------------
# MODEL_PROBE_ROUNDS rounds (default 3, QUICK 1) of every probe, spread over
# the run (before the calibration, after it, after the frames); each rate is
# the median over the rounds (the machine is shared: its rates drift)
PROUNDS=${MODEL_PROBE_ROUNDS:-3}; [ "$QUICK" = 1 ] && PROUNDS=1
RAW=$WORK/rates_raw.csv
: > "$RAW"
raw() { echo "$1,$2,$3,$4" >> "$RAW"; }
probe_round() {
  b1=$(echo $BRICKS | cut -d' ' -f1)
  "$PROBE" drop $(shards "$WORK/g$b1")
  for f in $(shards "$WORK/g$b1"); do
    dd if="$f" iflag=direct bs=1M of=/dev/null 2>&1 | sed -n 's/^\([0-9]*\) bytes .* copied, \([0-9.e-]*\) s.*/\1 \2/p'
  done | awk '{b += $1; t += $2} END {printf "%.0f %.6f\n", b, t}' > "$WORK/raw.txt"
  read -r rb rt < "$WORK/raw.txt"
  raw disk_raw all "$rb" "$rt"
  for b in $BRICKS; do
    for order in random seq; do
      set -- $("$PROBE" disk "$WORK/g$b" $order); raw "disk_$order" "$b" "$6" "$8"
    done
    set -- $("$PROBE" upload "$WORK/g$b" buffer); raw upload_buffer "$b" "$6" "$8"
    for tr in shm $([ "$TCP" = 1 ] && [ "$b" = 64 ] && echo tcp); do
      BRICKWALL_TRANSPORT=$tr sh tools/mpirun.sh 2 "$BUILD/perf/mpi_bw" "$WORK/g$b" > "$WORK/mpi_bw.txt"
      while read -r _ round _ _ _ bytes _ secs; do
        raw "get_${round}_$tr" "$b" "$bytes" "$secs"
      done < "$WORK/mpi_bw.txt"
    done
  done
  if [ "$QUICK" != 1 ]; then
    set -- $("$PROBE" upload "$WORK/g64" image); raw upload_image 64 "$6" "$8"
  fi
}
# reduce_rates: RATES from the rounds in RAW (median seconds per quantity)
reduce_rates() {
  echo "quantity,brick,bytes,seconds,mb_s,rounds,machine" > "$RATES"
  awk -F, '{ k = $1 "," $2; if (!(k in n)) order[++m] = k; n[k]++; by[k] = $3; t[k, n[k]] = $4 }
    END { for (i = 1; i <= m; i++) { k = order[i]; c = n[k]
        for (a = 1; a <= c; a++) for (b = a + 1; b <= c; b++) if (t[k, b] < t[k, a]) { x = t[k, a]; t[k, a] = t[k, b]; t[k, b] = x }
        med = c % 2 ? t[k, (c + 1) / 2] : (t[k, c / 2] + t[k, c / 2 + 1]) / 2
        printf "%s,%s,%.6f,%.1f,%d\n", k, by[k], med, by[k] / med / 1e6, c } }' "$RAW" |
    sed "s/\$/,$MACHINE/" >> "$RATES"
}
probe_round
reduce_rates

# calibration: one rank, a tile the validation does not use
CAL=$WORK/cal.csv
echo "threads,brick,samples,launches,kernel_s,pixels,readback_s,write_s,first_extra_s" > "$CAL"
for th in $(echo "$P 1" | tr ' ' '\n' | sort -un); do
for b in $BRICKS; do
  o=$WORK/cal_b$b
  rm -rf "$o"
  "$PROBE" drop $(shards "$WORK/g$b")
  POCL_MAX_PTHREAD_COUNT=$th "$BUILD/brickwall-render" --store "$WORK/g$b" --wall "$WORK/cal.json" --camera $CAM --tf $TF --lod-error 0 --ert 1 \
    --frames 36000 --max-frames 5 $MEM --out "$o" --stats "$o.csv" --quiet > /dev/null
  w=$("$PROBE" samples "$WORK/g$b" "$WORK/cal.json" $CAM $TF 0 1 0 1 1)
  s=$(echo "$w" | kv samples); l=$(echo "$w" | kv launches); px=$(echo "$w" | kv pixels)
  nb=$(echo "$w" | kv leaves); by=$(echo "$w" | kv bytes)
  sh tools/csvcol.sh "$o.csv" frame frame_s kernel_s readback_s write_s disk_bytes dev_misses |
    awk -F, -v th=$th -v b=$b -v s=$s -v l=$l -v px=$px -v nb=$nb -v by=$by -v rf="$RATES" '
      BEGIN { while ((getline line < rf) > 0) { split(line, f, ",");
                if (f[2] == b && f[1] == "disk_random") bd = f[5] * 1e6;
                if (f[2] == b && f[1] == "upload_buffer") bu = f[5] * 1e6 } }
      function med(a, n,   i, j, t) { for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (a[j] < a[i]) { t = a[i]; a[i] = a[j]; a[j] = t }
        return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2 }
      $1 == 0 { f0 = $2; d0 = $6; m0 = $7 }
      $1 > 0 { n++; fw[n] = $2; k[n] = $3; rb[n] = $4; w[n] = $5 }
      END { printf "%d,%d,%d,%d,%.6f,%d,%.6f,%.6f,%.6f\n", th, b, s, l, med(k, n), px, med(rb, n), med(w, n),
              f0 - med(fw, n) - d0 / bd - m0 * (by / nb) / bu }' >> "$CAL"
  rm -rf "$o"
done
done
# c_sample, c_launch by least squares (one brick size: c_launch = 0), at
# P PoCL threads and at 1; per-pixel read-back and write, first-frame
# cost: medians (of the P-thread runs)
coef() {  # THREADS
awk -F, -v th="$1" 'NR > 1 && $1 == th { n++; s[n] = $3; l[n] = $4; k[n] = $5; rb[n] = $7 / $6; w[n] = $8 / $6; fx[n] = $9 }
  function med(a, n,   i, j, t) { for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (a[j] < a[i]) { t = a[i]; a[i] = a[j]; a[j] = t }
    return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2 }
  END { for (i = 1; i <= n; i++) { ss += s[i] * s[i]; sl += s[i] * l[i]; ll += l[i] * l[i]; sk += s[i] * k[i]; lk += l[i] * k[i] }
    det = ss * ll - sl * sl
    if (n < 2 || det <= 0) { cs = sk / ss; cl = 0 } else { cs = (sk * ll - lk * sl) / det; cl = (ss * lk - sl * sk) / det }
    if (cl < 0) { cs = sk / ss; cl = 0 }
    fxm = med(fx, n); if (fxm < 0) fxm = 0
    printf "%.6e %.6e %.6e %.6e %.6f\n", cs, cl, med(rb, n), med(w, n), fxm }' "$CAL"
}
set -- $(coef 1)
CS1=$1; CL1=$2
set -- $(coef "$P")
CS=$1; CL=$2; CRB=$3; CW=$4; CFIRST=$5
# the rates of the other rounds, spread over the run, come in later; the
# coefficients are written then
echo "model.sh: $P threads: c_sample $CS s ($(awk -v c="$CS" 'BEGIN {printf "%.0f", 1 / c / 1e6}') Ms/s), c_launch $CL s; 1 thread: $CS1 s ($(awk -v c="$CS1" 'BEGIN {printf "%.0f", 1 / c / 1e6}') Ms/s), $CL1 s; readback $CRB s/px, write $CW s/px, first frame +$CFIRST s"

# ---- 2./3. the frames and the models --------------------------------------
echo "experiment,wall,brick,ranks,frame,measured_s,eq41_s,extended_s,measured_over_eq41,measured_over_extended,ext_fetch_s,ext_upload_s,ext_render_s,ext_other_s,samples,launches,disk_bytes,remote_bytes,dev_misses,repeats,machine" > "$out"
# evaluate EXP WALL BRICK NP FRAME STATS WORK_LINES: one CSV row
evaluate() {
  sh tools/csvcol.sh "$6" frame rank tiles frame_s disk_bytes remote_bytes dev_misses lod_coarsened > "$WORK/st.csv"
  awk -v ex="$1" -v wall="$2" -v b="$3" -v np="$4" -v fr="$5" -v P="$P" -v rf="$RATES" \
      -v cs="$CS" -v cl="$CL" -v cs1="$CS1" -v cl1="$CL1" -v crb="$CRB" -v cw="$CW" -v cfirst="$CFIRST" -v mach="$MACHINE" \
      -v wk="$7" -v st="$WORK/st.csv" -v ovh="$(cat "$WORK/ovh_$2_np$4.txt")" '
    function rate(q,   r) { r = R[q "," b]; if (r == "") r = R[q ",all"]; return r }
    BEGIN {
      while ((getline line < rf) > 0) { split(line, f, ","); R[f[1] "," f[2]] = f[5] }
      bdisk = rate("disk_random") * 1e6; bup = rate("upload_buffer") * 1e6
      bget = rate(ex == "worst" ? "get_cold_shm" : "get_warm_shm") * 1e6
      bnet = rate("get_warm_shm") * 1e6
      n = split(wk, L, ";")
      for (i = 1; i <= n; i++) { split(L[i], w, " ")
        if (w[1] == "rank") { r = w[2]; tiles[r] = w[4]; px[r] = w[6]; smp[r] = w[8]; lch[r] = w[10]; lv[r] = w[12]; by[r] = w[14]; if (tiles[r] > 0) active++ }
        if (w[1] == "total") { D = w[14]; S = w[8]; LA = w[10] } }
      # PoCL threads per rank as tools/mpirun.sh sets them; the kernel rate
      # calibrated at that many threads (P or 1), slowed when the active
      # ranks ask for more threads than there are cores; single-thread work
      # likewise when more ranks than cores are active
      threads = int(P / np); if (threads < 1) threads = 1
      if (threads == 1) { cs = cs1; cl = cl1 }
      fk = active * threads / P; if (fk < 1) fk = 1
      fs = active / P; if (fs < 1) fs = 1
      while ((getline line < st) > 0) { split(line, c, ",")
        if (c[1] != fr) continue
        r = c[2]; if (c[4] > meas) { meas = c[4] }
        db[r] = c[5]; rbts[r] = c[6]; dm[r] = c[7]; if (c[8] > 0) coarse = 1 }
      worst = 0
      for (r = 0; r < np; r++) {
        mean = lv[r] > 0 ? by[r] / lv[r] : 0
        fe = db[r] / bdisk + rbts[r] / bget
        up = fs * dm[r] * mean / bup
        re = fk * (cs * smp[r] + cl * lch[r])
        ou = fs * px[r] * (crb + cw)
        ou += ovh + (fr == 0 ? cfirst : 0)
        t = fe + up + re + ou
        if (t > worst) { worst = t; wr = r; wfe = fe; wup = up; wre = re; wou = ou }
        tdb += db[r]; trb += rbts[r]; tdm += dm[r] }
      eq = (D / np) * (1 / bdisk + (np > 1 ? 1 / bnet : 0) + 1 / bup) + fk * (cs * S / np + cl * LA / np)
      if (coarse) print "model.sh: warning: the cut was coarsened (lod_coarsened > 0)" > "/dev/stderr"
      printf "%s,%s,%d,%d,%d,%.4f,%.4f,%.4f,%.3f,%.3f,%.4f,%.4f,%.4f,%.4f,%d,%d,%.0f,%.0f,%d,%s\n",
        ex, wall, b, np, fr, meas, eq, worst, meas / eq, meas / worst, wfe, wup, wre, wou,
        smp[wr], lch[wr], tdb, trb, tdm, mach }' /dev/null
}
# the frames first (each run's stats and work counts kept), the model after
# the last probe round
[ "$PROUNDS" -ge 2 ] && probe_round
# the fixed cost of a frame on N ranks of a wall: a frame that draws nothing
# (a clip box outside the volume: no brick fetched or drawn) less its
# modelled read-back and writing -- what the ranks' bookkeeping, barriers
# and progress threads cost (median of frames 1-4)
for w in $WALLS; do
  for np in $RANKS; do
    o=$WORK/empty_${w}_np$np
    rm -rf "$o"
    render "$np" --store "$WORK/g$(echo $BRICKS | cut -d' ' -f1)" --wall "$(wall_spec "$w")" --camera $CAM --tf $TF \
      --clip-box -3,-3,-3,-2,-2,-2 --frames 360 --max-frames 5 --out "$o" --stats "$o.csv" --quiet > /dev/null 2>&1 ||
      { echo "model.sh: empty $w np$np failed" >&2; exit 1; }
    sh tools/csvcol.sh "$o.csv" frame rank tiles frame_s | awk -F, -v P="$P" -v np="$np" -v crb="$CRB" -v cw="$CW" \
      -v px="$(wall_px "$w")" '$1 > 0 { if ($4 > t[$1]) t[$1] = $4; if ($3 > 0) act[$2] = 1; if ($3 > tl) tl = $3 }
      END { for (r in act) a++; fs = a / P; if (fs < 1) fs = 1
        n = 0; for (f in t) v[++n] = t[f]
        for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (v[j] < v[i]) { x = v[i]; v[i] = v[j]; v[j] = x }
        m = n % 2 ? v[(n + 1) / 2] : (v[n / 2] + v[n / 2 + 1]) / 2
        o = m - fs * tl * px * (crb + cw); printf "%.6f\n", o < 0 ? 0 : o }' > "$WORK/ovh_${w}_np$np.txt"
    rm -rf "$o"
  done
done

# MODEL_REPEATS (default 3, QUICK 1) fresh runs of every frame, the
# configurations interleaved; each CSV column is the median over them
REPEATS=${MODEL_REPEATS:-3}; [ "$QUICK" = 1 ] && REPEATS=1
RUNS=""
rep=1
while [ $rep -le "$REPEATS" ]; do
for w in $WALLS; do
  spec=$(wall_spec "$w")
  for b in $BRICKS; do
    for np in $RANKS; do
      # worst: frame 0, every shard dropped, fresh processes
      o=$WORK/worst_${w}_b${b}_np${np}_r$rep
      rm -rf "$o"
      "$PROBE" drop $(shards "$WORK/g$b")
      render "$np" --store "$WORK/g$b" --wall "$spec" --camera $CAM --tf $TF --lod-error 0 --ert 1 \
        --frames 1 $MEM --out "$o" --stats "$o.csv" --quiet > /dev/null 2>&1 || { echo "model.sh: worst $w b$b np$np failed" >&2; exit 1; }
      [ $rep = 1 ] && { "$PROBE" samples "$WORK/g$b" "$spec" $CAM $TF 0 1 0 1 "$np" | tr '\n' ';'
        "$PROBE" samples "$WORK/g$b" "$spec" $CAM $TF 0 1 0 1 1 | sed 's/^rank 0/total 0/'; } > "${o%_r*}.wk"
      rm -rf "$o"
      RUNS="$RUNS worst:$w:$b:$np:0:$o"
      # ordinary: frame 2 of a 1-degree orbit at the default cut
      o=$WORK/ord_${w}_b${b}_np${np}_r$rep
      rm -rf "$o"
      render "$np" --store "$WORK/g$b" --wall "$spec" --camera $CAM --tf $TF --lod-error 1 --ert 1 \
        --frames 360 --max-frames 3 $MEM --out "$o" --stats "$o.csv" --quiet > /dev/null 2>&1 || { echo "model.sh: ordinary $w b$b np$np failed" >&2; exit 1; }
      [ $rep = 1 ] && { "$PROBE" samples "$WORK/g$b" "$spec" $CAM $TF 2 360 1 1 "$np" | tr '\n' ';'
        "$PROBE" samples "$WORK/g$b" "$spec" $CAM $TF 2 360 1 1 1 | sed 's/^rank 0/total 0/'; } > "${o%_r*}.wk"
      rm -rf "$o"
      RUNS="$RUNS ordinary:$w:$b:$np:2:$o"
    done
  done
done
rep=$((rep + 1))
done
r=3; while [ $r -le "$PROUNDS" ]; do probe_round; r=$((r + 1)); done
reduce_rates
rate render_per_sample all 0 "$CS" "$(awk -v c="$CS" 'BEGIN {printf "%.1f", 1 / c / 1e6}')"
rate render_per_launch all 0 "$CL" ""
rate render_per_sample_1thread all 0 "$CS1" "$(awk -v c="$CS1" 'BEGIN {printf "%.1f", 1 / c / 1e6}')"
rate render_per_launch_1thread all 0 "$CL1" ""
rate readback_per_pixel all 0 "$CRB" ""
rate write_per_pixel all 0 "$CW" ""
rate first_frame_extra all 0 "$CFIRST" ""
cat "$RATES"
: > "$WORK/rows.csv"
for run in $RUNS; do
  IFS=: read -r ex w b np fr o <<E
$run
E
  evaluate "$ex" "$w" "$b" "$np" "$fr" "$o.csv" "$(cat "${o%_r*}.wk")" >> "$WORK/rows.csv"
done
# one row per configuration: medians over the repeats, ratios of the medians
awk -F, -v OFS=, '{ k = $1 OFS $2 OFS $3 OFS $4 OFS $5; if (!(k in n)) order[++m] = k; c = ++n[k]
    for (i = 6; i <= 19; i++) v[k, i, c] = $i; mach[k] = $20 }
  END { for (j = 1; j <= m; j++) { k = order[j]; c = n[k]; line = k
      for (i = 6; i <= 19; i++) {
        for (a = 1; a <= c; a++) x[a] = v[k, i, a]
        for (a = 1; a <= c; a++) for (b = a + 1; b <= c; b++) if (x[b] < x[a]) { t = x[a]; x[a] = x[b]; x[b] = t }
        med[i] = c % 2 ? x[(c + 1) / 2] : (x[c / 2] + x[c / 2 + 1]) / 2 }
      med[9] = med[6] / med[7]; med[10] = med[6] / med[8]
      for (i = 6; i <= 19; i++) line = line OFS (i <= 14 ? sprintf(i == 9 || i == 10 ? "%.3f" : "%.4f", med[i]) : sprintf("%.0f", med[i]))
      print line, c, mach[k] } }' "$WORK/rows.csv" | tee -a "$out"
[ "$QUICK" = 1 ] && echo "model.sh: quick run, CSVs in $OUT"
exit 0
