#!/bin/sh
# tools/install.sh - checks that the Debian packages in $PKGS are installed;
# as root installs the missing ones with apt-get, otherwise prints the exact
# apt-get line and fails.  Used by the Makefile's deps targets.
missing=""
for p in $PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'ok installed' || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" != 0 ]; then
  echo "missing packages; run: sudo apt-get install -y$missing"
  exit 1
fi
echo "installing:$missing"
(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing) >/dev/null ||
  { echo "apt-get install failed for:$missing"; exit 1; }
