#!/usr/bin/env bash
# The README's test command: installs what is missing, builds, and runs every test with ctest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/deploy/install.sh"
"$root/deploy/build.sh"
build_dir="${BUILD_DIR:-$root/build}"
ctest --test-dir "$build_dir" --output-on-failure --timeout 900 -j "${JOBS:-$(nproc)}"
