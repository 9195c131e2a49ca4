#!/usr/bin/env bash
# CI: Debian's Chromium for the display's end-to-end test (tests/ui/test_browser.py drives
# /usr/bin/chromium headless through Playwright's bundled driver). Never `playwright install`:
# the browser comes from Debian, not from a download.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then
    /usr/bin/chromium --version || true
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    SUDO="sudo"
fi
$SUDO apt-get update
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y chromium
/usr/bin/chromium --version
