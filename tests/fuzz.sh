#!/bin/sh
# tests/fuzz.sh - the parsers' fuzzers (tests/fuzz/fuzz_*.c, built by `make
# test` into $BUILD/fuzz; this script builds nothing).
#
#   sh tests/fuzz.sh           (make test) replays every regression input
#                              tests/fuzz/regress/<target>/* once, then runs
#                              each target for 3 s from its seeds
#   sh tests/fuzz.sh --long    (make fuzz) runs each target of FUZZ_TARGETS
#                              for FUZZ_S seconds, FUZZ_JOBS at a time, on
#                              the corpus $FUZZ_DIR/corpus/<target> (the
#                              seeds copied in, so the repository's stay
#                              clean; it grows from run to run)
#
# Every run: -max_len for the format, -timeout=10, -rss_limit_mb=2048,
# -detect_leaks=1; crashing inputs go to $FUZZ_DIR/artifacts/.  Any crash,
# leak, timeout, sanitizer report or failed harness check fails the script.
# Prints one line per target: executions, coverage (cov, ft of libFuzzer's
# last line) and the result.  A new crash: fix it, then keep the input as
# tests/fuzz/regress/<target>/<name> (the replay runs it from then on).
FUZZ_DIR=${FUZZ_DIR:-${BUILD:-build}/fuzz}
MODE=short
[ "${1:-}" = --long ] && MODE=long
ALL="nrrd nifti raw tiff store tf wall camera path control"
TARGETS=${FUZZ_TARGETS:-$ALL}
[ "$MODE" = short ] && TARGETS=$ALL
SECS=${FUZZ_S:-600}
[ "$MODE" = short ] && SECS=3
JOBS=${FUZZ_JOBS:-1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}

# max_len TARGET: the largest input worth trying for the format.
max_len() {
  case $1 in
    nifti|raw) echo 2048 ;;
    tiff|store|path) echo 8192 ;;
    *) echo 4096 ;;
  esac
}

for t in $TARGETS; do
  if [ ! -x "$FUZZ_DIR/fuzz_$t" ]; then
    echo "FAIL $FUZZ_DIR/fuzz_$t missing (make test builds it)"
    exit 1
  fi
done
W=$(mktemp -d /tmp/bw_fuzz_XXXXXX) || exit 1
trap 'rm -rf "$W"' EXIT
trap 'exit 1' INT TERM
mkdir -p "$FUZZ_DIR/artifacts"
fail=0

# ---- the regression inputs: every one must run clean ----
if [ "$MODE" = short ]; then
  for t in $ALL; do
    d=tests/fuzz/regress/$t
    [ -d "$d" ] || continue
    n=$(find "$d" -type f | wc -l)
    [ "$n" -gt 0 ] || continue
    if "$FUZZ_DIR/fuzz_$t" -rss_limit_mb=2048 -timeout=10 -detect_leaks=1 \
         "$d"/* > "$W/replay_$t.log" 2>&1; then
      echo "PASS replay $t ($n inputs)"
    else
      echo "FAIL replay $t ($n inputs):"
      grep -E 'ERROR|runtime error|FUZZ CHECK|Running:' "$W/replay_$t.log" | tail -n 8 | sed 's/^/    | /'
      fail=1
    fi
  done
fi

# run_one TARGET: one fuzzing run; its log in $W/TARGET.log, status in
# $W/TARGET.rc.
run_one() {
  t=$1
  if [ "$MODE" = long ]; then
    corpus=$FUZZ_DIR/corpus/$t
    mkdir -p "$corpus"
    cp -n tests/fuzz/seeds/$t/* "$corpus"/ 2>/dev/null
    set -- "$corpus"
  else
    mkdir -p "$W/new_$t"
    set -- "$W/new_$t" "tests/fuzz/seeds/$t"
  fi
  "$FUZZ_DIR/fuzz_$t" -max_len="$(max_len "$t")" -timeout=10 \
    -rss_limit_mb=2048 -detect_leaks=1 -max_total_time="$SECS" \
    -print_final_stats=1 -artifact_prefix="$FUZZ_DIR/artifacts/$t-" \
    "$@" > "$W/$t.log" 2>&1
  echo $? > "$W/$t.rc"
}

# report TARGET: the line for one finished run; sets fail.
report() {
  t=$1
  rc=$(cat "$W/$t.rc")
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$W/$t.log" | tail -n 1)
  last=$(grep -E '^#[0-9]+.*cov: ' "$W/$t.log" | tail -n 1)
  cov=$(printf '%s' "$last" | sed -n 's/.* cov: \([0-9]*\).*/\1/p')
  ft=$(printf '%s' "$last" | sed -n 's/.* ft: \([0-9]*\).*/\1/p')
  if [ "$rc" -eq 0 ]; then
    printf 'PASS fuzz %-8s %10s execs in %ss, cov %s, ft %s\n' "$t" "${execs:-?}" "$SECS" "${cov:-?}" "${ft:-?}"
  else
    printf 'FAIL fuzz %-8s exit %s after %s execs, cov %s:\n' "$t" "$rc" "${execs:-?}" "${cov:-?}"
    grep -E 'ERROR|runtime error|FUZZ CHECK|Test unit written|SUMMARY' "$W/$t.log" | head -n 8 | sed 's/^/    | /'
    [ "$MODE" = long ] && cp "$W/$t.log" "$FUZZ_DIR/artifacts/$t.log"
    fail=1
  fi
}

set -- $TARGETS
while [ $# -gt 0 ]; do
  batch=""
  while [ $# -gt 0 ] && [ "$(printf '%s\n' $batch | grep -c .)" -lt "$JOBS" ]; do
    batch="$batch $1"
    shift
  done
  for t in $batch; do run_one "$t" & done
  wait
  for t in $batch; do report "$t"; done
done
exit $fail
