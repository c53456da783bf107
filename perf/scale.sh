#!/bin/sh
# perf/scale.sh - the distributed renderer at scale (thesis ch. 4):
#   1. per-rank bytes fetched and frame time against ranks 1/2/4/8, for walls
#      of 1 MP to 105 MP, bricks 32/64/128, small RAM budgets;
#   2. image coherence: an orbit of 2-degree steps, bytes fetched per frame
#      after the first as a fraction of the first frame's;
#   3. the thesis's worst case: the N^3 store at full resolution on
#      lambdavision (55 tiles, 105 MP) with 4 ranks, per-stage totals.
# The store is the thesis's test data, a 16-bit gradient, at N = SCALE_N
# (default 512, 256 MiB at full resolution, so that make perf stays under
# 30 minutes; SCALE_N=1024 is the thesis's 2 GiB, several times longer).
# On a 2-core machine the pixels are the cost, so each wall draws the level whose voxels roughly match its pixels (LEVEL_* knobs)
# and the RAM/device budgets are small to force traffic.  CSV rows go to
# perf/results/scale.csv (one row per configuration, per-rank values are
# medians over ranks of the per-frame means; bytes are the first, cold frame's)
# and the raw --stats files to
# perf/results/scale/.  Stats columns are read by name (tools/csvcol.sh).
# QUICK=1: a 128^3 store, bricks 32, 1 and 2 ranks, a 2x1 wall of 128^2
# tiles for every experiment (the worst case too), 2 coherence frames:
# seconds, CSVs into $QUICK_DIR (default a new temporary directory,
# printed) -- tests/perf_quick.sh runs it.
set -e
BUILD=${BUILD:-build}
if [ "${QUICK:-0}" = 1 ]; then
  N=128; BRICKS=32; RANKS="1 2"; WALLS=q; FRAMES=1; RAM=64M; DEV=32M
  COHERENCE_FRAMES=2; WORST_WALL=q; LEVEL_worst=
  WORK=$(mktemp -d /tmp/bw_scale_quick_XXXXXX); trap 'rm -rf "$WORK"' EXIT
  res=${QUICK_DIR:-$(mktemp -d /tmp/bw_scale_quick_out_XXXXXX)}
else
  N=${SCALE_N:-512}
  BRICKS=${SCALE_BRICKS:-32 64 128}
  RANKS=${SCALE_RANKS:-1 2 4 8}
  WALLS=${SCALE_WALLS:-4mp lambdatable}
  FRAMES=${SCALE_FRAMES:-1}
  RAM=${SCALE_RAM:-64M}
  DEV=${SCALE_DEV:-32M}
  WORST_WALL=lambdavision
  WORK=${SCALE_WORK:-/tmp/brickwall-perf-scale}
  res=perf/results
fi
mkdir -p "$WORK" "$res/scale"
out=$res/scale.csv
cat > "$WORK/1mp.json" <<J
{"tiles": [1, 1], "tile_px": [1024, 1024], "mullion_px": [0, 0]}
J
cat > "$WORK/4mp.json" <<J
{"tiles": [2, 2], "tile_px": [1024, 1024], "mullion_px": [16, 16]}
J
cat > "$WORK/q.json" <<J
{"tiles": [2, 1], "tile_px": [128, 128], "mullion_px": [8, 0]}
J
wall_spec() { case $1 in 1mp|4mp|q) echo "$WORK/$1.json";; *) echo "$1";; esac; }
wall_mp() { case $1 in 1mp) echo 1.0;; 4mp) echo 4.2;; lambdatable) echo 24.6;; lambdavision) echo 105.6;; q) echo 0.03;; esac; }
# level drawn per wall, relative to the finest (-1 = one coarser); LEVEL_<wall>
# overrides.  The defaults keep a run on 2 cores near 10 minutes: the walls
# of the traffic experiment are 4 MP and LambdaTable (SCALE_WALLS), the
# 105 MP LambdaVision is the worst-case run; levels of 4 MB or less are
# replicated and need no traffic, so each wall draws a sharded level.
# The defaults are for N = 1024; a smaller N draws as many levels fewer
# below the finest (the same voxels a pixel, the same sharded levels).
LSHIFT=$(awk -v n="$N" 'BEGIN { s = 0; while (n < 1024 && s < 8) { n *= 2; s++ } print s }')
[ "${QUICK:-0}" = 1 ] && LSHIFT=0   # the quick walls' own levels
# level_for WALL LEVELS: the level index drawn on WALL.
level_for() { eval "l=\${LEVEL_$1:-}"
  if [ -n "$l" ]; then [ "$l" -lt 0 ] && l=$(($2 - 1 + l)); echo "$l"; return; fi
  case $1 in 1mp|4mp|q) l=-1;; lambdatable|lambdavision) l=-2;; esac
  l=$((l + LSHIFT)); [ "$l" -gt 0 ] && l=0; echo $(($2 - 1 + l)); }

for b in $BRICKS $([ "${QUICK:-0}" = 1 ] || echo 64); do
  [ -f "$WORK/g$b/index.bwi" ] || "$BUILD/brickwall-prep" --synthetic gradient:$N --brick $b --shards 8 -o "$WORK/g$b" --force --quiet
done
levels_of() { "$BUILD/brickwall-info" "$1" | awk '/^levels/ {print $2}'; }

summarise() {  # stats.csv -> "frame_s_median per_rank_bytes_median per_rank_bytes_max"
  # bytes: the first (cold) frame's remote + disk bytes of each rank with tiles
  sh tools/csvcol.sh "$1" frame rank tiles frame_s remote_bytes disk_bytes |
  awk -F, '$3 > 0 { f[$2] += $4; n[$2]++; if ($1 == 0) b[$2] = $5 + $6 }
    END { for (r in n) { print f[r] / n[r], b[r] } }' |
  sort -g | awk '{ t[NR] = $1; by[NR] = $2; if ($2 > m) m = $2 }
    END { printf "%.3f %.0f %.0f\n", t[int((NR + 1) / 2)], by[int((NR + 1) / 2)], m }'
}

echo "experiment,store_brick,wall,megapixels,level,ranks,frames,frame_s,per_rank_bytes_median,per_rank_bytes_max,total_bytes,ram_budget,device_budget" > "$out"
for b in $BRICKS; do
  L=$(levels_of "$WORK/g$b")
  for w in $WALLS; do
    lv=$(level_for "$w" "$L")
    for np in $RANKS; do
      st=$res/scale/traffic_b${b}_${w}_np${np}.csv
      sh tools/mpirun.sh "$np" "$BUILD/brickwall-render" --store "$WORK/g$b" --wall "$(wall_spec "$w")" \
        --camera orbit:azimuth=30,elevation=20 --tf rainbow --level "$lv" --frames "$FRAMES" \
        --ram-mem "$RAM" --device-mem "$DEV" --out "$WORK/out" --stats "$st" --quiet >/dev/null 2>&1 || { echo "run failed: b=$b $w np=$np" >&2; continue; }
      set -- $(summarise "$st")
      total=$(sh tools/csvcol.sh "$st" remote_bytes disk_bytes | awk -F, '{t += $1 + $2} END {printf "%.0f", t}')
      echo "traffic,$b,$w,$(wall_mp "$w"),$lv,$np,$FRAMES,$1,$2,$3,$total,$RAM,$DEV" | tee -a "$out"
      rm -rf "$WORK/out"
    done
  done
done

# Image coherence: a 2-degree orbit (180 frames would be a full turn; the
# first COHERENCE_FRAMES frames show the effect) on 4 ranks.
CF=${COHERENCE_FRAMES:-10}
echo "frame,bytes,fraction_of_first" > "$res/coherence.csv"
st=$res/scale/coherence.csv
if [ "${QUICK:-0}" = 1 ]; then G=$WORK/g32; CW=$WORK/q.json; CL=-1; else G=$WORK/g64; CW=$WORK/4mp.json; CL=$((LSHIFT - 3)); fi
L=$(levels_of "$G")
sh tools/mpirun.sh 4 "$BUILD/brickwall-render" --store "$G" --wall "$CW" \
  --camera orbit:azimuth=30,elevation=20 --frames 180 --tf rainbow --level $((L + CL)) \
  --ram-mem "$RAM" --device-mem 256M --out "$WORK/out" --stats "$st" --quiet --max-frames "$CF" >/dev/null 2>&1 || true
sh tools/csvcol.sh "$st" frame remote_bytes disk_bytes |
  awk -F, '{b[$1] += $2 + $3} END {for (f = 0; (f in b); f++) printf "%d,%.0f,%.4f\n", f, b[f], b[0] ? b[f] / b[0] : 0}' |
  tee -a "$res/coherence.csv"
rm -rf "$WORK/out"

# The worst case: lambdavision, 4 ranks, per-stage totals over all ranks.
st=$res/scale/worst.csv
L=$(levels_of "$G")
lv=${LEVEL_worst:-$((L - 1))}   # the finest level: the thesis's worst case
sh tools/mpirun.sh 4 "$BUILD/brickwall-render" --store "$G" --wall "$(wall_spec "$WORST_WALL")" \
  --camera orbit:azimuth=30,elevation=20 --tf rainbow --level "$lv" --frames 1 \
  --ram-mem "$RAM" --device-mem "$DEV" --out "$WORK/out" --stats "$st" --quiet >/dev/null 2>&1 || echo "worst case failed" >&2
echo "stage,seconds_all_ranks" > "$res/worst_case.csv"
sh tools/csvcol.sh "$st" cull_s fetch_s upload_s kernel_s readback_s write_s frame_s remote_bytes disk_bytes bricks_drawn |
  awk -F, '{c += $1; f += $2; u += $3; k += $4; rb += $5; w += $6; t = $7 > t ? $7 : t; by += $8 + $9; d += $10}
  END {printf "cull,%.3f\nfetch,%.3f\nupload,%.3f\nkernel,%.3f\nreadback,%.3f\nwrite,%.3f\nframe_slowest_rank,%.3f\nbytes_fetched,%.0f\nbricks_drawn,%d\n", c, f, u, k, rb, w, t, by, d}' |
  tee -a "$res/worst_case.csv"
rm -rf "$WORK/out"
[ "${QUICK:-0}" = 1 ] && echo "scale.sh: quick run, CSVs in $res"
exit 0
