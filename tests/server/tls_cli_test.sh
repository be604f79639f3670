#!/usr/bin/env bash
# End to end over TLS with the real binaries: haustra-server with certificates made here
# (make_test_certs.sh), `haustra health` as the client. Checks that
#   - the server refuses plain text on a non-loopback address without --allow-insecure-remote,
#     and refuses a half TLS configuration;
#   - over mutual TLS the right client is served, and a client without a certificate, with a
#     certificate from another CA (same subject), in plain text, or not trusting the server's
#     CA is refused;
#   - client settings come from HAUSTRA_TLS_* in the environment as well as from flags.
# Every socket is on 127.0.0.1. Usage: tls_cli_test.sh HAUSTRA_SERVER HAUSTRA_CLI
set -uo pipefail
server_bin="${1:?usage: tls_cli_test.sh HAUSTRA_SERVER HAUSTRA_CLI}"
cli_bin="${2:?usage: tls_cli_test.sh HAUSTRA_SERVER HAUSTRA_CLI}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
work="$(mktemp -d)"
server_pid=""
cleanup() {
  if [[ -n "$server_pid" ]]; then kill -TERM "$server_pid" 2>/dev/null; wait "$server_pid" 2>/dev/null; fi
  rm -rf "$work"
}
trap cleanup EXIT
bash "$here/make_test_certs.sh" "$work/pki" >/dev/null || { echo "FAIL: making certificates"; exit 1; }
pki="$work/pki"
# The client must not pick up settings from the caller's environment.
unset HAUSTRA_TLS_CA HAUSTRA_TLS_CERT HAUSTRA_TLS_KEY HAUSTRA_TLS_SERVER_NAME HAUSTRA_TLS HAUSTRA_TOKEN
unset HAUSTRA_SERVER_TLS_CERT HAUSTRA_SERVER_TLS_KEY HAUSTRA_TLS_CLIENT_CA HAUSTRA_TOKENS_FILE \
  HAUSTRA_ALLOW_INSECURE_REMOTE HAUSTRA_LISTEN

failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

# Plain text off loopback is refused before anything listens.
if timeout 20 "$server_bin" --listen 0.0.0.0:0 >"$work/refused.out" 2>&1; then
  fail "server started in plain text on 0.0.0.0"
elif ! grep -q -- "--allow-insecure-remote" "$work/refused.out"; then
  fail "refusal does not name --allow-insecure-remote: $(cat "$work/refused.out")"
fi
# A certificate without its key is a configuration error.
if timeout 20 "$server_bin" --listen 127.0.0.1:0 --tls-cert "$pki/server.crt" >"$work/half.out" 2>&1; then
  fail "server started with a certificate and no key"
fi

# Mutual TLS server on loopback; its bound address is printed on stdout.
"$server_bin" --listen 127.0.0.1:0 --warm-up-frames 0 --admission-other-processes false --tls-cert "$pki/server.crt" --tls-key "$pki/server.key" \
  --tls-client-ca "$pki/ca.crt" >"$work/server.out" 2>"$work/server.err" &
server_pid=$!
address=""
for _ in $(seq 1 200); do
  address="$(sed -n 's/^haustra-server listening on \(.*\)$/\1/p' "$work/server.out" | head -1)"
  [[ -n "$address" ]] && break
  kill -0 "$server_pid" 2>/dev/null || break
  sleep 0.1
done
if [[ -z "$address" ]]; then
  echo "FAIL: server did not start"; cat "$work/server.err"; exit 1
fi
port="${address##*:}"
target="127.0.0.1:$port"
grep -q "TLS" "$work/server.err" || fail "start-up log does not describe the transport"

health() {  # expected(0|refused) description args...
  local expected="$1" what="$2"
  shift 2
  timeout 30 "$cli_bin" health --server "$target" "$@" >"$work/health.out" 2>&1
  local rc=$?
  if [[ "$expected" == 0 && $rc -ne 0 ]]; then
    fail "$what: exit $rc, expected success: $(cat "$work/health.out")"
  elif [[ "$expected" == refused && $rc -eq 0 ]]; then
    fail "$what: served, expected a refusal"
  fi
}

health 0 "client certificate from the CA" \
  --tls-ca "$pki/ca.crt" --tls-cert "$pki/client.crt" --tls-key "$pki/client.key"
HAUSTRA_TLS_CA="$pki/ca.crt" HAUSTRA_TLS_CERT="$pki/client.crt" HAUSTRA_TLS_KEY="$pki/client.key" \
  health 0 "client certificate from the environment"
health 0 "server name override" --tls-server-name localhost \
  --tls-ca "$pki/ca.crt" --tls-cert "$pki/client.crt" --tls-key "$pki/client.key"
health refused "no client certificate" --tls-ca "$pki/ca.crt"
health refused "client certificate from another CA" \
  --tls-ca "$pki/ca.crt" --tls-cert "$pki/foreign.crt" --tls-key "$pki/foreign.key"
health refused "plain text"
health refused "server not trusted (other CA)" \
  --tls-ca "$pki/other-ca.crt" --tls-cert "$pki/client.crt" --tls-key "$pki/client.key"
health refused "wrong server name" --tls-server-name haustra.example.org \
  --tls-ca "$pki/ca.crt" --tls-cert "$pki/client.crt" --tls-key "$pki/client.key"

if grep -q "BEGIN .*PRIVATE KEY" "$work/server.out" "$work/server.err"; then
  fail "server logged key material"
fi

if [[ $failures -ne 0 ]]; then
  echo "tls_cli_test: $failures failure(s)"; echo "--- server log"; cat "$work/server.err"
  exit 1
fi
echo "tls_cli_test: all cases passed"
