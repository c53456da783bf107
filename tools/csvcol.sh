#!/bin/sh
# tools/csvcol.sh - the named columns of a CSV file with a header row (the
# renderer's --stats file, perf/results/*.csv), so scripts read columns by
# name and survive columns being added:
#   sh tools/csvcol.sh FILE.csv COLUMN [COLUMN...]
# prints, for every data row, the named columns in the order asked, comma
# separated (a header-only file prints nothing).  A name that is not in the
# header, an unreadable or empty file: one line on stderr naming the file and
# the column, exit 1, nothing on stdout.  Usage errors exit 2.
if [ $# -lt 2 ]; then
  echo "usage: sh tools/csvcol.sh FILE.csv COLUMN [COLUMN...]" >&2
  exit 2
fi
file=$1
shift
if [ ! -f "$file" ] || [ ! -r "$file" ]; then
  echo "csvcol: $file: cannot read the file" >&2
  exit 1
fi
for c in "$@"; do
  case $c in
    ''|*[!A-Za-z0-9_]*) echo "csvcol: $file: bad column name '$c'" >&2; exit 2;;
  esac
done
# file and names go in through the environment: awk -v would interpret
# backslashes in the file name.
CSVCOL_FILE=$file CSVCOL_WANT="$*" awk -F, '
  { sub(/\r$/, "") }
  NR == 1 {
    for (i = 1; i <= NF; i++) if (!($i in at)) at[$i] = i
    n = split(ENVIRON["CSVCOL_WANT"], want, " ")
    for (k = 1; k <= n; k++) {
      if (!(want[k] in at)) {
        printf "csvcol: %s: no column \"%s\" in the header\n", ENVIRON["CSVCOL_FILE"], want[k] > "/dev/stderr"
        bad = 1
        exit 1
      }
      col[k] = at[want[k]]
    }
    next
  }
  {
    line = $(col[1])
    for (k = 2; k <= n; k++) line = line "," $(col[k])
    print line
  }
  END {
    if (!bad && NR == 0) {
      printf "csvcol: %s: empty file, no header row\n", ENVIRON["CSVCOL_FILE"] > "/dev/stderr"
      exit 1
    }
    if (bad) exit 1
  }' < "$file"
