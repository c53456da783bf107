# tests/lib/faults.sh - sourced by tests/faults.sh and tests/slurm.sh
# (". tests/lib/faults.sh"): killing one rank of a running render and
# judging what is left.  The caller defines ok NAME and bad NAME WHY
# (tests/lib/report.sh) and sets BUILD.
#
# kill_rank NAME NP RANK DIR LAUNCH...: runs LAUNCH (a launcher and the
# arguments of a render on a 2x2-tile wall, without --out and --stats) in the
# background with --out DIR/out --stats DIR/stats.csv, waits until the
# rows of frame 2 are in the stats file (so the render is mid-run), sends
# SIGKILL to rank RANK and then checks, each as its own ok/bad line:
#   NAME: exit     every rank and the launcher are gone within 10 s of the
#                  kill, the launcher's status is not 0 and its output names
#                  the rank ("rank R" from mpirun, "task R" from srun)
#   NAME: tiles    no tile under its final name is half-written (every PNG
#                  ends with its IEND chunk)
#   NAME: stats    the stats file holds whole rows only, NP rows for every
#                  frame 0..F with F >= 2, and every tile of those frames
# Ranks are found by an environment tag (BRICKWALL_FAULT_TAG) and the rank
# variable the launcher sets (OMPI_COMM_WORLD_RANK, PMIX_RANK or
# SLURM_PROCID).  A zombie counts as gone.  Sets kr_secs (kill to the last
# process gone, seconds) for the caller's report.
# deps: optional ok bad -- the sourcing script's own functions

# fault_pids TAG [RANK]: pids of the renderer processes tagged TAG (of rank
# RANK only, when given), one per line.
fault_pids() {
  for fp_env in /proc/[0-9]*/environ; do
    fp_pid=${fp_env#/proc/}
    fp_pid=${fp_pid%/environ}
    fp_vars=$( { tr '\0' '\n' < "$fp_env"; } 2> /dev/null) || continue
    printf '%s\n' "$fp_vars" | grep -qx "BRICKWALL_FAULT_TAG=$1" || continue
    [ "$( { cat "/proc/$fp_pid/comm"; } 2> /dev/null)" = brickwall-rende ] || continue
    fp_rank=$(printf '%s\n' "$fp_vars" |
      sed -n 's/^\(OMPI_COMM_WORLD_RANK\|PMIX_RANK\|SLURM_PROCID\)=\([0-9]*\)$/\2/p' | head -n 1)
    [ -n "$fp_rank" ] || continue
    if [ $# -lt 2 ] || [ "$fp_rank" = "$2" ]; then
      echo "$fp_pid"
    fi
  done
}

# fault_alive PID...: the PIDs still running (not gone, not zombies).
fault_alive() {
  for fa_p in "$@"; do
    fa_s=$( { cut -d ' ' -f 3 "/proc/$fa_p/stat"; } 2> /dev/null)
    [ -n "$fa_s" ] && [ "$fa_s" != Z ] && printf '%s ' "$fa_p"
  done
}

# png_whole FILE: true when FILE ends with a PNG IEND chunk.
png_whole() {
  [ "$(tail -c 12 "$1" | od -An -tx1 | tr -d ' \n')" = 0000000049454e44ae426082 ]
}

# stats_whole FILE: nothing when FILE is whole rows of as many fields as its
# header, ending in a newline; else what is wrong, one line.
stats_whole() {
  if [ ! -s "$1" ]; then
    echo "$1 is empty or missing"
  elif [ "$(tail -c 1 "$1" | od -An -tx1 | tr -d ' \n')" != 0a ]; then
    echo "$1 ends inside a row: '$(tail -c 60 "$1" | tr '\n' '|')'"
  else
    awk -F, 'NR == 1 { n = NF; next }
             NF != n { printf "row %d has %d fields, the header %d\n", NR, NF, n; exit }' "$1"
  fi
}

kill_rank() {
  kr_name=$1 kr_np=$2 kr_rank=$3 kr_dir=$4
  shift 4
  kr_tag=bwfault$$_$kr_name
  kr_secs=
  mkdir -p "$kr_dir"
  BRICKWALL_FAULT_TAG=$kr_tag timeout 120 "$@" --out "$kr_dir/out" \
    --stats "$kr_dir/stats.csv" > "$kr_dir/launch.log" 2>&1 &
  kr_job=$!
  kr_i=0
  # frame 2's rows (the stats' first column is the frame)
  while [ $kr_i -lt 600 ] && ! grep -q '^2,' "$kr_dir/stats.csv" 2> /dev/null &&
        kill -0 $kr_job 2> /dev/null; do
    sleep 0.1
    kr_i=$((kr_i + 1))
  done
  kr_all=$(fault_pids "$kr_tag" | tr '\n' ' ')
  kr_victim=$(fault_pids "$kr_tag" "$kr_rank" | head -n 1)
  if [ -z "$kr_victim" ] || [ "$(echo $kr_all | wc -w)" -ne "$kr_np" ]; then
    bad "$kr_name: exit" "no rank $kr_rank among the $kr_np ranks found ($kr_all) after $kr_i polls: $(tail -n 3 "$kr_dir/launch.log" | tr '\n' '|')"
    kill $kr_job 2> /dev/null
    wait $kr_job
    return
  fi
  kr_t0=$(date +%s%N)
  kill -KILL "$kr_victim"
  kr_left=$kr_all
  while :; do
    kr_left=$(fault_alive $kr_all)
    kill -0 $kr_job 2> /dev/null && kr_left="$kr_left launcher"
    [ -z "$kr_left" ] && break
    [ $(( ($(date +%s%N) - kr_t0) / 1000000 )) -gt 10000 ] && break
    sleep 0.05
  done
  kr_ms=$(( ($(date +%s%N) - kr_t0) / 1000000 ))
  kr_secs=$(printf '%d.%02d' $((kr_ms / 1000)) $((kr_ms % 1000 / 10)))
  if [ -n "$kr_left" ]; then
    bad "$kr_name: exit" "still running 10 s after the kill: $kr_left"
    for kr_p in $kr_all; do kill -KILL "$kr_p" 2> /dev/null; done
    kill $kr_job 2> /dev/null
    wait $kr_job
    return
  fi
  wait $kr_job
  kr_rc=$?
  if [ $kr_rc -eq 0 ]; then
    bad "$kr_name: exit" "the launcher exited 0 after rank $kr_rank was killed"
  elif ! grep -Eq "(rank|task) $kr_rank([^0-9]|$)" "$kr_dir/launch.log"; then
    bad "$kr_name: exit" "exit $kr_rc, but no line names rank $kr_rank: $(tr '\n' '|' < "$kr_dir/launch.log" | cut -c1-300)"
  else
    ok "$kr_name: exit (all $kr_np ranks gone ${kr_secs} s after SIGKILL to rank $kr_rank, exit $kr_rc, '$(grep -Eo "[^|]*(rank|task) $kr_rank[^0-9][^|]*" "$kr_dir/launch.log" | head -n 1 | cut -c1-90)')"
  fi
  kr_bad=
  kr_n=0
  for kr_f in "$kr_dir"/out/tile_*.png; do
    [ -f "$kr_f" ] || continue
    case "$kr_f" in *.tmp.*) continue ;; esac
    kr_n=$((kr_n + 1))
    png_whole "$kr_f" || kr_bad="$kr_bad $(basename "$kr_f")"
  done
  if [ -n "$kr_bad" ]; then
    bad "$kr_name: tiles" "half-written under the final name:$kr_bad"
  else
    ok "$kr_name: tiles ($kr_n PNGs under final names, all whole)"
  fi
  kr_why=$(stats_whole "$kr_dir/stats.csv")
  if [ -z "$kr_why" ]; then
    kr_why=$(sh tools/csvcol.sh "$kr_dir/stats.csv" frame | awk -v np="$kr_np" '
      { n[$1]++; if ($1 > max) max = $1 }
      END {
        if (NR == 0) { print "no rows"; exit }
        for (f = 0; f <= max; f++)
          if (n[f] != np) { printf "frame %d has %d rows, want %d\n", f, n[f], np; exit }
        if (max < 2) { printf "only frames 0..%d\n", max; exit }
        print "ok " max
      }')
    case "$kr_why" in
      ok*)
        kr_last=${kr_why#ok }
        kr_why=
        kr_f=0
        while [ $kr_f -le "$kr_last" ]; do
          for kr_t in c0_r0 c1_r0 c0_r1 c1_r1; do
            kr_p=$(printf '%s/out/tile_%s_%05d.png' "$kr_dir" $kr_t $kr_f)
            [ -f "$kr_p" ] || kr_why="$kr_why $(basename "$kr_p")"
          done
          kr_f=$((kr_f + 1))
        done
        [ -n "$kr_why" ] && kr_why="frames 0..$kr_last are in the stats, but tiles are missing:$kr_why"
        ;;
    esac
  fi
  if [ -n "$kr_why" ]; then
    bad "$kr_name: stats" "$kr_why"
  else
    ok "$kr_name: stats (frames 0..$kr_last, $kr_np whole rows each, their tiles all there)"
  fi
}
