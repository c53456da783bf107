#!/bin/sh
# deps: optional pvbatch-depcheck never-used-depcheck -- probed only
T=$(mktemp -d)
xxd -p "$T/f" > /dev/null
mpirun -np 2 true
awk '{ print "clinfo" }' "$T/f" | sed 's/x/y/'
f() { clinfo --list; }
f
"$BUILD/brickwall-prep" --help
build/brickwall-info --help
cat <<DOC
clinfo in a heredoc body is not run
DOC
if command -v pvbatch-depcheck > /dev/null; then pvbatch-depcheck x; fi
ls @ABSENT@/here /usr/bin/env
v=$(python3 -c 1)
/usr/bin/python3 - <<'PY'
import json
import nosuchmodule_depcheck
PY
. tests/lib/h.sh
helper_depcheck
