#!/usr/bin/env bash
# The README's main command: installs what is missing, builds, and runs the main job on the
# built-in default (renders the default phantom sequence; with the server built, streams it
# through a real server on loopback and prints the report).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/deploy/install.sh"
"$root/deploy/build.sh" >/dev/null
build_dir="${BUILD_DIR:-$root/build}"
out="${HAUSTRA_DEMO_DIR:-$root/haustra-out}"
mkdir -p "$out"
"$build_dir/client/haustra" synth --out "$out/phantom"
