#!/bin/sh
# tests/run.sh - runs the whole suite: every cmocka binary in $BUILD/tests,
# then (unless UNIT_ONLY=1) every tests/*.sh script against the tools in
# $BUILD.  Prints one line per test program and a closing
# "N passed, N failed, N skipped" line; exits non-zero when anything failed.
#
# One skip convention: a program that cannot run here (no OpenCL device,
# say) exits 77 and prints why as its last line.  A cmocka binary that exits
# 0 but skipped some of its tests (cmocka's "[  SKIPPED ]" lines) is a skip
# too.  A skip is printed as "SKIP name (why)".  Under CI (CI set) a skip
# is a failure unless the test is named in BRICKWALL_ALLOW_SKIP (names as
# printed, separated by spaces or commas: BRICKWALL_ALLOW_SKIP="test_cl mpi").
BUILD=${BUILD:-build}
export BUILD
pass=0
fail=0
nskip=0
failed=""
skipped=""
# PoCL: one compiler cache per run; keep ranks from oversubscribing cores.
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-/tmp/brickwall-pocl-cache}
if [ -n "$SANITIZE" ]; then
  export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1}
  export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
fi
# allowed_skip NAME: true when BRICKWALL_ALLOW_SKIP names NAME.
allowed_skip() {
  for a in $(printf '%s' "${BRICKWALL_ALLOW_SKIP:-}" | tr ',' ' '); do
    [ "$a" = "$1" ] && return 0
  done
  return 1
}
# run_one NAME CMD...: runs CMD with its output in the log; one line.
run_one() {
  name=$1; shift
  start=$(date +%s)
  log=$BUILD/test-logs/$name.log
  mkdir -p "$BUILD/test-logs"
  "$@" > "$log" 2>&1
  rc=$?
  why=""
  if [ $rc -eq 0 ] && grep -q '^\[  SKIPPED \] [0-9][0-9]* test(s), listed below' "$log"; then
    rc=77
    why="cmocka skipped:$(sed -n 's/^\[  SKIPPED \] \([A-Za-z0-9_]*\)$/ \1/p' "$log" | sort -u | tr -d '\n')"
  elif [ $rc -eq 77 ]; then
    why=$(grep . "$log" | tail -n 1 | cut -c1-120)
  fi
  if [ $rc -eq 0 ]; then
    pass=$((pass + 1)); status=PASS
  elif [ $rc -eq 77 ] && { [ -z "${CI:-}" ] || allowed_skip "$name"; }; then
    nskip=$((nskip + 1)); status=SKIP; skipped="$skipped $name"
  else
    fail=$((fail + 1)); status=FAIL; failed="$failed $name"
    [ $rc -eq 77 ] && why="skipped under CI, and BRICKWALL_ALLOW_SKIP does not name it: $why"
  fi
  if [ -n "$why" ]; then
    printf '%-4s %-28s %4ss  (%s)  (%s)\n' "$status" "$name" "$(( $(date +%s) - start ))" "$why" "$log"
  else
    printf '%-4s %-28s %4ss  (%s)\n' "$status" "$name" "$(( $(date +%s) - start ))" "$log"
  fi
  if [ "$status" = FAIL ]; then tail -n 30 "$log" | sed 's/^/    | /'; fi
}
for t in "$BUILD"/tests/test_*; do
  [ -x "$t" ] || continue
  case "$t" in *.d|*.o) continue;; esac
  run_one "$(basename "$t")" "$t"
done
if [ "${UNIT_ONLY:-0}" != 1 ]; then
  for s in tests/*.sh; do
    [ "$s" = tests/run.sh ] && continue
    [ -f "$s" ] || continue
    run_one "$(basename "$s" .sh)" sh "$s"
  done
fi
echo "brickwall tests: $pass passed, $fail failed, $nskip skipped"
[ -n "$skipped" ] && echo "SKIPPED:$skipped"
[ -n "$failed" ] && echo "failed:$failed"
[ "$fail" -eq 0 ]
