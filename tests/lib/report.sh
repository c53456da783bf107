# tests/lib/report.sh - the bookkeeping every shell test shares, sourced
# from the repository root (". tests/lib/report.sh"):
#
#   ok MSG              a check passed: "PASS MSG"
#   bad MSG [WHY]       a check failed: "FAIL MSG" (": WHY" when given)
#   expect_error NAME SUBSTRING CMD...
#                       CMD must refuse a bad input the way STYLE.md asks:
#                       exit status 1 and exactly one line on stderr, which
#                       holds SUBSTRING (stdout is not looked at)
#   report NAME         "NAME: P passed, F failed"; its status is 0 only
#                       when nothing failed, so a script ends with it
#
# The counters are pass and fail; a script that judges a whole session at
# once (tests/control.sh) may add to them itself.

pass=0
fail=0

ok() {
  pass=$((pass + 1))
  echo "PASS $1"
}

bad() {
  fail=$((fail + 1))
  if [ $# -gt 1 ]; then echo "FAIL $1: $2"; else echo "FAIL $1"; fi
}

expect_error() {
  ee_name=$1 ee_sub=$2
  shift 2
  ee_err=$("$@" 2>&1 > /dev/null)
  ee_rc=$?
  ee_n=$(printf '%s\n' "$ee_err" | grep -c .)
  if [ $ee_rc -eq 1 ] && [ "$ee_n" -eq 1 ] && printf '%s' "$ee_err" | grep -q -- "$ee_sub"; then
    ok "$ee_name"
  else
    bad "$ee_name (rc=$ee_rc, $ee_n lines): $ee_err"
  fi
}

report() {
  echo "$1: $pass passed, $fail failed"
  [ "$fail" -eq 0 ]
}
