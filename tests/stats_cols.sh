#!/bin/sh
# tests/stats_cols.sh - tools/csvcol.sh reads CSV columns by name: order as
# asked, old and new stats layouts alike, a missing column or file fails with
# one line naming both; and every column the scripts ask for is in the
# header brickwall-render writes.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_stats_cols_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
C="sh tools/csvcol.sh"

printf 'frame,rank,tiles,frame_s\n0,0,2,0.500000\n0,1,0,0.250000\n1,0,2,0.125000\n' > "$T/a.csv"
got=$($C "$T/a.csv" frame_s rank frame_s); rc=$?
want=$(printf '0.500000,0,0.500000\n0.250000,1,0.250000\n0.125000,0,0.125000')
[ $rc -eq 0 ] && [ "$got" = "$want" ] && ok "named columns in the order asked, repeats allowed" \
  || bad "columns: rc=$rc got '$got'"

# a column moved (pass inserted, columns appended): the same values by name
printf 'frame,rank,pass,tiles,extra,frame_s,more\n0,0,0,2,9,0.500000,7\n0,1,0,0,9,0.250000,7\n1,0,0,2,9,0.125000,7\n' > "$T/b.csv"
[ "$($C "$T/b.csv" rank frame_s)" = "$($C "$T/a.csv" rank frame_s)" ] && ok "same values after columns move" \
  || bad "moved columns: '$($C "$T/b.csv" rank frame_s)'"

# CRLF line ends and a header-only file
printf 'a,b\r\n1,2\r\n' > "$T/crlf.csv"
[ "$($C "$T/crlf.csv" b a)" = "2,1" ] && ok "CRLF line ends" || bad "CRLF: '$($C "$T/crlf.csv" b a)'"
printf 'a,b\n' > "$T/head.csv"
got=$($C "$T/head.csv" a); rc=$?
[ $rc -eq 0 ] && [ -z "$got" ] && ok "header only: no rows, success" || bad "header only: rc=$rc '$got'"

expect_fail() {  # name want_rc substring args...
  name=$1; wrc=$2; sub=$3; shift 3
  out=$($C "$@" 2>"$T/err"); rc=$?
  n=$(grep -c . "$T/err")
  if [ $rc -eq "$wrc" ] && [ -z "$out" ] && [ "$n" -eq 1 ] && grep -q -- "$sub" "$T/err"; then
    ok "$name: $(cat "$T/err")"
  else
    bad "$name: rc=$rc, stdout '$out', stderr '$(cat "$T/err")'"
  fi
}
expect_fail "missing column" 1 "$T/a.csv: no column \"kernel_s\"" "$T/a.csv" frame kernel_s
expect_fail "prefix of a name is not a name" 1 "no column \"frame_\"" "$T/a.csv" frame_
expect_fail "missing file" 1 "$T/nope.csv: cannot read" "$T/nope.csv" frame
: > "$T/empty.csv"
expect_fail "empty file" 1 "$T/empty.csv: empty file" "$T/empty.csv" frame
expect_fail "no column named" 2 "usage" "$T/a.csv"
expect_fail "not a column name" 2 "bad column name" "$T/a.csv" 'frame,rank'

# Every name the scripts ask csvcol.sh for is a column the renderer writes.
names=$(sed -n 's/.*tools\/csvcol\.sh "[^"]*" \([a-z0-9_ ]*\).*/\1/p' \
          perf/*.sh tools/gpu_check.sh tests/*.sh | tr -s ' ' '\n' | grep . | sort -u | tr '\n' ' ')
[ -n "$names" ] && ok "scripts read by name: $names" || bad "no csvcol.sh calls found in the scripts"
if [ -x "$BUILD/brickwall-render" ] && [ -x "$BUILD/brickwall-prep" ]; then
  "$BUILD/brickwall-prep" --synthetic demo:32 --brick 16 -o "$T/s" --quiet >/dev/null 2>&1
  if "$BUILD/brickwall-render" --store "$T/s" --wall tests/data/wall_small.json --tf rainbow \
       --frames 2 --out "$T/out" --stats "$T/st.csv" --quiet >/dev/null 2>"$T/render.err"; then
    got=$($C "$T/st.csv" $names 2>&1 | wc -l)
    [ "$got" -eq 2 ] && ok "brickwall-render's header has every one (2 rows)" \
      || bad "brickwall-render's stats: $($C "$T/st.csv" $names 2>&1 | head -1)"
  else
    bad "render for the stats file: $(head -1 "$T/render.err")"
  fi
else
  skipped="the renderer's header: $BUILD/brickwall-render not built"
fi

report stats_cols || exit 1
# run.sh's convention: exit 77, the reason on the last line
[ -z "${skipped:-}" ] || { echo "SKIP $skipped"; exit 77; }
