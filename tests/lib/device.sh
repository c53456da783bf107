# tests/lib/device.sh - sourced by the test scripts that need an OpenCL
# device (". tests/lib/device.sh").
#
# need_device NAME STORE: renders one 8x8 tile of STORE with
# $BUILD/brickwall-render.  When that fails for want of an OpenCL platform
# or device, the script stops: exit 1 with a message saying so, or, when
# BRICKWALL_NO_DEVICE=1 says the machine has none, exit 77 (tests/run.sh's
# skip, a failure under CI) with the reason on the last line.  Any other
# outcome returns, and the script's own checks judge the renderer.
need_device() {
  nd_dir=$(mktemp -d /tmp/bw_need_device_XXXXXX) || return 0
  printf '{"tiles": [1, 1], "tile_px": [8, 8], "mullion_px": [0, 0]}\n' > "$nd_dir/wall.json"
  "$BUILD/brickwall-render" --store "$2" --wall "$nd_dir/wall.json" --frames 1 \
    --out "$nd_dir/out" --quiet > /dev/null 2> "$nd_dir/err"
  nd_rc=$?
  nd_msg=$(grep -m 1 'no OpenCL' "$nd_dir/err")
  rm -rf "$nd_dir"
  if [ "$nd_rc" -eq 0 ] || [ -z "$nd_msg" ]; then
    return 0
  fi
  if [ "${BRICKWALL_NO_DEVICE:-}" = 1 ]; then
    echo "$1: $nd_msg"
    echo "SKIP: BRICKWALL_NO_DEVICE=1, no OpenCL device"
    exit 77
  fi
  echo "FAIL $1: $nd_msg (make installs pocl-opencl-icd; BRICKWALL_NO_DEVICE=1 where there is no device skips)"
  exit 1
}
