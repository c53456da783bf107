#!/bin/sh
# perf/render.sh - one rank's renderer: frame and stage times, samples and
# samples/s, against the ceiling probe (perf/raymarch: hand-written AVX-512
# C over the same volume, rays and lattice) and, when pvbatch exists, against
# ParaView 5.11 (perf/paraview.sh).
# deps: optional pvbatch -- probed; without it the comparison is skipped
#
# Volumes RENDER_SIZES (default "256 512") of the 16-bit demo scene, images
# RENDER_IMAGES (default "512 1024": 0.26 and 1 MP, square), bricks
# RENDER_BRICKS (default "32 64 128"), device bricks buffer and image (image
# bricks only up to RENDER_IMAGE_MAX_PX, default 512: PoCL emulates images,
# 70-90 s a frame at 512^3 and 1024^2 under load).  Each
# run renders frames 1 and 2 of a 1-degree orbit (frame 0 is the warm-up:
# PoCL's first launch compiles) with early termination and empty-space
# skipping off, so the samples taken equal the probe's count for the same
# view (the bricks' owner boxes tile the volume box); values are medians of
# the two frames.  CSV: perf/results/render.csv.  RENDER_PARAVIEW=0 skips the
# ParaView comparison.  QUICK=1: a 64^3 volume, a 128x128 image, bricks
# 64 (the probe reads that store), buffers, no ParaView: seconds, CSV into
# $QUICK_DIR (default a new temporary directory, printed) --
# tests/perf_quick.sh runs it.
set -e
BUILD=${BUILD:-build}
if [ "${QUICK:-0}" = 1 ]; then
  SIZES=64; IMAGES=128; BRICKS=64; MODES=buffer; RENDER_PARAVIEW=0
  WORK=$(mktemp -d /tmp/bw_render_quick_XXXXXX); trap 'rm -rf "$WORK"' EXIT
  outdir=${QUICK_DIR:-$(mktemp -d /tmp/bw_render_quick_out_XXXXXX)}
else
  SIZES=${RENDER_SIZES:-256 512}
  IMAGES=${RENDER_IMAGES:-512 1024}
  BRICKS=${RENDER_BRICKS:-32 64 128}
  MODES=${RENDER_MODES:-buffer image}
  IMGMAX=${RENDER_IMAGE_MAX_PX:-512}
  WORK=${RENDER_WORK:-/tmp/brickwall-perf-render}
  outdir=perf/results
fi
mkdir -p "$WORK" "$outdir"
out=$outdir/render.csv
make -s "$BUILD/perf/raymarch" BUILD="$BUILD" >/dev/null
CAM=orbit:azimuth=30,elevation=20
echo "volume,image_px,brick,device_bricks,frame_s,cull_s,fetch_s,upload_s,kernel_s,write_s,samples,kernel_samples_per_s,probe_samples_per_s,kernel_vs_probe" | tee "$out"
med2() { awk -v a="$1" -v b="$2" 'BEGIN {printf "%.6f", (a + b) / 2}'; }
for n in $SIZES; do
  for b in $BRICKS; do
    [ -f "$WORK/demo${n}_b$b/index.bwi" ] || "$BUILD/brickwall-prep" --synthetic demo:$n --brick $b -o "$WORK/demo${n}_b$b" --force --quiet >/dev/null
  done
  for px in $IMAGES; do
    echo "{\"tiles\": [1, 1], \"tile_px\": [$px, $px], \"mullion_px\": [0, 0]}" > "$WORK/wall$px.json"
    set -- $(for f in 1 2; do "$BUILD/perf/raymarch" --store "$WORK/demo${n}_b64" --wall "$WORK/wall$px.json" \
      --camera $CAM --tf rainbow --frame $f --frames 360 --repeat 2 | awk '{print $2, $6}'; done)
    samples=$(( ($1 + $3) / 2 )); probe=$(med2 "$2" "$4")
    for b in $BRICKS; do
      for mode in $MODES; do
        [ "$mode" = image ] && [ "$px" -gt "${IMGMAX:-$px}" ] && continue
        st="$WORK/stats.csv"
        "$BUILD/brickwall-render" --store "$WORK/demo${n}_b$b" --wall "$WORK/wall$px.json" --camera $CAM \
          --tf rainbow --frames 360 --max-frames 3 --ert 1 --no-empty-skip --device-bricks $mode \
          --out "$WORK/out" --stats "$st" --quiet >/dev/null
        sh tools/csvcol.sh "$st" frame_s cull_s fetch_s upload_s kernel_s write_s |
        awk -F, -v n=$n -v px=$px -v b=$b -v m=$mode -v s=$samples -v p=$probe 'NR > 1 {
            fr += $1; cu += $2; fe += $3; up += $4; k += $5; w += $6; c++ }
          END { fr /= c; cu /= c; fe /= c; up /= c; k /= c; w /= c;
            printf "%d^3,%dx%d,%d,%s,%.4f,%.5f,%.5f,%.5f,%.4f,%.4f,%d,%.0f,%.0f,%.3f\n",
              n, px, px, b, m, fr, cu, fe, up, k, w, s, s / k, p, (s / k) / p }' | tee -a "$out"
        rm -rf "$WORK/out"
      done
    done
  done
done
if [ "${QUICK:-0}" = 1 ]; then
  echo "render.sh: quick run, CSV in $out"
elif [ "${RENDER_PARAVIEW:-1}" = 0 ]; then
  echo "perf/render.sh: RENDER_PARAVIEW=0: skipping the ParaView comparison"
elif command -v pvbatch >/dev/null 2>&1 && [ -f perf/paraview.sh ]; then
  sh perf/paraview.sh
else
  echo "perf/render.sh: pvbatch or perf/paraview.sh missing; skipping the ParaView comparison (apt-get install paraview xvfb)"
fi
