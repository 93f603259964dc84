#!/usr/bin/env bash
# Install Debian's Chromium for the end-to-end browser tests (tests/test_browser.py).
#
# Run as root by CI before the test suite; idempotent: a second run installs nothing new.
# Playwright's Python package (the `browser` extra) drives this Chromium through
# executable_path=/usr/bin/chromium; never run `playwright install` (it downloads a browser
# build, which this machine cannot reach).
set -euo pipefail

if [ "$(id -u)" -ne 0 ]; then
    echo "install_browser.sh: must run as root (apt-get)" >&2
    exit 1
fi

export DEBIAN_FRONTEND=noninteractive

# fonts-liberation: legible text in screenshots; the rest comes with Chromium's own deps.
PACKAGES=(chromium fonts-liberation ca-certificates)
if dpkg -s "${PACKAGES[@]}" >/dev/null 2>&1; then
    echo "already installed: ${PACKAGES[*]}"
else
    apt-get update -q
    apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
fi

# (Debian's /usr/bin/chromium wrapper prints a harmless shell warning on stderr)
chromium --version 2>/dev/null
# the Python that runs the tests: set PYTHON=/path/to/venv/bin/python to report its playwright
"${PYTHON:-python3}" - <<'PY' || true
import importlib.metadata as md

try:
    print("playwright (python)", md.version("playwright"))
except md.PackageNotFoundError:
    print("playwright (python): not installed here; install the 'browser' extra")
PY
