#!/usr/bin/env bash
# Makes a throwaway PKI for the TLS tests in OUT_DIR (created), with Debian's openssl:
#   ca.crt/.key             test CA ("Haustra Test CA")
#   server.crt/.key         server certificate signed by ca, SAN localhost, 127.0.0.1, ::1
#   client.crt/.key         client certificate signed by ca, subject O=Haustra Test, CN=alice
#   other-ca.crt/.key       an unrelated CA
#   foreign.crt/.key        client certificate with the SAME subject (CN=alice) signed by other-ca:
#                           an impostor that every mTLS server must refuse
#   other-server.crt/.key   server certificate for localhost signed by other-ca
# Keys are P-256, certificates valid for 2 days. Usage: make_test_certs.sh OUT_DIR
set -euo pipefail
out="${1:?usage: make_test_certs.sh OUT_DIR}"
mkdir -p "$out"
cd "$out"
log="openssl.log"
: >"$log"

newkey=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)

make_ca() {  # name subject
  openssl req -x509 "${newkey[@]}" -keyout "$1.key" -out "$1.crt" -days 2 -subj "$2" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" >>"$log" 2>&1
}

make_leaf() {  # name subject ca usage san
  local ext="$1.ext"
  {
    echo "basicConstraints=CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=$4"
    if [[ -n "$5" ]]; then echo "subjectAltName=$5"; fi
  } >"$ext"
  openssl req "${newkey[@]}" -keyout "$1.key" -out "$1.csr" -subj "$2" >>"$log" 2>&1
  openssl x509 -req -in "$1.csr" -CA "$3.crt" -CAkey "$3.key" -CAcreateserial -days 2 \
    -extfile "$ext" -out "$1.crt" >>"$log" 2>&1
  rm -f "$1.csr" "$ext"
}

make_ca ca "/O=Haustra Test/CN=Haustra Test CA"
make_ca other-ca "/O=Elsewhere/CN=Other CA"
make_leaf server "/O=Haustra Test/CN=localhost" ca serverAuth \
  "DNS:localhost,IP:127.0.0.1,IP:0:0:0:0:0:0:0:1"
make_leaf client "/O=Haustra Test/CN=alice" ca clientAuth ""
make_leaf foreign "/O=Haustra Test/CN=alice" other-ca clientAuth ""
make_leaf other-server "/O=Haustra Test/CN=localhost" other-ca serverAuth \
  "DNS:localhost,IP:127.0.0.1"
chmod 600 ./*.key
echo "test certificates in $out"
