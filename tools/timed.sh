#!/bin/sh
# tools/timed.sh NAME CMD... - runs one benchmark of make perf and records
# how long it took: prints "perf: NAME took S s (load average L0 -> L1)"
# and appends NAME,seconds,load_start,load_end,started_utc to
# perf/results/perf_times.csv (PERF_TIMES overrides the file), so that the
# 30-minute budget of make perf is measured per script, not guessed.
# Exits with CMD's status.
name=$1
shift
out=${PERF_TIMES:-perf/results/perf_times.csv}
mkdir -p "$(dirname "$out")"
[ -f "$out" ] || echo "script,seconds,load_start,load_end,started_utc" > "$out"
load() { cut -d' ' -f1 /proc/loadavg; }
l0=$(load)
when=$(date -u +%Y-%m-%dT%H:%M:%SZ)
t0=$(date +%s.%N)
"$@"
rc=$?
s=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
l1=$(load)
echo "$name,$s,$l0,$l1,$when" >> "$out"
echo "perf: $name took $s s (load average $l0 -> $l1)"
exit $rc
