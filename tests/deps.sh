#!/bin/sh
# tests/deps.sh - every program, absolute path and Python module that the
# tests and scripts use comes from a Debian package in the Makefile's lists
# (PACKAGES, TEST_PACKAGES, PERF_PACKAGES for perf/) or from one every Debian
# system has, so that a fresh machine that passes `make test`'s installs
# passes the tests (tests/lib/depcheck.py says how).  Then the check itself
# must fail: on the fixture tests/data/deps-fixture (copied to a temp dir)
# with a fake python3 first on its PATH, it must print exactly the expected
# problems.  Prints PASS/FAIL lines and "deps: N passed, N failed".
# deps: optional /usr/local/sbin /usr/local/bin -- PATH entries
PY=/usr/bin/python3   # Debian's (make test installs it), never the PATH's
DEBIAN_PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
. tests/lib/report.sh
if [ ! -x "$PY" ]; then
  echo "FAIL $PY missing (make test installs python3)"
  exit 1
fi
T=$(mktemp -d /tmp/bw_deps_XXXXXX) || { echo "FAIL mktemp"; exit 1; }
trap 'rm -rf "$T"' EXIT
trap 'exit 1' INT TERM

# ---- the tree ---------------------------------------------------------------
start=$(date +%s)
"$PY" tests/lib/depcheck.py > "$T/tree.out" 2>&1
rc=$?
secs=$(( $(date +%s) - start ))
sed 's/^/  /' "$T/tree.out"
summary=$(tail -n 1 "$T/tree.out")
if [ $rc -eq 0 ] && printf '%s' "$summary" | grep -q '^deps: [1-9][0-9]* programs, [1-9][0-9]* paths, [1-9][0-9]* modules checked, 0 problems$'; then
  ok "the tree: $summary"
else
  bad "the tree (exit $rc): $summary"
fi
# its time is reported, not judged: on a shared machine it is the load's
echo "  (the check took ${secs} s)"

# ---- the check can fail --------------------------------------------------------
cp -r tests/data/deps-fixture "$T/fix"
# the fixture's paths that must not exist are made up here, at run time
# (@ABSENT@ in its files), so no such path stands in the repository
absent=/usr/share/"$(printf 'bw-deps-absent-%s' $$)"
[ -e "$absent" ] && { echo "FAIL $absent exists"; exit 1; }
for f in tests/a.sh tests/lib/m.py tests/fix.c; do
  sed "s|@ABSENT@|$absent|g" "$T/fix/$f" > "$T/fix/$f.new" && mv "$T/fix/$f.new" "$T/fix/$f"
done
mkdir "$T/bin"
# a python3 shim first on the PATH, as pyenv puts one
printf '#!/bin/sh\nexec /usr/bin/python3 "$@"\n' > "$T/bin/python3"
chmod +x "$T/bin/python3"
"$PY" tests/lib/depcheck.py --root "$T/fix" --path "$T/bin:$DEBIAN_PATH" > "$T/fix.out" 2>&1
rc=$?
[ $rc -eq 1 ] && ok "the fixture fails (exit 1)" || bad "the fixture: exit $rc, expected 1"
# expect NAME REGEX: exactly one problem line matches REGEX
expect() {
  n=$(grep -c -E -- "$2" "$T/fix.out")
  [ "$n" -eq 1 ] && ok "fixture: $1" || bad "fixture: $1 ($n lines match '$2')"
}
expect "program from a package not listed" '^tests/a\.sh:4: program xxd: (from xxd, which is neither in|not found)'
expect "program listed only for perf/" '^tests/a\.sh:5: program mpirun: from openmpi-bin, which only PERF_PACKAGES brings'
expect "program inside a function body" '^tests/a\.sh:7: program clinfo: from clinfo, which is neither in'
expect "python3 resolving outside Debian" "^tests/a\\.sh:16: program python3: resolves to $T/bin/python3, which no Debian package owns"
expect "nonexistent absolute path" "^tests/a\\.sh:15: path $absent/here: does not exist"
expect "heredoc import that does not resolve" '^tests/a\.sh:20: module nosuchmodule_depcheck: /usr/bin/python3 -I cannot import it'
expect "stale optional declaration" '^tests/a\.sh:2: optional never-used-depcheck: declared optional but never used'
expect "command built by snprintf for system()" '^tests/fix\.c:7: program xxd: '
expect "path in a C string" "^tests/fix\\.c:7: path $absent/c-here: does not exist"
expect "module of a .py file" '^tests/lib/m\.py:3: module nosuchmodule_depcheck_py: '
expect "path in a Python string" "^tests/lib/m\\.py:4: path $absent/py-here: does not exist"
expect "make's \$(CC) in a recipe is cc, from gcc" '^Makefile:8: program cc: from gcc'
expect "program missing, in a sourced tests/lib file" '^tests/lib/h\.sh:2: program nosuchprogram_depcheck: not found on Debian'"'"'s PATH'
expect "listed package not installed" '^Makefile:4: package no-such-package-depcheck: in TEST_PACKAGES but not installed'
# ... and nothing else: not the awk program, the heredoc text, the function
# call, the sourced file's function, "$BUILD/..." or build/..., the
# optional probe, perf/'s mpirun, a comment in C, the sibling module, json
# or /usr/bin/env
n=$(grep -c -v '^deps: ' "$T/fix.out")
last=$(tail -n 1 "$T/fix.out")
if [ "$n" -eq 14 ] && [ "$last" = "deps: 16 programs, 6 paths, 4 modules checked, 14 problems" ]; then
  ok "fixture: 14 problems and no others ($last)"
else
  bad "fixture: $n problem lines, summary '$last' (expected 14, 16 programs, 6 paths, 4 modules)"
  sed 's/^/  | /' "$T/fix.out"
fi

report deps
