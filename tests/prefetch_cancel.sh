#!/bin/sh
# tests/prefetch_cancel.sh - a view change during prefetch cancels it (issue
# 12), end to end: a live session (--control stdin, --progressive) on 1 and
# 3 ranks gets two orbits -- the second has a motion to extrapolate, so the
# ranks predict the next view and prefetch it between brick launches -- and,
# while that picture still refines, a sampling change (the camera stays, so
# nothing new is predicted: the old prediction must not be read on), then a
# zoom and another sampling change.  The first sampling change is sent as
# soon as the trace shows the prefetch under way (not after a fixed sleep,
# which a faster machine outran).  The renderer's trace
# (BRICKWALL_PREFETCH_LOG, one file a rank) must show:
#   - bricks were prefetched, and every one belongs to the prediction in
#     force (the last "R" line, made in the same epoch: after the last
#     stopped pass), so nothing of an old prediction is read after the
#     command that dropped it;
#   - at least one stop dropped a prediction with bricks still unread
#     ("C" with LEFT > 0), so the cancel was really exercised.
# Prefetch fills the RAM cache only (bricks go up to the device when
# drawn), so nothing prefetched is ever uploaded ahead of need.
BUILD=${BUILD:-build}
T=$(mktemp -d /tmp/bw_pfcancel_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
"$BUILD/brickwall-prep" --synthetic demo:256 --brick 16 --shards 3 -o "$T/s" --quiet >/dev/null ||
  { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device prefetch_cancel "$T/s"
R="$BUILD/brickwall-render --store $T/s --wall 2x2 --tf rainbow --no-empty-skip --progressive --lod-error 0"
# r_lines: the predictions rank 0's trace holds so far.
r_lines() { [ -f "$log.0" ] && awk '$1 == "R"' "$log.0" | wc -l || echo 0; }
# prefetching R0: waits (10 s at most) until rank 0's trace shows a
# prediction after the first R0 with bricks in it and a brick prefetched
# under it -- the passes that prefetch are drawing -- so that the next
# command lands while that prediction still has bricks unread, however
# fast this machine draws.
prefetching() {
  i=0
  while [ $i -lt 1000 ]; do
    [ -f "$log.0" ] && awk -v r0="$1" '
      $1 == "R" { k++; if (k > r0) { e = $2; n = $3 } }
      $1 == "P" && n > 0 && $2 == e { seen = 1 }
      END { exit !seen }' "$log.0" && return 0
    sleep 0.01
    i=$((i + 1))
  done
}
commands() {
  sleep 1
  echo '{"orbit": {"azimuth": 10}}'
  sleep 1
  r0=$(r_lines)
  echo '{"orbit": {"azimuth": 10}}'
  prefetching "$r0"
  echo '{"sampling": 1.5}'
  sleep 1
  echo '{"orbit": {"azimuth": 10}}'
  sleep 0.3
  echo '{"zoom": 1.2}'
  sleep 0.3
  echo '{"sampling": 1}'
  sleep 1
  echo '{"quit": true}'
}
for np in 1 3; do
  log=$T/pf$np
  if [ "$np" = 1 ]; then launch="$R"; else launch="sh tools/mpirun.sh $np $R"; fi
  commands | BRICKWALL_PREFETCH_LOG=$log timeout 120 $launch --out "$T/o$np" --control stdin \
    > "$T/answers$np" 2> "$T/err$np"
  rc=$?
  [ $rc -eq 0 ] || { bad "$np rank(s): session exit $rc: $(tail -2 "$T/err$np")"; continue; }
  n=$(ls "$log".* 2> /dev/null | wc -l)
  [ "$n" -eq "$np" ] || { bad "$np rank(s): $n trace files"; continue; }
  res=$(awk '
    FNR == 1 { delete in_pred; pe = -1 }
    $1 == "R" { delete in_pred; for (i = 4; i <= NF; i++) in_pred[$i] = 1; pe = $2; preds++ }
    $1 == "C" { stops++; if ($3 > 0) live++ }
    $1 == "P" { p++; if ($2 != pe || !($3 in in_pred)) stray++ }
    END { printf "%d %d %d %d %d\n", preds, p, stray, stops, live }' "$log".*)
  set -- $res
  if [ "$2" -gt 0 ] && [ "$3" -eq 0 ] && [ "$5" -gt 0 ]; then
    ok "$np rank(s): $1 predictions, $2 bricks prefetched, every one of the prediction in force; $4 stopped passes, $5 of them dropping a prediction with bricks unread"
  else
    bad "$np rank(s): $1 predictions, $2 prefetched, $3 not of the prediction in force (want 0), $4 stops, $5 dropping unread bricks (want > 0)"
  fi
done
report prefetch_cancel
