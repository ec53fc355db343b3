#!/usr/bin/env bash
# Installs the synthetic corpus's extra speech engines from Debian: Festival with three voices
# and flite (emodiffusion/data/synth/engines.py). Never fails the caller: where it cannot install
# (not root, no apt-get, apt errors) it says so and what to run, and exits 0; the generator then
# skips the missing engines with a message.
set -uo pipefail

PACKAGES="festival festvox-kallpc16k festvox-kdlpc16k festvox-us-slt-hts flite"
missing=""
for p in $PACKAGES; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -z "$missing" ]; then
  echo "speech engines already installed ($PACKAGES)"
  exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "note: not installing the Festival / flite voices (needs root and apt-get):$missing;" \
       "run: sudo apt-get install -y$missing  (corpus synth skips missing engines)"
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
# Wait for another apt run (up to 5 minutes) instead of failing on its lock.
if ! { apt-get -q -o DPkg::Lock::Timeout=300 update >/dev/null &&
       apt-get -q -y -o DPkg::Lock::Timeout=300 install$missing >/dev/null; }; then
  echo "warning: apt-get install$missing failed; corpus synth will skip the missing engines"
fi
exit 0
