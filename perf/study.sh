#!/bin/sh
# perf/study.sh - speed against accuracy: for each method and setting the
# renderer offers, the warm frame time and the error against the float64
# reference (brickwall-ref over the same stored level), on three scenes.
#
# Scenes (STUDY_SCENES, default "demo ml mri"): demo = the demo scene
# 256^3 (16-bit, TF rainbow), ml = Marschner-Lobb 128^3 (rainbow), mri = the
# real MRI /usr/share/mricron/templates/ch2better.nii.gz (301x370x316,
# 8-bit, ct-bone); one 512x512 tile (STUDY_PX), orbit azimuth 30, elevation
# 20, distance 1.5.  Methods (the CSV's method, parameter):
#   post    post-classification, --sampling 0.25 0.5 1 2 4 8 (lod 0)
#   pre     pre-integrated classification (--classify pre), same rates,
#           when brickwall-render --help offers --classify
#   ert     early termination --ert 0.9 0.99 0.998 default 1 (sampling 1,
#           lod 0; "default" is 1 - q/2 for EXR output: 0.99976)
#   lod     --lod-error 0 0.5 1 2 4 8 (sampling 1)
#   bricks  --device-bricks buffer, image (sampling 1, lod 0)
#   jitter  off, on (post, sampling 1, lod 0), when --jitter exists; with
#           --classify also jitter-pre
# Every other setting is the default (ert default, empty skipping on).
# A configuration met twice (post s=1 = ert default = lod 0 = bricks
# buffer = jitter off) is rendered once.
#
# Timing: each run renders frames 0-3 of a 36000-frame orbit (0.01 degree
# apart: the same view); frame 0 is the warm-up (kernel build, uploads),
# frames 1-3 are timed.  The whole list of a scene is run STUDY_ROUNDS
# times (default 2; rounds interleave, so load from other users of the
# machine falls on every method alike): frame_s is the median of the
# warm_frames (3 a round) frame_s, render_s the median of their frame_s -
# write_s (the 512^2 PNG and EXR writes are the same for every method and,
# on this machine, 30-60% of a fast frame).  Accuracy:
# frame 0's EXR (half float, so about 80 dB is the ceiling) against the
# reference, by brickwall-compare.  The reference steps s0 * 1/8 on demo and
# ml, s0 * 1/16 on mri (STUDY_REF_STEP sets one step for all; the error
# falls as step^2): STUDY_REFCHECK=1 also renders 1/8 and 1/16 of each
# scene and writes perf/results/study_refcheck.csv, the PSNR of 1/8
# against 1/16 (measured once: demo 98 dB, ml 84, mri 65 -- below the best
# methods' 62-64 dB there, hence 1/16 for the MRI; see perf/RESULTS.md).
# When pvbatch exists, perf/paraview.sh renders the demo scene at the same
# size and view into perf/results/study_paraview.csv (STUDY_PARAVIEW=0
# skips it); perf/plot.py puts its point on the demo chart.
#
# CSV perf/results/study.csv: scene,method,parameter,frame_s,psnr_vs_ref,
# rmse,max_abs,render_s,bricks_drawn,warm_frames,load_avg,image,ref_step,
# machine (load_avg: the median of the 1-minute load average, from
# /proc/loadavg, when the runs started: other users of the machine).
# QUICK=1: demo 32^3, a 64x64 tile, post s=1 and 2, ert 1, lod 2, a 1/2
# reference step; CSV into $QUICK_DIR (default: a new temporary directory,
# printed), no ParaView (tests/perf_quick.sh runs it so the script does not
# rot).
# deps: optional pvbatch -- probed; perf/paraview.sh says what it needs
set -e
BUILD=${BUILD:-build}
QUICK=${QUICK:-0}
MRI=/usr/share/mricron/templates/ch2better.nii.gz
CAM=orbit:azimuth=30,elevation=20,distance=1.5
if [ "$QUICK" = 1 ]; then
  SCENES=demo; PX=64; STUDY_REF_STEP=1/2; REFCHECK=0; PV=0; ROUNDS=1
  WORK=$(mktemp -d /tmp/bw_study_quick_XXXXXX)
  if [ -n "${QUICK_DIR:-}" ]; then trap 'rm -rf "$WORK"' EXIT; mkdir -p "$QUICK_DIR"; fi
  out=${QUICK_DIR:-$WORK}/study.csv
else
  SCENES=${STUDY_SCENES:-demo ml mri}; PX=${STUDY_PX:-512}
  REFCHECK=${STUDY_REFCHECK:-0}; PV=${STUDY_PARAVIEW:-1}; ROUNDS=${STUDY_ROUNDS:-2}
  WORK=${STUDY_WORK:-/tmp/brickwall-perf-study}
  mkdir -p perf/results
  out=perf/results/study.csv
fi
for t in prep ref render compare; do
  [ -x "$BUILD/brickwall-$t" ] || { echo "study.sh: $BUILD/brickwall-$t missing: run make first" >&2; exit 1; }
done
mkdir -p "$WORK"
rm -rf "$WORK/runs"; mkdir -p "$WORK/runs"
MACHINE=$(sh tools/machine.sh)
has_opt() { "$BUILD/brickwall-render" --help 2>&1 | grep -q -- "$1"; }
HAS_PRE=0; has_opt '--classify' && HAS_PRE=1
HAS_JITTER=0; has_opt '--jitter' && HAS_JITTER=1
echo "{\"tiles\": [1, 1], \"tile_px\": [$PX, $PX], \"mullion_px\": [0, 0]}" > "$WORK/wall$PX.json"
WALL=$WORK/wall$PX.json

# scene NAME: sets SRC (prep input), TF and REF_STEP
scene() {
  case $1 in
    demo) if [ "$QUICK" = 1 ]; then SRC="--synthetic demo:32"; else SRC="--synthetic demo:256"; fi
          TF=rainbow; REF_STEP=1/8;;
    ml) SRC="--synthetic marschner-lobb:128"; TF=rainbow; REF_STEP=1/8;;
    mri) SRC=$MRI; TF=ct-bone; REF_STEP=1/16
         [ -f "$MRI" ] || { echo "study.sh: $MRI missing (Debian: apt-get install mricron-data)" >&2; exit 1; };;
    *) echo "study.sh: unknown scene '$1' (demo, ml, mri)" >&2; exit 1;;
  esac
  REF_STEP=${STUDY_REF_STEP:-$REF_STEP}
}
median() { sort -g | awk '{v[NR] = $1} END {if (NR == 0) print "nan"; else if (NR % 2) print v[(NR + 1) / 2]; else printf "%.6f\n", (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
# reference STEP: the reference of the current scene at STEP into $REF_DIR
reference() {
  REF_DIR=$WORK/ref_${sc}_${PX}_$(echo "$1" | tr / _)
  if [ ! -f "$REF_DIR/tile_c0_r0_00000.exr" ]; then
    rm -rf "$REF_DIR.tmp"
    t0=$(date +%s)
    "$BUILD/brickwall-ref" --store "$STORE" --wall "$WALL" --camera "$CAM" --tf $TF \
      --out "$REF_DIR.tmp" --step-fraction "$1" > /dev/null
    mv "$REF_DIR.tmp" "$REF_DIR"
    echo "study.sh: $sc reference at step $1 took $(( $(date +%s) - t0 )) s" >&2
  fi
}
# compare A B: "psnr rmse max_abs" of image B against A
compare() {
  "$BUILD/brickwall-compare" "$1" "$2" | head -n 1 |
    sed -n 's/.* rmse=\([^ ]*\) psnr=\([^ ]*\) max_abs=\([^ ]*\).*/\2 \1 \3/p'
}
# row METHOD PARAM ARGS...: in each round renders (unless an identical
# configuration of this scene was rendered in this round already) and keeps
# the warm frames' times; in the last round appends the CSV row
row() {
  method=$1; param=$2; shift 2
  key=$(printf '%s' "$sc $*" | tr -c 'A-Za-z0-9.' _)
  o=$WORK/runs/$key
  if [ "$(cat "$o.round" 2> /dev/null)" != "$round" ]; then
    rm -rf "$o"
    cut -d' ' -f1 /proc/loadavg >> "$o.load"
    "$BUILD/brickwall-render" --store "$STORE" --wall "$WALL" --camera "$CAM" --tf $TF \
      --frames 36000 --max-frames 4 --exr --out "$o" --stats "$o.csv" --quiet "$@" > /dev/null
    sh tools/csvcol.sh "$o.csv" frame frame_s write_s | awk -F, '$1 > 0 {print $2, $2 - $3}' >> "$o.times"
    if [ ! -f "$o.res" ]; then
      bd=$(sh tools/csvcol.sh "$o.csv" frame bricks_drawn | awk -F, '$1 == 0 {print $2}')
      set -- $(compare "$REF_DIR/tile_c0_r0_00000.exr" "$o/tile_c0_r0_00000.exr")
      [ $# -eq 3 ] || { echo "study.sh: $sc $method $param: brickwall-compare gave no numbers" >&2; exit 1; }
      echo "$1 $2 $3 $bd" > "$o.res"
    fi
    echo "$round" > "$o.round"
    rm -rf "$o" "$o.csv"
  fi
  [ "$round" = "$ROUNDS" ] || return 0
  fs=$(cut -d' ' -f1 "$o.times" | median); rs=$(cut -d' ' -f2 "$o.times" | median)
  nf=$(wc -l < "$o.times"); la=$(median < "$o.load")
  set -- $(cat "$o.res")
  echo "$sc,$method,$param,$fs,$1,$2,$3,$rs,$4,$nf,$la,${PX}x$PX,$REF_STEP,$MACHINE" | tee -a "$out"
}
# series: every configuration of the current scene, once
series() {
  if [ "$QUICK" = 1 ]; then
    row post 1 --sampling 1 --lod-error 0
    row post 2 --sampling 2 --lod-error 0
    row ert 1 --sampling 1 --lod-error 0 --ert 1
    row lod 2 --sampling 1 --lod-error 2
    return 0
  fi
  for s in 0.25 0.5 1 2 4 8; do row post $s --sampling $s --lod-error 0; done
  if [ "$HAS_PRE" = 1 ]; then
    for s in 0.25 0.5 1 2 4 8; do row pre $s --sampling $s --lod-error 0 --classify pre; done
  fi
  for e in 0.9 0.99 0.998 default 1; do
    if [ $e = default ]; then row ert default --sampling 1 --lod-error 0
    else row ert $e --sampling 1 --lod-error 0 --ert $e; fi
  done
  for T in 0 0.5 1 2 4 8; do
    if [ $T = 0 ]; then row lod 0 --sampling 1 --lod-error 0
    else row lod $T --sampling 1 --lod-error $T; fi
  done
  row bricks buffer --sampling 1 --lod-error 0
  row bricks image --sampling 1 --lod-error 0 --device-bricks image
  if [ "$HAS_JITTER" = 1 ]; then
    row jitter off --sampling 1 --lod-error 0
    row jitter on --sampling 1 --lod-error 0 --jitter
    if [ "$HAS_PRE" = 1 ]; then
      row jitter-pre off --sampling 1 --lod-error 0 --classify pre
      row jitter-pre on --sampling 1 --lod-error 0 --classify pre --jitter
    fi
  fi
}

echo "scene,method,parameter,frame_s,psnr_vs_ref,rmse,max_abs,render_s,bricks_drawn,warm_frames,load_avg,image,ref_step,machine" > "$out"
[ "$REFCHECK" = 1 ] && echo "scene,psnr_step_vs_1_16,rmse,max_abs,step,machine" > perf/results/study_refcheck.csv
for sc in $SCENES; do
  scene "$sc"
  STORE=$WORK/store_$sc; [ "$QUICK" = 1 ] && STORE=${STORE}_quick
  [ -f "$STORE/index.bwi" ] || "$BUILD/brickwall-prep" $SRC -o "$STORE" --force --quiet > /dev/null
  if [ "$REFCHECK" = 1 ]; then
    reference 1/16; fine=$REF_DIR
    reference 1/8
    set -- $(compare "$fine/tile_c0_r0_00000.exr" "$REF_DIR/tile_c0_r0_00000.exr")
    echo "$sc,$1,$2,$3,1/8,$MACHINE" | tee -a perf/results/study_refcheck.csv
  fi
  reference "$REF_STEP"
  round=1
  while [ $round -le "$ROUNDS" ]; do series; round=$((round + 1)); done
done

if [ "$PV" = 1 ] && command -v pvbatch > /dev/null 2>&1; then
  case " $SCENES " in *" demo "*)
    PV_SIZES=256 PV_IMAGES=${PX}x$PX PV_REF_STEP=$REF_STEP PV_WORK=$WORK/paraview \
      PV_OUT=perf/results/study_paraview.csv sh perf/paraview.sh ;;
  esac
elif [ "$PV" = 1 ]; then
  echo "study.sh: pvbatch not found; no ParaView point (Debian: apt-get install paraview xvfb)"
fi
[ "$QUICK" = 1 ] && echo "study.sh: quick run, CSV in $out"
exit 0
