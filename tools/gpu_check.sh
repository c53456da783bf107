#!/bin/sh
# tools/gpu_check.sh - the short check to run on a machine with a GPU (the
# device tool lends one to some sessions): the OpenCL image path on real
# hardware.  Builds, lists the devices, runs the OpenCL unit tests on the
# GPU (BRICKWALL_DEVICE picks it), then renders one scene with image bricks
# and with buffer bricks on the GPU and with buffers on PoCL, and compares
# them.  Prints PASS/FAIL lines and the compare numbers; exits non-zero on a
# failure.  Usage: sh tools/gpu_check.sh [GPU_DEVICE_INDEX]
set -u
dev=${1:-}
make -s all >/dev/null || { echo "FAIL build"; exit 1; }
clinfo -l 2>/dev/null || true
if [ -z "$dev" ]; then
  # the first non-CPU device in brickwall's order (platforms, then devices)
  dev=$(clinfo 2>/dev/null | awk '/Device Type/ {n++; if ($0 !~ /CPU/) {print n - 1; exit}}')
fi
[ -n "$dev" ] || { echo "FAIL no GPU device found"; exit 1; }
echo "GPU device index: $dev"
T=$(mktemp -d /tmp/bw_gpu_XXXXXX)
fail=0
BRICKWALL_DEVICE=$dev build/tests/test_cl > "$T/cl.log" 2>&1 && echo "PASS test_cl on device $dev" || { echo "FAIL test_cl on device $dev"; tail -20 "$T/cl.log"; fail=1; }
BRICKWALL_DEVICE=$dev build/tests/test_render > "$T/render.log" 2>&1 && echo "PASS test_render on device $dev" || { echo "FAIL test_render on device $dev"; tail -20 "$T/render.log"; fail=1; }
build/brickwall-prep --synthetic demo:128 --brick 32 -o "$T/s" --quiet >/dev/null
R="build/brickwall-render --store $T/s --wall 2x2 --camera orbit:azimuth=30,elevation=20 --tf rainbow --exr --quiet --stats"
$R "$T/img.csv" --device "$dev" --device-bricks image --out "$T/img" || fail=1
$R "$T/buf.csv" --device "$dev" --device-bricks buffer --out "$T/buf" || fail=1
BRICKWALL_DEVICE= $R "$T/cpu.csv" --device-bricks buffer --out "$T/cpu" || fail=1
rm -f "$T"/img/*.png "$T"/buf/*.png "$T"/cpu/*.png
echo "GPU image vs GPU buffer:"; build/brickwall-compare "$T/img" "$T/buf" | tail -1
echo "GPU buffer vs PoCL buffer:"; build/brickwall-compare "$T/buf" "$T/cpu" | tail -1
build/brickwall-compare "$T/img" "$T/buf" --max-abs 4e-3 >/dev/null && echo "PASS image vs buffer within 4e-3" || { echo "FAIL image vs buffer"; fail=1; }
echo "frame seconds (image, buffer, PoCL):"; for f in img buf cpu; do sh tools/csvcol.sh "$T/$f.csv" frame_s | awk 'NR == 1'; done
rm -rf "$T"
exit $fail
