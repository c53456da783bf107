#!/bin/sh
# tests/control.sh - live steering (--control) driven by a client
# (tests/lib/ctlclient.py): on stdin and on TCP, on 1 and 3 ranks (the
# 3-rank TCP run with the TCP-only MPI transport).  Each session: orbit, a
# snapshot equal to the last picture, TF and sampling changes that fetch
# nothing, 22 malformed lines each answered with an error, a command during
# refinement that ends the pass on every rank (the next picture starts at
# pass 0), quit.  Every session runs under a timeout.
BUILD=${BUILD:-build}
PY=${PYTHON:-/usr/bin/python3}
T=$(mktemp -d /tmp/bw_control_XXXXXX)
trap 'rm -rf "$T"' EXIT
. tests/lib/report.sh
"$BUILD/brickwall-prep" --synthetic demo:128 --brick 16 --shards 3 -o "$T/s" --quiet >/dev/null || { echo "FAIL prep"; exit 1; }
. tests/lib/device.sh
need_device control "$T/s"
R="$BUILD/brickwall-render --store $T/s --wall 2x2 --tf rainbow --no-empty-skip --progressive"
for run in "stdin 1 shm" "tcp 1 shm" "stdin 3 shm" "tcp 3 tcp"; do
  set -- $run
  mode=$1; np=$2; transport=$3
  out=$T/o_${mode}_$np
  spec=stdin
  [ "$mode" = tcp ] && spec=tcp:127.0.0.1:0
  if [ "$np" = 1 ]; then
    launch="$R"
  else
    launch="env BRICKWALL_TRANSPORT=$transport sh tools/mpirun.sh $np $R"
  fi
  timeout 300 "$PY" tests/lib/ctlclient.py session "$mode" "$out" "$out.csv" -- \
    $launch --out "$out" --stats "$out.csv" --control "$spec" > "$T/log" 2>&1
  rc=$?
  sed "s/^/[$mode, $np rank(s)] /" "$T/log"
  np_fail=$(grep -c '^FAIL' "$T/log")
  if [ $rc -eq 0 ] && [ "$np_fail" -eq 0 ]; then
    pass=$((pass + 1))
  else
    fail=$((fail + 1))
    echo "FAIL session $mode on $np rank(s) (exit $rc)"
  fi
done
report control
