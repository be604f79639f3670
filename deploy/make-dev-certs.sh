#!/usr/bin/env bash
# Makes a development PKI and a bearer token for deploy/compose.yaml (or a test cluster) with
# Debian's openssl. NOT for production: use your hospital's CA or cert-manager there.
#   deploy/make-dev-certs.sh [OUT_DIR] [EXTRA_DNS_NAME...]     (OUT_DIR default: deploy/tls)
# Writes
#   OUT/ca/ca.crt, ca.key              the dev CA (keep ca.key out of every container)
#   OUT/server/tls.crt, tls.key, ca.crt  server certificate (SAN: localhost, 127.0.0.1, ::1,
#                                      server, haustra, haustra.haustra.svc, extra names) + CA;
#                                      the server also uses ca.crt as its client CA (mTLS)
#   OUT/client/client.crt, client.key, ca.crt, token   a client ("CN=replay") for mTLS, and
#                                      the bearer token (read it with --token @FILE)
#   OUT/tokens/tokens                  the server's tokens file ("token identity")
# Keys are made readable by the container's user (uid 10001) through group/other read bits:
# acceptable for a developer machine only.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$root/deploy/tls}"
shift || true
extra=("$@")

command -v openssl >/dev/null || { echo "make-dev-certs.sh: openssl is missing (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$out/ca" "$out/server" "$out/client" "$out/tokens"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
newkey=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)
days=825

if [[ ! -f "$out/ca/ca.key" ]]; then
  openssl req -x509 "${newkey[@]}" -keyout "$out/ca/ca.key" -out "$out/ca/ca.crt" -days 3650 \
    -subj "/O=Haustra Dev/CN=Haustra Dev CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    2>"$work/log"
fi

san="DNS:localhost,IP:127.0.0.1,IP:0:0:0:0:0:0:0:1,DNS:server,DNS:haustra,DNS:haustra.haustra.svc"
for name in "${extra[@]}"; do san="$san,DNS:$name"; done

sign() {  # name subject usage san out_crt out_key
  {
    echo "basicConstraints=CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=$3"
    if [[ -n "$4" ]]; then echo "subjectAltName=$4"; fi
  } >"$work/$1.ext"
  openssl req "${newkey[@]}" -keyout "$6" -out "$work/$1.csr" -subj "$2" 2>>"$work/log"
  openssl x509 -req -in "$work/$1.csr" -CA "$out/ca/ca.crt" -CAkey "$out/ca/ca.key" \
    -CAcreateserial -days "$days" -extfile "$work/$1.ext" -out "$5" 2>>"$work/log"
}

sign server "/O=Haustra Dev/CN=haustra" serverAuth "$san" "$out/server/tls.crt" "$out/server/tls.key"
sign client "/O=Haustra Dev/CN=replay" clientAuth "" "$out/client/client.crt" "$out/client/client.key"
cp "$out/ca/ca.crt" "$out/server/ca.crt"
cp "$out/ca/ca.crt" "$out/client/ca.crt"

token="$(openssl rand -hex 32)"
printf '%s\n' "$token" >"$out/client/token"
printf '# token identity (re-read by the server on SIGHUP)\n%s replay-token\n' "$token" \
  >"$out/tokens/tokens"

chmod 600 "$out/ca/ca.key"
chmod 644 "$out/server/tls.key" "$out/client/client.key" "$out/client/token" "$out/tokens/tokens"
echo "make-dev-certs.sh: development certificates and token in $out (not for production)"
