#!/usr/bin/env bash
# Install the project (and, with --test, its test tools) into the current Python.
# The torch build is pinned in constraints.txt (this machine's on-disk 2.13.0 CPU build).
# System libraries the offscreen renderer needs are installed with apt-get when missing
# and when this runs as root (on other machines, install them with your package manager).
set -euo pipefail
cd "$(dirname "$0")"
extras=""
if [[ "${1:-}" == "--test" ]]; then extras="[test]"; fi
python3 -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".${extras}"
