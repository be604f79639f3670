#!/usr/bin/env bash
# The README's main command: installs what is missing, builds, renders the default phantom
# sequence (a synthetic colon with known truth), starts haustra-server on loopback, replays the
# sequence through it, prints the evaluation report and stops the server (SIGTERM: it drains).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/deploy/install.sh"
"$root/deploy/build.sh" >/dev/null
build_dir="${BUILD_DIR:-$root/build}"
out="${HAUSTRA_DEMO_DIR:-$root/haustra-out}"
mkdir -p "$out"
rm -rf "$out/phantom" "$out/replay"
"$build_dir/client/haustra" synth --out "$out/phantom"

# Port 0: the server picks a free loopback port and prints it on its first line.
log="$out/server.log"
coproc SERVER { exec "$build_dir/server/haustra-server" --listen 127.0.0.1:0 2>"$log"; }
server_pid=$SERVER_PID
stop_server() {
  if kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid"
    wait "$server_pid" || true
  fi
}
trap stop_server EXIT
read -r -t 60 line <&"${SERVER[0]}" || { echo "demo: the server did not start:" >&2; cat "$log" >&2; exit 1; }
address="${line##* }"
echo "haustra-server listening on $address (log: $log)"
"$build_dir/client/haustra" health --server "$address" >/dev/null
"$build_dir/client/haustra" replay "$out/phantom" --server "$address" --out "$out/replay"
stop_server
trap - EXIT
echo "results in $out/replay"
