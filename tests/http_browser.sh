#!/bin/sh
# tests/http_browser.sh - the control room page in headless Chromium
# (tests/lib/browser.py, Selenium): the preview, event stream, telemetry
# and TF editor show up, and one drag across the preview becomes an orbit
# (a new picture); then, beyond loopback, the page opened with ?token=
# passes the token on and a drag steers.  Needs Debian's chromium, chromium-driver and
# python3-selenium (make test installs them); exits 77 (skip) without them.
BUILD=${BUILD:-build}
PY=${PYTHON:-/usr/bin/python3}
if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ] ||
   ! "$PY" -c 'import selenium' 2>/dev/null; then
  echo "SKIP: needs chromium, chromium-driver and python3-selenium"
  exit 77
fi
T=$(mktemp -d /tmp/bw_http_browser_XXXXXX)
trap 'rm -rf "$T"' EXIT
"$BUILD/brickwall-prep" --synthetic demo:128 --brick 16 --shards 3 -o "$T/s" --quiet >/dev/null || { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device http_browser "$T/s"
mkdir -p "$T/o"
HOME=$T timeout 180 "$PY" tests/lib/browser.py "$T/o" -- "$BUILD/brickwall-render" --store "$T/s" \
  --wall 2x2 --tf rainbow --quiet --out "$T/o" --http 127.0.0.1:0 > "$T/log" 2>&1
rc=$?
cat "$T/log"
[ -n "${BROWSER_SHOT:-}" ] && cp "$T/o/page.png" "$BROWSER_SHOT" 2>/dev/null
# beyond loopback, the page opened with its token
HOME=$T timeout 180 "$PY" tests/lib/browser.py --token -- "$BUILD/brickwall-render" --store "$T/s" \
  --wall 2x2 --tf rainbow --quiet --out "$T/o2" --http 0.0.0.0:0 > "$T/log2" 2>&1
rc2=$?
sed 's/^/[token] /' "$T/log2"
cat "$T/log2" >> "$T/log"
[ $rc2 -ne 0 ] && rc=$rc2
n_fail=$(grep -c '^FAIL' "$T/log")
if [ $rc -eq 0 ] && [ "$n_fail" -eq 0 ]; then
  echo "http_browser: 1 passed, 0 failed"
  exit 0
fi
echo "http_browser: 0 passed, 1 failed"
exit 1
