#!/bin/sh
# tests/http.sh - the control room (--http) driven by a urllib client
# (tests/lib/httpclient.py): on 1 rank with --http alone, and on 3 ranks
# with --http beside --control tcp (TCP-only MPI transport).  Each session:
# the page and its editor's elements, /api/info, stats with a row per rank,
# an orbit (200 {"ok":true}) seen on the event stream, refused commands
# (400 with the console's error naming the field, a body over 16 MiB, a
# two-line body), another Origin (403), 404/405, 19 malformed raw requests
# (paths outside the API, other methods, record and snapshot paths leaving
# --out, NUL and non-UTF-8 bytes, NaN and infinite numbers, garbage request
# lines, no Host, a 64 KiB header, a bad Content-Length) each answered 4xx
# with no file written outside --out and serving going on, a record from
# the control room landing in --out, the console's own answers
# beside HTTP ones (pipelined stats lines each answered in place), the
# preview (1024x772 PNG equal to the box-filtered tiles of the last picture
# with the bezels), the histogram (256 bins equal to those of the level
# exported by brickwall-info), quit (the renderer exits 0, the event stream
# ends).  Then beyond loopback (0.0.0.0): the token printed at start is
# required on every path (401 without or wrong; header or ?token= with).
# The page in a browser: tests/http_browser.sh.  Every session runs
# under a timeout.
BUILD=${BUILD:-build}
PY=${PYTHON:-/usr/bin/python3}
T=$(mktemp -d /tmp/bw_http_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
"$BUILD/brickwall-prep" --synthetic demo:128 --brick 16 --shards 3 -o "$T/s" --quiet >/dev/null || { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device http "$T/s"
R="$BUILD/brickwall-render --store $T/s --wall 2x2 --tf rainbow --quiet"
for run in "1 http" "3 http+control"; do
  set -- $run
  np=$1; mode=$2
  out=$T/o_$np
  mkdir -p "$out"
  extra=""
  [ "$mode" = http+control ] && extra="--control tcp:127.0.0.1:0"
  if [ "$np" = 1 ]; then
    launch="$R"
  else
    launch="env BRICKWALL_TRANSPORT=tcp sh tools/mpirun.sh $np $R"
  fi
  timeout 300 "$PY" tests/lib/httpclient.py session "$np" "$T/s" "$out" \
    "$BUILD/brickwall-info" -- $launch --out "$out" --http 127.0.0.1:0 $extra > "$T/log" 2>&1
  rc=$?
  sed "s/^/[$mode, $np rank(s)] /" "$T/log"
  n_fail=$(grep -c '^FAIL' "$T/log")
  if [ $rc -eq 0 ] && [ "$n_fail" -eq 0 ]; then
    pass=$((pass + 1))
  else
    fail=$((fail + 1))
    echo "FAIL session $mode on $np rank(s) (exit $rc)"
  fi
done
# beyond loopback: the token made and printed at start is required
timeout 120 "$PY" tests/lib/httpclient.py token -- $R --out "$T/o_token" --http 0.0.0.0:0 > "$T/log" 2>&1
rc=$?
sed "s/^/[token, 0.0.0.0] /" "$T/log"
if [ $rc -eq 0 ] && [ "$(grep -c '^FAIL' "$T/log")" -eq 0 ]; then
  pass=$((pass + 1))
else
  fail=$((fail + 1))
  echo "FAIL session token on 0.0.0.0 (exit $rc)"
fi
report http
