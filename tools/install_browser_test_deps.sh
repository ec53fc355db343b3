#!/usr/bin/env bash
# Installs what the viewer's browser tests (tests/test_viewer_browser.py) need from Debian:
# chromium and its matching chromedriver. Run as root; does nothing when both are there.
# (The npm side, three.js, comes from web/package-lock.json: `make web`.)
set -euo pipefail

if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then
  echo "chromium and chromedriver already installed"
  exit 0
fi
if [ "$(id -u)" != 0 ]; then
  echo "error: installing chromium needs root (apt-get); run: sudo $0" >&2
  exit 2
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "error: apt-get not found; install Chromium and its chromedriver by hand at /usr/bin" >&2
  exit 3
fi
export DEBIAN_FRONTEND=noninteractive
# Wait for another apt run (up to 5 minutes) instead of failing on its lock.
apt-get -q -o DPkg::Lock::Timeout=300 update
apt-get -q -y -o DPkg::Lock::Timeout=300 install chromium chromium-driver
/usr/bin/chromium --version
/usr/bin/chromedriver --version
