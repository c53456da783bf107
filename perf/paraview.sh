#!/bin/sh
# perf/paraview.sh - ParaView 5.11 (pvbatch) against brickwall on one scene.
#
# For each N in PV_SIZES and each WxH in PV_IMAGES: makes demo:N with
# brickwall-prep, exports its finest level as raw u16, renders it with
# ParaView (perf/pv_render.py under xvfb-run pvbatch) and with
# brickwall-render, both at orbit azimuth 30, elevation 20, distance 1.5,
# view angle 30, the "rainbow" preset fitted to the data range, over black;
# renders the float64 reference with brickwall-ref and compares both PNGs with
# it.  Writes perf/results/paraview.csv:
#   tool,volume,image,frame_s_median,first_frame_s,psnr_vs_ref
# one row for paraview, one for brickwall, and a "ratio" row (paraview /
# brickwall; its psnr column is empty).
#
# Timing: PV_ROUNDS rounds, each one pvbatch run then one brickwall-render
# run (interleaved, so load from other users of the machine falls on both).
# pvbatch renders once (first_frame_s: includes the texture upload), then
# PV_REPEATS times the same view, each timed inside pvbatch; brickwall-render
# renders an orbit of 360 frames (1 degree apart) stopped after
# PV_REPEATS+1: its first_frame_s is frame 0 (disk reads, uploads), its
# other frames the frame_s column of --stats (which includes writing the
# PNG; the log also gives the median without it).  frame_s_median is the
# median of all timed frames of all rounds, first_frame_s the median over
# rounds.  brickwall's PSNR is that of its frame 0, the same view.
#
# Environment:
#   PV_SIZES="256"          volume edges (e.g. "256 512")
#   PV_IMAGES="1024x1024"   image sizes WxH
#   PV_REPEATS=5            timed renders after the first
#   PV_ROUNDS=3             rounds (fresh processes) of both tools
#   PV_REF_STEP=1/16        brickwall-ref --step-fraction (0.25 is ~4x faster,
#                           the PSNR against it is then approximate)
#   PV_WORK=DIR             scratch (default: a new /tmp/bw_paraview.XXXXXX);
#                           stores, raws and references there are reused
#   PV_CELLS=1              also render ParaView with the voxels as cell
#                           data on [0,N] (row "paraview-cells"), see below
#   PV_OUT=FILE             CSV to write (default perf/results/paraview.csv)
#   BUILD=DIR               where the brickwall tools are (default build)
#   QUICK=1                 demo:32, 64x64, one round of one repeat, a 1/2
#                           reference step; CSV into $QUICK_DIR (default a new
#                           temporary directory): seconds, for
#                           tests/perf_quick.sh (still nothing without pvbatch)
#
# ParaView loads the raw as point data, spacing 1, origin 0.5 (brickwall's
# voxel i centre is at i+0.5), so its box is [0.5, N-0.5]: the outer half
# voxel of brickwall's box [0, N] is missing.  PV_CELLS=1 adds a run with
# the same voxels as cell data of an (N+1)^3-point grid at origin 0, whose box
# is brickwall's.
#
# Needs pvbatch and xvfb-run; without them prints why and exits 0 writing
# nothing (this is not part of make test).  Run from the repository root
# after make.
# deps: optional pvbatch xvfb-run -- Debian: apt-get install paraview xvfb
set -eu

cd "$(dirname "$0")/.."
B=${BUILD:-build}
SIZES=${PV_SIZES:-256}
IMAGES=${PV_IMAGES:-1024x1024}
REPEATS=${PV_REPEATS:-5}
ROUNDS=${PV_ROUNDS:-3}
REF_STEP=${PV_REF_STEP:-1/16}
CELLS=${PV_CELLS:-0}
OUT=${PV_OUT:-perf/results/paraview.csv}
if [ "${QUICK:-0}" = 1 ]; then
    SIZES=32 IMAGES=64x64 REPEATS=1 ROUNDS=1 REF_STEP=1/2 CELLS=0
    OUT=${QUICK_DIR:-$(mktemp -d /tmp/bw_paraview_quick_XXXXXX)}/paraview.csv
fi
CAM=orbit:azimuth=30,elevation=20,distance=1.5

for t in pvbatch xvfb-run; do
    if ! command -v "$t" >/dev/null 2>&1; then
        echo "paraview.sh: $t not found (Debian: apt-get install paraview" \
             "xvfb); skipping the ParaView comparison, nothing written"
        exit 0
    fi
done
for t in prep info ref render compare; do
    if [ ! -x "$B/brickwall-$t" ]; then
        echo "paraview.sh: $B/brickwall-$t missing: run make first" >&2
        exit 1
    fi
done
for v in "PV_REPEATS=$REPEATS" "PV_ROUNDS=$ROUNDS"; do
    case "${v#*=}" in ''|*[!0-9]*|0)
        echo "paraview.sh: $v must be a positive integer" >&2
        exit 1;;
    esac
done

WORK=${PV_WORK:-$(mktemp -d /tmp/bw_paraview.XXXXXX)}
mkdir -p "$WORK" "$(dirname "$OUT")"
echo "paraview.sh: scratch in $WORK"

# now: seconds since the epoch with nanoseconds.
now() { date +%s.%N; }
# median of the numbers on stdin, one a line.
median() {
    sort -g | awk '{v[NR] = $1} END {
        if (NR == 0) { print "nan"; exit }
        if (NR % 2) print v[(NR + 1) / 2];
        else printf "%.6f\n", (v[NR / 2] + v[NR / 2 + 1]) / 2 }'
}
# psnr A B: brickwall-compare's psnr of A against B.
psnr() {
    "$B/brickwall-compare" "$1" "$2" | sed -n 's/.* psnr=\([^ ]*\).*/\1/p'
}
# kv KEY LINE: the value of KEY=... in a "key=value ..." line.
kv() { printf '%s\n' "$2" | tr ' ' '\n' | sed -n "s/^$1=//p"; }
ratio() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.3f\n", a / b }'; }
# elapsed T0: seconds since now() returned T0.
elapsed() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }
# tool_row TOOL PNG: the CSV row of TOOL from its timings in $T.TOOL.* and
# the PSNR of PNG against the reference.
tool_row() {
    printf '%s,demo:%s,%sx%s,%s,%s,%s\n' "$1" "$N" "$W" "$H" \
        "$(median < "$T.$1.frames")" "$(median < "$T.$1.first")" \
        "$(psnr "$2" "$REFPNG")" >> "$ROWS"
}

# run_pv TOOL PNG [--cells]: one pvbatch run of the scene (uses N, RAW, W,
# H, T, TAG); appends its first-frame time to $T.TOOL.first and its timed
# frames to $T.TOOL.frames.
run_pv() {
    tool=$1 png=$2
    shift 2
    log=$WORK/${tool}_$TAG.log
    line=$(xvfb-run -a pvbatch perf/pv_render.py --raw "$RAW" --dims "$N" \
               --image "${W}x$H" --out "$png" --repeats "$REPEATS" "$@" \
               2>"$log" | grep '^pv_render:' || true)
    if [ -z "$line" ]; then
        echo "paraview.sh: pvbatch failed for $tool $TAG, see $log" >&2
        exit 1
    fi
    echo "paraview.sh: $TAG round $r $tool $line"
    kv first_frame_s "$line" >> "$T.$tool.first"
    kv times "$line" | tr , '\n' >> "$T.$tool.frames"
}

# run_bw: brickwall-render of the same scene: an orbit of 360 frames 1 degree
# apart stopped after REPEATS+1; frame 0 is the view ParaView renders.
run_bw() {
    rm -rf "$BW"
    "$B/brickwall-render" --store "$S" --wall "$WALL" --camera "$CAM" \
        --tf rainbow --out "$BW" --frames 360 --max-frames $((REPEATS + 1)) \
        --stats "$BW/stats.csv" --quiet
    sh tools/csvcol.sh "$BW/stats.csv" frame_s write_s > "$BW/times.csv"
    awk -F, 'NR == 1 { print $1 }' "$BW/times.csv" >> "$T.brickwall.first"
    awk -F, 'NR > 1 { print $1 }' "$BW/times.csv" >> "$T.brickwall.frames"
    awk -F, 'NR > 1 { print $1 - $2 }' "$BW/times.csv" \
        >> "$T.brickwall.nowrite"
    echo "paraview.sh: $TAG round $r brickwall frame_s:" \
         "$(awk -F, '{ printf " %s", $1 }' "$BW/times.csv")"
}

ROWS=$WORK/rows.csv
: > "$ROWS"
for N in $SIZES; do
    S=$WORK/demo$N
    RAW=$WORK/demo$N.raw
    if [ ! -f "$S/index.bwi" ]; then
        "$B/brickwall-prep" --synthetic "demo:$N" -o "$S" --force --quiet
    fi
    LEVELS=$("$B/brickwall-info" "$S" | awk '$1 == "levels" { print $2 }')
    L=$((LEVELS - 1))
    [ -f "$RAW" ] || "$B/brickwall-info" "$S" --export "$L" "$RAW" >/dev/null
    for IMG in $IMAGES; do
        W=${IMG%x*}
        H=${IMG#*x}
        TAG=demo${N}_${W}x${H}
        WALL=$WORK/wall_${W}x${H}.json
        printf '{"tiles":[1,1],"tile_px":[%s,%s],"mullion_px":[0,0]}\n' \
            "$W" "$H" > "$WALL"

        REF=$WORK/ref_${TAG}_$(echo "$REF_STEP" | tr / _)
        if [ ! -f "$REF/tile_c0_r0_00000.png" ]; then
            t0=$(now)
            "$B/brickwall-ref" --store "$S" --wall "$WALL" --camera "$CAM" \
                --tf rainbow --out "$REF" --png --step-fraction "$REF_STEP" \
                >/dev/null
            echo "paraview.sh: $TAG reference (step $REF_STEP) took" \
                 "$(elapsed "$t0") s"
        fi
        REFPNG=$REF/tile_c0_r0_00000.png

        # ROUNDS rounds of (ParaView, brickwall), interleaved so that load
        # from other users of the machine falls on both alike.
        T=$WORK/times_$TAG
        rm -f "$T".*
        PVPNG=$WORK/pv_$TAG.png
        PVCPNG=$WORK/pvcells_$TAG.png
        BW=$WORK/bw_$TAG
        r=1
        while [ "$r" -le "$ROUNDS" ]; do
            run_pv paraview "$PVPNG"
            [ "$CELLS" != 1 ] || run_pv paraview-cells "$PVCPNG" --cells
            run_bw
            r=$((r + 1))
        done
        BWPNG=$BW/tile_c0_r0_00000.png
        tool_row paraview "$PVPNG"
        [ "$CELLS" != 1 ] || tool_row paraview-cells "$PVCPNG"
        tool_row brickwall "$BWPNG"
        echo "paraview.sh: $TAG brickwall without the PNG write:" \
             "frame_s_median=$(median < "$T.brickwall.nowrite")"
        PV_MED=$(median < "$T.paraview.frames")
        PV_FIRST=$(median < "$T.paraview.first")
        BW_MED=$(median < "$T.brickwall.frames")
        BW_FIRST=$(median < "$T.brickwall.first")
        printf 'ratio,demo:%s,%sx%s,%s,%s,\n' "$N" "$W" "$H" \
            "$(ratio "$PV_MED" "$BW_MED")" "$(ratio "$PV_FIRST" "$BW_FIRST")" \
            >> "$ROWS"
        echo "paraview.sh: $TAG images: $PVPNG $BWPNG $REFPNG"
    done
done

{
    echo "tool,volume,image,frame_s_median,first_frame_s,psnr_vs_ref"
    cat "$ROWS"
} > "$OUT"
echo "paraview.sh: wrote $OUT"
cat "$OUT"
