#!/usr/bin/env bash
# Makes sure of a browser for the viewer's browser tests (crates/cli/tests/viewer.rs):
# Debian's chromium and chromium-driver, installed when absent. Prints
# `export MVASSOC_CHROMIUM=<path>` and `export MVASSOC_CHROMEDRIVER=<path>`.
set -euo pipefail
if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
  { apt-get install -y -qq chromium chromium-driver >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq chromium chromium-driver >/dev/null 2>&1; }; } ||
    { echo "cannot install Debian's chromium and chromium-driver; install them or set MVASSOC_CHROMIUM and MVASSOC_CHROMEDRIVER" >&2; exit 1; }
fi
echo "export MVASSOC_CHROMIUM=$(command -v chromium)"
echo "export MVASSOC_CHROMEDRIVER=$(command -v chromedriver)"
